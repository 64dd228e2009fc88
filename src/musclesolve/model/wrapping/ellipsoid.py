"""WrapEllipsoid: a faithful port of ``WrapEllipsoid.cpp``'s numerical method.

The wrapping plane (hybrid, midpoint or axial), the Gauss-Newton tangent points and the
polyline surface length, step by step.

See :mod:`musclesolve.model.wrapping` for OpenSim's method and its sources.
"""

from __future__ import annotations

import math
from collections.abc import Generator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from musclesolve.errors import ModelError
from musclesolve.model.wrapping._jet import (
    Jet,
    acos,
    concat,
    copy_of,
    cos,
    cross,
    fabs,
    full_like,
    inv,
    norm,
    sin,
    sqrt,
    stack,
    sum_of,
    value,
    where,
    width,
    zeros_like_jet,
)
from musclesolve.model.wrapping.objects import (
    INSIDE_RADIUS,
    MANDATORY_WRAP,
    METHODS,
    NO_WRAP,
    ROUNDOFF_ERROR,
    FloatArray,
    WrapEllipsoid,
)
from musclesolve.model.wrapping.segment import SegmentWrap, finish, points_or_jet

_MU_BLEND_MIN = 0.7073
_MU_BLEND_MAX = 0.9
_NUM_FAN_SAMPLES = 300
_SV_BOUNDARY_BLEND = 0.3
_ELLIPSOID_TINY = 1e-8
#: Differentiate the ellipsoid's tangent-point iteration step by step (the exact derivative of
#: the length computed, as central differences of OpenSim's see it) rather than by the implicit
#: function theorem at its result (2x faster; off by up to ~1e-6 in dL/dx because OpenSim stops
#: the iteration at a squared residual of 1e-8).
_UNROLL_TANGENT_ITERATION = True
#: Find the wrapping planes of all frames at once (:func:`_ellipsoid_planes`); False runs the
#: one-frame code (:func:`_ellipsoid_plane_g`) for every frame (same results; for the tests).
_BATCH_PLANES = True


def _closest_point_to_ellipse(a: float, b: float, u: Any, v: Any) -> tuple[Any, Any]:
    """Graphics Gems IV point-to-ellipse (``WrapEllipsoid::closestPointToEllipse``)."""
    a2, b2 = a * a, b * b
    a2u2, b2v2 = a2 * u * u, b2 * v * v
    near_x = abs(u) <= ROUNDOFF_ERROR
    near_y = abs(v) <= ROUNDOFF_ERROR
    if near_x and near_y:
        if a < b:
            return (-a if u < 0.0 else a), v
        return u, (-b if v < 0.0 else b)
    if near_x:
        if a >= b or abs(v) >= b - a2 / b:
            return u, (b if v >= 0 else -b)
        y = b2 * v / (b2 - a2)
        ydb = y / b
        return a * sqrt(abs(1 - ydb * ydb)), y
    if near_y:
        if b >= a or abs(u) >= a - b2 / a:
            return (a if u >= 0 else -a), v
        x = a2 * u / (a2 - b2)
        xda = x / a
        return x, b * sqrt(abs(1 - xda * xda))
    if (u / a) ** 2 + (v / b) ** 2 < 1.0:
        t: Any = 0.0
    else:
        t = max(a, b) * sqrt(u * u + v * v)
    pp: Any = 0.0
    qq: Any = 0.0
    for _ in range(64):
        pp = t + a2
        qq = t + b2
        p2, q2 = pp * pp, qq * qq
        f = p2 * q2 - a2u2 * q2 - b2v2 * p2
        if abs(f) < 1e-09:
            break
        fp = 2.0 * (pp * qq * (pp + qq) - a2u2 * qq - b2v2 * pp)
        if value(fp) == 0.0:
            break
        t = t - f / fp
    return a2 * u / pp, b2 * v / qq


def _closest_point_general(a: FloatArray, uvw: Any) -> tuple[Any, NDArray[np.bool_]]:
    """General case of ``WrapEllipsoid::findClosestPoint``, vectorised over rows of uvw.

    Returns ``(points, converged)``; rows that do not converge in 64 Newton steps keep NaN (in
    OpenSim they keep stale values; never seen in practice).
    """
    if isinstance(uvw, Jet):
        return _closest_point_general_jet(a, uvw)
    out, done, _ = _closest_point_general_t(a, uvw)
    return out, done


def _closest_point_general_jet(a: FloatArray, uvw: Jet) -> tuple[Jet, NDArray[np.bool_]]:
    """Jet version: the Newton iteration on values, then the implicit function theorem at the
    converged multiplier t (f(t; u) = 0  =>  dt = -f_u du / f_t), so x = a² u / (t + a²) gets
    the derivative of the converged closest point (exact to the iteration's convergence).

    With P, Q, R = t + a², f = P²Q²R² − a₀²u²Q²R² − a₁²v²P²R² − a₂²w²P²Q², so
    f_u du = −2(a₀²u Q²R² du + a₁²v P²R² dv + a₂²w P²Q² dw), and
    dx = a₀²/P du − a₀²u/P² dt (likewise y, z): written out on the derivative arrays (the fan
    of the hybrid method asks for ~300 points per frame, where jet arithmetic cost most)."""
    out_v, done, t_v = _closest_point_general_t(a, uvw.v)
    a2 = a * a
    uv = uvw.v
    u, v, w = uv[:, 0], uv[:, 1], uv[:, 2]
    du, dv, dw = uvw.d[:, 0], uvw.d[:, 1], uvw.d[:, 2]  # (n, k)
    P, Q, R = t_v + a2[0], t_v + a2[1], t_v + a2[2]
    P2, Q2, R2 = P * P, Q * Q, R * R
    a2u2, b2v2, c2w2 = a2[0] * u * u, a2[1] * v * v, a2[2] * w * w
    PQ, PR, QR, PQR = P * Q, P * R, Q * R, P * Q * R
    fp = 2.0 * (
        PQR * (QR + PR + PQ) - a2u2 * QR * (Q + R) - b2v2 * PR * (P + R) - c2w2 * PQ * (P + Q)
    )
    with np.errstate(all="ignore"):
        # dt = −f_u du / f_t
        cu = (2.0 * a2[0] * u * Q2 * R2 / fp)[:, None]
        cv = (2.0 * a2[1] * v * P2 * R2 / fp)[:, None]
        cw = (2.0 * a2[2] * w * P2 * Q2 / fp)[:, None]
        dt = cu * du + cv * dv + cw * dw
        d = np.empty_like(uvw.d)
        for i, (x, dx, T) in enumerate(((u, du, P), (v, dv, Q), (w, dw, R))):
            d[:, i] = (a2[i] / T)[:, None] * dx - (a2[i] * x / (T * T))[:, None] * dt
    out = Jet(out_v, np.where(done[:, None, None], d, np.nan))
    return out, done


def _closest_point_general_t(
    a: FloatArray, uvw: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray]:
    """The Newton iteration of findClosestPoint on values; also returns the final t."""
    if _COMPILED:
        n = len(uvw)
        out_c, done_c, t_c = np.empty((n, 3)), np.empty(n, dtype=bool), np.empty(n)
        _kernel("closest_point_general_lanes")(
            np.ascontiguousarray(a, dtype=np.float64),
            np.ascontiguousarray(uvw, dtype=np.float64),
            out_c,
            done_c,
            t_c,
        )
        return out_c, done_c, t_c
    a2 = a * a
    u, v, w = uvw[:, 0], uvw[:, 1], uvw[:, 2]
    a2u2, b2v2, c2w2 = a2[0] * u * u, a2[1] * v * v, a2[2] * w * w
    inside = (u / a[0]) ** 2 + (v / a[1]) ** 2 + (w / a[2]) ** 2 < 1.0
    t = where(inside, 0.0, a.max() * sqrt(u * u + v * v + w * w))
    out = full_like(uvw, np.nan)
    done = np.zeros(len(u), dtype=bool)
    for _ in range(64):
        P, Q, R = t + a2[0], t + a2[1], t + a2[2]
        P2, Q2, R2 = P * P, Q * Q, R * R
        f = P2 * Q2 * R2 - a2u2 * Q2 * R2 - b2v2 * P2 * R2 - c2w2 * P2 * Q2
        conv = (fabs(f) < 1e-09) & ~done
        if np.any(conv):
            out[conv, 0] = a2[0] * u[conv] / P[conv]
            out[conv, 1] = a2[1] * v[conv] / Q[conv]
            out[conv, 2] = a2[2] * w[conv] / R[conv]
            done |= conv
        if np.all(done):
            break
        PQ, PR, QR, PQR = P * Q, P * R, Q * R, P * Q * R
        fp = 2.0 * (
            PQR * (QR + PR + PQ) - a2u2 * QR * (Q + R) - b2v2 * PR * (P + R) - c2w2 * PQ * (P + Q)
        )
        with np.errstate(all="ignore"):
            t = where(done, t, t - f / fp)
    return out, done, t


