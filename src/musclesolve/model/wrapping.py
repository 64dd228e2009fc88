"""Muscle wrapping surfaces, computed as OpenSim 4.6 computes them.

OpenSim's wrapping (``OpenSim/Simulation/Wrap/*.cpp``, originally SIMM code by Peter Loan) is not
an exact shortest-path (geodesic) solver; it is a set of geometric constructions with heuristics,
and its muscle-tendon lengths are what this module reproduces:

* :class:`WrapCylinder` (``WrapCylinder::wrapLine``): tangent points in the cross-section planes of
  the two path points, slid along the axis onto the plane through the two points and an "apex" on
  the surface; the surface part is the helix ``sqrt((r*theta)**2 + dz**2)``. When the path has a
  single wrap object (OpenSim's ``singleWrap``, visualisation off) that is the whole algorithm and
  it is closed form, so it is written once over a small backend (numpy arrays vectorised over
  frames, or CasADi ``SX`` scalars with ``if_else``): see :func:`cylinder_wrap` and
  :func:`cylinder_wrap_casadi`. With several wrap objects OpenSim also iterates the tangent points
  axially until the straight parts are tangent to the helix within 0.1 degree
  (``_make_spiral_path`` / ``_adjust_tangent_point``); that iteration is reproduced for every
  frame, all frames iterating at once, each with its own iteration count and stopping test.
* :class:`WrapSphere` (``WrapSphere::wrapLine``): exact tangent points in the plane through the two
  points and the centre, great-circle arc, closed form (numpy and CasADi).
* :class:`WrapEllipsoid` (``WrapEllipsoid::wrapLine``): wraps only when the straight line crosses
  the ellipsoid; the wrapping plane is found by the "hybrid" blend of the Frans axis technique and
  a 300-sample "fan" of closest surface points (Graphics Gems IV point-to-ellipsoid Newton
  iteration), the tangent points by OpenSim's damped Gauss-Newton iteration
  (``calcTangentPoint``: ``ssq < 1e-8``, step ``/16`` and doubling line search), and the surface
  length is the length of a polyline of ``int(chord / 1 mm)`` segments on the plane section. All
  of that is reproduced step by step (numpy; the wrapping plane frame by frame, its
  closest-point requests, the tangent-point iterations and the polylines batched over
  frames, each frame computing what it would alone), so lengths agree with OpenSim to
  round-off, not only to the accuracy of the method.
* :class:`WrapTorus` (``WrapTorus::wrapLine``): the point of the ring (centre circle, radius
  ``outer_radius``) "closest" to the line -- OpenSim finds a root of its residual with MINPACK
  ``lmdif``; here a Newton iteration converged to round-off, vectorised over frames, with the
  implicit-function derivative -- then a cylinder of radius ``inner_radius`` tangent to the
  ring there, quadrant ``"+x"`` (the hole side), wrapped as above. See :func:`torus_wrap` for
  OpenSim's quirks that are reproduced. No reference model in ``../shared`` uses a torus; the
  tests check closed forms (meridian planes), a brute-force shortest path on the torus,
  derivatives, rigid motions and no-wrap cases.

The path-level logic (``GeometryPath::applyWrapObjects``) -- the range of path points, the first
``mandatoryWrap`` segment or else the ``wrapped`` segment with the smallest length change, up to 8
passes over several wrap objects until the length changes by less than 0.5 mm, and the swap of
the first two objects when the second starts ``insideRadius`` -- is :func:`wrapped_path_length`.

Derivatives: the single-wrap cylinder and the sphere are smooth closed-form functions of the two
points where the wrap is active and are available as CasADi expressions, so moment arms can be
exact derivatives of the length OpenSim computes (not of a geodesic, and not OpenSim's
``computeMomentArm``, which treats the tangent points as fixed on the body; see
``reference/opensim-4.6/arm26/README.md``). The ellipsoid and the multi-object iteration are
iterative with discrete steps; differentiate them numerically (e.g. central differences with
``h = 1e-6``, as OpenSim's reference ``moment_arms_fd_m.csv``).

Frames and units: every function here takes points in metres; per-object functions take them in
the wrap object's own frame (the cylinder axis is local z, centred at the origin), and
:func:`wrapped_path_length` takes them in ground, with the pose of each wrap object's body.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from musclesolve.errors import InputError, ModelError

__all__ = [
    "INSIDE_RADIUS",
    "MANDATORY_WRAP",
    "NO_WRAP",
    "WRAPPED",
    "PathWrap",
    "SegmentWrap",
    "WrapCylinder",
    "WrapEllipsoid",
    "WrapObject",
    "WrapSphere",
    "WrapTorus",
    "WrappedPath",
    "body_fixed_xyz",
    "casadi_wrap_segment",
    "cylinder_wrap",
    "cylinder_wrap_casadi",
    "ellipsoid_wrap",
    "from_model_wrap_object",
    "parse_quadrant",
    "sphere_wrap",
    "sphere_wrap_casadi",
    "torus_wrap",
    "wrap_segment",
    "wrapped_path_length",
]

FloatArray = NDArray[np.float64]

# OpenSim's WrapObject::WrapAction codes.
NO_WRAP = 0  # the segment misses the object
INSIDE_RADIUS = 1  # one or both points inside the object
WRAPPED = 2  # wrapped, but another segment may be better
MANDATORY_WRAP = 3  # the straight segment intersects the object: this segment must wrap

_ROUNDOFF_ERROR = 2e-13  # SimmMacros.h ROUNDOFF_ERROR (EQUAL_WITHIN_ERROR)
_LINE_EPSILON = 1e-5  # WrapMath.cpp LINE_EPSILON
_DBL_EPS = float(np.finfo(np.float64).eps)  # SimTK::Eps in NormalizeOrZero


# ---------------------------------------------------------------------------------------------
# Model elements
# ---------------------------------------------------------------------------------------------


def parse_quadrant(quadrant: str, name: str = "") -> tuple[int, int]:
    """Return ``(wrap_axis, wrap_sign)`` for an OpenSim quadrant string.

    As ``WrapObject::extendFinalizeFromProperties``: ``"x"``, ``"+x"``, ``"X"``, ``"+X"`` give
    ``(0, +1)``, ``"-y"`` gives ``(1, -1)``, ``"all"`` (or ``"Unassigned"``/empty) gives
    ``(0, 0)`` (unconstrained; the axis is then unused).
    """
    q = quadrant.strip()
    if q in ("all", "ALL", "All", "Unassigned", ""):
        return 0, 0
    sign = -1 if q.startswith("-") else 1
    letter = q.lstrip("+-")
    axes = {"x": 0, "y": 1, "z": 2}
    if len(letter) != 1 or letter.lower() not in axes or (q[0] not in "+-xyzXYZ"):
        raise ModelError(
            f"wrap object {name!r}: quadrant {quadrant!r} is not one of "
            "'all', 'x', '+x', '-x', 'y', '+y', '-y', 'z', '+z', '-z'"
        )
    return axes[letter.lower()], sign


def body_fixed_xyz(angles: Sequence[float]) -> FloatArray:
    """Rotation matrix of a body-fixed X-Y-Z sequence, ``R = Rx(a0) @ Ry(a1) @ Rz(a2)``.

    As SimTK ``Rotation::setRotationToBodyFixedXYZ`` (used for ``xyz_body_rotation``):
    ``v_body = R @ v_wrap`` [rad].
    """
    a, b, c = (float(x) for x in angles)
    ca, sa, cb, sb, cc, sc = (
        math.cos(a),
        math.sin(a),
        math.cos(b),
        math.sin(b),
        math.cos(c),
        math.sin(c),
    )
    rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    rz = np.array([[cc, -sc, 0.0], [sc, cc, 0.0], [0.0, 0.0, 1.0]])
    return rx @ ry @ rz


@dataclass(frozen=True)
class WrapObject:
    """Common part of a wrap object fixed to a body (``OpenSim::WrapObject``).

    Parameters
    ----------
    name : str
        Name of the wrap object (unique in the model).
    body : str
        Name of the body (frame) the object is fixed to.
    xyz_body_rotation : tuple of float
        Body-fixed X-Y-Z Euler angles of the object's frame in the body [rad].
    translation : tuple of float
        Origin of the object's frame in the body [m].
    quadrant : str
        OpenSim quadrant (``"all"``, ``"+x"``, ``"-y"``, ...).
    active : bool
        Inactive objects are skipped, as in OpenSim.
    """

    name: str
    body: str
    xyz_body_rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quadrant: str = "all"
    active: bool = True

    @property
    def wrap_axis(self) -> int:
        """Axis index of the quadrant constraint (0, 1, 2)."""
        return parse_quadrant(self.quadrant, self.name)[0]

    @property
    def wrap_sign(self) -> int:
        """Sign of the quadrant constraint: +1, -1, or 0 (unconstrained)."""
        return parse_quadrant(self.quadrant, self.name)[1]

    @property
    def rotation(self) -> FloatArray:
        """Rotation of the object's frame in its body: ``v_body = R @ v_object``."""
        return body_fixed_xyz(self.xyz_body_rotation)


@dataclass(frozen=True)
class WrapCylinder(WrapObject):
    """Cylinder along the local z axis, centred at the origin (``OpenSim::WrapCylinder``).

    ``radius`` [m]; ``length`` [m] (tangent points both beyond ``length/2`` mean no wrap).
    """

    radius: float = 1.0
    length: float = 1.0


@dataclass(frozen=True)
class WrapSphere(WrapObject):
    """Sphere centred at the origin of its frame (``OpenSim::WrapSphere``); ``radius`` [m]."""

    radius: float = 1.0


@dataclass(frozen=True)
class WrapEllipsoid(WrapObject):
    """Ellipsoid with semi-axes ``dimensions`` [m] along local x, y, z (``WrapEllipsoid``)."""

    dimensions: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class WrapTorus(WrapObject):
    """Torus about the local z axis (``OpenSim::WrapTorus``): ``outer_radius`` is the radius of
    its centre circle (in the local xy plane), ``inner_radius`` the tube radius [m]; OpenSim
    requires ``0 < inner_radius < outer_radius``. See :func:`torus_wrap`."""

    inner_radius: float = 0.0
    outer_radius: float = 0.0


_METHODS = ("hybrid", "midpoint", "axial")


@dataclass(frozen=True)
class PathWrap:
    """One entry of a path's ``PathWrapSet`` (``OpenSim::PathWrap``).

    Parameters
    ----------
    wrap_object : WrapObject
        The object (already looked up by name).
    method : str
        ``"hybrid"``, ``"midpoint"`` or ``"axial"`` (only the ellipsoid uses it).
    range : tuple of int
        1-based first and last path point to consider; values < 1 mean the first / last point
        (OpenSim's ``-1 -1``).
    """

    wrap_object: WrapObject
    method: str = "hybrid"
    range: tuple[int, int] = (-1, -1)

    def __post_init__(self) -> None:
        if self.method not in _METHODS:
            raise ModelError(
                f"PathWrap over {self.wrap_object.name!r}: method {self.method!r} is not one of "
                f"{', '.join(_METHODS)}"
            )


# ---------------------------------------------------------------------------------------------
# Small backend so the closed-form geometry serves numpy (vectorised) and CasADi (SX)
# ---------------------------------------------------------------------------------------------


class _Ops:
    """Elementwise operations of one backend; vectors are 3-tuples of scalars/arrays."""

    def __init__(
        self,
        where: Callable[[Any, Any, Any], Any],
        sqrt: Callable[[Any], Any],
        acos: Callable[[Any], Any],
        atan2: Callable[[Any, Any], Any],
        fabs: Callable[[Any], Any],
        logical_and: Callable[[Any, Any], Any],
        logical_or: Callable[[Any, Any], Any],
        logical_not: Callable[[Any], Any],
    ) -> None:
        self.where = where
        self.sqrt = sqrt
        self.acos = acos
        self.atan2 = atan2
        self.fabs = fabs
        self.land = logical_and
        self.lor = logical_or
        self.lnot = logical_not

    # vector helpers -----------------------------------------------------------------------
    def dot(self, a: Any, b: Any) -> Any:
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

    def cross(self, a: Any, b: Any) -> Any:
        return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])

    def add(self, a: Any, b: Any) -> Any:
        return (a[0] + b[0], a[1] + b[1], a[2] + b[2])

    def sub(self, a: Any, b: Any) -> Any:
        return (a[0] - b[0], a[1] - b[1], a[2] - b[2])

    def scale(self, s: Any, a: Any) -> Any:
        return (s * a[0], s * a[1], s * a[2])

    def norm(self, a: Any) -> Any:
        return self.sqrt(self.dot(a, a))

    def normalize_or_zero(self, a: Any) -> tuple[Any, Any]:
        """WrapMath::NormalizeOrZero: unit vector, or zero when the norm is below eps."""
        mag = self.norm(a)
        ok = mag >= _DBL_EPS
        safe = self.where(ok, mag, 1.0)
        inv = self.where(ok, 1.0 / safe, 0.0)
        return self.scale(inv, a), mag

    def normalize(self, a: Any) -> Any:
        """Plain normalisation (``UnitVec3`` / ``Mtx::Normalize``), guarded against 0."""
        mag = self.norm(a)
        safe = self.where(mag > 0.0, mag, 1.0)
        return self.scale(1.0 / safe, a)

    def vwhere(self, cond: Any, a: Any, b: Any) -> Any:
        return (
            self.where(cond, a[0], b[0]),
            self.where(cond, a[1], b[1]),
            self.where(cond, a[2], b[2]),
        )

    def dsign(self, x: Any) -> Any:
        """SimmMacros DSIGN: +1 for x >= 0, else -1."""
        return self.where(x >= 0.0, 1.0, -1.0)

    def safe_acos(self, x: Any) -> Any:
        # acos of a cosine that round-off may push just outside [-1, 1]; OpenSim would return NaN
        # there (and only in degenerate cases), clipping keeps the length finite.
        return self.acos(self.where(x > 1.0, 1.0, self.where(x < -1.0, -1.0, x)))


