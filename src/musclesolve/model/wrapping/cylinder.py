"""WrapCylinder: ``WrapCylinder::wrapLine``.

The single-wrap closed form (numpy and CasADi) and the axial iteration of paths with several
wrap objects.

See :mod:`musclesolve.model.wrapping` for OpenSim's method and its sources.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from musclesolve.errors import InputError
from musclesolve.model.wrapping._jet import (
    Jet,
    atan2,
    concat,
    copy_of,
    cos,
    cross,
    norm,
    ops_for,
    sin,
    sqrt,
    stack,
    sum_of,
    value,
    where,
    zeros_like_jet,
)
from musclesolve.model.wrapping._ops import Ops, assemble_casadi, ca_ops
from musclesolve.model.wrapping.objects import (
    DBL_EPS,
    INSIDE_RADIUS,
    LINE_EPSILON,
    MANDATORY_WRAP,
    NO_WRAP,
    ROUNDOFF_ERROR,
    WRAPPED,
    FloatArray,
    WrapCylinder,
)
from musclesolve.model.wrapping.segment import SegmentWrap, finish, points_or_jet


def _intersect_lines(o: Ops, p1: Any, p2: Any, p3: Any, p4: Any) -> tuple[Any, Any, Any, Any]:
    """WrapMath::IntersectLines: closest points of lines p1p2 and p3p4 (params s, t)."""
    vec1, mag1 = o.normalize_or_zero(o.sub(p2, p1))
    vec2, _ = o.normalize_or_zero(o.sub(p4, p3))
    cp = o.cross(vec1, vec2)
    denom = o.dot(cp, cp)
    parallel = o.fabs(denom) <= ROUNDOFF_ERROR
    dsafe = o.where(parallel, 1.0, denom)
    d0 = o.sub(p3, p1)
    t = o.dot(d0, o.cross(vec1, cp)) / dsafe
    s = o.dot(d0, o.cross(vec2, cp)) / dsafe
    pint2 = o.add(p3, o.scale(t, vec2))
    pint1 = o.add(p1, o.scale(s, vec1))
    s = s / o.where(mag1 > 0.0, mag1, 1.0)
    # parallel lines: OpenSim returns s = t = NaN, which fails every later test (no wrap)
    s = o.where(parallel, -1.0, s)
    return pint1, s, pint2, parallel


def _cylinder_core(o: Ops, p: Any, s: Any, radius: Any, length: Any, axis: int, sign: int):
    """WrapCylinder::wrapLine up to the tangent points (single-wrap), any backend.

    Returns ``(status, r1, r2, long_wrap, surface_length)``; surface_length is the singleWrap
    helix length ``sqrt((r*theta)**2 + dz**2)``.
    """
    r = radius  # a float, or a CasADi symbol (cylinder_segment_casadi)
    r2_ = r * r
    zero = 0.0 * p[0]
    # sign: 0 (unconstrained) or ±1, or a symbol (tools/make_wrap_kernels.py: either sign)
    constrained = not isinstance(sign, (int, float)) or sign != 0
    # abort if either point is inside the (infinite) cylinder
    inside = o.lor(p[0] * p[0] + p[1] * p[1] < r2_, s[0] * s[0] + s[1] * s[1] < r2_)
    cyl0 = (zero, zero, zero - 0.5 * length)
    cyl1 = (zero, zero, zero + 0.5 * length)
    near12, t12, near00, _ = _intersect_lines(o, p, s, cyl0, cyl1)
    dn12 = o.sub(near12, near00)
    hits = o.land(o.dot(dn12, dn12) < r2_, o.land(t12 > 0.0, t12 < 1.0))

    # points on the axis closest to p and s
    p11 = (zero, zero, p[2])
    p22 = (zero, zero, s[2])

    def tangent_candidates(pt: Any, pax: Any) -> tuple[Any, Any, Any]:
        vv, dist_ax = o.normalize_or_zero(o.sub(pt, pax))
        dsafe = o.where(dist_ax > 0.0, dist_ax, 1.0)
        d = r * (r / dsafe)
        pp = o.add(pax, o.scale(d, vv))
        h = o.sqrt(o.where(r2_ - d * d > 0.0, r2_ - d * d, 0.0))
        uu = o.cross((zero, zero, zero + 1.0), vv)
        return o.add(pp, o.scale(h, uu)), o.sub(pp, o.scale(h, uu)), dist_ax

    r1a, r1b, p11_dist = tangent_candidates(p, p11)
    r2a, r2b, p22_dist = tangent_candidates(s, p22)

    far_side = zero > 1.0  # False
    long_wrap = zero > 1.0
    if not constrained:
        status = o.where(inside, INSIDE_RADIUS, o.where(hits, MANDATORY_WRAP, NO_WRAP))
        n1a = o.normalize_or_zero(o.sub(r1a, p11))[0]
        n1b = o.normalize_or_zero(o.sub(r1b, p11))[0]
        n2a = o.normalize_or_zero(o.sub(r2a, p22))[0]
        n2b = o.normalize_or_zero(o.sub(r2b, p22))[0]
        d1, d2, d3, d4 = o.dot(n1a, n2a), o.dot(n1a, n2b), o.dot(n1b, n2a), o.dot(n1b, n2b)
        c1 = o.land(d1 > d2, o.land(d1 > d3, d1 > d4))
        c2 = o.land(d2 > d3, d2 > d4)
        c3 = d3 > d4
        r1 = o.vwhere(c1, r1a, o.vwhere(c2, r1a, o.vwhere(c3, r1b, r1b)))
        r2 = o.vwhere(c1, r2a, o.vwhere(c2, r2b, o.vwhere(c3, r2a, r2b)))
    else:
        sp, ss = o.dsign(p[axis]), o.dsign(s[axis])
        either = o.lor(sp == sign, ss == sign)
        crosses = o.land(sp != ss, o.dsign(near12[axis]) != sign)
        # either point on the active side: mandatory if the line hits the cylinder, else
        # 'wrapped' if the points straddle the plane and the closest line point is inactive,
        # else no wrap. Both points on the inactive side: 'wrapped' (OpenSim's initial code).
        st = o.where(hits, MANDATORY_WRAP, o.where(crosses, WRAPPED, NO_WRAP))
        status = o.where(inside, INSIDE_RADIUS, o.where(either, st, WRAPPED))
        r1am, r1bm = o.sub(r1a, p11), o.sub(r1b, p11)
        r2am, r2bm = o.sub(r2a, p22), o.sub(r2b, p22)

        def ang(u: Any, v: Any) -> Any:
            den = o.norm(u) * o.norm(v)
            return o.safe_acos(o.dot(u, v) / o.where(den > 0.0, den, 1.0))

        alpha = ang(r1am, r2bm)
        beta = ang(r1bm, r2am)
        a_gt_b = alpha > beta
        s1a = o.dsign(r1a[axis]) == sign
        s1b = o.dsign(r1b[axis]) == sign
        s2a = o.dsign(r2a[axis]) == sign
        s2b = o.dsign(r2b[axis]) == sign
        # choice "B": r1 = r1b, r2 = r2a, far = not (alpha > beta)
        # choice "A": r1 = r1a, r2 = r2b, far = alpha > beta
        both1 = o.land(s1a, s1b)
        only1a = o.land(s1a, o.lnot(s1b))
        only1b = o.land(o.lnot(s1a), s1b)
        # neither r1 candidate active:
        none_b = s2a
        none_a = o.land(o.lnot(s2a), s2b)
        choose_b = o.where(
            both1,
            s2a,
            o.where(
                only1a,
                zero > 1.0,
                o.where(
                    only1b,
                    zero < 1.0,
                    o.where(none_b, zero < 1.0, o.where(none_a, zero > 1.0, o.lnot(a_gt_b))),
                ),
            ),
        )
        far_a = a_gt_b
        far_b = o.lnot(a_gt_b)
        none_any = o.land(o.lnot(o.lor(s1a, s1b)), o.lnot(o.lor(s2a, s2b)))
        far_side = o.where(none_any, zero < 1.0, o.where(choose_b, far_b, far_a))
        r1 = o.vwhere(choose_b, r1b, r1a)
        r2 = o.vwhere(choose_b, r2a, r2b)
        sum_musc = o.add(o.sub(r1, p), o.sub(r2, s))
        sum_r = o.add(o.sub(r1, p11), o.sub(r2, p22))
        long_wrap = o.dot(sum_r, sum_musc) < 0.0

    # apex edge of the cylinder
    denom = p11_dist + p22_dist
    tt = p11_dist / o.where(denom > 0.0, denom, 1.0)
    mpt = o.add(p, o.scale(tt, o.sub(s, p)))
    axispt = (zero, zero, mpt[2])
    l1 = o.normalize_or_zero(o.sub(p, axispt))[0]
    l2 = o.normalize_or_zero(o.sub(s, axispt))[0]
    pn = o.normalize(o.cross(l1, l2))
    pn = o.normalize_or_zero(pn)[0]
    dnv = (zero, zero, zero + 1.0)
    vert1 = o.normalize_or_zero(o.cross(dnv, pn))[0]
    vert2 = o.normalize_or_zero(o.cross(pn, dnv))[0]
    apex1 = o.add(axispt, o.scale(r, vert1))
    apex2 = o.add(axispt, o.scale(r, vert2))
    e1, e2 = o.sub(mpt, apex1), o.sub(mpt, apex2)
    nearer1 = o.dot(e1, e1) < o.dot(e2, e2)
    pick1 = o.where(far_side, o.lnot(nearer1), nearer1)
    apex = o.vwhere(pick1, apex1, apex2)

    # slide r1/r2 along the axis onto the plane (p, s, apex)
    uu = o.normalize_or_zero(o.sub(p, apex))[0]
    vv = o.normalize_or_zero(o.sub(s, apex))[0]
    pn = o.normalize(o.cross(uu, vv))
    dpl = -o.dot(p, pn)

    def slide(rr: Any) -> tuple[Any, Any]:
        # IntersectLineSegPlane(rr - 10 dn, rr + 10 dn, pn, dpl)
        a0 = (rr[0], rr[1], rr[2] - 10.0)
        dotprod = 20.0 * pn[2]
        ok = o.fabs(dotprod) >= LINE_EPSILON
        dps = o.where(ok, dotprod, 1.0)
        tl = (-dpl - o.dot(pn, a0)) / dps
        ok = o.land(ok, o.land(tl >= -LINE_EPSILON, tl <= 1.0 + LINE_EPSILON))
        inter = (rr[0], rr[1], a0[2] + tl * 20.0)
        return inter, ok

    r1p, ok1 = slide(r1)
    r2p, ok2 = slide(r2)
    # OpenSim: GetClosestPointOnLineToPoint(r1p, p11, p22, ...) uses p22 as the line
    # *direction* (the z axis, unless p22.z == 0); the point on the axis is (0, 0, r1p.z).
    dz12 = s[2] - p[2]
    ok1 = o.land(ok1, (r1p[2] - s[2]) * (r1p[2] - s[2]) < dz12 * dz12)
    ok2 = o.land(ok2, (r2p[2] - p[2]) * (r2p[2] - p[2]) < dz12 * dz12)
    r1 = o.vwhere(ok1, r1p, r1)
    r2 = o.vwhere(ok2, r2p, r2)

    half = 0.5 * length
    out1 = o.lor(r1[2] < -half, r1[2] > half)
    out2 = o.lor(r2[2] < -half, r2[2] > half)
    status = o.where(o.land(status >= WRAPPED, o.land(out1, out2)), NO_WRAP, status)

    # single-wrap spiral length
    surf = _spiral_length(o, r1, r2, r, long_wrap)
    return status, r1, r2, long_wrap, surf


def _spiral_length(o: Ops, r1: Any, r2: Any, r: float, long_wrap: Any) -> Any:
    """WrapCylinder::_make_spiral_path length: ``sqrt((r*theta)**2 + dz**2)``."""
    # OpenSim 4.6: theta = atan2((u x v) . z, u . v), signed; 2 pi - theta for a long wrap
    theta = o.atan2(r1[0] * r2[1] - r1[1] * r2[0], r1[0] * r2[0] + r1[1] * r2[1])
    theta = o.where(long_wrap, 2.0 * math.pi - theta, theta)
    x = r * theta
    y = r2[2] - r1[2]
    return o.sqrt(x * x + y * y)


def cylinder_wrap(cyl: WrapCylinder, p: Any, s: Any, *, single_wrap: bool = True) -> SegmentWrap:
    """Wrap segment P->S over a cylinder, as ``WrapCylinder::wrapLine``, all frames at once.

    Parameters
    ----------
    cyl : WrapCylinder
    p, s : array_like, (n_frames, 3)
        Segment end points in the cylinder's frame [m].
    single_wrap : bool
        True when the path has only this wrap object (OpenSim then uses the closed-form helix
        through the tangent points); False reproduces the axial tangency iteration OpenSim runs
        when a path has several wrap objects (all wrapped frames at once, each iterating as
        it would alone).

    Returns
    -------
    SegmentWrap
    """
    pa, sa = points_or_jet(p, "cylinder_wrap p"), points_or_jet(s, "cylinder_wrap s")
    return _wrap_runs((cyl,), (0, pa.shape[0]), pa, sa, single_wrap)


def cylinder_wrap_runs(
    cyls: Sequence[WrapCylinder],
    bounds: Sequence[int],
    p: Any,
    s: Any,
    *,
    single_wrap: bool = True,
) -> SegmentWrap:
    """:func:`cylinder_wrap` of lanes over several cylinders in one call.

    Parameters
    ----------
    cyls : sequence of WrapCylinder
    bounds : sequence of int, len(cyls) + 1
        Lanes ``bounds[g]`` to ``bounds[g + 1]`` (consecutive runs) wrap over ``cyls[g]``.
    p, s : array_like, (n_lanes, 3)
        Segment end points, each lane's in its own cylinder's frame [m].
    single_wrap : bool
        As :func:`cylinder_wrap`.

    Returns
    -------
    SegmentWrap
        That of one :func:`cylinder_wrap` per run, concatenated (every step is per lane): the
        compiled closed form runs once per cylinder, the axial tangency iteration once for all
        lanes (each with its cylinder's radius), everything around them once.
    """
    b = [int(x) for x in bounds]
    pa, sa = points_or_jet(p, "cylinder_wrap_runs p"), points_or_jet(s, "cylinder_wrap_runs s")
    if len(b) != len(cyls) + 1 or b[0] != 0 or b[-1] != pa.shape[0] or np.any(np.diff(b) < 0):
        raise InputError(
            f"cylinder_wrap_runs: bounds {b} do not split {pa.shape[0]} lanes into "
            f"{len(cyls)} consecutive runs"
        )
    return _wrap_runs(tuple(cyls), tuple(b), pa, sa, single_wrap)


def _wrap_runs(
    cyls: tuple[WrapCylinder, ...],
    bounds: tuple[int, ...],
    pa: Any,
    sa: Any,
    single_wrap: bool,
) -> SegmentWrap:
    """:func:`cylinder_wrap_runs` on checked points."""
    runs = [(c, slice(bounds[g], bounds[g + 1])) for g, c in enumerate(cyls)]
    if _LANES_COMPILED:
        status, r1a, r2a, long_wrap, surf = _cylinder_lanes_compiled(runs, pa, sa)
    else:
        parts = [_closed_form(cyl, pa[m], sa[m]) for cyl, m in runs]
        if len(parts) == 1:
            status, r1a, r2a, long_wrap, surf = parts[0]
        else:
            status, r1a, r2a, long_wrap, surf = (concat([p[c] for p in parts]) for c in range(5))
    status = np.asarray(status, dtype=np.int64)
    if not single_wrap:
        long_wrap = np.broadcast_to(np.asarray(long_wrap, dtype=bool), status.shape)
        if not isinstance(surf, Jet):
            surf = np.array(np.broadcast_to(surf, status.shape))
        ks = np.flatnonzero(status >= WRAPPED)
        if ks.size:
            # every wrapped frame iterates as _spiral_adjust would alone, all at once
            if len(runs) == 1:
                radius: Any = runs[0][0].radius
            else:
                radius = np.repeat([float(c.radius) for c in cyls], np.diff(bounds))[ks]
            r1a[ks], r2a[ks], surf[ks] = _spiral_adjust_batch(
                pa[ks], sa[ks], r1a[ks], r2a[ks], radius, long_wrap[ks]
            )
    return finish(status, r1a, r2a, surf, pa, sa)


def _closed_form(cyl: WrapCylinder, pa: Any, sa: Any) -> tuple[Any, Any, Any, Any, Any]:
    """``_cylinder_core`` over the lanes of one cylinder, in CasADi or in numpy (jets):
    status, r1, r2 (n, 3), long_wrap (n,), surface."""
    k = max((x.d.shape[-1] for x in (pa, sa) if isinstance(x, Jet)), default=0)
    if _LANES_IN_CASADI and (k == 0 or k > _LANES_MIN_DIRECTIONS):
        return _cylinder_lanes(cyl, pa, sa)
    o = ops_for(pa, sa)
    pt = (pa[:, 0], pa[:, 1], pa[:, 2])
    st = (sa[:, 0], sa[:, 1], sa[:, 2])
    with np.errstate(all="ignore"):
        status, r1, r2, long_wrap, surf = _cylinder_core(
            o, pt, st, cyl.radius, cyl.length, cyl.wrap_axis, cyl.wrap_sign
        )
    r1a = stack(r1, axis=-1)
    r2a = stack(r2, axis=-1)
    if not isinstance(surf, Jet):
        surf = np.asarray(surf, dtype=np.float64)
        r1a = r1a.astype(np.float64)
        r2a = r2a.astype(np.float64)
    long_wrap = np.broadcast_to(np.asarray(long_wrap, dtype=bool), (pa.shape[0],))
    return np.asarray(status, dtype=np.int64), r1a, r2a, long_wrap, surf


#: Evaluate the closed-form part of :func:`cylinder_wrap` (``_cylinder_core``) with CasADi over
#: all lanes, derivatives by the chain rule through its Jacobian w.r.t. the two points; False:
#: numpy (jets). The same operations: the results agree to round-off.
_LANES_IN_CASADI = True
#: ... for values, and for jets with more directions than this: the Jacobian costs ~3100
#: virtual-machine instructions per lane (measured 12 ms for 128 lanes), the numpy jets a
#: fixed ~3 ms of Python per call growing slowly with k (arm26: k = 2, rlu-run: up to 13).
_LANES_MIN_DIRECTIONS = 4
_LANE_BUFFERS: dict[Any, Any] = {}
#: Evaluate ``_cylinder_core`` and its Jacobian in the compiled kernels of
#: :mod:`._cylinder_lanes_kernel` (CasADi's instructions for it, written out as Numba code by
#: tools/make_wrap_kernels.py: the same operations, 1–4 µs per lane against ~90 µs in CasADi's
#: virtual machine); False: CasADi as above (for the tests).
_LANES_COMPILED = True
#: Run the compiled kernels (lanes and axial iteration) as C from the compiled-function cache
#: when it has them (:mod:`._native`: the same operations, the same bits, no Numba import);
#: else, or False (for the tests), the Numba kernels.
_NATIVE = True


def lanes_source_stamp() -> str:
    """sha256 of the source text the compiled lane kernels are generated from
    (``_cylinder_core``, ``_spiral_length``, ``_intersect_lines``): the generated module
    records it (``SOURCE_STAMP``), and a test checks that the two agree."""
    import hashlib
    import inspect

    text = "".join(inspect.getsource(f) for f in (_cylinder_core, _spiral_length, _intersect_lines))
    return hashlib.sha256(text.encode()).hexdigest()


_LANE_KERNELS = ("lanes_x", "lanes_y", "lanes_z")


def _lanes_kernel_name(cyl: WrapCylinder) -> str:
    """The name of the compiled kernel of ``_cylinder_core`` for the quadrant of ``cyl``."""
    return "lanes_all" if cyl.wrap_sign == 0 else _LANE_KERNELS[cyl.wrap_axis]


def _lanes_kernel(cyl: WrapCylinder) -> Any:
    """The Numba kernel of ``_cylinder_core`` for the quadrant of ``cyl``."""
    from musclesolve.model.wrapping import _cylinder_lanes_kernel as K

    return _shipped(getattr(K, _lanes_kernel_name(cyl)))


def _native_kernels() -> Any:
    """:func:`._native.kernels` (None: use the Numba kernels), or None when :data:`_NATIVE`
    is False."""
    if not _NATIVE:
        return None
    from musclesolve.model.wrapping._native import kernels

    return kernels()


def native_kernels() -> Any:
    """The cylinder's C kernels (:class:`._native.NativeKernels`), or None (not in the cache
    yet, or :data:`_NATIVE` False): for callers that run a whole computation in them."""
    return _native_kernels()


def kernel_parameters(cyl: WrapCylinder) -> list[float]:
    """The numbers the C kernels take for ``cyl``: the index of its quadrant's lane kernel
    (0 ``lanes_all``, 1–3 ``lanes_x`` … ``lanes_z``), radius, length [m], quadrant sign."""
    name = _lanes_kernel_name(cyl)
    index = 0 if name == "lanes_all" else 1 + _LANE_KERNELS.index(name)
    return [float(index), float(cyl.radius), float(cyl.length), float(cyl.wrap_sign)]


@functools.cache
def _shipped(fn: Any) -> Any:
    """The Numba kernel ``fn``, made to load its machine code from the package's shipped
    cache first (compiled by the build, setup.py: :mod:`musclesolve.staticopt._precompiled`),
    then from Numba's own cache (where a compile on first use goes: ~20 s per lane kernel)."""
    from musclesolve.staticopt import _precompiled

    _precompiled.use_shipped(fn)
    return fn


