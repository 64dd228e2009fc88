"""Compiled (Numba) kernel of the cylinder's axial tangency iteration, with derivatives.

:func:`spiral_adjust_lanes` is :func:`musclesolve.model.wrapping.cylinder._spiral_adjust_batch`
(OpenSim's ``WrapCylinder::_make_spiral_path`` with ``_adjust_tangent_point``, as paths with
several wrap objects run it) lane by lane in machine code: the same floating-point operations
on the values, in the same order (the axis is z, so the products with its zero components are
dropped where they are exact: x·0 = 0, x + 0 = x), and forward-mode derivatives along k
directions by the chain rule of each step — what the numpy jets compute, without a Python-level
operation per step. The values are carried in scalars (Numba keeps them in registers; array
views per lane and step made the iteration ~10x slower), each cylinder's radius is an input per
lane (so that the lanes of several cylinders run in one call). The package's build compiles
it into the package (``setup.py``); else Numba compiles it on first use and caches it on disk.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: the kernels, compiled into the package by its build (setup.py)
KERNELS = ("spiral_adjust_lanes",)


def signature(name: str) -> object:
    """The one signature compiled for each kernel (C-contiguous arrays, as the caller makes)."""
    from numba import types

    a2, a3 = types.Array(types.float64, 2, "C"), types.Array(types.float64, 3, "C")
    b1 = types.Array(types.boolean, 1, "C")
    a1 = types.Array(types.float64, 1, "C")
    return types.Tuple((a1, a2))(a2, a3, a2, a3, a2, a3, a2, a3, a1, b1)


_DBL_EPS = float(np.finfo(np.float64).eps)  # SimTK::Eps in NormalizeOrZero
_ROUNDOFF_ERROR = 2e-13  # SimmMacros.h ROUNDOFF_ERROR
_THRESHOLD = 0.1 * math.pi / 180.0  # WrapCylinder TANGENCY_THRESHOLD [rad]
#: where the tangency test can skip its two acos: a difference of the cosines above
#: ``_THRESHOLD + _ACOS_MARGIN`` gives angles apart by more than ``_THRESHOLD`` in floating
#: point too (the two acos round by < 1e-15 rad each; measured on rlu-run: most of the
#: iteration's tests, which cost ~a third of its time)
_ACOS_MARGIN = 1e-12


#: slots of the scratch row ``_adjust`` leaves for ``_adjust_derivative``
_V1X, _V1Y, _V1Z, _NV, _V2Z, _CPX, _CPY, _DENOM, _C2X, _C2Y, _C2Z, _QX, _QY, _QZ, _T = range(15)
_VX, _VY, _VZ = 15, 16, 17
_N_SCRATCH = 18


@numba.njit(cache=True, nogil=True)
def _adjust(ptx, pty, ptz, rx, ry, rz, wx, wy, wz, tmp):
    """One ``_adjust_tangent_point`` (axis z) on values: whether r slides, and its new z (only
    r's z changes; the old z when it does not slide). The intermediate values the derivative
    needs are left in ``tmp`` (see :func:`_adjust_derivative`)."""
    # tangency test: the angles of (r − pt) and (w − r) with the axis
    ax, ay, az = rx - ptx, ry - pty, rz - ptz
    n = math.sqrt(ax * ax + ay * ay + az * az)
    prz = az / n if n >= _DBL_EPS else az * 0.0
    bx, by, bz = wx - rx, wy - ry, wz - rz
    n = math.sqrt(bx * bx + by * by + bz * bz)
    rwz = bz / n if n >= _DBL_EPS else bz * 0.0
    ca, cb = min(max(prz, -1.0), 1.0), min(max(rwz, -1.0), 1.0)
    # |acos a − acos b| ≥ |a − b| (|acos′| ≥ 1): beyond the threshold and a margin the point
    # slides, and the angles are not needed (the same decision, without two acos)
    if not abs(ca - cb) > _THRESHOLD + _ACOS_MARGIN:
        alpha = math.acos(ca)
        omega = math.acos(cb)
        if abs(alpha - omega) <= _THRESHOLD:
            return False, rz
    # p1a = closest point to pt on the line (r, z), w1a likewise: (r_x, r_y, r_z + (x_z − r_z))
    p1az = rz + (ptz - rz)
    w1az = rz + (wz - rz)
    # IntersectLines(pt, w, p1a, w1a): vec1 = unit(w − pt), vec2 = unit(w1a − p1a) = (0, 0, ±1)
    vx, vy, vz = wx - ptx, wy - pty, wz - ptz
    nv = math.sqrt(vx * vx + vy * vy + vz * vz)
    v1x, v1y, v1z = vx / nv, vy / nv, vz / nv
    e = w1az - p1az
    n2 = math.sqrt(e * e)
    if n2 == 0.0:
        return False, rz
    v2z = e / n2  # ±1, derivative 0
    # cp = vec1 × vec2 = (v1y v2z, −v1x v2z, 0)
    cpx, cpy = v1y * v2z, 0.0 - v1x * v2z
    denom = cpx * cpx + cpy * cpy
    if abs(denom) <= _ROUNDOFF_ERROR:
        return False, rz
    # c2 = vec1 × cp = (v1y·0 − v1z cpy, v1z cpx − v1x·0, v1x cpy − v1y cpx)
    c2x, c2y, c2z = 0.0 - v1z * cpy, v1z * cpx, v1x * cpy - v1y * cpx
    # t = ((p1a − pt)·c2) / denom, p1a − pt = (r_x − pt_x, r_y − pt_y, p1a_z − pt_z)
    qx, qy, qz = rx - ptx, ry - pty, p1az - ptz
    t = (qx * c2x + qy * c2y + qz * c2z) / denom
    inter_z = p1az + t * v2z
    tmp[_V1X], tmp[_V1Y], tmp[_V1Z], tmp[_NV], tmp[_V2Z] = v1x, v1y, v1z, nv, v2z
    tmp[_CPX], tmp[_CPY], tmp[_DENOM] = cpx, cpy, denom
    tmp[_C2X], tmp[_C2Y], tmp[_C2Z] = c2x, c2y, c2z
    tmp[_QX], tmp[_QY], tmp[_QZ], tmp[_T] = qx, qy, qz, t
    tmp[_VX], tmp[_VY], tmp[_VZ] = vx, vy, vz
    return True, rz + 1.5 * (inter_z - rz)


@numba.njit(cache=True, nogil=True)
def _adjust_derivative(dpt, dr, dw, tmp, dz):
    """The derivative ``dz`` (k,) of the new z of a point :func:`_adjust` slid (its values in
    ``tmp``), from the derivatives of pt, r and w (3, k): the same steps, differentiated."""
    v1x, v1y, v1z, nv, v2z = tmp[_V1X], tmp[_V1Y], tmp[_V1Z], tmp[_NV], tmp[_V2Z]
    cpx, cpy, denom = tmp[_CPX], tmp[_CPY], tmp[_DENOM]
    c2x, c2y, c2z = tmp[_C2X], tmp[_C2Y], tmp[_C2Z]
    qx, qy, qz, t = tmp[_QX], tmp[_QY], tmp[_QZ], tmp[_T]
    vx, vy, vz = tmp[_VX], tmp[_VY], tmp[_VZ]
    for j in range(dz.shape[0]):
        dp1az = dr[2, j] + (dpt[2, j] - dr[2, j])
        dvx, dvy, dvz = dw[0, j] - dpt[0, j], dw[1, j] - dpt[1, j], dw[2, j] - dpt[2, j]
        dnv = (vx * dvx + vy * dvy + vz * dvz) / nv
        dv1x = (dvx - v1x * dnv) / nv
        dv1y = (dvy - v1y * dnv) / nv
        dv1z = (dvz - v1z * dnv) / nv
        dcpx, dcpy = dv1y * v2z, -dv1x * v2z
        ddenom = 2.0 * (cpx * dcpx + cpy * dcpy)
        dc2x = -(dv1z * cpy + v1z * dcpy)
        dc2y = dv1z * cpx + v1z * dcpx
        dc2z = dv1x * cpy + v1x * dcpy - dv1y * cpx - v1y * dcpx
        dqx, dqy, dqz = dr[0, j] - dpt[0, j], dr[1, j] - dpt[1, j], dp1az - dpt[2, j]
        dnum = dqx * c2x + qx * dc2x + dqy * c2y + qy * dc2y + dqz * c2z + qz * dc2z
        dt = (dnum - t * ddenom) / denom
        dz[j] = dr[2, j] + 1.5 * (dp1az + dt * v2z - dr[2, j])


@numba.njit(cache=True, nogil=True)
def _spiral_point_derivative(a1x, a1y, d1, c, sn, f0, f1, dtheta, dax, dw):
    """The derivative ``dw`` (3, k) of w = rotate(r1, f0·θ about z) + z·(f1·Δz) (r1's values
    ``a1x``, ``a1y``, derivatives ``d1``; c, sn the cosine and sine of f0·θ)."""
    for j in range(d1.shape[1]):
        dang = f0 * dtheta[j]
        dw[0, j] = d1[0, j] * c - d1[1, j] * sn - (a1x * sn + a1y * c) * dang
        dw[1, j] = d1[1, j] * c + d1[0, j] * sn + (a1x * c - a1y * sn) * dang
        dw[2, j] = d1[2, j] + f1 * dax[j]


@numba.njit(cache=True, nogil=True)
def spiral_adjust_lanes(p, dp, s, ds, r1, dr1, r2, dr2, radius, long_wrap):
    """Every lane's axial tangency iteration (values (n, 3), derivatives (n, 3, k), ``radius``
    (n,) each lane's cylinder [m]).

    ``r1``, ``dr1``, ``r2``, ``dr2`` are updated in place; returns the helix lengths (n,) and
    their derivatives (n, k). The values are computed on scalars (what costs least per
    iteration; with k = 0 nothing else is done), the derivatives beside them.
    """
    n = p.shape[0]
    k = dp.shape[2]
    length = np.zeros(n)
    dlength = np.zeros((n, k))
    dw = np.empty((3, k))
    dtheta = np.empty(k)
    dax = np.empty(k)
    dz = np.empty(k)
    tmp = np.empty(_N_SCRATCH)
    for i in range(n):
        sense = -1.0 if long_wrap[i] else 1.0
        rad = radius[i]
        d1, d2 = dr1[i], dr2[i]
        a1x, a1y, a1z = r1[i, 0], r1[i, 1], r1[i, 2]
        a2x, a2y, a2z = r2[i, 0], r2[i, 1], r2[i, 2]
        # only the points' z moves: the angle, and the rotations of one segment count
        # (cached), are the same at every iteration
        y = a1x * a2y - a1y * a2x
        x = a1x * a2x + a1y * a2y
        theta = math.atan2(y, x)
        xy2 = x * x + y * y
        if long_wrap[i]:
            theta = 2.0 * math.pi - theta
        rt = rad * theta
        seg_cached = 0
        t = c1 = s1 = c2 = s2 = 0.0
        for iterations in range(101):
            axd = a2z - a1z
            for j in range(k):
                dax[j] = d2[2, j] - d1[2, j]
                dy = d1[0, j] * a2y + a1x * d2[1, j] - d1[1, j] * a2x - a1y * d2[0, j]
                dx = d1[0, j] * a2x + a1x * d2[0, j] + d1[1, j] * a2y + a1y * d2[1, j]
                dtheta[j] = (x * dy - y * dx) / xy2
            if long_wrap[i]:
                for j in range(k):
                    dtheta[j] = -dtheta[j]
            li = math.sqrt(rt**2 + axd**2)
            length[i] = li
            for j in range(k):
                dlength[i, j] = (rad * rt * dtheta[j] + axd * dax[j]) / li
            n_seg = max(int(li / 0.002), 1)
            if n_seg < 2 or iterations >= 100:
                break
            if n_seg != seg_cached:
                t = 1.0 / n_seg
                ang1, ang2 = (sense * t) * theta, (sense * (1.0 - t)) * theta
                c1, s1 = math.cos(ang1), math.sin(ang1)
                c2, s2 = math.cos(ang2), math.sin(ang2)
                seg_cached = n_seg
            # w = rotate(r1, sense·t·θ about z) + z·(t·Δz); OpenSim 4.6 builds the second
            # point from the r1 just adjusted (see cylinder._spiral_adjust)
            f0, f1 = sense * t, t
            c, sn = c1, s1
            wx = a1x * c + (0.0 - a1y) * sn
            wy = a1y * c + a1x * sn
            wz = a1z * c + a1z * (1.0 - c) + f1 * axd
            adj1, z = _adjust(p[i, 0], p[i, 1], p[i, 2], a1x, a1y, a1z, wx, wy, wz, tmp)
            if adj1:
                if k:
                    _spiral_point_derivative(a1x, a1y, d1, c, sn, f0, f1, dtheta, dax, dw)
                    _adjust_derivative(dp[i], d1, dw, tmp, dz)
                    d1[2, :] = dz
                a1z = z
            f0, f1 = sense * (1.0 - t), 1.0 - t
            c, sn = c2, s2
            wx = a1x * c + (0.0 - a1y) * sn
            wy = a1y * c + a1x * sn
            wz = a1z * c + a1z * (1.0 - c) + f1 * axd
            adj2, z = _adjust(s[i, 0], s[i, 1], s[i, 2], a2x, a2y, a2z, wx, wy, wz, tmp)
            if adj2:
                if k:
                    _spiral_point_derivative(a1x, a1y, d1, c, sn, f0, f1, dtheta, dax, dw)
                    _adjust_derivative(ds[i], d2, dw, tmp, dz)
                    d2[2, :] = dz
                a2z = z
            if not (adj1 or adj2):
                break
        r1[i, 2] = a1z
        r2[i, 2] = a2z
    return length, dlength