def _np_ops() -> _Ops:
    return _Ops(
        where=np.where,
        sqrt=np.sqrt,
        acos=np.arccos,
        atan2=np.arctan2,
        fabs=np.abs,
        logical_and=np.logical_and,
        logical_or=np.logical_or,
        logical_not=np.logical_not,
    )


def _ca_ops() -> _Ops:
    import casadi as ca

    def where(c: Any, a: Any, b: Any) -> Any:
        return ca.if_else(c, a, b)

    return _Ops(
        where=where,
        sqrt=ca.sqrt,
        acos=ca.acos,
        atan2=ca.atan2,
        fabs=ca.fabs,
        logical_and=ca.logic_and,
        logical_or=ca.logic_or,
        logical_not=ca.logic_not,
    )


# ---------------------------------------------------------------------------------------------
# Forward-mode automatic differentiation (exact derivatives of the iterative methods)
# ---------------------------------------------------------------------------------------------


def _expand_index(idx: Any, ndim: int) -> tuple[Any, ...]:
    """An index of the value array, made explicit so it never touches the gradient axis
    (an Ellipsis is replaced by the slices it stands for in the value's dimensions)."""
    if not isinstance(idx, tuple):
        idx = (idx,)
    if any(i is Ellipsis for i in idx):
        used = sum(
            (np.ndim(i) if isinstance(i, np.ndarray) and i.dtype == bool else 1)
            for i in idx
            if i is not None and i is not Ellipsis
        )
        pos = next(j for j, i in enumerate(idx) if i is Ellipsis)
        idx = idx[:pos] + (slice(None),) * (ndim - used) + idx[pos + 1 :]
    return idx


class _Jet:
    """A value ``v`` (any shape) with its gradient ``d`` (shape ``v.shape + (k,)``).

    Forward-mode automatic differentiation, vectorised with numpy: every arithmetic operation
    and elementary function propagates the k directional derivatives by the chain rule, so an
    algorithm written for numpy arrays gives, run on jets, the exact derivative of what it
    computes (iterations included, unrolled as they run). Comparisons act on the values.
    """

    __slots__ = ("d", "v")
    __array_ufunc__ = None  # ndarray (op) jet -> the jet's reflected operator

    def __init__(self, v: Any, d: Any) -> None:
        self.v = np.asarray(v, dtype=np.float64)
        self.d = np.asarray(d, dtype=np.float64)

    @property
    def shape(self) -> tuple[int, ...]:
        return self.v.shape

    @property
    def ndim(self) -> int:
        return self.v.ndim

    def __len__(self) -> int:
        return len(self.v)

    def copy(self) -> _Jet:
        return _Jet(self.v.copy(), self.d.copy())

    def __getitem__(self, idx: Any) -> _Jet:
        ix = _expand_index(idx, self.v.ndim)
        return _Jet(self.v[ix], self.d[ix])

    def __setitem__(self, idx: Any, val: Any) -> None:
        ix = _expand_index(idx, self.v.ndim)
        if not self.v.flags.writeable:
            self.v = self.v.copy()
        if not self.d.flags.writeable:
            self.d = self.d.copy()
        if isinstance(val, _Jet):
            self.v[ix] = val.v
            self.d[ix] = val.d
        else:
            self.v[ix] = val
            self.d[ix] = 0.0

    def _grad_of(self, shape: tuple[int, ...]) -> FloatArray:
        if shape == self.v.shape:
            return self.d
        return np.broadcast_to(self.d, shape + self.d.shape[-1:])

    # arithmetic ---------------------------------------------------------------------------
    def __add__(self, o: Any) -> _Jet:
        if isinstance(o, _Jet):
            return _Jet(self.v + o.v, self.d + o.d)
        v = self.v + o
        return _Jet(v, self._grad_of(v.shape))

    __radd__ = __add__

    def __sub__(self, o: Any) -> _Jet:
        if isinstance(o, _Jet):
            return _Jet(self.v - o.v, self.d - o.d)
        v = self.v - o
        return _Jet(v, self._grad_of(v.shape))

    def __rsub__(self, o: Any) -> _Jet:
        v = o - self.v
        return _Jet(v, -self._grad_of(v.shape))

    def __neg__(self) -> _Jet:
        return _Jet(-self.v, -self.d)

    def __pos__(self) -> _Jet:
        return self

    def __mul__(self, o: Any) -> _Jet:
        if isinstance(o, _Jet):
            return _Jet(self.v * o.v, self.d * o.v[..., None] + self.v[..., None] * o.d)
        if isinstance(o, float):
            return _Jet(self.v * o, self.d * o)
        c = np.asarray(o, dtype=np.float64)
        return _Jet(self.v * c, self.d * c[..., None])

    __rmul__ = __mul__

    def __truediv__(self, o: Any) -> _Jet:
        if isinstance(o, _Jet):
            return self * o.reciprocal()
        if isinstance(o, float):
            return _Jet(self.v / o, self.d / o)
        c = np.asarray(o, dtype=np.float64)
        return _Jet(self.v / c, self.d / c[..., None])

    def __rtruediv__(self, o: Any) -> _Jet:
        return self.reciprocal() * o

    def reciprocal(self) -> _Jet:
        r = 1.0 / self.v
        return _Jet(r, -self.d * (r * r)[..., None])

    def __pow__(self, p: float) -> _Jet:
        if isinstance(p, _Jet):  # pragma: no cover - not used
            raise TypeError("jet ** jet is not supported")
        if p == 2:
            return self * self
        return _Jet(self.v**p, self.d * (p * self.v ** (p - 1))[..., None])

    def __abs__(self) -> _Jet:
        return _Jet(np.abs(self.v), self.d * np.sign(self.v)[..., None])

    # in-place operators update this jet object (its arrays are replaced, so a jet taken as a
    # view of another one is not written through; the wrapping code copies before updating)
    def __iadd__(self, o: Any) -> _Jet:
        r = self + o
        self.v, self.d = r.v, r.d
        return self

    def __isub__(self, o: Any) -> _Jet:
        r = self - o
        self.v, self.d = r.v, r.d
        return self

    def __matmul__(self, o: Any) -> _Jet:
        return _matmul(self, o)

    def __rmatmul__(self, o: Any) -> _Jet:
        return _matmul(o, self)

    # comparisons act on values ------------------------------------------------------------
    def __lt__(self, o: Any) -> Any:
        return self.v < _val(o)

    def __le__(self, o: Any) -> Any:
        return self.v <= _val(o)

    def __gt__(self, o: Any) -> Any:
        return self.v > _val(o)

    def __ge__(self, o: Any) -> Any:
        return self.v >= _val(o)

    def __eq__(self, o: object) -> Any:
        return self.v == _val(o)

    def __ne__(self, o: object) -> Any:
        return self.v != _val(o)

    __hash__ = None  # type: ignore[assignment]

    def __float__(self) -> float:  # only for control flow; never used on a result
        return float(self.v)

    def sum(self, axis: int | None = None, keepdims: bool = False) -> _Jet:
        if axis is None:
            return _Jet(self.v.sum(), self.d.reshape(-1, self.d.shape[-1]).sum(axis=0))
        ax = axis % self.v.ndim
        return _Jet(self.v.sum(axis=ax, keepdims=keepdims), self.d.sum(axis=ax, keepdims=keepdims))

    @property
    def T(self) -> _Jet:
        n = self.v.ndim
        return _Jet(self.v.T, np.transpose(self.d, (*tuple(range(n - 1, -1, -1)), n)))


def _val(x: Any) -> Any:
    """The value of a jet (or x itself)."""
    return x.v if isinstance(x, _Jet) else x


def _matmul(a: Any, b: Any) -> Any:
    av, bv = _val(a), _val(b)
    v = av @ bv
    d: Any = 0.0
    if isinstance(a, _Jet):
        d = np.moveaxis(np.moveaxis(a.d, -1, 0) @ bv, 0, -1)
    if isinstance(b, _Jet):
        if b.v.ndim == 1:
            d = d + av @ b.d
        else:
            d = d + np.moveaxis(av @ np.moveaxis(b.d, -1, 0), 0, -1)
    return _Jet(v, d)


def _sqrt(x: Any) -> Any:
    if not isinstance(x, _Jet):
        return np.sqrt(x)
    v = np.sqrt(x.v)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where(v > 0.0, 0.5 / np.where(v > 0.0, v, 1.0), 0.0)
    return _Jet(v, x.d * g[..., None])


def _acos(x: Any) -> Any:
    if not isinstance(x, _Jet):
        return np.arccos(x)
    s = 1.0 - x.v * x.v
    g = np.where(s > 0.0, -1.0 / np.sqrt(np.where(s > 0.0, s, 1.0)), 0.0)
    return _Jet(np.arccos(x.v), x.d * g[..., None])


def _asin(x: Any) -> Any:
    if not isinstance(x, _Jet):
        return np.arcsin(x)
    s = 1.0 - x.v * x.v
    g = np.where(s > 0.0, 1.0 / np.sqrt(np.where(s > 0.0, s, 1.0)), 0.0)
    return _Jet(np.arcsin(x.v), x.d * g[..., None])


def _atan2(y: Any, x: Any) -> Any:
    if not isinstance(y, _Jet) and not isinstance(x, _Jet):
        return np.arctan2(y, x)
    yv, xv = _val(y), _val(x)
    v = np.arctan2(yv, xv)
    r2 = xv * xv + yv * yv
    r2 = np.where(r2 > 0.0, r2, 1.0)
    d: Any = 0.0
    if isinstance(y, _Jet):
        d = y.d * (xv / r2)[..., None]
    if isinstance(x, _Jet):
        d = d - x.d * (yv / r2)[..., None]
    return _Jet(v, np.broadcast_to(d, np.shape(v) + np.shape(d)[-1:]))


def _cos(x: Any) -> Any:
    if not isinstance(x, _Jet):
        return np.cos(x)
    return _Jet(np.cos(x.v), -x.d * np.sin(x.v)[..., None])


def _sin(x: Any) -> Any:
    if not isinstance(x, _Jet):
        return np.sin(x)
    return _Jet(np.sin(x.v), x.d * np.cos(x.v)[..., None])


def _fabs(x: Any) -> Any:
    return abs(x) if isinstance(x, _Jet) else np.abs(x)


def _width(*xs: Any) -> int:
    return next(x.d.shape[-1] for x in xs if isinstance(x, _Jet))


def _where(c: Any, a: Any, b: Any) -> Any:
    """np.where for values and jets (constants have zero gradient)."""
    if not isinstance(a, _Jet) and not isinstance(b, _Jet):
        return np.where(c, a, b)
    k = _width(a, b)
    v = np.where(c, _val(a), _val(b))
    da = a.d if isinstance(a, _Jet) else np.zeros((*np.shape(a), k))
    db = b.d if isinstance(b, _Jet) else np.zeros((*np.shape(b), k))
    return _Jet(v, np.where(np.asarray(c)[..., None], da, db))


def _stack(xs: Sequence[Any], axis: int = 0) -> Any:
    """np.stack (after broadcasting) for values and jets."""
    if not any(isinstance(x, _Jet) for x in xs):
        return np.stack(np.broadcast_arrays(*xs), axis=axis)
    k = _width(*xs)
    shape = np.broadcast_shapes(*(np.shape(_val(x)) for x in xs))
    ax = axis % (len(shape) + 1)
    vs = [_val(x) if np.shape(_val(x)) == shape else np.broadcast_to(_val(x), shape) for x in xs]
    ds = [
        (x.d if x.v.shape == shape else np.broadcast_to(x.d, (*shape, k)))
        if isinstance(x, _Jet)
        else np.zeros((*shape, k))
        for x in xs
    ]
    return _Jet(np.stack(vs, axis=ax), np.stack(ds, axis=ax))


def _concat(xs: Sequence[Any], axis: int = 0) -> Any:
    if not any(isinstance(x, _Jet) for x in xs):
        return np.concatenate(xs, axis=axis)
    k = _width(*xs)
    ax = axis % np.ndim(_val(xs[0]))
    ds = [x.d if isinstance(x, _Jet) else np.zeros((*np.shape(x), k)) for x in xs]
    return _Jet(np.concatenate([_val(x) for x in xs], axis=ax), np.concatenate(ds, axis=ax))


def _sum(x: Any, axis: int | None = None, keepdims: bool = False) -> Any:
    if isinstance(x, _Jet):
        return x.sum(axis=axis, keepdims=keepdims)
    return np.sum(x, axis=axis, keepdims=keepdims)


def _norm(x: Any, axis: int = -1, keepdims: bool = False) -> Any:
    """Euclidean norm along ``axis`` (np.linalg.norm for values)."""
    if not isinstance(x, _Jet):
        return np.linalg.norm(x, axis=axis, keepdims=keepdims)
    return _sqrt(_sum(x * x, axis=axis, keepdims=keepdims))


def _cross(a: Any, b: Any) -> Any:
    """Cross product along the last axis."""
    if not isinstance(a, _Jet) and not isinstance(b, _Jet):
        return np.cross(a, b)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return _stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _inv(a: Any) -> Any:
    if not isinstance(a, _Jet):
        return np.linalg.inv(a)
    ai = np.linalg.inv(a.v)
    d = -np.moveaxis(ai @ np.moveaxis(a.d, -1, 0) @ ai, 0, -1)
    return _Jet(ai, d)


