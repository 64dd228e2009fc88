"""Muscle paths: path points, muscle–tendon lengths, lengthening speeds and moment arms.

OpenSim semantics (opensim-core ``OpenSim/Simulation/Model``):

- ``GeometryPath::computePath``: the path is the ordered list of the *active* points
  (a ``ConditionalPathPoint`` is active when range[0] − 1e-5 ≤ q ≤ range[1] + 1e-5,
  ``ConditionalPathPoint::isActive``), wrap objects then insert tangent points, and the length
  is the sum of the straight distances between consecutive points in ground
  (``calcLengthAfterPathComputation``). Consecutive points on the same body are kept; their
  distance is simply constant.
- ``MovingPathPoint::getLocation``: location_i = f_i(clamp(q_c, coordinate range)) in the
  parent frame; f_i(0) when no coordinate is given.

Here the length of every muscle is one CasADi expression L(q) of the full coordinate vector;
the activity of a conditional point is a piecewise-constant switch (zero derivative), so

    moment arm    r_i = −Σ_j ∂L/∂q_j · ∂q_j/∂q_i      (total derivative along the couplers,
                                                     OpenSim's ``computeMomentArm`` sign)
    speed         dL/dt = Σ_j ∂L/∂q_j · u_j

with ∂L/∂q from CasADi's automatic differentiation — exact, not finite differences.

Wrapped paths (a ``PathWrap`` on the path) are computed as OpenSim computes them
(``GeometryPath::applyWrapObjects`` with ``WrapCylinder``, ``WrapSphere``, ``WrapEllipsoid``,
``WrapTorus``; :mod:`musclesolve.model.wrapping`), in one of two ways:

- a path over one cylinder or sphere without conditional points (most wrapped paths: 38 of 42
  in RajagopalLaiUhlrich2023) is one CasADi expression like a straight path — OpenSim's closed
  forms for every segment of the range and its choice of segment written with ``if_else`` —
  so its derivatives are CasADi's (one reverse-mode gradient per such path);
- any other path (ellipsoids, tori, several objects, conditional points): CasADi gives the
  active points, the wrap bodies' poses and their Jacobians ∂/∂q for all frames, and the
  wrapping runs in numpy with forward-mode automatic differentiation (exact derivatives of
  OpenSim's constructions and iterations, see
  :func:`~musclesolve.model.wrapping.wrapped_path_length`).

``moment_arm_method="opensim"``
instead holds the tangent points fixed on their wrap objects, as OpenSim's
``computeMomentArm`` and ``getLengtheningSpeed`` do (they differ from −∂L/∂q by up to 2.6e-4 m on
arm26). ``ignore_wrapping=True`` uses straight lines (with a
:class:`~musclesolve.errors.MuscleSolveWarning`); a ``wrap_segment`` hook replaces the
wrapping by a per-segment CasADi expression (see :class:`PathGeometry`).
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from musclesolve.errors import InputError, ModelError, MuscleSolveWarning
from musclesolve.model.compiled import evaluate as _evaluate
from musclesolve.model.compiled import sparse_pattern
from musclesolve.model.functions import Function
from musclesolve.model.skeleton import Kinematics
from musclesolve.model.wrapping._native import einsum_inner
from musclesolve.model.wrapping.cylinder import native_kernels
from musclesolve.model.wrapping.objects import PathWrap, WrapObject

if TYPE_CHECKING:  # pragma: no cover
    from musclesolve.model import Model

__all__ = [
    "CONDITIONAL_TOLERANCE",
    "ConditionalPathPoint",
    "CurrentPath",
    "GeometryPath",
    "MovingPathPoint",
    "Muscle",
    "PathGeometry",
    "PathPoint",
    "PathWrap",
    "WrapObject",
    "WrapSegmentHook",
]

FloatArray = NDArray[np.float64]

#: OpenSim's ConditionalPathPoint::isActive accepts the range widened by this much [rad or m].
CONDITIONAL_TOLERANCE = 1e-5


@dataclass(frozen=True, eq=False)
class PathPoint:
    """A point fixed on ``body`` at ``location`` (3,) [m] in the body frame."""

    name: str
    body: str
    location: FloatArray

    def __eq__(self, other: object) -> bool:
        return (
            type(self) is type(other)
            and self.name == other.name
            and self.body == other.body
            and bool(np.array_equal(self.location, other.location))
        )


@dataclass(frozen=True, eq=False)
class ConditionalPathPoint(PathPoint):
    """A point active only while ``coordinate`` is within ``range`` (±1e-5, as OpenSim)."""

    coordinate: str = ""
    range: FloatArray = field(default_factory=lambda: np.zeros(2))

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, ConditionalPathPoint)
            and super().__eq__(other)
            and self.coordinate == other.coordinate
            and bool(np.array_equal(self.range, other.range))
        )


@dataclass(frozen=True, eq=False)
class MovingPathPoint:
    """A point whose location in the body frame is (f_x(q_x), f_y(q_y), f_z(q_z)) [m]."""

    name: str
    body: str
    functions: tuple[Function, Function, Function]
    coordinates: tuple[str | None, str | None, str | None]

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, MovingPathPoint)
            and self.name == other.name
            and self.body == other.body
            and self.functions == other.functions
            and self.coordinates == other.coordinates
        )


AnyPathPoint = PathPoint | ConditionalPathPoint | MovingPathPoint


@dataclass(frozen=True, eq=False)
class GeometryPath:
    """The points of a muscle's path in order, and the wrap objects it uses."""

    points: tuple[AnyPathPoint, ...]
    wraps: tuple[PathWrap, ...] = ()

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, GeometryPath)
            and len(self.points) == len(other.points)
            and all(a == b for a, b in zip(self.points, other.points, strict=True))
            and self.wraps == other.wraps
        )


@dataclass(frozen=True, eq=False)
class Muscle:
    """A muscle: its name, OpenSim class, scalar XML properties (strings), path and parameters.

    ``parameters`` is what ``musclesolve.muscles.parameters.muscle_parameters_from_element``
    returned for the muscle's XML element, or ``None`` when that module is not available.
    ``sub_elements`` keeps the other nested elements (the force-length/velocity curves) as
    tag → {"@name": name, property: text}, so the element can be rebuilt from a model file.
    """

    name: str
    class_name: str
    properties: dict[str, str]
    path: GeometryPath
    parameters: Any = None
    sub_elements: dict[str, dict[str, str]] = field(default_factory=dict)

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Muscle)
            and self.name == other.name
            and self.class_name == other.class_name
            and self.properties == other.properties
            and self.sub_elements == other.sub_elements
            and self.path == other.path
        )


#: ``wrap_segment(wrap_object, p1_W, p2_W) -> length``: the two consecutive active points of a
#: path segment (CasADi 3×1 expressions in the wrap object's frame W) → that segment's length
#: [m] (CasADi scalar) with the wrap applied (the straight distance when the path misses it).
WrapSegmentHook = Callable[[WrapObject, Any, Any], Any]


