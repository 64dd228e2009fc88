"""Compiled (Numba) kernel of the ellipsoid's tangent-point iteration, with derivatives.

:func:`tangent_points_lanes` is :func:`musclesolve.model.wrapping.ellipsoid._calc_tangent_points`
(OpenSim's ``WrapEllipsoid::calcTangentPoint``: damped Gauss-Newton on four equations — the
point on the wrapping plane ``vs·r + vs4 = 0``, on the ellipsoid ``Σ((r − m)/a)² = 1``, and the
tangent plane ``n(r)·x + d = 0`` through r and through the path point p — with the step
``dd·(JJᵀ + α·diag)⁻¹ v / 16``, ``α`` ×4 while the residual grows, then a doubling line search)
lane by lane in machine code: the same steps, stopping tests and iteration counts, and the
forward-mode derivatives of every step along k directions (the iteration unrolled, as the
numpy jets do: d(M⁻¹) = −M⁻¹ dM M⁻¹). Numba compiles it on first use and caches it on disk
(the package's build compiles it in advance, ``setup.py``). The same statements in C
(``_ellipsoid_kernel.c``) run instead when the compiled-function cache has them
(``_native``): edit the two together.
"""

from __future__ import annotations

import numba
import numpy as np

_ELLIPSOID_TINY = 1e-8  # WrapEllipsoid.cpp: ssq threshold of calcTangentPoint

#: the kernels, compiled into the package by its build (setup.py)
KERNELS = (
    "tangent_points_lanes",
    "closest_point_general_lanes",
    "fan_jacobian_sums",
    "fan_lanes",
)


def signature(name: str) -> object:
    """The one signature compiled for each kernel (C-contiguous float64 arrays)."""
    from numba import types

    a1, a2, a3 = (types.Array(types.float64, d, "C") for d in (1, 2, 3))
    if name == "closest_point_general_lanes":
        return types.void(a1, a2, a2, types.Array(types.boolean, 1, "C"), a1)
    if name == "fan_jacobian_sums":
        a4 = types.Array(types.float64, 4, "C")
        return types.void(a1, a2, a1, a2, a1, a1, a4)
    if name == "fan_lanes":
        a4 = types.Array(types.float64, 4, "C")
        b1 = types.Array(types.boolean, 1, "C")
        return types.void(a1, a2, a2, a1, types.float64, types.boolean, a2, b1, a4)
    return types.void(a2, a3, a2, a3, a2, a3, a1, a2, a1, a1)


@numba.njit(cache=True, nogil=True)
def closest_point_general_lanes(a, uvw, out, done, t_out):  # pragma: no cover (machine code)
    """The general case of ``WrapEllipsoid::findClosestPoint`` (Newton iteration on the
    multiplier t, at most 64 steps, converged at |f| < 1e-9) lane by lane:
    :func:`musclesolve.model.wrapping.ellipsoid._closest_point_general_t` with the same
    operations in the same order. Writes the closest points (NaN where not converged) into
    ``out``, whether each converged into ``done`` and the final t into ``t_out``."""
    a20, a21, a22 = a[0] * a[0], a[1] * a[1], a[2] * a[2]
    amax = max(a[0], max(a[1], a[2]))
    for i in range(uvw.shape[0]):
        u, v, w = uvw[i, 0], uvw[i, 1], uvw[i, 2]
        a2u2, b2v2, c2w2 = a20 * u * u, a21 * v * v, a22 * w * w
        x0, x1, x2 = u / a[0], v / a[1], w / a[2]
        if x0 * x0 + x1 * x1 + x2 * x2 < 1.0:
            t = 0.0
        else:
            t = amax * np.sqrt(u * u + v * v + w * w)
        out[i, 0] = np.nan
        out[i, 1] = np.nan
        out[i, 2] = np.nan
        done[i] = False
        for _ in range(64):
            P, Q, R = t + a20, t + a21, t + a22
            P2, Q2, R2 = P * P, Q * Q, R * R
            f = P2 * Q2 * R2 - a2u2 * Q2 * R2 - b2v2 * P2 * R2 - c2w2 * P2 * Q2
            if abs(f) < 1e-09:
                out[i, 0] = a20 * u / P
                out[i, 1] = a21 * v / Q
                out[i, 2] = a22 * w / R
                done[i] = True
                break
            PQ, PR, QR, PQR = P * Q, P * R, Q * R, P * Q * R
            fp = 2.0 * (
                PQR * (QR + PR + PQ)
                - a2u2 * QR * (Q + R)
                - b2v2 * PR * (P + R)
                - c2w2 * PQ * (P + Q)
            )
            t = t - f / fp
        t_out[i] = t