@functools.cache
def _cylinder_lane_functions(axis: int, sign: int) -> tuple[Any, Any]:
    """(values, values and Jacobian) CasADi functions of ``_cylinder_core`` for one quadrant:
    (p, s, radius, length) → status, long_wrap, y = (r1, r2, surface) [, ∂y/∂(p, s)]."""
    o = ca_ops()
    p, s = ca.SX.sym("p", 3), ca.SX.sym("s", 3)
    radius, length = ca.SX.sym("radius"), ca.SX.sym("length")
    status, r1, r2, long_wrap, surf = _cylinder_core(
        o, (p[0], p[1], p[2]), (s[0], s[1], s[2]), radius, length, axis, sign
    )
    y = ca.vertcat(*r1, *r2, surf)
    lw = ca.if_else(long_wrap, 1.0, 0.0) if isinstance(long_wrap, ca.SX) else ca.SX(0.0)
    args = [p, s, radius, length]
    values = ca.Function("cylinder_lanes", args, [status, lw, y])
    jac = ca.Function("cylinder_lanes_jac", args, [status, lw, y, ca.jacobian(y, ca.vertcat(p, s))])
    return values, jac


def _cylinder_lanes_compiled(
    runs: Sequence[tuple[WrapCylinder, slice]], pa: Any, sa: Any
) -> tuple[Any, Any, Any, Any, Any]:
    """``_cylinder_core`` over all lanes in the compiled kernels, one call per run of lanes
    (``runs``: each cylinder with its lanes, consecutive): status, r1, r2 (n, 3), long_wrap,
    surface, as jets (the chain rule through ∂(r1, r2, surface)/∂(p, s)) when the points are
    jets."""
    n = pa.shape[0]
    jets = isinstance(pa, Jet) or isinstance(sa, Jet)
    out = np.empty((n, 51))
    pv = np.ascontiguousarray(pa.v if isinstance(pa, Jet) else pa, dtype=np.float64)
    sv = np.ascontiguousarray(sa.v if isinstance(sa, Jet) else sa, dtype=np.float64)
    native = _native_kernels()
    if native is not None:
        native.lanes_runs(
            [
                (_lanes_kernel_name(c), m.start, m.stop, c.radius, c.length, c.wrap_sign)
                for c, m in runs
            ],
            pv,
            sv,
            out,
            values_only=not jets,
        )
    else:
        for cyl, m in runs:
            if m.stop > m.start:
                _lanes_kernel(cyl)(
                    pv[m], sv[m], float(cyl.radius), float(cyl.length), float(cyl.wrap_sign), out[m]
                )
    status = np.rint(out[:, 0]).astype(np.int64)
    lw = out[:, 1] > 0.5
    y = out[:, 2:9]
    if not jets:
        return status, y[:, 0:3].copy(), y[:, 3:6].copy(), lw, y[:, 6].copy()
    dy = out[:, 9:].reshape(n, 6, 7).transpose(0, 2, 1)  # column-major 7 x 6
    return _chain(status, lw, y, dy, pa, sa)