# The ellipsoid's per-frame method is written as generators that ``yield`` the points whose
# general-case closest point (:func:`_closest_point_general`, a Newton iteration per row) they
# need and receive ``(points, converged)``: :func:`_drive` serves one frame, and
# :func:`ellipsoid_wrap` runs all frames in lock step, serving their requests in one batch.
_ClosestGen = Generator[Any, tuple[Any, NDArray[np.bool_]], Any]


def _drive(a: FloatArray, gen: _ClosestGen) -> Any:
    """Run a closest-point generator alone; return its value."""
    try:
        req = next(gen)
        while True:
            req = gen.send(_closest_point_general(a, req))
    except StopIteration as stop:
        return stop.value


def _find_closest_point_g(
    a: FloatArray, dims: FloatArray, uvw: Any, special_axis: int = -1
) -> _ClosestGen:
    """``WrapEllipsoid::findClosestPoint`` for one point (normalised units), as a generator."""
    if special_axis < 0:
        best = math.inf
        for i in range(3):
            if abs(uvw[i]) <= ROUNDOFF_ERROR:
                rs = float(sum(dims[j] for j in range(3) if j != i))
                if best > rs:
                    special_axis, best = i, rs
    if special_axis == 0:
        y, z = _closest_point_to_ellipse(a[1], a[2], uvw[1], uvw[2])
        return stack([uvw[0], y, z])
    if special_axis == 1:
        z, x = _closest_point_to_ellipse(a[2], a[0], uvw[2], uvw[0])
        return stack([x, uvw[1], z])
    if special_axis == 2:
        x, y = _closest_point_to_ellipse(a[0], a[1], uvw[0], uvw[1])
        return stack([x, y, uvw[2]])
    pts, _ = yield uvw[None, :]
    return pts[0]


def _find_closest_point(a: FloatArray, dims: FloatArray, uvw: Any, special_axis: int = -1) -> Any:
    """``WrapEllipsoid::findClosestPoint`` for one point (normalised units)."""
    return _drive(a, _find_closest_point_g(a, dims, uvw, special_axis))


def _find_closest_points_fan_g(a: FloatArray, dims: FloatArray, pts: Any) -> _ClosestGen:
    """findClosestPoint (specialCaseAxis = -1) for many points; general case vectorised."""
    near = fabs(pts) <= ROUNDOFF_ERROR
    out, _ = yield pts
    for k in np.flatnonzero(near.any(axis=1)):
        out[k] = yield from _find_closest_point_g(a, dims, pts[k])
    return out


def _find_closest_points_fan(a: FloatArray, dims: FloatArray, pts: Any) -> Any:
    """findClosestPoint (specialCaseAxis = -1) for many points; general case vectorised."""
    return _drive(a, _find_closest_points_fan_g(a, dims, pts))


def _normalize3(v: Any) -> Any:
    n = norm(v)
    return v / n if value(n) > 0.0 else v * 0.0


def _tangent_residuals(r1: Any, d1: Any, p1: Any, m: Any, a: Any, vs: Any, vs4: Any) -> Any:
    nr1 = 2.0 * (r1 - m) / (a * a)
    return stack(
        [
            vs @ r1 + vs4,
            sum_of(((r1 - m) / a) ** 2) - 1.0,
            nr1 @ r1 + d1,
            nr1 @ p1 + d1,
        ]
    )


def _calc_tangent_point(
    p1e: Any, r1: Any, p1: Any, m: FloatArray, a: FloatArray, vs: Any, vs4: Any
) -> Any:
    """``WrapEllipsoid::calcTangentPoint``: damped Gauss-Newton for the tangent point.

    With jets, the iteration runs on values and the derivative comes from the implicit
    function theorem applied to its four equations at the point it returns (see
    :func:`_tangent_point_jet`).
    """
    if abs(p1e) < 0.0001:
        return copy_of(p1)
    if not _UNROLL_TANGENT_ITERATION and any(isinstance(x, Jet) for x in (r1, p1, vs, vs4)):
        return _tangent_point_jet(p1e, r1, p1, m, a, vs, vs4)
    r1 = copy_of(r1)
    alpha = 0.01
    nr1 = 2.0 * (r1 - m) / (a * a)
    d1 = -(nr1 @ r1)
    ee = _tangent_residuals(r1, d1, p1, m, a, vs, vs4)
    ssqo = ssq = float(value(ee @ ee))
    nit = 0
    a2 = a * a
    p1m = _normalize3(p1 - m)
    diag_ix = (np.arange(4), np.arange(4))
    while ssq > _ELLIPSOID_TINY and nit < 50:
        nit += 1
        dedth = zeros_like_jet((4, 4), r1)
        dedth[:3, 0] = vs
        dedth[:3, 1] = 2.0 * (r1 - m) / a2
        dedth[:3, 2] = 2.0 * (2.0 * r1 - m) / a2
        dedth[:3, 3] = 2.0 * p1 / a2
        dedth[3] = (0.0, 0.0, 1.0, 1.0)
        pcos = _normalize3(p1 - r1) @ p1m
        dd = 1.0 - pcos**100 if pcos > 0.1 else 1.0
        v = -(dedth @ ee)
        dedth2 = dedth @ dedth.T
        diag = dedth2[diag_ix]
        vt: Any = np.zeros(4)
        nit2 = 0
        while ssq >= ssqo and nit2 < 1000:
            dedth2[diag_ix] = diag * (1.0 + alpha)
            vt = dd * (inv(dedth2) @ v) / 16.0
            r1 += vt[:3]
            d1 += vt[3]
            ee = _tangent_residuals(r1, d1, p1, m, a, vs, vs4)
            ssqo = ssq
            ssq = float(value(ee @ ee))
            alpha *= 4.0
            nit2 += 1
        alpha /= 8.0
        fakt = 0.5
        nit2 = 0
        while ssq <= ssqo and nit2 < 1000:
            fakt *= 2.0
            r1 += vt[:3] * fakt
            d1 += vt[3] * fakt
            ee = _tangent_residuals(r1, d1, p1, m, a, vs, vs4)
            ssqo = ssq
            ssq = float(value(ee @ ee))
            nit2 += 1
        r1 -= vt[:3] * fakt
        d1 -= vt[3] * fakt
        ee = _tangent_residuals(r1, d1, p1, m, a, vs, vs4)
        ssq = ssqo = float(value(ee @ ee))
    return r1


def _promote(x: Any, k: int | None) -> Any:
    """x as a jet of width k (zero derivative) when k is given, else x itself."""
    if k is None or isinstance(x, Jet):
        return x
    xv = np.asarray(x, dtype=np.float64)
    return Jet(xv, np.zeros((*xv.shape, k)))


def _tangent_residuals_batch(r1: Any, d1: Any, p1: Any, m: Any, a: Any, vs: Any, vs4: Any) -> Any:
    """:func:`_tangent_residuals` for rows of lanes: (n, 3) points, (n,) d1 and vs4 -> (n, 4)."""
    nr1 = 2.0 * (r1 - m) / (a * a)
    return stack(
        [
            sum_of(vs * r1, axis=-1) + vs4,
            sum_of(((r1 - m) / a) ** 2, axis=-1) - 1.0,
            sum_of(nr1 * r1, axis=-1) + d1,
            sum_of(nr1 * p1, axis=-1) + d1,
        ],
        axis=-1,
    )


def _ssq(ee: Any) -> FloatArray:
    ev = value(ee)
    return np.asarray(np.sum(ev * ev, axis=-1), dtype=np.float64)


def _normalize_rows(v: Any) -> Any:
    """Rows of v normalised (:func:`_normalize3` per row: zero rows stay zero)."""
    n = norm(v, axis=-1)
    pos = value(n) > 0.0
    return where(pos[:, None], v / where(pos, n, 1.0)[:, None], v * 0.0)


#: Run the tangent-point iterations and findClosestPoint's Newton iteration in the compiled
#: kernels (:mod:`._ellipsoid_kernel`); False: in numpy (jets), as below (the same steps; for
#: the tests).
_COMPILED = True
#: With :data:`_COMPILED`: the hybrid method's fan in one compiled pass (:func:`_fan_compiled`);
#: False: its numpy steps around the closest-point kernel (the same numbers; for the tests).
_FAN_COMPILED = True
#: With :data:`_COMPILED`: the kernels as C from the compiled-function cache when it has them
#: (:func:`._native.ellipsoid_kernels`: the same operations, the same bits, no Numba import);
#: else, or False (for the tests), the Numba kernels.
_NATIVE = True


def _kernel(name: str) -> Any:
    """The compiled kernel ``name`` of :mod:`._ellipsoid_kernel`: C from the cache, else
    (or without :data:`_NATIVE`) Numba's."""
    from musclesolve.model.wrapping._native import ellipsoid_kernel

    return ellipsoid_kernel(name, _NATIVE)


