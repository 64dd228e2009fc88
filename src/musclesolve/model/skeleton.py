"""Bodies, joints, coordinates and forward kinematics, numeric (all frames at once) and CasADi.

Joint convention, as OpenSim builds its Simbody system (``CustomJoint::extendAddToSystem`` →
``SimTK::MobilizedBody::FunctionBased``, simbody ``MobilizedBody.cpp``,
``FunctionBasedImpl::calcMobilizerTransformFromQ``): for a joint with parent frame F (fixed on
the parent body P) and child frame M (fixed on the child body B),

    X_GB = X_GP · X_PF · X_FM(q) · X_BM⁻¹,
    R_FM = R(a₁, s₁) · R(a₂, s₂) · R(a₃, s₃)          (a_k the unit rotation axes, in F, applied
                                                       as a body-fixed sequence)
    p_FM = s₄·t₁ + s₅·t₂ + s₆·t₃                      (the translation axes, expressed in F)

with s_k = f_k(q_c) the six TransformAxis functions. Every other joint type is stored as its
equivalent six-axis transform (see :func:`joint_axes_for`). Offsets (PhysicalOffsetFrame, and
3.x ``location``/``orientation``) use a body-fixed X-Y-Z rotation sequence.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from musclesolve.errors import InputError, ModelError
from musclesolve.model.functions import Constant, Function, LinearFunction

if TYPE_CHECKING:  # pragma: no cover
    from musclesolve.model import Model

__all__ = [
    "SUPPORTED_JOINTS",
    "Body",
    "Coordinate",
    "CoordinateCoupler",
    "Joint",
    "Kinematics",
    "Transform",
    "TransformAxis",
    "axis_rotation",
    "body_fixed_xyz",
    "joint_axes_for",
]

FloatArray = NDArray[np.float64]

SUPPORTED_JOINTS = (
    "CustomJoint",
    "PinJoint",
    "WeldJoint",
    "UniversalJoint",
    "BallJoint",
    "FreeJoint",
    "PlanarJoint",
    "SliderJoint",
)


def axis_rotation(axis: ArrayLike, angle: float) -> FloatArray:
    """Rotation matrix of ``angle`` [rad] about the unit ``axis`` (Rodrigues)."""
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def body_fixed_xyz(angles: ArrayLike) -> FloatArray:
    """R = Rx(θ₁)·Ry(θ₂)·Rz(θ₃): SimTK's BodyRotationSequence X-Y-Z (OpenSim orientations)."""
    t = np.asarray(angles, float)
    return (
        axis_rotation([1, 0, 0], t[0])
        @ axis_rotation([0, 1, 0], t[1])
        @ axis_rotation([0, 0, 1], t[2])
    )


@dataclass(frozen=True)
class Transform:
    """A rigid transform: x_parent = R · x_child + p.  R (3, 3), p (3,) [m]."""

    R: FloatArray = field(default_factory=lambda: np.eye(3))
    p: FloatArray = field(default_factory=lambda: np.zeros(3))

    @staticmethod
    def from_xyz(translation: ArrayLike, orientation: ArrayLike) -> Transform:
        """From a translation [m] and a body-fixed X-Y-Z orientation [rad]."""
        return Transform(body_fixed_xyz(orientation), np.asarray(translation, float).copy())

    def compose(self, other: Transform) -> Transform:
        """self · other."""
        return Transform(self.R @ other.R, self.p + self.R @ other.p)

    def inverse(self) -> Transform:
        return Transform(self.R.T, -self.R.T @ self.p)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Transform):
            return NotImplemented
        return bool(np.array_equal(self.R, other.R) and np.array_equal(self.p, other.p))

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class Body:
    """A rigid body: mass [kg], COM (3,) [m] in the body frame, inertia (3, 3) [kg·m²] about COM."""

    name: str
    mass: float
    mass_center: FloatArray
    inertia: FloatArray

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Body):
            return NotImplemented
        return (
            self.name == other.name
            and self.mass == other.mass
            and bool(np.array_equal(self.mass_center, other.mass_center))
            and bool(np.array_equal(self.inertia, other.inertia))
        )

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class TransformAxis:
    """One of a joint's six spatial-transform axes: s = function(q_coordinate)."""

    kind: str  # "rotation" | "translation"
    axis: FloatArray  # unit vector in the joint's parent frame F (rotations: as they rotate)
    coordinates: tuple[str, ...]
    function: Function

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TransformAxis):
            return NotImplemented
        return (
            self.kind == other.kind
            and bool(np.array_equal(self.axis, other.axis))
            and self.coordinates == other.coordinates
            and self.function == other.function
        )

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class Joint:
    """A joint between ``parent`` (a body or the ground) and ``child``.

    ``parent_offset`` places the joint frame F in the parent body frame, ``child_offset`` the
    joint frame M in the child body frame. ``axes`` is the equivalent spatial transform
    (rotation axes first, then translation axes; a weld has none).
    """

    name: str
    type: str
    parent: str
    child: str
    parent_offset: Transform
    child_offset: Transform
    coordinates: tuple[str, ...]
    axes: tuple[TransformAxis, ...]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Joint):
            return NotImplemented
        return (
            self.name == other.name
            and self.type == other.type
            and self.parent == other.parent
            and self.child == other.child
            and self.parent_offset == other.parent_offset
            and self.child_offset == other.child_offset
            and self.coordinates == other.coordinates
            and self.axes == other.axes
        )