def _copy(x: Any) -> Any:
    return x.copy()


def _full_like(x: Any, fill: float) -> Any:
    if isinstance(x, _Jet):
        return _Jet(np.full_like(x.v, fill), np.full_like(x.d, fill))
    return np.full_like(x, fill)


def _zeros_like_jet(shape: tuple[int, ...], like: Any) -> Any:
    """Zeros of ``shape``: a jet when ``like`` is one (so items can be set to jets)."""
    if isinstance(like, _Jet):
        return _Jet(np.zeros(shape), np.zeros((*shape, like.d.shape[-1])))
    return np.zeros(shape)


def _jet_ops() -> _Ops:
    return _Ops(
        where=_where,
        sqrt=_sqrt,
        acos=_acos,
        atan2=_atan2,
        fabs=_fabs,
        logical_and=np.logical_and,
        logical_or=np.logical_or,
        logical_not=np.logical_not,
    )


def _ops_for(*xs: Any) -> _Ops:
    return _jet_ops() if any(isinstance(x, _Jet) for x in xs) else _np_ops()


# ---------------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SegmentWrap:
    """Wrap of one straight segment P->S over one object, all frames (object frame).

    Attributes
    ----------
    status : ndarray of int, (n_frames,)
        ``NO_WRAP``, ``INSIDE_RADIUS``, ``WRAPPED`` or ``MANDATORY_WRAP``.
    r1, r2 : ndarray, (n_frames, 3)
        Tangent points [m] (first and last contact, on the P and S side); where not wrapped,
        ``r1 = P`` and ``r2 = S``.
    surface_length : ndarray, (n_frames,)
        Length on the surface between r1 and r2 [m] (0 where not wrapped).
    length : ndarray, (n_frames,)
        ``|P - r1| + surface_length + |r2 - S|`` where wrapped, else ``|P - S|`` [m].
    length_gradient : ndarray, (n_frames, k), or None
        When the points were given with derivatives (internal forward-mode jets): the exact
        derivative of ``length`` along those k directions.
    jets : tuple or None
        Internal: (r1, r2, surface_length) with their derivatives, for the path-level code.
    reported_status : ndarray of int, (n_frames,), or None
        Internal: the code OpenSim's ``wrapLine`` returns where it differs from ``status``
        (WrapTorus: ``WRAPPED`` whenever the ring point is found, even if the cylinder does not
        wrap); only the order swap of :func:`wrapped_path_length` reads it.
    """

    status: NDArray[np.int64]
    r1: FloatArray
    r2: FloatArray
    surface_length: FloatArray
    length: FloatArray
    length_gradient: FloatArray | None = None
    jets: Any = None
    reported_status: NDArray[np.int64] | None = None

    @property
    def active(self) -> NDArray[np.bool_]:
        """Frames where the segment wraps (``WRAPPED`` or ``MANDATORY_WRAP``)."""
        return self.status >= WRAPPED


def _as_points(x: Any, what: str) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"{what}: expected an array of shape (n_frames, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = int(np.argwhere(~np.isfinite(a))[0][0])
        raise InputError(f"{what}: non-finite coordinates at frame {bad}")
    return a


def _points_or_jet(x: Any, what: str) -> Any:
    """(n_frames, 3) points: a validated array, or a jet (validated on its value)."""
    if isinstance(x, _Jet):
        if x.v.ndim == 1:
            x = x[None, :]
        _as_points(x.v, what)
        return x
    return _as_points(x, what)


def _finish(status: Any, r1: Any, r2: Any, surf: Any, p: Any, s: Any) -> SegmentWrap:
    status = np.asarray(status, dtype=np.int64)
    act = status >= WRAPPED
    r1a = _where(act[:, None], _stack(r1, axis=-1) if isinstance(r1, tuple) else r1, p)
    r2a = _where(act[:, None], _stack(r2, axis=-1) if isinstance(r2, tuple) else r2, s)
    surf = _where(act, surf if isinstance(surf, _Jet) else np.asarray(surf, np.float64), 0.0)
    straight = _norm(p - s, axis=1)
    wrapped = _norm(p - r1a, axis=1) + surf + _norm(r2a - s, axis=1)
    length = _where(act, wrapped, straight)
    if not np.all(np.isfinite(_val(length))):
        bad = int(np.argwhere(~np.isfinite(_val(length)))[0][0])
        raise ModelError(f"wrapping produced a non-finite length at frame {bad}")
    if isinstance(length, _Jet):
        return SegmentWrap(status, r1a.v, r2a.v, _val(surf), length.v, length.d, (r1a, r2a, surf))
    return SegmentWrap(status, r1a, r2a, surf, length)


# ---------------------------------------------------------------------------------------------
# Cylinder
# ---------------------------------------------------------------------------------------------


def _intersect_lines(o: _Ops, p1: Any, p2: Any, p3: Any, p4: Any) -> tuple[Any, Any, Any, Any]:
    """WrapMath::IntersectLines: closest points of lines p1p2 and p3p4 (params s, t)."""
    vec1, mag1 = o.normalize_or_zero(o.sub(p2, p1))
    vec2, _ = o.normalize_or_zero(o.sub(p4, p3))
    cp = o.cross(vec1, vec2)
    denom = o.dot(cp, cp)
    parallel = o.fabs(denom) <= _ROUNDOFF_ERROR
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


def _cylinder_core(o: _Ops, p: Any, s: Any, radius: float, length: float, axis: int, sign: int):
    """WrapCylinder::wrapLine up to the tangent points (single-wrap), any backend.

    Returns ``(status, r1, r2, long_wrap, surface_length)``; surface_length is the singleWrap
    helix length ``sqrt((r*theta)**2 + dz**2)``.
    """
    r = float(radius)
    r2_ = r * r
    zero = 0.0 * p[0]
    constrained = sign != 0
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
        ok = o.fabs(dotprod) >= _LINE_EPSILON
        dps = o.where(ok, dotprod, 1.0)
        tl = (-dpl - o.dot(pn, a0)) / dps
        ok = o.land(ok, o.land(tl >= -_LINE_EPSILON, tl <= 1.0 + _LINE_EPSILON))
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


def _spiral_length(o: _Ops, r1: Any, r2: Any, r: float, long_wrap: Any) -> Any:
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
    pa, sa = _points_or_jet(p, "cylinder_wrap p"), _points_or_jet(s, "cylinder_wrap s")
    o = _ops_for(pa, sa)
    pt = (pa[:, 0], pa[:, 1], pa[:, 2])
    st = (sa[:, 0], sa[:, 1], sa[:, 2])
    with np.errstate(all="ignore"):
        status, r1, r2, long_wrap, surf = _cylinder_core(
            o, pt, st, cyl.radius, cyl.length, cyl.wrap_axis, cyl.wrap_sign
        )
    r1a = _stack(r1, axis=-1)
    r2a = _stack(r2, axis=-1)
    if not isinstance(surf, _Jet):
        surf = np.asarray(surf, dtype=np.float64)
        r1a = r1a.astype(np.float64)
        r2a = r2a.astype(np.float64)
    status = np.asarray(status, dtype=np.int64)
    if not single_wrap:
        long_wrap = np.broadcast_to(np.asarray(long_wrap, dtype=bool), status.shape)
        if not isinstance(surf, _Jet):
            surf = np.array(np.broadcast_to(surf, status.shape))
        ks = np.flatnonzero(status >= WRAPPED)
        if ks.size:
            # every wrapped frame iterates as _spiral_adjust would alone, all at once
            r1a[ks], r2a[ks], surf[ks] = _spiral_adjust_batch(
                pa[ks], sa[ks], r1a[ks], r2a[ks], cyl.radius, long_wrap[ks]
            )
    return _finish(status, r1a, r2a, surf, pa, sa)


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
    o = _ca_ops()
    pt = (p[0], p[1], p[2])
    st = (s[0], s[1], s[2])
    status, r1, r2, _, surf = _cylinder_core(
        o, pt, st, cyl.radius, cyl.length, cyl.wrap_axis, cyl.wrap_sign
    )
    return _assemble_casadi(o, pt, st, status, r1, r2, surf)


def _assemble_casadi(o: _Ops, pt: Any, st: Any, status: Any, r1: Any, r2: Any, surf: Any):
    active = status >= WRAPPED
    wrapped = o.norm(o.sub(pt, r1)) + surf + o.norm(o.sub(r2, st))
    straight = o.norm(o.sub(pt, st))
    return o.where(active, wrapped, straight), o.where(active, 1.0, 0.0)


def _rotate_about(v: Any, axis: FloatArray, angle: Any) -> Any:
    """Rodrigues rotation of v about a unit axis by angle [rad]."""
    c, sn = _cos(angle), _sin(angle)
    return v * c + _cross(axis, v) * sn + axis * _sum(axis * v) * (1.0 - c)


def _closest_on_line(pt: Any, line_pt: Any, line: Any) -> Any:
    """WrapMath::GetClosestPointOnLineToPoint (``line`` need not be unit)."""
    v2 = line / _norm(line)
    return line_pt + _sum((pt - line_pt) * v2) * v2


def _intersect_lines_np(p1: Any, p2: Any, p3: Any, p4: Any) -> Any:
    vec1 = p2 - p1
    vec1 = vec1 / _norm(vec1)
    vec2 = p4 - p3
    n2 = _norm(vec2)
    if n2 == 0.0:
        return None
    vec2 = vec2 / n2
    cp = _cross(vec1, vec2)
    denom = _sum(cp * cp)
    if abs(float(_val(denom))) <= _ROUNDOFF_ERROR:
        return None
    t = _sum((p3 - p1) * _cross(vec1, cp)) / denom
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
        theta = _atan2(r1[0] * r2[1] - r1[1] * r2[0], r1[0] * r2[0] + r1[1] * r2[1])
        if long_wrap:
            theta = 2.0 * math.pi - theta
        length = _sqrt((radius * theta) ** 2 + axial_dist**2)
        n_seg = max(int(float(_val(length)) / 0.002), 1)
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
    n = _norm(v)
    return v / n if float(_val(n)) >= _DBL_EPS else v * 0.0


def _adjust_tangent_point(pt1: Any, dn: FloatArray, r1: Any, w1: Any, threshold: float) -> bool:
    """WrapCylinder::_adjust_tangent_point: slide r1 axially (in place) if not tangent."""
    pr = _normalize_or_zero3(_val(r1) - _val(pt1))
    rw = _normalize_or_zero3(_val(w1) - _val(r1))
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
    ok = n >= _DBL_EPS
    return np.where(ok[:, None], v / np.where(ok, n, 1.0)[:, None], v * 0.0)


def _adjust_tangent_points(pt1: Any, r1: Any, w1: Any, threshold: float) -> tuple[Any, Any]:
    """:func:`_adjust_tangent_point` for rows of lanes (axis ``dn = z``).

    Returns ``(adjusted, r1)``: which lanes slid their tangent point and the new points.
    """
    pr = _normalize_or_zero_rows(_val(r1) - _val(pt1))
    rw = _normalize_or_zero_rows(_val(w1) - _val(r1))
    alpha = np.arccos(np.clip(pr[:, 2], -1.0, 1.0))
    omega = np.arccos(np.clip(rw[:, 2], -1.0, 1.0))
    adj = ~(np.abs(alpha - omega) <= threshold)
    dn = np.array([0.0, 0.0, 1.0])
    # GetClosestPointOnLineToPoint(pt, r1, dn) (|dn| = 1)
    p1a = r1 + _sum((pt1 - r1) * dn, axis=-1)[:, None] * dn
    w1a = r1 + _sum((w1 - r1) * dn, axis=-1)[:, None] * dn
    # IntersectLines(pt1, w1, p1a, w1a): the point on the second line
    vec1 = w1 - pt1
    vec1 = vec1 / _norm(vec1, axis=-1)[:, None]
    vec2 = w1a - p1a
    n2 = _norm(vec2, axis=-1)
    adj &= ~(_val(n2) == 0.0)
    vec2 = vec2 / n2[:, None]
    cp = _cross(vec1, vec2)
    denom = _sum(cp * cp, axis=-1)
    adj &= ~(np.abs(_val(denom)) <= _ROUNDOFF_ERROR)
    t = _sum((p1a - pt1) * _cross(vec1, cp), axis=-1) / denom
    inter = p1a + t[:, None] * vec2
    return adj, _where(adj[:, None], r1 + 1.5 * (inter - r1), r1)


def _spiral_adjust_batch(
    p: Any, s: Any, r1: Any, r2: Any, radius: float, long_wrap: NDArray[np.bool_]
) -> tuple[Any, Any, Any]:
    """:func:`_spiral_adjust` for rows of lanes ((n, 3) points, values or jets), each lane
    iterating exactly as it would alone (its own iteration count and stopping test)."""
    n = len(long_wrap)
    dn = np.array([0.0, 0.0, 1.0])
    sense = np.where(long_wrap, -1.0, 1.0)
    threshold = 0.1 * math.pi / 180.0  # TANGENCY_THRESHOLD
    r1, r2 = _copy(r1), _copy(r2)
    length = _zeros_like_jet((n,), r1)
    running = np.ones(n, dtype=bool)

    def rotate(v: Any, angle: Any) -> Any:  # _rotate_about(v, dn, angle), rows
        c, sn = _cos(angle), _sin(angle)
        return (
            v * c[:, None]
            + _cross(dn, v) * sn[:, None]
            + dn * _sum(dn * v, axis=-1)[:, None] * (1.0 - c)[:, None]
        )

    with np.errstate(all="ignore"):
        for iterations in range(101):  # MAX_ITERATIONS = 100 adjustments
            idx = np.flatnonzero(running)
            if idx.size == 0:
                break
            r1i, r2i = r1[idx], r2[idx]
            axial_dist = r2i[:, 2] - r1i[:, 2]
            theta = _atan2(
                r1i[:, 0] * r2i[:, 1] - r1i[:, 1] * r2i[:, 0],
                r1i[:, 0] * r2i[:, 0] + r1i[:, 1] * r2i[:, 1],
            )
            theta = _where(long_wrap[idx], 2.0 * math.pi - theta, theta)
            li = _sqrt((radius * theta) ** 2 + axial_dist**2)
            length[idx] = li
            n_seg = np.maximum((_val(li) / 0.002).astype(np.int64), 1)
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