def _tangent_points_compiled(
    r1: Any, p1: Any, m: FloatArray, a: FloatArray, vs: Any, vs4: Any, k: int | None
) -> Any:
    """The lanes of :func:`_calc_tangent_points` in the compiled kernel (values, and the
    derivatives along k directions when k is given)."""
    n = len(value(r1))
    kk = 0 if k is None else k

    def split(x: Any, shape: tuple[int, ...]) -> tuple[FloatArray, FloatArray]:
        # writable C-contiguous copies (the kernels' one signature; r1's are written)
        if isinstance(x, Jet):
            return np.array(x.v, np.float64, order="C"), np.array(x.d, np.float64, order="C")
        return np.array(x, np.float64, order="C"), np.zeros((*shape, kk))

    (rv, rd), (pv, pd), (wv, wd) = (split(x, (n, 3)) for x in (r1, p1, vs))
    w4v, w4d = split(vs4, (n,))
    _kernel("tangent_points_lanes")(
        pv, pd, rv, rd, wv, wd, w4v, w4d, np.array(m, dtype=np.float64), np.array(a, np.float64)
    )
    return rv if k is None else Jet(rv, rd)


def _calc_tangent_points(
    p1e: Any, r1: Any, p1: Any, m: FloatArray, a: FloatArray, vs: Any, vs4: Any
) -> Any:
    """:func:`_calc_tangent_point` for many independent problems ("lanes") at once.

    ``p1e`` (n,), ``r1``, ``p1``, ``vs`` (n, 3), ``vs4`` (n,), values or jets; ``m``, ``a``
    (3,) shared. Every lane runs OpenSim's damped Gauss-Newton iteration exactly as the scalar
    version does (same steps, same stopping tests, its own ``alpha``, iteration counts and
    line-search factors): the nested loops run in lock step, each lane taking part only while
    its own loop condition holds.
    """
    xs = (p1e, r1, p1, vs, vs4)
    k = width(*xs) if any(isinstance(x, Jet) for x in xs) else None
    if k is not None and not _UNROLL_TANGENT_ITERATION:
        return stack(
            [_calc_tangent_point(p1e[i], r1[i], p1[i], m, a, vs[i], vs4[i]) for i in range(len(r1))]
        )
    p1e, r1, p1, vs, vs4 = (_promote(x, k) for x in xs)
    out = copy_of(r1)
    skip = np.abs(value(p1e)) < 0.0001
    if np.any(skip):
        out[skip] = p1[skip]
    lanes = np.flatnonzero(~skip)
    if lanes.size == 0:
        return out
    r1, p1, vs, vs4 = r1[lanes], p1[lanes], vs[lanes], vs4[lanes]
    if _COMPILED:
        out[lanes] = _tangent_points_compiled(r1, p1, m, a, vs, vs4, k)
        return out
    nl = lanes.size
    a2 = a * a
    alpha = np.full(nl, 0.01)
    nr1 = 2.0 * (r1 - m) / a2
    d1 = -sum_of(nr1 * r1, axis=-1)
    ee = _tangent_residuals_batch(r1, d1, p1, m, a, vs, vs4)
    ssq = _ssq(ee)
    ssqo = ssq.copy()
    nit = np.zeros(nl, dtype=np.int64)
    p1m = _normalize_rows(p1 - m)
    diag_ix = (slice(None), np.arange(4), np.arange(4))
    row3 = np.array([0.0, 0.0, 1.0, 1.0])

    def step(ii: NDArray[np.intp], dr: Any, dd1: Any) -> None:
        # r1 += dr; d1 += dd1; re-evaluate the residuals (lanes ii)
        r1i = r1[ii] + dr
        d1i = d1[ii] + dd1
        r1[ii] = r1i
        d1[ii] = d1i
        e = _tangent_residuals_batch(r1i, d1i, p1[ii], m, a, vs[ii], vs4[ii])
        ee[ii] = e
        ssqo[ii] = ssq[ii]
        ssq[ii] = _ssq(e)

    with np.errstate(all="ignore"):
        outer = (ssq > _ELLIPSOID_TINY) & (nit < 50)
        while np.any(outer):
            o = np.flatnonzero(outer)
            nit[o] += 1
            r1o, p1o = r1[o], p1[o]
            cols = [vs[o], 2.0 * (r1o - m) / a2, 2.0 * (2.0 * r1o - m) / a2, 2.0 * p1o / a2]
            top = stack(cols, axis=-1)  # (no, 3, 4)
            dedth = concat([top, _promote(np.broadcast_to(row3, (o.size, 1, 4)), k)], axis=1)
            pcos = sum_of(_normalize_rows(p1o - r1o) * p1m[o], axis=-1)
            dd = where(value(pcos) > 0.1, 1.0 - pcos**100, 1.0)
            eeo = ee[o]
            v = -sum_of(dedth * eeo[:, None, :], axis=-1)
            dedth2 = sum_of(dedth[:, :, None, :] * dedth[:, None, :, :], axis=-1)
            diag = dedth2[diag_ix]
            vt = full_like(_promote(np.zeros((o.size, 4)), k), 0.0)
            nit2 = np.zeros(o.size, dtype=np.int64)
            c = (ssq[o] >= ssqo[o]) & (nit2 < 1000)
            while np.any(c):
                ic = np.flatnonzero(c)
                ii = o[ic]
                m2 = dedth2[ic]
                m2[diag_ix] = diag[ic] * (1.0 + alpha[ii])[:, None]
                vti = dd[ic][:, None] * sum_of(inv(m2) * v[ic][:, None, :], axis=-1) / 16.0
                vt[ic] = vti
                step(ii, vti[:, :3], vti[:, 3])
                alpha[ii] *= 4.0
                nit2[ic] += 1
                c = (ssq[o] >= ssqo[o]) & (nit2 < 1000)
            alpha[o] /= 8.0
            fakt = np.full(o.size, 0.5)
            nit2 = np.zeros(o.size, dtype=np.int64)
            c = (ssq[o] <= ssqo[o]) & (nit2 < 1000)
            while np.any(c):
                ic = np.flatnonzero(c)
                ii = o[ic]
                fakt[ic] *= 2.0
                f = fakt[ic]
                step(ii, vt[ic][:, :3] * f[:, None], vt[ic][:, 3] * f)
                nit2[ic] += 1
                c = (ssq[o] <= ssqo[o]) & (nit2 < 1000)
            r1o = r1[o] - vt[:, :3] * fakt[:, None]
            d1o = d1[o] - vt[:, 3] * fakt
            r1[o] = r1o
            d1[o] = d1o
            e = _tangent_residuals_batch(r1o, d1o, p1[o], m, a, vs[o], vs4[o])
            ee[o] = e
            ssq[o] = _ssq(e)
            ssqo[o] = ssq[o]
            outer = (ssq > _ELLIPSOID_TINY) & (nit < 50)
    out[lanes] = r1
    return out


def _tangent_point_jet(
    p1e: Any, r1: Any, p1: Any, m: FloatArray, a: FloatArray, vs: Any, vs4: Any
) -> Any:
    """Tangent point with its derivative: F(x; y) = 0 for x = (r1, d1) (plane, surface,
    tangent plane through r1 and through p1), dx = -F_x⁻¹ F_y dy at the iteration's result.

    OpenSim stops at a squared residual below 1e-8 (scaled units); F is not exactly 0 there,
    so this is the derivative of the exact tangent point, not of the truncated iteration: on
    arm26's BIClong the moment arm differs from central differences of OpenSim's length by up
    to 1.4e-8 m (unrolling the iteration with jets instead gives 1.4e-10 m, the differences'
    own noise, at twice the cost).
    """
    r1v = _calc_tangent_point(value(p1e), value(r1), value(p1), m, value(a), value(vs), value(vs4))
    nr1 = 2.0 * (r1v - m) / (a * a)
    d1v = -float(nr1 @ r1v)
    k = width(r1, p1, vs, vs4)
    # x as a jet along 4 extra directions, the inputs along the first k
    xj = Jet(np.append(r1v, d1v), np.hstack([np.zeros((4, k)), np.eye(4)]))

    def ext(y: Any) -> Any:
        if not isinstance(y, Jet):
            return y
        return Jet(y.v, np.concatenate([y.d, np.zeros((*y.v.shape, 4))], axis=-1))

    ee = _tangent_residuals(xj[:3], xj[3], ext(p1), m, a, ext(vs), ext(vs4))
    fy, fx = ee.d[:, :k], ee.d[:, k:]
    dx = -np.linalg.solve(fx, fy)
    return Jet(r1v, dx[:3])


def _clip_unit(x: Any) -> Any:
    return where(x > 1.0, 1.0, where(x < -1.0, -1.0, x))