def _cylinder_lanes(cyl: WrapCylinder, pa: Any, sa: Any) -> tuple[Any, Any, Any, Any, Any]:
    """``_cylinder_core`` over all lanes in CasADi: status, r1, r2 (n, 3), long_wrap, surface,
    as jets (the chain rule through ∂(r1, r2, surface)/∂(p, s)) when the points are jets."""
    from musclesolve.model.compiled import evaluate

    n = pa.shape[0]
    jets = isinstance(pa, Jet) or isinstance(sa, Jet)
    values, jac = _cylinder_lane_functions(cyl.wrap_axis, cyl.wrap_sign)
    # lanes padded to a power of two (copies of the first lane), so that a few mapped
    # functions serve every count of lanes (the passes of multi-object paths vary it)
    m = 1 << max(int(n - 1).bit_length(), 0) if n > 0 else 0
    pad = np.r_[np.arange(n), np.zeros(m - n, dtype=np.intp)]
    pv = (pa.v if isinstance(pa, Jet) else pa)[pad]
    sv = (sa.v if isinstance(sa, Jet) else sa)[pad]
    rad, ln = np.full(m, float(cyl.radius)), np.full(m, float(cyl.length))
    with np.errstate(all="ignore"):
        if not jets:
            st, lwv, y = evaluate(values, m, pv, sv, rad, ln, cache=_LANE_BUFFERS)
        else:
            st, lwv, y, dy = evaluate(jac, m, pv, sv, rad, ln, cache=_LANE_BUFFERS)
            dy = dy[:n]
    lw = lwv.reshape(m)[:n] > 0.5
    y = y.reshape(m, 7)[:n]
    status = np.rint(st.reshape(m)[:n]).astype(np.int64)
    if not jets:
        return status, y[:, 0:3].copy(), y[:, 3:6].copy(), lw, y[:, 6].copy()
    return _chain(status, lw, y, dy.reshape(n, 7, 6), pa, sa)