# ---------------------------------------------------------------------------------------------
# Sphere
# ---------------------------------------------------------------------------------------------


def _sphere_core(o: _Ops, p: Any, s: Any, radius: float, axis: int, sign: int):
    """WrapSphere::wrapLine, any backend. Returns (status, r1, r2, surface_length)."""
    r = float(radius)
    zero = 0.0 * p[0]
    origin = (zero, zero, zero)
    p1m = p
    p2m = s
    ri = o.sub(p, s)
    mp = o.sub(origin, s)
    inside = o.lor(o.norm(p1m) < r, o.norm(p2m) < r)
    a = o.dot(ri, ri)
    b = -2.0 * o.dot(mp, ri)
    c = o.dot(mp, mp) - r * r
    disc = b * b - 4.0 * a * c
    sd = o.sqrt(o.where(disc > 0.0, disc, 0.0))
    asafe = o.where(a > 0.0, a, 1.0)
    l1 = (-b + sd) / (2.0 * asafe)
    l2 = (-b - sd) / (2.0 * asafe)
    hit = o.land(disc >= 0.0, o.land(o.land(l1 > 0.0, l1 < 1.0), o.land(l2 > 0.0, l2 < 1.0)))
    hit = o.land(hit, o.lnot(l1 < l2))
    p1p2 = o.normalize(ri)
    np2 = o.normalize(p2m)
    hp2 = o.cross(p1p2, np2)
    degenerate = o.norm(hp2) < 0.00001
    n = o.normalize(hp2)

    def candidates(pt: Any) -> tuple[Any, Any]:
        y = o.normalize(o.sub(origin, pt))
        z = o.cross(n, y)
        dist = o.norm(pt)
        sin_a = r / o.where(dist > 0.0, dist, 1.0)
        cos_a = o.sqrt(o.where(1.0 - sin_a * sin_a > 0.0, 1.0 - sin_a * sin_a, 0.0))
        # aa[:,1] = ra @ Rx(angle)[:,1] = y*cos(angle) - z*sin(angle)   (Make3x3DirCosMatrix)
        ya = o.sub(o.scale(cos_a, y), o.scale(sin_a, z))
        yb = o.add(o.scale(cos_a, y), o.scale(sin_a, z))
        lt = dist * cos_a
        return o.add(pt, o.scale(lt, ya)), o.add(pt, o.scale(lt, yb))

    r1a, r1b = candidates(p)
    r2a, r2b = candidates(s)
    n1a, n1b = o.normalize(r1a), o.normalize(r1b)
    n2a, n2b = o.normalize(r2a), o.normalize(r2b)
    j1, j2, j3, j4 = o.dot(n1a, n2a), o.dot(n1a, n2b), o.dot(n1b, n2a), o.dot(n1b, n2b)
    c1 = o.land(j1 > j2, o.land(j1 > j3, j1 > j4))
    c2 = o.land(j2 > j3, j2 > j4)
    c3 = j3 > j4
    r1 = o.vwhere(c1, r1a, o.vwhere(c2, r1a, o.vwhere(c3, r1b, r1b)))
    r2 = o.vwhere(c1, r2a, o.vwhere(c2, r2b, o.vwhere(c3, r2a, r2b)))
    r11 = o.vwhere(c1, r1b, o.vwhere(c2, r1b, o.vwhere(c3, r1a, r1a)))
    r22 = o.vwhere(c1, r2b, o.vwhere(c2, r2a, o.vwhere(c3, r2b, r2a)))
    status = o.where(inside, INSIDE_RADIUS, o.where(hit, WRAPPED, NO_WRAP))
    far_side = zero > 1.0
    if sign != 0:
        sp, ss = o.dsign(p[axis]), o.dsign(s[axis])
        either = o.lor(sp == sign, ss == sign)
        # closest point of the line to the centre (GetClosestPointOnLineToPoint(origin, p, p1p2))
        tt = o.dot(o.sub(origin, p), p1p2)
        mm = o.add(p, o.scale(tt, p1p2))
        seg_len = o.norm(ri)
        tt = -tt / o.where(seg_len > 0.0, seg_len, 1.0)
        mand = o.land(o.dot(mm, mm) < r * r, o.land(tt > 0.0, tt < 1.0))
        pot = o.land(sp != ss, o.dsign(mm[axis]) != sign)
        st_c = o.where(mand, MANDATORY_WRAP, o.where(pot, WRAPPED, NO_WRAP))
        status = o.where(o.land(status >= WRAPPED, either), st_c, status)
        not_both = o.lor(sp != sign, ss != sign)
        wrapaxis = tuple((zero + float(sign)) if i == axis else zero for i in range(3))
        sum_m = o.normalize(o.add(o.sub(origin, p), o.sub(origin, s)))
        pick1a = o.dot(n1a, sum_m) > o.dot(n1b, sum_m)
        cr1 = o.vwhere(pick1a, r1a, r1b)
        cr11 = o.vwhere(pick1a, r1b, r1a)
        pick2a = o.dot(n2a, sum_m) > o.dot(n2b, sum_m)
        cr2 = o.vwhere(pick2a, r2a, r2b)
        cr22 = o.vwhere(pick2a, r2b, r2a)
        sm = o.normalize(o.add(o.sub(cr1, p), o.sub(cr2, s)))
        flip = o.dot(sm, wrapaxis) < 0.0
        fr1 = o.vwhere(flip, cr11, cr1)
        fr2 = o.vwhere(flip, cr22, cr2)
        sum_musc = o.add(o.sub(fr1, p), o.sub(fr2, s))
        sum_r = o.add(fr1, fr2)
        far_c = o.dot(sum_r, sum_musc) < 0.0
        r1 = o.vwhere(not_both, fr1, r1)
        r2 = o.vwhere(not_both, fr2, r2)
        far_side = o.land(not_both, far_c)
        del r11, r22
    # a line through the centre: OpenSim keeps the previous wrap's points (history dependent);
    # not reproduced -- reported as no wrap here.
    status = o.where(o.land(status >= WRAPPED, degenerate), NO_WRAP, status)
    cang = o.dot(o.normalize(r1), o.normalize(r2))
    angle = o.safe_acos(cang)
    # OpenSim: angle = -(2 pi - angle) for a far-side wrap; the length r*angle is then negative
    # (a known OpenSim quirk); the magnitude is the far-side arc, used here.
    angle = o.where(far_side, 2.0 * math.pi - angle, angle)
    return status, r1, r2, r * angle


def sphere_wrap(sph: WrapSphere, p: Any, s: Any) -> SegmentWrap:
    """Wrap segment P->S over a sphere (``WrapSphere::wrapLine``), all frames at once.

    ``p``, ``s`` (n_frames, 3) in the sphere's frame [m]. The surface part is the great-circle
    arc ``r * angle(r1, r2)`` between the exact tangent points in the plane (P, S, centre).
    """
    pa, sa = _points_or_jet(p, "sphere_wrap p"), _points_or_jet(s, "sphere_wrap s")
    o = _ops_for(pa, sa)
    with np.errstate(all="ignore"):
        status, r1, r2, surf = _sphere_core(
            o,
            (pa[:, 0], pa[:, 1], pa[:, 2]),
            (sa[:, 0], sa[:, 1], sa[:, 2]),
            sph.radius,
            sph.wrap_axis,
            sph.wrap_sign,
        )
    return _finish(status, _stack(r1, axis=-1), _stack(r2, axis=-1), surf, pa, sa)


def sphere_wrap_casadi(sph: WrapSphere, p: Any, s: Any) -> tuple[Any, Any]:
    """Sphere segment length as a CasADi expression: ``(length [m], active 0/1)``."""
    o = _ca_ops()
    pt = (p[0], p[1], p[2])
    st = (s[0], s[1], s[2])
    status, r1, r2, surf = _sphere_core(o, pt, st, sph.radius, sph.wrap_axis, sph.wrap_sign)
    return _assemble_casadi(o, pt, st, status, r1, r2, surf)


# ---------------------------------------------------------------------------------------------
# Ellipsoid (per frame; a faithful port of WrapEllipsoid.cpp's numerical method)
# ---------------------------------------------------------------------------------------------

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
    near_x = abs(u) <= _ROUNDOFF_ERROR
    near_y = abs(v) <= _ROUNDOFF_ERROR
    if near_x and near_y:
        if a < b:
            return (-a if u < 0.0 else a), v
        return u, (-b if v < 0.0 else b)
    if near_x:
        if a >= b or abs(v) >= b - a2 / b:
            return u, (b if v >= 0 else -b)
        y = b2 * v / (b2 - a2)
        ydb = y / b
        return a * _sqrt(abs(1 - ydb * ydb)), y
    if near_y:
        if b >= a or abs(u) >= a - b2 / a:
            return (a if u >= 0 else -a), v
        x = a2 * u / (a2 - b2)
        xda = x / a
        return x, b * _sqrt(abs(1 - xda * xda))
    if (u / a) ** 2 + (v / b) ** 2 < 1.0:
        t: Any = 0.0
    else:
        t = max(a, b) * _sqrt(u * u + v * v)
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
        if _val(fp) == 0.0:
            break
        t = t - f / fp
    return a2 * u / pp, b2 * v / qq


def _closest_point_general(a: FloatArray, uvw: Any) -> tuple[Any, NDArray[np.bool_]]:
    """General case of ``WrapEllipsoid::findClosestPoint``, vectorised over rows of uvw.

    Returns ``(points, converged)``; rows that do not converge in 64 Newton steps keep NaN (in
    OpenSim they keep stale values; never seen in practice).
    """
    if isinstance(uvw, _Jet):
        return _closest_point_general_jet(a, uvw)
    out, done, _ = _closest_point_general_t(a, uvw)
    return out, done


def _closest_point_general_jet(a: FloatArray, uvw: _Jet) -> tuple[_Jet, NDArray[np.bool_]]:
    """Jet version: the Newton iteration on values, then the implicit function theorem at the
    converged multiplier t (f(t; u) = 0  =>  dt = -f_u du / f_t), so x = a² u / (t + a²) gets
    the derivative of the converged closest point (exact to the iteration's convergence)."""
    out_v, done, t_v = _closest_point_general_t(a, uvw.v)
    a2 = a * a
    u, v, w = uvw[:, 0], uvw[:, 1], uvw[:, 2]
    P, Q, R = t_v + a2[0], t_v + a2[1], t_v + a2[2]
    P2, Q2, R2 = P * P, Q * Q, R * R
    a2u2, b2v2, c2w2 = a2[0] * u * u, a2[1] * v * v, a2[2] * w * w
    f = P2 * Q2 * R2 - a2u2 * Q2 * R2 - b2v2 * P2 * R2 - c2w2 * P2 * Q2  # jet through u only
    PQ, PR, QR, PQR = P * Q, P * R, Q * R, P * Q * R
    fp = 2.0 * (
        PQR * (QR + PR + PQ)
        - _val(a2u2) * QR * (Q + R)
        - _val(b2v2) * PR * (P + R)
        - _val(c2w2) * PQ * (P + Q)
    )
    with np.errstate(all="ignore"):
        t = _Jet(t_v, -f.d / fp[:, None])
        x = _stack([a2[0] * u / (t + a2[0]), a2[1] * v / (t + a2[1]), a2[2] * w / (t + a2[2])], -1)
    out = _Jet(out_v, np.where(done[:, None, None], x.d, np.nan))
    return out, done


def _closest_point_general_t(
    a: FloatArray, uvw: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray]:
    """The Newton iteration of findClosestPoint on values; also returns the final t."""
    a2 = a * a
    u, v, w = uvw[:, 0], uvw[:, 1], uvw[:, 2]
    a2u2, b2v2, c2w2 = a2[0] * u * u, a2[1] * v * v, a2[2] * w * w
    inside = (u / a[0]) ** 2 + (v / a[1]) ** 2 + (w / a[2]) ** 2 < 1.0
    t = _where(inside, 0.0, a.max() * _sqrt(u * u + v * v + w * w))
    out = _full_like(uvw, np.nan)
    done = np.zeros(len(u), dtype=bool)
    for _ in range(64):
        P, Q, R = t + a2[0], t + a2[1], t + a2[2]
        P2, Q2, R2 = P * P, Q * Q, R * R
        f = P2 * Q2 * R2 - a2u2 * Q2 * R2 - b2v2 * P2 * R2 - c2w2 * P2 * Q2
        conv = (_fabs(f) < 1e-09) & ~done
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
            t = _where(done, t, t - f / fp)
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
            if abs(uvw[i]) <= _ROUNDOFF_ERROR:
                rs = float(sum(dims[j] for j in range(3) if j != i))
                if best > rs:
                    special_axis, best = i, rs
    if special_axis == 0:
        y, z = _closest_point_to_ellipse(a[1], a[2], uvw[1], uvw[2])
        return _stack([uvw[0], y, z])
    if special_axis == 1:
        z, x = _closest_point_to_ellipse(a[2], a[0], uvw[2], uvw[0])
        return _stack([x, uvw[1], z])
    if special_axis == 2:
        x, y = _closest_point_to_ellipse(a[0], a[1], uvw[0], uvw[1])
        return _stack([x, y, uvw[2]])
    pts, _ = yield uvw[None, :]
    return pts[0]