def _section_centre(m: FloatArray, a: FloatArray, vs: Any, vs4: Any) -> Any:
    """Centre of the ellipse in which the plane ``vs . x + vs4 = 0`` cuts the ellipsoid
    ``sum(((x - m) / a)**2) = 1`` (rows of ``vs``, ``vs4`` allowed): ``m + t a² vs`` with ``t``
    putting it in the plane (the point of the plane where the ellipsoid's gradient is along
    ``vs``). It lies inside the ellipsoid whenever the plane cuts it, so every ray in the plane
    from it meets the section exactly once."""
    a2 = a * a
    t = (-sum_of(vs * m, axis=-1) - vs4) / sum_of(vs * vs * a2, axis=-1)
    if np.ndim(value(vs4)) == 0:
        return m + t * (a2 * vs)
    return m + t[:, None] * (a2 * vs)


def _distance_on_ellipsoid(
    r1: Any,
    r2: Any,
    m: FloatArray,
    a: FloatArray,
    vs: Any,
    vs4: Any,
    far_side: bool,
    factor: float,
    from_centre: bool = False,
) -> tuple[Any, int, Any, Any]:
    """``WrapEllipsoid::CalcDistanceOnEllipsoid``: polyline on the plane section (normalised).

    Returns ``(length, n_points, second point, second-to-last point)``.

    OpenSim casts the polyline's rays from ``a0``, where the plane meets the coordinate axis
    closest to its normal. When the plane cuts the ellipsoid away from that axis, ``a0`` lies
    outside the ellipsoid and rays between the tangent points can miss it: OpenSim's
    ``sqrt`` of a negative discriminant gives a NaN wrap length (seen with the far-side polyline
    of a quadrant-constrained ellipsoid, e.g. dimensions (0.03, 0.02, 0.025), quadrant "-y";
    OpenSim 4.6 returns NaN there, tools/ellipsoid_far_side_reference.py). Only then
    (``from_centre``) the rays start at the section's centre (:func:`_section_centre`), from
    which every ray meets the section once: the same polyline construction on the same plane
    section, finite; elsewhere OpenSim's number is kept.
    """
    desired = 0.001
    chord = norm(r1 - r2) / factor
    if chord < desired:
        return chord * factor, 2, r2, r1
    n_seg = int(float(value(chord)) / desired)
    n_seg = min(n_seg, 499)
    imax = int(np.argmax(np.abs(value(vs))))  # first index of the largest |vs| (strict >)
    u = np.zeros(3)
    u[imax] = 1.0
    if from_centre:
        a0 = _section_centre(m, a, vs, vs4)
    else:
        mu = (-(vs @ m) - vs4) / (vs @ u)
        a0 = m + mu * u
    ar1 = _normalize3(r1 - a0)
    ar2 = _normalize3(r2 - a0)
    phi0 = acos(_clip_unit(ar1 @ ar2))
    dphi = -(2 * math.pi - phi0) / n_seg if far_side else phi0 / n_seg
    vsz = _normalize3(cross(ar1, ar2))
    vsy = cross(vsz, ar1)
    phi = np.arange(1, n_seg) * dphi
    rr = cos(phi)[:, None] * ar1 + sin(phi)[:, None] * vsy
    f1 = rr / a
    f2 = (a0 - m) / a
    aa = sum_of(f1 * f1, axis=1)
    bb = 2.0 * (f1 @ f2)
    cc = f2 @ f2 - 1.0
    with np.errstate(invalid="ignore"):  # a ray missing the ellipsoid: redone from the centre
        mu3 = (-bb + sqrt(bb * bb - 4.0 * aa * cc)) / (2.0 * aa)
    interior = a0 + mu3[:, None] * rr
    pts = concat([r1[None, :], interior, r2[None, :]])
    length = sum_of(norm(pts[1:] - pts[:-1], axis=1))
    if not from_centre and not np.isfinite(value(length)):
        return _distance_on_ellipsoid(r1, r2, m, a, vs, vs4, far_side, factor, from_centre=True)
    return length, len(pts), pts[1], pts[-2]


def _ellipsoid_plane_g(ell: WrapEllipsoid, method: str, point1: Any, point2: Any) -> _ClosestGen:
    """``WrapEllipsoid::wrapLine`` for one frame up to the wrapping plane: a final
    ``(status, r1, r2, surface length)`` when it does not wrap, else an
    :class:`_EllipsoidPlane` (a generator: see :func:`_drive`)."""
    dims = np.asarray(ell.dimensions, dtype=np.float64)
    axis, sign = ell.wrap_axis, ell.wrap_sign
    factor = 3.0 / float(dims.sum())
    p1 = point1 * factor
    p2 = point2 * factor
    m = np.zeros(3)
    a = dims * factor
    p1e = sum_of(((p1 - m) / a) ** 2) - 1.0
    p2e = sum_of(((p2 - m) / a) ** 2) - 1.0
    if p1e < -0.0001 or p2e < -0.0001:
        return INSIDE_RADIUS, point1, point2, 0.0
    p1p2 = p1 - p2
    ppm = float(value(_normalize3(p1 - m) @ _normalize3(p2 - m))) - 1.0
    if abs(ppm) < 0.0001:
        return NO_WRAP, point1, point2, 0.0
    f1 = p1p2 / a
    f2 = (p2 - m) / a
    aa = f1 @ f1
    bb = 2.0 * (f1 @ f2)
    cc = f2 @ f2 - 1.0
    disc = bb * bb - 4.0 * aa * cc
    if disc < 0.0:
        return NO_WRAP, point1, point2, 0.0
    l1 = (-bb + sqrt(disc)) / (2.0 * aa)
    l2 = (-bb - sqrt(disc)) / (2.0 * aa)
    if not (0.0 < l1 < 1.0) or not (0.0 < l2 < 1.0):
        return NO_WRAP, point1, point2, 0.0
    r1 = p2 + l1 * p1p2
    r2 = p2 + l2 * p1p2
    r1r2 = r2 - r1

    # ---- wrapping plane: Frans technique and fan ----
    mu = fabs(_normalize3(p1p2))
    with np.errstate(divide="ignore", invalid="ignore"):
        tpar = (m - r1) / r1r2
        t_sv = [r1 + tpar[i] * r1r2 for i in range(3)]
        # OpenSim computes t_c1[i] = findClosestPoint(t_sv[i], axis i) for all three axes but
        # only reads t_c1[best]: that one alone is computed (below)
    best = 0
    for i in (1, 2):
        if mu[i] > mu[best]:
            best = i
    c1: Any = np.zeros(3)
    sv: Any = np.zeros(3)
    fan_weight: Any = -math.inf
    mub = mu[best]
    if method in ("hybrid", "axial"):
        if method == "hybrid" and mub > _MU_BLEND_MIN:
            tb = tpar[best]
            s_: Any = 1.0
            if tb < 0.0 or tb > 1.0:
                s_ = 0.0
            elif tb < _SV_BOUNDARY_BLEND:
                s_ = tb / _SV_BOUNDARY_BLEND
            elif tb > 1.0 - _SV_BOUNDARY_BLEND:
                s_ = (1.0 - tb) / _SV_BOUNDARY_BLEND
            if s_ < 1.0:
                mub = _MU_BLEND_MIN + s_ * (mub - _MU_BLEND_MIN)
        if method == "axial" or mub > _MU_BLEND_MIN:
            with np.errstate(divide="ignore", invalid="ignore"):
                c1 = yield from _find_closest_point_g(a, dims, t_sv[best], best)
            sv = copy_of(t_sv[best])
        if method == "hybrid" and mub < _MU_BLEND_MAX:
            mid = r1 + 0.5 * r1r2
            tt = np.arange(1, _NUM_FAN_SAMPLES - 1) / _NUM_FAN_SAMPLES
            svs = r1[None, :] + tt[:, None] * r1r2[None, :]
            cps = yield from _find_closest_points_fan_g(a, dims, svs)
            blades = cps - svs
            nb = norm(blades, axis=1, keepdims=True)
            pos = value(nb) > 0.0
            blades = where(pos, blades / where(pos, nb, 1.0), 0.0)
            v_acc = np.zeros(3)
            for bl in value(blades):  # sequential sum, as OpenSim
                v_acc += bl
            v_sum: Any = v_acc
            if isinstance(blades, Jet):
                v_sum = Jet(v_acc, blades.d.sum(axis=0))
            v_sum = _normalize3(v_sum)
            fan_c1 = mid + v_sum
            if mub <= _MU_BLEND_MIN:
                c1 = yield from _find_closest_point_g(a, dims, fan_c1)
                sv = mid
                fan_weight = 1.0
            else:
                tb = (mub - _MU_BLEND_MIN) / (_MU_BLEND_MAX - _MU_BLEND_MIN)
                c1_fan = yield from _find_closest_point_g(a, dims, fan_c1)
                c1_mix = tb * c1 + (1.0 - tb) * c1_fan
                sv = tb * sv + (1.0 - tb) * mid
                c1 = yield from _find_closest_point_g(a, dims, c1_mix)
                fan_weight = 1.0 - tb
    else:  # midpoint
        sv = r1 + 0.5 * (r2 - r1)
        c1 = yield from _find_closest_point_g(a, dims, sv)

    use_c1 = True
    if method == "axial":
        use_c1 = bool(0.0 < float(value(tpar[best])) < 1.0)
    if use_c1:
        r1 = copy_of(c1)
        r2 = copy_of(c1)

    if sign != 0:
        dist = c1[axis] - m[axis]
        if (1 if dist >= 0.0 else -1) != sign:
            orig = copy_of(c1)
            c1 = copy_of(c1)
            c1[axis] = -c1[axis]
            r1 = copy_of(c1)
            r2 = copy_of(c1)
            # OpenSim tests EQUAL_WITHIN_ERROR(fanWeight, -Infinity) here to fill in a fan
            # weight for the pure-Frans case; |-inf - -inf| is NaN, so that test is never true
            # and the weight stays -inf (no blending). Reproduced as is.
            fan_weight = min(fan_weight, 1.0)
            if fan_weight > 0.0:
                bis = (orig[axis] + c1[axis]) / 2.0
                c1[axis] = c1[axis] + fan_weight * (bis - c1[axis])
                c1 = yield from _find_closest_point_g(a, dims, copy_of(c1))

    p1c1 = p1 - c1
    vs = _normalize3(cross(p1p2, p1c1))
    vs4 = -(vs @ c1)
    return _EllipsoidPlane(factor, m, a, p1, p2, p1e, p2e, r1, r2, vs, vs4)