def _chain(status: Any, lw: Any, y: Any, dy: Any, pa: Any, sa: Any) -> tuple[Any, ...]:
    """The lanes' results as jets: ∂(r1, r2, surface)/∂(p, s) (n, 7, 6) times the points'
    derivatives."""
    n = len(status)
    k = (pa if isinstance(pa, Jet) else sa).d.shape[-1]
    dps = np.concatenate(
        [x.d if isinstance(x, Jet) else np.zeros((n, 3, k)) for x in (pa, sa)], axis=1
    )
    with np.errstate(all="ignore"):
        d = np.einsum("nij,njk->nik", dy, dps)
    return (
        status,
        Jet(y[:, 0:3].copy(), d[:, 0:3]),
        Jet(y[:, 3:6].copy(), d[:, 3:6]),
        lw,
        Jet(y[:, 6].copy(), d[:, 6]),
    )


def cylinder_wrap_casadi(cyl: WrapCylinder, p: Any, s: Any) -> tuple[Any, Any]:
    """Single-wrap cylinder segment length as a CasADi expression.

    Parameters
    ----------
    cyl : WrapCylinder
    p, s : casadi.SX or casadi.MX (3x1)
        Segment end points in the cylinder's frame [m].

    Returns
    -------
    length : casadi expression
        Wrapped length ``|p - r1| + helix + |r2 - s|`` where the wrap is active, else
        ``|p - s|`` [m]; the same function as :func:`cylinder_wrap` (``single_wrap=True``).
    active : casadi expression
        1 where the segment wraps (``status >= WRAPPED``), else 0.
    """
    o = ca_ops()
    pt = (p[0], p[1], p[2])
    st = (s[0], s[1], s[2])
    status, r1, r2, _, surf = _cylinder_core(
        o, pt, st, cyl.radius, cyl.length, cyl.wrap_axis, cyl.wrap_sign
    )
    return assemble_casadi(o, pt, st, status, r1, r2, surf)