def _find_closest_point(a: FloatArray, dims: FloatArray, uvw: Any, special_axis: int = -1) -> Any:
    """``WrapEllipsoid::findClosestPoint`` for one point (normalised units)."""
    return _drive(a, _find_closest_point_g(a, dims, uvw, special_axis))


def _find_closest_points_fan_g(a: FloatArray, dims: FloatArray, pts: Any) -> _ClosestGen:
    """findClosestPoint (specialCaseAxis = -1) for many points; general case vectorised."""
    near = _fabs(pts) <= _ROUNDOFF_ERROR
    out, _ = yield pts
    for k in np.flatnonzero(near.any(axis=1)):
        out[k] = yield from _find_closest_point_g(a, dims, pts[k])
    return out


def _find_closest_points_fan(a: FloatArray, dims: FloatArray, pts: Any) -> Any:
    """findClosestPoint (specialCaseAxis = -1) for many points; general case vectorised."""
    return _drive(a, _find_closest_points_fan_g(a, dims, pts))


def _normalize3(v: Any) -> Any:
    n = _norm(v)
    return v / n if _val(n) > 0.0 else v * 0.0


def _tangent_residuals(r1: Any, d1: Any, p1: Any, m: Any, a: Any, vs: Any, vs4: Any) -> Any:
    nr1 = 2.0 * (r1 - m) / (a * a)
    return _stack(
        [
            vs @ r1 + vs4,
            _sum(((r1 - m) / a) ** 2) - 1.0,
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
        return _copy(p1)
    if not _UNROLL_TANGENT_ITERATION and any(isinstance(x, _Jet) for x in (r1, p1, vs, vs4)):
        return _tangent_point_jet(p1e, r1, p1, m, a, vs, vs4)
    r1 = _copy(r1)
    alpha = 0.01
    nr1 = 2.0 * (r1 - m) / (a * a)
    d1 = -(nr1 @ r1)
    ee = _tangent_residuals(r1, d1, p1, m, a, vs, vs4)
    ssqo = ssq = float(_val(ee @ ee))
    nit = 0
    a2 = a * a
    p1m = _normalize3(p1 - m)
    diag_ix = (np.arange(4), np.arange(4))
    while ssq > _ELLIPSOID_TINY and nit < 50:
        nit += 1
        dedth = _zeros_like_jet((4, 4), r1)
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
            vt = dd * (_inv(dedth2) @ v) / 16.0
            r1 += vt[:3]
            d1 += vt[3]
            ee = _tangent_residuals(r1, d1, p1, m, a, vs, vs4)
            ssqo = ssq
            ssq = float(_val(ee @ ee))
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
            ssq = float(_val(ee @ ee))
            nit2 += 1
        r1 -= vt[:3] * fakt
        d1 -= vt[3] * fakt
        ee = _tangent_residuals(r1, d1, p1, m, a, vs, vs4)
        ssq = ssqo = float(_val(ee @ ee))
    return r1


def _promote(x: Any, k: int | None) -> Any:
    """x as a jet of width k (zero derivative) when k is given, else x itself."""
    if k is None or isinstance(x, _Jet):
        return x
    xv = np.asarray(x, dtype=np.float64)
    return _Jet(xv, np.zeros((*xv.shape, k)))


def _tangent_residuals_batch(r1: Any, d1: Any, p1: Any, m: Any, a: Any, vs: Any, vs4: Any) -> Any:
    """:func:`_tangent_residuals` for rows of lanes: (n, 3) points, (n,) d1 and vs4 -> (n, 4)."""
    nr1 = 2.0 * (r1 - m) / (a * a)
    return _stack(
        [
            _sum(vs * r1, axis=-1) + vs4,
            _sum(((r1 - m) / a) ** 2, axis=-1) - 1.0,
            _sum(nr1 * r1, axis=-1) + d1,
            _sum(nr1 * p1, axis=-1) + d1,
        ],
        axis=-1,
    )


def _ssq(ee: Any) -> FloatArray:
    ev = _val(ee)
    return np.asarray(np.sum(ev * ev, axis=-1), dtype=np.float64)


def _normalize_rows(v: Any) -> Any:
    """Rows of v normalised (:func:`_normalize3` per row: zero rows stay zero)."""
    n = _norm(v, axis=-1)
    pos = _val(n) > 0.0
    return _where(pos[:, None], v / _where(pos, n, 1.0)[:, None], v * 0.0)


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
    k = _width(*xs) if any(isinstance(x, _Jet) for x in xs) else None
    if k is not None and not _UNROLL_TANGENT_ITERATION:
        return _stack(
            [_calc_tangent_point(p1e[i], r1[i], p1[i], m, a, vs[i], vs4[i]) for i in range(len(r1))]
        )
    p1e, r1, p1, vs, vs4 = (_promote(x, k) for x in xs)
    out = _copy(r1)
    skip = np.abs(_val(p1e)) < 0.0001
    if np.any(skip):
        out[skip] = p1[skip]
    lanes = np.flatnonzero(~skip)
    if lanes.size == 0:
        return out
    r1, p1, vs, vs4 = r1[lanes], p1[lanes], vs[lanes], vs4[lanes]
    nl = lanes.size
    a2 = a * a
    alpha = np.full(nl, 0.01)
    nr1 = 2.0 * (r1 - m) / a2
    d1 = -_sum(nr1 * r1, axis=-1)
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
            top = _stack(cols, axis=-1)  # (no, 3, 4)
            dedth = _concat([top, _promote(np.broadcast_to(row3, (o.size, 1, 4)), k)], axis=1)
            pcos = _sum(_normalize_rows(p1o - r1o) * p1m[o], axis=-1)
            dd = _where(_val(pcos) > 0.1, 1.0 - pcos**100, 1.0)
            eeo = ee[o]
            v = -_sum(dedth * eeo[:, None, :], axis=-1)
            dedth2 = _sum(dedth[:, :, None, :] * dedth[:, None, :, :], axis=-1)
            diag = dedth2[diag_ix]
            vt = _full_like(_promote(np.zeros((o.size, 4)), k), 0.0)
            nit2 = np.zeros(o.size, dtype=np.int64)
            c = (ssq[o] >= ssqo[o]) & (nit2 < 1000)
            while np.any(c):
                ic = np.flatnonzero(c)
                ii = o[ic]
                m2 = dedth2[ic]
                m2[diag_ix] = diag[ic] * (1.0 + alpha[ii])[:, None]
                vti = dd[ic][:, None] * _sum(_inv(m2) * v[ic][:, None, :], axis=-1) / 16.0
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
    r1v = _calc_tangent_point(_val(p1e), _val(r1), _val(p1), m, _val(a), _val(vs), _val(vs4))
    nr1 = 2.0 * (r1v - m) / (a * a)
    d1v = -float(nr1 @ r1v)
    k = _width(r1, p1, vs, vs4)
    # x as a jet along 4 extra directions, the inputs along the first k
    xj = _Jet(np.append(r1v, d1v), np.hstack([np.zeros((4, k)), np.eye(4)]))

    def ext(y: Any) -> Any:
        if not isinstance(y, _Jet):
            return y
        return _Jet(y.v, np.concatenate([y.d, np.zeros((*y.v.shape, 4))], axis=-1))

    ee = _tangent_residuals(xj[:3], xj[3], ext(p1), m, a, ext(vs), ext(vs4))
    fy, fx = ee.d[:, :k], ee.d[:, k:]
    dx = -np.linalg.solve(fx, fy)
    return _Jet(r1v, dx[:3])


def _clip_unit(x: Any) -> Any:
    return _where(x > 1.0, 1.0, _where(x < -1.0, -1.0, x))


def _distance_on_ellipsoid(
    r1: Any,
    r2: Any,
    m: FloatArray,
    a: FloatArray,
    vs: Any,
    vs4: Any,
    far_side: bool,
    factor: float,
) -> tuple[Any, int, Any, Any]:
    """``WrapEllipsoid::CalcDistanceOnEllipsoid``: polyline on the plane section (normalised).

    Returns ``(length, n_points, second point, second-to-last point)``.
    """
    desired = 0.001
    chord = _norm(r1 - r2) / factor
    if chord < desired:
        return chord * factor, 2, r2, r1
    n_seg = int(float(_val(chord)) / desired)
    n_seg = min(n_seg, 499)
    imax = int(np.argmax(np.abs(_val(vs))))  # first index of the largest |vs| (strict >)
    u = np.zeros(3)
    u[imax] = 1.0
    mu = (-(vs @ m) - vs4) / (vs @ u)
    a0 = m + mu * u
    ar1 = _normalize3(r1 - a0)
    ar2 = _normalize3(r2 - a0)
    phi0 = _acos(_clip_unit(ar1 @ ar2))
    dphi = -(2 * math.pi - phi0) / n_seg if far_side else phi0 / n_seg
    vsz = _normalize3(_cross(ar1, ar2))
    vsy = _cross(vsz, ar1)
    phi = np.arange(1, n_seg) * dphi
    rr = _cos(phi)[:, None] * ar1 + _sin(phi)[:, None] * vsy
    f1 = rr / a
    f2 = (a0 - m) / a
    aa = _sum(f1 * f1, axis=1)
    bb = 2.0 * (f1 @ f2)
    cc = f2 @ f2 - 1.0
    mu3 = (-bb + _sqrt(bb * bb - 4.0 * aa * cc)) / (2.0 * aa)
    interior = a0 + mu3[:, None] * rr
    pts = _concat([r1[None, :], interior, r2[None, :]])
    length = _sum(_norm(pts[1:] - pts[:-1], axis=1))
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
    p1e = _sum(((p1 - m) / a) ** 2) - 1.0
    p2e = _sum(((p2 - m) / a) ** 2) - 1.0
    if p1e < -0.0001 or p2e < -0.0001:
        return INSIDE_RADIUS, point1, point2, 0.0
    p1p2 = p1 - p2
    ppm = float(_val(_normalize3(p1 - m) @ _normalize3(p2 - m))) - 1.0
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
    l1 = (-bb + _sqrt(disc)) / (2.0 * aa)
    l2 = (-bb - _sqrt(disc)) / (2.0 * aa)
    if not (0.0 < l1 < 1.0) or not (0.0 < l2 < 1.0):
        return NO_WRAP, point1, point2, 0.0
    r1 = p2 + l1 * p1p2
    r2 = p2 + l2 * p1p2
    r1r2 = r2 - r1

    # ---- wrapping plane: Frans technique and fan ----
    mu = _fabs(_normalize3(p1p2))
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
            sv = _copy(t_sv[best])
        if method == "hybrid" and mub < _MU_BLEND_MAX:
            mid = r1 + 0.5 * r1r2
            tt = np.arange(1, _NUM_FAN_SAMPLES - 1) / _NUM_FAN_SAMPLES
            svs = r1[None, :] + tt[:, None] * r1r2[None, :]
            cps = yield from _find_closest_points_fan_g(a, dims, svs)
            blades = cps - svs
            nb = _norm(blades, axis=1, keepdims=True)
            pos = _val(nb) > 0.0
            blades = _where(pos, blades / _where(pos, nb, 1.0), 0.0)
            v_acc = np.zeros(3)
            for bl in _val(blades):  # sequential sum, as OpenSim
                v_acc += bl
            v_sum: Any = v_acc
            if isinstance(blades, _Jet):
                v_sum = _Jet(v_acc, blades.d.sum(axis=0))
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
        use_c1 = bool(0.0 < float(_val(tpar[best])) < 1.0)
    if use_c1:
        r1 = _copy(c1)
        r2 = _copy(c1)

    if sign != 0:
        dist = c1[axis] - m[axis]
        if (1 if dist >= 0.0 else -1) != sign:
            orig = _copy(c1)
            c1 = _copy(c1)
            c1[axis] = -c1[axis]
            r1 = _copy(c1)
            r2 = _copy(c1)
            # OpenSim tests EQUAL_WITHIN_ERROR(fanWeight, -Infinity) here to fill in a fan
            # weight for the pure-Frans case; |-inf - -inf| is NaN, so that test is never true
            # and the weight stays -inf (no blending). Reproduced as is.
            fan_weight = min(fan_weight, 1.0)
            if fan_weight > 0.0:
                bis = (orig[axis] + c1[axis]) / 2.0
                c1[axis] = c1[axis] + fan_weight * (bis - c1[axis])
                c1 = yield from _find_closest_point_g(a, dims, _copy(c1))

    p1c1 = p1 - c1
    vs = _normalize3(_cross(p1p2, p1c1))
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
    special = (np.abs(_val(u)) <= _ROUNDOFF_ERROR) | (np.abs(_val(v)) <= _ROUNDOFF_ERROR)
    inside = _val((u / a) ** 2 + (v / b) ** 2) < 1.0
    t = _where(inside, 0.0, max(a, b) * _sqrt(u * u + v * v))
    pp = _full_like(t, 0.0)
    qq = _full_like(t, 0.0)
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
        stop = (np.abs(_val(f)) < 1e-09) | (_val(fp) == 0.0)
        go = np.flatnonzero(~stop)
        t[idx[go]] = ti[go] - f[go] / fp[go]
        running[idx[stop]] = False
    return a2 * u / pp, b2 * v / qq, special


def _near_axis(x: Any) -> NDArray[np.bool_]:
    """Rows of points with a coordinate within round-off of 0 (findClosestPoint's special
    cases, left to the one-frame code)."""
    return np.asarray(np.any(np.abs(_val(x)) <= _ROUNDOFF_ERROR, axis=-1))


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
                _stack([getattr(st, f) for st in sts])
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
        return _EllipsoidPlanes(*(_concat([getattr(p, f) for p in parts]) for f in fields))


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
    p1e = _sum(((p1 - m) / a) ** 2, axis=-1) - 1.0
    p2e = _sum(((p2 - m) / a) ** 2, axis=-1) - 1.0
    status[(_val(p1e) < -0.0001) | (_val(p2e) < -0.0001)] = INSIDE_RADIUS
    p1p2 = p1 - p2
    ppm = np.sum(_val(_normalize_rows(p1 - m)) * _val(_normalize_rows(p2 - m)), axis=-1) - 1.0
    status[(status < 0) & (np.abs(ppm) < 0.0001)] = NO_WRAP
    f1 = p1p2 / a
    f2 = (p2 - m) / a
    aa = _sum(f1 * f1, axis=-1)
    bb = 2.0 * _sum(f1 * f2, axis=-1)
    cc = _sum(f2 * f2, axis=-1) - 1.0
    disc = bb * bb - 4.0 * aa * cc
    status[(status < 0) & (_val(disc) < 0.0)] = NO_WRAP
    l1 = (-bb + _sqrt(disc)) / (2.0 * aa)
    l2 = (-bb - _sqrt(disc)) / (2.0 * aa)
    l1v, l2v = _val(l1), _val(l2)
    crosses = (0.0 < l1v) & (l1v < 1.0) & (0.0 < l2v) & (l2v < 1.0)
    status[(status < 0) & ~crosses] = NO_WRAP
    r1 = p2 + l1[:, None] * p1p2
    r2 = p2 + l2[:, None] * p1p2
    r1r2 = r2 - r1

    # ---- wrapping plane: Frans technique and fan ----
    mu = _fabs(_normalize_rows(p1p2))
    tpar = (m - r1) / r1r2
    best = np.argmax(_val(mu), axis=-1)  # the first largest (the loop's strict >)
    tpar_b = tpar[rows, best]
    t_sv_b = r1 + tpar_b[:, None] * r1r2
    c1: Any = _zeros_like_jet((n, 3), p1)
    sv: Any = _zeros_like_jet((n, 3), p1)
    fan_weight: Any = np.full(n, -math.inf)
    mub = mu[rows, best]

    def closest(x: Any) -> Any:  # findClosestPoint(x), specialCaseAxis = -1
        redo[:] |= _near_axis(x)
        return _closest_point_general(a, x)[0]

    if method in ("hybrid", "axial"):
        if method == "hybrid":
            tb = tpar_b
            tbv = _val(tb)
            s_ = _where(
                (tbv < 0.0) | (tbv > 1.0),
                0.0,
                _where(
                    tbv < _SV_BOUNDARY_BLEND,
                    tb / _SV_BOUNDARY_BLEND,
                    _where(tbv > 1.0 - _SV_BOUNDARY_BLEND, (1.0 - tb) / _SV_BOUNDARY_BLEND, 1.0),
                ),
            )
            adjust = (_val(mub) > _MU_BLEND_MIN) & (_val(s_) < 1.0)
            mub = _where(adjust, _MU_BLEND_MIN + s_ * (mub - _MU_BLEND_MIN), mub)
        mubv = _val(mub)
        frans = np.ones(n, dtype=bool) if method == "axial" else mubv > _MU_BLEND_MIN
        if np.any(frans):
            c1f = _zeros_like_jet((n, 3), p1)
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
            c1 = _where(frans[:, None], c1f, c1)
            sv = _where(frans[:, None], t_sv_b, sv)
        fan = (mubv < _MU_BLEND_MAX) if method == "hybrid" else np.zeros(n, dtype=bool)
        fi = np.flatnonzero(fan)
        if fi.size:
            r1f, r1r2f = r1[fi], r1r2[fi]
            mid = r1f + 0.5 * r1r2f
            tt = np.arange(1, _NUM_FAN_SAMPLES - 1) / _NUM_FAN_SAMPLES
            svs = r1f[:, None, :] + tt[None, :, None] * r1r2f[:, None, :]  # (nf, 298, 3)
            ns = svs.shape[1]
            flat = (
                svs.reshape(fi.size * ns, 3)
                if not isinstance(svs, _Jet)
                else _Jet(svs.v.reshape(fi.size * ns, 3), svs.d.reshape(fi.size * ns, 3, -1))
            )
            redo[fi] |= _near_axis(svs).any(axis=1)
            cps = _closest_point_general(a, flat)[0]
            blades = cps - flat
            nb = _norm(blades, axis=1, keepdims=True)
            pos = _val(nb) > 0.0
            blades = _where(pos, blades / _where(pos, nb, 1.0), 0.0)
            bv = _val(blades).reshape(fi.size, ns, 3)
            v_acc = np.zeros((fi.size, 3))
            for jb in range(ns):  # sequential sum, as OpenSim
                v_acc += bv[:, jb]
            v_sum: Any = v_acc
            if isinstance(blades, _Jet):
                v_sum = _Jet(v_acc, blades.d.reshape(fi.size, ns, 3, -1).sum(axis=1))
            v_sum = _normalize_rows(v_sum)
            fan_c1 = mid + v_sum
            mubf = mub[fi]
            only = _val(mubf) <= _MU_BLEND_MIN
            cfan = _closest_point_general(a, fan_c1)[0]
            redo[fi] |= _near_axis(fan_c1)
            tbf = (mubf - _MU_BLEND_MIN) / (_MU_BLEND_MAX - _MU_BLEND_MIN)
            c1_mix = tbf[:, None] * c1[fi] + (1.0 - tbf)[:, None] * cfan
            sv_mix = tbf[:, None] * sv[fi] + (1.0 - tbf)[:, None] * mid
            bl = np.flatnonzero(~only)
            c1_blend = cfan
            if bl.size:
                redo[fi[bl]] |= _near_axis(c1_mix[bl])
                c1_blend = _copy(cfan)
                c1_blend[bl] = _closest_point_general(a, c1_mix[bl])[0]
            c1 = _copy(c1)
            sv = _copy(sv)
            c1[fi] = _where(only[:, None], cfan, c1_blend)
            sv[fi] = _where(only[:, None], mid, sv_mix)
            fw = _where(only, 1.0, 1.0 - tbf)
            if isinstance(fw, _Jet):
                fan_weight = _promote(fan_weight, fw.d.shape[-1])
            fan_weight[fi] = fw  # -inf where the Frans plane alone is used
    else:  # midpoint
        sv = r1 + 0.5 * (r2 - r1)
        c1 = closest(sv)

    use_c1 = np.ones(n, dtype=bool)
    if method == "axial":
        use_c1 = (0.0 < _val(tpar_b)) & (_val(tpar_b) < 1.0)
    r1 = _where(use_c1[:, None], c1, r1)
    r2 = _where(use_c1[:, None], c1, r2)

    if sign != 0:
        dist = c1[:, axis] - m[axis]
        flip = np.where(_val(dist) >= 0.0, 1, -1) != sign
        if np.any(flip):
            orig = c1
            c1 = _copy(c1)
            c1[:, axis] = _where(flip, -orig[:, axis], orig[:, axis])
            r1 = _where(flip[:, None], c1, r1)
            r2 = _where(flip[:, None], c1, r2)
            fwv = _val(fan_weight)
            fw = _where(1.0 < fwv, 1.0, fan_weight)  # min(fan_weight, 1.0)
            bis_rows = np.flatnonzero(flip & (_val(fw) > 0.0))
            if bis_rows.size:
                cb = c1[bis_rows]
                bis = (orig[bis_rows, axis] + cb[:, axis]) / 2.0
                cb[:, axis] = cb[:, axis] + fw[bis_rows] * (bis - cb[:, axis])
                redo[bis_rows] |= _near_axis(cb)
                c1[bis_rows] = _closest_point_general(a, cb)[0]

    p1c1 = p1 - c1
    vs = _normalize_rows(_cross(p1p2, p1c1))
    vs4 = -_sum(vs * c1, axis=-1)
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
) -> tuple[Any, NDArray[np.int64], Any, Any]:
    """:func:`_distance_on_ellipsoid` for rows of lanes ((n, 3) points, (n,) vs4 and
    far_side): each lane's polyline has its own number of segments (padded to the largest)."""
    n = len(far_side)
    desired = 0.001
    chord = _norm(r1 - r2, axis=-1) / factor
    short = _val(chord) < desired
    n_seg = np.where(short, 1, np.minimum((_val(chord) / desired).astype(np.int64), 499))
    n_seg = np.maximum(n_seg, 1)
    rows = np.arange(n)
    imax = np.argmax(np.abs(_val(vs)), axis=-1)  # first index of the largest |vs|
    u = np.zeros((n, 3))
    u[rows, imax] = 1.0
    mu = (-_sum(vs * m, axis=-1) - vs4) / vs[rows, imax]
    a0 = m + mu[:, None] * u
    ar1 = _normalize_rows(r1 - a0)
    ar2 = _normalize_rows(r2 - a0)
    phi0 = _acos(_clip_unit(_sum(ar1 * ar2, axis=-1)))
    dphi = _where(far_side, -(2 * math.pi - phi0) / n_seg, phi0 / n_seg)
    vsz = _normalize_rows(_cross(ar1, ar2))
    vsy = _cross(vsz, ar1)
    n_max = int(n_seg.max())
    phi = np.arange(1, n_max)[None, :] * dphi[:, None]  # (n, n_max - 1)
    rr = _cos(phi)[:, :, None] * ar1[:, None, :] + _sin(phi)[:, :, None] * vsy[:, None, :]
    f1 = rr / a
    f2 = (a0 - m) / a
    aa = _sum(f1 * f1, axis=-1)
    bb = 2.0 * _sum(f1 * f2[:, None, :], axis=-1)
    cc = _sum(f2 * f2, axis=-1) - 1.0
    mu3 = (-bb + _sqrt(bb * bb - 4.0 * aa * cc[:, None])) / (2.0 * aa)
    interior = a0[:, None, :] + mu3[:, :, None] * rr
    # polyline r1, interior[:n_seg - 1], r2 of each lane, then padding
    pts = _concat([r1[:, None, :], interior, r2[:, None, :]], axis=1)  # (n, n_max + 1, 3)
    pts[rows, n_seg] = r2
    seg = _norm(pts[:, 1:] - pts[:, :-1], axis=-1)  # (n, n_max)
    valid = np.arange(n_max)[None, :] < n_seg[:, None]
    length = _sum(_where(valid, seg, 0.0), axis=-1)
    length = _where(short, chord * factor, length)
    w1 = _where(short[:, None], r2, pts[:, 1])
    w2 = _where(short[:, None], r1, pts[rows, n_seg - 1])
    return length, np.where(short, 2, n_seg + 1), w1, w2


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
            r1p1 = _normalize_rows(_val(p1) - _val(r1))
            r1w1 = _normalize_rows(_val(w1) - _val(r1))
            r2p2 = _normalize_rows(_val(p2) - _val(r2))
            r2w2 = _normalize_rows(_val(w2) - _val(r2))
            far = (n_pts > 2) & (
                (np.sum(r1p1 * r1w1, axis=-1) > 0.0) | (np.sum(r2p2 * r2w2, axis=-1) > 0.0)
            )
            if np.any(far):
                fi = np.flatnonzero(far)
                lf = _distance_on_ellipsoid_batch(
                    r1[fi], r2[fi], m, a, vs[fi], vs4[fi], np.ones(fi.size, dtype=bool), factor
                )[0]
                length = _copy(length)
                length[fi] = lf
    return r1 / factor, r2 / factor, length / factor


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
    pa, sa = _points_or_jet(p, "ellipsoid_wrap p"), _points_or_jet(s, "ellipsoid_wrap s")
    if method not in _METHODS:
        raise ModelError(f"ellipsoid {ell.name!r}: method {method!r} not one of {_METHODS}")
    n = len(pa)
    status = np.zeros(n, dtype=np.int64)
    r1 = _copy(pa)
    r2 = _copy(sa)
    surf = _zeros_like_jet((n,), pa)
    # vectorised pre-screen with the same tests as the start of wrapLine (inside, line misses
    # the ellipsoid); only the remaining frames run the per-frame method
    pv, sv = _val(pa), _val(sa)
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
        cps, conv = _closest_point_general(a_n, _concat(reqs))
        off = 0
        for k, req in zip(keys, reqs, strict=True):
            n_rows = len(req)
            sl = slice(off, off + n_rows)
            off += n_rows
            advance(k, waiting[k][0], (_copy(cps[sl]), conv[sl].copy()))
    if planes:
        parts.append(_EllipsoidPlanes.stack([k for k, _ in planes], [st for _, st in planes]))
    parts = [pl for pl in parts if len(pl.frames)]
    if parts:
        pl = parts[0] if len(parts) == 1 else _EllipsoidPlanes.concat(parts)
        # the 2 x n_frames tangent-point iterations run at once, each as it would alone
        m0 = np.zeros(3)
        tp = _calc_tangent_points(
            _concat([pl.p1e, pl.p2e]),
            _concat([pl.r1, pl.r2]),
            _concat([pl.p1, pl.p2]),
            m0,
            a_n,
            _concat([pl.vs, pl.vs]),
            _concat([pl.vs4, pl.vs4]),
        )
        nk = len(pl.frames)
        status[pl.frames] = MANDATORY_WRAP
        r1[pl.frames], r2[pl.frames], surf[pl.frames] = _ellipsoid_finish_batch(
            ell, pl, tp[:nk], tp[nk:]
        )
    return _finish(status, r1, r2, surf, pa, sa)


# ---------------------------------------------------------------------------------------------
# Torus (WrapTorus::wrapLine: closest point on the ring, then a cylinder there)
# ---------------------------------------------------------------------------------------------

_TORUS_CYL_LENGTH = 10000.0  # WrapTorus.cpp CYL_LENGTH
_TORUS_MAX_ITER = 100
_TORUS_MAX_HALVINGS = 40


def _circle_resid(a: Any, n: Any, u: Any, radius: float) -> tuple[Any, Any]:
    """``WrapTorus::calcCircleResids`` and its derivative in u, for the line ``a + u n``.

    ``g(u) = c2 + 2u - 2R(2 c4 u + 2 c3) / sqrt(c4 u^2 + 2 c3 u + c5)`` with ``c2 = 2 a.n``,
    ``c3 = a_x n_x + a_y n_y``, ``c4 = n_x^2 + n_y^2``, ``c5 = a_x^2 + a_y^2``; so
    ``g = d/du (|x|^2 - 4 R rho)`` with ``rho`` the distance of ``x = a + u n`` from the z axis
    (OpenSim's formula: the stationary points of the distance to a circle of radius 2R, used
    to pick a point on the circle of radius R). ``dg/du = 2 - 4R (c4 c5 - c3^2) / rho^3``.
    Works on arrays and jets; ``a``, ``n`` are (m, 3), ``u`` (m,).
    """
    c2 = 2.0 * _sum(a * n, axis=-1)
    c3 = a[:, 0] * n[:, 0] + a[:, 1] * n[:, 1]
    c4 = n[:, 0] * n[:, 0] + n[:, 1] * n[:, 1]
    c5 = a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1]
    rho2 = u * u * c4 + 2.0 * c3 * u + c5
    rho2 = _where(_val(rho2) > 0.0, rho2, 1.0)
    rho = _sqrt(rho2)
    g = c2 + 2.0 * u - 2.0 * radius * (2.0 * c4 * u + 2.0 * c3) / rho
    k2 = c4 * c5 - c3 * c3
    dg = 2.0 - 4.0 * radius * k2 / (rho2 * rho)
    return g, dg