@dataclass
class _EllipsoidPlane:
    """State of ``WrapEllipsoid::wrapLine`` for one frame once the wrapping plane is known
    (normalised units): the inputs of the two tangent-point iterations."""

    factor: float
    m: FloatArray
    a: FloatArray
    p1: Any
    p2: Any
    p1e: Any
    p2e: Any
    r1: Any
    r2: Any
    vs: Any
    vs4: Any


def _ellipsoid_one(
    ell: WrapEllipsoid, method: str, point1: Any, point2: Any
) -> tuple[int, Any, Any, Any]:
    """``WrapEllipsoid::wrapLine`` for one frame. Returns (status, r1, r2, surface length).

    The one-frame statement of the method (scalar tangent-point iteration and polyline);
    :func:`ellipsoid_wrap` batches it over frames and the tests check it against this."""
    dims = np.asarray(ell.dimensions, dtype=np.float64)
    st = _drive(dims * (3.0 / float(dims.sum())), _ellipsoid_plane_g(ell, method, point1, point2))
    if not isinstance(st, _EllipsoidPlane):
        return st
    r1 = _calc_tangent_point(st.p1e, st.r1, st.p1, st.m, st.a, st.vs, st.vs4)
    r2 = _calc_tangent_point(st.p2e, st.r2, st.p2, st.m, st.a, st.vs, st.vs4)
    return _ellipsoid_finish(ell, st, r1, r2)


def _ellipsoid_finish(
    ell: WrapEllipsoid, st: _EllipsoidPlane, r1: Any, r2: Any
) -> tuple[int, Any, Any, Any]:
    """End of ``WrapEllipsoid::wrapLine`` from the tangent points (one frame)."""
    sign = ell.wrap_sign
    factor, m, a, p1, p2, vs, vs4 = st.factor, st.m, st.a, st.p1, st.p2, st.vs, st.vs4
    far_side = False
    length, n_pts, w1, w2 = _distance_on_ellipsoid(r1, r2, m, a, vs, vs4, far_side, factor)
    if sign != 0 and n_pts > 2:
        r1p1 = _normalize3(p1 - r1)
        r1w1 = _normalize3(w1 - r1)
        r2p2 = _normalize3(p2 - r2)
        r2w2 = _normalize3(w2 - r2)
        if r1p1 @ r1w1 > 0.0 or r2p2 @ r2w2 > 0.0:
            far_side = True
            length = _distance_on_ellipsoid(r1, r2, m, a, vs, vs4, far_side, factor)[0]
    return MANDATORY_WRAP, r1 / factor, r2 / factor, length / factor


def _closest_point_to_ellipse_rows(a: float, b: float, u: Any, v: Any) -> tuple[Any, Any, Any]:
    """:func:`_closest_point_to_ellipse` for rows ((n,) u, v), general case only: returns
    ``(x, y, special)``, ``special`` marking rows near an axis (their x, y are not valid)."""
    a2, b2 = a * a, b * b
    a2u2, b2v2 = a2 * u * u, b2 * v * v
    special = (np.abs(value(u)) <= ROUNDOFF_ERROR) | (np.abs(value(v)) <= ROUNDOFF_ERROR)
    inside = value((u / a) ** 2 + (v / b) ** 2) < 1.0
    t = where(inside, 0.0, max(a, b) * sqrt(u * u + v * v))
    pp = full_like(t, 0.0)
    qq = full_like(t, 0.0)
    running = np.ones(len(special), dtype=bool)
    for _ in range(64):
        idx = np.flatnonzero(running)
        if idx.size == 0:
            break
        ti, a2u2i, b2v2i = t[idx], a2u2[idx], b2v2[idx]
        ppi = ti + a2
        qqi = ti + b2
        pp[idx] = ppi
        qq[idx] = qqi
        p2, q2 = ppi * ppi, qqi * qqi
        f = p2 * q2 - a2u2i * q2 - b2v2i * p2
        fp = 2.0 * (ppi * qqi * (ppi + qqi) - a2u2i * qqi - b2v2i * ppi)
        stop = (np.abs(value(f)) < 1e-09) | (value(fp) == 0.0)
        go = np.flatnonzero(~stop)
        t[idx[go]] = ti[go] - f[go] / fp[go]
        running[idx[stop]] = False
    return a2 * u / pp, b2 * v / qq, special


def _near_axis(x: Any) -> NDArray[np.bool_]:
    """Rows of points with a coordinate within round-off of 0 (findClosestPoint's special
    cases, left to the one-frame code)."""
    return np.asarray(np.any(np.abs(value(x)) <= ROUNDOFF_ERROR, axis=-1))


@dataclass
class _EllipsoidPlanes:
    """:class:`_EllipsoidPlane` for several frames (rows), ``frames`` their indices."""

    frames: NDArray[np.intp]
    p1: Any
    p2: Any
    p1e: Any
    p2e: Any
    r1: Any
    r2: Any
    vs: Any
    vs4: Any

    @staticmethod
    def stack(frames: Sequence[int], sts: Sequence[_EllipsoidPlane]) -> _EllipsoidPlanes:
        return _EllipsoidPlanes(
            np.asarray(frames, dtype=np.intp),
            *(
                stack([getattr(st, f) for st in sts])
                for f in ("p1", "p2", "p1e", "p2e", "r1", "r2", "vs", "vs4")
            ),
        )

    def take(self, rows: NDArray[np.intp]) -> _EllipsoidPlanes:
        return _EllipsoidPlanes(
            self.frames[rows],
            *(getattr(self, f)[rows] for f in ("p1", "p2", "p1e", "p2e", "r1", "r2", "vs", "vs4")),
        )

    @staticmethod
    def concat(parts: Sequence[_EllipsoidPlanes]) -> _EllipsoidPlanes:
        fields = ("frames", "p1", "p2", "p1e", "p2e", "r1", "r2", "vs", "vs4")
        return _EllipsoidPlanes(*(concat([getattr(p, f) for p in parts]) for f in fields))


def _fan_blades(
    cps: FloatArray, flat: FloatArray, jet: bool
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray]:
    """The fan's unit blades (closest point − sample point, zero where they coincide or the
    closest point did not converge), as the jets compute their values when ``jet`` (times the
    reciprocal of the norm) else as numpy does (divided by the norm); also where the blade is
    nonzero and its norm."""
    b = cps - flat
    n = np.sqrt(np.sum(b * b, axis=1, keepdims=True))
    pos = n > 0.0
    safe = np.where(pos, n, 1.0)
    unit = b * (1.0 / safe) if jet else b / safe
    return np.where(pos, unit, 0.0), pos, n