@numba.njit(cache=True, nogil=True)
def _residuals(r, dr, d1, dd1, p, dp, m, a, vs, dvs, vs4, dvs4, e, de):  # pragma: no cover
    """The four equations of calcTangentPoint at (r, d1) and their derivatives (into e, de)."""
    k = dr.shape[1]
    e0 = vs[0] * r[0] + vs[1] * r[1] + vs[2] * r[2] + vs4
    s1 = 0.0
    e2 = 0.0
    e3 = 0.0
    for i in range(3):
        t = (r[i] - m[i]) / a[i]
        s1 += t * t
    a0, a1_, a2_ = a[0] * a[0], a[1] * a[1], a[2] * a[2]
    n0 = 2.0 * (r[0] - m[0]) / a0
    n1 = 2.0 * (r[1] - m[1]) / a1_
    n2 = 2.0 * (r[2] - m[2]) / a2_
    e2 = n0 * r[0] + n1 * r[1] + n2 * r[2] + d1
    e3 = n0 * p[0] + n1 * p[1] + n2 * p[2] + d1
    e[0] = e0
    e[1] = s1 - 1.0
    e[2] = e2
    e[3] = e3
    for j in range(k):
        de[0, j] = (
            dvs[0, j] * r[0]
            + vs[0] * dr[0, j]
            + dvs[1, j] * r[1]
            + vs[1] * dr[1, j]
            + dvs[2, j] * r[2]
            + vs[2] * dr[2, j]
            + dvs4[j]
        )
        dn0, dn1, dn2 = 2.0 * dr[0, j] / a0, 2.0 * dr[1, j] / a1_, 2.0 * dr[2, j] / a2_
        de[1, j] = n0 * dr[0, j] + n1 * dr[1, j] + n2 * dr[2, j]  # Σ 2 (r − m)/a² dr
        de[2, j] = (
            dn0 * r[0] + n0 * dr[0, j] + dn1 * r[1] + n1 * dr[1, j] + dn2 * r[2] + n2 * dr[2, j]
        ) + dd1[j]
        de[3, j] = (
            dn0 * p[0] + n0 * dp[0, j] + dn1 * p[1] + n1 * dp[1, j] + dn2 * p[2] + n2 * dp[2, j]
        ) + dd1[j]


@numba.njit(cache=True, nogil=True)
def _unit(x, dx, u, du):  # pragma: no cover (machine code)
    """u = x/|x| (zero where |x| = 0, as ``_normalize3``) and its derivative."""
    n = np.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
    k = dx.shape[1]
    if n > 0.0:
        for i in range(3):
            u[i] = x[i] / n
        for j in range(k):
            dn = (x[0] * dx[0, j] + x[1] * dx[1, j] + x[2] * dx[2, j]) / n
            for i in range(3):
                du[i, j] = (dx[i, j] - u[i] * dn) / n
    else:
        for i in range(3):
            u[i] = x[i] * 0.0
            for j in range(k):
                du[i, j] = dx[i, j] * 0.0


