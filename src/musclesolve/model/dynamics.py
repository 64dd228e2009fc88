"""Generalized inverse dynamics of a model: τ = M(q)·q̈ + C(q, q̇) − G(q) − Σ Jᵀ·F_ext.

Kane's method (the principle of virtual power), exactly equivalent to recursive Newton–Euler: with
each body's centre of mass c_b(q), angular velocity ω_b = J_ω,b(q)·u and the partial velocities
J_c,b = ∂c_b/∂q, J_ω,b = ∂ω_b/∂u,

    τ = Σ_b J_c,bᵀ · m_b (a_c,b − g) + J_ω,bᵀ · (I_b·α_b + ω_b × I_b·ω_b)
        − Σ_b (J_0,bᵀ · F_b + J_ω,bᵀ · M_b)

where a_c = c̈, α_b = vee(R̈_b R_bᵀ) (R_b the body's rotation, ω_b = vee(Ṙ_b R_bᵀ)), I_b the
inertia about the COM rotated to ground, g the model's gravity, and (F_b, M_b) the resultant
of the external loads on body b as a force and a moment about the ground origin, in ground
(a force F at a point P with a free torque T: M = P × F + T). J_0,b is the Jacobian of the
velocity of the point of body b at the ground origin, v_0 = ċ − ω × c. The result is the set
of generalized forces that the coordinates' actuators must supply — OpenSim's
``SimbodyMatterSubsystem::calcResidualForceIgnoringConstraints`` as its InverseDynamicsSolver
uses it: constraints (couplers, locks) are ignored, every coordinate (dependent ones included)
has its own q, u = q̇ and u̇ and gets its own generalized force. u = q̇ holds for the joints the
model reader supports (CustomJoint and the joints it maps to a SpatialTransform).

How it is computed (one CasADi SX function, built once per model): X(q) stacks every body's
rotation and COM; Ẋ = (∂X/∂q)·u and Ẍ = (∂Ẋ/∂q)·u + (∂X/∂q)·u̇ are forward-mode directional
derivatives; the virtual power P = Σ_b ċ_b*·(…) + ω_b*·(…) is linear in the virtual rates
Ẋ* = (∂X/∂q)·u*, so τ = (∂X/∂q)ᵀ·∂P/∂Ẋ* is one reverse-mode sweep — the recursive
Newton–Euler algorithm, derived by automatic differentiation, with no Jacobian matrix formed.
The function is evaluated for all frames with ``Function.map``, as compiled C when the
on-disk cache has it (:mod:`musclesolve.model.compiled`: ``compile="auto"``, the default).

**Forward dynamics with constraints** (:meth:`InverseDynamics.forward_dynamics`, what Simbody's
``realize(state, Stage::Acceleration)`` computes for an OpenSim model). The equations of motion
with the model's constraints enforced by Lagrange multipliers λ (Simbody's sign convention,
*Simbody theory manual* §"Constrained dynamics"; Featherstone 2008, §8.1):

    M(q)·u̇ + G(q)ᵀ·λ = Q − h(q, u)          h = τ(q, u, 0): Coriolis, centrifugal, gravity
    G(q)·u̇           = b(q, u)

M = ∂τ/∂u̇ is the mass matrix (exact: τ is linear in u̇), Q the applied generalized forces.
Each CoordinateCouplerConstraint is the holonomic constraint
φ(q) = q_dep − s·f(q_ind) = 0 (OpenSim's ``CoordinateCouplerConstraint``: Simbody's
``Constraint::CoordinateCoupler`` with the function s·f), so G = ∂φ/∂q and, differentiating
twice in time, b = −(∂(G·u)/∂q)·u = s·f″(q_ind)·u_ind². A locked coordinate is held by a
prescribed motion (q constant): the row G = e_i, b = 0. The constraint generalized forces are
−Gᵀλ. The KKT system is solved frame by frame in one batched LU (``numpy.linalg.solve``); it
is nonsingular when M is positive definite and the constraint rows independent (a
:class:`~musclesolve.errors.ModelError` otherwise).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError, ModelError

__all__ = [
    "BodyLoad",
    "ConstraintEquations",
    "ForwardDynamicsResult",
    "InverseDynamics",
    "constrained_accelerations",
    "generalized_force_labels",
    "tree_order",
]

FloatArray = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class BodyLoad:
    """An external load on one body, sampled at every frame.

    Attributes
    ----------
    body
        Body the load acts on.
    force
        (n_frames, 3) force [N] expressed in ``force_frame`` (None: no force).
    point
        (n_frames, 3) application point [m] expressed in ``point_frame`` (None: the body origin).
    torque
        (n_frames, 3) free torque [N·m] expressed in ``force_frame`` (None: no torque).
    force_frame, point_frame
        "ground" (the model's ground name) or a body name.
    name
        For messages.
    """

    body: str
    force: FloatArray | None = None
    point: FloatArray | None = None
    torque: FloatArray | None = None
    force_frame: str = "ground"
    point_frame: str = "ground"
    name: str = ""


def tree_order(model: Any) -> tuple[str, ...]:
    """Coordinate names in multibody-tree order (joints parent-first, each joint's coordinates).

    This is the order of OpenSim's ``getCoordinatesInMultibodyTreeOrder`` and of the columns of
    its inverse dynamics output for the models the reader produces (joints sorted level by
    level, as OpenSim 4's multibody graph).
    """
    out: list[str] = []
    for j in model.joints:
        for c in j.coordinates:
            if c not in out:
                out.append(c)
    for c in model.coordinate_names:  # coordinates of no joint (should not happen)
        if c not in out:
            out.append(c)
    return tuple(out)


def generalized_force_labels(model: Any) -> tuple[str, ...]:
    """OpenSim's column names: ``<coord>_moment`` for Rotational coordinates, else ``_force``."""
    types = {c.name: c.motion_type for c in model.coordinates}
    return tuple(
        f"{c}_moment" if types[c] == "rotational" else f"{c}_force" for c in tree_order(model)
    )


def _skew_vee(W: Any) -> Any:
    """ω from [ω]× (antisymmetric part, exact for a true skew matrix)."""
    return ca.vertcat(
        0.5 * (W[2, 1] - W[1, 2]), 0.5 * (W[0, 2] - W[2, 0]), 0.5 * (W[1, 0] - W[0, 1])
    )


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise a × b of (…, 3) arrays (faster than np.cross for small arrays)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


@dataclasses.dataclass(frozen=True)
class ForwardDynamicsResult:
    """Accelerations of a model from its applied forces, with its constraints enforced.

    Attributes
    ----------
    udot
        (n_frames, n_coords) generalized accelerations [rad/s², m/s²],
        ``model.coordinate_names`` order.
    multipliers
        (n_frames, n_constraints) Lagrange multipliers λ (in :attr:`constraint_names` order).
    constraint_forces
        (n_frames, n_coords) generalized forces the constraints apply, −Gᵀλ [N·m, N].
    constraint_names
        One per constraint row: the CoordinateCouplerConstraints' names, then
        ``<coordinate>_locked`` for each locked coordinate.
    """

    udot: FloatArray
    multipliers: FloatArray
    constraint_forces: FloatArray
    constraint_names: tuple[str, ...]


class ConstraintEquations:
    """The model's constraints at the acceleration level, G(q)·u̇ = b(q, u), vectorized.

    Rows: every enforced CoordinateCouplerConstraint, φ = q_dep − s·f(q_ind) (G = ∂φ/∂q,
    b = −(∂(G·u)/∂q)·u), then every locked coordinate (G = e_i, b = 0). Disabled constraints
    are dropped by the model reader; constraint types it does not implement raise a
    :class:`~musclesolve.errors.ModelError` there (naming them).

    Parameters
    ----------
    model
        A :class:`musclesolve.model.Model`.

    Raises
    ------
    ModelError
        A coupler with more than one independent coordinate; a prescribed coordinate (its
        motion is a function of time, which forward dynamics here does not take).
    """

    def __init__(self, model: Any) -> None:
        names = tuple(model.coordinate_names)
        index = {c: i for i, c in enumerate(names)}
        presc = [c.name for c in model.coordinates if getattr(c, "prescribed", False)]
        if presc:
            raise ModelError(
                f"model {model.name!r}: prescribed coordinates {', '.join(presc)}: forward "
                "dynamics with prescribed motion is not implemented (supported constraints: "
                "CoordinateCouplerConstraint, locked coordinates)"
            )
        self.n = len(names)
        q = ca.SX.sym("q", self.n)
        u = ca.SX.sym("u", self.n)
        rows: list[Any] = []
        labels: list[str] = []
        for c in model.couplers:
            if len(c.independent) != 1:
                raise ModelError(
                    f"CoordinateCouplerConstraint {c.name!r}: {len(c.independent)} independent "
                    "coordinates; forward dynamics supports one"
                )
            x = q[index[c.independent[0]]]
            rows.append(q[index[c.dependent]] - c.scale_factor * c.function.casadi(x))
            labels.append(c.name)
        phi = ca.vertcat(*rows) if rows else ca.SX(0, 1)
        G = ca.jacobian(phi, q)
        b = -ca.jtimes(ca.mtimes(G, u), q, u)
        locked = [index[c.name] for c in model.coordinates if c.locked]
        self._locked = tuple(locked)
        labels += [f"{names[i]}_locked" for i in locked]
        #: One name per constraint row (couplers, then locked coordinates).
        self.names: tuple[str, ...] = tuple(labels)
        self._n_couplers = len(rows)
        self._fn = ca.Function(
            "constraint_equations", [q, u], [ca.densify(G), ca.densify(b)], ["q", "u"], ["G", "b"]
        )
        self._maps: dict[tuple[int, int], tuple[ca.Function, ca.Function]] = {}

    @property
    def n_constraints(self) -> int:
        """Number of constraint rows."""
        return len(self.names)

    def evaluate(self, q: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        """G (n_frames, n_constraints, n_coords) and b (n_frames, n_constraints) at (q, u)."""
        from musclesolve.model.compiled import evaluate

        nf = q.shape[0]
        nc, m = self._n_couplers, self.n_constraints
        G = np.zeros((nf, m, self.n))
        b = np.zeros((nf, m))
        if nc and nf:
            Gc, bc = evaluate(self._fn, nf, q, u, cache=self._maps)
            G[:, :nc] = Gc.reshape(nf, nc, self.n)
            b[:, :nc] = bc.reshape(nf, nc)
        for k, i in enumerate(self._locked):
            G[:, nc + k, i] = 1.0
        return G, b


def constrained_accelerations(
    M: npt.ArrayLike, f: npt.ArrayLike, G: npt.ArrayLike, b: npt.ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Solve M·u̇ + Gᵀ·λ = f, G·u̇ = b for every frame.

    Parameters
    ----------
    M
        (n_frames, n, n) mass matrices (symmetric positive definite).
    f
        (n_frames, n) applied minus bias generalized forces, Q − h.
    G, b
        (n_frames, m, n) constraint Jacobians and (n_frames, m) acceleration-level right-hand
        sides (m may be 0).

    Returns
    -------
    (u̇ (n_frames, n), λ (n_frames, m)).

    Raises
    ------
    ModelError
        A singular system at some frame (dependent constraint rows, a massless subtree).
    """
    Ma = np.asarray(M, dtype=np.float64)
    fa = np.asarray(f, dtype=np.float64)
    Ga = np.asarray(G, dtype=np.float64)
    ba = np.asarray(b, dtype=np.float64)
    nf, n = fa.shape
    m = Ga.shape[1]
    K = np.zeros((nf, n + m, n + m))
    K[:, :n, :n] = Ma
    K[:, :n, n:] = Ga.transpose(0, 2, 1)
    K[:, n:, :n] = Ga
    rhs = np.concatenate([fa, ba], axis=1)
    try:
        x = np.linalg.solve(K, rhs[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError as exc:
        bad = [i for i in range(nf) if np.linalg.matrix_rank(K[i]) < n + m]
        raise ModelError(
            f"forward dynamics: the constrained equations of motion are singular at frame(s) "
            f"{bad[:10]} (redundant constraints or a body without mass)"
        ) from exc
    return np.ascontiguousarray(x[:, :n]), np.ascontiguousarray(x[:, n:])


class InverseDynamics:
    """Generalized inverse dynamics of a model, vectorized over frames.

    Parameters
    ----------
    model
        A :class:`musclesolve.model.Model` (from :func:`musclesolve.io.osim.read_osim`).
    kinematics
        Its :class:`musclesolve.model.skeleton.Kinematics` (built if not given).
    compile
        Evaluate the CasADi functions as compiled C (:mod:`musclesolve.model.compiled`, cached
        on disk): "auto" from the cache when it has them (else interpreted, and compiled in the
        background for the next runs), True compile now (seconds to minutes the first time),
        False never. None: the environment variable ``MUSCLESOLVE_COMPILE`` (default "auto").
        The results are the same bit for bit.
    hdot
        ``"simbody"`` (default): the bias accelerations of CustomJoints as Simbody computes
        them, so the results are OpenSim's (see :meth:`_simbody_hdot_terms`; it differs from
        the exact dynamics only where several rotations of one joint follow one coordinate,
        e.g. RajagopalLaiUhlrich2023's knees: up to 1.1 N·m / 1.0 N at the pelvis in its
        running trial); ``"exact"``: the exact derivative of the joint kinematics.

    Attributes
    ----------
    function : casadi.Function
        ``inverse_dynamics(q, u, udot, W) → τ`` for one frame: q, u, udot (n_coords, 1) in
        ``model.coordinate_names`` order, W (6, n_bodies) the external force [N] (rows 0–2) and
        moment about the ground origin [N·m] (rows 3–5), in ground, on each body of
        :attr:`body_names` (the model's bodies, ground excluded).

    Notes
    -----
    ``q``, ``u``, ``udot`` are (n_frames, n_coords) in ``model.coordinate_names`` order; the
    result is in the same order (see :func:`tree_order` for OpenSim's column order).
    """

    _UNSUPPORTED = (
        "BallJoint",
        "FreeJoint",
        "EllipsoidJoint",
        "GimbalJoint",
        "ScapulothoracicJoint",
    )

    def __init__(
        self,
        model: Any,
        kinematics: Any | None = None,
        *,
        compile: bool | str | None = None,
        hdot: str = "simbody",
    ) -> None:
        from musclesolve.model.compiled import compile_setting
        from musclesolve.model.skeleton import Kinematics

        for j in model.joints:
            if j.type in self._UNSUPPORTED:
                raise ModelError(
                    f"joint {j.name!r} ({j.type}): its generalized speeds are not the coordinate "
                    "derivatives in Simbody; supported: CustomJoint, PinJoint, SliderJoint, "
                    "UniversalJoint, PlanarJoint, WeldJoint"
                )
        if hdot not in ("simbody", "exact"):
            raise InputError(f"hdot must be 'simbody' or 'exact', got {hdot!r}")
        self.hdot = hdot
        self.model = model
        self.kin = kinematics if kinematics is not None else Kinematics(model, compile=compile)
        self.n = len(model.coordinates)
        self.coordinate_names: tuple[str, ...] = tuple(model.coordinate_names)
        self.ground = model.ground_name
        self.compile = compile_setting(compile)
        #: Bodies that can carry loads, in ``model.body_names`` order (ground excluded).
        have = self.kin.body_names_with_transforms
        self.body_names: tuple[str, ...] = tuple(
            b for b in model.body_names if b != self.ground and b in have
        )
        self._body_index = {b: k for k, b in enumerate(self.body_names)}
        self._maps: dict[tuple[int, int], tuple[ca.Function, ca.Function]] = {}
        self._jac_fns: dict[tuple[str, ...], ca.Function] = {}
        self._fk_fn: ca.Function | None = None
        self._mass_fn: ca.Function | None = None
        self._bias_fn: ca.Function | None = None
        self._constraints: ConstraintEquations | None = None
        self._sx: ca.Function | None = None
        self._function: ca.Function | None = None
        # the symbolic graph (the body transforms, the functions) is built on first use, and not
        # at all when the functions a caller uses are loaded compiled from the cache

    @property
    def _q(self) -> Any:
        return self.kin.shared_symbolic()[0]

    @property
    def _tr(self) -> dict[str, tuple[Any, Any]]:
        return self.kin.shared_symbolic()[1]

    @property
    def _sx_function(self) -> ca.Function:
        """The symbolic ``inverse_dynamics`` (for derivatives), built on first use."""
        if self._sx is None:
            self._sx = self._build()
        return self._sx

    @property
    def function(self) -> ca.Function:
        """``inverse_dynamics`` (see the class attributes): compiled from the cache when it
        has it (no symbolic graph built), else built and compiled as :attr:`compile` says."""
        if self._function is None:
            f = self._cached("inverse_dynamics")
            self._function = f if f is not None else self._maybe_compile(self._sx_function)
        return self._function

    # -------------------------------------------------------------------- building
    def _fingerprint(self, name: str, *options: Any) -> str | None:
        from musclesolve.model.compiled import model_fingerprint

        return model_fingerprint(self.model, "InverseDynamics", self.hdot, name, *options)

    def _cached(self, name: str, *options: Any) -> ca.Function | None:
        """The compiled function ``name`` from the cache without building it
        (:func:`~musclesolve.model.compiled.cached_library`), or None."""
        if self.compile is False:
            return None
        from musclesolve.model.compiled import cached_library

        return cached_library(name, self.compile, self._fingerprint(name, *options))

    def _maybe_compile(self, f: ca.Function, *options: Any) -> ca.Function:
        """``f`` compiled as :attr:`compile` says, its cache key the model's content, this
        class's options and ``options`` (what else shapes ``f``)."""
        if self.compile is False:
            return f
        from musclesolve.model.compiled import maybe_compile

        fp = self._fingerprint(f.name(), *options)
        return maybe_compile(f, self.compile, fingerprint=fp)

    def _stack(self, bodies: Sequence[str]) -> tuple[Any, list[tuple[Any, Any]]]:
        """X(q): each body's rotation (9, column-major) and COM (3), and (R, c) per body."""
        parts, where = [], []
        for b in bodies:
            body = self.model.bodies[self.model.body_index(b)]
            R, p = self._tr[b]
            c = p + ca.mtimes(R, ca.DM(np.asarray(body.mass_center, dtype=np.float64)))
            parts += [ca.reshape(R, 9, 1), c]
            where.append((R, c))
        return (ca.vertcat(*parts) if parts else ca.SX(0, 1)), where

    def _build(self) -> ca.Function:
        q = self._q
        n, nb = self.n, len(self.body_names)
        u = ca.SX.sym("u", self.n)
        a = ca.SX.sym("udot", self.n)
        W = ca.SX.sym("W", 6, nb)
        X, where = self._stack(self.body_names)
        Xd = ca.jtimes(X, q, u)  # Ẋ = ∂X/∂q·u
        Xdd = ca.jtimes(Xd, q, u) + ca.jtimes(X, q, a)  # Ẍ
        Y = ca.SX.sym("Xstar", X.shape[0])  # virtual rates Ẋ* = ∂X/∂q·u*
        g = ca.DM(np.asarray(self.model.gravity, dtype=np.float64).reshape(3, 1))
        power: Any = ca.SX(0)
        extra = self._simbody_hdot_terms(u) if self.hdot == "simbody" else {}
        for k, b in enumerate(self.body_names):
            body = self.model.bodies[self.model.body_index(b)]
            R, c = where[k]
            s = 12 * k
            Rd = ca.reshape(Xd[s : s + 9], 3, 3)
            Rdd = ca.reshape(Xdd[s : s + 9], 3, 3)
            Rs = ca.reshape(Y[s : s + 9], 3, 3)
            cs = Y[s + 9 : s + 12]
            ws = _skew_vee(ca.mtimes(Rs, R.T))  # ω* (linear in the virtual rates)
            # external loads: v0* = ċ* − ω* × c (the body point at the ground origin)
            power = power - ca.dot(cs - ca.cross(ws, c), W[0:3, k]) - ca.dot(ws, W[3:6, k])
            m = float(body.mass)
            I_loc = np.asarray(body.inertia, dtype=np.float64)
            if m == 0.0 and not np.any(I_loc):
                continue
            w = _skew_vee(ca.mtimes(Rd, R.T))
            alpha = _skew_vee(ca.mtimes(Rdd, R.T))  # antisymmetric part of R̈Rᵀ is [α]×
            ac = Xdd[s + 9 : s + 12]
            for d_alpha, p_m in extra.get(b, ()):  # Simbody's FunctionBased Ḣ (see above)
                alpha = alpha + d_alpha
                ac = ac + ca.cross(d_alpha, c - p_m)
            Ig = ca.mtimes(ca.mtimes(R, ca.DM(I_loc)), R.T)
            M = ca.mtimes(Ig, alpha) + ca.cross(w, ca.mtimes(Ig, w))
            power = power + ca.dot(cs, m * (ac - g)) + ca.dot(ws, M)
        lam = ca.gradient(power, Y) if X.shape[0] else ca.SX(0, 1)
        tau = ca.jtimes(X, q, lam, True) if X.shape[0] else ca.SX.zeros(n, 1)  # (∂X/∂q)ᵀ·λ
        # no ca.cse: it took 0.3 s of a Rajagopal model's 0.7 s build for 13 % fewer
        # instructions (the values are the same: it only merges equal subexpressions)
        tau = ca.densify(tau)
        return ca.Function(
            "inverse_dynamics", [q, u, a, W], [tau], ["q", "u", "udot", "W"], ["tau"]
        )

    def _simbody_hdot_terms(self, u: Any) -> dict[str, list[tuple[Any, Any]]]:
        """Per body, the extra angular accelerations (in ground) that Simbody's
        ``MobilizedBody::FunctionBased`` adds for the CustomJoints above it, with the joint
        point they act about: {body: [(Δα, p_M), …]}.

        Simbody (Simbody/src/MobilizedBodyImpl.h, ``FunctionBasedImpl::CacheInfo::buildHdot``)
        computes the rate of the rotation-axis matrix W = [a₁, R₁a₂, R₂a₃] (R₁ = rot(a₁, θ₀),
        R₂ = R₁·rot(a₂, θ₁), θᵢ the rotation functions of the joint's mobilities u) as
        Ẇ = [0, ω₁ × R₁a₂, ω₂ × R₂a₃] with ω₁ the joint's angular velocity from its first
        mobility alone and ω₂ that from all mobilities but the third. The exact rates use the
        angular velocities of the intermediate frames instead, ω₁ᵉ = a₁θ̇₀ and
        ω₂ᵉ = a₁θ̇₀ + R₁a₂θ̇₁. The two agree when each rotation has its own mobility (hips,
        pelvis …) but not when several rotations follow one coordinate — the coupled
        rotations of RajagopalLaiUhlrich2023's ``walker_knee`` (polynomials of knee_angle):
        there OpenSim's bias accelerations, and so its inverse dynamics, static optimisation
        targets and joint reactions, carry the extra relative angular acceleration
        Δα = (ω₁ − ω₁ᵉ) × R₁a₂·θ̇₁ + (ω₂ − ω₂ᵉ) × R₂a₃·θ̇₂ (in the joint's parent frame F) of
        the child about the joint point M. ``hdot="exact"`` leaves it out.

        The joint's mobilities are its coordinates in order of first appearance on its axes
        (OpenSim's CustomJoint orders them so); the rotation axes are taken in file order.
        """
        model = self.model
        out: dict[str, list[tuple[Any, Any]]] = {model.ground_name: []}
        ci = {c: i for i, c in enumerate(self.coordinate_names)}
        q = self._q
        for j in model.joints:
            terms = list(out.get(j.parent, []))
            rots = [ax for ax in j.axes if ax.kind == "rotation"]
            if j.type == "CustomJoint" and len(rots) >= 2:
                mob: list[str] = []
                for ax in j.axes:
                    for c in ax.coordinates:
                        if c not in mob:
                            mob.append(c)
                th = [self.kin._axis_value(ax, q, j.name) for ax in rots]
                th = [ca.SX(t) if isinstance(t, (int, float)) else t for t in th]
                # ∂θᵢ/∂q_m·u_m per mobility m
                parts = [[ca.jtimes(t, q[ci[m]], u[ci[m]]) for m in mob] for t in th]
                rate = [sum(pm, ca.SX(0)) for pm in parts]
                axes = [ca.DM(np.asarray(ax.axis, float) / np.linalg.norm(ax.axis)) for ax in rots]
                R1 = _rot_axis_ca_dyn(rots[0].axis, th[0])
                w = [axes[0], ca.mtimes(R1, axes[1])]
                if len(rots) > 2:
                    R2 = ca.mtimes(R1, _rot_axis_ca_dyn(rots[1].axis, th[1]))
                    w.append(ca.mtimes(R2, axes[2]))

                all_m = list(range(len(mob)))
                d = ca.cross(_omega(w, parts, all_m[:1]) - axes[0] * rate[0], w[1] * rate[1])
                if len(rots) > 2:
                    w2e = axes[0] * rate[0] + w[1] * rate[1]
                    w2 = _omega(w, parts, [m for m in all_m if m != 2])
                    d = d + ca.cross(w2 - w2e, w[2] * rate[2])
                R_P, _ = self._tr[j.parent]
                R_F = ca.mtimes(R_P, ca.DM(j.parent_offset.R))
                R_B, p_B = self._tr[j.child]
                p_M = p_B + ca.mtimes(R_B, ca.DM(j.child_offset.p))
                d_g = ca.simplify(ca.mtimes(R_F, d))
                if not (d_g.is_constant() and float(ca.norm_inf(ca.DM(d_g))) == 0.0):
                    terms.append((d_g, p_M))
            out[j.child] = terms
        return out

    def _jacobian_function(self, bodies: tuple[str, ...]) -> ca.Function:
        """``load_jacobians(q) → (J0 (3·n_b, n), Jw (3·n_b, n), R (3, 3·n_b), p (3, n_b))`` for
        ``bodies``."""
        if bodies not in self._jac_fns:
            hit = self._cached("load_jacobians", bodies)
            if hit is not None:
                self._jac_fns[bodies] = hit
                return hit
            q = self._q
            us = ca.SX.sym("ustar", self.n)
            X, where = self._stack(bodies)
            Y = ca.jtimes(X, q, us)
            v0, ws = [], []
            for k, (R, c) in enumerate(where):
                s = 12 * k
                w = _skew_vee(ca.mtimes(ca.reshape(Y[s : s + 9], 3, 3), R.T))
                v0.append(Y[s + 9 : s + 12] - ca.cross(w, c))
                ws.append(w)
            nb = len(bodies)
            J0 = ca.jacobian(ca.vertcat(*v0), us) if nb else ca.SX(0, self.n)
            Jw = ca.jacobian(ca.vertcat(*ws), us) if nb else ca.SX(0, self.n)
            Rs = [self._tr[b][0] for b in bodies]
            ps = [self._tr[b][1] for b in bodies]
            R_all = ca.horzcat(*Rs) if nb else ca.SX(3, 0)
            p_all = ca.horzcat(*ps) if nb else ca.SX(3, 0)
            f = ca.Function(
                "load_jacobians",
                [q],
                [ca.cse(ca.densify(J0)), ca.cse(ca.densify(Jw)), R_all, p_all],
                ["q"],
                ["J0", "Jw", "R", "p"],
            )
            self._jac_fns[bodies] = self._maybe_compile(f, bodies)
        return self._jac_fns[bodies]

    def _transforms(self, qa: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Rotations (n_frames, n_b, 3, 3) and origins (n_frames, n_b, 3) of :attr:`body_names`."""
        if self._fk_fn is None:
            self._fk_fn = self._cached("body_transforms")
        if self._fk_fn is None:
            Rs = [self._tr[b][0] for b in self.body_names]
            ps = [self._tr[b][1] for b in self.body_names]
            nb = len(self.body_names)
            f = ca.Function(
                "body_transforms",
                [self._q],
                [ca.horzcat(*Rs) if nb else ca.SX(3, 0), ca.horzcat(*ps) if nb else ca.SX(3, 0)],
            )
            self._fk_fn = self._maybe_compile(f)
        nf = qa.shape[0]
        R_all, p_all = self._eval(self._fk_fn, nf, qa)
        return self._unpack_transforms(R_all, p_all, nf, len(self.body_names))

    def _unpack_transforms(
        self, R_all: FloatArray, p_all: FloatArray, nf: int, nb: int
    ) -> tuple[FloatArray, FloatArray]:
        R = R_all.reshape(nf, 3, nb, 3).transpose(0, 2, 1, 3)
        p = p_all.reshape(nf, 3, nb).transpose(0, 2, 1)
        return R, p

    def _eval(self, f: ca.Function, nf: int, *args: Any) -> tuple[FloatArray, ...]:
        from musclesolve.model.compiled import evaluate

        return evaluate(f, nf, *args, cache=self._maps)

    # -------------------------------------------------------------------- evaluation
    def _check(self, x: npt.ArrayLike, name: str) -> FloatArray:
        return self.kin._check_q(x, name)

    def _check_frame(self, name: str, what: str) -> None:
        if name != self.ground and name not in self._body_index:
            raise InputError(
                f"{what}: {name!r} is not a body of model {self.model.name!r}; bodies are: "
                f"{', '.join(self.model.body_names)} (or {self.ground!r})"
            )

    def _load_array(self, ld: BodyLoad, nm: str, v: Any, nf: int) -> FloatArray | None:
        if v is None:
            return None
        va = np.asarray(v, dtype=np.float64)
        if va.shape != (nf, 3):
            raise InputError(
                f"external load {ld.name or ld.body!r}: {nm} has shape {va.shape}, "
                f"expected ({nf}, 3)"
            )
        if not np.all(np.isfinite(va)):
            i = int(np.argwhere(~np.isfinite(va))[0][0])
            raise InputError(f"external load {ld.name or ld.body!r}: non-finite {nm} at frame {i}")
        return va

    def body_wrenches(
        self,
        q: npt.ArrayLike,
        loads: Sequence[BodyLoad],
        transforms: tuple[FloatArray, FloatArray] | None = None,
        *,
        bodies: Sequence[str] | None = None,
    ) -> FloatArray:
        """The loads' resultants on each body: W (n_frames, n_bodies, 6), force [N] then moment
        about the ground origin [N·m], in ground, for ``bodies`` (default :attr:`body_names`;
        every body and frame the loads use must be among them).

        A force F at a point P with a free torque T gives (F, P × F + T); P defaults to the
        body origin. Loads on the ground are ignored. ``transforms``: the bodies' rotations
        and origins of ``bodies`` (as :meth:`load_jacobians` returns them with
        ``transforms=True``), computed when needed and not given.
        """
        qa = self._check(q, "q")
        names = self.body_names if bodies is None else tuple(bodies)
        index = {b: k for k, b in enumerate(names)}
        nf, nb = qa.shape[0], len(names)
        W = np.zeros((nf, nb, 6))
        checked: list[tuple[BodyLoad, FloatArray | None, FloatArray | None, FloatArray | None]]
        checked = []
        for k, ld in enumerate(loads):
            what = f"external load {ld.name or k} on {ld.body!r}"
            self._check_frame(ld.body, what)
            self._check_frame(ld.force_frame, what)
            if ld.point is not None:
                self._check_frame(ld.point_frame, what)
            checked.append(
                (
                    ld,
                    self._load_array(ld, "force", ld.force, nf),
                    self._load_array(ld, "point", ld.point, nf),
                    self._load_array(ld, "torque", ld.torque, nf),
                )
            )
        frames = {ld.body for ld, F, P, T in checked if ld.body != self.ground}
        frames |= {ld.force_frame for ld, F, P, T in checked if F is not None or T is not None}
        frames |= {ld.point_frame for ld, F, P, T in checked if P is not None}
        frames.discard(self.ground)
        missing = sorted(frames - set(names))
        if missing:
            raise InputError(f"body_wrenches: loads use bodies {missing} not in {list(names)}")
        if frames:
            if transforms is not None:
                Rb, pb = transforms
            elif bodies is None:
                Rb, pb = self._transforms(qa)
            else:
                _, _, Rb, pb = self.load_jacobians(qa, bodies=names, transforms=True)
        for ld, F, P, T in checked:
            if ld.body == self.ground:
                continue  # a load on the ground does nothing
            k = index[ld.body]
            if ld.force_frame != self.ground and (F is not None or T is not None):
                Rf = Rb[:, index[ld.force_frame]]
                F = None if F is None else np.einsum("fij,fj->fi", Rf, F)
                T = None if T is None else np.einsum("fij,fj->fi", Rf, T)
            if F is not None:
                if P is None:
                    Pg = pb[:, k]
                elif ld.point_frame == self.ground:
                    Pg = P
                else:
                    j = index[ld.point_frame]
                    Pg = pb[:, j] + np.einsum("fij,fj->fi", Rb[:, j], P)
                W[:, k, 0:3] += F
                W[:, k, 3:6] += _cross(Pg, F)
            if T is not None:
                W[:, k, 3:6] += T
        return W

    def generalized_forces(
        self,
        q: npt.ArrayLike,
        u: npt.ArrayLike,
        udot: npt.ArrayLike,
        loads: Sequence[BodyLoad] = (),
        *,
        model_forces: bool = True,
        exclude_forces: Sequence[str] = (),
    ) -> FloatArray:
        """Generalized forces τ for every frame.

        The model's passive forces (``model.forces``: ligaments, coordinate limit forces,
        springs, bushings, contacts) act as OpenSim's InverseDynamicsSolver applies every
        enabled force: τ = M·u̇ + C − G − Q_ext − Q_passive (:mod:`musclesolve.model.model_forces`).

        Parameters
        ----------
        q, u, udot
            (n_frames, n_coords) coordinates [rad, m], speeds [/s] and accelerations [/s²].
        loads
            External loads (:class:`BodyLoad`), each with (n_frames, 3) arrays.
        model_forces
            False leaves the model's passive forces out.
        exclude_forces
            Names of passive forces to leave out (an InverseDynamicsTool's
            ``forces_to_exclude``).

        Returns
        -------
        (n_frames, n_coords) generalized forces [N·m for rotations, N for translations], in
        ``model.coordinate_names`` order.
        """
        qa, ua, aa = self._check(q, "q"), self._check(u, "u"), self._check(udot, "udot")
        nf = qa.shape[0]
        if ua.shape[0] != nf or aa.shape[0] != nf:
            raise InputError(f"q, u, udot have {nf}, {ua.shape[0]}, {aa.shape[0]} frames")
        W = self.body_wrenches(qa, loads)
        if nf == 0:
            return np.zeros((0, self.n))
        (tau,) = self._eval(self.function, nf, qa, ua, aa, W)  # W: (n_frames, n_b, 6) = 6×n_b
        passive: tuple[Any, ...] = tuple(getattr(self.model, "forces", ()))
        if model_forces and passive:
            tau = tau - self.model_force_evaluator(exclude_forces).evaluate(qa, ua).generalized
        return tau

    def model_force_evaluator(self, exclude: Sequence[str] = ()) -> Any:
        """The :class:`~musclesolve.model.model_forces.ModelForceEvaluator` of the model's
        passive forces without ``exclude`` (built once per set of exclusions)."""
        from musclesolve.model.model_forces import ModelForceEvaluator

        key = tuple(sorted(set(exclude)))
        cache = self.__dict__.setdefault("_force_evaluators", {})
        if key not in cache:
            cache[key] = ModelForceEvaluator(self.model, self, exclude=key)
        return cache[key]

    def bias_acceleration_terms(
        self, q: npt.ArrayLike, u: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """What Simbody adds to each body's bias acceleration beyond the exact joint kinematics
        (``hdot="simbody"``, see :meth:`_simbody_hdot_terms`), for :attr:`body_names`:
        Δα (n_frames, n_bodies, 3) [rad/s²] and the acceleration it gives the body origin,
        Δa_o = Σ Δα × (o_b − p_M) (n_frames, n_bodies, 3) [m/s²], in ground. Zeros with
        ``hdot="exact"``.

        A body's acceleration as Simbody computes it is then a = J·u̇ + J̇·u + Δa (with the
        same J of the kinematics): the accelerations the inverse and forward dynamics use, and
        those OpenSim's JointReaction reads.
        """
        qa = self._check(q, "q")
        nf = qa.shape[0]
        ua = self.kin._check_q(u, "u", nf)
        nb = len(self.body_names)
        if self.hdot == "exact" or nf == 0 or nb == 0:
            return np.zeros((nf, nb, 3)), np.zeros((nf, nb, 3))
        if self._bias_fn is None:
            self._bias_fn = self._cached("simbody_bias_terms")
        if self._bias_fn is None:
            us = ca.SX.sym("u", self.n)
            extra = self._simbody_hdot_terms(us)
            da, do = [], []
            for b in self.body_names:
                _, o = self._tr[b]
                terms = extra.get(b, ())
                da.append(sum((d for d, _ in terms), ca.SX.zeros(3, 1)))
                do.append(sum((ca.cross(d, o - pm) for d, pm in terms), ca.SX.zeros(3, 1)))
            f = ca.Function(
                "simbody_bias_terms",
                [self._q, us],
                [ca.densify(ca.horzcat(*da)), ca.densify(ca.horzcat(*do))],
            )
            self._bias_fn = self._maybe_compile(f)
        d_alpha, d_origin = self._eval(self._bias_fn, nf, qa, ua)  # (nf, 3, nb); (nf, 3) if nb = 1
        return (
            d_alpha.reshape(nf, 3, nb).transpose(0, 2, 1).copy(),
            d_origin.reshape(nf, 3, nb).transpose(0, 2, 1).copy(),
        )

    def _mass_function(self) -> ca.Function:
        """``mass_and_bias(q, u) → (M, h)``: M = ∂τ/∂u̇ (exact, τ is linear in u̇) and
        h = τ(q, u, 0) without external loads."""
        if self._mass_fn is None:
            self._mass_fn = self._cached("mass_and_bias")
        if self._mass_fn is None:
            q = self._q
            u = ca.SX.sym("u", self.n)
            a = ca.SX.sym("udot", self.n)
            W = ca.SX.zeros(6, len(self.body_names))
            tau = self._sx_function(q, u, a, W)
            M = ca.jacobian(tau, a)
            h = ca.substitute(tau, a, ca.SX.zeros(self.n))
            f = ca.Function("mass_and_bias", [q, u], [ca.cse(ca.densify(M)), ca.cse(ca.densify(h))])
            self._mass_fn = self._maybe_compile(f)
        return self._mass_fn

    def mass_matrix(self, q: npt.ArrayLike) -> FloatArray:
        """M(q) (n_frames, n_coords, n_coords) [kg·m², kg·m, kg], ``model.coordinate_names``
        order: τ = M·u̇ + h(q, u) (constraints ignored, as the inverse dynamics)."""
        qa = self._check(q, "q")
        M, _ = self._eval(self._mass_function(), qa.shape[0], qa, np.zeros_like(qa))
        return M.reshape(qa.shape[0], self.n, self.n)

    def forward_dynamics(
        self,
        q: npt.ArrayLike,
        u: npt.ArrayLike,
        applied: npt.ArrayLike | None = None,
        loads: Sequence[BodyLoad] = (),
    ) -> ForwardDynamicsResult:
        """Accelerations from forces, with the model's constraints (Simbody's
        ``realizeAcceleration``): M·u̇ + Gᵀλ = Q + Q_loads − h, G·u̇ = b (module docstring).

        Parameters
        ----------
        q, u
            (n_frames, n_coords) coordinates [rad, m] and speeds.
        applied
            (n_frames, n_coords) applied generalized forces Q [N·m, N] (actuators, muscles'
            −T·∂L/∂q …); None: none.
        loads
            External loads (:class:`BodyLoad`), applied as their generalized forces.

        Raises
        ------
        ModelError
            As :class:`ConstraintEquations` and :func:`constrained_accelerations`.
        """
        qa = self._check(q, "q")
        nf = qa.shape[0]
        ua = self.kin._check_q(u, "u", nf)
        Q = np.zeros((nf, self.n)) if applied is None else self.kin._check_q(applied, "applied", nf)
        if loads:
            Q = Q + self.applied_generalized_forces(qa, loads)
        if self._constraints is None:
            self._constraints = ConstraintEquations(self.model)
        cons = self._constraints
        if nf == 0:
            z = np.zeros((0, self.n))
            return ForwardDynamicsResult(z, np.zeros((0, cons.n_constraints)), z, cons.names)
        M, h = self._eval(self._mass_function(), nf, qa, ua)
        M = M.reshape(nf, self.n, self.n)
        G, b = cons.evaluate(qa, ua)
        ud, lam = constrained_accelerations(M, Q - h, G, b)
        return ForwardDynamicsResult(
            udot=ud,
            multipliers=lam,
            constraint_forces=-np.einsum("fmi,fm->fi", G, lam),
            constraint_names=cons.names,
        )

    def load_jacobians(
        self, q: npt.ArrayLike, *, bodies: Sequence[str] | None = None, transforms: bool = False
    ) -> tuple[FloatArray, ...]:
        """Partial velocities of ``bodies``: J0, Jw (n_frames, n_bodies, 3, n_coords).

        v_0,b = J0·u is the velocity [m/s] (in ground) of the point of body b at the ground
        origin, ω_b = Jw·u its angular velocity [rad/s]. A wrench (F, M about the ground origin,
        in ground) on body b applies the generalized force Q = J0ᵀ·F + Jwᵀ·M. ``bodies``:
        default :attr:`body_names` (one CasADi function is built per distinct tuple). With
        ``transforms=True`` also the bodies' rotations R (n_frames, n_bodies, 3, 3, body →
        ground) and origins p (n_frames, n_bodies, 3) [m] from the same call.
        """
        qa = self._check(q, "q")
        names = self.body_names if bodies is None else tuple(bodies)
        for b in names:
            if b not in self._body_index:
                raise InputError(
                    f"load_jacobians: {b!r} is not a body of model {self.model.name!r} (the "
                    f"ground excluded); bodies are: {', '.join(self.body_names)}"
                )
        nf, nb = qa.shape[0], len(names)
        J0, Jw, R_all, p_all = self._eval(self._jacobian_function(names), nf, qa)
        out = (J0.reshape(nf, nb, 3, self.n), Jw.reshape(nf, nb, 3, self.n))
        if transforms:
            return out + self._unpack_transforms(R_all, p_all, nf, nb)
        return out

    def applied_generalized_forces(
        self, q: npt.ArrayLike, loads: Sequence[BodyLoad] = ()
    ) -> FloatArray:
        """Generalized forces Q (n_frames, n_coords) that ``loads`` apply: Σ_b J0ᵀ·F_b + Jwᵀ·M_b.

        Linear in the loads, so a unit load gives the generalized force per unit load (the
        Jacobian transpose) — what a point or torque actuator contributes per unit of force.
        ``generalized_forces(q, u, udot, loads)`` = ``generalized_forces(q, u, udot)`` − Q.
        """
        return self.applied_generalized_forces_each(q, [loads])[:, :, 0]

    def applied_generalized_forces_each(
        self, q: npt.ArrayLike, groups: Sequence[Sequence[BodyLoad]]
    ) -> FloatArray:
        """:meth:`applied_generalized_forces` of each group of loads, (n_frames, n_coords,
        n_groups), with one evaluation of the partial velocities for all groups (e.g. the
        unit loads of each point and torque actuator)."""
        qa = self._check(q, "q")
        nf = qa.shape[0]
        out = np.zeros((nf, self.n, len(groups)))
        used: set[str] = set()
        for loads in groups:
            for ld in loads:
                used.add(ld.body)
                if ld.force is not None or ld.torque is not None:
                    used.add(ld.force_frame)
                if ld.point is not None:
                    used.add(ld.point_frame)
        names = tuple(b for b in self.body_names if b in used)
        for b in sorted(used - set(names) - {self.ground}):  # unknown: the message names it
            self._check_frame(b, "external load")
        if not names or nf == 0:
            return out
        J0, Jw, R, p = self.load_jacobians(qa, bodies=names, transforms=True)
        W = np.stack([self.body_wrenches(qa, loads, (R, p), bodies=names) for loads in groups], -1)
        nb = len(names)
        # Q = Σ_b J0_bᵀ F_b + Jw_bᵀ M_b for every group at once: (n, 6·nb) @ (6·nb, n_groups)
        J = np.concatenate([J0, Jw], axis=2).reshape(nf, nb * 6, self.n)
        out += np.matmul(J.transpose(0, 2, 1), W.reshape(nf, nb * 6, len(groups)))
        return out


def _rot_axis_ca_dyn(axis: Any, s: Any) -> Any:
    """Rotation about a constant axis by the expression ``s`` (Rodrigues; any axis)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    K = ca.DM([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return ca.DM.eye(3) + ca.sin(s) * K + (1 - ca.cos(s)) * ca.mtimes(K, K)


def _omega(w: Sequence[Any], parts: Sequence[Sequence[Any]], keep: Sequence[int]) -> Any:
    """Σᵢ wᵢ·Σ_{m ∈ keep} ∂θᵢ/∂q_m·u_m: a joint's angular velocity from some mobilities."""
    out: Any = ca.SX.zeros(3, 1)
    for i in range(len(w)):
        out = out + w[i] * sum((parts[i][k] for k in keep), ca.SX(0))
    return out