class PathGeometry:
    """Muscle–tendon lengths, lengthening speeds and moment arms of every muscle, all frames.

    Parameters
    ----------
    model
        The model.
    kinematics
        A prebuilt :class:`~musclesolve.model.skeleton.Kinematics` (built when omitted).
    ignore_wrapping
        Compute wrapped paths as straight lines between their points (with a warning) instead
        of wrapping them.
    wrap_segment
        A :data:`WrapSegmentHook` applied to each segment of a path inside a ``PathWrap``'s
        point range (the first PathWrap covering the segment is used), instead of OpenSim's
        wrapping; the whole path is then one CasADi expression.
    moment_arm_method
        ``"exact"`` (default): moment arms r = −∂L/∂q and speeds ∂L/∂q·u of the wrapped length.
        ``"opensim"``: for wrapped paths, the derivative with the tangent points held fixed on
        their wrap objects' bodies — OpenSim's ``computeMomentArm`` (MomentArmSolver) and
        ``getLengtheningSpeed``, and the moment arms OpenSim's static optimisation uses.
        Identical for paths without wrapping.
    muscles
        Names of the muscles to include (default: all, in model order).
    compile
        Compile the length/speed/moment-arm functions to C (:mod:`musclesolve.model.compiled`:
        gcc, cached on disk; ~10× faster than CasADi's virtual machine, identical results):
        "auto" from the cache when it has them (else interpreted this time, and compiled in
        the background for the next runs), True compile now (seconds to minutes the first
        time), False never. None: the environment variable ``MUSCLESOLVE_COMPILE`` (default
        "auto").
    """

    def __init__(
        self,
        model: Model,
        kinematics: Kinematics | None = None,
        *,
        ignore_wrapping: bool = False,
        wrap_segment: WrapSegmentHook | None = None,
        muscles: tuple[str, ...] | None = None,
        compile: bool | str | None = None,
        moment_arm_method: str = "exact",
    ) -> None:
        self.model = model
        self.kinematics = (
            kinematics if kinematics is not None else Kinematics(model, compile=compile)
        )
        if muscles is None:
            self.muscles = model.muscles
        else:
            by_name = {m.name: m for m in model.muscles}
            missing = [m for m in muscles if m not in by_name]
            if missing:
                raise InputError(
                    f"muscles {missing} are not in model {model.name!r}; it has {list(by_name)}"
                )
            self.muscles = tuple(by_name[m] for m in muscles)
        self.muscle_names = tuple(m.name for m in self.muscles)
        wrapped = [(m.name, [w.wrap_object for w in m.path.wraps]) for m in self.muscles]
        wrapped = [(n, w) for n, w in wrapped if w]
        if moment_arm_method not in ("exact", "opensim"):
            raise InputError(
                f"moment_arm_method {moment_arm_method!r} is not one of 'exact', 'opensim'"
            )
        self.moment_arm_method = moment_arm_method
        self._wrap_segment = wrap_segment
        self._straight_wraps = False
        self._wraps = {w.name: w for w in model.wrap_objects}
        self._wrapped: list[int] = []  # indices (in self.muscles) computed by _WrappedPaths
        self._closed: list[int] = []  # wrapped paths that are one CasADi expression
        if wrapped and wrap_segment is None:
            desc = "; ".join(f"{n} (wrap objects: {', '.join(w)})" for n, w in wrapped)
            if ignore_wrapping:
                warnings.warn(
                    f"model {model.name!r}: wrapping ignored, straight-line paths used for {desc}",
                    MuscleSolveWarning,
                    stacklevel=2,
                )
                self._straight_wraps = True
            else:
                for i, m in enumerate(self.muscles):
                    if not m.path.wraps:
                        continue
                    obj = self._closed_form_wrap(m)
                    (self._wrapped if obj is None else self._closed).append(i)
        self._compile = compile
        # what shapes the functions besides the model (the cache key of their compiled code);
        # a wrap_segment hook is code of the caller's: then the key is the function itself
        self._options = (
            None
            if wrap_segment is not None
            else ("PathGeometry", self.muscle_names, ignore_wrapping, moment_arm_method)
        )
        self._check_paths()
        # the symbolic graph is built on first use (:meth:`_build_exprs`), and not at all when
        # the functions a caller uses are loaded compiled from the cache
        self._expr_cache: dict[str, Any] | None = None
        self._closed_cache: dict[int, _SingleWrap] | None = None
        self._functions: dict[str, ca.Function] = {}
        self._buffers: dict[Any, Any] = {}
        self._wrap_paths = (
            _WrappedPaths(self, [self.muscles[i] for i in self._wrapped]) if self._wrapped else None
        )

    def _check_paths(self) -> None:
        """The model errors the symbolic build would raise, without building it."""
        bodies = self.kinematics.body_names_with_transforms
        for m in self.muscles:
            pts = m.path.points
            if len(pts) < 2:
                raise ModelError(f"muscle {m.name!r}: a path needs ≥ 2 points, has {len(pts)}")
            for pt in pts:
                if pt.body not in bodies:
                    raise ModelError(
                        f"muscle {m.name!r}, path point {pt.name!r}: unknown body {pt.body!r}"
                    )
            if self._straight_wraps:
                continue
            for pw in m.path.wraps:
                obj = self._wraps.get(pw.wrap_object)
                if obj is None:
                    if self._wrap_segment is not None:
                        continue  # (raised where the hook's segment needs it)
                    raise ModelError(f"muscle {m.name!r}: wrap object {pw.wrap_object!r} not found")
                if obj.body not in bodies:
                    raise ModelError(
                        f"wrap object {obj.name!r} of muscle {m.name!r}: unknown body {obj.body!r}"
                    )

    @property
    def _exprs(self) -> dict[str, Any]:
        if self._expr_cache is None:
            self._build_exprs()
        assert self._expr_cache is not None
        return self._expr_cache

    @property
    def _closed_exprs(self) -> dict[int, _SingleWrap]:
        if self._closed_cache is None:
            self._build_exprs()
        assert self._closed_cache is not None
        return self._closed_cache

    def _build_exprs(self) -> None:
        """The symbolic lengths, speeds, moment arms and length gradient of every muscle."""
        moment_arm_method = self.moment_arm_method
        n = len(self.model.coordinates)
        q, tr = self.kinematics.shared_symbolic()
        u = ca.SX.sym("u", n)
        skip = set(self._wrapped)  # computed numerically (wrapping), 0 in the CasADi part
        closed = {i: self._single_wrap_expr(self.muscles[i], q, tr) for i in self._closed}
        L = ca.vertcat(
            *[
                ca.SX(0)
                if i in skip
                else closed[i].length
                if i in closed
                else self._length_expr(m, q, tr)
                for i, m in enumerate(self.muscles)
            ]
        )
        if L.shape[0] == 0:
            L = ca.SX(0, 1)
        if moment_arm_method == "opensim" and closed:
            # the derivative with the tangent points held on the wrap body (see _SingleWrap)
            Lfix = ca.vertcat(
                *[closed[i].fixed_length if i in closed else L[i] for i in range(L.shape[0])]
            )
            frozen = [x for c in closed.values() for x in (c.c1, c.c2)]
            values = [x for c in closed.values() for x in (c.r1, c.r2)]
            J = ca.substitute(
                _jacobian_rows(Lfix, q, set(closed)), ca.vertcat(*frozen), ca.vertcat(*values)
            )
        else:
            J = _jacobian_rows(L, q, set(closed))  # (n_muscles, n_coords)
        C = ca.jacobian(self.kinematics.enforce_couplers_symbolic(q), q)
        R = -ca.mtimes(J, C).T  # (n_coords, n_muscles)
        V = ca.mtimes(J, u)
        # the functions are built on first use (each is a graph walk of its expressions)
        self._expr_cache = {"q": q, "u": u, "L": L, "V": V, "R": R, "J": J}
        self._closed_cache = closed

    # ------------------------------------------------------------------ functions (lazy)
    def _function(self, name: str) -> ca.Function:
        """The CasADi function ``name``, built (and compiled when asked) on first use."""
        f = self._functions.get(name)
        if f is not None:
            return f
        if name in ("mtu_length", "mtu_geometry", "moment_arms"):
            f = self._cached(name)
            if f is not None:
                self._functions[name] = f
                return f
        e = self._exprs
        q, u = e["q"], e["u"]
        if name == "mtu_length":
            f = self._maybe_compile(ca.Function(name, [q], [e["L"]], ["q"], ["L"]))
        elif name == "mtu_geometry":
            f = ca.Function(name, [q, u], [e["L"], e["V"], e["R"]], ["q", "u"], ["L", "V", "R"])
            f = self._maybe_compile(f)
        elif name == "moment_arms":
            f = self._maybe_compile(ca.Function(name, [q], [e["R"]], ["q"], ["R"]))
        elif name == "length_gradient":
            f = ca.Function(name, [q], [ca.densify(e["J"])], ["q"], ["J"])
        else:  # "single_wrap_paths"
            closed = self._closed_exprs
            f = ca.Function(
                name,
                [q],
                [
                    ca.vertcat(*[closed[i].segment for i in self._closed]),
                    ca.vertcat(
                        *[
                            ca.vertcat(*closed[i].points, closed[i].r1g, closed[i].r2g)
                            for i in self._closed
                        ]
                    ),
                ],
            )
        self._functions[name] = f
        return f

    def _maybe_compile(self, f: ca.Function) -> ca.Function:
        from musclesolve.model.compiled import compile_setting, maybe_compile, model_fingerprint

        if compile_setting(self._compile) is False:
            return f
        fp = None if self._options is None else model_fingerprint(self.model, *self._options)
        return maybe_compile(f, self._compile, fingerprint=fp)

    def _cached(self, name: str) -> ca.Function | None:
        """The compiled function ``name`` from the cache without building it
        (:func:`~musclesolve.model.compiled.cached_library`), or None."""
        from musclesolve.model.compiled import cached_library, compile_setting, model_fingerprint

        if self._options is None or compile_setting(self._compile) is False:
            return None
        fp = model_fingerprint(self.model, *self._options)
        return cached_library(name, self._compile, fp)

    @property
    def length_function(self) -> ca.Function:
        """``q (n_coords, 1) → L (n_muscles, 1)`` (wrapped paths computed numerically: 0)."""
        return self._function("mtu_length")

    @property
    def geometry_function(self) -> ca.Function:
        """``q, u → L, V, R`` (lengths, speeds, moment arms; wrapped paths numerically: 0)."""
        return self._function("mtu_geometry")

    @property
    def _ma_function(self) -> ca.Function:
        return self._function("moment_arms")

    @property
    def _dl_function(self) -> ca.Function:
        return self._function("length_gradient")

    @property
    def _closed_function(self) -> ca.Function:
        return self._function("single_wrap_paths")

    # ------------------------------------------------------------------ symbolic
    def _point_expr(
        self, pt: AnyPathPoint, q: Any, tr: Mapping[str, tuple[Any, Any]], muscle: str
    ) -> Any:
        if pt.body not in tr:
            raise ModelError(f"muscle {muscle!r}, path point {pt.name!r}: unknown body {pt.body!r}")
        R, p = tr[pt.body]
        if isinstance(pt, MovingPathPoint):
            comps = []
            for fn, cname in zip(pt.functions, pt.coordinates, strict=True):
                if cname is None:
                    comps.append(float(fn.f(0.0)))
                    continue
                i = self.model.coordinate_index(cname)
                lo, hi = self.model.coordinates[i].range
                comps.append(fn.casadi(ca.fmin(ca.fmax(q[i], lo), hi)))
            loc: Any = ca.vertcat(*comps)
        else:
            loc = ca.DM(pt.location)
        return p + ca.mtimes(R, loc)

    def _activity(self, pt: AnyPathPoint, q: Any) -> Any:
        if not isinstance(pt, ConditionalPathPoint):
            return 1
        i = self.model.coordinate_index(pt.coordinate)
        lo = float(pt.range[0]) - CONDITIONAL_TOLERANCE
        hi = float(pt.range[1]) + CONDITIONAL_TOLERANCE
        return ca.if_else(ca.logic_and(q[i] >= lo, q[i] <= hi), 1, 0)

    def _closed_form_wrap(self, muscle: Muscle) -> WrapObject | None:
        """The wrap object of a path that is computed as one CasADi expression (one PathWrap
        over a WrapCylinder or WrapSphere, OpenSim's closed forms, and no conditional points),
        else None (computed by :class:`_WrappedPaths`)."""
        from musclesolve.model.wrapping import WrapCylinder, WrapSphere

        if len(muscle.path.wraps) != 1 or any(
            isinstance(p, ConditionalPathPoint) for p in muscle.path.points
        ):
            return None
        name = muscle.path.wraps[0].wrap_object
        if name not in self._wraps:
            raise ModelError(f"muscle {muscle.name!r}: wrap object {name!r} not found")
        obj = self._wraps[name]
        return obj if isinstance(obj, (WrapCylinder, WrapSphere)) else None

    def _single_wrap_expr(self, muscle: Muscle, q: Any, tr: Mapping[str, Any]) -> _SingleWrap:
        """A path over one cylinder or sphere as CasADi expressions (see :class:`_SingleWrap`).

        As ``GeometryPath::applyWrapObjects`` with one object (and
        :func:`musclesolve.model.wrapping.wrapped_path_length`): each segment of the PathWrap's
        range is wrapped; the first ``MANDATORY_WRAP`` segment is taken, else the ``WRAPPED``
        one that lengthens the path least; the length is the straight path plus that change.
        """
        from musclesolve.model.wrapping import (
            MANDATORY_WRAP,
            WRAPPED,
            WrapCylinder,
            WrapSphere,
            cylinder_segment_casadi,
            sphere_segment_casadi,
        )

        obj = self._closed_form_wrap(muscle)
        assert obj is not None
        pts = muscle.path.points
        n = len(pts)
        if n < 2:
            raise ModelError(f"muscle {muscle.name!r}: a path needs ≥ 2 points, has {n}")
        if obj.body not in tr:
            raise ModelError(
                f"wrap object {obj.name!r} of muscle {muscle.name!r}: unknown body {obj.body!r}"
            )
        pw = muscle.path.wraps[0]
        start = 0 if pw.range[0] < 1 else pw.range[0] - 1
        end = n - 1 if pw.range[1] < 1 else pw.range[1] - 1
        if not (0 <= start <= end < n):
            raise ModelError(
                f"PathWrap over {obj.name!r}: range {pw.range} is outside the path's {n} points"
            )
        pos = [self._point_expr(p, q, tr, muscle.name) for p in pts]
        straight = [ca.norm_2(pos[i] - pos[i + 1]) for i in range(n - 1)]
        total: Any = 0
        for d in straight:
            total = total + d
        c1, c2 = ca.SX.sym("c1", 3), ca.SX.sym("c2", 3)
        R_B, p_B = tr[obj.body]
        R_W, t_W = ca.DM(obj.rotation), ca.DM(np.asarray(obj.translation))

        def local(x: Any) -> Any:
            return ca.mtimes(R_W.T, ca.mtimes(R_B.T, x - p_B) - t_W)

        def ground(c: Any) -> Any:
            return p_B + ca.mtimes(R_B, ca.mtimes(R_W, c) + t_W)

        best_len: Any = ca.SX(0)
        best_change: Any = ca.SX(1e300)  # "no WRAPPED segment yet"
        best_seg: Any = ca.SX(-1)
        best_r1: Any = ca.SX.zeros(3)
        best_r2: Any = ca.SX.zeros(3)
        found: Any = ca.SX(0)
        if obj.active:
            loc = {i: local(pos[i]) for i in range(start, end + 1)}
            for j in range(start, end):
                pl, sl = loc[j], loc[j + 1]
                if isinstance(obj, WrapCylinder):
                    status, r1, r2, surf = cylinder_segment_casadi(obj, pl, sl)
                else:
                    assert isinstance(obj, WrapSphere)
                    status, r1, r2, surf = sphere_segment_casadi(obj, pl, sl)
                r1v, r2v = r1, r2
                wrapped = status >= WRAPPED
                seg_len = ca.if_else(
                    wrapped,
                    ca.norm_2(pl - r1v) + surf + ca.norm_2(r2v - sl),
                    ca.norm_2(pl - sl),
                )
                change = seg_len - straight[j]
                take_m = ca.logic_and(status == MANDATORY_WRAP, ca.logic_not(found))
                take_w = ca.logic_and(
                    ca.logic_and(status == WRAPPED, ca.logic_not(found)), change < best_change
                )
                take = ca.logic_or(take_m, take_w)
                best_len = ca.if_else(take, change, best_len)
                best_change = ca.if_else(take_w, change, best_change)
                best_seg = ca.if_else(take, j, best_seg)
                best_r1 = ca.if_else(take, r1v, best_r1)
                best_r2 = ca.if_else(take, r2v, best_r2)
                found = ca.logic_or(found, take_m)
        length = total + best_len
        # the same path with the tangent points c1, c2 fixed in the wrap frame
        fixed: Any = total
        g1, g2 = ground(c1), ground(c2)
        for j in range(start, end):
            detour = ca.norm_2(pos[j] - g1) + ca.norm_2(g2 - pos[j + 1])
            fixed = fixed + ca.if_else(best_seg == j, detour - straight[j], 0)
        return _SingleWrap(
            length,
            fixed,
            c1,
            c2,
            best_r1,
            best_r2,
            best_seg,
            ground(best_r1),
            ground(best_r2),
            tuple(pos),
        )

    def _wrap_for_segment(self, muscle: Muscle, i: int, j: int) -> WrapObject | None:
        if self._wrap_segment is None:
            return None
        for w in muscle.path.wraps:
            lo, hi = w.range
            n = len(muscle.path.points)
            lo = 0 if lo < 0 else lo - 1  # OpenSim ranges are 1-based point indices
            hi = n - 1 if hi < 0 else hi - 1
            if lo <= i and j <= hi:
                if w.wrap_object not in self._wraps:
                    raise ModelError(
                        f"muscle {muscle.name!r}: wrap object {w.wrap_object!r} not found"
                    )
                return self._wraps[w.wrap_object]
        return None

    def _segment_length(
        self, muscle: Muscle, i: int, j: int, pi: Any, pj: Any, tr: Mapping[str, Any]
    ) -> Any:
        wo = self._wrap_for_segment(muscle, i, j)
        if wo is None or self._wrap_segment is None:
            return ca.norm_2(pj - pi)
        R_B, p_B = tr[wo.body]
        R_W = ca.mtimes(R_B, ca.DM(wo.rotation))
        p_W = p_B + ca.mtimes(R_B, ca.DM(np.asarray(wo.translation)))
        return self._wrap_segment(wo, ca.mtimes(R_W.T, pi - p_W), ca.mtimes(R_W.T, pj - p_W))

    def _length_expr(self, muscle: Muscle, q: Any, tr: Mapping[str, Any]) -> Any:
        pts = muscle.path.points
        if len(pts) < 2:
            raise ModelError(f"muscle {muscle.name!r}: a path needs ≥ 2 points, has {len(pts)}")
        pos = [self._point_expr(p, q, tr, muscle.name) for p in pts]
        act = [self._activity(p, q) for p in pts]
        total: Any = 0
        # Segment (i, j) counts when i and j are active and every point between is inactive;
        # only conditional points can be inactive, so j runs until the next fixed point.
        for i in range(len(pts) - 1):
            between: Any = 1
            for j in range(i + 1, len(pts)):
                w = act[i] * act[j] * between
                seg = self._segment_length(muscle, i, j, pos[i], pos[j], tr)
                total = total + (seg if isinstance(w, int) and w == 1 else w * seg)
                if not isinstance(pts[j], ConditionalPathPoint):
                    break
                between = between * (1 - act[j])
        return total

    # ------------------------------------------------------------------ numeric
    def _mapped(self, fn: Any, n_frames: int) -> Any:
        """``fn.map(n_frames)``, built once per (function, n_frames)."""
        key = (fn.name(), n_frames)
        cache: dict[tuple[str, int], Any] = self.__dict__.setdefault("_map_cache", {})
        if key not in cache:
            cache[key] = fn.map(n_frames)
        return cache[key]

    def _q(self, q: ArrayLike, name: str = "q") -> FloatArray:
        return self.kinematics._check_q(q, name)

    def lengths(self, q: ArrayLike) -> FloatArray:
        """Muscle–tendon (path) lengths, (n_frames, n_muscles) [m]."""
        qa = self._q(q)
        (L,) = _evaluate(self.length_function, qa.shape[0], qa, cache=self._buffers)
        if self._wrap_paths is not None:
            Lw, _, _ = self._wrap_paths.evaluate(qa, derivative=False)
            L[:, self._wrapped] = Lw
        return L

    def wrapping_active(self, q: ArrayLike) -> NDArray[np.bool_]:
        """Whether any wrap object of each muscle's path is wrapped, (n_frames, n_muscles)."""
        qa = self._q(q)
        out = np.zeros((qa.shape[0], len(self.muscles)), dtype=bool)
        if self._closed:
            out[:, self._closed] = self._closed_values(qa)[0] >= 0
        if self._wrap_paths is not None:
            self._wrap_paths.evaluate(qa, derivative=False)
            out[:, self._wrapped] = self._wrap_paths.last_active
        return out

    def current_paths(self, q: ArrayLike) -> dict[str, CurrentPath]:
        """The current path (points and tangent points in path order) of each wrapped muscle.

        Keys are the names of the muscles whose paths have wrap objects (wrapping not ignored);
        see :class:`CurrentPath` for the slots. Tangent points are OpenSim's wrap points, fixed
        on the wrap object's body.
        """
        qa = self._q(q)
        out: dict[str, CurrentPath] = {}
        if self._closed:
            seg, X = self._closed_values(qa)
            off = 0
            for c, i in enumerate(self._closed):
                n = len(self.muscles[i].path.points)
                pts = X[:, off : off + 3 * (n + 2)].reshape(-1, n + 2, 3)
                off += 3 * (n + 2)
                out[self.muscles[i].name] = _single_wrap_current_path(seg[:, c], pts)
        if self._wrap_paths is not None:
            self._wrap_paths.evaluate(qa, derivative=False)
            out.update(
                (self.muscles[i].name, cp)
                for i, cp in zip(self._wrapped, self._wrap_paths.last_paths, strict=True)
            )
        return {m.name: out[m.name] for m in self.muscles if m.name in out}

    def _closed_values(self, qa: FloatArray) -> tuple[NDArray[np.int64], FloatArray]:
        """Wrapped segment (n_frames, n_closed; −1: none) and the points and tangent points in
        ground of the single-wrap paths computed in CasADi."""
        seg, X = _evaluate(self._closed_function, qa.shape[0], qa, cache=self._buffers)
        nf = qa.shape[0]
        return np.rint(seg.reshape(nf, -1)).astype(np.int64), X.reshape(nf, -1)

    def moment_arms(self, q: ArrayLike) -> FloatArray:
        """Moment arms r = −∂L/∂q (total along couplers), (n_frames, n_coords, n_muscles) [m].

        Rows of dependent (coupled) coordinates are zero; for translational coordinates the
        value is dimensionless.
        """
        qa = self._q(q)
        (Ra,) = _evaluate(self._ma_function, qa.shape[0], qa, cache=self._buffers)
        Ra = Ra.reshape(qa.shape[0], qa.shape[1], len(self.muscles))  # one muscle: a column
        if self._wrap_paths is not None:
            _, G, _ = self._wrapped_derivatives(qa)
            Ra[:, :, self._wrapped] = -np.einsum(
                "fjm,fji->fim", G, self.kinematics.coupling_matrix(qa)
            )
        return Ra

    def length_gradient(self, q: ArrayLike) -> FloatArray:
        """Partial derivatives ∂L/∂q_j (each coordinate on its own, the couplers not applied),
        (n_frames, n_muscles, n_coords) [m/rad, m/m], wrapped paths included.

        The generalized force a path with tension T applies is −T·∂L/∂q (virtual work), on
        every coordinate — dependent ones too — as the body forces of the path would.
        """
        qa = self._q(q)
        (J,) = _evaluate(self._dl_function, qa.shape[0], qa, cache=self._buffers)
        J = J.reshape(qa.shape[0], len(self.muscles), qa.shape[1])
        if self._wrap_paths is not None:
            _, G, _ = self._wrapped_derivatives(qa)  # the moment arms. gradient
            J[:, self._wrapped, :] = G.transpose(0, 2, 1)
        return J

    def _wrapped_derivatives(self, qa: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Lengths, and the gradients (n_frames, n_coords, n_wrapped) that give the moment
        arms and the speeds (the same, −∂L/∂q_j, except for OpenSim's method with several wrap
        objects: see :func:`_fixed_tangent_gradient`)."""
        assert self._wrap_paths is not None
        Lw, G, Gv = self._wrap_paths.evaluate(qa, derivative=True, method=self.moment_arm_method)
        assert G is not None and Gv is not None
        return Lw, G.transpose(0, 2, 1), Gv.transpose(0, 2, 1)

    def evaluate(self, q: ArrayLike, u: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Lengths [m], lengthening speeds [m/s] (n_frames, n_muscles) and moment arms [m]
        (n_frames, n_coords, n_muscles), from coordinates ``q`` and speeds ``u``."""
        qa = self._q(q)
        ua = self._q(u, "u")
        if ua.shape != qa.shape:
            raise InputError(f"u has shape {ua.shape}, q has {qa.shape}: they must match")
        f = self.geometry_function
        if self._wrap_paths is not None and _overlap(f):
            # the tape interpreter releases the interpreter lock: it runs on a second thread
            # while this one computes the numerically wrapped paths (numpy and Python)
            job = _side_thread().submit(_evaluate, f, qa.shape[0], qa, ua, cache=self._buffers)
            Lw, G, Gv = self._wrapped_derivatives(qa)
            La, Va, Ra = job.result()
        else:
            La, Va, Ra = _evaluate(f, qa.shape[0], qa, ua, cache=self._buffers)
            if self._wrap_paths is not None:
                Lw, G, Gv = self._wrapped_derivatives(qa)
        Ra = Ra.reshape(qa.shape[0], qa.shape[1], len(self.muscles))  # one muscle: a column
        if self._wrap_paths is not None:
            La[:, self._wrapped] = Lw
            Va[:, self._wrapped] = np.einsum("fjm,fj->fm", Gv, ua)
            Ra[:, :, self._wrapped] = -np.einsum(
                "fjm,fji->fim", G, self.kinematics.coupling_matrix(qa)
            )
        return La, Va, Ra


_side: Any = None


def _side_thread() -> Any:
    """One worker thread of the process (started at its first use), for :func:`_overlap`."""
    global _side
    if _side is None:
        from concurrent.futures import ThreadPoolExecutor

        _side = ThreadPoolExecutor(max_workers=1, thread_name_prefix="musclesolve-geometry")
    return _side


def _overlap(f: ca.Function) -> bool:
    """Whether the geometry function ``f`` runs beside the numeric wrapping: on the tape (its
    C releases the interpreter lock; CasADi's own calls do not) and with two CPUs or more.
    Measured on rlu-run (72 frames, 3–4 ms on the tape beside ~20 ms of numeric wrapping):
    the geometry evaluation takes the wrapping's time alone."""
    from musclesolve.model.tape import TapeFunction

    if not isinstance(f, TapeFunction):
        return False
    from musclesolve._host import usable_cpus

    return usable_cpus() >= 2


def _jacobian_rows(L: Any, q: Any, reverse: set[int]) -> Any:
    """∂L/∂q (n_muscles, n_coords): forward mode (``casadi.jacobian``) for most rows, and one
    reverse-mode gradient per row in ``reverse`` (the wrapped paths computed in CasADi), which
    sweeps only that path's graph (measured on rlu-run: 198k instructions against 452k for
    forward mode over all rows, built in 0.5 s against 1.4 s; the same values to round-off)."""
    n = L.shape[0]
    if n == 0:
        return ca.SX(0, q.shape[0])
    fwd = [i for i in range(n) if i not in reverse]
    Jf = ca.jacobian(L[fwd], q) if fwd else None
    rows = []
    for i in range(n):
        if i in reverse:
            rows.append(ca.gradient(L[i], q).T)
        else:
            assert Jf is not None
            rows.append(Jf[fwd.index(i), :])
    return ca.vertcat(*rows)


@dataclass(frozen=True)
class _SingleWrap:
    """CasADi expressions of a path over one cylinder or sphere (:meth:`PathGeometry.
    _single_wrap_expr`): ``length``; ``fixed_length``, the length of the path through the
    tangent points ``c1``, ``c2`` (symbols, wrap-object frame) held on the wrap body, whose
    derivative at ``c1 = r1``, ``c2 = r2`` is OpenSim's ``computeMomentArm`` /
    ``getLengtheningSpeed`` derivative; the tangent points ``r1``, ``r2`` (object frame) and
    ``r1g``, ``r2g`` (ground) of the wrapped segment ``segment`` (−1: no wrap)."""

    length: Any
    fixed_length: Any
    c1: Any
    c2: Any
    r1: Any
    r2: Any
    segment: Any
    r1g: Any
    r2g: Any
    points: tuple[Any, ...]  # the path points in ground


class _WrappedPaths:
    """Wrapped muscle paths: CasADi kinematics (points, wrap-body poses and their Jacobians)
    feeding :func:`musclesolve.model.wrapping.wrapped_path_lengths` (numpy, OpenSim's
    algorithms, exact forward-mode derivatives; all paths in one call, those over several wrap
    objects with the same numbers of points and wraps computed together)."""

    def __init__(self, geo: PathGeometry, muscles: list[Muscle]) -> None:
        self.geo = geo
        self.muscles = muscles
        # the layout of the CasADi outputs X (each path's points, 3 rows each, then each wrap
        # body's rotation and origin, 12 rows) and A (each point's activity), without building
        # them: the functions may come compiled from the cache (see _function)
        self._layout: list[dict[str, Any]] = []
        body_off: dict[str, int] = {}
        n_pos = sum(3 * len(m.path.points) for m in muscles)
        off = a_off = 0
        for m in muscles:
            pts = m.path.points
            if len(pts) < 2:
                raise ModelError(f"muscle {m.name!r}: a path needs ≥ 2 points, has {len(pts)}")
            wraps = []
            for pw in m.path.wraps:
                if pw.wrap_object not in geo._wraps:
                    raise ModelError(f"muscle {m.name!r}: wrap object {pw.wrap_object!r} not found")
                obj = geo._wraps[pw.wrap_object]
                if obj.body not in body_off:
                    body_off[obj.body] = n_pos + 12 * len(body_off)
                wraps.append((obj, pw, body_off[obj.body]))
            rows = list(range(off, off + 3 * len(pts)))
            for _, _, boff in wraps:
                rows.extend(range(boff, boff + 12))
            self._layout.append(
                {
                    "off": off,
                    "n": len(pts),
                    "act": a_off,
                    "wraps": wraps,
                    "bodies": tuple(pt.body for pt in pts),
                    "rows": np.array(rows, dtype=np.intp),  # of X: its points and wrap bodies
                }
            )
            off += 3 * len(pts)
            a_off += len(pts)
        self._wrap_bodies = tuple(body_off)  # in order of their rows
        self.n_x = n_pos + 12 * len(body_off)
        self._n_pos = n_pos
        self.n_a = a_off
        self._funs: dict[str, ca.Function] = {}
        self._jobs: dict[tuple[int, bytes], _Job] = {}
        self._gathers: dict[tuple[Any, ...], tuple[NDArray[np.intp], ...]] = {}
        self._last: tuple[FloatArray, list[dict[str, Any]], list[Any]] = (
            np.zeros((0, n_pos)),
            [],
            [],
        )

    def _function(self, name: str) -> ca.Function:
        """``wrap_inputs`` (q → X, A, ∂X/∂q) or ``wrap_inputs_value`` (q → X, A): compiled
        from the cache when it has it, else built (and compiled as the geometry says)."""
        f = self._funs.get(name)
        if f is None:
            f = self.geo._cached(name)
            if f is None:
                q, X, A = self._symbolic()
                outs = [X, A, ca.jacobian(X, q)] if name == "wrap_inputs" else [X, A]
                f = self.geo._maybe_compile(ca.Function(name, [q], outs))
            self._funs[name] = f
        return f

    def _symbolic(self) -> tuple[Any, Any, Any]:
        """q and the CasADi X(q), A(q) of :attr:`_layout`."""
        geo = self.geo
        q, tr = geo.kinematics.shared_symbolic()
        xs: list[Any] = []
        acts: list[Any] = []
        for m in self.muscles:
            for pt in m.path.points:
                xs.append(geo._point_expr(pt, q, tr, m.name))
                acts.append(geo._activity(pt, q))
        body_x = []
        for b in self._wrap_bodies:
            R_b, p_b = tr[b]
            body_x.append(ca.vertcat(*[R_b[i, j] for i in range(3) for j in range(3)], p_b))
        X = ca.vertcat(*xs, *body_x)
        A = ca.vertcat(*[ca.SX(a) if isinstance(a, int) else a for a in acts])
        assert X.shape[0] == self.n_x and A.shape[0] == self.n_a
        return q, X, A

    @property
    def _fun(self) -> ca.Function:
        return self._function("wrap_inputs")

    @property
    def _fun_value(self) -> ca.Function:
        return self._function("wrap_inputs_value")

    def _job(self, mi: int, pattern: NDArray[np.bool_]) -> _Job:
        """The parts of path ``mi``'s job that depend only on its pattern of active points
        (kept per pattern: the patterns of a trial are few)."""
        key = (mi, pattern.tobytes())
        job = self._jobs.get(key)
        if job is None:
            from musclesolve.model import wrapping as W

            lay = self._layout[mi]
            npts = lay["n"]
            active = np.flatnonzero(pattern)
            pws, objs, kept, boffs = [], [], [], []
            for wi, (obj, pw, boff) in enumerate(lay["wraps"]):
                rr = _active_range(pw.range, npts, pattern)
                if rr is None:
                    continue
                kept.append(wi)
                pws.append(W.PathWrap(pw.wrap_object, pw.method, rr))
                objs.append(obj)
                boffs.append(boff)
            point_rows = (lay["off"] + 3 * active[:, None] + np.arange(3)).ravel()
            b = np.asarray(boffs, dtype=np.intp).reshape(-1, 1)
            job = _Job(
                active,
                kept,
                pws,
                objs,
                boffs,
                [lay["bodies"][i] for i in active],
                [lay["wraps"][w][0].body for w in kept],
                point_rows.astype(np.intp),
                (b + np.arange(9)).astype(np.intp),
                (b + 9 + np.arange(3)).astype(np.intp),
            )
            self._jobs[key] = job
        return job

    def evaluate(
        self, qa: FloatArray, derivative: bool, method: str = "exact"
    ) -> tuple[FloatArray, FloatArray | None, FloatArray | None]:
        """Lengths (n_frames, n_wrapped) [m] and, if asked, two gradients (n_frames,
        n_wrapped, n), of the moment arms and of the speeds: ``method="exact"`` both ∂L/∂q,
        ``"opensim"`` with the tangent points held fixed on their wrap objects, as OpenSim's
        ``computeMomentArm`` and ``getLengtheningSpeed`` (see :func:`_fixed_tangent_gradient`)."""
        from musclesolve.model import wrapping as W

        nf, n = qa.shape
        # J: ∂X/∂q as its nonzeros (n_frames, nnz), in the order of the rows and columns of
        # sparse_pattern (not scattered into a dense (n_frames, n_x, n_coords), most of it zero)
        if derivative:
            X, Am, J = _evaluate(self._fun, nf, qa, cache=self.geo._buffers, raw=(2,))
        else:
            X, Am = _evaluate(self._fun_value, nf, qa, cache=self.geo._buffers)
            J = None
        X = X.reshape(nf, self.n_x)
        A = Am.reshape(nf, self.n_a) > 0.5
        L = np.zeros((nf, len(self.muscles)))
        G = np.zeros((nf, len(self.muscles), n)) if derivative else None
        Gv = np.zeros((nf, len(self.muscles), n)) if derivative else None
        # the coordinates each row of X depends on in these frames (the derivative columns of
        # each path: those of its points' and wrap bodies' rows)
        nonzero = None
        if J is not None:
            j_rows, j_cols = sparse_pattern(self._fun, 2)
            nonzero = np.zeros((self.n_x, n), dtype=bool)
            nonzero[j_rows, j_cols] = np.any(J != 0.0, axis=0)
        jobs: list[dict[str, Any]] = []  # one per muscle and pattern of active points
        for mi, lay in enumerate(self._layout):
            npts = lay["n"]
            act = A[:, lay["act"] : lay["act"] + npts]
            cols: Any = []
            if nonzero is not None:
                cols = np.flatnonzero(np.any(nonzero[lay["rows"]], axis=0))
            if np.all(act == act[:1]):  # one pattern (np.unique's, without its sort)
                patterns, inverse = act[:1], np.zeros(nf, dtype=np.intp)
            else:
                patterns, inverse = np.unique(act, axis=0, return_inverse=True)
            for pi, pattern in enumerate(patterns):
                frames = np.flatnonzero(inverse.ravel() == pi)
                st = self._job(mi, pattern)
                # X's rows of the job, gathered in one indexing each: the active points
                # (n_frames, n_active, 3; the points outermost in memory, as P[frames][:,
                # active] laid them out: the sums over the points, such as the straight length,
                # depend on it); each kept wrap's body rotation and origin, stacked over the
                # wraps (n_kept, n_frames, 3, 3) and (n_kept, n_frames, 3)
                n_k, n_fr = len(st.boffs), len(frames)
                rots = X[frames[None, :, None], st.rot_rows[:, None, :]].reshape(n_k, n_fr, 3, 3)
                poss = X[frames[None, :, None], st.pos_rows[:, None, :]]
                jobs.append(
                    {
                        "mi": mi,
                        "frames": frames,
                        "static": st,
                        "cols": cols,
                        "args": {
                            "points": X[
                                frames[None, :, None], st.point_rows.reshape(-1, 1, 3)
                            ].transpose(1, 0, 2),
                            "path_wraps": st.path_wraps,
                            "wrap_objects": st.objects,
                            "wrap_body_rotations": list(rots),
                            "wrap_body_positions": list(poss),
                        },
                    }
                )
        exact = J is not None and method != "opensim"

        # J's nonzeros and a zero after them (for the entries outside its pattern), read through
        # one flat index per job (self._gather)
        Jz = None if J is None else np.concatenate([J.reshape(-1), np.zeros(1)])

        def derivatives(job: dict[str, Any], cols: Any) -> tuple[Any, list[Any], list[Any]]:
            """∂/∂q over ``cols`` of the job's points (n_frames, n_active, 3, k), and of its
            wrap bodies' rotations (n_frames, 3, 3, k) and origins (n_frames, 3, k), one per
            kept wrap (:meth:`_gather`)."""
            assert Jz is not None
            return self._gather(Jz, nf, n, job["static"], job["frames"], cols)

        for job in jobs:
            if exact and len(job["cols"]):
                dP, drots, dposs = derivatives(job, job["cols"])
                job["args"]["points_derivative"] = dP
                job["args"]["rotations_derivative"] = drots
                job["args"]["positions_derivative"] = dposs
        results = W.wrapped_path_lengths([job["args"] for job in jobs])
        for job, res in zip(jobs, results, strict=True):
            mi, frames, cols = job["mi"], job["frames"], job["cols"]
            every = frames.size == nf  # (then frames is 0 … nf − 1: slices, not indices)
            if J is not None and len(cols):
                assert G is not None and Gv is not None
                if exact:
                    assert res.length_gradient is not None
                    g_ma = g_v = res.length_gradient
                else:
                    dP, drots, dposs = derivatives(job, cols)
                    g_ma, g_v = _fixed_tangent_gradient(
                        res,
                        job["args"]["points"],
                        dP,
                        job["args"]["wrap_body_rotations"],
                        job["args"]["wrap_body_positions"],
                        drots,
                        dposs,
                        job["static"].point_bodies,
                        job["static"].wrap_bodies,
                    )
                if every:
                    G[:, mi, cols] = g_ma
                    Gv[:, mi, cols] = g_v
                else:
                    G[np.ix_(frames, np.array([mi]), cols)] = g_ma[:, None, :]
                    Gv[np.ix_(frames, np.array([mi]), cols)] = g_v[:, None, :]
            if every:
                L[:, mi] = res.length
            else:
                L[frames, mi] = res.length
        # what last_active and last_paths are made from, when asked
        self._last = (X[:, : self._n_pos].copy(), jobs, results)
        return L, G, Gv

    def _gather(
        self,
        Jz: FloatArray,
        nf_all: int,
        n_coords: int,
        st: _Job,
        frames: NDArray[np.intp],
        cols: NDArray[np.intp],
    ) -> tuple[FloatArray, list[FloatArray], list[FloatArray]]:
        """The derivatives of a job's rows of X over the coordinates ``cols`` in ``frames``,
        from ``Jz`` (J's nonzeros over ``nf_all`` frames and ``n_coords`` coordinates, frames
        first, then a zero for the entries outside its pattern) in one ``take`` of precomputed
        flat indices (kept per job, frames and columns: a trial's calls repeat them): the
        points' (n_frames, n_active, 3, k) and, per kept wrap, its body rotation's
        (n_frames, 3, 3, k) and origin's (n_frames, 3, k). Each is laid out in memory as
        indexing a dense J (its rows innermost) laid it out: points (active, k, frames, 3),
        rotations (k, frames, 9), origins (k, frames, 3). The layout decides the order of
        some sums over them (:func:`_fixed_tangent_gradient`'s ``einsum_inner``, the jets'
        products), so it keeps the results' bits."""
        nnz = (Jz.size - 1) // max(nf_all, 1)
        key = (id(st), frames.tobytes(), cols.tobytes(), nf_all, n_coords, nnz)
        hit = self._gathers.get(key)
        if hit is None:
            j_rows, j_cols = sparse_pattern(self._fun, 2)
            lut = np.full((self.n_x, n_coords), -1, dtype=np.intp)  # each entry's nonzero
            lut[j_rows, j_cols] = np.arange(j_rows.size)
            fr = frames.astype(np.intp)
            c = cols.astype(np.intp)

            def flat(rows: NDArray[np.intp], f: NDArray[np.intp], cc: NDArray[np.intp]) -> Any:
                k = lut[rows, cc]
                return np.where(k >= 0, f * nnz + k, nf_all * nnz)

            # in memory: points (active, k, frames, 3); rotations (wraps, k, frames, 9);
            # origins (wraps, k, frames, 3)
            i_p = flat(
                st.point_rows.reshape(-1, 1, 1, 3), fr[None, None, :, None], c[None, :, None, None]
            )
            i_r = flat(
                st.rot_rows[:, None, None, :], fr[None, None, :, None], c[None, :, None, None]
            )
            i_o = flat(
                st.pos_rows[:, None, None, :], fr[None, None, :, None], c[None, :, None, None]
            )
            hit = (i_p.ravel(), i_r.ravel(), i_o.ravel())
            if len(self._gathers) >= 64:
                self._gathers.pop(next(iter(self._gathers)))
            self._gathers[key] = hit
        nfr, k, n_k = len(frames), len(cols), len(st.boffs)
        dP = Jz.take(hit[0]).reshape(len(st.active), k, nfr, 3).transpose(2, 0, 3, 1)
        dR = Jz.take(hit[1]).reshape(n_k, k, nfr, 9)
        dO = Jz.take(hit[2]).reshape(n_k, k, nfr, 3).transpose(0, 2, 3, 1)
        return dP, list(np.moveaxis(dR, 1, -1).reshape(n_k, nfr, 3, 3, k)), list(dO)

    @property
    def last_active(self) -> NDArray[np.bool_]:
        """Whether any wrap object of each path is wrapped, (n_frames, n_wrapped), in the last
        :meth:`evaluate`."""
        X, jobs, results = self._last
        out = np.zeros((X.shape[0], len(self.muscles)), dtype=bool)
        for job, res in zip(jobs, results, strict=True):
            out[job["frames"], job["mi"]] = res.wrap_active.any(axis=1)
        return out

    @property
    def last_paths(self) -> list[CurrentPath]:
        """The current path of each path in the last :meth:`evaluate`."""
        X, jobs, results = self._last
        nf = X.shape[0]
        out: list[CurrentPath] = []
        for lay in self._layout:
            npts, off = lay["n"], lay["off"]
            n_w = len(lay["wraps"])
            tangent = np.zeros((nf, npts + 2 * n_w, 3))
            tangent[:, :npts] = X[:, off : off + 3 * npts].reshape(nf, npts, 3)
            out.append(
                CurrentPath(
                    np.full((nf, npts + 2 * n_w), -1, dtype=np.int64), tangent, tangent.copy()
                )
            )
        for job, res in zip(jobs, results, strict=True):
            cp, st = out[job["mi"]], job["static"]
            n_pts = self._layout[job["mi"]]["n"]
            _record_order(
                cp.order, cp.points, cp.ground, job["frames"], st.active, n_pts, st.kept, res
            )
        return out


@dataclass(frozen=True)
class _Job:
    """What a path's job over one pattern of active points needs besides the frames' values
    (:meth:`_WrappedPaths._job`): the active points, the kept wraps (indices into the path's
    wraps), their PathWraps over the active points, objects and rows of X, and the bodies
    of the active points and of the kept wraps; and the rows of X of the active points
    (n_active · 3), of the kept wraps' body rotations (n_kept, 9) and origins (n_kept, 3)."""

    active: NDArray[np.intp]
    kept: list[int]
    path_wraps: list[Any]
    objects: list[Any]
    boffs: list[int]
    point_bodies: list[str]
    wrap_bodies: list[str]
    point_rows: NDArray[np.intp]
    rot_rows: NDArray[np.intp]
    pos_rows: NDArray[np.intp]


@dataclass(frozen=True)
class CurrentPath:
    """A wrapped path as OpenSim's ``GeometryPath::getCurrentPath`` lists it, all frames.

    Slots ``0 … n_points − 1`` are the path's points, slots ``n_points + 2w`` and
    ``n_points + 2w + 1`` the first and second tangent point of its w-th ``PathWrap``.

    Attributes
    ----------
    order
        (n_frames, n_slots) the slots of the current path in path order (active points with the
        tangent points of the wrapped objects inserted), padded with −1.
    points
        (n_frames, n_slots, 3) every slot's location in ground [m] (inactive points where they
        would be; tangent points of objects that do not wrap are zero): where the point is on
        its body (``getLocation`` in its parent frame), where OpenSim applies the path's forces.
    ground
        (n_frames, n_slots, 3) the same locations as OpenSim's ``getLocationInGround`` returns
        them, which its path length, lengthening speed and force directions use. They differ
        from ``points`` only for tangent points of paths with several wrap objects, where
        OpenSim's cached location can be an earlier pass's (see
        :class:`musclesolve.model.wrapping.WrappedPath`).
    """

    order: NDArray[np.int64]
    points: FloatArray
    ground: FloatArray


def _single_wrap_current_path(seg: NDArray[np.int64], pts: FloatArray) -> CurrentPath:
    """The current path of a single-wrap path: slots 0 … n − 1 its points, n and n + 1 the
    tangent points, inserted after point ``seg`` (per frame; −1: not wrapped)."""
    n2 = pts.shape[1]
    n = n2 - 2
    slot = np.arange(n2)[None, :]
    s = seg[:, None]
    order = np.where(slot <= s, slot, slot - 2)
    order = np.where(slot == s + 1, n, order)
    order = np.where(slot == s + 2, n + 1, order)
    order = np.where((seg < 0)[:, None], np.where(slot < n, slot, -1), order)
    points = pts.copy()
    points[seg < 0, n:] = 0.0
    return CurrentPath(order, points, points)


def _record_order(
    order: NDArray[np.int64],
    tangent: FloatArray,
    cached: FloatArray,
    frames: NDArray[np.intp],
    active: NDArray[np.intp],
    npts: int,
    kept: list[int],
    res: Any,
) -> None:
    """Fill ``order``/``tangent``/``cached`` rows ``frames`` from a wrapped_path_length result
    over the points ``active`` (indices of the path's points), whose wraps are ``kept``."""
    slots = res.extras.get("order")
    cached[frames, :npts] = tangent[frames, :npts]
    c1 = res.r1 if res.cached_r1 is None else res.cached_r1
    c2 = res.r2 if res.cached_r2 is None else res.cached_r2
    for c, wi in enumerate(kept):
        on = res.wrap_active[:, c, None]
        tangent[frames, npts + 2 * wi] = np.where(on, res.r1[:, c], 0.0)
        tangent[frames, npts + 2 * wi + 1] = np.where(on, res.r2[:, c], 0.0)
        cached[frames, npts + 2 * wi] = np.where(on, c1[:, c], 0.0)
        cached[frames, npts + 2 * wi + 1] = np.where(on, c2[:, c], 0.0)
    if slots is None:  # one wrap object: its two tangent points after active point `segment`
        na = len(active)
        seg = res.segment[:, 0] if kept else np.full(len(frames), -1)
        wrapped = seg >= 0
        slot = np.arange(na + 2)
        # position k of the current path: point k (k ≤ seg), r1, r2, then point k − 2
        idx = np.where(slot[None, :] <= seg[:, None], slot[None, :], slot[None, :] - 2)
        rows = np.where(wrapped[:, None], active[np.clip(idx, 0, na - 1)], -1)
        if kept:
            w0 = npts + 2 * kept[0]
            rows = np.where(slot[None, :] == seg[:, None] + 1, w0, rows)
            rows = np.where(slot[None, :] == seg[:, None] + 2, w0 + 1, rows)
        rows[~wrapped, :na] = active
        rows[~wrapped, na:] = -1
        order[frames, : na + 2] = rows
        return
    # several wrap objects: wrapped_path_length's slots (active points, then the tangent
    # points of the kept wraps) mapped to the path's slots
    to_path = np.concatenate([active, [npts + 2 * wi + s for wi in kept for s in (0, 1)]]).astype(
        np.int64
    )
    order[frames, : slots.shape[1]] = np.where(slots >= 0, to_path[np.maximum(slots, 0)], -1)


def _active_range(rng: tuple[int, int], n_points: int, active: Any) -> tuple[int, int] | None:
    """A PathWrap's 1-based point range mapped to the active points (OpenSim's
    GeometryPath::applyWrapObjects: the first active point at or after the start, the last
    active point at or before the end); None when none is active."""
    start = 0 if rng[0] < 1 else rng[0] - 1
    end = n_points - 1 if rng[1] < 1 else rng[1] - 1
    act = [i for i in range(start, end + 1) if active[i]]
    if not act:
        return None
    pos = np.cumsum(active) - 1  # index of each point among the active ones
    return int(pos[act[0]]) + 1, int(pos[act[-1]]) + 1


def _fixed_tangent_gradient(
    res: Any,
    pts: FloatArray,
    dpts: FloatArray,
    rots: list[FloatArray],
    poss: list[FloatArray],
    drots: list[FloatArray],
    dposs: list[FloatArray],
    point_bodies: list[str],
    wrap_bodies: list[str],
) -> tuple[FloatArray, FloatArray]:
    """OpenSim's derivatives with every tangent point held fixed on its wrap object's body.

    Returns ``(g_ma, g_v)``, each (n_frames, k): the gradients whose products give OpenSim's
    ``computeMomentArm`` (r = −g_ma·C, C the coupling) and ``getLengtheningSpeed``
    (dL/dt = g_v·u).

    - ``computeMomentArm``: ``MomentArmSolver::solve`` applies a unit tension through
      ``GeometryPath::produceForces`` and maps it by Jᵀ (opensim-core 4.6,
      ``Simulation/MomentArmSolver.cpp``, ``Simulation/Model/GeometryPath.cpp``): for each pair
      of consecutive current-path points A, B on *different* bodies, forces ±e at the points'
      locations on their bodies, with e the direction between their ``getLocationInGround``.
      So g_ma = Σ e_AB·(∂A/∂q − ∂B/∂q) over those pairs, e_AB = (G_A − G_B)/|G_A − G_B|.
    - ``getLengtheningSpeed``: ``GeometryPath::computeLengtheningSpeed`` sums
      ``Point::calcSpeedBetween`` over *every* consecutive pair, (v_A − v_B)·e_AB, with the
      velocities of the points fixed on their bodies. So g_v is the same sum over all pairs.

    ∂r/∂q of a tangent point r on body b: ∂R_b/∂q·R_bᵀ(r − p_b) + ∂p_b/∂q. G is OpenSim's
    cached location in ground (``res.cached_r1``/``cached_r2``), which for a path with several
    wrap objects can be an earlier pass's tangent point, while the point itself (where forces
    act, whose velocity is taken) is the last one; with one wrap object G is the point, the
    same-body pairs contribute nothing and the two gradients agree. They equal the derivative of
    the length only where OpenSim's wrap solution is stationary in the tangent points.
    """
    args = (res, pts, dpts, rots, poss, drots, dposs, point_bodies, wrap_bodies)
    native = native_kernels() if _NATIVE_GRADIENT and rots else None
    if (
        native is not None
        and len({einsum_inner(d, 2, 3) for d in drots}) == 1
        and _native_gradient_agrees(native)
    ):
        return _fixed_tangent_gradient_c(native, *args)
    return _fixed_tangent_gradient_numpy(*args)


def _fixed_tangent_gradient_c(
    native: Any,
    res: Any,
    pts: FloatArray,
    dpts: FloatArray,
    rots: list[FloatArray],
    poss: list[FloatArray],
    drots: list[FloatArray],
    dposs: list[FloatArray],
    point_bodies: list[str],
    wrap_bodies: list[str],
) -> tuple[FloatArray, FloatArray]:
    """:func:`_fixed_tangent_gradient_numpy`'s operations in C, frame by frame
    (``_multi_wrap_kernel.c``), for derivatives of one layout (:func:`einsum_inner`)."""
    c1 = res.r1 if res.cached_r1 is None else res.cached_r1
    c2 = res.r2 if res.cached_r2 is None else res.cached_r2
    f64 = np.ascontiguousarray
    return native.fixed_tangent_gradient(
        f64(pts, dtype=np.float64),
        f64(dpts, dtype=np.float64),
        f64(np.stack(rots), dtype=np.float64),
        f64(np.stack(poss), dtype=np.float64),
        f64(np.stack(drots), dtype=np.float64),
        f64(np.stack(dposs), dtype=np.float64),
        (f64(res.r1), f64(res.r2), f64(c1), f64(c2)),
        res.wrap_active,
        _path_slots(res, pts.shape[1]),
        _slot_bodies((*point_bodies, *(b for b in wrap_bodies for _ in (0, 1)))),
        einsum_inner(drots[0], 2, 3),
    )


def _fixed_tangent_gradient_numpy(
    res: Any,
    pts: FloatArray,
    dpts: FloatArray,
    rots: list[FloatArray],
    poss: list[FloatArray],
    drots: list[FloatArray],
    dposs: list[FloatArray],
    point_bodies: list[str],
    wrap_bodies: list[str],
) -> tuple[FloatArray, FloatArray]:
    """:func:`_fixed_tangent_gradient` in numpy."""
    nf, npts, _ = pts.shape
    k = dpts.shape[-1]
    n_w = len(rots)
    c1 = res.r1 if res.cached_r1 is None else res.cached_r1
    c2 = res.r2 if res.cached_r2 is None else res.cached_r2
    # every slot (points, then the two tangent points of each wrap): its location in ground
    # as OpenSim reports it (G), its derivative fixed on its body (D) and its body
    G = np.zeros((nf, npts + 2 * n_w, 3))
    D = np.zeros((nf, npts + 2 * n_w, 3, k))
    G[:, :npts] = pts
    D[:, :npts] = dpts
    bodies = list(point_bodies)
    for w in range(n_w):
        on = res.wrap_active[:, w]
        for s, r, c in ((0, res.r1[:, w], c1[:, w]), (1, res.r2[:, w], c2[:, w])):
            rr = np.where(on[:, None], r, 0.0)
            rel = np.einsum("nji,nj->ni", rots[w], rr - poss[w])  # in the body frame
            G[:, npts + 2 * w + s] = np.where(on[:, None], c, 0.0)
            D[:, npts + 2 * w + s] = np.einsum("nijk,nj->nik", drots[w], rel) + dposs[w]
            bodies.append(wrap_bodies[w])
    slot_body = _slot_bodies(tuple(bodies))
    path = _path_slots(res, npts)
    a_s, b_s = path[:, :-1], path[:, 1:]
    valid = (a_s >= 0) & (b_s >= 0)
    rows = np.arange(nf)[:, None]
    ia, ib = np.maximum(a_s, 0), np.maximum(b_s, 0)
    e = G[rows, ia] - G[rows, ib]
    with np.errstate(invalid="ignore", divide="ignore"):
        e = e / np.linalg.norm(e, axis=-1, keepdims=True)
    term = np.einsum("npi,npik->npk", e, D[rows, ia] - D[rows, ib])
    term = np.where(valid[:, :, None], term, 0.0)
    other = valid & (slot_body[a_s] != slot_body[b_s])
    term_ma = np.where(other[:, :, None], term, 0.0)
    g_ma = np.zeros((nf, k))
    g_v = np.zeros((nf, k))
    for c in range(term.shape[1]):  # summed in path order
        g_v = g_v + term[:, c]
        g_ma = g_ma + term_ma[:, c]
    return g_ma, g_v


#: OpenSim's fixed-tangent-point gradients in the C kernel of the cylinder's library when it
#: is compiled (``_multi_wrap_kernel.c``: the same bits); False: in numpy (for the tests).
_NATIVE_GRADIENT = True
#: :func:`_native_gradient_agrees`'s answer, once asked
_GRADIENT_AGREES: list[bool] = []


def _native_gradient_agrees(native: Any) -> bool:
    """Whether the C gradient gives the numpy code's bits on this machine (numpy's einsum
    orders, which the C follows as ``einsum_inner`` says): checked once per process on a small
    path over two cylinders, with both layouts of the derivatives and one and three directions
    (about a millisecond). False: the numpy code."""
    if not _GRADIENT_AGREES:
        from musclesolve.model import wrapping as W

        rng = np.random.default_rng(0)
        c1 = W.WrapCylinder(name="c1", body="b", radius=0.01, length=0.2)
        c2 = W.WrapCylinder(name="c2", body="b", radius=0.012, length=0.2, translation=(0.05, 0, 0))
        n = 16
        pts = np.array([[-0.05, 0.005, 0.03], [0.15, 0.003, 0.01]])[None] + 0.01 * (
            rng.standard_normal((n, 2, 3))
        )
        rots = [np.linalg.qr(rng.standard_normal((n, 3, 3)))[0] for _ in range(2)]
        poss = [0.005 * rng.standard_normal((n, 3)) for _ in range(2)]
        res = W.wrapped_path_length(pts, [W.PathWrap("c1"), W.PathWrap("c2")], [c1, c2], rots, poss)
        ok = True
        for k, outer in ((1, False), (3, False), (3, True)):

            def d(shape: tuple[int, ...], outer: bool = outer) -> FloatArray:
                a = rng.standard_normal(shape)
                return np.moveaxis(np.moveaxis(a, -1, 0).copy(), 0, -1) if outer else a

            args = (
                res,
                pts,
                d((n, 2, 3, k)),
                rots,
                poss,
                [d((n, 3, 3, k)) for _ in range(2)],
                [d((n, 3, k)) for _ in range(2)],
                ["ground", "b"],
                ["b", "shank"],
            )
            got = _fixed_tangent_gradient_c(native, *args)
            want = _fixed_tangent_gradient_numpy(*args)
            ok &= all(np.array_equal(x, y, equal_nan=True) for x, y in zip(got, want, strict=True))
        _GRADIENT_AGREES.append(bool(ok))
    return _GRADIENT_AGREES[0]


@functools.lru_cache(maxsize=256)
def _slot_bodies(bodies: tuple[str, ...]) -> NDArray[np.int64]:
    """An index per distinct body of each slot, and −1 (the index of padding) at the end."""
    body_id = {b: i for i, b in enumerate(dict.fromkeys(bodies))}
    out = np.array([body_id[b] for b in bodies] + [-1])
    out.flags.writeable = False
    return out


def _path_slots(res: Any, n_points: int) -> NDArray[np.int64]:
    """Each frame's final path as slots (n_frames, n_points + 2·n_wraps), padded with −1:
    slot i < n_points is point i, slot n_points + 2w + s tangent point s of wrap w."""
    order = res.extras.get("order")
    if order is not None:  # several wrap objects: wrapped_path_length's own list
        return np.asarray(order, dtype=np.int64)
    nf = res.length.shape[0]
    n_w = res.wrap_active.shape[1]
    out = np.full((nf, n_points + 2 * n_w), -1, dtype=np.int64)
    slot = np.arange(n_points + 2)[None, :]
    if n_w == 0:
        out[:, :n_points] = np.arange(n_points)
        return out
    seg = np.where(res.wrap_active[:, 0], res.segment[:, 0], -1)[:, None]
    # one wrap object: its two tangent points after point `segment`
    path = np.where(slot <= seg, slot, slot - 2)
    path = np.where(slot == seg + 1, n_points, path)
    path = np.where(slot == seg + 2, n_points + 1, path)
    path = np.where(seg < 0, np.where(slot < n_points, slot, -1), path)
    out[:, : n_points + 2] = path
    return out