@numba.njit(cache=True, nogil=True)
def tangent_points_lanes(p1, dp1, r1, dr1, vs, dvs, vs4, dvs4, m, a):  # pragma: no cover
    """Every lane's tangent point (values (n, 3), derivatives (n, 3, k)); ``r1``, ``dr1`` (the
    start points) are updated in place. ``m``, ``a``: centre and semi-axes (3,)."""
    n = p1.shape[0]
    k = dp1.shape[2]
    e = np.empty(4)
    de = np.empty((4, k))
    J = np.empty((4, 4))
    dJ = np.empty((4, 4, k))
    JJ = np.empty((4, 4))
    dJJ = np.empty((4, 4, k))
    M = np.empty((4, 4))
    dM = np.empty((4, 4, k))
    v = np.empty(4)
    dv = np.empty((4, k))
    vt = np.empty(4)
    dvt = np.empty((4, k))
    y = np.empty(4)
    dy = np.empty(4)
    x3 = np.empty(3)
    dx3 = np.empty((3, k))
    p1m = np.empty(3)
    dp1m = np.empty((3, k))
    u = np.empty(3)
    du = np.empty((3, k))
    dd1 = np.empty(k)
    ddd = np.empty(k)
    a2 = a * a
    for ln in range(n):
        p, dp, r, dr = p1[ln], dp1[ln], r1[ln], dr1[ln]
        w, dw, w4, dw4 = vs[ln], dvs[ln], vs4[ln], dvs4[ln]
        alpha = 0.01
        # d1 = −(n(r)·r), n(r) = 2 (r − m)/a²
        d1 = 0.0
        for i in range(3):
            d1 -= 2.0 * (r[i] - m[i]) / a2[i] * r[i]
        for j in range(k):
            s = 0.0
            for i in range(3):
                s += 2.0 * dr[i, j] / a2[i] * r[i] + 2.0 * (r[i] - m[i]) / a2[i] * dr[i, j]
            dd1[j] = -s
        _residuals(r, dr, d1, dd1, p, dp, m, a, w, dw, w4, dw4, e, de)
        ssq = e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3]
        ssqo = ssq
        nit = 0
        for i in range(3):
            x3[i] = p[i] - m[i]
            for j in range(k):
                dx3[i, j] = dp[i, j]
        _unit(x3, dx3, p1m, dp1m)
        while ssq > _ELLIPSOID_TINY and nit < 50:
            nit += 1
            for i in range(3):  # the Jacobian of the four equations (columns: its rows)
                J[i, 0] = w[i]
                J[i, 1] = 2.0 * (r[i] - m[i]) / a2[i]
                J[i, 2] = 2.0 * (2.0 * r[i] - m[i]) / a2[i]
                J[i, 3] = 2.0 * p[i] / a2[i]
                for j in range(k):
                    dJ[i, 0, j] = dw[i, j]
                    dJ[i, 1, j] = 2.0 * dr[i, j] / a2[i]
                    dJ[i, 2, j] = 2.0 * (2.0 * dr[i, j]) / a2[i]
                    dJ[i, 3, j] = 2.0 * dp[i, j] / a2[i]
            J[3, 0], J[3, 1], J[3, 2], J[3, 3] = 0.0, 0.0, 1.0, 1.0
            dJ[3, :, :] = 0.0
            for i in range(3):
                x3[i] = p[i] - r[i]
                for j in range(k):
                    dx3[i, j] = dp[i, j] - dr[i, j]
            _unit(x3, dx3, u, du)
            pcos = u[0] * p1m[0] + u[1] * p1m[1] + u[2] * p1m[2]
            if pcos > 0.1:
                dd = 1.0 - pcos**100
                for j in range(k):
                    dpc = 0.0
                    for i in range(3):
                        dpc += du[i, j] * p1m[i] + u[i] * dp1m[i, j]
                    ddd[j] = -(100.0 * pcos**99 * dpc)
            else:
                dd = 1.0
                ddd[:] = 0.0
            for i in range(4):  # v = −J e, JJ = J Jᵀ
                s = 0.0
                for c in range(4):
                    s += J[i, c] * e[c]
                v[i] = -s
                for j in range(k):
                    s = 0.0
                    for c in range(4):
                        s += dJ[i, c, j] * e[c] + J[i, c] * de[c, j]
                    dv[i, j] = -s
                for i2 in range(4):
                    s = 0.0
                    for c in range(4):
                        s += J[i, c] * J[i2, c]
                    JJ[i, i2] = s
                    for j in range(k):
                        s = 0.0
                        for c in range(4):
                            s += dJ[i, c, j] * J[i2, c] + J[i, c] * dJ[i2, c, j]
                        dJJ[i, i2, j] = s
            vt[:] = 0.0
            dvt[:, :] = 0.0
            nit2 = 0
            while ssq >= ssqo and nit2 < 1000:
                M[:, :] = JJ
                dM[:, :, :] = dJJ
                for i in range(4):
                    M[i, i] = JJ[i, i] * (1.0 + alpha)
                    for j in range(k):
                        dM[i, i, j] = dJJ[i, i, j] * (1.0 + alpha)
                Mi = np.linalg.inv(M)
                for i in range(4):  # y = M⁻¹ v
                    s = 0.0
                    for c in range(4):
                        s += Mi[i, c] * v[c]
                    y[i] = s
                for i in range(4):
                    vt[i] = dd * y[i] / 16.0
                for j in range(k):  # d(M⁻¹ v) = M⁻¹ (dv − dM M⁻¹ v)
                    for i in range(4):
                        s = dv[i, j]
                        for c in range(4):
                            s -= dM[i, c, j] * y[c]
                        dy[i] = s
                    for i in range(4):
                        s = 0.0
                        for c in range(4):
                            s += Mi[i, c] * dy[c]
                        dvt[i, j] = (ddd[j] * y[i] + dd * s) / 16.0
                for i in range(3):
                    r[i] += vt[i]
                    for j in range(k):
                        dr[i, j] += dvt[i, j]
                d1 += vt[3]
                for j in range(k):
                    dd1[j] += dvt[3, j]
                _residuals(r, dr, d1, dd1, p, dp, m, a, w, dw, w4, dw4, e, de)
                ssqo = ssq
                ssq = e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3]
                alpha *= 4.0
                nit2 += 1
            alpha /= 8.0
            fakt = 0.5
            nit2 = 0
            while ssq <= ssqo and nit2 < 1000:
                fakt *= 2.0
                for i in range(3):
                    r[i] += vt[i] * fakt
                    for j in range(k):
                        dr[i, j] += dvt[i, j] * fakt
                d1 += vt[3] * fakt
                for j in range(k):
                    dd1[j] += dvt[3, j] * fakt
                _residuals(r, dr, d1, dd1, p, dp, m, a, w, dw, w4, dw4, e, de)
                ssqo = ssq
                ssq = e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3]
                nit2 += 1
            for i in range(3):
                r[i] -= vt[i] * fakt
                for j in range(k):
                    dr[i, j] -= dvt[i, j] * fakt
            d1 -= vt[3] * fakt
            for j in range(k):
                dd1[j] -= dvt[3, j] * fakt
            _residuals(r, dr, d1, dd1, p, dp, m, a, w, dw, w4, dw4, e, de)
            ssq = e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3]
            ssqo = ssq