def cylinder_segment_casadi(cyl: WrapCylinder, p: Any, s: Any) -> tuple[Any, Any, Any, Any]:
    """Single-wrap ``WrapCylinder::wrapLine`` of segment P->S as CasADi expressions (object
    frame, 3×1): ``(status, r1, r2, surface_length)``, the tangent points 3×1 [m].

    The expression is built once per quadrant (radius and length are inputs of a cached
    CasADi Function) and expanded in C++ for each call."""
    f = _cylinder_segment_function(cyl.wrap_axis, cyl.wrap_sign)
    status, r1, r2, surf = f(p, s, cyl.radius, cyl.length)
    return status, r1, r2, surf


@functools.cache
def _cylinder_segment_function(axis: int, sign: int) -> Any:
    o = ca_ops()
    p, s = ca.SX.sym("p", 3), ca.SX.sym("s", 3)
    radius, length = ca.SX.sym("radius"), ca.SX.sym("length")
    status, r1, r2, _, surf = _cylinder_core(
        o, (p[0], p[1], p[2]), (s[0], s[1], s[2]), radius, length, axis, sign
    )
    return ca.Function(
        "cylinder_segment",
        [p, s, radius, length],
        [status, ca.vertcat(*r1), ca.vertcat(*r2), surf],
    )


