"""Path level: ``GeometryPath::applyWrapObjects`` over a path's wrap objects.

:func:`wrapped_path_length`; :func:`wrap_segment` dispatches one segment to its surface.

See :mod:`musclesolve.model.wrapping` for OpenSim's method and its sources.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from musclesolve.errors import InputError, ModelError
from musclesolve.model.wrapping._jet import (
    Jet,
    concat,
    norm,
    sum_of,
    value,
    where,
)
from musclesolve.model.wrapping.cylinder import (
    cylinder_wrap,
    cylinder_wrap_casadi,
    cylinder_wrap_runs,
    kernel_parameters,
    native_kernels,
)
from musclesolve.model.wrapping.ellipsoid import ellipsoid_wrap
from musclesolve.model.wrapping.objects import (
    INSIDE_RADIUS,
    MANDATORY_WRAP,
    NO_WRAP,
    WRAPPED,
    FloatArray,
    PathWrap,
    WrapCylinder,
    WrapEllipsoid,
    WrapObject,
    WrapSphere,
    WrapTorus,
)
from musclesolve.model.wrapping.segment import SegmentWrap, segment_jets
from musclesolve.model.wrapping.sphere import sphere_wrap, sphere_wrap_casadi
from musclesolve.model.wrapping.torus import torus_wrap


def wrap_segment(
    obj: WrapObject, p: Any, s: Any, *, method: str = "hybrid", single_wrap: bool = True
) -> SegmentWrap:
    """Wrap the segment P->S (object frame, (n_frames, 3) [m]) over any supported object."""
    if isinstance(obj, WrapCylinder):
        return cylinder_wrap(obj, p, s, single_wrap=single_wrap)
    if isinstance(obj, WrapSphere):
        return sphere_wrap(obj, p, s)
    if isinstance(obj, WrapEllipsoid):
        return ellipsoid_wrap(obj, p, s, method=method)
    if isinstance(obj, WrapTorus):
        return torus_wrap(obj, p, s, single_wrap=single_wrap)
    raise ModelError(
        f"wrap object {getattr(obj, 'name', obj)!r} of type {type(obj).__name__} is not "
        "supported; supported wrap objects are WrapCylinder, WrapSphere, WrapEllipsoid, WrapTorus"
    )


@dataclass(frozen=True)
class WrappedPath:
    """Result of :func:`wrapped_path_length`.

    Attributes
    ----------
    length : ndarray, (n_frames,)
        Path length with wrapping [m].
    wrap_active : ndarray of bool, (n_frames, n_wraps)
        Whether each PathWrap is wrapped in the final path.
    segment : ndarray of int, (n_frames, n_wraps)
        Index of the path point after which the wrap's two tangent points are inserted, counted
        in the original path points (-1 where not wrapped).
    r1, r2 : ndarray, (n_frames, n_wraps, 3)
        Tangent points in ground [m] (NaN where not wrapped): where they are on the wrap
        object's body (OpenSim's ``PathWrapPoint::getLocation`` in its frame).
    cached_r1, cached_r2 : ndarray, (n_frames, n_wraps, 3), or None
        The same tangent points as OpenSim's ``Point::getLocationInGround`` returns them (NaN
        where not wrapped), which is what its lengths, speeds and moment arms use. OpenSim
        caches that location (a Stage::Position cache variable) the first time it is asked for
        during the path computation, and ``PathWrapPoint::setLocation`` does not invalidate it,
        so with several wrap objects it can be an earlier pass's tangent point (see
        :func:`wrapped_path_length`). None means equal to ``r1``, ``r2`` (one wrap object).
    length_gradient : ndarray, (n_frames, k), or None
        The exact derivative of ``length`` along the k directions of the derivatives given to
        :func:`wrapped_path_length` (None when none were given).
    extras : dict
        ``"order"`` (paths with several wrap objects): (n_frames, n_points + 2·n_wraps) the
        final path of each frame as slots in path order, padded with -1: slot i < n_points is
        point i, slot n_points + 2w + s the tangent point s (0: first, 1: second) of wrap w.
    """

    length: FloatArray
    wrap_active: NDArray[np.bool_]
    segment: NDArray[np.int64]
    r1: FloatArray
    r2: FloatArray
    extras: dict[str, Any] = field(default_factory=dict)
    length_gradient: FloatArray | None = None
    cached_r1: FloatArray | None = None
    cached_r2: FloatArray | None = None


def _to_local(obj: WrapObject, rot: Any, pos: Any, x: Any) -> Any:
    """Ground points x (n,3) -> object frame, given body pose rot (n,3,3), pos (n,3)."""
    if _all_jets(rot, pos, x):
        xb = _rotate_compiled(rot, pos, x, to_local=True)
    elif isinstance(rot, Jet) or isinstance(pos, Jet) or isinstance(x, Jet):
        xb = sum_of(rot * (x - pos)[:, :, None], axis=1)
    else:
        xb = np.einsum("nji,nj->ni", rot, x - pos)  # body frame: R^T (x - p)
    rw = obj.rotation
    return (xb - np.asarray(obj.translation)) @ rw  # R_w^T (xb - t)


def _to_ground(obj: WrapObject, rot: Any, pos: Any, x: Any) -> Any:
    xb = x @ obj.rotation.T + np.asarray(obj.translation)
    if _all_jets(rot, pos, xb):
        return _rotate_compiled(rot, pos, xb, to_local=False)
    if isinstance(rot, Jet) or isinstance(pos, Jet) or isinstance(xb, Jet):
        return sum_of(rot * xb[:, None, :], axis=2) + pos
    return np.einsum("nij,nj->ni", rot, xb) + pos


#: Move jets between frames in the compiled kernel (:mod:`._frames_kernel`); False: with
#: the jets' numpy operations (the same numbers; for the tests).
_COMPILED_FRAMES = True
#: With :data:`_COMPILED_FRAMES`: the kernel as C from the compiled-function cache when it
#: has it (:mod:`._native`: the same bits, no Numba import); else, or False (for the tests),
#: Numba's.
_NATIVE_FRAMES = True


def _all_jets(rot: Any, pos: Any, x: Any) -> bool:
    """rot, pos and x are jets of one width over (n, 3, 3), (n, 3), (n, 3) (the kernel's
    case: every lane's pose and points with their derivatives)."""
    return (
        _COMPILED_FRAMES
        and isinstance(rot, Jet)
        and isinstance(pos, Jet)
        and isinstance(x, Jet)
        and rot.v.ndim == 3
        and pos.v.ndim == 2
        and x.v.ndim == 2
        and rot.d.shape[-1] == pos.d.shape[-1] == x.d.shape[-1]
        and len(rot.v) == len(pos.v) == len(x.v)
    )


def _rotate_compiled(rot: Jet, pos: Jet, x: Jet, *, to_local: bool) -> Jet:
    """``R x + p`` (``to_local`` False) or ``Rᵀ (x − p)`` of jets in the compiled kernel, as
    the jets' own operations compute them (:func:`._frames_kernel.rotate_lanes`)."""
    from musclesolve.model.wrapping._native import ellipsoid_kernel

    n, k = len(x.v), x.d.shape[-1]
    out_v, out_d = np.empty((n, 3)), np.empty((n, 3, k))

    def c(a: Any) -> Any:
        return np.ascontiguousarray(a, dtype=np.float64)

    ellipsoid_kernel("rotate_lanes", _NATIVE_FRAMES)(
        c(rot.v), c(rot.d), c(x.v), c(x.d), c(pos.v), c(pos.d), bool(to_local), out_v, out_d
    )
    return Jet(out_v, out_d)


def _seed(x: Any, dx: Any, what: str) -> Any:
    if dx is None:
        return x
    dxa = np.asarray(dx, dtype=np.float64)
    if dxa.shape[:-1] != np.shape(x):
        raise InputError(f"{what}: derivative of shape {dxa.shape}, expected {np.shape(x)} + (k,)")
    return Jet(np.asarray(x, dtype=np.float64), dxa)


@dataclass(frozen=True)
class _Wrap:
    """A PathWrap with its object looked up."""

    wrap_object: WrapObject
    method: str
    range: tuple[int, int]


def wrapped_path_length(
    points: Any,
    path_wraps: Sequence[PathWrap],
    wrap_objects: Sequence[WrapObject],
    wrap_body_rotations: Sequence[Any],
    wrap_body_positions: Sequence[Any],
    *,
    points_derivative: Any = None,
    rotations_derivative: Sequence[Any] | None = None,
    positions_derivative: Sequence[Any] | None = None,
) -> WrappedPath:
    """Length of a muscle path with wrap objects, as ``GeometryPath::applyWrapObjects``.

    Parameters
    ----------
    points : array_like, (n_frames, n_points, 3)
        The (active) path points in ground [m], in path order.
    path_wraps : sequence of PathWrap
        The path's PathWrapSet, in order.
    wrap_objects : sequence of WrapObject
        The object of each PathWrap (named by its ``wrap_object``).
    wrap_body_rotations : sequence of array_like, each (n_frames, 3, 3)
        For each PathWrap, the rotation of the wrap object's body in ground
        (``v_ground = R @ v_body``).
    wrap_body_positions : sequence of array_like, each (n_frames, 3)
        For each PathWrap, the origin of the wrap object's body in ground [m].
    points_derivative : array_like, (n_frames, n_points, 3, k), optional
        Derivatives of the points along k directions (e.g. ∂P/∂q, [m/rad]). When given (with
        ``rotations_derivative`` (each (n_frames, 3, 3, k)) and ``positions_derivative``
        (each (n_frames, 3, k)), zero when omitted), the result's ``length_gradient``
        (n_frames, k) is the exact derivative of the length along them.

    Returns
    -------
    WrappedPath

    Notes
    -----
    For each wrap object the segments between the range's first and last point are tried; the
    first ``MANDATORY_WRAP`` segment is taken, else the ``WRAPPED`` segment that lengthens the
    path least. With one object this is done once, all frames at once; with several, OpenSim's
    passes (at most 8, stopping when the length changes by less than 0.5 mm, each object
    re-wrapped on the path that includes the other objects' tangent points) are run per frame.
    Conditional/moving path points must be resolved by the caller (pass the active points).

    Derivatives are forward-mode automatic differentiation of this very computation (every
    step of OpenSim's iterations — closest points, the ellipsoid's Gauss-Newton tangent points
    and polyline, the cylinder's axial tangency adjustments — differentiated as it runs), so
    they are the exact derivative of the returned length wherever the discrete choices
    (which segment wraps, iteration counts, polyline sizes) do not change.
    """
    prep = _prepare(
        points,
        path_wraps,
        wrap_objects,
        wrap_body_rotations,
        wrap_body_positions,
        points_derivative,
        rotations_derivative,
        positions_derivative,
    )
    if isinstance(prep, WrappedPath):
        return prep
    ptsj, wraps, rots, poss, straight = prep
    if len(wraps) == 1:
        return _single_wrap(ptsj, wraps[0], rots[0], poss[0], straight)
    return _multi_wrap(ptsj, [(np.arange(ptsj.shape[0]), wraps)], rots, poss)


def _prepare(
    points: Any,
    path_wraps: Sequence[PathWrap],
    wrap_objects: Sequence[WrapObject],
    wrap_body_rotations: Sequence[Any],
    wrap_body_positions: Sequence[Any],
    points_derivative: Any,
    rotations_derivative: Sequence[Any] | None,
    positions_derivative: Sequence[Any] | None,
) -> WrappedPath | tuple[Any, list[_Wrap], list[Any], list[Any], Any]:
    """The checked inputs of :func:`wrapped_path_length` (points, wraps, body poses, as jets
    when derivatives are given, and the straight length: None for paths over several objects,
    whose passes do not use it), or its result when nothing wraps."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[2] != 3:
        raise InputError(f"points: expected shape (n_frames, n_points, 3), got {pts.shape}")
    n_frames, n_points, _ = pts.shape
    n_w = len(path_wraps)
    if len(wrap_objects) != n_w or any(
        o.name != pw.wrap_object for o, pw in zip(wrap_objects, path_wraps, strict=False)
    ):
        raise InputError(
            "wrapped_path_length: the wrap objects "
            f"{[o.name for o in wrap_objects]} are not those of the path wraps "
            f"{[pw.wrap_object for pw in path_wraps]}"
        )
    wraps = [_Wrap(o, pw.method, pw.range) for o, pw in zip(wrap_objects, path_wraps, strict=True)]
    if len(wrap_body_rotations) != n_w or len(wrap_body_positions) != n_w:
        raise InputError(
            f"wrapped_path_length: {n_w} path wraps but {len(wrap_body_rotations)} rotations and "
            f"{len(wrap_body_positions)} positions"
        )
    rots: list[Any] = [
        np.ascontiguousarray(np.broadcast_to(np.asarray(r, dtype=np.float64), (n_frames, 3, 3)))
        for r in wrap_body_rotations
    ]
    poss: list[Any] = [
        np.ascontiguousarray(np.broadcast_to(np.asarray(p, dtype=np.float64), (n_frames, 3)))
        for p in wrap_body_positions
    ]
    jet = points_derivative is not None
    if jet:
        dp = np.asarray(points_derivative, dtype=np.float64)
        k = dp.shape[-1]
        ptsj: Any = _seed(pts, dp, "points_derivative")
        for i in range(n_w):
            dr = None if rotations_derivative is None else rotations_derivative[i]
            dq = None if positions_derivative is None else positions_derivative[i]
            rots[i] = _seed(rots[i], np.zeros((n_frames, 3, 3, k)) if dr is None else dr, "rot")
            poss[i] = _seed(poss[i], np.zeros((n_frames, 3, k)) if dq is None else dq, "pos")
    else:
        ptsj = pts
    for w in wraps:
        if not isinstance(w.wrap_object, (WrapCylinder, WrapSphere, WrapEllipsoid, WrapTorus)):
            wrap_segment(w.wrap_object, np.zeros((1, 3)), np.ones((1, 3)))  # raises ModelError
    if n_w > 1 and n_points >= 2:  # (the passes over several objects need no straight length)
        return ptsj, wraps, rots, poss, None
    straight = sum_of(norm(ptsj[:, 1:] - ptsj[:, :-1], axis=2), axis=1)
    if n_w == 0 or n_points < 2:
        active_w = np.zeros((n_frames, n_w), dtype=bool)
        seg = np.full((n_frames, n_w), -1, dtype=np.int64)
        r1g = np.full((n_frames, n_w, 3), np.nan)
        r2g = np.full((n_frames, n_w, 3), np.nan)
        return _wrapped_path(straight, active_w, seg, r1g, r2g)
    return ptsj, wraps, rots, poss, straight


def wrapped_path_lengths(
    paths: Sequence[dict[str, Any]],
) -> list[WrappedPath]:
    """:func:`wrapped_path_length` of several paths, each a dict of its keyword arguments.

    Paths over several wrap objects with the same number of points and of wraps (and the
    same number of derivative directions) are computed together, their frames side by side
    as the lanes of one :func:`_multi_wrap` (the per-frame bookkeeping of OpenSim's passes
    done once for all of them; each wrap object still wraps its own lanes in one call). The
    results are those of one :func:`wrapped_path_length` per path (every step is per lane).
    """
    out: list[WrappedPath | None] = [None] * len(paths)
    batches: dict[tuple[int, ...], list[tuple[int, Any]]] = {}
    for i, kw in enumerate(paths):
        prep = _prepare(
            kw["points"],
            kw["path_wraps"],
            kw["wrap_objects"],
            kw["wrap_body_rotations"],
            kw["wrap_body_positions"],
            kw.get("points_derivative"),
            kw.get("rotations_derivative"),
            kw.get("positions_derivative"),
        )
        if isinstance(prep, WrappedPath):
            out[i] = prep
            continue
        ptsj, wraps, rots, poss, straight = prep
        if len(wraps) == 1:
            out[i] = _single_wrap(ptsj, wraps[0], rots[0], poss[0], straight)
            continue
        k = ptsj.d.shape[-1] if isinstance(ptsj, Jet) else -1
        batches.setdefault((ptsj.shape[1], len(wraps), k), []).append((i, prep))
    for members in batches.values():
        if len(members) == 1:
            i, (ptsj, wraps, rots, poss, _) = members[0]
            out[i] = _multi_wrap(ptsj, [(np.arange(ptsj.shape[0]), wraps)], rots, poss)
            continue
        sizes = [m[1][0].shape[0] for m in members]
        bounds = np.concatenate([[0], np.cumsum(sizes)])
        groups = [(np.arange(bounds[g], bounds[g + 1]), m[1][1]) for g, m in enumerate(members)]
        n_w = len(members[0][1][1])
        res = _multi_wrap(
            concat([m[1][0] for m in members]),
            groups,
            [concat([m[1][2][w] for m in members]) for w in range(n_w)],
            [concat([m[1][3][w] for m in members]) for w in range(n_w)],
        )
        for g, (i, _) in enumerate(members):
            out[i] = _lanes_of(res, slice(int(bounds[g]), int(bounds[g + 1])))
    assert all(r is not None for r in out)
    return [r for r in out if r is not None]


def _lanes_of(res: WrappedPath, lanes: slice) -> WrappedPath:
    """The rows ``lanes`` of a batched result."""

    def take(x: Any) -> Any:
        return None if x is None else x[lanes]

    return WrappedPath(
        res.length[lanes],
        res.wrap_active[lanes],
        res.segment[lanes],
        res.r1[lanes],
        res.r2[lanes],
        extras={key: x[lanes] for key, x in res.extras.items()},
        length_gradient=take(res.length_gradient),
        cached_r1=take(res.cached_r1),
        cached_r2=take(res.cached_r2),
    )


def _wrapped_path(length: Any, act: Any, seg: Any, r1: Any, r2: Any) -> WrappedPath:
    if isinstance(length, Jet):
        return WrappedPath(length.v, act, seg, value(r1), value(r2), length_gradient=length.d)
    return WrappedPath(length, act, seg, value(r1), value(r2))


def _range_indices(pw: _Wrap, n_points: int) -> tuple[int, int]:
    start = 0 if pw.range[0] < 1 else pw.range[0] - 1
    end = n_points - 1 if pw.range[1] < 1 else pw.range[1] - 1
    if not (0 <= start <= end < n_points):
        raise ModelError(
            f"PathWrap over {pw.wrap_object.name!r}: range {pw.range} is outside the path's "
            f"{n_points} points"
        )
    return start, end


def _single_wrap(pts: Any, pw: _Wrap, rot: Any, pos: Any, straight: Any) -> WrappedPath:
    n_frames = pts.shape[0]
    obj = pw.wrap_object
    if not obj.active:
        return _wrapped_path(
            straight,
            np.zeros((n_frames, 1), dtype=bool),
            np.full((n_frames, 1), -1, dtype=np.int64),
            np.full((n_frames, 1, 3), np.nan),
            np.full((n_frames, 1, 3), np.nan),
        )
    start, end = _range_indices(pw, pts.shape[1])
    best_seg = np.full(n_frames, -1, dtype=np.int64)
    best_change = np.full(n_frames, np.inf)
    best_len: Any = np.zeros(n_frames)
    best_r1: Any = np.zeros((n_frames, 3))
    best_r2: Any = np.zeros((n_frames, 3))
    mandatory_found = np.zeros(n_frames, dtype=bool)
    for j in range(start, end):
        pl = _to_local(obj, rot, pos, pts[:, j])
        sl = _to_local(obj, rot, pos, pts[:, j + 1])
        res = wrap_segment(obj, pl, sl, method=pw.method, single_wrap=True)
        length, r1, r2, _ = segment_jets(res)
        change = length - norm(pts[:, j] - pts[:, j + 1], axis=1)
        take_m = (res.status == MANDATORY_WRAP) & ~mandatory_found
        take_w = (res.status == WRAPPED) & ~mandatory_found & (change < best_change)
        take = take_m | take_w
        best_seg = np.where(take, j, best_seg)
        best_change = np.where(take_w, value(change), best_change)
        best_len = where(take, change, best_len)
        best_r1 = where(take[:, None], r1, best_r1)
        best_r2 = where(take[:, None], r2, best_r2)
        mandatory_found |= take_m
    act = best_seg >= 0
    length = straight + where(act, best_len, 0.0)
    r1g = np.where(act[:, None], value(_to_ground(obj, rot, pos, best_r1)), np.nan)
    r2g = np.where(act[:, None], value(_to_ground(obj, rot, pos, best_r2)), np.nan)
    return _wrapped_path(length, act[:, None], best_seg[:, None], r1g[:, None], r2g[:, None])


def _rows_equal(a: Any, b: Any) -> NDArray[np.bool_]:
    """Rows (first axis) of a and b equal in value and, for jets, in derivative."""
    same = np.all(value(a) == value(b), axis=tuple(range(1, np.ndim(value(a)))))
    if isinstance(a, Jet) or isinstance(b, Jet):
        da = a.d if isinstance(a, Jet) else np.zeros((*np.shape(a), b.d.shape[-1]))
        db = b.d if isinstance(b, Jet) else np.zeros((*np.shape(b), a.d.shape[-1]))
        same &= np.all(da == db, axis=tuple(range(1, da.ndim)))
    return same


class _SegmentMemo:
    """The segments one wrap of multi-object paths has wrapped, per lane (frame).

    OpenSim wraps every candidate segment of the object's range in every pass; between passes
    most segments keep both end points (the original points, and tangent points of other
    objects that came out the same), and wrapping the same segment again gives the same
    result. Results are kept per (lane, first point's slot, second point's slot) with the
    slots' versions (``version``, bumped when a point moves); a segment whose end points have
    not moved since is taken from here instead of being wrapped again (measured: half the
    segments of arm26's three-object path, a sixth of RajagopalLaiUhlrich2023's gastrocnemii).

    ``pws[g]`` is path g's PathWrap of this wrap and ``lane_group`` the path of each lane
    (:func:`_multi_wrap`'s groups): the segments of all paths are wrapped together, over
    cylinders in one :func:`~musclesolve.model.wrapping.cylinder.cylinder_wrap_runs` call.
    """

    def __init__(
        self, pws: Sequence[_Wrap], lane_group: NDArray[np.int64], n_frames: int, n_slots: int
    ) -> None:
        self.pws = list(pws)
        self.lane_group = lane_group
        self.index = np.full((n_frames, n_slots, n_slots), -1, dtype=np.int64)
        self.ver_a = np.zeros((n_frames, n_slots, n_slots), dtype=np.int64)
        self.ver_b = np.zeros((n_frames, n_slots, n_slots), dtype=np.int64)
        self.store: list[Any] | None = None  # status, reported status, r1, r2, surface
        self.size = 0

    def wrap(
        self,
        k: NDArray[np.intp],
        sa: NDArray[np.int64],
        sb: NDArray[np.int64],
        version: NDArray[np.int64],
        pa: Any,
        pb: Any,
        rot: Any,
        pos: Any,
    ) -> tuple[Any, ...]:
        """Status, reported status, tangent points and surface length (object frame) of the
        segments from slot sa to slot sb of lanes k, whose end points in ground are pa, pb
        and whose wrap body has the pose rot, pos."""
        idx = self.index[k, sa, sb]
        va, vb = version[k, sa], version[k, sb]
        hit = (idx >= 0) & (self.ver_a[k, sa, sb] == va) & (self.ver_b[k, sa, sb] == vb)
        new = np.flatnonzero(~hit)
        if len(new):
            got = self._wrap_new(k[new], pa[new], pb[new], rot[new], pos[new])
            if self.store is None:
                self.store = got
            else:
                self.store = [
                    concat([x, y]) if np.ndim(value(x)) else np.concatenate([x, y])
                    for x, y in zip(self.store, got, strict=True)
                ]
            at = self.size + np.arange(len(new))
            self.size += len(new)
            self.index[k[new], sa[new], sb[new]] = at
            self.ver_a[k[new], sa[new], sb[new]] = va[new]
            self.ver_b[k[new], sa[new], sb[new]] = vb[new]
            idx = idx.copy()
            idx[new] = at
        assert self.store is not None
        return tuple(x[idx] for x in self.store)

    def _wrap_new(self, k: NDArray[np.intp], pa: Any, pb: Any, rot: Any, pos: Any) -> list[Any]:
        """The segments of lanes k wrapped over each lane's object: [status, reported status,
        r1, r2, surface] (object frames)."""
        gk = self.lane_group[k]
        runs = _runs(gk)
        if runs is not None and len(runs) > 1:
            objs = [self.pws[g].wrap_object for g, _, _ in runs]
            if all(isinstance(o, WrapCylinder) for o in objs) and not _any_jet(pa, pb, rot, pos):
                # the lanes of each path consecutive (k ascending): each path's lanes a slice,
                # the body-frame rotation of all lanes in one product
                cyls = [o for o in objs if isinstance(o, WrapCylinder)]
                bounds = [0, *(b for _, _, b in runs)]
                pl, sl = (_to_local_runs(cyls, bounds, rot, pos, x) for x in (pa, pb))
                return _results(cylinder_wrap_runs(cyls, bounds, pl, sl, single_wrap=False))
        present = np.unique(gk)
        if len(present) == 1:
            return self._wrap_one(self.pws[int(present[0])], pa, pb, rot, pos)
        picks = [np.flatnonzero(gk == g) for g in present]
        back = np.empty(len(k), dtype=np.intp)
        back[np.concatenate(picks)] = np.arange(len(k))
        pws = [self.pws[int(g)] for g in present]
        objs = [pw.wrap_object for pw in pws]
        if all(isinstance(o, WrapCylinder) for o in objs):
            cyls = [o for o in objs if isinstance(o, WrapCylinder)]
            pl, sl = (
                concat(
                    [_to_local(o, rot[m], pos[m], x[m]) for o, m in zip(cyls, picks, strict=True)]
                )
                for x in (pa, pb)
            )
            bounds = [0, *np.cumsum([len(m) for m in picks]).tolist()]
            got = _results(cylinder_wrap_runs(cyls, bounds, pl, sl, single_wrap=False))
        else:
            parts = [
                self._wrap_one(pw, pa[m], pb[m], rot[m], pos[m])
                for pw, m in zip(pws, picks, strict=True)
            ]
            got = [concat([p[c] for p in parts]) for c in range(5)]
        return [x[back] for x in got]

    @staticmethod
    def _wrap_one(pw: _Wrap, pa: Any, pb: Any, rot: Any, pos: Any) -> list[Any]:
        obj = pw.wrap_object
        res = wrap_segment(
            obj,
            _to_local(obj, rot, pos, pa),
            _to_local(obj, rot, pos, pb),
            method=pw.method,
            single_wrap=False,
        )
        return _results(res)


def _results(res: SegmentWrap) -> list[Any]:
    """[status, reported status, r1, r2, surface] of a segment wrap (jets when it has them)."""
    _, r1l, r2l, surfl = segment_jets(res)
    reported = res.status if res.reported_status is None else res.reported_status
    return [np.asarray(res.status), np.asarray(reported), r1l, r2l, surfl]


def _wrap_groups(
    memo: _SegmentMemo,
    ck: NDArray[np.intp],
    sa: NDArray[np.int64],
    sb: NDArray[np.int64],
    version: NDArray[np.int64],
    pa: Any,
    pb: Any,
    rk: Any,
    pk: Any,
) -> tuple[Any, ...]:
    """The segments (lane ck, slots sa → sb) wrapped over the object of each lane's path
    (``memo``: this wrap's, for every path): status, reported status, surface length, the
    tangent points in ground."""
    st, reported, r1l, r2l, surfl = memo.wrap(ck, sa, sb, version, pa, pb, rk, pk)
    gk = memo.lane_group[ck]
    runs = _runs(gk)
    if runs is not None and len(runs) > 1 and not _any_jet(r1l, r2l, rk, pk):
        objs = [memo.pws[g].wrap_object for g, _, _ in runs]
        bounds = [0, *(b for _, _, b in runs)]
        return (
            st,
            reported,
            surfl,
            _to_ground_runs(objs, bounds, rk, pk, r1l),
            _to_ground_runs(objs, bounds, rk, pk, r2l),
        )
    present = np.unique(gk)
    if len(present) == 1:
        obj = memo.pws[int(present[0])].wrap_object
        return st, reported, surfl, _to_ground(obj, rk, pk, r1l), _to_ground(obj, rk, pk, r2l)
    picks = [np.flatnonzero(gk == g) for g in present]
    back = np.empty(len(ck), dtype=np.intp)
    back[np.concatenate(picks)] = np.arange(len(ck))
    objs = [memo.pws[int(g)].wrap_object for g in present]
    r1g, r2g = (
        concat([_to_ground(o, rk[m], pk[m], x[m]) for o, m in zip(objs, picks, strict=True)])[back]
        for x in (r1l, r2l)
    )
    return st, reported, surfl, r1g, r2g


def _runs(groups: NDArray[np.int64]) -> list[tuple[int, int, int]] | None:
    """``(group, start, stop)`` of each run of equal values of a non-decreasing ``groups``
    (the lanes of :func:`_multi_wrap`'s paths, in order), None when it decreases somewhere."""
    if len(groups) == 0:
        return None
    step = groups[1:] != groups[:-1]
    if np.any(groups[1:] < groups[:-1]):
        return None
    starts = [0, *(np.flatnonzero(step) + 1).tolist()]
    stops = [*starts[1:], len(groups)]
    return [(int(groups[a]), a, b) for a, b in zip(starts, stops, strict=True)]


def _any_jet(*xs: Any) -> bool:
    return any(isinstance(x, Jet) for x in xs)


def _to_local_runs(
    objs: Sequence[WrapObject], bounds: Sequence[int], rot: Any, pos: Any, x: Any
) -> FloatArray:
    """:func:`_to_local` (values) of lanes ``bounds[g]:bounds[g + 1]`` over ``objs[g]``: the
    same operations, the body-frame product once for all lanes (every lane's own)."""
    xb = np.einsum("nji,nj->ni", rot, x - pos)  # body frame: R^T (x - p)
    return np.concatenate(
        [
            (xb[a:b] - np.asarray(o.translation)) @ o.rotation
            for o, a, b in zip(objs, bounds[:-1], bounds[1:], strict=True)
        ]
    )


def _to_ground_runs(
    objs: Sequence[WrapObject], bounds: Sequence[int], rot: Any, pos: Any, x: Any
) -> FloatArray:
    """:func:`_to_ground` (values) of lanes in runs, as :func:`_to_local_runs`."""
    xb = np.concatenate(
        [
            x[a:b] @ o.rotation.T + np.asarray(o.translation)
            for o, a, b in zip(objs, bounds[:-1], bounds[1:], strict=True)
        ]
    )
    return np.einsum("nij,nj->ni", rot, xb) + pos


def _multi_wrap(
    pts: Any,
    groups: Sequence[tuple[NDArray[np.intp], Sequence[_Wrap]]],
    rots: list[Any],
    poss: list[Any],
    native: bool = True,
) -> WrappedPath:
    """applyWrapObjects with several wrap objects, all frames (lanes) at once.

    ``groups``: for each path, its lanes (rows of ``pts``, ``rots[w]``, ``poss[w]``; the
    groups partition them) and its wraps; every path has the same number of points and of
    wraps, and each lane is computed as :func:`wrapped_path_length` computes that path's frame.
    Values over cylinders run in C where it can (:func:`_multi_wrap_native`; ``native`` False:
    never).

    Each frame's current path is a row of ``order``: the slots of its points in path order
    (slot i < n_points: original point i; slot n_points + 2w + s: tangent point s of wrap w),
    padded with −1. In every pass and for every object, the candidate segments of all frames
    still iterating are wrapped in one vectorised call; removing and inserting tangent points,
    the choice of the segment, OpenSim's cache of the points' ground locations (one slot per
    frame and wrap point) and the stopping test are array operations over frames, in the order
    OpenSim performs them per frame.

    The ground-location cache: ``Point`` caches its location in ground in a Stage::Position
    cache variable (``Point::getLocationInGround``, opensim-core 4.6
    ``Simulation/Model/Point.cpp``: computed from ``getParentFrame().getTransformInGround(s) *
    getLocation(s)`` when the cache is invalid, then returned as is until the state's positions
    change). A ``PathWrapPoint``'s ``setLocation`` (``Simulation/Wrap/PathWrapPoint.cpp``) only
    updates its own ``wrap_location`` cache variable and leaves that cache valid, so within one
    ``computePath`` each wrap point keeps the ground location it had the first time
    ``calcPathLengthChange`` or ``calcLengthAfterPathComputation`` asked for it, while
    ``wrapPathSegment`` (which reads ``getLocation``) already sees the newer tangent point.
    """
    n_frames, n_pts, _ = pts.shape
    n_w = len(groups[0][1])
    n_slots = n_pts + 2 * n_w
    lane_group = np.zeros(n_frames, dtype=np.int64)
    range_start = np.zeros((n_w, n_frames), dtype=np.int64)
    range_end = np.zeros((n_w, n_frames), dtype=np.int64)
    obj_active = np.zeros((n_w, n_frames), dtype=bool)
    for g, (lanes, pws) in enumerate(groups):
        lane_group[lanes] = g
        for wi, pw in enumerate(pws):
            range_start[wi, lanes], range_end[wi, lanes] = _range_indices(pw, n_pts)
            obj_active[wi, lanes] = pw.wrap_object.active
    jet = isinstance(pts, Jet)
    if not jet and _NATIVE_MULTI and native and _native_multi_agrees():
        done = _multi_wrap_native(pts, groups, rots, poss, range_start, range_end, obj_active)
        if done is not None:
            return done
    k_dir = pts.d.shape[-1] if jet else 0

    def blank(shape: tuple[int, ...]) -> Any:
        v = np.zeros(shape)
        return Jet(v, np.zeros((*shape, k_dir))) if jet else v

    pos = blank((n_frames, n_slots, 3))  # every slot's current location in ground
    pos[:, :n_pts] = pts
    cached = blank((n_frames, n_slots, 3))  # getLocationInGround of the wrap points
    is_cached = np.zeros((n_frames, n_slots), dtype=bool)
    surface = blank((n_frames, n_w))  # the surface part before each wrap's second point
    order = np.full((n_frames, n_slots), -1, dtype=np.int64)
    order[:, :n_pts] = np.arange(n_pts)
    slot_wrap = np.full(n_slots + 1, -1, dtype=np.int64)  # index −1: padding
    slot_wrap[n_pts:n_slots] = np.repeat(np.arange(n_w), 2)
    orders = np.tile(np.arange(n_w), (n_frames, 1))
    results = np.zeros((n_frames, n_w), dtype=np.int64)
    last_length = np.full(n_frames, np.inf)
    running = np.ones(n_frames, dtype=bool)
    rows = np.arange(n_frames)[:, None]
    version = np.zeros((n_frames, n_slots), dtype=np.int64)  # bumped when a slot moves
    memos = [
        _SegmentMemo([pws[wi] for _, pws in groups], lane_group, n_frames, n_slots)
        for wi in range(n_w)
    ]

    def ground_values(fk: NDArray[np.intp], slot: NDArray[np.int64]) -> FloatArray:
        """Values of the ground locations OpenSim reports for (frame, slot) pairs, filling
        the cache of wrap points asked for the first time."""
        new = (slot >= n_pts) & ~is_cached[fk, slot]
        if new.any():
            fn, sn = fk[new], slot[new]
            cached[fn, sn] = pos[fn, sn]
            is_cached[fn, sn] = True
        wrap_pt = (slot >= n_pts)[:, None]
        return np.where(wrap_pt, value(cached)[fk, slot], value(pos)[fk, slot])

    def remove(fk: NDArray[np.intp], wi: int) -> None:
        """Take wrap wi's two tangent points out of the paths of frames fk."""
        sub = order[fk]
        keep = (sub >= 0) & (slot_wrap[sub] != wi)
        idx = np.argsort(~keep, axis=1, kind="stable")
        sub = np.take_along_axis(sub, idx, axis=1)
        sub[~np.take_along_axis(keep, idx, axis=1)] = -1
        order[fk] = sub

    def path_length_values(fk: NDArray[np.intp]) -> FloatArray:
        """The path lengths of frames fk (values; the passes' stopping test): every point's
        ground location is asked for, as ``calcLengthAfterPathComputation`` does, and the
        straight and surface parts are summed in path order."""
        sub = order[fk]
        present = sub >= 0
        fr_all = np.broadcast_to(fk[:, None], sub.shape)
        ground_values(fr_all[present], sub[present])
        g = np.where(
            (sub >= n_pts)[:, :, None],
            value(cached)[fk[:, None], np.maximum(sub, 0)],
            value(pos)[fk[:, None], np.maximum(sub, 0)],
        )
        wa, wb = slot_wrap[sub[:, :-1]], slot_wrap[sub[:, 1:]]
        same = (wa >= 0) & (wa == wb)
        d = g[:, :-1] - g[:, 1:]
        dist = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2])
        surf = value(surface)[fk[:, None], np.maximum(wb, 0)]
        part = np.where(same, surf, dist)
        part[~(present[:, :-1] & present[:, 1:])] = 0.0
        total = np.zeros(len(fk))
        for c in range(part.shape[1]):
            total = total + part[:, c]
        return total

    for kk in range(8):
        frames = np.flatnonzero(running)
        if len(frames) == 0:
            break
        for i in range(n_w):
            # the object handled in slot i may differ per frame (order swap): group by object
            for wi in range(n_w):
                fr = frames[orders[frames, i] == wi]
                if len(fr) == 0:
                    continue
                results[fr, i] = NO_WRAP
                remove(fr, wi)
                fr = fr[obj_active[wi, fr]]
                if len(fr) == 0:
                    continue
                sub = order[fr]
                start = np.argmax(sub == range_start[wi, fr][:, None], axis=1)
                end = np.argmax(sub == range_end[wi, fr][:, None], axis=1)
                col = np.arange(n_slots - 1)[None, :]
                wa, wb = slot_wrap[sub[:, :-1]], slot_wrap[sub[:, 1:]]
                cand = (col >= start[:, None]) & (col < end[:, None]) & ~((wa >= 0) & (wa == wb))
                ci, cj = np.nonzero(cand)  # row-major: frames in order, segments in path order
                if len(ci) == 0:
                    continue
                ck = fr[ci]
                sa, sb = sub[ci, cj], sub[ci, cj + 1]
                pa, pb = pos[ck, sa], pos[ck, sb]
                rk, pk = rots[wi][ck], poss[wi][ck]
                st, reported, surfl, r1g, r2g = _wrap_groups(
                    memos[wi], ck, sa, sb, version, pa, pb, rk, pk
                )
                # per frame, in segment order: the first mandatory wins, else the least change
                # among the wrapped segments before it; results: the last segment looked at
                grid = np.full(cand.shape, -1, dtype=np.int64)  # candidate index per (row, col)
                grid[ci, cj] = np.arange(len(ci))
                mand = np.zeros(cand.shape, dtype=bool)
                mand[ci, cj] = st == MANDATORY_WRAP
                first_m = np.where(mand.any(axis=1), np.argmax(mand, axis=1), n_slots)
                looked = cand & (col <= first_m[:, None])
                seen = looked.any(axis=1)
                last_col = (n_slots - 2) - np.argmax(looked[seen, ::-1], axis=1)
                results[fr[seen], i] = reported[grid[np.flatnonzero(seen), last_col]]
                wrapped_c = (st == WRAPPED) & (cj < first_m[ci])
                change = np.full(cand.shape, np.inf)
                if wrapped_c.any():
                    cw = np.flatnonzero(wrapped_c)
                    ga = ground_values(ck[cw], sa[cw])
                    gb = ground_values(ck[cw], sb[cw])
                    r1v, r2v, surfv = value(r1g)[cw], value(r2g)[cw], value(surfl)[cw]

                    def dist(a: FloatArray, b: FloatArray) -> FloatArray:
                        d = a - b
                        return np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])

                    ch = dist(ga, r1v) + surfv + dist(gb, r2v) - dist(ga, gb)
                    change[ci[cw], cj[cw]] = np.where(np.isnan(ch), np.inf, ch)  # never taken
                has_m = first_m < n_slots
                has_w = np.isfinite(change).any(axis=1)  # argmin: the first of equal changes
                best_col = np.where(has_m, first_m, np.argmin(change, axis=1))
                take = has_m | has_w
                if not take.any():
                    continue
                tr = np.flatnonzero(take)
                c = grid[tr, best_col[tr]]
                fk = fr[tr]
                j = best_col[tr]
                s1 = n_pts + 2 * wi
                for slot, x in ((s1, r1g[c]), (s1 + 1, r2g[c])):
                    version[fk[~_rows_equal(pos[fk, slot], x)], slot] += 1
                    pos[fk, slot] = x
                surface[fk, wi] = surfl[c]
                # insert slots s1, s1 + 1 after path position j
                old = order[fk]
                p = np.arange(n_slots)[None, :]
                src = np.where(p <= j[:, None], p, p - 2)
                new = np.take_along_axis(old, np.clip(src, 0, n_slots - 1), axis=1)
                new = np.where(p == j[:, None] + 1, s1, new)
                new = np.where(p == j[:, None] + 2, s1 + 1, new)
                order[fk] = new
        length_k = path_length_values(frames)
        stop = np.abs(length_k - last_length[frames]) < 0.0005
        running[frames[stop]] = False
        go = frames[~stop]
        last_length[go] = length_k[~stop]
        if kk == 0 and n_w > 1:
            swap = go[(results[go, 0] == NO_WRAP) & (results[go, 1] == INSIDE_RADIUS)]
            if len(swap):
                orders[swap, 0], orders[swap, 1] = 1, 0
                remove(swap, 0)

    # calcLengthAfterPathComputation, with the derivatives: straight parts between the
    # reported ground locations, surface parts, summed in path order
    present = order >= 0
    fr_all = np.broadcast_to(rows, order.shape)
    ground_values(fr_all[present], order[present])
    safe = np.maximum(order, 0)
    wrap_pt = order >= n_pts
    wa, wb = slot_wrap[order[:, :-1]], slot_wrap[order[:, 1:]]
    same = (wa >= 0) & (wa == wb)
    both = present[:, :-1] & present[:, 1:]
    g = where(wrap_pt[:, :, None], cached[rows, safe], pos[rows, safe])
    dist_j = norm(g[:, :-1] - g[:, 1:], axis=2)
    surf_j = surface[rows, np.maximum(wb, 0)]
    part = where(same, surf_j, dist_j)
    length_out: Any = np.zeros(n_frames)
    for c in range(n_slots - 1):
        length_out = length_out + where(both[:, c], part[:, c], 0.0)
    return _final_path(order, value(pos), value(cached), length_out, n_pts, n_w)