@dataclass(frozen=True, eq=False)
class Coordinate:
    """A generalized coordinate: rad for rotational, m for translational, as is for coupled."""

    name: str
    joint: str
    motion_type: str  # "rotational" | "translational" | "coupled"
    default_value: float
    default_speed: float
    range: FloatArray
    clamped: bool
    locked: bool
    prescribed: bool = False

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Coordinate):
            return NotImplemented
        return (
            self.name == other.name
            and self.joint == other.joint
            and self.motion_type == other.motion_type
            and self.default_value == other.default_value
            and self.default_speed == other.default_speed
            and bool(np.array_equal(self.range, other.range))
            and self.clamped == other.clamped
            and self.locked == other.locked
            and self.prescribed == other.prescribed
        )


@dataclass(frozen=True)
class CoordinateCoupler:
    """CoordinateCouplerConstraint: q_dependent = scale_factor · function(q_independent)."""

    name: str
    dependent: str
    independent: tuple[str, ...]
    function: Function
    scale_factor: float = 1.0


def _rot_axis_ca(axis: FloatArray, s: Any) -> Any:
    """CasADi rotation matrix about a constant unit axis by the expression s."""
    a = axis / np.linalg.norm(axis)
    c = ca.cos(s)
    sn = ca.sin(s)
    # Exact forms for coordinate axes (as Simbody) avoid 0·sin terms.
    if np.array_equal(np.abs(a), [1.0, 0.0, 0.0]):
        g = a[0]
        return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -g * sn), ca.horzcat(0, g * sn, c))
    if np.array_equal(np.abs(a), [0.0, 1.0, 0.0]):
        g = a[1]
        return ca.vertcat(ca.horzcat(c, 0, g * sn), ca.horzcat(0, 1, 0), ca.horzcat(-g * sn, 0, c))
    if np.array_equal(np.abs(a), [0.0, 0.0, 1.0]):
        g = a[2]
        return ca.vertcat(ca.horzcat(c, -g * sn, 0), ca.horzcat(g * sn, c, 0), ca.horzcat(0, 0, 1))
    K = ca.DM([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    KK = ca.DM(K.full() @ K.full())
    return ca.DM.eye(3) + sn * K + (1 - c) * KK


def joint_axes_for(
    joint_type: str, coordinates: Sequence[str], where: str = ""
) -> tuple[TransformAxis, ...]:
    """The six-axis spatial transform equivalent to an OpenSim joint type.

    PinJoint: rotation about F's z. SliderJoint: translation along F's x. UniversalJoint:
    rotations about x then y. BallJoint, FreeJoint: body-fixed X-Y-Z rotations (OpenSim uses
    Euler-angle coordinates), FreeJoint then translations x, y, z in F. PlanarJoint: rotation
    about z, then translations x, y in F. WeldJoint: none.
    """
    ex, ey, ez = np.eye(3)
    ident = LinearFunction(1.0, 0.0)
    spec: dict[str, list[tuple[str, FloatArray]]] = {
        "WeldJoint": [],
        "PinJoint": [("rotation", ez)],
        "SliderJoint": [("translation", ex)],
        "UniversalJoint": [("rotation", ex), ("rotation", ey)],
        "BallJoint": [("rotation", ex), ("rotation", ey), ("rotation", ez)],
        "FreeJoint": [
            ("rotation", ex),
            ("rotation", ey),
            ("rotation", ez),
            ("translation", ex),
            ("translation", ey),
            ("translation", ez),
        ],
        "PlanarJoint": [("rotation", ez), ("translation", ex), ("translation", ey)],
    }
    if joint_type not in spec:
        raise ModelError(
            f"joint type {joint_type!r}{where} is not supported; supported: "
            + ", ".join(SUPPORTED_JOINTS)
        )
    kinds = spec[joint_type]
    if len(coordinates) != len(kinds):
        raise ModelError(
            f"{joint_type}{where} needs {len(kinds)} coordinates, found {len(coordinates)}: "
            f"{list(coordinates)}"
        )
    return tuple(
        TransformAxis(kind, axis.copy(), (c,), ident)
        for (kind, axis), c in zip(kinds, coordinates, strict=True)
    )


class Kinematics:
    """Forward kinematics of a model: its symbolic body transforms built once (and shared with
    the functions built from them), its CasADi functions on first use.

    Parameters
    ----------
    model
        A :class:`musclesolve.model.Model`.
    compile
        How :meth:`body_transforms` and :meth:`coupling_matrix` evaluate their functions
        (:mod:`musclesolve.model.compiled`): "auto" compiled from the cache when it has them
        (then no symbolic graph is built), else interpreted and compiled in the background,
        True compile now, False never. None: ``MUSCLESOLVE_COMPILE`` (default "auto"). The
        results are the same bit for bit.

    Attributes
    ----------
    fk : casadi.Function
        ``q (n_coords, 1) → (R_all (3, 3·n_bodies), p_all (3, n_bodies))``; body k (in
        ``model.body_names`` order) has R = R_all[:, 3k:3k+3] (body → ground, v_G = R·v_B) and
        origin p = p_all[:, k] in ground [m].
    """

    def __init__(self, model: Model, *, compile: bool | str | None = None) -> None:
        self.model = model
        self.compile = compile
        self.n_coords = len(model.coordinates)
        self._coord_index = {c.name: i for i, c in enumerate(model.coordinates)}
        # a model error surfaces here; the symbolic transforms are built on first use (none
        # when every function built from them is loaded compiled from the cache)
        self._check_tree()
        self._shared: tuple[Any, dict[str, tuple[Any, Any]]] | None = None
        self._fk: ca.Function | None = None
        self._coupling_fn: ca.Function | None = None
        self._numeric: dict[str, ca.Function] = {}

    def _check_tree(self) -> None:
        """The errors :meth:`symbolic` would raise, without building it."""
        seen = {self.model.ground_name}
        for j in self.model.joints:
            if j.parent not in seen:
                raise ModelError(
                    f"joint {j.name!r}: parent {j.parent!r} has no transform yet (joints must "
                    "form a tree rooted at the ground, parents before children)"
                )
            for ax in j.axes:
                if len(ax.coordinates) > 1:
                    raise ModelError(
                        f"joint {j.name!r}: a TransformAxis with several coordinates "
                        f"{list(ax.coordinates)} is not supported (one coordinate per axis)"
                    )
            seen.add(j.child)

    @property
    def body_names_with_transforms(self) -> frozenset[str]:
        """The bodies :meth:`symbolic` gives a transform (the ground and every joint's
        child), without building it."""
        return frozenset([self.model.ground_name, *(j.child for j in self.model.joints)])

    @property
    def fk(self) -> ca.Function:
        """The forward-kinematics function (see the class attributes), built on first use."""
        if self._fk is None:
            q, tr = self.shared_symbolic()
            names = self.model.body_names
            R_all = ca.horzcat(*[tr[b][0] for b in names]) if names else ca.SX(3, 0)
            p_all = ca.horzcat(*[tr[b][1] for b in names]) if names else ca.SX(3, 0)
            self._fk = ca.Function("fk", [q], [R_all, p_all], ["q"], ["R", "p"])
        return self._fk

    @property
    def _coupling(self) -> ca.Function:
        if self._coupling_fn is None:
            # its own symbol: the couplers only, not the body transforms (cheap to build)
            q = ca.SX.sym("q", self.n_coords)
            qe = self.enforce_couplers_symbolic(q)
            self._coupling_fn = ca.Function("coupling", [q], [ca.jacobian(qe, q)])
        return self._coupling_fn

    def _evaluator(self, name: str) -> ca.Function:
        """``fk`` or ``coupling`` as :attr:`compile` says: compiled from the cache without
        building it when the cache has it, else built (and compiled, or scheduled)."""
        f = self._numeric.get(name)
        if f is None:
            from musclesolve.model.compiled import (
                cached_library,
                compile_setting,
                maybe_compile,
                model_fingerprint,
            )

            if compile_setting(self.compile) is False:
                f = self.fk if name == "fk" else self._coupling
            else:
                fp = model_fingerprint(self.model, "Kinematics", name)
                f = cached_library(name, self.compile, fp)
                if f is None:
                    sym = self.fk if name == "fk" else self._coupling
                    f = maybe_compile(sym, self.compile, fingerprint=fp)
            self._numeric[name] = f
        return f

    # ------------------------------------------------------------------ symbolic
    def shared_symbolic(self) -> tuple[Any, dict[str, tuple[Any, Any]]]:
        """One symbolic coordinate column ``q`` (CasADi SX, (n_coords, 1)) and the body
        transforms :meth:`symbolic` of it, built once per :class:`Kinematics` (on first use)
        and shared by every function built from it (inverse dynamics, path geometry). Do not
        modify the returned dict."""
        if self._shared is None:
            q = ca.SX.sym("q", self.n_coords)
            self._shared = (q, self.symbolic(q))
        return self._shared

    def symbolic(self, q: Any) -> dict[str, tuple[Any, Any]]:
        """Body transforms in ground as CasADi expressions of the full coordinate column ``q``.

        Returns a dict body name → (R 3×3, p 3×1), including the ground (identity).
        """
        model = self.model
        out: dict[str, tuple[Any, Any]] = {model.ground_name: (ca.DM.eye(3), ca.DM.zeros(3, 1))}
        for j in model.joints:
            if j.parent not in out:
                raise ModelError(
                    f"joint {j.name!r}: parent {j.parent!r} has no transform yet (joints must "
                    "form a tree rooted at the ground, parents before children)"
                )
            R_P, p_P = out[j.parent]
            R_F = ca.mtimes(R_P, ca.DM(j.parent_offset.R))
            p_F = p_P + ca.mtimes(R_P, ca.DM(j.parent_offset.p))
            R_FM, p_FM = self.joint_transform_symbolic(j, q)
            R_M = ca.mtimes(R_F, R_FM)
            p_M = p_F + ca.mtimes(R_F, p_FM)
            R_B = ca.mtimes(R_M, ca.DM(j.child_offset.R.T))
            p_B = p_M - ca.mtimes(R_B, ca.DM(j.child_offset.p))
            out[j.child] = (R_B, p_B)
        return out

    def joint_transform_symbolic(self, joint: Joint, q: Any) -> tuple[Any, Any]:
        """X_FM(q) of one joint as CasADi (R 3×3, p 3×1)."""
        R: Any = ca.DM.eye(3)
        p: Any = ca.DM.zeros(3, 1)
        for ax in joint.axes:
            s = self._axis_value(ax, q, joint.name)
            if ax.kind == "rotation":
                if isinstance(s, (int, float)) and s == 0.0:
                    continue
                R = ca.mtimes(R, _rot_axis_ca(ax.axis, s))
            else:
                a = ax.axis / np.linalg.norm(ax.axis)
                p = p + s * ca.DM(a)
        return R, p

    def _axis_value(self, ax: TransformAxis, q: Any, joint: str) -> Any:
        if not ax.coordinates:
            if isinstance(ax.function, Constant) or ax.function.is_constant:
                return float(ax.function.f(0.0))
            return ax.function.casadi(ca.DM(0.0))
        if len(ax.coordinates) > 1:
            raise ModelError(
                f"joint {joint!r}: a TransformAxis with several coordinates "
                f"{list(ax.coordinates)} is not supported (one coordinate per axis)"
            )
        return ax.function.casadi(q[self._coord_index[ax.coordinates[0]]])

    def enforce_couplers_symbolic(self, q: Any) -> Any:
        """``q`` with each dependent coordinate replaced by scale · f(q_independent)."""
        parts = [q[i] for i in range(self.n_coords)]
        dependent = {c.dependent for c in self.model.couplers}
        for c in self.model.couplers:
            if len(c.independent) != 1:
                raise ModelError(
                    f"CoordinateCouplerConstraint {c.name!r}: {len(c.independent)} independent "
                    "coordinates; only one is supported"
                )
            if c.independent[0] in dependent:
                raise ModelError(
                    f"CoordinateCouplerConstraint {c.name!r}: independent coordinate "
                    f"{c.independent[0]!r} is itself dependent (chained couplers unsupported)"
                )
            x = q[self._coord_index[c.independent[0]]]
            parts[self._coord_index[c.dependent]] = c.scale_factor * c.function.casadi(x)
        return ca.vertcat(*parts) if parts else q

    # ------------------------------------------------------------------ numeric
    def _check_q(self, q: ArrayLike, name: str = "q", n_frames: int | None = None) -> FloatArray:
        """``q`` as (n_frames, n_coords) float64; an InputError naming the array, frame and
        coordinate for a wrong shape (or frame count, when given) or a non-finite value."""
        qa = np.asarray(q, dtype=np.float64)
        if qa.ndim == 1:
            qa = qa[None, :]
        if (
            qa.ndim != 2
            or qa.shape[1] != self.n_coords
            or (n_frames is not None and qa.shape[0] != n_frames)
        ):
            rows = "n_frames" if n_frames is None else str(n_frames)
            raise InputError(
                f"{name} must have shape ({rows}, {self.n_coords}) with columns "
                f"{list(self.model.coordinate_names)}; got {qa.shape}"
            )
        if not np.all(np.isfinite(qa)):
            bad = np.argwhere(~np.isfinite(qa))[0]
            raise InputError(
                f"{name} has a non-finite value at frame {bad[0]}, coordinate "
                f"{self.model.coordinate_names[bad[1]]!r}"
            )
        return qa

    def body_transforms(self, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Every body's rotation and origin in ground, all frames at once.

        Parameters
        ----------
        q : (n_frames, n_coords)
            Coordinates [rad or m], ``model.coordinate_names`` order.

        Returns
        -------
        R : (n_frames, n_bodies, 3, 3)
            Body → ground rotations (v_ground = R · v_body).
        p : (n_frames, n_bodies, 3)
            Body origins in ground [m].
        """
        qa = self._check_q(q)
        nf, nb = qa.shape[0], len(self.model.bodies)
        R_all, p_all = self._evaluator("fk").map(nf)(qa.T)
        R = np.asarray(R_all).reshape(3, nf, nb, 3).transpose(1, 2, 0, 3)
        p = np.asarray(p_all).reshape(3, nf, nb).transpose(1, 2, 0)
        return np.ascontiguousarray(R), np.ascontiguousarray(p)

    def coupling_matrix(self, q: ArrayLike) -> FloatArray:
        """C[:, j, i] = ∂q_j/∂q_i along the CoordinateCouplerConstraints, (n_frames, n, n).

        Identity on independent coordinates; the columns of dependent coordinates are zero.
        """
        from musclesolve.model.compiled import evaluate

        qa = self._check_q(q)
        # through CasADi's buffers: converting the mapped DM result with numpy.asarray costs
        # more than evaluating it (0.11 against 0.003 ms/frame on RajagopalLaiUhlrich2023)
        buffers: dict[Any, Any] = self.__dict__.setdefault("_coupling_buffers", {})
        (C,) = evaluate(self._evaluator("coupling"), qa.shape[0], qa, cache=buffers)
        return np.ascontiguousarray(C.reshape(qa.shape[0], self.n_coords, self.n_coords))