def _rotate_about(v: Any, axis: FloatArray, angle: Any) -> Any:
    """Rodrigues rotation of v about a unit axis by angle [rad]."""
    c, sn = cos(angle), sin(angle)
    return v * c + cross(axis, v) * sn + axis * sum_of(axis * v) * (1.0 - c)


def _closest_on_line(pt: Any, line_pt: Any, line: Any) -> Any:
    """WrapMath::GetClosestPointOnLineToPoint (``line`` need not be unit)."""
    v2 = line / norm(line)
    return line_pt + sum_of((pt - line_pt) * v2) * v2


def _intersect_lines_np(p1: Any, p2: Any, p3: Any, p4: Any) -> Any:
    vec1 = p2 - p1
    vec1 = vec1 / norm(vec1)
    vec2 = p4 - p3
    n2 = norm(vec2)
    if n2 == 0.0:
        return None
    vec2 = vec2 / n2
    cp = cross(vec1, vec2)
    denom = sum_of(cp * cp)
    if abs(float(value(denom))) <= ROUNDOFF_ERROR:
        return None
    t = sum_of((p3 - p1) * cross(vec1, cp)) / denom
    return p3 + t * vec2


def _spiral_adjust(
    p: Any, s: Any, r1: Any, r2: Any, radius: float, long_wrap: bool
) -> tuple[Any, Any, Any]:
    """``_make_spiral_path`` with tangent adjustment (multi-object paths), one frame.

    The one-frame statement of the method; :func:`cylinder_wrap` runs
    :func:`_spiral_adjust_batch`, which the tests check against this.

    ``p``, ``s``, ``r1``, ``r2`` are (3,) arrays or jets; r1 and r2 are adjusted in place.
    """
    dn = np.array([0.0, 0.0, 1.0])
    sense = -1.0 if long_wrap else 1.0
    threshold = 0.1 * math.pi / 180.0  # TANGENCY_THRESHOLD
    length: Any = 0.0
    for iterations in range(101):  # MAX_ITERATIONS = 100 adjustments
        axial_dist = r2[2] - r1[2]
        theta = atan2(r1[0] * r2[1] - r1[1] * r2[0], r1[0] * r2[0] + r1[1] * r2[1])
        if long_wrap:
            theta = 2.0 * math.pi - theta
        length = sqrt((radius * theta) ** 2 + axial_dist**2)
        n_seg = max(int(float(value(length)) / 0.002), 1)
        if n_seg < 2 or iterations >= 100:
            break
        t = 1.0 / n_seg

        # OpenSim 4.6 (CalcSpiralWrapPoint): rotate the *current* r1 about the axis and
        # translate along it; its lambda reads r1 by reference, so the point used to adjust r2
        # is built from the r1 that was just adjusted (reproduced here).
        w1 = _rotate_about(r1, dn, sense * t * theta) + dn * (t * axial_dist)
        adj1 = _adjust_tangent_point(p, dn, r1, w1, threshold)
        w2 = _rotate_about(r1, dn, sense * (1.0 - t) * theta) + dn * ((1.0 - t) * axial_dist)
        adj2 = _adjust_tangent_point(s, dn, r2, w2, threshold)
        if not (adj1 or adj2):
            break
    return r1, r2, length


