"""Smooth segmented quintic Bézier curves, as OpenSim builds its Millard2012 muscle curves.

OpenSim's ``SmoothSegmentedFunctionFactory`` builds each Millard2012EquilibriumMuscle curve from a
few C-shaped "corner" sections, each a quintic Bézier curve in the plane,

    x(u) = Σ_{i=0}^{5} C(5, i) · u^i · (1 − u)^{5−i} · x_i,     y(u) = (same with y_i),  u ∈ [0, 1],

whose six control points are placed by ``calcQuinticBezierCornerControlPoints`` (the two end points,
twice a point on the way to the intersection of the end tangents, scaled by the curviness). The
curve y(x) is evaluated by finding the section that contains x, solving x(u) = x for u (OpenSim:
Newton iterations from a spline guess to |x(u) − x| ≤ 100·eps, ``SegmentedQuinticBezierToolkit::
calcU``; here a safeguarded Newton iteration to machine precision), then y = y(u). Outside the
curve's domain the curve is extended linearly with its end slopes
(``SmoothSegmentedFunction::calcValue``). Derivatives follow from the chain rule,

    dy/dx = y'(u) / x'(u),      d²y/dx² = (y''(u) · x'(u) − y'(u) · x''(u)) / x'(u)³.

Source: OpenSim 4.x, ``OpenSim/Common/SmoothSegmentedFunctionFactory.cpp``,
``SegmentedQuinticBezierToolkit.cpp`` (M. Millard); Millard et al. (2013), J Biomech Eng 135(2).
This is an independent implementation of the same mathematics, vectorised over many curves.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "BezierCurveSet",
    "BezierSegments",
    "corner_control_points",
    "scale_curviness",
]

log = logging.getLogger("musclesolve")

_BINOM5 = np.array([1.0, 5.0, 10.0, 10.0, 5.0, 1.0])
_BINOM4 = np.array([1.0, 4.0, 6.0, 4.0, 1.0])
_BINOM3 = np.array([1.0, 3.0, 3.0, 1.0])
_ROOT_EPS = float(np.sqrt(np.finfo(float).eps))


def scale_curviness(curviness: float) -> float:
    """Map a user curviness in [0, 1] to the control-point fraction 0.1 + 0.8·c (OpenSim)."""
    return 0.1 + 0.8 * curviness


def corner_control_points(
    x0: float, y0: float, dydx0: float, x1: float, y1: float, dydx1: float, curviness: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Control points of one C-shaped quintic Bézier corner between two points and slopes.

    The end tangents y = y0 + dydx0·(x − x0) and y = y1 + dydx1·(x − x1) intersect at (xC, yC)
    (the mid point of the two x values if the slopes are equal to within sqrt(eps)); the inner
    control points are x0 + c·(xC − x0) (twice) and x1 + c·(xC − x1) (twice), likewise for y.

    Parameters
    ----------
    x0, y0, dydx0, x1, y1, dydx1
        End points and end slopes of the section [1].
    curviness
        Already scaled control-point fraction c in [0, 1] (see :func:`scale_curviness`).

    Returns
    -------
    (x_points, y_points)
        Two arrays of shape (6,).

    Raises
    ------
    ValueError
        If curviness is outside [0, 1] or the tangents do not form a C-shaped corner.
    """
    if not 0.0 <= curviness <= 1.0:
        raise ValueError(f"curviness must be in [0, 1], got {curviness}")
    if abs(dydx0 - dydx1) > _ROOT_EPS:
        xC = (y1 - y0 - x1 * dydx1 + x0 * dydx0) / (dydx0 - dydx1)
    else:
        xC = (x1 + x0) / 2.0
    yC = (xC - x1) * dydx1 + y1
    a = (xC - x0) ** 2 + (yC - y0) ** 2
    b = (xC - x1) ** 2 + (yC - y1) ** 2
    c = (x1 - x0) ** 2 + (y1 - y0) ** 2
    if not (c > a and c > b):
        raise ValueError(
            "the end points and slopes of a Bézier corner section must form a C-shaped corner "
            f"(got ({x0}, {y0}, slope {dydx0}) to ({x1}, {y1}, slope {dydx1}))"
        )
    x0m = x0 + curviness * (xC - x0)
    y0m = y0 + curviness * (yC - y0)
    x1m = x1 + curviness * (xC - x1)
    y1m = y1 + curviness * (yC - y1)
    return (
        np.array([x0, x0m, x0m, x1m, x1m, x1], dtype=float),
        np.array([y0, y0m, y0m, y1m, y1m, y1], dtype=float),
    )