def _final_path(
    order: NDArray[np.int64], pv: FloatArray, cv: FloatArray, length_out: Any, n_pts: int, n_w: int
) -> WrappedPath:
    """:func:`_multi_wrap`'s result from its final path ``order``, the slots' locations
    ``pv`` and cached ground locations ``cv`` (values) and the lengths."""
    n_frames = order.shape[0]
    # the final path: the wrapped objects, where their points are, what is reported
    act = np.zeros((n_frames, n_w), dtype=bool)
    seg = np.full((n_frames, n_w), -1, dtype=np.int64)
    r1o = np.full((n_frames, n_w, 3), np.nan)
    r2o = np.full((n_frames, n_w, 3), np.nan)
    c1o = np.full((n_frames, n_w, 3), np.nan)
    c2o = np.full((n_frames, n_w, 3), np.nan)
    last_orig = np.maximum.accumulate(np.where((order >= 0) & (order < n_pts), order, -1), axis=1)
    for w in range(n_w):
        s1 = n_pts + 2 * w
        here = order == s1
        on = here.any(axis=1)
        at = np.argmax(here, axis=1)
        act[:, w] = on
        seg[on, w] = last_orig[on, at[on]]
        r1o[on, w] = pv[on, s1]
        r2o[on, w] = pv[on, s1 + 1]
        c1o[on, w] = cv[on, s1]
        c2o[on, w] = cv[on, s1 + 1]
    out = _wrapped_path(length_out, act, seg, r1o, r2o)
    out = dataclasses.replace(out, cached_r1=c1o, cached_r2=c2o)
    out.extras["order"] = order
    return out