def _normalize_or_zero3(v: Any) -> Any:
    n = norm(v)
    return v / n if float(value(n)) >= DBL_EPS else v * 0.0


def _adjust_tangent_point(pt1: Any, dn: FloatArray, r1: Any, w1: Any, threshold: float) -> bool:
    """WrapCylinder::_adjust_tangent_point: slide r1 axially (in place) if not tangent."""
    pr = _normalize_or_zero3(value(r1) - value(pt1))
    rw = _normalize_or_zero3(value(w1) - value(r1))
    alpha = math.acos(min(1.0, max(-1.0, float(pr @ dn))))
    omega = math.acos(min(1.0, max(-1.0, float(rw @ dn))))
    if abs(alpha - omega) <= threshold:
        return False
    p1a = _closest_on_line(pt1, r1, dn)
    w1a = _closest_on_line(w1, r1, dn)
    inter = _intersect_lines_np(pt1, w1, p1a, w1a)
    if inter is None:
        return False
    r1 += 1.5 * (inter - r1)
    return True


def _normalize_or_zero_rows(v: FloatArray) -> FloatArray:
    """:func:`_normalize_or_zero3` per row (values)."""
    n = np.linalg.norm(v, axis=-1)
    ok = n >= DBL_EPS
    return np.where(ok[:, None], v / np.where(ok, n, 1.0)[:, None], v * 0.0)


def _adjust_tangent_points(pt1: Any, r1: Any, w1: Any, threshold: float) -> tuple[Any, Any]:
    """:func:`_adjust_tangent_point` for rows of lanes (axis ``dn = z``).

    Returns ``(adjusted, r1)``: which lanes slid their tangent point and the new points.
    """
    pr = _normalize_or_zero_rows(value(r1) - value(pt1))
    rw = _normalize_or_zero_rows(value(w1) - value(r1))
    alpha = np.arccos(np.clip(pr[:, 2], -1.0, 1.0))
    omega = np.arccos(np.clip(rw[:, 2], -1.0, 1.0))
    adj = ~(np.abs(alpha - omega) <= threshold)
    dn = np.array([0.0, 0.0, 1.0])
    # GetClosestPointOnLineToPoint(pt, r1, dn) (|dn| = 1)
    p1a = r1 + sum_of((pt1 - r1) * dn, axis=-1)[:, None] * dn
    w1a = r1 + sum_of((w1 - r1) * dn, axis=-1)[:, None] * dn
    # IntersectLines(pt1, w1, p1a, w1a): the point on the second line
    vec1 = w1 - pt1
    vec1 = vec1 / norm(vec1, axis=-1)[:, None]
    vec2 = w1a - p1a
    n2 = norm(vec2, axis=-1)
    adj &= ~(value(n2) == 0.0)
    vec2 = vec2 / n2[:, None]
    cp = cross(vec1, vec2)
    denom = sum_of(cp * cp, axis=-1)
    adj &= ~(np.abs(value(denom)) <= ROUNDOFF_ERROR)
    t = sum_of((p1a - pt1) * cross(vec1, cp), axis=-1) / denom
    inter = p1a + t[:, None] * vec2
    return adj, where(adj[:, None], r1 + 1.5 * (inter - r1), r1)