@numba.njit(cache=True, nogil=True)
def _fan_jacobian_add(a20, a21, a22, u, v, w, t, b0, b1, b2, w0, w1, out, f):  # pragma: no cover
    """Add sample (u, v, w)'s unit-blade Jacobian J (times ``w0`` into ``out[f, 0]``, times
    ``w1`` into ``out[f, 1]``): J = (I − u uᵀ)(dc/dx − I)/|b| (``b``: the unit blade, ``t``
    the closest point's final multiplier, ``w0`` = 1/|b|)."""
    P, Q, R = t + a20, t + a21, t + a22
    P2, Q2, R2 = P * P, Q * Q, R * R
    a2u2, b2v2, c2w2 = a20 * u * u, a21 * v * v, a22 * w * w
    PQ, PR, QR, PQR = P * Q, P * R, Q * R, P * Q * R
    fp = 2.0 * (
        PQR * (QR + PR + PQ) - a2u2 * QR * (Q + R) - b2v2 * PR * (P + R) - c2w2 * PQ * (P + Q)
    )
    h0 = 2.0 * a20 * u * Q2 * R2 / fp
    h1 = 2.0 * a21 * v * P2 * R2 / fp
    h2 = 2.0 * a22 * w * P2 * Q2 / fp
    g0, g1, g2 = a20 * u / (P * P), a21 * v / (Q * Q), a22 * w / (R * R)
    dg0, dg1, dg2 = a20 / P - 1.0, a21 / Q - 1.0, a22 / R - 1.0
    # B = dc/dx − I = diag(dg) − g hᵀ
    B00, B01, B02 = -g0 * h0 + dg0, -g0 * h1, -g0 * h2
    B10, B11, B12 = -g1 * h0, -g1 * h1 + dg1, -g1 * h2
    B20, B21, B22 = -g2 * h0, -g2 * h1, -g2 * h2 + dg2
    for j in range(3):  # J = (I − u uᵀ) B / |b|
        if j == 0:
            c0, c1, c2 = B00, B10, B20
        elif j == 1:
            c0, c1, c2 = B01, B11, B21
        else:
            c0, c1, c2 = B02, B12, B22
        ub = b0 * c0 + b1 * c1 + b2 * c2
        J0, J1, J2 = c0 - b0 * ub, c1 - b1 * ub, c2 - b2 * ub
        out[f, 0, 0, j] += w0 * J0
        out[f, 1, 0, j] += w1 * J0
        out[f, 0, 1, j] += w0 * J1
        out[f, 1, 1, j] += w1 * J1
        out[f, 0, 2, j] += w0 * J2
        out[f, 1, 2, j] += w1 * J2