def _fan_sum_jet(
    a: FloatArray,
    flat: FloatArray,
    t: FloatArray,
    blades: FloatArray,
    pos: NDArray[np.bool_],
    nb: FloatArray,
    tt: FloatArray,
    r1: Any,
    r1r2: Any,
    total: FloatArray,
) -> Jet:
    """The sum of the fan's unit blades (value ``total``) with its derivative.

    Sample j is x_j = r1 + tt_j (r2 − r1); its blade b_j = c(x_j) − x_j, c the closest point
    (:func:`_closest_point_general_jet`: dc = (diag(a²/T) − g hᵀ) dx with T = t + a²,
    g = a² x / T², h = 2 (a₀²u Q²R², a₁²v P²R², a₂²w P²Q²) / f_t), and the unit blade
    u_j = b_j / |b_j| has du = (I − u uᵀ) db / |b|: du_j = J_j dx_j with a 3 × 3 J_j per
    sample. So d(Σ u_j) = (Σ J_j) dr1 + (Σ tt_j J_j) d(r2 − r1): the k directions enter
    through two 3 × 3 matrices per frame (summed over the samples in the compiled kernel
    :func:`~musclesolve.model.wrapping._ellipsoid_kernel.fan_jacobian_sums`) instead of a
    (samples, 3, k) jet per step. The one-frame method (:func:`_ellipsoid_one`) keeps the
    jets; the tests compare the two."""
    nf = total.shape[0]
    with np.errstate(all="ignore"):
        inv = np.where(pos[:, 0], 1.0 / np.where(pos[:, 0], nb[:, 0], 1.0), 0.0)
    sums = np.empty((nf, 2, 3, 3))
    _kernel("fan_jacobian_sums")(
        np.ascontiguousarray(a, dtype=np.float64),
        np.ascontiguousarray(flat),
        np.ascontiguousarray(t),
        np.ascontiguousarray(blades),
        inv,
        np.ascontiguousarray(tt, dtype=np.float64),
        sums,
    )
    S0, S1 = sums[:, 0], sums[:, 1]
    k = (r1 if isinstance(r1, Jet) else r1r2).d.shape[-1]
    d1 = r1.d if isinstance(r1, Jet) else np.zeros((nf, 3, k))
    d12 = r1r2.d if isinstance(r1r2, Jet) else np.zeros((nf, 3, k))
    d = np.einsum("fij,fjk->fik", S0, d1) + np.einsum("fij,fjk->fik", S1, d12)
    return Jet(total, d)


def _fan_compiled(
    a: FloatArray,
    r1: Any,
    r1r2: Any,
    tt: FloatArray,
    jet: bool,
    redo: NDArray[np.bool_],
    fi: NDArray[np.intp],
) -> Any:
    """The fan's sum of unit blades of the frames ``fi`` (rows of ``r1``, ``r1r2``) in one
    compiled pass (:func:`~musclesolve.model.wrapping._ellipsoid_kernel.fan_lanes`: the
    samples, their closest points, blades and sequential sum, and with ``jet`` the two
    Jacobian sums of :func:`_fan_sum_jet`), the same numbers as the numpy steps it replaces;
    marks in ``redo[fi]`` the frames with a sample near an axis."""
    nf = len(fi)
    v_acc = np.empty((nf, 3))
    near = np.empty(nf, dtype=bool)
    sums = np.empty((nf, 2, 3, 3) if jet else (0, 2, 3, 3))
    _kernel("fan_lanes")(
        np.ascontiguousarray(a, dtype=np.float64),
        np.ascontiguousarray(value(r1), dtype=np.float64),
        np.ascontiguousarray(value(r1r2), dtype=np.float64),
        np.ascontiguousarray(tt, dtype=np.float64),
        float(ROUNDOFF_ERROR),
        bool(jet),
        v_acc,
        near,
        sums,
    )
    redo[fi] |= near
    if not jet:
        return v_acc
    k = (r1 if isinstance(r1, Jet) else r1r2).d.shape[-1]
    d1 = r1.d if isinstance(r1, Jet) else np.zeros((nf, 3, k))
    d12 = r1r2.d if isinstance(r1r2, Jet) else np.zeros((nf, 3, k))
    S0, S1 = sums[:, 0], sums[:, 1]
    d = np.einsum("fij,fjk->fik", S0, d1) + np.einsum("fij,fjk->fik", S1, d12)
    return Jet(v_acc, d)


def _ellipsoid_planes(
    ell: WrapEllipsoid, method: str, point1: Any, point2: Any
) -> tuple[NDArray[np.int64], NDArray[np.bool_], Any]:
    """:func:`_ellipsoid_plane_g` for rows of frames ((n, 3) points, values or jets).

    Returns ``(status, redo, planes)``: ``status`` INSIDE_RADIUS / NO_WRAP where wrapLine stops
    early, else -1; ``redo`` rows that meet one of findClosestPoint's special cases (a
    coordinate within round-off of 0), to be done by the one-frame code; ``planes`` an
    :class:`_EllipsoidPlanes` of the other rows with status -1 (row indices in ``frames``).
    Every row computes what :func:`_ellipsoid_plane_g` computes for it.
    """
    n = len(point1)
    rows = np.arange(n)
    dims = np.asarray(ell.dimensions, dtype=np.float64)
    axis, sign = ell.wrap_axis, ell.wrap_sign
    factor = 3.0 / float(dims.sum())
    p1 = point1 * factor
    p2 = point2 * factor
    m = np.zeros(3)
    a = dims * factor
    status = np.full(n, -1, dtype=np.int64)
    redo = np.zeros(n, dtype=bool)
    p1e = sum_of(((p1 - m) / a) ** 2, axis=-1) - 1.0
    p2e = sum_of(((p2 - m) / a) ** 2, axis=-1) - 1.0
    status[(value(p1e) < -0.0001) | (value(p2e) < -0.0001)] = INSIDE_RADIUS
    p1p2 = p1 - p2
    ppm = np.sum(value(_normalize_rows(p1 - m)) * value(_normalize_rows(p2 - m)), axis=-1) - 1.0
    status[(status < 0) & (np.abs(ppm) < 0.0001)] = NO_WRAP
    f1 = p1p2 / a
    f2 = (p2 - m) / a
    aa = sum_of(f1 * f1, axis=-1)
    bb = 2.0 * sum_of(f1 * f2, axis=-1)
    cc = sum_of(f2 * f2, axis=-1) - 1.0
    disc = bb * bb - 4.0 * aa * cc
    status[(status < 0) & (value(disc) < 0.0)] = NO_WRAP
    l1 = (-bb + sqrt(disc)) / (2.0 * aa)
    l2 = (-bb - sqrt(disc)) / (2.0 * aa)
    l1v, l2v = value(l1), value(l2)
    crosses = (0.0 < l1v) & (l1v < 1.0) & (0.0 < l2v) & (l2v < 1.0)
    status[(status < 0) & ~crosses] = NO_WRAP
    r1 = p2 + l1[:, None] * p1p2
    r2 = p2 + l2[:, None] * p1p2
    r1r2 = r2 - r1

    # ---- wrapping plane: Frans technique and fan ----
    mu = fabs(_normalize_rows(p1p2))
    tpar = (m - r1) / r1r2
    best = np.argmax(value(mu), axis=-1)  # the first largest (the loop's strict >)
    tpar_b = tpar[rows, best]
    t_sv_b = r1 + tpar_b[:, None] * r1r2
    c1: Any = zeros_like_jet((n, 3), p1)
    sv: Any = zeros_like_jet((n, 3), p1)
    fan_weight: Any = np.full(n, -math.inf)
    mub = mu[rows, best]

    def closest(x: Any) -> Any:  # findClosestPoint(x), specialCaseAxis = -1
        redo[:] |= _near_axis(x)
        return _closest_point_general(a, x)[0]

    if method in ("hybrid", "axial"):
        if method == "hybrid":
            tb = tpar_b
            tbv = value(tb)
            s_ = where(
                (tbv < 0.0) | (tbv > 1.0),
                0.0,
                where(
                    tbv < _SV_BOUNDARY_BLEND,
                    tb / _SV_BOUNDARY_BLEND,
                    where(tbv > 1.0 - _SV_BOUNDARY_BLEND, (1.0 - tb) / _SV_BOUNDARY_BLEND, 1.0),
                ),
            )
            adjust = (value(mub) > _MU_BLEND_MIN) & (value(s_) < 1.0)
            mub = where(adjust, _MU_BLEND_MIN + s_ * (mub - _MU_BLEND_MIN), mub)
        mubv = value(mub)
        frans = np.ones(n, dtype=bool) if method == "axial" else mubv > _MU_BLEND_MIN
        if np.any(frans):
            c1f = zeros_like_jet((n, 3), p1)
            for ax in range(3):  # findClosestPoint(t_sv[best], best): the 2-D ellipse
                g = np.flatnonzero(frans & (best == ax))
                if g.size == 0:
                    continue
                i, j = (ax + 1) % 3, (ax + 2) % 3  # (y, z), (z, x), (x, y)
                x_i, x_j, spec = _closest_point_to_ellipse_rows(
                    float(a[i]), float(a[j]), t_sv_b[g, i], t_sv_b[g, j]
                )
                redo[g] |= spec
                c1f[g, ax] = t_sv_b[g, ax]
                c1f[g, i] = x_i
                c1f[g, j] = x_j
            c1 = where(frans[:, None], c1f, c1)
            sv = where(frans[:, None], t_sv_b, sv)
        fan = (mubv < _MU_BLEND_MAX) if method == "hybrid" else np.zeros(n, dtype=bool)
        fi = np.flatnonzero(fan)
        if fi.size:
            r1f, r1r2f = r1[fi], r1r2[fi]
            mid = r1f + 0.5 * r1r2f
            tt = np.arange(1, _NUM_FAN_SAMPLES - 1) / _NUM_FAN_SAMPLES
            jet = isinstance(r1f, Jet) or isinstance(r1r2f, Jet)
            if _COMPILED and _FAN_COMPILED:
                v_sum = _fan_compiled(a, r1f, r1r2f, tt, jet, redo, fi)
            else:
                svs = value(r1f)[:, None, :] + tt[None, :, None] * value(r1r2f)[:, None, :]
                ns = svs.shape[1]  # (nf, 298, 3) sample points
                flat = svs.reshape(fi.size * ns, 3)
                redo[fi] |= _near_axis(svs).any(axis=1)
                cps, _, t_fan = _closest_point_general_t(a, flat)
                bv, pos, nbv = _fan_blades(cps, flat, jet)
                v_acc = np.zeros((fi.size, 3))
                bvr = bv.reshape(fi.size, ns, 3)
                for jb in range(ns):  # sequential sum, as OpenSim
                    v_acc += bvr[:, jb]
                v_sum = v_acc
                if jet:
                    v_sum = _fan_sum_jet(a, flat, t_fan, bv, pos, nbv, tt, r1f, r1r2f, v_acc)
            v_sum = _normalize_rows(v_sum)
            fan_c1 = mid + v_sum
            mubf = mub[fi]
            only = value(mubf) <= _MU_BLEND_MIN
            cfan = _closest_point_general(a, fan_c1)[0]
            redo[fi] |= _near_axis(fan_c1)
            tbf = (mubf - _MU_BLEND_MIN) / (_MU_BLEND_MAX - _MU_BLEND_MIN)
            c1_mix = tbf[:, None] * c1[fi] + (1.0 - tbf)[:, None] * cfan
            sv_mix = tbf[:, None] * sv[fi] + (1.0 - tbf)[:, None] * mid
            bl = np.flatnonzero(~only)
            c1_blend = cfan
            if bl.size:
                redo[fi[bl]] |= _near_axis(c1_mix[bl])
                c1_blend = copy_of(cfan)
                c1_blend[bl] = _closest_point_general(a, c1_mix[bl])[0]
            c1 = copy_of(c1)
            sv = copy_of(sv)
            c1[fi] = where(only[:, None], cfan, c1_blend)
            sv[fi] = where(only[:, None], mid, sv_mix)
            fw = where(only, 1.0, 1.0 - tbf)
            if isinstance(fw, Jet):
                fan_weight = _promote(fan_weight, fw.d.shape[-1])
            fan_weight[fi] = fw  # -inf where the Frans plane alone is used
    else:  # midpoint
        sv = r1 + 0.5 * (r2 - r1)
        c1 = closest(sv)

    use_c1 = np.ones(n, dtype=bool)
    if method == "axial":
        use_c1 = (0.0 < value(tpar_b)) & (value(tpar_b) < 1.0)
    r1 = where(use_c1[:, None], c1, r1)
    r2 = where(use_c1[:, None], c1, r2)

    if sign != 0:
        dist = c1[:, axis] - m[axis]
        flip = np.where(value(dist) >= 0.0, 1, -1) != sign
        if np.any(flip):
            orig = c1
            c1 = copy_of(c1)
            c1[:, axis] = where(flip, -orig[:, axis], orig[:, axis])
            r1 = where(flip[:, None], c1, r1)
            r2 = where(flip[:, None], c1, r2)
            fwv = value(fan_weight)
            fw = where(1.0 < fwv, 1.0, fan_weight)  # min(fan_weight, 1.0)
            bis_rows = np.flatnonzero(flip & (value(fw) > 0.0))
            if bis_rows.size:
                cb = c1[bis_rows]
                bis = (orig[bis_rows, axis] + cb[:, axis]) / 2.0
                cb[:, axis] = cb[:, axis] + fw[bis_rows] * (bis - cb[:, axis])
                redo[bis_rows] |= _near_axis(cb)
                c1[bis_rows] = _closest_point_general(a, cb)[0]

    p1c1 = p1 - c1
    vs = _normalize_rows(cross(p1p2, p1c1))
    vs4 = -sum_of(vs * c1, axis=-1)
    ok = np.flatnonzero((status < 0) & ~redo)
    planes = _EllipsoidPlanes(rows, p1, p2, p1e, p2e, r1, r2, vs, vs4).take(ok)
    return status, redo & (status < 0), planes