@dataclass(frozen=True)
class BezierSegments:
    """One smooth segmented curve: its Bézier sections and its linear extrapolation.

    Attributes
    ----------
    x_points, y_points
        Control points, shape (n_sections, 6).
    x_low, x_high
        Domain of the Bézier part; outside it the curve is the tangent line at the end.
    y_low, y_high, slope_low, slope_high
        Values and slopes at the domain ends, used for the extrapolation.
    """

    x_points: NDArray[np.float64]
    y_points: NDArray[np.float64]
    x_low: float
    x_high: float
    y_low: float
    y_high: float
    slope_low: float
    slope_high: float


def _bernstein(u: NDArray[np.float64], pts: NDArray[np.float64], order: int) -> NDArray[np.float64]:
    """Value or u-derivative (order 0, 1, 2) of quintic Bézier polynomials.

    ``u`` has shape S, ``pts`` shape S + (6,).
    """
    if order == 0:
        p = pts
        binom = _BINOM5
        scale = 1.0
    elif order == 1:
        p = np.diff(pts, axis=-1)
        binom = _BINOM4
        scale = 5.0
    elif order == 2:
        p = np.diff(pts, n=2, axis=-1)
        binom = _BINOM3
        scale = 20.0
    else:  # pragma: no cover - internal use only
        raise ValueError("order must be 0, 1 or 2")
    n = p.shape[-1] - 1
    k = np.arange(n + 1)
    uu = u[..., None]
    basis = binom * uu**k * (1.0 - uu) ** (n - k)
    return scale * np.sum(basis * p, axis=-1)


# Fast evaluation tables --------------------------------------------------------------------
#
# Solving x(u) = x point by point costs tens of array passes. For values, each distinct curve
# is instead tabulated once: its domain [x_low, x_high] is cut into G equal cells and, on each
# cell, y(x) of the section covering it is replaced by its degree-7 Chebyshev interpolant
# (nodes solved exactly for u, y = y(u)), stored as power-basis coefficients in the cell
# coordinate f ∈ [0, 1]. A cell that contains a section boundary b holds one polynomial per
# side, each fitted to its section's quintic extended over the whole cell, and x ≥ b picks the
# side, so every piece is a polynomial approximation of an analytic function. G starts at
# _CELLS_PER_SECTION cells across the narrowest section and doubles until, at _N_TEST points
# of every piece (all nodes' neighbourhoods included), the table agrees with the exact curve to
# _VALUE_TOL of the curve's largest |y|; a curve that cannot be tabulated so (none of OpenSim's)
# keeps the safeguarded iteration. Evaluation is then a cell lookup and 7 multiply-adds.

_DEGREE = 7
_MIN_CELLS = 64  # cells per curve, at least
_CELLS_PER_SECTION = 8  # at least this many cells across the narrowest section
_MAX_CELLS = 1 << 14
_N_TEST = 17  # validation points per piece, equispaced in f ∈ [0, 1]
_VALUE_TOL = 16.0 * float(np.finfo(float).eps)  # of the curve's largest |y|