@numba.njit(cache=True, nogil=True)
def fan_jacobian_sums(a, flat, t, blades, inv, tt, out):  # pragma: no cover (machine code)
    """Σ_j J_j and Σ_j tt_j J_j over each frame's fan samples (``out`` (n_frames, 2, 3, 3)),
    J_j = (I − u uᵀ)(dc/dx − I)/|b| the Jacobian of sample j's unit blade u in its point x
    (see :func:`musclesolve.model.wrapping.ellipsoid._fan_sum_jet`; ``inv`` = 1/|b|, 0 where
    the blade is zero). Frames are consecutive blocks of ``tt.size`` samples."""
    a20, a21, a22 = a[0] * a[0], a[1] * a[1], a[2] * a[2]
    ns = tt.shape[0]
    nf = out.shape[0]
    for f in range(nf):
        for q in range(2):
            for i in range(3):
                for j in range(3):
                    out[f, q, i, j] = 0.0
        for sj in range(ns):
            n = f * ns + sj
            w0 = inv[n]
            if w0 == 0.0:
                continue
            _fan_jacobian_add(
                a20,
                a21,
                a22,
                flat[n, 0],
                flat[n, 1],
                flat[n, 2],
                t[n],
                blades[n, 0],
                blades[n, 1],
                blades[n, 2],
                w0,
                w0 * tt[sj],
                out,
                f,
            )


@numba.njit(cache=True, nogil=True)
def _newton_start(a, amax, u, v, w):  # pragma: no cover (machine code)
    """findClosestPoint's start multiplier t (0 inside the ellipsoid)."""
    x0, x1, x2 = u / a[0], v / a[1], w / a[2]
    if x0 * x0 + x1 * x1 + x2 * x2 < 1.0:
        return 0.0
    return amax * np.sqrt(u * u + v * v + w * w)


@numba.njit(cache=True, nogil=True)
def _newton_step(t, a20, a21, a22, a2u2, b2v2, c2w2):  # pragma: no cover (machine code)
    """One step of findClosestPoint's Newton iteration (:func:`closest_point_general_lanes`):
    (converged, P, Q, R, next t); at convergence t is returned unchanged."""
    P, Q, R = t + a20, t + a21, t + a22
    P2, Q2, R2 = P * P, Q * Q, R * R
    fv = P2 * Q2 * R2 - a2u2 * Q2 * R2 - b2v2 * P2 * R2 - c2w2 * P2 * Q2
    if abs(fv) < 1e-09:
        return True, P, Q, R, t
    PQ, PR, QR, PQR = P * Q, P * R, Q * R, P * Q * R
    fp = 2.0 * (
        PQR * (QR + PR + PQ) - a2u2 * QR * (Q + R) - b2v2 * PR * (P + R) - c2w2 * PQ * (P + Q)
    )
    return False, P, Q, R, t - fv / fp


@numba.njit(cache=True, nogil=True)
def _fan_blade(jet, a20, a21, a22, u, v, w, done, P, Q, R):  # pragma: no cover
    """A sample's unit blade (closest point − sample, normalised as ``ellipsoid._fan_blades``;
    zero where not converged or of norm 0) and 1/|blade| (0 where zero)."""
    if not done:
        return 0.0, 0.0, 0.0, 0.0
    b0, b1, b2 = a20 * u / P - u, a21 * v / Q - v, a22 * w / R - w
    nb = np.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    if not nb > 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if jet:
        rn = 1.0 / nb
        return b0 * rn, b1 * rn, b2 * rn, rn
    return b0 / nb, b1 / nb, b2 / nb, 1.0 / nb