#: Paths over cylinders only, without derivatives: :func:`_multi_wrap` in the C kernel
#: (:func:`_multi_wrap_native`, the same bits); False: the numpy code (for the tests).
_NATIVE_MULTI = True


#: :func:`_native_multi_agrees`'s answer, once the C library is there to ask
_AGREES: dict[str, bool] = {}


def _native_multi_agrees() -> bool:
    """Whether the C passes give the numpy code's bits on this machine — its products of 3 × 3
    matrices (OpenBLAS's multiply-adds) and numpy's einsum order, which the C follows: checked
    once per process on two small paths over two cylinders (a few ms). False (the numpy code
    then): a BLAS or numpy that sums otherwise, whose results the C would miss by round-off."""
    native = native_kernels()
    if native is None:
        return True  # nothing to check: the numpy code runs anyway
    if "multi" not in _AGREES:
        from musclesolve._host import numeric_kernel_environment
        from musclesolve.model.compiled import remembered_check

        # (~30 ms: remembered across processes for this library, numpy and its BLAS, and the
        # environment variables that pick other kernels under the same numpy)
        key = (
            str(native.library_path),
            np.__version__,
            str(Path(np.__file__).parent),
            *numeric_kernel_environment(),
        )
        _AGREES["multi"] = remembered_check("multi_wrap_agrees", key, _check_native_multi)
    return _AGREES["multi"]