def _circle_root(a: FloatArray, n: FloatArray, radius: float) -> tuple[FloatArray, FloatArray]:
    """A root of :func:`_circle_resid` reached from ``u = 0`` (all lines at once).

    OpenSim minimises ``g(u)^2`` with MINPACK ``lmdif`` from ``u = 0`` (``ftol = xtol =
    1e-4``). With one residual and one unknown every Levenberg-Marquardt step is a shortened
    Newton step ``-g/g'``; here: Newton steps, halved until ``|g|`` decreases, until the step
    is below ``1e-15 (1 + |u|)`` m (round-off) or 100 iterations. Returns ``(u, dg/du)`` at the
    result. Where g has three roots (the line passes close to the torus axis) the root reached
    is the one downhill from u = 0, as in lmdif, though lmdif's trust region could in
    principle step past it.
    """
    m = a.shape[0]
    u = np.zeros(m)
    g, dg = _circle_resid(a, n, u, radius)
    running = np.ones(m, dtype=bool)
    for _ in range(_TORUS_MAX_ITER):
        idx = np.flatnonzero(running)
        if idx.size == 0:
            break
        gi, dgi = g[idx], dg[idx]
        step = np.where(dgi != 0.0, -gi / np.where(dgi != 0.0, dgi, 1.0), -gi)
        ai, ni, ui = a[idx], n[idx], u[idx]
        lam = np.ones(idx.size)
        new_u = ui + step
        new_g, new_dg = _circle_resid(ai, ni, new_u, radius)
        worse = np.abs(new_g) > np.abs(gi)
        for _h in range(_TORUS_MAX_HALVINGS):
            if not worse.any():
                break
            lam = np.where(worse, 0.5 * lam, lam)
            new_u = ui + lam * step
            new_g, new_dg = _circle_resid(ai, ni, new_u, radius)
            worse = np.abs(new_g) > np.abs(gi)
        # a step that cannot decrease |g| is not taken (a local minimum of |g|, as lmdif)
        new_u = np.where(worse, ui, new_u)
        new_g = np.where(worse, gi, new_g)
        new_dg = np.where(worse, dgi, new_dg)
        done = worse | (np.abs(lam * step) <= 1e-15 * (1.0 + np.abs(ui))) | (new_g == 0.0)
        u[idx], g[idx], dg[idx] = new_u, new_g, new_dg
        running[idx[done]] = False
    return u, dg