#: Run the axial tangency iteration in the compiled kernel (:mod:`._cylinder_kernel`); False:
#: in numpy jets (the same operations; for the tests).
_COMPILED = True


def _spiral_adjust_compiled(
    p: Any, s: Any, r1: Any, r2: Any, radius: Any, long_wrap: NDArray[np.bool_]
) -> tuple[Any, Any, Any]:
    """:func:`_spiral_adjust_batch` in the compiled kernel (values and derivatives): C from
    the cache (:mod:`._native`), else Numba's."""
    native = _native_kernels()
    if native is not None:
        kernel = native.spiral_adjust_lanes
    else:
        from musclesolve.model.wrapping._cylinder_kernel import spiral_adjust_lanes

        kernel = _shipped(spiral_adjust_lanes)
    n = len(long_wrap)
    xs = (p, s, r1, r2)
    k = next((x.d.shape[-1] for x in xs if isinstance(x, Jet)), 0)

    def split(x: Any) -> tuple[FloatArray, FloatArray]:
        if isinstance(x, Jet):
            return np.array(x.v, np.float64, order="C"), np.array(x.d, np.float64, order="C")
        return np.array(x, np.float64, order="C"), np.zeros((n, 3, k))

    (pv, pd), (sv, sd), (r1v, r1d), (r2v, r2d) = (split(x) for x in xs)
    # writable C-contiguous copies: the kernel's one compiled signature (read-only or
    # strided arrays are other Numba types and would compile another specialization), what
    # the C kernel takes
    rad = np.array(np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,)))
    lw = np.array(long_wrap, dtype=np.bool_)
    length, dlength = kernel(pv, pd, sv, sd, r1v, r1d, r2v, r2d, rad, lw)
    if k == 0 and not any(isinstance(x, Jet) for x in xs):
        return r1v, r2v, length
    return Jet(r1v, r1d), Jet(r2v, r2d), Jet(length, dlength)


def _spiral_adjust_batch(
    p: Any, s: Any, r1: Any, r2: Any, radius: Any, long_wrap: NDArray[np.bool_]
) -> tuple[Any, Any, Any]:
    """:func:`_spiral_adjust` for rows of lanes ((n, 3) points, values or jets), each lane
    iterating exactly as it would alone (its own iteration count and stopping test);
    ``radius`` [m] one for all lanes or one per lane (n,)."""
    if _COMPILED:
        return _spiral_adjust_compiled(p, s, r1, r2, radius, long_wrap)
    n = len(long_wrap)
    dn = np.array([0.0, 0.0, 1.0])
    sense = np.where(long_wrap, -1.0, 1.0)
    threshold = 0.1 * math.pi / 180.0  # TANGENCY_THRESHOLD
    r1, r2 = copy_of(r1), copy_of(r2)
    length = zeros_like_jet((n,), r1)
    running = np.ones(n, dtype=bool)

    def rotate(v: Any, angle: Any) -> Any:  # _rotate_about(v, dn, angle), rows
        c, sn = cos(angle), sin(angle)
        return (
            v * c[:, None]
            + cross(dn, v) * sn[:, None]
            + dn * sum_of(dn * v, axis=-1)[:, None] * (1.0 - c)[:, None]
        )

    with np.errstate(all="ignore"):
        for iterations in range(101):  # MAX_ITERATIONS = 100 adjustments
            idx = np.flatnonzero(running)
            if idx.size == 0:
                break
            r1i, r2i = r1[idx], r2[idx]
            axial_dist = r2i[:, 2] - r1i[:, 2]
            theta = atan2(
                r1i[:, 0] * r2i[:, 1] - r1i[:, 1] * r2i[:, 0],
                r1i[:, 0] * r2i[:, 0] + r1i[:, 1] * r2i[:, 1],
            )
            theta = where(long_wrap[idx], 2.0 * math.pi - theta, theta)
            rad = radius if np.ndim(radius) == 0 else np.asarray(radius)[idx]
            li = sqrt((rad * theta) ** 2 + axial_dist**2)
            length[idx] = li
            n_seg = np.maximum((value(li) / 0.002).astype(np.int64), 1)
            go = ~((n_seg < 2) | (iterations >= 100))
            running[idx[~go]] = False
            if not np.any(go):
                break
            g = np.flatnonzero(go)
            ig = idx[g]
            t = 1.0 / n_seg[g]
            th, ax, sg = theta[g], axial_dist[g], sense[ig]
            r1g, r2g = r1i[g], r2i[g]
            w1 = rotate(r1g, (sg * t) * th) + dn * (t * ax)[:, None]
            adj1, r1g = _adjust_tangent_points(p[ig], r1g, w1, threshold)
            w2 = rotate(r1g, (sg * (1.0 - t)) * th) + dn * ((1.0 - t) * ax)[:, None]
            adj2, r2g = _adjust_tangent_points(s[ig], r2g, w2, threshold)
            r1[ig] = r1g
            r2[ig] = r2g
            running[ig[~(adj1 | adj2)]] = False
    return r1, r2, length
