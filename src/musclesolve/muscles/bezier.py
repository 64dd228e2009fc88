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


class BezierCurveSet:
    """Many smooth segmented quintic Bézier curves with the same number of sections.

    Curve j is evaluated at column j of the input: ``x`` of shape (..., n_curves) gives values of
    the same shape; a single curve accepts any shape. Used for the Millard2012 curves of a set of
    muscles, each muscle with its own curve parameters.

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

    @property
    def n_curves(self) -> int:
        """Number of curves in the set."""
        return int(self.x_points.shape[0])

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
        """Section control points and the Bézier parameter u with x(u) = x (x inside the domain)."""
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

    def _evaluate(self, x: ArrayLike, order: int) -> NDArray[np.float64]:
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
            xi = xb[inside]
            ci = col[inside]
            u, xp, yp = self._solve(xi, ci)
            if order == 0:
                out[inside] = _bernstein(u, yp, 0)
            else:
                dx = _bernstein(u, xp, 1)
                dy = _bernstein(u, yp, 1)
                if order == 1:
                    out[inside] = dy / dx
                else:
                    d2x = _bernstein(u, xp, 2)
                    d2y = _bernstein(u, yp, 2)
                    out[inside] = (d2y * dx - dy * d2x) / dx**3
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