@numba.njit(cache=True, nogil=True)
def fan_lanes(a, r1, r1r2, tt, roundoff, jet, v_acc, near, sums):  # pragma: no cover
    """The hybrid method's fan, frame by frame, in one pass (``WrapEllipsoid::wrapLine``):
    sample j of frame f is x = r1[f] + tt[j]·r1r2[f]; its closest point c on the ellipsoid
    (the Newton iteration of :func:`closest_point_general_lanes`, same operations; a sample
    that does not converge gives a zero blade), its unit blade (c − x)/|c − x| (zero where
    |c − x| is 0; times the reciprocal of the norm when ``jet``, as the jets compute it, else
    divided by it, as numpy does), summed in sample order into ``v_acc[f]``. ``near[f]``: a
    sample has a coordinate within ``roundoff`` of 0 (findClosestPoint's special cases). With
    ``jet``, ``sums[f]`` gets :func:`fan_jacobian_sums` of the frame (else it is not written).

    The same numbers as :func:`closest_point_general_lanes` on the (n_frames·n_samples, 3)
    samples, then ``ellipsoid._fan_blades``, the sequential sum and :func:`fan_jacobian_sums`
    (what ``ellipsoid._ellipsoid_planes`` did with them), without the arrays in between. The
    Newton iterations of four consecutive samples run interleaved (each its own steps and
    stopping test; independent chains of dependent operations overlap in the processor),
    their blades are then summed in sample order."""
    a20, a21, a22 = a[0] * a[0], a[1] * a[1], a[2] * a[2]
    amax = max(a[0], max(a[1], a[2]))
    ns = tt.shape[0]
    for f in range(r1.shape[0]):
        if jet:
            for q in range(2):
                for i in range(3):
                    for j in range(3):
                        sums[f, q, i, j] = 0.0
        s0, s1, s2 = 0.0, 0.0, 0.0
        nr = False
        x0, x1, x2 = r1[f, 0], r1[f, 1], r1[f, 2]
        y0, y1, y2 = r1r2[f, 0], r1r2[f, 1], r1r2[f, 2]
        for sj in range(0, ns, 4):
            # four samples (past the end: a converged dummy, not summed)
            ja, jb, jc, jd = sj, min(sj + 1, ns - 1), min(sj + 2, ns - 1), min(sj + 3, ns - 1)
            ua, va, wa = x0 + tt[ja] * y0, x1 + tt[ja] * y1, x2 + tt[ja] * y2
            ub, vb, wb = x0 + tt[jb] * y0, x1 + tt[jb] * y1, x2 + tt[jb] * y2
            uc, vc, wc = x0 + tt[jc] * y0, x1 + tt[jc] * y1, x2 + tt[jc] * y2
            ud, vd, wd = x0 + tt[jd] * y0, x1 + tt[jd] * y1, x2 + tt[jd] * y2
            ka, la, ma = a20 * ua * ua, a21 * va * va, a22 * wa * wa
            kb, lb, mb = a20 * ub * ub, a21 * vb * vb, a22 * wb * wb
            kc, lc, mc = a20 * uc * uc, a21 * vc * vc, a22 * wc * wc
            kd, ld, md = a20 * ud * ud, a21 * vd * vd, a22 * wd * wd
            ta = _newton_start(a, amax, ua, va, wa)
            tb = _newton_start(a, amax, ub, vb, wb)
            tc = _newton_start(a, amax, uc, vc, wc)
            td = _newton_start(a, amax, ud, vd, wd)
            da, db, dc, dd = False, sj + 1 >= ns, sj + 2 >= ns, sj + 3 >= ns
            Pa = Qa = Ra = Pb = Qb = Rb = Pc = Qc = Rc = Pd = Qd = Rd = 1.0
            for _ in range(64):
                if not da:
                    da, Pa, Qa, Ra, ta = _newton_step(ta, a20, a21, a22, ka, la, ma)
                if not db:
                    db, Pb, Qb, Rb, tb = _newton_step(tb, a20, a21, a22, kb, lb, mb)
                if not dc:
                    dc, Pc, Qc, Rc, tc = _newton_step(tc, a20, a21, a22, kc, lc, mc)
                if not dd:
                    dd, Pd, Qd, Rd, td = _newton_step(td, a20, a21, a22, kd, ld, md)
                if da and db and dc and dd:
                    break
            for q in range(4):
                j = sj + q
                if j >= ns:
                    break
                if q == 0:
                    u, v, w, ok, P, Q, R, t = ua, va, wa, da, Pa, Qa, Ra, ta
                elif q == 1:
                    u, v, w, ok, P, Q, R, t = ub, vb, wb, db, Pb, Qb, Rb, tb
                elif q == 2:
                    u, v, w, ok, P, Q, R, t = uc, vc, wc, dc, Pc, Qc, Rc, tc
                else:
                    u, v, w, ok, P, Q, R, t = ud, vd, wd, dd, Pd, Qd, Rd, td
                if abs(u) <= roundoff or abs(v) <= roundoff or abs(w) <= roundoff:
                    nr = True
                b0, b1, b2, w0 = _fan_blade(jet, a20, a21, a22, u, v, w, ok, P, Q, R)
                s0 += b0
                s1 += b1
                s2 += b2
                if jet and w0 != 0.0:
                    _fan_jacobian_add(
                        a20, a21, a22, u, v, w, t, b0, b1, b2, w0, w0 * tt[j], sums, f
                    )
        v_acc[f, 0], v_acc[f, 1], v_acc[f, 2] = s0, s1, s2
        near[f] = nr