def _circle_point_jet(a: Any, b: Any, radius: float) -> tuple[Any, Any]:
    """One pass of ``findClosestPoint``: the point ``x = a + u n`` of the line from a towards b
    at the root u (see :func:`_circle_root`), and its squared distance to the circle of radius
    R (OpenSim's ``distance``). With jets, ``du`` is the implicit-function derivative
    ``-(dg/dtheta) / (dg/du)`` at the root (exact: the root is converged to round-off)."""
    d = b - a
    mag = _norm(d, axis=-1)
    magv = _val(mag)
    n = d / _where(magv > 0.0, mag, 1.0)[:, None]
    u, dgu = _circle_root(_val(a), _val(n), radius)
    if isinstance(n, _Jet) or isinstance(a, _Jet):
        g, _ = _circle_resid(a, n, _Jet(u, np.zeros((*u.shape, _width(a, n)))), radius)
        safe = np.where(dgu != 0.0, dgu, 1.0)
        uj: Any = _Jet(u, -g.d / safe[:, None])
    else:
        uj = u
    x = a + uj[:, None] * n
    rho = _norm(x[:, :2], axis=-1)
    dist2 = _sum(x * x, axis=-1) + radius * radius - 2.0 * radius * rho
    return x, dist2


def torus_wrap(tor: WrapTorus, p: Any, s: Any, *, single_wrap: bool = True) -> SegmentWrap:
    """Wrap segment P->S over a torus, as ``WrapTorus::wrapLine`` (OpenSim 4.6), all frames.

    Parameters
    ----------
    tor : WrapTorus
        Ring (centre circle) of radius ``outer_radius`` in the local xy plane, about the local
        z axis; tube radius ``inner_radius`` [m].
    p, s : array_like, (n_frames, 3)
        Segment end points in the torus's frame [m].
    single_wrap : bool
        Passed to the cylinder (OpenSim hands its WrapResult to ``WrapCylinder::wrapLine``).

    Returns
    -------
    SegmentWrap
        ``WRAPPED`` where the cylinder wraps, else ``NO_WRAP``.

    Notes
    -----
    OpenSim's method (not a geodesic on the torus):

    1. ``findClosestPoint``: two passes, from P towards S and from S towards P, each finds a
       root u of ``calcCircleResids`` along the (infinite) line from ``u = 0`` (OpenSim: MINPACK
       ``lmdif``; here the Newton iteration of :func:`_circle_root`, converged to round-off
       instead of lmdif's 1e-4). The residual, as written in OpenSim, is the derivative of the
       squared distance to a circle of radius ``2 * outer_radius``; the pass with the smaller
       distance ``sqrt(|x|^2 + R^2 - 2 R |x_xy|)`` to the ring is kept (with a quadrant, the
       one on the active side; neither: no wrap), and c is its projection ``R x_xy / |x_xy|``
       on the ring.
    2. A cylinder of radius ``inner_radius`` and length 10000, quadrant ``"+x"``, is placed at
       c, its x axis ``-c / |c|`` (towards the torus axis), y axis ``-z``, z axis ``x * y``
       (tangent to the ring), and ``WrapCylinder::wrapLine`` wraps P, S (in that frame).
    3. OpenSim returns ``wrapped`` even when the cylinder does not wrap; such a wrap has a NaN
       length change and ``GeometryPath`` discards it -- reported here as ``NO_WRAP`` (the
       'wrapped' code only matters for the order swap of several objects, which
       :func:`wrapped_path_length` reproduces). A cylinder ``mandatoryWrap`` is reported as
       ``WRAPPED`` (the torus never returns ``mandatoryWrap``).
    4. Reproduced, not fixed: a line outside the ring (both points on the inactive side of the
       cylinder's ``"+x"`` quadrant) is 'wrapped' by WrapCylinder, so the path goes round the
       tube's hole side.

    Derivatives (jets) are exact: the root u by the implicit-function theorem, then the
    closed-form cylinder.
    """
    if not (0.0 < tor.inner_radius < tor.outer_radius):
        raise ModelError(
            f"WrapTorus {tor.name!r}: expected 0 < inner_radius < outer_radius, got "
            f"inner_radius={tor.inner_radius!r} m, outer_radius={tor.outer_radius!r} m"
        )
    pa, sa = _points_or_jet(p, "torus_wrap p"), _points_or_jet(s, "torus_wrap s")
    n = len(pa)
    big_r = float(tor.outer_radius)
    with np.errstate(all="ignore"):
        x1, d1 = _circle_point_jet(pa, sa, big_r)
        x2, d2 = _circle_point_jet(sa, pa, big_r)
        d1v = np.sqrt(np.maximum(_val(d1), 0.0))
        d2v = np.sqrt(np.maximum(_val(d2), 0.0))
        axis, sign = tor.wrap_axis, tor.wrap_sign
        found = np.ones(n, dtype=bool)
        if sign != 0:
            ok1 = np.where(_val(x1)[:, axis] >= 0.0, 1, -1) == sign
            ok2 = np.where(_val(x2)[:, axis] >= 0.0, 1, -1) == sign
            pick1 = np.where(ok1 & ok2, d1v < d2v, ok1)
            found = ok1 | ok2
        else:
            pick1 = d1v < d2v
        x = _where(pick1[:, None], x1, x2)
        rho = _norm(x[:, :2], axis=-1)
        rhov = _val(rho)
        degenerate = ~(rhov > 0.0) | ~np.isfinite(rhov) | ~(_val(_norm(pa - sa, axis=-1)) > 0.0)
        found &= ~degenerate
        rho = _where(found, rho, 1.0)
        # cylinder axes in the torus frame (rows of M): x = -c/|c|, y = -z, z = x X y
        ex0 = -x[:, 0] / rho
        ex1 = -x[:, 1] / rho
        ex0 = _where(found, ex0, 1.0)
        ex1 = _where(found, ex1, 0.0)
        zero = 0.0 * ex0
        rows = (
            _stack([ex0, ex1, zero], axis=-1),
            _stack([zero, zero, zero - 1.0], axis=-1),
            _stack([-ex1, ex0, zero], axis=-1),
        )
        c = _stack([-big_r * ex0, -big_r * ex1, zero], axis=-1)

        def to_cyl(v: Any) -> Any:
            w = v - c
            return _stack([_sum(w * r_, axis=-1) for r_ in rows], axis=-1)

        def from_cyl(v: Any) -> Any:
            return c + rows[0] * v[:, 0:1] + rows[1] * v[:, 1:2] + rows[2] * v[:, 2:3]

        cyl = WrapCylinder(
            name=f"{tor.name}/cylinder",
            body=tor.body,
            quadrant="+x",
            radius=float(tor.inner_radius),
            length=_TORUS_CYL_LENGTH,
        )
        res = cylinder_wrap(cyl, to_cyl(pa), to_cyl(sa), single_wrap=single_wrap)
    _, r1c, r2c, surf = _seg_jets(res)
    status = np.where(found & (res.status >= WRAPPED), WRAPPED, NO_WRAP)
    out = _finish(status, from_cyl(r1c), from_cyl(r2c), surf, pa, sa)
    reported = np.where(found, WRAPPED, NO_WRAP).astype(np.int64)
    return dataclasses.replace(out, reported_status=reported)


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