@functools.cache
def _shifted_chebyshev() -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Chebyshev nodes on [0, 1], the matrix from node values to Chebyshev coefficients and the
    matrix from those to power coefficients in f (computed on the first call, when a table is
    built: a run whose tables come from the on-disk cache never needs them, nor
    :mod:`numpy.polynomial`).

    The two products are kept apart: for a smooth function on a small cell the Chebyshev
    coefficients c_k decay fast, so the large entries of T_k(2f − 1) (8192 for k = 7) multiply
    only tiny numbers, whereas a single values-to-powers matrix would amplify the rounding of
    the O(1) values by those entries.
    """
    n = _DEGREE + 1
    j = np.arange(n)
    theta = np.pi * (j + 0.5) / n
    nodes = 0.5 - 0.5 * np.cos(theta)  # increasing
    # Chebyshev coefficients in g = 2f − 1 by discrete orthogonality, c_k = (2/n) Σ_j y_j T_k(g_j)
    # (c_0 halved), then the power coefficients of each T_k(2f − 1).
    to_cheb = (2.0 / n) * np.polynomial.chebyshev.chebvander(2.0 * nodes - 1.0, n - 1).T
    to_cheb[0] *= 0.5
    cheb_to_pow = np.zeros((n, n))  # column k: power coefficients in f of T_k(2f − 1)
    for k in range(n):
        series = np.polynomial.chebyshev.Chebyshev.basis(k, domain=[0.0, 1.0])
        coef = series.convert(kind=np.polynomial.Polynomial, domain=[-1.0, 1.0]).coef
        cheb_to_pow[: coef.size, k] = coef
    for a in (nodes, to_cheb, cheb_to_pow):
        a.setflags(write=False)  # shared by every call (cached)
    return np.asarray(nodes, dtype=np.float64), np.asarray(to_cheb, dtype=np.float64), cheb_to_pow


def _poly(c: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
    """Σ_k c[..., k] · u^k by Horner's scheme (c broadcast against u[..., None])."""
    out = np.zeros(np.broadcast_shapes(c.shape[:-1], np.shape(u)))
    for k in range(c.shape[-1] - 1, -1, -1):
        out = out * u + c[..., k]
    return out


