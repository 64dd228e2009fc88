"""Joint reaction and contact forces from muscle forces.

Two methods.

**OpenSim models** (:class:`JointReactionAnalysis`, OpenSim's ``JointReaction`` analysis,
opensim-core ``OpenSim/Analyses/JointReaction.cpp`` with Simbody's
``SimbodyMatterSubsystem::calcMobilizerReactionForces``). The reaction of a joint is the spatial
force its mobilizer applies to the child body at the origin of the joint's child frame M.
With every force on the model applied — gravity, the muscle path forces, external loads and the
actuators of the force table (reserves, residuals) — it follows from Newton–Euler over the
child's subtree S (a tree: S touches the rest of the model only through this joint):

    F_J = Σ_{b∈S} m_b (a_b − g) − Σ_{k on S} F_k
    M_J = Σ_{b∈S} [(c_b − O) × m_b (a_b − g) + I_b α_b + ω_b × I_b ω_b]
          − Σ_{k on S} [(P_k − O) × F_k + T_k]

(O: the joint's child-frame origin in ground; c_b, a_b: centre of mass and its acceleration;
I_b the inertia about the COM in ground; F_k at P_k and free torques T_k: every applied load on
a body of S). Generalized (mobility) forces — coordinate actuators, the moving-path-point term
of a muscle — are not body forces: the joint they act across transmits them, exactly as in
Simbody. The reaction on the parent is the opposite force, with the moment taken about the
parent frame's origin F: M_P = −M_J − (O − O_F) × F_J. Results are expressed in ground, a body
or a joint frame (the rotation only; the reported point is the joint-frame origin on the body
the reaction acts on, expressed in that frame, as OpenSim's ``_px, _py, _pz`` columns).

The accelerations. OpenSim's analysis overrides every actuator's force with the table's value,
then *realizes accelerations*: forward dynamics with the given forces at the state's q and u,
with the model's constraints (CoordinateCouplerConstraints, locked coordinates) enforced by
Lagrange multipliers — M·u̇ + Gᵀλ = Q_applied − h, G·u̇ = b
(:meth:`musclesolve.model.dynamics.InverseDynamics.forward_dynamics`). The constraint forces
of these constraints are generalized (mobility) forces, transmitted by the joints like the
coordinate actuators', so they enter the reactions through the accelerations only. The
bodies' accelerations are Simbody's, J·u̇ plus its bias accelerations (including what its
FunctionBased mobilizers add for coupled rotations:
:meth:`musclesolve.model.dynamics.InverseDynamics.bias_acceleration_terms`). The kinematic u̇ of
the coordinates file is not used.
``accelerations="forward"`` (default) does the same; ``accelerations="kinematic"`` uses a given
u̇ (the inverse-dynamics accelerations) instead. Both agree when the forces satisfy the
equations of motion at those accelerations (a converged static optimisation with enough
reserves); otherwise the kinematic version puts the residual into the reactions.

Everything is vectorized over frames (numpy after one CasADi evaluation per trial).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError, ModelError
from musclesolve.model.actuators import (
    ACTUATOR_TYPES,
    CoordinateActuator,
    PointActuator,
)

__all__ = [
    "ActuatorForces",
    "JointReactionAnalysis",
    "JointReactionResult",
    "JointReactionRun",
    "LinearReactions",
    "PreparedJointReaction",
    "ReactionSpec",
    "body_weight",
    "forces_from_file",
    "joint_reactions",
    "linear_reactions",
    "prepare_joint_reaction_analyses",
    "run_joint_reaction_analyses",
    "run_joint_reaction_setup",
]

FloatArray = npt.NDArray[np.float64]

#: Suffixes of the columns OpenSim's ForceReporter writes for an ExternalForce
#: (``<body>_<force name>_Fx`` …); they are not actuators.
_EXTERNAL_SUFFIXES = ("_Fx", "_Fy", "_Fz", "_px", "_py", "_pz", "_Tx", "_Ty", "_Tz")

#: Time tolerance [s] when matching force-table rows to frames: OpenSim's padding shifts time
#: stamps by up to ~1e-6 s (see the reference README).
_TIME_TOLERANCE = 1e-5


# ======================================================================= input tables
@dataclasses.dataclass(frozen=True)
class ActuatorForces:
    """Forces of muscles and other actuators over time (a static-optimisation result).

    Attributes
    ----------
    time
        (n_rows,) [s].
    names
        Actuator names (muscles, coordinate/point/torque actuators).
    values
        (n_rows, n_actuators) forces [N] or torques/generalized forces [N·m] (OpenSim's
        actuation: a muscle's tendon force, an actuator's ``getActuation``).
    """

    time: FloatArray
    names: tuple[str, ...]
    values: FloatArray

    def __post_init__(self) -> None:
        t = np.asarray(self.time, dtype=np.float64).reshape(-1)
        v = np.asarray(self.values, dtype=np.float64)
        if v.ndim == 1:
            v = v.reshape(-1, 1) if len(self.names) == 1 else v.reshape(1, -1)
        if v.shape != (t.size, len(self.names)):
            raise InputError(
                f"actuator forces: values have shape {v.shape}, expected ({t.size}, "
                f"{len(self.names)}) for the time stamps and names given"
            )
        if len(set(self.names)) != len(self.names):
            dup = sorted({n for n in self.names if self.names.count(n) > 1})
            raise InputError(f"actuator forces: duplicate names {', '.join(dup)}")
        if not np.all(np.isfinite(v)):
            i, j = np.argwhere(~np.isfinite(v))[0]
            raise InputError(f"actuator forces: {self.names[j]!r} is not finite at row {i}")
        if t.size > 1 and np.any(np.diff(t) <= 0):
            raise InputError("actuator forces: time stamps must increase strictly")
        object.__setattr__(self, "time", t)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "values", v)

    @classmethod
    def from_storage(
        cls, storage: Any, *, drop_external_load_columns: bool = True
    ) -> ActuatorForces:
        """From a :class:`~musclesolve.io.storage.Storage` or an .sto path (OpenSim's
        ``*_StaticOptimization_force.sto``).

        With ``drop_external_load_columns`` the columns OpenSim's force reporter writes for
        ExternalForces (names ending in ``_Fx … _Tz``, ``_px … _pz``) are left out: they are
        not actuators (apply the external loads themselves).
        """
        from musclesolve.io.storage import Storage, read_storage

        st = storage if isinstance(storage, Storage) else read_storage(storage)
        names = [
            c
            for c in st.labels
            if not (drop_external_load_columns and c.endswith(_EXTERNAL_SUFFIXES))
        ]
        return cls(time=st.time, names=tuple(names), values=st.columns(names))

    @classmethod
    def from_solution(cls, solution: Any, time: npt.ArrayLike) -> ActuatorForces:
        """From a static-optimisation :class:`~musclesolve.staticopt.solution.Solution`:
        its muscle forces and actuator (reserve) forces, at ``time`` (n_frames,) [s]."""
        names = tuple(solution.muscle_names) + tuple(solution.actuator_names)
        vals = np.concatenate(
            [np.asarray(solution.forces), np.asarray(solution.actuator_forces)], axis=1
        )
        return cls(time=np.asarray(time, dtype=np.float64), names=names, values=vals)

    @classmethod
    def from_dataframe(cls, df: Any, time_column: str | None = None) -> ActuatorForces:
        """From a :class:`pandas.DataFrame`: one column per actuator, time in ``time_column``
        (or the index when None)."""
        if time_column is not None:
            if time_column not in df.columns:
                raise InputError(f"actuator forces: no time column {time_column!r}")
            t = df[time_column].to_numpy(dtype=np.float64)
            df = df.drop(columns=[time_column])
        else:
            t = df.index.to_numpy(dtype=np.float64)
        return cls(time=t, names=tuple(str(c) for c in df.columns), values=df.to_numpy(float))

    def at(self, time: npt.ArrayLike) -> FloatArray:
        """Values linearly interpolated at ``time`` (OpenSim's ``Storage::getDataAtTime``).

        Raises
        ------
        InputError
            A requested time outside the table's span (beyond a 1e-5 s tolerance).
        """
        tq = np.asarray(time, dtype=np.float64).reshape(-1)
        t = self.time
        if tq.size and (tq.min() < t[0] - _TIME_TOLERANCE or tq.max() > t[-1] + _TIME_TOLERANCE):
            raise InputError(
                f"actuator forces cover {t[0]:g}–{t[-1]:g} s; frames span "
                f"{tq.min():g}–{tq.max():g} s"
            )
        if t.size == 1:
            return np.repeat(self.values, tq.size, axis=0)
        idx = np.clip(np.searchsorted(t, tq) - 1, 0, t.size - 2)
        w = np.clip((tq - t[idx]) / (t[idx + 1] - t[idx]), 0.0, 1.0)[:, None]
        out: FloatArray = (1 - w) * self.values[idx] + w * self.values[idx + 1]
        return out


def body_weight(model: Any) -> float:
    """Body weight [N]: total mass of the model's bodies × |gravity|."""
    m = float(sum(float(b.mass) for b in model.bodies if b.name != model.ground_name))
    return m * float(np.linalg.norm(np.asarray(model.gravity, dtype=np.float64)))


# ======================================================================= specs and results
@dataclasses.dataclass(frozen=True)
class ReactionSpec:
    """One requested reaction: ``joint``, on its ``child`` or ``parent`` body, expressed in
    ``frame`` (its name as used in column labels)."""

    joint: str
    on: str
    on_body: str
    frame: str
    frame_label: str

    @property
    def label_root(self) -> str:
        """``<joint>_on_<body>_in_<frame>`` (OpenSim's column prefix)."""
        return f"{self.joint}_on_{self.on_body}_in_{self.frame_label}"


@dataclasses.dataclass(frozen=True)
class JointReactionResult:
    """Joint reaction loads for every frame.

    Attributes
    ----------
    time
        (n_frames,) [s].
    specs
        The reactions computed, in order.
    force, moment
        (n_frames, n_reactions, 3) reaction force [N] and moment [N·m] on the body, about the
        joint-frame origin on that body, expressed in the spec's frame.
    point
        (n_frames, n_reactions, 3) that origin, expressed in the spec's frame (relative to its
        origin) [m].
    body_weight
        [N] (for :meth:`in_body_weights`).
    udot
        (n_frames, n_coords) the accelerations used [/s²] (``model.coordinate_names`` order).
    accelerations
        "forward" or "kinematic".
    """

    time: FloatArray
    specs: tuple[ReactionSpec, ...]
    force: FloatArray
    moment: FloatArray
    point: FloatArray
    body_weight: float
    udot: FloatArray
    accelerations: str = "forward"

    @property
    def labels(self) -> tuple[str, ...]:
        """OpenSim's column labels (9 per reaction: fx fy fz mx my mz px py pz)."""
        out: list[str] = []
        for s in self.specs:
            out += [f"{s.label_root}_{c}" for c in ("fx", "fy", "fz", "mx", "my", "mz")]
            out += [f"{s.label_root}_{c}" for c in ("px", "py", "pz")]
        return tuple(out)

    @property
    def data(self) -> FloatArray:
        """(n_frames, 9·n_reactions) in :attr:`labels` order."""
        nf, nr = self.force.shape[:2]
        blocks = np.concatenate([self.force, self.moment, self.point], axis=2)  # (nf, nr, 9)
        return np.ascontiguousarray(blocks.reshape(nf, 9 * nr))

    def index(self, joint: str, on: str | None = None) -> int:
        """Index of the first reaction of ``joint`` (optionally on "child"/"parent")."""
        for i, s in enumerate(self.specs):
            if s.joint == joint and (on is None or s.on == on):
                return i
        raise InputError(
            f"no reaction of joint {joint!r}{'' if on is None else ' on ' + on}; computed: "
            + ", ".join(s.label_root for s in self.specs)
        )

    def resultant(self, joint: str, on: str | None = None) -> FloatArray:
        """(n_frames,) magnitude of the reaction force of ``joint`` [N]."""
        return np.asarray(np.linalg.norm(self.force[:, self.index(joint, on)], axis=1))

    def in_body_weights(self, joint: str, on: str | None = None) -> FloatArray:
        """(n_frames,) magnitude of the reaction force of ``joint`` in body weights [BW]."""
        return self.resultant(joint, on) / self.body_weight

    def column(self, label: str) -> FloatArray:
        """One column by OpenSim label."""
        labels = self.labels
        if label not in labels:
            raise InputError(f"no column {label!r}; columns are {', '.join(labels)}")
        return self.data[:, labels.index(label)]

    def to_dataframe(self, *, body_weights: bool = False) -> Any:  # pandas at the edge
        """The table as a :class:`pandas.DataFrame` (time index, OpenSim's labels); with
        ``body_weights`` one extra column ``<root>_resultant_BW`` per reaction."""
        import pandas as pd

        df = pd.DataFrame(
            self.data, columns=list(self.labels), index=pd.Index(self.time, name="time")
        )
        if body_weights:
            for i, s in enumerate(self.specs):
                df[f"{s.label_root}_resultant_BW"] = (
                    np.linalg.norm(self.force[:, i], axis=1) / self.body_weight
                )
        return df


# ======================================================================= the analysis
def _skew_vee(W: Any) -> Any:
    return ca.vertcat(
        0.5 * (W[2, 1] - W[1, 2]), 0.5 * (W[0, 2] - W[2, 0]), 0.5 * (W[1, 0] - W[0, 1])
    )


def _unit(v: Any, what: str) -> FloatArray:
    a = np.asarray(v, dtype=np.float64).reshape(3)
    n = float(np.linalg.norm(a))
    if n == 0.0:
        raise ModelError(f"{what}: zero direction vector")
    return a / n


class JointReactionAnalysis:
    """OpenSim's JointReaction analysis for a model, vectorized over frames.

    Parameters
    ----------
    model
        A :class:`musclesolve.model.Model`.
    actuators
        Extra actuators (e.g. :func:`musclesolve.io.osim.read_force_set` of a reserve file);
        the model's own ``actuators`` are always included.
    kinematics
        A prebuilt :class:`~musclesolve.model.skeleton.Kinematics`.
    dynamics
        A prebuilt :class:`~musclesolve.model.dynamics.InverseDynamics` of the model (mass
        matrix, constrained forward dynamics); built on first use otherwise.
    joint_order
        The order ``"all"`` lists the joints in (OpenSim: the model file's JointSet order,
        :func:`musclesolve.io.osim.jointset_order`); default ``model.joints``.
    compile
        Evaluate the CasADi functions as compiled C (:mod:`musclesolve.model.compiled`):
        "auto", True or False; None: the environment variable ``MUSCLESOLVE_COMPILE``
        (default "auto": from the cache when it has them).

    Notes
    -----
    Supported actuators: CoordinateActuator (a generalized force on its coordinate),
    PointActuator (force = value·unit(direction) at ``point`` on ``body``), TorqueActuator
    (torque = value·unit(axis) on ``body_a``, the opposite on ``body_b``), and the model's
    muscles (straight-line paths).
    """

    def __init__(
        self,
        model: Any,
        actuators: Sequence[Any] = (),
        kinematics: Any | None = None,
        *,
        dynamics: Any | None = None,
        joint_order: Sequence[str] | None = None,
        compile: bool | str | None = None,
    ) -> None:
        from musclesolve.model.skeleton import Kinematics

        self.compile = compile
        self.model = model
        self.kin = kinematics if kinematics is not None else Kinematics(model)
        self._dynamics = dynamics
        names = [j.name for j in model.joints]
        order = [j for j in (joint_order or ()) if j in names]
        #: The joints ``"all"`` stands for, in OpenSim's JointSet order when ``joint_order``
        #: gives it (:func:`musclesolve.io.osim.jointset_order`), else ``model.joints``'.
        self.joint_order: tuple[str, ...] = tuple(order + [j for j in names if j not in order])
        self.ground = model.ground_name
        self.body_names: tuple[str, ...] = tuple(model.body_names)
        self.coordinate_names: tuple[str, ...] = tuple(model.coordinate_names)
        self.n = len(self.coordinate_names)
        acts = list(getattr(model, "actuators", ())) + list(actuators)
        names = [a.name for a in acts]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(f"actuators defined twice: {', '.join(dup)}")
        muscle_names = set(model.muscle_names)
        clash = [n for n in names if n in muscle_names]
        if clash:
            raise InputError(f"actuators named like muscles: {', '.join(clash)}")
        for a in acts:
            if not isinstance(a, ACTUATOR_TYPES):
                raise ModelError(
                    f"actuator {getattr(a, 'name', a)!r} ({type(a).__name__}) is not supported; "
                    "supported: " + ", ".join(t.opensim_class for t in ACTUATOR_TYPES)
                )
        self.actuators = tuple(acts)
        self._bidx = {b: i for i, b in enumerate(self.body_names)}
        self._mass = np.array([float(b.mass) for b in model.bodies])
        self._com = np.array([np.asarray(b.mass_center, dtype=np.float64) for b in model.bodies])
        self._inertia = np.array([np.asarray(b.inertia, dtype=np.float64) for b in model.bodies])
        self._gravity = np.asarray(model.gravity, dtype=np.float64).reshape(3)
        self._joints = {j.name: j for j in model.joints}
        self._children: dict[str, list[str]] = {}
        for j in model.joints:
            self._children.setdefault(j.parent, []).append(j.child)
        from musclesolve.model.compiled import (
            cached_library,
            compile_setting,
            maybe_compile,
            model_fingerprint,
        )

        body_fn = None
        if compile_setting(compile) is not False:
            fp = model_fingerprint(model, "JointReaction.body_kinematics", self.body_names)
            # compiled from the cache without building the symbolic graph when it has it
            body_fn = cached_library("body_kinematics", compile, fp)
            if body_fn is None:
                body_fn = maybe_compile(self._build_body_function(), compile, fingerprint=fp)
        self._body_fn = body_fn if body_fn is not None else self._build_body_function()
        self._maps: dict[tuple[int, int], tuple[ca.Function, ca.Function]] = {}
        self._geo_cache: dict[tuple[str, ...], Any] = {}

    # ------------------------------------------------------------------ symbolic kinematics
    def _build_body_function(self) -> ca.Function:
        """q, u → per body: R (9), origin p, J_o (3·n), J_ω (3·n), ω, J̇_o·u, J̇_ω·u."""
        q, tr = self.kin.shared_symbolic()
        u = ca.SX.sym("u", self.n)
        outs = []
        for b in self.body_names:
            R, p = tr[b]
            Rdot = ca.reshape(ca.jtimes(ca.reshape(R, 9, 1), q, u), 3, 3)
            w = _skew_vee(ca.mtimes(Rdot, R.T))
            Jw = ca.jacobian(w, u)
            Jo = ca.jacobian(p, q)
            ao = ca.jtimes(ca.mtimes(Jo, u), q, u)
            al = ca.jtimes(w, q, u)
            outs.append(
                ca.vertcat(
                    ca.reshape(R, 9, 1),
                    p,
                    ca.reshape(Jo, 3 * self.n, 1),
                    ca.reshape(Jw, 3 * self.n, 1),
                    w,
                    ao,
                    al,
                )
            )
        return ca.Function("body_kinematics", [q, u], [ca.horzcat(*outs)])

    def _body_kinematics(self, q: FloatArray, u: FloatArray) -> dict[str, FloatArray]:
        from musclesolve.model.compiled import evaluate

        nf, n, nb = q.shape[0], self.n, len(self.body_names)
        (out,) = evaluate(self._body_fn, nf, q, u, cache=self._maps)  # (nf, rows, nb)
        a = out.reshape(nf, -1, nb).transpose(0, 2, 1)  # (nf, nb, rows)
        k = 0

        def take(m: int) -> FloatArray:
            nonlocal k
            v = a[:, :, k : k + m]
            k += m
            return v

        R = take(9).reshape(nf, nb, 3, 3).transpose(0, 1, 3, 2)  # column-major reshape
        p = take(3)
        Jo = take(3 * n).reshape(nf, nb, n, 3).transpose(0, 1, 3, 2)
        Jw = take(3 * n).reshape(nf, nb, n, 3).transpose(0, 1, 3, 2)
        w = take(3)
        ao = take(3)
        al = take(3)
        return {"R": R, "p": p, "Jo": Jo, "Jw": Jw, "w": w, "ao": ao, "al": al}

    @property
    def dynamics(self) -> Any:
        """The model's :class:`~musclesolve.model.dynamics.InverseDynamics` (mass matrix,
        constrained forward dynamics), built on first use."""
        if self._dynamics is None:
            from musclesolve.model.dynamics import InverseDynamics

            self._dynamics = InverseDynamics(self.model, self.kin, compile=self.compile)
        return self._dynamics

    def _path_geometry(self, muscles: tuple[str, ...]) -> Any:
        """:class:`~musclesolve.model.paths.PathGeometry` of ``muscles``, wrapping included,
        with OpenSim's derivative of wrapped paths (``moment_arm_method="opensim"``: tangent
        points held on their bodies). Its −T·∂L/∂q is then the generalized force of the body
        forces OpenSim applies at the tangent points (``GeometryPath::addInEquivalentForces``)
        plus the moving path points' mobility forces — what OpenSim's forward dynamics uses.
        (The exact derivative of a wrapped length differs where OpenSim's wrap is not a
        shortest path: by up to 0.59 mm per newton on rlu-run's adductor magnus.)"""
        key = ("geometry", *muscles)
        if key not in self._geo_cache:
            from musclesolve.model.paths import PathGeometry

            self._geo_cache[key] = PathGeometry(
                self.model,
                self.kin,
                muscles=muscles,
                moment_arm_method="opensim",
                compile=self.compile,
            )
        return self._geo_cache[key]

    def _path_forces(self, muscles: tuple[str, ...]) -> Any:
        """:class:`~musclesolve.model.path_forces.PathForces` of ``muscles``."""
        key = ("pf", *muscles)
        if key not in self._geo_cache:
            from musclesolve.model.path_forces import PathForces

            self._geo_cache[key] = PathForces(self.model, self.kin, muscles=muscles)
        return self._geo_cache[key]

    def _path_bodies(self, muscle: Any) -> set[int]:
        """Indices of the bodies a muscle's path acts on (its points' and wrap objects'
        bodies; −1 for the ground)."""
        wraps = {w.name: w for w in self.model.wrap_objects}
        names = {p.body for p in muscle.path.points}
        names |= {wraps[w.wrap_object].body for w in muscle.path.wraps if w.wrap_object in wraps}
        return {self._bidx.get(b, -1) for b in names}

    def muscles_acting_on(self, specs: Sequence[ReactionSpec]) -> tuple[str, ...]:
        """The muscles whose path forces enter the reactions of ``specs``.

        The reaction of a joint is Newton–Euler over the child's subtree S; the tension of a
        path pulls its bodies with forces that sum to zero force and zero moment (each
        segment pulls its two ends equally and oppositely along one line; a wrap surface
        takes the resultant of the pulls at its tangent points). A path whose bodies all lie
        in S, or all outside it, therefore adds nothing to the reaction: only the muscles
        that cross a requested joint's subtree boundary are needed (their accelerations, the
        generalized forces −T·∂L/∂q, always include every muscle).

        Except paths over several wrap objects: OpenSim's segment direction comes from its
        stale ground cache of the tangent points (see :func:`~musclesolve.model.wrapping.path.
        _multi_wrap`) while the forces act at the final tangent points, so a segment's two
        pulls are not on one line and the path's forces leave a net moment (rlu-run's
        gastrocnemii: up to 5.2e-4 N·m per newton of tension). OpenSim's forward dynamics
        and reactions both see it, so such a path enters every reaction whose subtree it
        touches.
        """
        subtrees = [set(self._subtree(self._joints[s.joint].child)) for s in specs]
        out = []
        for m in self.model.muscles:
            bodies = self._path_bodies(m)
            multi_wrap = len(m.path.wraps) > 1
            if any(bodies & S and (multi_wrap or not bodies <= S) for S in subtrees):
                out.append(m.name)
        return tuple(out)

    # ------------------------------------------------------------------ helpers
    def _check(self, x: npt.ArrayLike, name: str, nf: int | None = None) -> FloatArray:
        return self.kin._check_q(x, name, nf)

    def _frame_pose(self, name: str, bk: Mapping[str, FloatArray], what: str) -> tuple[Any, Any]:
        if name == self.ground:
            return np.eye(3), np.zeros(3)
        if name not in self._bidx:
            raise InputError(
                f"{what}: {name!r} is not a body of model {self.model.name!r}; bodies are "
                f"{', '.join(self.body_names)} (or {self.ground!r})"
            )
        b = self._bidx[name]
        return bk["R"][:, b], bk["p"][:, b]

    def resolve(
        self,
        joints: str | Sequence[str] = "all",
        on: str | Sequence[str] = "child",
        in_frame: str | Sequence[str] = "ground",
    ) -> tuple[ReactionSpec, ...]:
        """The reactions requested, with OpenSim's rules for ``joint_names``,
        ``apply_on_bodies`` and ``express_in_frame`` (one entry applies to every joint).

        Frames: the ground, a body name, ``child``/``parent`` (the joint's child/parent body),
        or a joint frame ``<joint>/<body>_offset`` (OpenSim 4's offset frame of a 3.x joint).

        Raises
        ------
        InputError
            An unknown joint, an ``on`` that is not child/parent, an unknown frame, or lists of
            the wrong length.
        """
        jl = [joints] if isinstance(joints, str) else list(joints)
        if len(jl) == 1 and jl[0].lower() == "all":
            jl = list(self.joint_order)
        if not jl:
            raise InputError("no joints requested")
        unknown = [j for j in jl if j not in self._joints]
        if unknown:
            raise InputError(
                f"joint(s) {', '.join(map(repr, unknown))} not in model {self.model.name!r}; "
                f"joints are {', '.join(self._joints)}"
            )
        ol = [on] if isinstance(on, str) else list(on)
        fl = [in_frame] if isinstance(in_frame, str) else list(in_frame)
        for what, lst in (("apply_on_bodies", ol), ("express_in_frame", fl)):
            if len(lst) not in (1, len(jl)):
                raise InputError(
                    f"{what} has {len(lst)} entries; give 1 or one per joint ({len(jl)})"
                )
        specs = []
        for i, jn in enumerate(jl):
            j = self._joints[jn]
            o = (ol[i] if len(ol) > 1 else ol[0]).strip().lower()
            if o not in ("child", "parent"):
                raise InputError(
                    f"joint {jn!r}: apply_on_bodies entry {o!r} is not 'child' or 'parent'"
                )
            on_body = j.child if o == "child" else j.parent
            fr = (fl[i] if len(fl) > 1 else fl[0]).strip()
            frame, label = self._resolve_frame(j, fr)
            specs.append(ReactionSpec(jn, o, on_body, frame, label))
        return tuple(specs)

    def _resolve_frame(self, joint: Any, name: str) -> tuple[str, str]:
        """(internal frame key, label): key is a body/ground name or '<joint>/child|parent'."""
        if name == self.ground or name.lower() == "ground" or name in self._bidx:
            return (self.ground if name.lower() == "ground" else name), name
        low = name.lower()
        if low == "child":
            return joint.child, joint.child
        if low == "parent":
            return joint.parent, joint.parent
        if "/" in name:
            jn, fn = name.rsplit("/", 1)
            jn = jn.strip("/")
            if jn in self._joints:
                jj = self._joints[jn]
                if fn in (f"{jj.child}_offset", "child_offset", "child_frame"):
                    return f"{jn}/child", fn
                if fn in (f"{jj.parent}_offset", "parent_offset", "parent_frame"):
                    return f"{jn}/parent", fn
        raise InputError(
            f"joint {joint.name!r}: express_in_frame {name!r} is not a frame of model "
            f"{self.model.name!r}; use {self.ground!r}, a body ({', '.join(self.body_names)}), "
            "'child', 'parent' or '<joint>/<body>_offset'"
        )

    def _frame(
        self, key: str, bk: Mapping[str, FloatArray], nf: int
    ) -> tuple[FloatArray, FloatArray]:
        """(R (nf,3,3), origin (nf,3)) of a frame key in ground."""
        if "/" in key:
            jn, side = key.split("/")
            j = self._joints[jn]
            body, off = (
                (j.child, j.child_offset) if side == "child" else (j.parent, j.parent_offset)
            )
            Rb, pb = self._frame_pose(body, bk, "frame")
            Rb = np.broadcast_to(Rb, (nf, 3, 3))
            pb = np.broadcast_to(pb, (nf, 3))
            R = Rb @ np.asarray(off.R, dtype=np.float64)
            p = pb + Rb @ np.asarray(off.p, dtype=np.float64)
            return R, p
        R0, p0 = self._frame_pose(key, bk, "frame")
        return np.broadcast_to(R0, (nf, 3, 3)), np.broadcast_to(p0, (nf, 3))

    def _subtree(self, body: str) -> list[int]:
        out, stack = [], [body]
        while stack:
            b = stack.pop()
            out.append(self._bidx[b])
            stack.extend(self._children.get(b, []))
        return out

    # ------------------------------------------------------------------ loads
    def _body_loads(
        self,
        forces: Mapping[str, FloatArray],
        external_loads: Sequence[Any],
        bk: Mapping[str, FloatArray],
        nf: int,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Applied body wrenches (force, moment about the ground origin; ground frame) and
        generalized forces of coordinate actuators, from actuators and external loads."""
        nb = len(self.body_names)
        F = np.zeros((nf, nb, 3))
        M = np.zeros((nf, nb, 3))
        Q = np.zeros((nf, self.n))

        def add(body: str, f: FloatArray, p: FloatArray | None, t: FloatArray | None) -> None:
            if body == self.ground:
                return
            b = self._bidx[body]
            F[:, b] += f
            M[:, b] += (0.0 if p is None else np.cross(p, f)) + (0.0 if t is None else t)

        for a in self.actuators:
            v = forces[a.name]
            what = f"actuator {a.name!r}"
            if isinstance(a, CoordinateActuator):
                if a.coordinate not in self.coordinate_names:
                    raise ModelError(f"{what}: unknown coordinate {a.coordinate!r}")
                Q[:, self.coordinate_names.index(a.coordinate)] += v
            elif isinstance(a, PointActuator):
                Rb, pb = self._frame_pose(str(a.body), bk, what)
                d = _unit(a.direction, what)
                f = v[:, None] * (d if a.force_is_global else np.einsum("nij,j->ni", Rb, d))
                pt = np.asarray(a.point, dtype=float)
                P = np.broadcast_to(pt, (nf, 3)) if a.point_is_global else pb + Rb @ pt
                add(str(a.body), f, P, None)
            else:  # TorqueActuator (checked in __init__)
                Ra, _ = self._frame_pose(str(a.body_a), bk, what)
                ax = _unit(a.axis, what)
                t = v[:, None] * (ax if a.torque_is_global else np.einsum("nij,j->ni", Ra, ax))
                add(str(a.body_a), np.zeros((nf, 3)), None, t)
                if a.body_b:
                    self._frame_pose(str(a.body_b), bk, what)
                    add(str(a.body_b), np.zeros((nf, 3)), None, -t)
        for ld in external_loads:
            what = f"external load {getattr(ld, 'name', '') or ld.body!r}"
            if ld.body != self.ground:
                self._frame_pose(ld.body, bk, what)
            Rf, _ = self._frame_pose(ld.force_frame, bk, what)
            Rf = np.broadcast_to(Rf, (nf, 3, 3))
            zero = np.zeros((nf, 3))
            f = zero if ld.force is None else np.einsum("nij,nj->ni", Rf, self._arr(ld.force, nf))
            tq: FloatArray | None = None
            if ld.torque is not None:
                tq = np.einsum("nij,nj->ni", Rf, self._arr(ld.torque, nf))
            if ld.point is None:
                if ld.body == self.ground:
                    P = zero
                else:
                    P = bk["p"][:, self._bidx[ld.body]]
            else:
                Rp, pp = self._frame_pose(ld.point_frame, bk, what)
                P = np.einsum("...ij,nj->ni", Rp, self._arr(ld.point, nf)) + pp
            add(ld.body, f, P, tq)
        return F, M, Q

    @staticmethod
    def _arr(x: Any, nf: int) -> FloatArray:
        a = np.asarray(x, dtype=np.float64)
        if a.shape != (nf, 3):
            raise InputError(f"external load array has shape {a.shape}, expected ({nf}, 3)")
        return a

    # ------------------------------------------------------------------ main
    def compute(
        self,
        q: npt.ArrayLike,
        u: npt.ArrayLike,
        forces: ActuatorForces,
        *,
        time: npt.ArrayLike | None = None,
        udot: npt.ArrayLike | None = None,
        external_loads: Sequence[Any] = (),
        joints: str | Sequence[str] = "all",
        on: str | Sequence[str] = "child",
        in_frame: str | Sequence[str] = "ground",
        accelerations: str = "forward",
    ) -> JointReactionResult:
        """Joint reactions at every frame.

        Parameters
        ----------
        q, u
            (n_frames, n_coords) coordinates [rad, m] and speeds, ``model.coordinate_names``
            order.
        forces
            The actuator forces (muscles and the actuators); every muscle and actuator of the
            model must have a column; columns for anything else raise. Interpolated linearly at
            ``time``.
        time
            (n_frames,) [s]; None: the force table's own rows must be the frames.
        udot
            (n_frames, n_coords) accelerations; required with ``accelerations="kinematic"``.
        external_loads
            :class:`musclesolve.model.dynamics.BodyLoad` objects, each (n_frames, 3) arrays.
        joints, on, in_frame
            As :meth:`resolve`.
        accelerations
            "forward" (OpenSim's: u̇ from the forces by forward dynamics) or "kinematic".

        Raises
        ------
        InputError
            Bad shapes, unknown joints/frames, force columns for muscles or actuators the model
            lacks, muscles or actuators without a force column.
        ModelError
            Forward dynamics of a model with a constraint it does not implement (see
            :class:`~musclesolve.model.dynamics.ConstraintEquations`); a requested reaction
            that needs the body forces of a path kind :class:`~musclesolve.model.path_forces.
            PathForces` does not support.
        """
        specs = self.resolve(joints, on, in_frame)
        qa = self._check(q, "q")
        nf = qa.shape[0]
        ua = self._check(u, "u", nf)
        if accelerations not in ("forward", "kinematic"):
            raise InputError(
                f"accelerations must be 'forward' or 'kinematic', not {accelerations!r}"
            )
        if time is None:
            if forces.time.size != nf:
                raise InputError(
                    f"no time given and the force table has {forces.time.size} rows for {nf} frames"
                )
            t = forces.time.copy()
        else:
            t = np.asarray(time, dtype=np.float64).reshape(-1)
            if t.size != nf:
                raise InputError(f"time has {t.size} entries for {nf} frames")
        muscles = tuple(self.model.muscle_names)
        known = set(muscles) | {a.name for a in self.actuators}
        extra = [n for n in forces.names if n not in known]
        if extra:
            raise InputError(
                f"forces given for {', '.join(map(repr, extra))}, which model "
                f"{self.model.name!r} has neither as a muscle nor as an actuator"
            )
        missing = [
            n for n in (*muscles, *(a.name for a in self.actuators)) if n not in forces.names
        ]
        if missing:
            raise InputError(
                f"the force table has no column for {', '.join(map(repr, missing))} "
                f"(muscles/actuators of model {self.model.name!r})"
            )
        vals = forces.at(t)
        fmap = {n: vals[:, i] for i, n in enumerate(forces.names)}
        tension = np.stack([fmap[m] for m in muscles], axis=1) if muscles else np.zeros((nf, 0))

        bk = self._body_kinematics(qa, ua)
        # the bodies' bias accelerations as Simbody computes them (its FunctionBased
        # mobilizers' Ḣ: RajagopalLaiUhlrich2023's knees), as the forward dynamics uses them
        d_alpha, d_origin = self.dynamics.bias_acceleration_terms(qa, ua)
        idx = [self._bidx[b] for b in self.dynamics.body_names]
        bk["al"][:, idx] += d_alpha
        bk["ao"][:, idx] += d_origin
        F_app, M_app, Q_act = self._body_loads(fmap, external_loads, bk, nf)
        # generalized forces of the non-muscle body loads (moment about each body's origin)
        Q_loads = np.einsum("nbki,nbk->ni", bk["Jo"], F_app) + np.einsum(
            "nbki,nbk->ni", bk["Jw"], M_app - np.cross(bk["p"], F_app)
        )
        if getattr(self.model, "forces", ()):
            # the model's passive forces (ligaments, bushings, coordinate forces) act as in
            # OpenSim's realizeAcceleration: in the forward dynamics and on the bodies
            passive = self.dynamics.model_force_evaluator().evaluate(qa, ua)
            Q_loads = Q_loads + passive.generalized
            pidx = [self._bidx[b] for b in passive.body_names]
            F_app[:, pidx] += passive.force
            M_app[:, pidx] += passive.moment
        Q_mus = np.zeros((nf, self.n))
        if muscles:
            J = self._path_geometry(muscles).length_gradient(qa)  # (nf, n_muscles, n)
            Q_mus = -np.einsum("nmi,nm->ni", J, tension)
            acting = self.muscles_acting_on(specs)
            if acting:
                w = self._path_forces(acting).body_wrenches(
                    qa, tension[:, [muscles.index(m_) for m_ in acting]]
                )
                F_app += w.force
                M_app += w.moment

        # inertial quantities
        R, p, Jo, Jw = bk["R"], bk["p"], bk["Jo"], bk["Jw"]
        w_, ao, al = bk["w"], bk["ao"], bk["al"]
        m = self._mass
        rc = np.einsum("nbij,bj->nbi", R, self._com)  # COM offset from origin, ground
        Jc = Jo - np.einsum("nbij,nbjk->nbik", _skew(rc), Jw)
        Ig = np.einsum("nbij,bjk,nblk->nbil", R, self._inertia, R)
        cor = np.cross(w_, np.cross(w_, rc))
        ac_bias = ao + np.cross(al, rc) + cor
        if accelerations == "forward":
            # Simbody's realizeAcceleration: M·u̇ + Gᵀλ = Q − h, G·u̇ = b (couplers, locks);
            # the muscles' Q = −T·∂L/∂q includes the moving-path-point (mobility) terms.
            fd = self.dynamics.forward_dynamics(qa, ua, Q_loads + Q_mus + Q_act)
            ud = fd.udot
        else:
            if udot is None:
                raise InputError("accelerations='kinematic' needs udot")
            ud = self._check(udot, "udot", nf)
        alpha = np.einsum("nbij,nj->nbi", Jw, ud) + al
        a_c = np.einsum("nbij,nj->nbi", Jc, ud) + ac_bias
        c = p + rc
        F_in = m[None, :, None] * (a_c - self._gravity)
        M_in = (
            np.cross(c, F_in)
            + np.einsum("nbij,nbj->nbi", Ig, alpha)
            + np.cross(w_, np.einsum("nbij,nbj->nbi", Ig, w_))
        )
        F_res = F_in - F_app
        M_res = M_in - M_app  # about the ground origin

        nr = len(specs)
        force = np.empty((nf, nr, 3))
        moment = np.empty((nf, nr, 3))
        point = np.empty((nf, nr, 3))
        sub_cache: dict[str, tuple[FloatArray, FloatArray]] = {}
        for i, s in enumerate(specs):
            j = self._joints[s.joint]
            if j.child not in sub_cache:
                idx = self._subtree(j.child)
                sub_cache[j.child] = (F_res[:, idx].sum(axis=1), M_res[:, idx].sum(axis=1))
            Fs, Ms = sub_cache[j.child]
            _, O = self._frame(f"{s.joint}/child", bk, nf)
            Fj = Fs
            Mj = Ms - np.cross(O, Fs)
            if s.on == "parent":
                _, OF = self._frame(f"{s.joint}/parent", bk, nf)
                Mj = -Mj - np.cross(O - OF, Fj)
                Fj = -Fj
                O = OF
            Rx, px = self._frame(s.frame, bk, nf)
            force[:, i] = np.einsum("nji,nj->ni", Rx, Fj)
            moment[:, i] = np.einsum("nji,nj->ni", Rx, Mj)
            point[:, i] = np.einsum("nji,nj->ni", Rx, O - px)
        return JointReactionResult(
            time=t,
            specs=specs,
            force=force,
            moment=moment,
            point=point,
            body_weight=body_weight(self.model),
            udot=ud,
            accelerations=accelerations,
        )


def _skew(v: FloatArray) -> FloatArray:
    """[v]× for (..., 3) → (..., 3, 3)."""
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        [np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2
    )


def joint_reactions(
    model: Any,
    q: npt.ArrayLike,
    u: npt.ArrayLike,
    forces: ActuatorForces,
    *,
    actuators: Sequence[Any] = (),
    **kwargs: Any,
) -> JointReactionResult:
    """Shortcut: ``JointReactionAnalysis(model, actuators).compute(q, u, forces, **kwargs)``."""
    return JointReactionAnalysis(model, actuators).compute(q, u, forces, **kwargs)


# ======================================================================= linear in the forces
@dataclasses.dataclass(frozen=True)
class LinearReactions:
    """Joint reactions as affine functions of the actuator forces, at fixed q, u and u̇:

        force(f) = force0 + Σ_j dforce[..., j]·f_j,    moment(f) = moment0 + Σ_j dmoment[..., j]·f_j

    (f_j the force of column ``names[j]`` [N or N·m]). With kinematic accelerations the
    reaction is exactly affine in the forces: the inertial terms are fixed and every actuator
    adds its body loads linearly (see :class:`JointReactionAnalysis`).

    Attributes
    ----------
    reactions
        The reactions with every force zero (force0, moment0, the points, specs, time).
    names
        The force columns (muscles, then the actuators).
    dforce, dmoment
        (n_frames, n_reactions, 3, n_columns) [N/N], [N·m/N] (per unit of a column's force).
    """

    reactions: JointReactionResult
    names: tuple[str, ...]
    dforce: FloatArray
    dmoment: FloatArray

    def evaluate(self, values: npt.ArrayLike) -> JointReactionResult:
        """The reactions for forces ``values`` (n_frames, n_columns) in :attr:`names` order."""
        v = np.asarray(values, dtype=np.float64)
        r = self.reactions
        if v.shape != (r.time.size, len(self.names)):
            raise InputError(
                f"forces have shape {v.shape}, expected ({r.time.size}, {len(self.names)})"
            )
        return dataclasses.replace(
            r,
            force=r.force + np.einsum("nrkj,nj->nrk", self.dforce, v),
            moment=r.moment + np.einsum("nrkj,nj->nrk", self.dmoment, v),
        )


def linear_reactions(
    analysis: JointReactionAnalysis,
    q: npt.ArrayLike,
    u: npt.ArrayLike,
    udot: npt.ArrayLike,
    *,
    time: npt.ArrayLike | None = None,
    external_loads: Sequence[Any] = (),
    joints: str | Sequence[str] = "all",
    on: str | Sequence[str] = "child",
    in_frame: str | Sequence[str] = "ground",
) -> LinearReactions:
    """The joint reactions of ``analysis`` as an affine map of the muscle and actuator forces,
    at q, u and the kinematic accelerations u̇ (see :class:`LinearReactions`).

    The constant part is :meth:`JointReactionAnalysis.compute` with every force zero
    (``accelerations="kinematic"``); the part of each muscle is its path's body loads per unit
    tension, that of each Point/TorqueActuator its body loads per unit force, carried to each
    joint as ``compute`` carries them (the loads on the child's subtree, about the joint-frame
    origin, re-expressed). CoordinateActuators are generalized forces and add nothing.

    Raises
    ------
    InputError
        As :meth:`JointReactionAnalysis.compute`.
    """
    ana = analysis
    qa = ana._check(q, "q")
    nf = qa.shape[0]
    ua = ana._check(u, "u", nf)
    ud = ana._check(udot, "udot", nf)
    t = np.arange(nf, dtype=np.float64) if time is None else np.asarray(time, np.float64)
    muscles = tuple(ana.model.muscle_names)
    names = (*muscles, *(a.name for a in ana.actuators))
    zero = ActuatorForces(time=t, names=names, values=np.zeros((t.size, len(names))))
    base = ana.compute(
        qa,
        ua,
        zero,
        time=t,
        udot=ud,
        accelerations="kinematic",
        external_loads=external_loads,
        joints=joints,
        on=on,
        in_frame=in_frame,
    )
    nb, nc = len(ana.body_names), len(names)
    Fb = np.zeros((nf, nc, nb, 3))
    Mb = np.zeros((nf, nc, nb, 3))
    if muscles:
        pf = ana._path_forces(muscles)
        for m, (bodies, pos, force) in enumerate(pf.point_forces(qa, np.ones((nf, len(muscles))))):
            for k, b in enumerate(bodies):
                if b >= 0:
                    Fb[:, m, b] += force[:, k]
                    Mb[:, m, b] += np.cross(pos[:, k], force[:, k])
    if ana.actuators:
        bk = ana._body_kinematics(qa, ua)
        zeros = {a.name: np.zeros(nf) for a in ana.actuators}
        for j, a in enumerate(ana.actuators):
            if isinstance(a, CoordinateActuator):
                continue
            F, M, _ = ana._body_loads({**zeros, a.name: np.ones(nf)}, (), bk, nf)
            Fb[:, len(muscles) + j] = F
            Mb[:, len(muscles) + j] = M
    else:
        bk = ana._body_kinematics(qa, ua)
    nr = len(base.specs)
    dF = np.empty((nf, nr, 3, nc))
    dM = np.empty((nf, nr, 3, nc))
    for i, s in enumerate(base.specs):
        jt = ana._joints[s.joint]
        idx = ana._subtree(jt.child)
        Fs = -Fb[:, :, idx].sum(axis=2)  # (nf, nc, 3): minus the applied loads on the subtree
        Ms = -Mb[:, :, idx].sum(axis=2)
        _, O = ana._frame(f"{s.joint}/child", bk, nf)
        Fj = Fs
        Mj = Ms - np.cross(O[:, None, :], Fs)
        if s.on == "parent":
            _, OF = ana._frame(f"{s.joint}/parent", bk, nf)
            Mj = -Mj - np.cross((O - OF)[:, None, :], Fj)
            Fj = -Fj
        Rx, _ = ana._frame(s.frame, bk, nf)
        dF[:, i] = np.einsum("nji,ncj->nic", Rx, Fj)
        dM[:, i] = np.einsum("nji,ncj->nic", Rx, Mj)
    return LinearReactions(reactions=base, names=names, dforce=dF, dmoment=dM)


# ======================================================================= OpenSim setup files
@dataclasses.dataclass(frozen=True)
class JointReactionRun:
    """The results of an AnalyzeTool setup's JointReaction analyses.

    Attributes
    ----------
    name
        The tool's name (the prefix of its output files).
    results
        Analysis name → its :class:`JointReactionResult`, in file order.
    file_names
        Analysis name → OpenSim's output file name ``<tool>_<analysis>_ReactionLoads.sto``.
    """

    name: str
    results: Mapping[str, JointReactionResult]
    file_names: Mapping[str, str]

    def tables(self) -> dict[str, Any]:
        """Analysis name → its table (:meth:`JointReactionResult.to_dataframe`)."""
        return {k: r.to_dataframe() for k, r in self.results.items()}

    def summary_text(self) -> str:
        """One line per analysis: frames, reactions and the largest resultant force."""
        lines = []
        for k, r in self.results.items():
            mags = np.linalg.norm(r.force, axis=2)  # (n_frames, n_reactions)
            if mags.size:
                f, i = np.unravel_index(int(np.argmax(mags)), mags.shape)
                peak = (
                    f"largest |F| {mags[f, i]:.1f} N ({mags[f, i] / r.body_weight:.2f} BW) "
                    f"{r.specs[i].label_root} at t = {r.time[f]:g} s"
                )
            else:
                peak = "no frames"
            lines.append(
                f"joint reaction {k!r}: {r.time.size} frames, {len(r.specs)} reactions; {peak}"
            )
        return "\n".join(lines)


def _setup_coordinates(setup: Any, mdl: Any) -> tuple[FloatArray, FloatArray, FloatArray, int]:
    """(time, q, u) as the AnalyzeTool gives them, over the union of the analyses' ranges, and
    the row of the first in the AnalyzeTool's states storage (for ``step_interval``)."""
    from musclesolve.io.storage import read_storage

    names = tuple(mdl.coordinate_names)
    t0 = min(a.time_range[0] for a in setup.analyses)
    t1 = max(a.time_range[1] for a in setup.analyses)
    rot = {c.name for c in mdl.coordinates if c.motion_type == "rotational"}
    if setup.states_file is not None:
        st = read_storage(setup.states_file)
        q = st.columns([_state_label(st.labels, c, "value", setup.states_file) for c in names])
        u = st.columns([_state_label(st.labels, c, "speed", setup.states_file) for c in names])
        if st.in_degrees:
            k = [i for i, c in enumerate(names) if c in rot]
            q[:, k] = np.deg2rad(q[:, k])
            u[:, k] = np.deg2rad(u[:, k])
        return st.time, q, u, 0  # the analyses pick their rows (_analysis_rows)
    if setup.coordinates_file is not None:
        from musclesolve.trial.kinematics import model_kinematics

        kin = model_kinematics(
            mdl,
            setup.coordinates_file,
            tool="analyze",
            lowpass_hz=setup.lowpass_cutoff if setup.lowpass_cutoff >= 0 else None,
            time_range=(t0, t1),
            missing_columns="zero",  # AnalyzeTool: SimbodyEngine::formCompleteStorages
        )
        return kin.time, kin.q, kin.u, kin.first_row
    raise InputError(f"{setup.path}: neither a states_file nor a coordinates_file is given")


def _state_label(labels: Sequence[str], coordinate: str, kind: str, path: Any) -> str:
    """The column of a coordinate's value or speed in a states file: OpenSim 4's full path
    (``/jointset/<joint>/<coord>/value``, ``…/speed``) or 3.x's ``<coord>``, ``<coord>_u``."""
    old = coordinate if kind == "value" else f"{coordinate}_u"
    if old in labels:
        return old
    tail = f"/{coordinate}/{kind}"
    found = [lab for lab in labels if lab.endswith(tail)]
    if len(found) != 1:
        raise InputError(
            f"states file {path}: {'no' if not found else 'several'} column(s) for the {kind} "
            f"of coordinate {coordinate!r} (looked for {old!r} and '…{tail}')"
        )
    return found[0]


def _analysis_rows(t: FloatArray, analysis: Any, first_row: int = 0) -> npt.NDArray[np.intp]:
    """Rows of ``t`` an analysis records: from the last row at or before its ``start_time`` to
    the last row at or before its ``end_time`` (``Storage::findIndex``, as the AnalyzeTool
    picks its first and last states: rlu-run's 0.832 s starts at the 0.83 s row), then of
    those the first, the ones whose row of the states storage (``first_row`` + the row of
    ``t``) is a multiple of ``step_interval``, and the last
    (:func:`musclesolve.signal.opensim.analysis_rows`)."""
    from musclesolve.signal.opensim import analysis_rows

    t0, t1 = analysis.time_range
    i0 = max(int(np.searchsorted(t, t0 + _TIME_TOLERANCE, side="right")) - 1, 0)
    i1 = max(int(np.searchsorted(t, t1 + _TIME_TOLERANCE, side="right")) - 1, 0)
    rows = np.arange(i0, i1 + 1)
    return rows[analysis_rows(rows.size, first_row + i0, analysis.step_interval)]


def forces_from_file(
    path: str | os.PathLike[str],
    known: Sequence[str],
    external_loads: Any | None = None,
    model_forces: Sequence[Any] = (),
    *,
    ignored: Sequence[str] = (),
) -> ActuatorForces:
    """A JointReaction ``forces_file`` (OpenSim's ``*_StaticOptimization_force.sto``).

    OpenSim's static optimisation appends, after its actuators, the columns its force reporter
    writes for each ExternalForce: ``<applied_to_body>_<force name>_{Fx,Fy,Fz,px,py,pz,Tx,Ty,
    Tz}``. Those of ``external_loads`` (an :class:`~musclesolve.io.external_loads.ExternalLoads`)
    are left out — JointReaction applies the external loads of its setup, not these columns.
    It also writes the record values of the model's passive forces (``model_forces``, columns
    :func:`~musclesolve.model.forces.opensim_record_labels`): those are left out too, as
    JointReaction computes the passive forces from the states. Every other column must be one
    of ``known`` (the model's muscles and actuators), and every name of ``known`` must have a
    column. Columns named in ``ignored`` (the forces a setup's ``replace_force_set`` removed
    from the model) are left out with a :class:`~musclesolve.errors.MuscleSolveWarning`, as
    OpenSim's JointReaction reads only the model's actuators from the file (it warns "The
    forces file contains actuators that are not in the model's actuator set").

    Raises
    ------
    InputError
        Naming the file and the actuators without a column, or the columns that match neither
        an actuator nor an external load.
    """
    from musclesolve.io.storage import read_storage

    st = read_storage(path)
    ext: set[str] = set()
    if external_loads is not None:
        for f in external_loads.forces:
            ext |= {f"{f.applied_to_body}_{f.name}{sfx}" for sfx in _EXTERNAL_SUFFIXES}
    from musclesolve.model.forces import opensim_record_labels

    for mf in model_forces:
        ext |= set(opensim_record_labels(mf))
    known_set = set(known)
    dropped = [c for c in st.labels if c in set(ignored) and c not in known_set]
    if dropped:
        import warnings

        from musclesolve.errors import MuscleSolveWarning

        warnings.warn(
            f"forces file {path}: columns of forces the setup's replace_force_set removed "
            f"from the model are not applied: {', '.join(dropped)}",
            MuscleSolveWarning,
            stacklevel=2,
        )
        ext |= set(dropped)
    extra = [c for c in st.labels if c not in known_set and c not in ext]
    missing = [n for n in known if n not in st.labels]
    problems = []
    if missing:
        problems.append(f"no column for the model's {', '.join(missing)}")
    if extra:
        problems.append(
            f"columns {', '.join(extra)} match no muscle or actuator of the model"
            + (" and no external load of the setup" if external_loads is not None else "")
        )
    if problems:
        raise InputError(f"forces file {path}: " + "; ".join(problems))
    names = [c for c in st.labels if c in known_set]
    return ActuatorForces(time=st.time, names=tuple(names), values=st.columns(names))


@dataclasses.dataclass(frozen=True, eq=False)
class PreparedJointReaction:
    """One JointReaction analysis of a setup with its inputs read and processed
    (:func:`prepare_joint_reaction_analyses`): :meth:`compute` runs it."""

    name: str
    file_name: str
    q: FloatArray
    u: FloatArray
    forces: ActuatorForces
    time: FloatArray
    external_loads: list[Any]
    joints: Any
    on: Any
    in_frame: Any

    def compute(
        self, analysis: JointReactionAnalysis, accelerations: str = "forward"
    ) -> JointReactionResult:
        """The analysis' reactions, by ``analysis`` (the setup's, or another one of the same
        model and actuators: say, with its functions compiled)."""
        return analysis.compute(
            self.q,
            self.u,
            self.forces,
            time=self.time,
            external_loads=self.external_loads,
            joints=self.joints,
            on=self.on,
            in_frame=self.in_frame,
            accelerations=accelerations,
            udot=None,
        )


def run_joint_reaction_analyses(
    path: str | os.PathLike[str],
    *,
    forces: ActuatorForces | str | os.PathLike[str] | None = None,
    model: Any | None = None,
    accelerations: str = "forward",
) -> JointReactionRun:
    """Run every JointReaction analysis of an OpenSim AnalyzeTool setup.

    q and u as the AnalyzeTool gives them: from ``states_file`` (its coordinate and
    ``<coord>_u`` columns), else from ``coordinates_file`` processed as OpenSim's AnalyzeTool
    (:func:`musclesolve.trial.kinematics.model_kinematics`, the setup's low-pass
    cut-off). Forces from ``forces`` (overrides every analysis' ``forces_file``), read by
    :func:`forces_from_file`; the setup's external loads are applied. Each analysis gives the
    frames of its ``start_time``–``end_time`` and ``step_interval``.

    Raises
    ------
    InputError
        As :func:`musclesolve.io.joint_reaction.read_joint_reaction_setup`,
        :func:`forces_from_file` and :meth:`JointReactionAnalysis.compute`; a model with
        muscles and no forces file (OpenSim would compute muscle forces from the states; not
        supported).
    """
    name, ana, jobs = prepare_joint_reaction_analyses(path, forces=forces, model=model)
    return JointReactionRun(
        name=name,
        results={j.name: j.compute(ana, accelerations) for j in jobs},
        file_names={j.name: j.file_name for j in jobs},
    )


def prepare_joint_reaction_analyses(
    path: str | os.PathLike[str],
    *,
    forces: ActuatorForces | str | os.PathLike[str] | None = None,
    model: Any | None = None,
) -> tuple[str, JointReactionAnalysis, list[PreparedJointReaction]]:
    """What :func:`run_joint_reaction_analyses` computes from, read and processed: the tool's
    name, the :class:`JointReactionAnalysis` of the setup's model and actuators, and each
    analysis' inputs, in file order (the same errors, raised here)."""
    from musclesolve.io.external_loads import read_external_loads
    from musclesolve.io.joint_reaction import read_joint_reaction_setup
    from musclesolve.io.osim import ActuatorDefaults, jointset_order, read_force_set, read_osim
    from musclesolve.model.actuators import trial_actuators

    setup = read_joint_reaction_setup(path)
    mdl = model if model is not None else read_osim(setup.model_file)
    removed: tuple[str, ...] = ()
    if setup.replace_force_set:
        from musclesolve.model.actuators import without_model_forces
        from musclesolve.model.forces import opensim_record_labels

        removed = (
            *mdl.muscle_names,
            *(a.name for a in mdl.actuators),
            *(c for f in mdl.forces for c in opensim_record_labels(f)),
        )
        mdl = without_model_forces(mdl, str(setup.path))
    # the model's own actuators, then each force set's, as OpenSim's AnalyzeTool combines them
    # (a file's actuator whose name the model already holds is skipped, as OpenSim 4.6's
    # ForceSet::append skips it: model.actuators.trial_actuators)
    defaults = ActuatorDefaults.of(setup.path, setup.model_file)
    acts = trial_actuators(
        mdl.actuators,
        [read_force_set(f, defaults=defaults) for f in setup.force_set_files],
        muscle_names=mdl.muscle_names,
        force_names=[f.name for f in mdl.forces],
        where=str(setup.path),
    )
    order = jointset_order(setup.model_file) if setup.model_file.exists() else None
    ana = JointReactionAnalysis(dataclasses.replace(mdl, actuators=tuple(acts)), joint_order=order)
    known = (*mdl.muscle_names, *(a.name for a in ana.actuators))
    t_all, q_all, u_all, first_row = _setup_coordinates(setup, mdl)
    ext = None
    loads_all: list[Any] = []
    if setup.external_loads_file is not None:
        ext = read_external_loads(
            setup.external_loads_file, from_tool=setup.external_loads_from_tool
        )
        from musclesolve.trial.inverse_dynamics import body_loads

        loads_all = body_loads(mdl, ext, t_all)
    jobs: list[PreparedJointReaction] = []
    tables: dict[Any, ActuatorForces] = {}
    for a in setup.analyses:
        rows = _analysis_rows(t_all, a, first_row)
        t, q, u = t_all[rows], q_all[rows], u_all[rows]
        if isinstance(forces, ActuatorForces):
            fz = forces
        elif forces is not None or a.forces_file is not None:
            src = forces if forces is not None else a.forces_file
            if src not in tables:
                tables[src] = forces_from_file(
                    src,  # type: ignore[arg-type]
                    known,
                    ext,
                    mdl.forces,
                    ignored=removed,
                )
            fz = tables[src]
        elif mdl.muscles:
            raise InputError(
                f"{setup.path}: analysis {a.name!r} has no forces_file; muscle forces from the "
                "states are not supported"
            )
        else:
            fz = ActuatorForces(
                time=np.array([t[0], t[-1]]) if t.size > 1 else t,
                names=known,
                values=np.zeros((2 if t.size > 1 else 1, len(known))),
            )
        jobs.append(
            PreparedJointReaction(
                name=a.name,
                file_name=setup.output_file_name(a),
                q=q,
                u=u,
                forces=fz,
                time=t,
                external_loads=[_rows_of_load(ld, rows) for ld in loads_all],
                joints=a.joint_names,
                on=a.apply_on_bodies,
                in_frame=a.express_in_frame,
            )
        )
    return setup.name, ana, jobs


def _rows_of_load(load: Any, rows: npt.NDArray[np.intp]) -> Any:
    """A BodyLoad restricted to ``rows``."""
    return dataclasses.replace(
        load,
        force=None if load.force is None else load.force[rows],
        point=None if load.point is None else load.point[rows],
        torque=None if load.torque is None else load.torque[rows],
    )


def run_joint_reaction_setup(
    path: str | os.PathLike[str],
    *,
    forces: ActuatorForces | str | os.PathLike[str] | None = None,
    model: Any | None = None,
    accelerations: str = "forward",
    analysis: str | None = None,
) -> JointReactionResult:
    """One JointReaction analysis of an OpenSim AnalyzeTool setup (``analysis``: its name;
    default the first), as :func:`run_joint_reaction_analyses` computes it."""
    run = run_joint_reaction_analyses(path, forces=forces, model=model, accelerations=accelerations)
    if analysis is None:
        return next(iter(run.results.values()))
    if analysis not in run.results:
        raise InputError(
            f"{path}: no JointReaction analysis {analysis!r}; analyses: " + ", ".join(run.results)
        )
    return run.results[analysis]