def _check_native_multi() -> bool:
    """:func:`_native_multi_agrees`'s check."""
    rng = np.random.default_rng(0)
    c1 = WrapCylinder(name="c1", body="b", radius=0.01, length=0.2, xyz_body_rotation=(0.3, 0, 0))
    c2 = WrapCylinder(
        name="c2", body="b", radius=0.012, length=0.2, quadrant="-x", translation=(0.05, 0, 0)
    )
    base = np.array([[-0.05, 0.005, 0.03], [0.05, 0.004, -0.02], [0.15, 0.003, 0.01]])
    n = 24
    pts = base[None] + 0.02 * rng.standard_normal((n, 3, 3))
    groups = [
        (np.arange(0, 12), [_Wrap(c1, "hybrid", (-1, -1)), _Wrap(c2, "hybrid", (-1, -1))]),
        (np.arange(12, n), [_Wrap(c2, "hybrid", (-1, -1)), _Wrap(c1, "hybrid", (-1, -1))]),
    ]
    rots = [np.linalg.qr(rng.standard_normal((n, 3, 3)))[0] for _ in range(2)]
    poss = [0.005 * rng.standard_normal((n, 3)) for _ in range(2)]
    try:
        with np.errstate(all="ignore"):
            a = _multi_wrap_native(pts, groups, rots, poss, *_ranges(groups, 3))
            b = _multi_wrap(pts, groups, rots, poss, native=False)
    except (InputError, ModelError):
        return False
    if a is None:
        return False
    fields = ("length", "wrap_active", "segment", "r1", "r2", "cached_r1", "cached_r2")
    return all(
        np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True) for f in fields
    ) and np.array_equal(a.extras["order"], b.extras["order"])