# ---------------------------------------------------------------------------------------------
# Path level: GeometryPath::applyWrapObjects
# ---------------------------------------------------------------------------------------------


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
        Tangent points in ground [m] (NaN where not wrapped).
    length_gradient : ndarray, (n_frames, k), or None
        The exact derivative of ``length`` along the k directions of the derivatives given to
        :func:`wrapped_path_length` (None when none were given).
    extras : dict
        ``"sequence"`` (paths with several wrap objects): per frame, the final path as
        ``(point index or -1, wrap index or -1)`` pairs, tangent points in path order.
    """

    length: FloatArray
    wrap_active: NDArray[np.bool_]
    segment: NDArray[np.int64]
    r1: FloatArray
    r2: FloatArray
    extras: dict[str, Any] = field(default_factory=dict)
    length_gradient: FloatArray | None = None


def _to_local(obj: WrapObject, rot: Any, pos: Any, x: Any) -> Any:
    """Ground points x (n,3) -> object frame, given body pose rot (n,3,3), pos (n,3)."""
    if isinstance(rot, _Jet) or isinstance(pos, _Jet) or isinstance(x, _Jet):
        xb = _sum(rot * (x - pos)[:, :, None], axis=1)
    else:
        xb = np.einsum("nji,nj->ni", rot, x - pos)  # body frame: R^T (x - p)
    rw = obj.rotation
    return (xb - np.asarray(obj.translation)) @ rw  # R_w^T (xb - t)


def _to_ground(obj: WrapObject, rot: Any, pos: Any, x: Any) -> Any:
    xb = x @ obj.rotation.T + np.asarray(obj.translation)
    if isinstance(rot, _Jet) or isinstance(pos, _Jet) or isinstance(xb, _Jet):
        return _sum(rot * xb[:, None, :], axis=2) + pos
    return np.einsum("nij,nj->ni", rot, xb) + pos


@dataclass
class _PathPoint:
    pos: Any  # ground (3,), array or jet
    index: int  # original index, or -1 for a wrap point
    wrap: int = -1  # PathWrap index owning this wrap point
    surface: Any = 0.0  # for a second wrap point: the surface length before it


def _path_len(path: list[_PathPoint]) -> Any:
    total: Any = 0.0
    for a, b in itertools.pairwise(path):
        if a.wrap >= 0 and a.wrap == b.wrap:
            total = total + b.surface
        else:
            total = total + _norm(a.pos - b.pos)
    return total


def _seed(x: Any, dx: Any, what: str) -> Any:
    if dx is None:
        return x
    dxa = np.asarray(dx, dtype=np.float64)
    if dxa.shape[:-1] != np.shape(x):
        raise InputError(f"{what}: derivative of shape {dxa.shape}, expected {np.shape(x)} + (k,)")
    return _Jet(np.asarray(x, dtype=np.float64), dxa)


def wrapped_path_length(
    points: Any,
    path_wraps: Sequence[PathWrap],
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
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[2] != 3:
        raise InputError(f"points: expected shape (n_frames, n_points, 3), got {pts.shape}")
    n_frames, n_points, _ = pts.shape
    n_w = len(path_wraps)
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
    for pw in path_wraps:
        if not isinstance(pw.wrap_object, (WrapCylinder, WrapSphere, WrapEllipsoid, WrapTorus)):
            wrap_segment(pw.wrap_object, np.zeros((1, 3)), np.ones((1, 3)))  # raises ModelError
    straight = _sum(_norm(ptsj[:, 1:] - ptsj[:, :-1], axis=2), axis=1)
    active_w = np.zeros((n_frames, n_w), dtype=bool)
    seg = np.full((n_frames, n_w), -1, dtype=np.int64)
    r1g = np.full((n_frames, n_w, 3), np.nan)
    r2g = np.full((n_frames, n_w, 3), np.nan)
    if n_w == 0 or n_points < 2:
        return _wrapped_path(straight, active_w, seg, r1g, r2g)
    if n_w == 1:
        return _single_wrap(ptsj, path_wraps[0], rots[0], poss[0], straight)
    return _multi_wrap(ptsj, path_wraps, rots, poss)


def _wrapped_path(length: Any, act: Any, seg: Any, r1: Any, r2: Any) -> WrappedPath:
    if isinstance(length, _Jet):
        return WrappedPath(length.v, act, seg, _val(r1), _val(r2), length_gradient=length.d)
    return WrappedPath(length, act, seg, _val(r1), _val(r2))


def _range_indices(pw: PathWrap, n_points: int) -> tuple[int, int]:
    start = 0 if pw.range[0] < 1 else pw.range[0] - 1
    end = n_points - 1 if pw.range[1] < 1 else pw.range[1] - 1
    if not (0 <= start <= end < n_points):
        raise ModelError(
            f"PathWrap over {pw.wrap_object.name!r}: range {pw.range} is outside the path's "
            f"{n_points} points"
        )
    return start, end


def _seg_jets(res: SegmentWrap) -> tuple[Any, Any, Any, Any]:
    """(length, r1, r2, surface) of a segment wrap, as jets when it carries derivatives."""
    if res.jets is None:
        return res.length, res.r1, res.r2, res.surface_length
    r1, r2, surf = res.jets
    return _Jet(res.length, res.length_gradient), r1, r2, surf


def _single_wrap(pts: Any, pw: PathWrap, rot: Any, pos: Any, straight: Any) -> WrappedPath:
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
        length, r1, r2, _ = _seg_jets(res)
        change = length - _norm(pts[:, j] - pts[:, j + 1], axis=1)
        take_m = (res.status == MANDATORY_WRAP) & ~mandatory_found
        take_w = (res.status == WRAPPED) & ~mandatory_found & (change < best_change)
        take = take_m | take_w
        best_seg = np.where(take, j, best_seg)
        best_change = np.where(take_w, _val(change), best_change)
        best_len = _where(take, change, best_len)
        best_r1 = _where(take[:, None], r1, best_r1)
        best_r2 = _where(take[:, None], r2, best_r2)
        mandatory_found |= take_m
    act = best_seg >= 0
    length = straight + _where(act, best_len, 0.0)
    r1g = np.where(act[:, None], _val(_to_ground(obj, rot, pos, best_r1)), np.nan)
    r2g = np.where(act[:, None], _val(_to_ground(obj, rot, pos, best_r2)), np.nan)
    return _wrapped_path(length, act[:, None], best_seg[:, None], r1g[:, None], r2g[:, None])


def _multi_wrap(
    pts: Any, path_wraps: Sequence[PathWrap], rots: list[Any], poss: list[Any]
) -> WrappedPath:
    """applyWrapObjects with several wrap objects: per-frame paths, batched geometry.

    Each frame keeps its own list of path points (original points plus inserted tangent
    points); in every pass and for every object, the candidate segments of all frames that are
    still iterating are wrapped in one vectorised call.
    """
    n_frames, n_pts, _ = pts.shape
    n_w = len(path_wraps)
    paths: list[list[_PathPoint]] = [
        [_PathPoint(_copy(pts[k, i]), i) for i in range(n_pts)] for k in range(n_frames)
    ]
    orders = [list(range(n_w)) for _ in range(n_frames)]
    results = np.zeros((n_frames, n_w), dtype=np.int64)
    last_length = np.full(n_frames, np.inf)
    running = np.ones(n_frames, dtype=bool)
    ranges = [_range_indices(pw, n_pts) for pw in path_wraps]

    def remove(path: list[_PathPoint], wi: int) -> None:
        for j, pp in enumerate(path):
            if pp.wrap == wi:
                del path[j : j + 2]
                return

    for kk in range(8):
        frames = [int(k) for k in np.flatnonzero(running)]
        if len(frames) == 0:
            break
        for i in range(n_w):
            # the object handled in slot i may differ per frame (order swap): group by object
            for wi in range(n_w):
                fr = [k for k in frames if orders[k][i] == wi]
                if not fr:
                    continue
                pw = path_wraps[wi]
                obj = pw.wrap_object
                cand_k: list[int] = []
                cand_j: list[int] = []
                a_pos: list[Any] = []
                b_pos: list[Any] = []
                for k in fr:
                    results[k, i] = NO_WRAP
                    path = paths[k]
                    remove(path, wi)
                    if not obj.active:
                        continue
                    s_o, e_o = ranges[wi]
                    start = next(j for j, pp in enumerate(path) if pp.index == s_o)
                    end = next(j for j, pp in enumerate(path) if pp.index == e_o)
                    for j in range(start, end):
                        a, b = path[j], path[j + 1]
                        if a.wrap >= 0 and a.wrap == b.wrap:
                            continue
                        cand_k.append(k)
                        cand_j.append(j)
                        a_pos.append(a.pos)
                        b_pos.append(b.pos)
                if not cand_k:
                    continue
                ck = np.asarray(cand_k)
                pa = _stack(a_pos)
                pb = _stack(b_pos)
                rk, pk = rots[wi][ck], poss[wi][ck]
                res = wrap_segment(
                    obj,
                    _to_local(obj, rk, pk, pa),
                    _to_local(obj, rk, pk, pb),
                    method=pw.method,
                    single_wrap=False,
                )
                length, r1l, r2l, surfl = _seg_jets(res)
                reported = res.reported_status
                change = _val(length) - np.linalg.norm(_val(pa) - _val(pb), axis=1)
                r1g = _to_ground(obj, rk, pk, r1l)
                r2g = _to_ground(obj, rk, pk, r2l)
                # per frame, in segment order: first mandatory wins, else least change
                best: dict[int, int] = {}
                best_change: dict[int, float] = {}
                done: set[int] = set()
                for c, k in enumerate(cand_k):
                    if k in done:
                        continue
                    st = int(res.status[c])
                    results[k, i] = st if reported is None else int(reported[c])
                    if st == MANDATORY_WRAP:
                        best[k] = c
                        done.add(k)
                    elif st == WRAPPED and change[c] < best_change.get(k, math.inf):
                        best[k] = c
                        best_change[k] = float(change[c])
                for k, c in best.items():
                    j = cand_j[c]
                    paths[k].insert(j + 1, _PathPoint(r1g[c], -1, wi, 0.0))
                    paths[k].insert(j + 2, _PathPoint(r2g[c], -1, wi, surfl[c]))
        for k in frames:
            length_k = float(_val(_path_len(paths[k])))
            if abs(length_k - last_length[k]) < 0.0005:
                running[k] = False
                continue
            last_length[k] = length_k
            if kk == 0 and n_w > 1 and results[k, 0] == NO_WRAP and results[k, 1] == INSIDE_RADIUS:
                orders[k][0], orders[k][1] = 1, 0
                remove(paths[k], 0)

    lengths = [_path_len(p) for p in paths]
    length_out = _stack(lengths) if isinstance(pts, _Jet) else np.array(lengths)
    act = np.zeros((n_frames, n_w), dtype=bool)
    seg = np.full((n_frames, n_w), -1, dtype=np.int64)
    r1o = np.full((n_frames, n_w, 3), np.nan)
    r2o = np.full((n_frames, n_w, 3), np.nan)
    sequence = [[(pp.index, pp.wrap) for pp in path] for path in paths]
    for k, path in enumerate(paths):
        last_orig = -1
        for j, pp in enumerate(path):
            if pp.index >= 0:
                last_orig = pp.index
            elif j + 1 < len(path) and path[j + 1].wrap == pp.wrap and not act[k, pp.wrap]:
                act[k, pp.wrap] = True
                seg[k, pp.wrap] = last_orig
                r1o[k, pp.wrap] = _val(pp.pos)
                r2o[k, pp.wrap] = _val(path[j + 1].pos)
    out = _wrapped_path(length_out, act, seg, r1o, r2o)
    out.extras["sequence"] = sequence
    return out


# ---------------------------------------------------------------------------------------------
# Adapters for musclesolve.model.paths (issue 4)
# ---------------------------------------------------------------------------------------------


def _xyz_from_matrix(rot: FloatArray) -> tuple[float, float, float]:
    """Body-fixed X-Y-Z angles of ``R = Rx(a) Ry(b) Rz(c)`` (inverse of body_fixed_xyz)."""
    b = math.asin(max(-1.0, min(1.0, float(rot[0, 2]))))
    a = math.atan2(-float(rot[1, 2]), float(rot[2, 2]))
    c = math.atan2(-float(rot[0, 1]), float(rot[0, 0]))
    return a, b, c


def from_model_wrap_object(wo: Any) -> WrapObject:
    """Convert a ``musclesolve.model.paths.WrapObject`` (the .osim reader's) to this module's.

    Duck-typed on ``name``, ``body``, ``type`` ("WrapCylinder", "WrapSphere", "WrapEllipsoid",
    "WrapTorus"), ``transform`` (``R`` (3,3), ``p`` (3,): wrap frame in the body frame),
    ``quadrant``, ``active`` and ``parameters`` (``radius``, ``length``, ``dimensions``,
    ``inner_radius``, ``outer_radius`` [m]). Raises ModelError for other types.
    """
    params = dict(getattr(wo, "parameters", {}) or {})
    tr = getattr(wo, "transform", None)
    rot = np.eye(3) if tr is None else np.asarray(tr.R, dtype=np.float64)
    pos = np.zeros(3) if tr is None else np.asarray(tr.p, dtype=np.float64)
    base: dict[str, Any] = dict(
        name=str(wo.name),
        body=str(wo.body),
        xyz_body_rotation=_xyz_from_matrix(rot),
        translation=(float(pos[0]), float(pos[1]), float(pos[2])),
        quadrant=str(getattr(wo, "quadrant", "all") or "all"),
        active=bool(getattr(wo, "active", True)),
    )
    kind = str(wo.type)
    try:
        if kind == "WrapCylinder":
            return WrapCylinder(
                **base, radius=float(params["radius"]), length=float(params["length"])
            )
        if kind == "WrapSphere":
            return WrapSphere(**base, radius=float(params["radius"]))
        if kind == "WrapEllipsoid":
            d = np.asarray(params["dimensions"], dtype=np.float64).ravel()
            return WrapEllipsoid(**base, dimensions=(float(d[0]), float(d[1]), float(d[2])))
        if kind == "WrapTorus":
            return WrapTorus(
                **base,
                inner_radius=float(params.get("inner_radius", 0.0)),
                outer_radius=float(params.get("outer_radius", 0.0)),
            )
    except KeyError as exc:
        raise ModelError(f"wrap object {wo.name!r} ({kind}): missing parameter {exc}") from exc
    raise ModelError(
        f"wrap object {wo.name!r}: type {kind!r} is not supported; supported: WrapCylinder, "
        "WrapSphere, WrapEllipsoid, WrapTorus"
    )


def casadi_wrap_segment(wo: Any, p1: Any, p2: Any) -> Any:
    """``wrap_segment`` hook for ``musclesolve.model.paths.PathGeometry``.

    Parameters
    ----------
    wo : musclesolve.model.paths.WrapObject or WrapObject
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
    obj = wo if isinstance(wo, WrapObject) else from_model_wrap_object(wo)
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