def _distance_on_ellipsoid_batch(
    r1: Any,
    r2: Any,
    m: FloatArray,
    a: FloatArray,
    vs: Any,
    vs4: Any,
    far_side: NDArray[np.bool_],
    factor: float,
    from_centre: bool = False,
) -> tuple[Any, NDArray[np.int64], Any, Any]:
    """:func:`_distance_on_ellipsoid` for rows of lanes ((n, 3) points, (n,) vs4 and
    far_side): each lane's polyline has its own number of segments (padded to the largest).
    Lanes whose polyline from OpenSim's ``a0`` is not finite are redone from the section's
    centre, as :func:`_distance_on_ellipsoid` does."""
    n = len(far_side)
    desired = 0.001
    chord = norm(r1 - r2, axis=-1) / factor
    short = value(chord) < desired
    n_seg = np.where(short, 1, np.minimum((value(chord) / desired).astype(np.int64), 499))
    n_seg = np.maximum(n_seg, 1)
    rows = np.arange(n)
    imax = np.argmax(np.abs(value(vs)), axis=-1)  # first index of the largest |vs|
    u = np.zeros((n, 3))
    u[rows, imax] = 1.0
    if from_centre:
        a0 = _section_centre(m, a, vs, vs4)
    else:
        mu = (-sum_of(vs * m, axis=-1) - vs4) / vs[rows, imax]
        a0 = m + mu[:, None] * u
    ar1 = _normalize_rows(r1 - a0)
    ar2 = _normalize_rows(r2 - a0)
    phi0 = acos(_clip_unit(sum_of(ar1 * ar2, axis=-1)))
    dphi = where(far_side, -(2 * math.pi - phi0) / n_seg, phi0 / n_seg)
    vsz = _normalize_rows(cross(ar1, ar2))
    vsy = cross(vsz, ar1)
    n_max = int(n_seg.max())
    phi = np.arange(1, n_max)[None, :] * dphi[:, None]  # (n, n_max - 1)
    rr = cos(phi)[:, :, None] * ar1[:, None, :] + sin(phi)[:, :, None] * vsy[:, None, :]
    f1 = rr / a
    f2 = (a0 - m) / a
    aa = sum_of(f1 * f1, axis=-1)
    bb = 2.0 * sum_of(f1 * f2[:, None, :], axis=-1)
    cc = sum_of(f2 * f2, axis=-1) - 1.0
    mu3 = (-bb + sqrt(bb * bb - 4.0 * aa * cc[:, None])) / (2.0 * aa)
    interior = a0[:, None, :] + mu3[:, :, None] * rr
    # polyline r1, interior[:n_seg - 1], r2 of each lane, then padding
    pts = concat([r1[:, None, :], interior, r2[:, None, :]], axis=1)  # (n, n_max + 1, 3)
    pts[rows, n_seg] = r2
    seg = norm(pts[:, 1:] - pts[:, :-1], axis=-1)  # (n, n_max)
    valid = np.arange(n_max)[None, :] < n_seg[:, None]
    length = sum_of(where(valid, seg, 0.0), axis=-1)
    length = where(short, chord * factor, length)
    w1 = where(short[:, None], r2, pts[:, 1])
    w2 = where(short[:, None], r1, pts[rows, n_seg - 1])
    n_pts = np.where(short, 2, n_seg + 1)
    redo = np.flatnonzero(~np.isfinite(value(length)))
    if not from_centre and redo.size:
        lr, nr, w1r, w2r = _distance_on_ellipsoid_batch(
            r1[redo], r2[redo], m, a, vs[redo], vs4[redo], far_side[redo], factor, True
        )
        length, w1, w2 = copy_of(length), copy_of(w1), copy_of(w2)
        length[redo], w1[redo], w2[redo], n_pts[redo] = lr, w1r, w2r, nr
    return length, n_pts, w1, w2