def _ranges(
    groups: Sequence[tuple[NDArray[np.intp], Sequence[_Wrap]]], n_pts: int
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
    """Each wrap's first and last point and whether its object is active, per lane (as
    :func:`_multi_wrap` sets them up)."""
    n_frames = sum(len(lanes) for lanes, _ in groups)
    n_w = len(groups[0][1])
    start = np.zeros((n_w, n_frames), dtype=np.int64)
    end = np.zeros((n_w, n_frames), dtype=np.int64)
    active = np.zeros((n_w, n_frames), dtype=bool)
    for lanes, pws in groups:
        for wi, pw in enumerate(pws):
            start[wi, lanes], end[wi, lanes] = _range_indices(pw, n_pts)
            active[wi, lanes] = pw.wrap_object.active
    return start, end, active


def _multi_wrap_native(
    pts: FloatArray,
    groups: Sequence[tuple[NDArray[np.intp], Sequence[_Wrap]]],
    rots: list[Any],
    poss: list[Any],
    range_start: NDArray[np.int64],
    range_end: NDArray[np.int64],
    obj_active: NDArray[np.bool_],
) -> WrappedPath | None:
    """:func:`_multi_wrap` of values over cylinders in the C kernel
    (``_multi_wrap_kernel.c``: its numpy code lane by lane, each segment wrapped by the
    cylinder's kernels), or None where it does not apply (another kind of object, the C
    library not compiled yet) or where the numpy code is to say what is wrong (a non-finite
    segment). Measured on rlu-run's 4 gastrocnemii (288 lanes, 2 cylinders each): 9.6 → ~3.5 ms
    per geometry evaluation, most of it the cylinder's kernels."""
    if not all(isinstance(pw.wrap_object, WrapCylinder) for _, pws in groups for pw in pws):
        return None
    native = native_kernels()
    if native is None:
        return None
    n_frames, n_pts, _ = pts.shape
    n_w = len(groups[0][1])
    cyl = np.empty((n_w, n_frames, 16))
    for lanes, pws in groups:
        for wi, pw in enumerate(pws):
            obj = pw.wrap_object
            assert isinstance(obj, WrapCylinder)
            cyl[wi, lanes] = [
                *kernel_parameters(obj),
                *np.asarray(obj.rotation).ravel(),
                *np.asarray(obj.translation, dtype=np.float64),
            ]
    status, pos, cached, _, order, length = native.multi_wrap_cylinders(
        np.ascontiguousarray(pts, dtype=np.float64),
        np.ascontiguousarray(np.stack([value(r) for r in rots]), dtype=np.float64),
        np.ascontiguousarray(np.stack([value(p) for p in poss]), dtype=np.float64),
        cyl,
        np.stack([range_start, range_end], axis=-1),
        obj_active,
    )
    if status != 0:
        return None
    return _final_path(order, pos, cached, length, n_pts, n_w)


def casadi_wrap_segment(wo: WrapObject, p1: Any, p2: Any) -> Any:
    """``wrap_segment`` hook for :class:`musclesolve.model.paths.PathGeometry`.

    Parameters
    ----------
    wo : WrapObject
        The wrap object.
    p1, p2 : casadi.SX (3x1)
        Consecutive path points in the wrap object's frame [m].

    Returns
    -------
    casadi.SX
        The segment length with the wrap applied, else the straight distance [m].

    Notes
    -----
    Closed-form objects only: WrapCylinder (OpenSim's single-object algorithm) and WrapSphere.
    Exact for a path with one wrap object where at most one segment of the range wraps (the
    usual case; OpenSim takes the first mandatory segment, or the least-lengthening "wrapped"
    one, which a per-segment hook cannot express). Ellipsoids, several objects on one path and
    tori raise ModelError: use :func:`wrapped_path_length` (numpy) for those.
    """
    obj = wo
    if not obj.active:
        d = p1 - p2
        return (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) ** 0.5
    if isinstance(obj, WrapCylinder):
        return cylinder_wrap_casadi(obj, p1, p2)[0]
    if isinstance(obj, WrapSphere):
        return sphere_wrap_casadi(obj, p1, p2)[0]
    raise ModelError(
        f"wrap object {obj.name!r} ({type(obj).__name__}): no CasADi expression (OpenSim's "
        "method is iterative); compute the path with musclesolve.model.wrapping."
        "wrapped_path_length and differentiate numerically. CasADi hook supports: "
        "WrapCylinder, WrapSphere"
    )