def _section_values(
    xr: NDArray[np.float64], yp: NDArray[np.float64], dx: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """y where x(u) − x_0 = dx on each (possibly extended) section; and where that converged.

    ``xr`` (P, 6) control points of x(u) − x_0, ``yp`` (P, 6) of y(u), ``dx`` (P, q). Newton
    from an interpolated guess on the Bernstein form (well conditioned, unlike the power
    basis), each point until its residual or step is at rounding level; u may lie a little
    outside [0, 1].
    """
    n_pts = dx.shape[1]
    target = dx.ravel()
    piece = np.repeat(np.arange(dx.shape[0]), n_pts)
    # Initial guess: x(u) sampled at 257 values of u per distinct section, interpolated.
    u = np.empty(target.size)
    grid = np.linspace(0.0, 1.0, 257)
    distinct, which = np.unique(xr, axis=0, return_inverse=True)
    which = np.ravel(which)[piece]
    for i, pts in enumerate(distinct):
        sel = which == i
        u[sel] = np.interp(target[sel], _bernstein(grid, np.broadcast_to(pts, (257, 6)), 0), grid)
    active = np.arange(target.size)
    eps = float(np.finfo(float).eps)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for _ in range(60):
            pts = xr[piece[active]]
            ua = u[active]
            res = _bernstein(ua, pts, 0) - target[active]
            step = res / _bernstein(ua, pts, 1)
            u[active] = ua - step
            # Done once the step is below 4 ulp or the residual at the rounding of x(u).
            done = np.abs(step) <= 4.0 * eps * np.maximum(np.abs(ua), 1.0)
            done |= np.abs(res) <= eps * np.abs(pts[:, 5])
            active = active[~done]
            if active.size == 0:
                break
        pts = xr[piece]
        width = np.abs(xr[piece, 5])
        ok = np.isfinite(u) & (np.abs(_bernstein(u, pts, 0) - target) <= 64.0 * eps * width)
        ok &= _bernstein(u, pts, 1) > 0
        y = _bernstein(np.where(ok, u, 0.0), yp[piece], 0)
    return y.reshape(dx.shape), ok.reshape(dx.shape)


@dataclass(frozen=True)
class _CurveTable:
    """Value table of one distinct curve (see the comment above ``_DEGREE``)."""

    origin: float  # x of the start of cell 0 (x_low − h)
    inv_h: float
    bnd: NDArray[np.float64]  # (G + 2,) section boundary inside the cell, +inf if none
    rows: NDArray[np.float64]  # (2·(G + 2), _DEGREE + 1): left and right piece of each cell


def _build_table(curve: BezierSegments, n_cells: int) -> tuple[_CurveTable | None, float]:
    """Table of ``n_cells`` cells over the domain, or None if it fails the validation; and
    the largest error at the test points relative to the tolerance (inf if not computed).

    Cell 0 = [x_low − h, x_low) and cell G + 1 = [x_high, x_high + h) hold the linear
    extrapolation, exact for any f, so x beyond them only needs its cell index clamped.
    """
    xp = np.asarray(curve.x_points, dtype=float)
    yp = np.asarray(curve.y_points, dtype=float)
    h = (curve.x_high - curve.x_low) / n_cells
    k = np.arange(1, n_cells + 1)  # domain cells
    edges = curve.x_low + h * np.arange(n_cells + 1)
    inner = xp[1:, 0]  # starts of sections 1 .. S−1 (x ≥ start is in the section)
    sec_left = np.searchsorted(inner, edges[:-1], side="right")
    n_inside = np.searchsorted(inner, edges[1:], side="left") - sec_left
    if np.any(n_inside > 1):
        return None, np.inf
    has = n_inside == 1
    bnd = np.full(n_cells + 2, np.inf)
    bnd[k[has]] = inner[sec_left[has]]
    sec = np.stack([sec_left, sec_left + has], axis=1).ravel()  # (2G,) left, right pieces
    cell = np.repeat(np.arange(n_cells), 2)  # domain cell index from 0
    x_start = xp[sec, 0, None]
    nodes, to_cheb, cheb_to_pow = _shifted_chebyshev()
    f_test = np.linspace(0.0, 1.0, _N_TEST)
    f_all = np.concatenate([nodes, f_test])
    # x − x_start formed without the rounding of x itself: (x_low − x_start) + h·(k + f).
    dx = (curve.x_low - x_start) + h * (cell[:, None] + f_all)
    y, ok = _section_values((xp - xp[:, :1])[sec], yp[sec], dx)
    pieces = (y[:, : nodes.size] @ to_cheb.T) @ cheb_to_pow.T  # powers of f
    approx = _poly(pieces[:, None, :], f_test)
    scale = max(np.max(np.abs(yp)), np.finfo(float).tiny)
    if not np.all(ok):
        return None, np.inf
    err = float(np.max(np.abs(approx - y[:, nodes.size :]))) / (_VALUE_TOL * scale)
    if not err <= 1.0:
        return None, err
    rows = np.zeros((2 * (n_cells + 2), _DEGREE + 1))
    rows[2 : 2 * n_cells + 2] = pieces
    # y = y_low + slope_low·(x − x_low) with x = x_low + h·(f − 1) in cell 0; likewise above.
    rows[0:2, 0] = curve.y_low - curve.slope_low * h
    rows[0:2, 1] = curve.slope_low * h
    rows[-2:, 0] = curve.y_high
    rows[-2:, 1] = curve.slope_high * h
    return _CurveTable(curve.x_low - h, 1.0 / h, bnd, np.ascontiguousarray(rows)), err


def _curve_table(curve: BezierSegments) -> _CurveTable | None:
    """Value table of one curve with few cells that pass, or None.

    From the error of a coarse table the interpolation error ∝ h⁸ predicts the cell count
    (with a margin of 1.25); below the rounding floor the count doubles instead.
    """
    widths = curve.x_points[:, 5] - curve.x_points[:, 0]
    span = curve.x_high - curve.x_low
    if not (np.isfinite(span) and span > 0 and widths.min() > 0):
        return None
    n = int(max(_MIN_CELLS, math.ceil(_CELLS_PER_SECTION * span / widths.min())))
    while n <= _MAX_CELLS:
        t, err = _build_table(curve, n)
        if t is not None:
            return t
        grow = 1.25 * err ** (1.0 / (_DEGREE + 1)) if np.isfinite(err) else 2.0
        n = math.ceil(n * min(max(grow, 2.0), 64.0))
    return None


#: bump when the construction of a table changes (part of the on-disk cache's key)
_TABLE_FORMAT = 1


def _stored_curve_table(curve: BezierSegments, key: bytes) -> _CurveTable | None:
    """:func:`_curve_table`, from the on-disk cache (:mod:`musclesolve.io.cache`) when it has
    it, else built and stored there.

    Building the tables of a model's curves costs 0.2–0.7 s (Newton inversions at every node
    of a few thousand cells; measured on gait10dof18musc's Millard curves, 2 cores), loading
    them about a millisecond. The entry's key is the curve's parameters, the table's settings
    and the package and numpy versions, so a loaded table is the one this process would build,
    bit for bit.
    """
    from musclesolve.io import cache

    settings = np.array(
        [_TABLE_FORMAT, _DEGREE, _MIN_CELLS, _CELLS_PER_SECTION, _MAX_CELLS, _N_TEST, _VALUE_TOL]
    )
    k = cache.digest(b"bezier-table", settings.tobytes(), key)
    got = cache.read_arrays("bezier-tables", k)
    if got is not None:
        try:
            if not bool(got["ok"]):
                return None
            scalars = got["scalars"]
            return _CurveTable(
                float(scalars[0]),
                float(scalars[1]),
                np.ascontiguousarray(got["bnd"], dtype=np.float64),
                np.ascontiguousarray(got["rows"], dtype=np.float64),
            )
        except (KeyError, IndexError, ValueError, TypeError):
            log.debug("bezier table cache entry %s malformed; rebuilding it", k)
    t = _curve_table(curve)
    if t is None:
        cache.write_arrays("bezier-tables", k, {"ok": np.array(False)})
    else:
        cache.write_arrays(
            "bezier-tables",
            k,
            {
                "ok": np.array(True),
                "scalars": np.array([t.origin, t.inv_h]),
                "bnd": t.bnd,
                "rows": t.rows,
            },
        )
    return t


@dataclass(frozen=True)
class _SetTable:
    """Value tables of a curve set, concatenated over its distinct curves.

    Per column (arrays of shape (m,), or scalars when the set has one distinct curve): the
    origin and 1/h of its curve's cells, the index range [cell_lo, cell_hi] of those cells in
    ``bnd`` (and of their row pairs in ``rows``).
    """

    origin: NDArray[np.float64] | float
    inv_h: NDArray[np.float64] | float
    last: NDArray[np.intp] | int  # G + 1, the last cell of the column's curve
    cell_lo: NDArray[np.intp] | None  # first cell of the column's curve in bnd (None: 0)
    bnd: NDArray[np.float64]  # (total cells,)
    rows: NDArray[np.float64]  # (2 · total cells, _DEGREE + 1)


_TABLE_CACHE: dict[bytes, _CurveTable | None] = {}  # per distinct curve, for the process
_TABLE_CACHE_SIZE = 1024


def _set_table(curves: Sequence[BezierSegments]) -> _SetTable | None:
    """Tables of all distinct curves of a set, or None if one cannot be tabulated."""
    keys: dict[bytes, int] = {}
    uid = np.empty(len(curves), dtype=np.intp)
    tables: list[_CurveTable] = []
    for j, c in enumerate(curves):
        key = np.concatenate(
            [
                [c.x_low, c.x_high, c.y_low, c.y_high, c.slope_low, c.slope_high],
                np.ravel(c.x_points),
                np.ravel(c.y_points),
            ]
        ).tobytes()
        if key not in keys:
            if key not in _TABLE_CACHE:
                if len(_TABLE_CACHE) >= _TABLE_CACHE_SIZE:
                    del _TABLE_CACHE[next(iter(_TABLE_CACHE))]  # the oldest
                _TABLE_CACHE[key] = _stored_curve_table(c, key)
            t = _TABLE_CACHE[key]
            if t is None:
                return None
            keys[key] = len(tables)
            tables.append(t)
        uid[j] = keys[key]
    n = np.array([t.bnd.size for t in tables], dtype=np.intp)
    lo = np.concatenate([[0], np.cumsum(n)[:-1]]).astype(np.intp)
    bnd = np.concatenate([t.bnd for t in tables])
    rows = np.ascontiguousarray(np.concatenate([t.rows for t in tables]))
    if len(tables) == 1:
        t = tables[0]
        return _SetTable(t.origin, t.inv_h, int(n[0]) - 1, None, bnd, rows)
    return _SetTable(
        origin=np.array([tables[i].origin for i in uid]),
        inv_h=np.array([tables[i].inv_h for i in uid]),
        last=(n - 1)[uid],
        cell_lo=lo[uid],
        bnd=bnd,
        rows=rows,
    )


class BezierCurveSet:
    """Many smooth segmented quintic Bézier curves with the same number of sections.

    Curve j is evaluated at column j of the input: ``x`` of shape (..., n_curves) gives values of
    the same shape; a single curve accepts any shape. Used for the Millard2012 curves of a set of
    muscles, each muscle with its own curve parameters.

    Evaluation inverts x(u) by one Newton step from a tabulated guess (see the module source;
    distinct curves are tabulated once, on first use), with the error of that step bounded and
    the safeguarded Newton iteration of :meth:`reference_value` as the fallback; both agree to
    rounding (~1e-15 of the curve's range).

    Parameters
    ----------
    curves
        The curves, all with the same number of sections.
    """

    def __init__(self, curves: Sequence[BezierSegments]) -> None:
        if not curves:
            raise ValueError("BezierCurveSet needs at least one curve")
        n_sec = {c.x_points.shape[0] for c in curves}
        if len(n_sec) != 1:
            raise ValueError(f"all curves of a set need the same number of sections, got {n_sec}")
        self.curves = tuple(curves)
        self.x_points = np.stack([c.x_points for c in curves])  # (m, s, 6)
        self.y_points = np.stack([c.y_points for c in curves])
        self.x_low = np.array([c.x_low for c in curves])
        self.x_high = np.array([c.x_high for c in curves])
        self.y_low = np.array([c.y_low for c in curves])
        self.y_high = np.array([c.y_high for c in curves])
        self.slope_low = np.array([c.slope_low for c in curves])
        self.slope_high = np.array([c.slope_high for c in curves])
        self.x_points.setflags(write=False)
        self.y_points.setflags(write=False)
        self._table: _SetTable | None = None
        self._table_built = False

    @property
    def n_curves(self) -> int:
        """Number of curves in the set."""
        return int(self.x_points.shape[0])

    def _fast_table(self) -> _SetTable | None:
        if not self._table_built:
            self._table = _set_table(self.curves)
            self._table_built = True
        return self._table

    def _broadcast(self, x: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
        xa = np.asarray(x, dtype=float)
        m = self.n_curves
        if m == 1:
            xb = xa
            col = np.zeros(xa.shape, dtype=np.intp)
        else:
            if xa.ndim == 0 or xa.shape[-1] != m:
                raise ValueError(
                    f"the last axis of x must have one column per curve ({m}), got shape {xa.shape}"
                )
            xb = xa
            col = np.broadcast_to(np.arange(m, dtype=np.intp), xa.shape)
        return xb, col

    def _solve(
        self, x: NDArray[np.float64], col: NDArray[np.intp]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Section control points and the Bézier parameter u with x(u) = x (x inside the domain).

        Safeguarded Newton iteration on the Bernstein form to |x(u) − x| ≤ 4·eps·max(|x|, 1).
        """
        starts = self.x_points[:, :, 0]  # (m, s)
        n_sec = starts.shape[1]
        idx = np.sum(x[..., None] >= starts[col], axis=-1) - 1
        idx = np.clip(idx, 0, n_sec - 1)
        xp = self.x_points[col, idx]  # (..., 6)
        yp = self.y_points[col, idx]
        lo = np.zeros(x.shape)
        hi = np.ones(x.shape)
        width = xp[..., 5] - xp[..., 0]
        u = np.clip((x - xp[..., 0]) / width, 0.0, 1.0)
        tol = 4.0 * np.finfo(float).eps * np.maximum(np.abs(x), 1.0)
        for _ in range(100):
            f = _bernstein(u, xp, 0) - x
            # x(u) is increasing: keep a bracket [lo, hi] around the root.
            lo = np.where(f < 0, u, lo)
            hi = np.where(f > 0, u, hi)
            done = np.abs(f) <= tol
            if np.all(done):
                break
            df = _bernstein(u, xp, 1)
            with np.errstate(divide="ignore", invalid="ignore"):
                un = u - f / df
            bad = ~np.isfinite(un) | (un <= lo) | (un >= hi)
            un = np.where(bad, 0.5 * (lo + hi), un)
            u = np.where(done, u, un)
        return u, xp, yp

    def _inside_reference(
        self, x: NDArray[np.float64], col: NDArray[np.intp], order: int
    ) -> NDArray[np.float64]:
        """Bézier part (x inside the domain) by the safeguarded iteration on the Bernstein form."""
        u, xp, yp = self._solve(x, col)
        if order == 0:
            return _bernstein(u, yp, 0)
        dx = _bernstein(u, xp, 1)
        dy = _bernstein(u, yp, 1)
        if order == 1:
            return np.asarray(dy / dx, dtype=float)
        d2x = _bernstein(u, xp, 2)
        d2y = _bernstein(u, yp, 2)
        return np.asarray((d2y * dx - dy * d2x) / dx**3, dtype=float)

    def reference_value(self, x: ArrayLike, order: int = 0) -> NDArray[np.float64]:
        """y(x) (order 0) or its derivative (order 1, 2) by the safeguarded iteration alone.

        Slow; the reference the fast path of :meth:`value` and :meth:`derivative` is checked
        against.
        """
        if order not in (0, 1, 2):
            raise ValueError(f"order must be 0, 1 or 2, got {order}")
        xb, col = self._broadcast(x)
        if not np.all(np.isfinite(xb)):
            raise ValueError("Bézier curve evaluated at a non-finite x")
        x_low = self.x_low[col]
        x_high = self.x_high[col]
        below = xb < x_low
        above = xb > x_high
        inside = ~(below | above)
        out = np.empty(xb.shape)
        if order == 0:
            out[below] = (self.y_low[col] + self.slope_low[col] * (xb - x_low))[below]
            out[above] = (self.y_high[col] + self.slope_high[col] * (xb - x_high))[above]
        elif order == 1:
            out[below] = self.slope_low[col][below]
            out[above] = self.slope_high[col][above]
        else:
            out[below | above] = 0.0
        if np.any(inside):
            out[inside] = self._inside_reference(xb[inside], col[inside], order)
        return out

    def _evaluate(self, x: ArrayLike, order: int) -> NDArray[np.float64]:
        t = self._fast_table() if order == 0 else None
        if t is None:
            return self.reference_value(x, order)
        xa = np.asarray(x, dtype=float)
        m = self.n_curves
        if m != 1 and (xa.ndim == 0 or xa.shape[-1] != m):
            raise ValueError(
                f"the last axis of x must have one column per curve ({m}), got shape {xa.shape}"
            )
        # Cell k = ⌊(x − origin)/h⌋ clamped to the curve's cells, the side of the section
        # boundary in it (row 2k or 2k + 1), then that piece's polynomial in f = (x − origin)/h
        # − k by Horner's scheme (f outside [0, 1] only in the linear end cells).
        f = xa - t.origin
        f *= t.inv_h
        with np.errstate(invalid="ignore"):  # non-finite x: caught by the check below
            k = f.astype(np.intp)
        np.clip(k, 0, t.last, out=k)
        f -= k
        if t.cell_lo is not None:
            k += t.cell_lo
        right = xa >= np.take(t.bnd, k)
        k <<= 1
        k += right
        r = np.take(t.rows, k, axis=0)
        out = r[..., _DEGREE] * f
        for j in range(_DEGREE - 1, 0, -1):
            out += r[..., j]
            out *= f
        out += r[..., 0]
        if not np.isfinite(out).all():  # a non-finite x: the reference path says which error
            return self.reference_value(x, order)
        return out

    def value(self, x: ArrayLike) -> NDArray[np.float64]:
        """Curve values y(x), same shape as ``x``."""
        return self._evaluate(x, 0)

    def derivative(self, x: ArrayLike, order: int = 1) -> NDArray[np.float64]:
        """Derivative d^order y / dx^order (order 1 or 2), same shape as ``x``."""
        if order not in (1, 2):
            raise ValueError(f"order must be 1 or 2, got {order}")
        return self._evaluate(x, order)

    __call__ = value

    def sample(self, n_per_section: int = 200) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Points (x, y) along every curve at uniform u, shape (n_curves, n_sections·n + 1)."""
        u = np.linspace(0.0, 1.0, n_per_section + 1)
        xs, ys = [], []
        for j in range(self.n_curves):
            xx = [_bernstein(u, np.broadcast_to(p, (*u.shape, 6)), 0) for p in self.x_points[j]]
            yy = [_bernstein(u, np.broadcast_to(p, (*u.shape, 6)), 0) for p in self.y_points[j]]
            xs.append(np.concatenate([xx[0]] + [a[1:] for a in xx[1:]]))
            ys.append(np.concatenate([yy[0]] + [a[1:] for a in yy[1:]]))
        return np.array(xs), np.array(ys)