def _ellipsoid_finish_batch(
    ell: WrapEllipsoid, pl: _EllipsoidPlanes, r1: Any, r2: Any
) -> tuple[Any, Any, Any]:
    """:func:`_ellipsoid_finish` for several frames of one ellipsoid (rows of r1, r2):
    returns (r1, r2, surface length) in the ellipsoid's frame [m]."""
    dims = np.asarray(ell.dimensions, dtype=np.float64)
    factor = 3.0 / float(dims.sum())
    m, a = np.zeros(3), dims * factor
    p1, p2, vs, vs4 = pl.p1, pl.p2, pl.vs, pl.vs4
    n = len(pl.frames)
    with np.errstate(all="ignore"):
        length, n_pts, w1, w2 = _distance_on_ellipsoid_batch(
            r1, r2, m, a, vs, vs4, np.zeros(n, dtype=bool), factor
        )
        if ell.wrap_sign != 0:
            r1p1 = _normalize_rows(value(p1) - value(r1))
            r1w1 = _normalize_rows(value(w1) - value(r1))
            r2p2 = _normalize_rows(value(p2) - value(r2))
            r2w2 = _normalize_rows(value(w2) - value(r2))
            far = (n_pts > 2) & (
                (np.sum(r1p1 * r1w1, axis=-1) > 0.0) | (np.sum(r2p2 * r2w2, axis=-1) > 0.0)
            )
            if np.any(far):
                fi = np.flatnonzero(far)
                lf = _distance_on_ellipsoid_batch(
                    r1[fi], r2[fi], m, a, vs[fi], vs4[fi], np.ones(fi.size, dtype=bool), factor
                )[0]
                length = copy_of(length)
                length[fi] = lf
    return r1 / factor, r2 / factor, length / factor


def _singular_tangent_system(
    ell: WrapEllipsoid, method: str, frames: Any, args: tuple[Any, ...], exc: Exception
) -> ModelError:
    """The error for a tangent-point iteration that met a singular matrix (OpenSim's
    ``WrapEllipsoid::calcTangentPoint`` inverts without a check): which segments, found by
    running each one's two iterations alone."""
    frames = np.asarray(frames)
    nk = len(frames)
    bad = []
    for i in range(nk):
        rows = np.array([i, nk + i])
        try:
            _calc_tangent_points(*(a if k in (3, 4) else a[rows] for k, a in enumerate(args)))
        except np.linalg.LinAlgError:
            bad.append(int(frames[i]))
    where = (
        f"segment(s) {bad[:10]}{' …' if len(bad) > 10 else ''} of this call"
        if bad
        else ("a segment of this call")
    )
    return ModelError(
        f"ellipsoid {ell.name!r}, method {method!r}: OpenSim's tangent-point iteration meets "
        f"a singular matrix ({exc}) at {where}: a segment through the ellipsoid's centre along "
        "one of its axes. The 'hybrid' and 'axial' methods handle such a segment."
    )


def ellipsoid_wrap(ell: WrapEllipsoid, p: Any, s: Any, method: str = "hybrid") -> SegmentWrap:
    """Wrap segment P->S over an ellipsoid (``WrapEllipsoid::wrapLine``), all frames.

    The wrapping plane is found frame by frame (:func:`_ellipsoid_plane_g`, its general-case
    closest points batched over frames); the tangent-point iterations and the polylines run
    for all wrapping frames at once (:func:`_calc_tangent_points`,
    :func:`_ellipsoid_finish_batch`); each frame's result is that of the one-frame method
    :func:`_ellipsoid_one` to round-off.

    Parameters
    ----------
    ell : WrapEllipsoid
    p, s : array_like, (n_frames, 3)
        Segment end points in the ellipsoid's frame [m].
    method : str
        PathWrap method: ``"hybrid"`` (default), ``"midpoint"`` or ``"axial"``.

    Notes
    -----
    Wraps (``MANDATORY_WRAP``) only when the straight segment crosses the ellipsoid. The plane of
    the wrap contains P, S and a surface point c1 from OpenSim's Frans/fan blend (``method``);
    quadrant constraints flip c1 to the active side. The tangent points solve, in that plane,
    "on the surface and the line to P (S) tangent to it" by OpenSim's damped Gauss-Newton
    iteration (stopping at a squared residual of 1e-8 in units scaled by
    ``3 / sum(dimensions)``); the surface length is the polyline of ``int(|r1 - r2| / 1 mm)``
    (<= 499) segments of the plane section. This is not a geodesic; it is OpenSim's number.
    """
    pa, sa = points_or_jet(p, "ellipsoid_wrap p"), points_or_jet(s, "ellipsoid_wrap s")
    if method not in METHODS:
        raise ModelError(f"ellipsoid {ell.name!r}: method {method!r} not one of {METHODS}")
    n = len(pa)
    status = np.zeros(n, dtype=np.int64)
    r1 = copy_of(pa)
    r2 = copy_of(sa)
    surf = zeros_like_jet((n,), pa)
    # vectorised pre-screen with the same tests as the start of wrapLine (inside, line misses
    # the ellipsoid); only the remaining frames run the per-frame method
    pv, sv = value(pa), value(sa)
    dims = np.asarray(ell.dimensions, dtype=np.float64)
    inv_a = 1.0 / dims
    pe = np.sum((pv * inv_a) ** 2, axis=1) - 1.0
    se = np.sum((sv * inv_a) ** 2, axis=1) - 1.0
    inside = (pe < -0.0001) | (se < -0.0001)
    f1 = (pv - sv) * inv_a
    f2 = sv * inv_a
    aa = np.sum(f1 * f1, axis=1)
    bb = 2.0 * np.sum(f1 * f2, axis=1)
    cc = np.sum(f2 * f2, axis=1) - 1.0
    disc = bb * bb - 4.0 * aa * cc
    with np.errstate(all="ignore"):
        sq = np.sqrt(np.where(disc >= 0.0, disc, 0.0))
        l1 = (-bb + sq) / (2.0 * aa)
        l2 = (-bb - sq) / (2.0 * aa)
    # margins keep frames near the thresholds for the exact per-frame test
    maybe = (disc > -1e-9) & (l1 > -1e-9) & (l1 < 1 + 1e-9) & (l2 > -1e-9) & (l2 < 1 + 1e-9)
    status[inside] = INSIDE_RADIUS
    planes: list[tuple[int, _EllipsoidPlane]] = []
    a_n = dims * (3.0 / float(dims.sum()))  # the semi-axes in wrapLine's normalised units
    waiting: dict[int, tuple[_ClosestGen, Any]] = {}

    def advance(k: int, gen: _ClosestGen, msg: Any) -> None:
        try:
            waiting[k] = (gen, next(gen) if msg is None else gen.send(msg))
        except StopIteration as stop:
            waiting.pop(k, None)
            if isinstance(stop.value, _EllipsoidPlane):
                planes.append((k, stop.value))
            else:
                status[k], r1[k], r2[k], surf[k] = stop.value

    cand = np.flatnonzero(~inside & maybe | (np.abs(pe) < 0.001) | (np.abs(se) < 0.001))
    parts: list[_EllipsoidPlanes] = []
    if _BATCH_PLANES and cand.size:
        with np.errstate(all="ignore"):
            st_c, redo, pl = _ellipsoid_planes(ell, method, pa[cand], sa[cand])
        stop = st_c >= 0  # inside / no wrap: r1 = p, r2 = s, no surface part
        status[cand[stop]] = st_c[stop]
        pl.frames = cand[pl.frames]
        parts.append(pl)
        cand = cand[redo]  # findClosestPoint's special cases: the one-frame code
    for kf in cand:
        advance(int(kf), _ellipsoid_plane_g(ell, method, pa[kf], sa[kf]), None)
    while waiting:
        # every frame's pending closest-point request, in one batch (rows are independent)
        keys = list(waiting)
        reqs = [waiting[k][1] for k in keys]
        cps, conv = _closest_point_general(a_n, concat(reqs))
        off = 0
        for k, req in zip(keys, reqs, strict=True):
            n_rows = len(req)
            sl = slice(off, off + n_rows)
            off += n_rows
            advance(k, waiting[k][0], (copy_of(cps[sl]), conv[sl].copy()))
    if planes:
        parts.append(_EllipsoidPlanes.stack([k for k, _ in planes], [st for _, st in planes]))
    parts = [pl for pl in parts if len(pl.frames)]
    if parts:
        pl = parts[0] if len(parts) == 1 else _EllipsoidPlanes.concat(parts)
        # the 2 x n_frames tangent-point iterations run at once, each as it would alone
        m0 = np.zeros(3)
        args = (
            concat([pl.p1e, pl.p2e]),
            concat([pl.r1, pl.r2]),
            concat([pl.p1, pl.p2]),
            m0,
            a_n,
            concat([pl.vs, pl.vs]),
            concat([pl.vs4, pl.vs4]),
        )
        try:
            tp = _calc_tangent_points(*args)
        except np.linalg.LinAlgError as exc:
            raise _singular_tangent_system(ell, method, pl.frames, args, exc) from exc
        nk = len(pl.frames)
        status[pl.frames] = MANDATORY_WRAP
        r1[pl.frames], r2[pl.frames], surf[pl.frames] = _ellipsoid_finish_batch(
            ell, pl, tp[:nk], tp[nk:]
        )
    return finish(status, r1, r2, surf, pa, sa)
