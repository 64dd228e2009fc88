"""A model-based trial: OpenSim model + coordinates + external loads → muscle forces.

The steps, each a function over all frames:

1. coordinates → q, u, u̇ (:func:`trial_kinematics`): with ``method="opensim"`` exactly as
   OpenSim 4.6's AnalyzeTool hands them to StaticOptimization (pad, 3rd-order IIR low-pass,
   q = filtered samples, u = derivative of a quintic GCV spline through q, u̇ = derivative of a
   second spline through u); with ``"butterworth"`` the library's 4th-order zero-lag filter.
2. inverse dynamics τ(q, u, u̇, external loads) for every independent, unlocked coordinate;
3. muscle geometry: lengths, lengthening speeds, moment arms R = −∂L/∂q;
4. strength per the muscle mode (``ideal``, ``rigid_tendon`` …);
5. the actuators of the force set (CoordinateActuator, PointActuator, TorqueActuator) as
   generalized forces per unit force (:func:`actuator_matrix`);
6. static optimisation: Σ R (a F^max + F^p) + G x F^opt = τ.

Moment matching with τ from the same model and accelerations is OpenSim's acceleration matching
(M(q) is invertible): the constraint set is the same.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError, ModelError
from musclesolve.model.actuators import (
    ACTUATOR_TYPES,
    Actuator,
    CoordinateActuator,
    PointActuator,
    TorqueActuator,
)
from musclesolve.trial.setup import Setup, make_criterion

if TYPE_CHECKING:  # pandas at the edges: the tables here are numpy Tables
    import pandas as pd

    from musclesolve.table import Table
    from musclesolve.trial.results import TrialResults

__all__ = [
    "ModelTrialData",
    "actuator_matrix",
    "build_model_problem",
    "coupled_kinematics",
    "emg_criterion",
    "external_load_table",
    "model_contact_points",
    "model_force_records",
    "model_functions",
    "so_activation_bounds",
    "solve_model_trial",
    "trial_excitations",
    "trial_kinematics",
]

log = logging.getLogger("musclesolve")
FloatArray = npt.NDArray[np.float64]


def trial_kinematics(
    model: Any,
    coordinates: Any,
    *,
    lowpass_hz: float | None = None,
    time_range: Sequence[float] | None = None,
    method: str = "opensim",
    missing_coordinates: str = "error",
):
    """q, u, u̇ of a trial (a :class:`~musclesolve.signal.opensim.ProcessedCoordinates`).

    Parameters
    ----------
    model
        The :class:`~musclesolve.model.Model`.
    coordinates
        A .mot/.sto path or :class:`~musclesolve.io.storage.Storage` with one column per
        coordinate of the model (degrees when its header says ``inDegrees=yes``).
    lowpass_hz
        Low-pass cutoff [Hz]; None: no filter (``method="opensim"`` only).
    method
        ``"opensim"`` (the AnalyzeTool's processing) or ``"butterworth"``.
    missing_coordinates
        ``"error"``, or ``"zero"``/``"default"`` (as OpenSim's AnalyzeTool/InverseDynamicsTool
        fill a coordinate the file lacks; :func:`musclesolve.trial.kinematics.model_kinematics`).
    """
    from musclesolve.trial.kinematics import model_kinematics

    return model_kinematics(
        model,
        coordinates,
        tool="analyze",
        method=method,
        lowpass_hz=lowpass_hz,
        time_range=time_range,
        missing_columns=missing_coordinates,
    )


def actuator_matrix(
    model: Any, actuators: Sequence[Actuator], q: FloatArray, idyn: Any
) -> FloatArray:
    """Generalized force per unit force of each actuator: G (n_frames, n_coords, n_actuators).

    CoordinateActuator: a unit generalized force on its coordinate. PointActuator: the force
    along ``direction`` (ground or body frame per ``force_is_global``) at ``point`` (body or
    ground frame per ``point_is_global``) on ``body``. TorqueActuator: the torque about ``axis``
    (ground or body A's frame per ``torque_is_global``) on ``body_a`` and its opposite on
    ``body_b`` (OpenSim's ``implProduceForces`` of each class; see
    :mod:`musclesolve.model.actuators`).
    Point and torque actuators are mapped with the model's own partial velocities (one call of
    :meth:`~musclesolve.model.dynamics.InverseDynamics.applied_generalized_forces_each` for
    all of them):
    G = J0ᵀ·d + Jwᵀ·(P × d) for a unit force along d at P, G = Jwᵀ·(±axis) for a torque
    (all in ground, moments about the ground origin).
    """
    from musclesolve.model.dynamics import BodyLoad

    q = np.asarray(q, dtype=np.float64)
    nf, n = q.shape
    names = tuple(model.coordinate_names)
    G = np.zeros((nf, n, len(actuators)))
    ground = model.ground_name
    bodies = set(model.body_names)

    def body_ok(b: str, act: Actuator) -> str:
        if b not in bodies and b != ground:
            raise InputError(
                f"actuator {act.name!r} ({act.opensim_class}) acts on body {b!r}, which model "
                f"{model.name!r} does not have; bodies: {', '.join(model.body_names)}"
            )
        return b

    def unit(v: Any, act: Actuator) -> FloatArray:
        v = np.asarray(v, dtype=float)
        nrm = float(np.linalg.norm(v))
        if not nrm > 0:
            raise InputError(f"actuator {act.name!r} ({act.opensim_class}): zero direction")
        return np.asarray(np.broadcast_to(v / nrm, (nf, 3)), dtype=float)

    per_actuator: list[tuple[int, list[BodyLoad]]] = []
    for k, act in enumerate(actuators):
        loads: list[BodyLoad] = []
        if isinstance(act, CoordinateActuator):
            if act.coordinate not in names:
                raise InputError(
                    f"actuator {act.name!r} acts on coordinate {act.coordinate!r}, which model "
                    f"{model.name!r} does not have"
                )
            G[:, names.index(act.coordinate), k] = 1.0
            continue
        if isinstance(act, PointActuator):
            b = body_ok(act.body, act)
            loads.append(
                BodyLoad(
                    body=b,
                    force=unit(act.direction, act),  # OpenSim: force·UnitVec3(direction)
                    point=np.array(np.broadcast_to(np.asarray(act.point, float), (nf, 3))),
                    force_frame=ground if act.force_is_global else b,
                    point_frame=ground if act.point_is_global else b,
                    name=act.name,
                )
            )
        elif isinstance(act, TorqueActuator):
            a = body_ok(act.body_a, act)
            bb = body_ok(act.body_b, act)
            ax = unit(act.axis, act)
            frame = ground if act.torque_is_global else a
            for body, sign in ((a, 1.0), (bb, -1.0)):
                if body != ground:
                    loads.append(
                        BodyLoad(
                            body=body,
                            torque=sign * ax,
                            force_frame=frame,
                            point_frame=ground,
                            name=act.name,
                        )
                    )
        else:
            raise ModelError(
                f"actuator {getattr(act, 'name', act)!r}: unsupported type "
                f"{type(act).__name__}; supported: "
                + ", ".join(t.opensim_class for t in ACTUATOR_TYPES)
            )
        per_actuator.append((k, loads))
    if per_actuator:
        # one evaluation of the partial velocities for every point and torque actuator
        Q = idyn.applied_generalized_forces_each(q, [loads for _, loads in per_actuator])
        for g, (k, _) in enumerate(per_actuator):
            G[:, :, k] = Q[:, :, g]
    return G


@dataclasses.dataclass(frozen=True, eq=False)
class ModelTrialData:
    """What a model trial computed before static optimisation (arrays frames-first)."""

    time: FloatArray
    q: FloatArray
    u: FloatArray
    udot: FloatArray
    dof_names: tuple[str, ...]
    moments: FloatArray  # (n_frames, n_dofs) [N·m or N]
    mtu_length: FloatArray  # (n_frames, n_muscles) [m]
    mtu_speed: FloatArray  # (n_frames, n_muscles) [m/s]
    moment_arms: FloatArray  # (n_frames, n_dofs, n_muscles) [m]
    strength: FloatArray  # (n_frames, n_muscles) [N]
    passive_force: FloatArray  # (n_frames, n_muscles) [N]
    actuators: FloatArray  # (n_frames, n_dofs, n_actuators)
    actuator_names: tuple[str, ...]
    generalized_forces_all: FloatArray  # (n_frames, n_coords): ID for every coordinate
    short_mtu: npt.NDArray[np.bool_] | None = None  # (n_frames, n_muscles): L < l_ts


def build_model_problem(
    model: Any,
    kin: Any,
    *,
    external_loads: Any = None,
    actuators: Sequence[Any] = (),
    muscle_mode: str = "rigid_tendon",
    reserves: float | dict[str, float] | None = None,
    activation_bounds: tuple[float, float] | None = None,
    ignore_wrapping: bool = False,
    projection: str = "opensim46",
    dynamics: Any = None,
    geometry: Any = None,
    moment_arm_method: str = "exact",
    compile: bool | str | None = None,
):
    """Everything static optimisation needs from a model trial, and the problem itself.

    Parameters
    ----------
    model
        :class:`~musclesolve.model.Model`.
    kin
        q, u, u̇ (from :func:`trial_kinematics`).
    external_loads
        ExternalLoads (or .xml path) or None.
    actuators
        Non-muscle actuators (e.g. :func:`musclesolve.io.osim.read_force_set`), in order.
    muscle_mode
        ``ideal`` | ``rigid_tendon`` | ``rigid_tendon_passive``.
    reserves
        Optimal moment [N·m] of an extra reserve on every dof (or a mapping dof → optimal
        moment); None: only ``actuators``.
    activation_bounds
        (lower, upper) for every muscle; None: the model's (OpenSim: ``minimum_activation``
        — 0.01 for Millard2012 and Thelen2003 — to 1).
    projection
        Strength projection on the tendon: ``"opensim46"`` (what OpenSim 4.6's static
        optimisation does, the default to reproduce it) or ``"true"`` (the true pennation
        angle); see :func:`musclesolve.muscles.strength.muscle_strength`.
    moment_arm_method
        ``"exact"`` (−∂L/∂q) or ``"opensim"`` (wrap tangent points held fixed, as OpenSim's
        static optimisation); the same for paths without wrapping.
    compile
        Compile the model's CasADi functions to C (:mod:`musclesolve.model.compiled`, cached on
        disk): True, False or "auto"; None: as ``MUSCLESOLVE_COMPILE`` says (default "auto").
    dynamics, geometry
        A prebuilt :class:`~musclesolve.model.dynamics.InverseDynamics` and
        :class:`~musclesolve.model.paths.PathGeometry` of ``model`` (built when omitted; reuse
        them across trials of the same model to skip the build).

    Returns
    -------
    (StaticOptimizationProblem, ModelTrialData)
    """
    from musclesolve.muscles.strength import muscle_strength
    from musclesolve.staticopt import StaticOptimizationProblem
    from musclesolve.trial.inverse_dynamics import body_loads

    names = tuple(model.coordinate_names)
    dofs = tuple(model.independent_coordinate_names)
    idx = [names.index(d) for d in dofs]
    idyn, geo = model_functions(
        model,
        compile=compile,
        ignore_wrapping=ignore_wrapping,
        moment_arm_method=moment_arm_method,
        dynamics=dynamics,
        geometry=geometry,
    )
    loads = body_loads(model, external_loads, kin.time)
    tau_all = idyn.generalized_forces(kin.q, kin.u, kin.udot, loads)
    if model.couplers:
        # SO's own dynamics obey the couplers (OpenSim: forward dynamics with the
        # constraints): dependent coordinates follow their independent ones, and their
        # generalized forces act through the coupling, τ_ind = Cᵀ·τ.
        qc, uc, ac, C = coupled_kinematics(model, kin.q, kin.u, kin.udot)
        tau_so = np.einsum("fji,fj->fi", C, idyn.generalized_forces(qc, uc, ac, loads))
    else:
        qc, uc, C = kin.q, kin.u, None
        tau_so = tau_all
    L, V, R = geo.evaluate(qc, uc)
    params = [m.parameters for m in model.muscles]
    if any(p is None for p in params):
        bad = [m.name for m in model.muscles if m.parameters is None]
        raise InputError(f"muscles without parameters (unsupported class?): {bad}")
    if muscle_mode == "compliant_tendon":
        raise InputError(
            "muscle_mode 'compliant_tendon' is solved by "
            "musclesolve.muscles.compliant.solve_compliant_tendon, not through this pipeline yet"
        )
    ms = muscle_strength(muscle_mode, params, L, V, projection=projection)  # type: ignore[arg-type]
    G_all = actuator_matrix(model, actuators, qc, idyn)
    if C is not None:
        G_all = np.einsum("fji,fjk->fik", C, G_all)
    G = G_all[:, idx, :]
    if activation_bounds is None:
        bounds: Any = so_activation_bounds(model)
    else:
        bounds = activation_bounds
    act_names = tuple(a.name for a in actuators)
    problem = StaticOptimizationProblem.create(
        # the dofs' rows by np.take, C-contiguous (R[:, idx, :] lays the dofs outermost in
        # memory, and the solver's factored rows would copy it at every solve: 0.2 ms on
        # rlu-run's 72 frames)
        np.take(R, idx, axis=1),
        tau_so[:, idx],
        ms.strength,
        passive_force=ms.passive_force if muscle_mode == "rigid_tendon_passive" else None,
        activation_bounds=bounds,
        reserves=reserves,
        other_actuators=G if actuators else None,
        other_actuator_optimal_force=[a.optimal_force for a in actuators] if actuators else None,
        other_actuator_control_bounds=(
            np.array([a.min_control for a in actuators], float),
            np.array([a.max_control for a in actuators], float),
        )
        if actuators
        else (-np.inf, np.inf),
        other_actuator_names=act_names if actuators else None,
        dof_names=dofs,
        muscle_names=tuple(model.muscle_names),
    )
    clash = sorted(set(problem.actuator_names[: problem.n_reserves]) & set(act_names))
    if clash:
        raise InputError(
            f"reserves named like actuators of the force set or model: {', '.join(clash)} "
            "(drop the reserves for those dofs, or the actuators)"
        )
    data = ModelTrialData(
        time=np.asarray(kin.time),
        q=np.asarray(kin.q),
        u=np.asarray(kin.u),
        udot=np.asarray(kin.udot),
        dof_names=dofs,
        moments=tau_so[:, idx],
        mtu_length=L,
        mtu_speed=V,
        moment_arms=R[:, idx, :],
        strength=np.asarray(ms.strength),
        passive_force=np.asarray(ms.passive_force),
        actuators=G,
        actuator_names=act_names,
        generalized_forces_all=tau_all,
        short_mtu=ms.short_mtu,
    )
    return problem, data


#: OpenSim 4.x muscle classes that raise their min_control to minimum_activation.
_MIN_CONTROL_IS_MIN_ACTIVATION = ("Millard2012EquilibriumMuscle", "Thelen2003Muscle")


def so_activation_bounds(model: Any) -> tuple[FloatArray, FloatArray]:
    """Lower and upper activation bounds of each muscle in static optimisation, as OpenSim.

    OpenSim's StaticOptimization bounds every actuator by its ``min_control`` and
    ``max_control`` (``StaticOptimization::record``: ``lowerBounds(j) = act->getMinControl()``,
    OpenSim/Analyses/StaticOptimization.cpp, the same in 3.3 and 4.6). What a muscle's
    min_control is differs between the versions:

    - OpenSim 4.x (model files ``Version`` ≥ 40000): Millard2012EquilibriumMuscle and
      Thelen2003Muscle set ``min_control`` to ``minimum_activation`` (default 0.01) when built
      and refuse a file whose min_control is below it ("Minimum control cannot be less than
      minimum activation", ``extendFinalizeFromProperties``); other classes: min_control if
      the file sets it, else the class's minimum activation.
    - OpenSim 3.3 (``Version`` < 40000): ``Muscle``'s constructor sets min_control 0 and
      max_control 1 (OpenSim/Simulation/Model/Muscle.cpp of the 3.x line) and nothing ties
      min_control to minimum_activation (which only floors the activation dynamics): the
      bound is the file's min_control, else 0 — so 3.3 SO reaches activations below 0.01
      (e.g. 2e-5 in OpenSim's own arm26 standard, std_arm26_StaticOptimization_activation.sto,
      whose model sets min_control 1e-5). Logged at INFO when it applies.

    Raises
    ------
    ModelError
        A 4.x Millard/Thelen muscle whose min_control is below its minimum_activation (OpenSim
        4.6 refuses to load it).
    """
    old = int(str(model.extra.get("osim_version", "40000")) or 40000) < 40000
    lo, hi, loosened = [], [], []
    for m in model.muscles:
        p = m.parameters
        props = m.properties
        mc = float(props["min_control"]) if "min_control" in props else None
        xc = float(props["max_control"]) if "max_control" in props else 1.0
        if old:
            low = 0.0 if mc is None else mc
            # what 4.x would use: at least minimum_activation, itself at least 0.01
            floor = max(p.minimum_activation, 0.01)
            if m.class_name in _MIN_CONTROL_IS_MIN_ACTIVATION and low < floor:
                loosened.append(f"{m.name} {low:g}")
        else:
            low = p.minimum_activation if mc is None else mc
            if m.class_name in _MIN_CONTROL_IS_MIN_ACTIVATION and low < p.minimum_activation:
                raise ModelError(
                    f"muscle {m.name!r}: min_control {low:g} is below its minimum_activation "
                    f"{p.minimum_activation:g} (OpenSim 4.6 refuses this model: 'Minimum "
                    "control cannot be less than minimum activation')"
                )
        lo.append(low)
        hi.append(xc)
    if loosened:
        log.info(
            "OpenSim 3.3 model %s (Version %s): static-optimisation activation lower bounds "
            "are the muscles' min_control as in OpenSim 3.3 (4.x raises them to "
            "minimum_activation): %s",
            model.name,
            model.extra.get("osim_version"),
            ", ".join(loosened),
        )
    return np.array(lo, dtype=float), np.array(hi, dtype=float)


def coupled_kinematics(
    model: Any, q: FloatArray, u: FloatArray, udot: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Kinematics that satisfy the model's CoordinateCouplerConstraints, and the coupling.

    For each coupler q_d = s·f(q_i): q_d = s·f(q_i), u_d = s·f′(q_i)·u_i,
    u̇_d = s·(f′(q_i)·u̇_i + f″(q_i)·u_i²) — what Simbody's constrained dynamics give the
    dependent coordinate in OpenSim's static optimisation (and what its AnalyzeTool's
    assembly makes of q_d, to its tolerance). ``C`` (n_frames, n_coords, n_coords) is
    ∂q/∂q with the dependent rows replaced by s·f′(q_i) in the independent column, so that
    generalized forces on the independent coordinates are Cᵀ·τ (virtual work through the
    coupling).
    """
    q = np.array(q, dtype=np.float64)
    u = np.array(u, dtype=np.float64)
    a = np.array(udot, dtype=np.float64)
    nf, n = q.shape
    C = np.broadcast_to(np.eye(n), (nf, n, n)).copy()
    index = {c: k for k, c in enumerate(model.coordinate_names)}
    for c in model.couplers:
        if len(c.independent) != 1:
            raise ModelError(
                f"CoordinateCouplerConstraint {c.name!r}: {len(c.independent)} independent "
                "coordinates; only one is supported"
            )
        i, d = index[c.independent[0]], index[c.dependent]
        x = q[:, i]
        f1 = c.scale_factor * np.asarray(c.function.derivative(x, 1), dtype=float)
        f2 = c.scale_factor * np.asarray(c.function.derivative(x, 2), dtype=float)
        q[:, d] = c.scale_factor * np.asarray(c.function.f(x), dtype=float)
        u[:, d] = f1 * u[:, i]
        a[:, d] = f1 * a[:, i] + f2 * u[:, i] ** 2
        C[:, d, :] = 0.0
        C[:, d, i] = f1
    return q, u, a, C


def model_functions(
    model: Any,
    *,
    compile: bool | str | None = None,
    ignore_wrapping: bool = False,
    moment_arm_method: str = "exact",
    dynamics: Any = None,
    geometry: Any = None,
) -> tuple[Any, Any]:
    """The :class:`~musclesolve.model.dynamics.InverseDynamics` and
    :class:`~musclesolve.model.paths.PathGeometry` of ``model``; either one given is used as
    it is, the other is built."""
    from musclesolve.model.dynamics import InverseDynamics
    from musclesolve.model.paths import PathGeometry

    idyn = dynamics if dynamics is not None else InverseDynamics(model, compile=compile)
    geo = (
        geometry
        if geometry is not None
        else PathGeometry(
            model,
            idyn.kin,
            ignore_wrapping=ignore_wrapping,
            moment_arm_method=moment_arm_method,
            compile=compile,
        )
    )
    return idyn, geo


# Models read and their functions built, per process (most recent last): a batch worker or a
# script running many trials of one model builds the CasADi functions once (≈ 0.3–0.8 s).
_MODEL_CACHE: collections.OrderedDict[tuple[Any, ...], tuple[Any, Any, Any]] = (
    collections.OrderedDict()
)
_MODEL_CACHE_SIZE = 4


def _model_and_functions(setup: Setup) -> tuple[Any, Any, Any]:
    """(model, InverseDynamics, PathGeometry) of the setup's model file, from the per-process
    cache when the same file (same path, size and modification time) was built with the same
    options; else read and built (the model is immutable, the functions are pure)."""
    from pathlib import Path

    if setup.model is None:
        raise InputError("the setup names no model file")
    p = Path(setup.model)
    key: tuple[Any, ...] | None = None
    try:
        st = p.resolve().stat()
        key = (
            str(p.resolve()),
            st.st_size,
            st.st_mtime_ns,
            setup.compile,
            os.environ.get("MUSCLESOLVE_COMPILE"),
            setup.ignore_wrapping,
            setup.moment_arm_method,
            setup.ignore_unsupported_forces,
        )
    except OSError:
        pass  # _read_model names the problem
    if not setup.model_forces:
        key = None  # rare; not cached, so that every run warns that the forces were removed
    if key is not None and key in _MODEL_CACHE:
        _MODEL_CACHE.move_to_end(key)
        return _MODEL_CACHE[key]
    model = _read_model(p, ignore_unsupported_forces=setup.ignore_unsupported_forces)
    if not setup.model_forces:
        from musclesolve.model.actuators import without_model_forces

        model = without_model_forces(model, f"trial {setup.name}")
    idyn, geo = model_functions(
        model,
        compile=setup.compile,
        ignore_wrapping=setup.ignore_wrapping,
        moment_arm_method=setup.moment_arm_method,
    )
    if key is not None:
        _MODEL_CACHE[key] = (model, idyn, geo)
        while len(_MODEL_CACHE) > _MODEL_CACHE_SIZE:
            _MODEL_CACHE.popitem(last=False)
    return model, idyn, geo


def _read_model(path: Any, *, ignore_unsupported_forces: bool = False) -> Any:
    from pathlib import Path

    p = Path(path)
    if not p.exists():
        raise InputError(f"model file {p} does not exist")
    if p.suffix.lower() == ".osim":
        from musclesolve.io.osim import read_osim

        return read_osim(p, ignore_unsupported_forces=ignore_unsupported_forces)
    if p.suffix.lower() == ".json":
        from musclesolve.io.model_file import read_model_file

        return read_model_file(p)
    raise InputError(f"model file {p}: unsupported extension {p.suffix!r} (.osim or .json)")


def external_load_table(
    model: Any, loads: Sequence[Any], q: FloatArray, kinematics: Any, time: FloatArray
) -> Table | None:
    """The external loads as OpenSim's force file records them (``ExternalForce``'s record
    values, ``ExternalForce::getRecordValues``): per load ``<body>_<name>_Fx Fy Fz`` (force)
    and ``_Tx Ty Tz`` (torque) expressed in ground, ``_px py pz`` (point of application)
    expressed in the body the load is applied to; each present when the load specifies it.

    Parameters
    ----------
    loads
        :class:`~musclesolve.model.dynamics.BodyLoad` objects sampled at ``time``.
    kinematics
        The model's :class:`~musclesolve.model.skeleton.Kinematics` (body poses for loads
        expressed in a body).

    Returns
    -------
    A :class:`~musclesolve.table.Table` (``time_s`` index) or None when there are no loads.
    """
    from musclesolve.table import Table

    if not loads:
        return None
    ground = model.ground_name
    bodies = list(model.body_names)
    poses: tuple[FloatArray, FloatArray] | None = None

    def pose(frame: str) -> tuple[FloatArray, FloatArray]:
        nonlocal poses
        if poses is None:
            poses = kinematics.body_transforms(q)
        R, p = poses
        k = bodies.index(frame)
        return R[:, k], p[:, k]

    def rotate(v: FloatArray, frame: str) -> FloatArray:
        if frame == ground:
            return np.asarray(v, float)
        R, _ = pose(frame)
        return np.einsum("fij,fj->fi", R, v)

    cols: dict[str, FloatArray] = {}
    for ld in loads:
        root = f"{ld.body}_{ld.name}_"
        if ld.force is not None:
            f = rotate(ld.force, ld.force_frame)
            cols.update({root + c: f[:, i] for i, c in enumerate(("Fx", "Fy", "Fz"))})
        if ld.point is not None:
            pt = np.asarray(ld.point, float)
            if ld.point_frame != ground:
                R, o = pose(ld.point_frame)
                pt = np.einsum("fij,fj->fi", R, pt) + o
            if ld.body != ground:  # OpenSim records the point in the body it is applied to
                R, o = pose(ld.body)
                pt = np.einsum("fji,fj->fi", R, pt - o)
            cols.update({root + c: pt[:, i] for i, c in enumerate(("px", "py", "pz"))})
        if ld.torque is not None:
            t = rotate(ld.torque, ld.force_frame)
            cols.update({root + c: t[:, i] for i, c in enumerate(("Tx", "Ty", "Tz"))})
    return Table.from_columns(np.asarray(time, float), "time_s", cols)


def model_force_records(model: Any, dynamics: Any, data: ModelTrialData) -> dict[str, Table]:
    """The model's passive forces as OpenSim's static optimisation records them in its force
    file (its ForceReporter: every Force's ``getRecordValues``, labels of
    :func:`~musclesolve.model.forces.opensim_record_labels`): evaluated at the trial's q and u
    (the couplers' dependent coordinates following theirs, as in SO's dynamics) — OpenSim's SO
    state, whose muscles' overridden forces do not enter these values.

    Returns
    -------
    Force name → a :class:`~musclesolve.table.Table` (``time_s`` index, OpenSim's record
    labels), in ``model.forces`` order; empty when the model has none.
    """
    if not model.forces:
        return {}
    from musclesolve.model.forces import opensim_record_labels
    from musclesolve.table import Table

    q, u = data.q, data.u
    if model.couplers:
        q, u, _, _ = coupled_kinematics(model, data.q, data.u, data.udot)
    rec = dynamics.model_force_evaluator().evaluate(q, u).records
    index = np.asarray(data.time, float)
    return {
        f.name: Table.from_matrix(index, "time_s", opensim_record_labels(f), rec[f.name])
        for f in model.forces
    }


def _trial_reactions(
    model: Any,
    actuators: Sequence[Any],
    *,
    setup: Setup | None = None,
    dynamics: Any = None,
) -> Any:
    """The JointReaction analysis of a trial: the model with exactly the trial's actuators
    (the model's own and the force set's, as combined for SO), none counted twice; ``"all"``
    joints in the model file's JointSet order (OpenSim's), the trial's inverse dynamics
    (``dynamics``) reused for the forward dynamics, the setup's ``compile``."""
    from musclesolve.contact import JointReactionAnalysis

    order = None
    if setup is not None and setup.model is not None and str(setup.model).lower().endswith(".osim"):
        from musclesolve.io.osim import jointset_order

        order = jointset_order(setup.model)
    return JointReactionAnalysis(
        dataclasses.replace(model, actuators=tuple(actuators)),
        joint_order=order,
        dynamics=dynamics,
        compile=None if setup is None else setup.compile,
    )


def _contact_tables(
    setup: Setup,
    model: Any,
    actuators: Sequence[Any],
    sol: Any,
    data: ModelTrialData,
    step: Any,
    dynamics: Any = None,
) -> dict[str, Table]:
    """Joint contact (reaction) tables of the setup's ``[contact]`` joints, from ``sol``."""
    contact: dict[str, Table] = {}
    if not setup.contact_joints and not setup.compartments:
        return contact
    from musclesolve.contact import ActuatorForces
    from musclesolve.trial.inverse_dynamics import body_loads

    step("joint contact forces")
    jra = _trial_reactions(model, actuators, setup=setup, dynamics=dynamics)
    if setup.contact_joints:
        jr = jra.compute(
            data.q,
            data.u,
            ActuatorForces.from_solution(sol, data.time),
            time=data.time,
            external_loads=body_loads(model, setup.external_loads_document(), data.time),
            joints=list(setup.contact_joints),
            on=setup.contact_on,
            in_frame=setup.contact_in_frame,
        )
        table = _reaction_table(jr)
        for spec in jr.specs:
            cols = [c for c in table.columns if c.startswith(spec.label_root)]
            contact[spec.joint] = table.select(cols)
    contact.update(_compartment_tables(setup, jra, sol, data))
    return contact


def _reaction_table(jr: Any) -> Table:
    """A :class:`~musclesolve.contact.JointReactionResult` as ``to_dataframe(body_weights=True)``
    gives it (OpenSim's labels, then ``<root>_resultant_BW`` per reaction), index ``time_s``,
    as a :class:`~musclesolve.table.Table`."""
    from musclesolve.table import Table, hstack

    time = np.asarray(jr.time, dtype=np.float64)
    bw = {
        f"{spec.label_root}_resultant_BW": np.linalg.norm(jr.force[:, i], axis=1) / jr.body_weight
        for i, spec in enumerate(jr.specs)
    }
    return hstack(
        [
            Table.from_matrix(time, "time_s", jr.labels, jr.data),
            Table.from_columns(time, "time_s", bw),
        ]
    )


def _compartment_table(kc: Any) -> Table:
    """A :class:`~musclesolve.contact.KneeCompartments` as ``to_dataframe(body_weights=True)``
    gives it (``medial_N, lateral_N, total_N, adduction_moment_Nm``, then ``*_BW``), index
    ``time_s``, as a :class:`~musclesolve.table.Table`."""
    from musclesolve.table import Table

    if not kc.body_weight > 0:
        raise InputError("no body weight known for these compartment forces")
    cols = {
        "medial_N": np.asarray(kc.medial, dtype=np.float64),
        "lateral_N": np.asarray(kc.lateral, dtype=np.float64),
        "total_N": np.asarray(kc.total, dtype=np.float64),
        "adduction_moment_Nm": np.asarray(kc.adduction_moment, dtype=np.float64),
    }
    for c in ("medial", "lateral", "total"):
        cols[f"{c}_BW"] = cols[f"{c}_N"] / kc.body_weight
    return Table.from_columns(np.asarray(kc.time, dtype=np.float64), "time_s", cols)


def _compartment_tables(setup: Setup, jra: Any, sol: Any, data: ModelTrialData) -> dict[str, Table]:
    """``<knee>_compartments`` tables (medial_N, lateral_N, …) of the setup's compartments."""
    if not setup.compartments:
        return {}
    from musclesolve.contact import ActuatorForces
    from musclesolve.contact.compartments import knee_compartments
    from musclesolve.trial.inverse_dynamics import body_loads

    jr = jra.compute(
        data.q,
        data.u,
        ActuatorForces.from_solution(sol, data.time),
        time=data.time,
        external_loads=body_loads(jra.model, setup.external_loads_document(), data.time),
        joints=list(setup.compartments),
        on="child",
        in_frame="child",
    )
    out = {}
    for joint in setup.compartments:
        pts = model_contact_points(setup, jra.model, joint)
        kc = knee_compartments(
            jr,
            joint,
            intercondylar_distance=setup.intercondylar_distance,
            medial_point=pts.get("medial"),
            lateral_point=pts.get("lateral"),
        )
        out[f"{joint}_compartments"] = _compartment_table(kc)
    return out


def model_contact_points(setup: Setup, model: Any, joint: str) -> dict[str, Any]:
    """The setup's medial and lateral contact points of ``joint`` in its child (tibia) frame
    [m]: given as numbers, or named points of the model file (markers, stations, contact
    spheres, offset frames: :func:`musclesolve.io.osim_points.read_model_points`), which must
    lie on the joint's child body."""
    pts = dict(setup.contact_points.get(joint, {}))
    names = [v for v in pts.values() if isinstance(v, str)]
    if not names:
        return pts
    if setup.model is None or not str(setup.model).lower().endswith(".osim"):
        raise InputError(
            f"[contact] contact_points of {joint!r} name model points ({', '.join(names)}): "
            "that needs an OpenSim model file (.osim)"
        )
    from musclesolve.io.osim_points import read_model_points

    found = read_model_points(setup.model, names)
    child = next((j.child for j in model.joints if j.name == joint), None)
    for k, v in pts.items():
        if isinstance(v, str):
            mp = found[v]
            if mp.body != child:
                raise InputError(
                    f"[contact] contact_points {joint}.{k} = {v!r}: that {mp.kind} is on body "
                    f"{mp.body!r}, not on the knee's child body {child!r}"
                )
            pts[k] = tuple(float(x) for x in mp.location)
    return pts


def _spec_reaction_map(
    spec: Any,
    default_components: str,
    setup: Setup,
    model: Any,
    actuators: Sequence[Any],
    problem: Any,
    data: Any,
) -> Any:
    """The joint reactions a setup's ``joint_load`` or ``[bounds]`` table names (``joints``,
    ``components``, ``on``, ``in_frame``), affine in the problem's variables
    (:func:`musclesolve.contact.criteria.reaction_map`)."""
    from musclesolve.contact.criteria import reaction_map
    from musclesolve.trial.inverse_dynamics import body_loads

    return reaction_map(
        problem,
        _trial_reactions(model, actuators),
        data.q,
        data.u,
        data.udot,
        joints=list(spec["joints"]),
        components=spec.get("components", default_components),
        on=str(spec.get("on", "child")),
        in_frame=str(spec.get("in_frame", "child")),
        external_loads=body_loads(model, setup.external_loads_document(), data.time),
        time=data.time,
    )


def _criterion(
    setup: Setup, model: Any, actuators: Sequence[Any], problem: Any, data: ModelTrialData
) -> Any:
    """The setup's criterion; with ``joint_load`` the contact-aware one (contact.criteria)."""
    crit = make_criterion(setup.criterion)
    if setup.emg:
        crit = _emg_criterion(setup, problem, data, crit)
    jl = setup.joint_load
    if not jl:
        return crit
    from musclesolve.contact.criteria import (
        DEFAULT_JOINT_LOAD_WEIGHT,
        DEFAULT_RESERVE_LIMIT,
        JointLoad,
    )

    rm = _spec_reaction_map(jl, "resultant", setup, model, actuators, problem, data)
    rl = jl.get("reserve_limit", DEFAULT_RESERVE_LIMIT)
    return JointLoad(
        rm,
        weight=float(jl.get("weight", DEFAULT_JOINT_LOAD_WEIGHT)),
        component_weights=jl.get("component_weights"),
        base=crit,
        reserve_limit=None if rl is False else float(rl),
    )


def trial_excitations(setup: Setup, time: FloatArray) -> Any:
    """The [emg] excitations at ``time`` (:class:`musclesolve.signal.emg.MuscleExcitations`)."""
    from musclesolve.io.emg import read_emg
    from musclesolve.signal import emg as E

    o = setup.emg
    rec = read_emg(o["file"])
    band = tuple(o["band_hz"]) if "band_hz" in o else E.DEFAULT_BAND_HZ
    env_hz = float(o.get("envelope_hz", E.DEFAULT_ENVELOPE_HZ))
    processed = bool(o.get("processed", False))
    chans = dict(o["channels"])
    mvc = None
    if "mvc" in o:
        m = read_emg(o["mvc"])
        cols = []
        for c in chans:
            if c not in m.labels:
                raise InputError(f"MVC file {m.path}: no channel {c!r}; channels are {m.labels}")
            cols.append(m.labels.index(c))
        fs = 1.0 / float(np.mean(np.diff(m.time)))
        env = (
            m.values[:, cols]
            if processed
            else E.emg_envelope(m.values[:, cols], fs, band=band, envelope_hz=env_hz)
        )
        mvc = {c: float(env[:, j].max()) for j, c in enumerate(chans)}
    return E.muscle_excitations(
        rec.time,
        rec.values,
        rec.labels,
        chans,
        time,
        mvc_peak=mvc,
        delay=float(o.get("delay_s", E.DEFAULT_DELAY_S)),
        band=band,
        envelope_hz=env_hz,
        processed=processed,
    )


def _emg_criterion(setup: Setup, problem: Any, data: ModelTrialData, crit: Any) -> Any:
    return emg_criterion(setup, problem, data.time, crit)


def emg_criterion(setup: Setup, problem: Any, time: FloatArray, crit: Any) -> Any:
    """The setup's [emg] criterion (EMG tracking, or ``crit`` with EMG-bounded activations)
    with the excitations at ``time``."""
    from musclesolve.staticopt import criteria as C

    ex = trial_excitations(setup, time)
    o = setup.emg
    if o.get("criterion", "tracking") == "bounded":
        return C.EMGBounded(
            muscles=ex.muscle_names,
            excitations=ex.values,
            band=float(o.get("band", C.DEFAULT_EMG_BAND)),
            base=crit,
        )
    return C.EMGTracking(
        muscles=ex.muscle_names,
        excitations=ex.values,
        weight=float(o.get("weight", C.DEFAULT_EMG_TRACKING_WEIGHT)),
        activation_weight=float(o.get("activation_weight", 1.0)),
    )


def emg_band_notes(setup: Setup, crit: Any, problem: Any, sol: Any) -> list[str]:
    """A note for the trial's summary when an EMG-bounded criterion leaves frames unsolved:
    how many, the band each needs (:meth:`~musclesolve.staticopt.criteria.EMGBounded.
    smallest_band`) and the ways out."""
    from musclesolve.staticopt.criteria import EMGBounded

    bad = np.flatnonzero(np.asarray(sol.status) != "optimal")
    if not isinstance(crit, EMGBounded) or not bad.size:
        return []
    need = crit.smallest_band(problem, frames=bad)[bad]
    norm = (
        "normalised to the MVC file"
        if setup.emg.get("mvc")
        else "normalised to each channel's peak in the EMG record, not to an MVC"
    )
    st, n = np.unique(np.asarray(sol.status)[bad], return_counts=True)
    kinds = ", ".join(f"{int(c)} {k}" for k, c in zip(st, n, strict=True))
    fin = need[np.isfinite(need)]
    wider = (
        f"every one of them solves with [emg] band ≥ {np.ceil(fin.max() * 100) / 100:.2f}"
        if fin.size == need.size
        else f"{need.size - fin.size} of them not even without the band (the muscles' own "
        "bounds), the others with [emg] band ≥ "
        + (f"{np.ceil(fin.max() * 100) / 100:.2f}" if fin.size else "–")
    )
    return [
        f"EMG-bounded activations (band δ = {crit.band:g} about the excitations, {norm}): "
        f"{bad.size} of {sol.n_frames} frames cannot produce the moments ({kinds}; the status "
        f"table says why, frame by frame); {wider}. "
        "Ways out: a wider [emg] band, [emg] mvc = <MVC trial> (a trial-peak normalisation "
        "puts each muscle's peak at 1 ± δ whatever the task needs), criterion = "
        '"tracking" (a cost, always solvable), or [optimization] reserves to see how much '
        "moment the band leaves unproduced (reserves above 5–10 % of the peak net moment "
        "mean the band and the moments disagree)."
    ]


def _extra_tables(
    setup: Setup, model: Any, actuators: Sequence[Any], problem: Any, sol: Any, data: Any
) -> dict[str, Table | pd.DataFrame]:
    """EMG excitations and solution-space bounds tables, when the setup asks for them."""
    out: dict[str, Table | pd.DataFrame] = {}
    if setup.emg:
        ex = trial_excitations(setup, data.time)
        out["emg_excitations"] = ex.to_table()
    b = setup.bounds
    if b:
        from musclesolve.staticopt.bounds import solution_bounds

        rm = None
        if b.get("joints"):
            rm = _spec_reaction_map(b, "fy", setup, model, actuators, problem, data)
        near = b.get("near_optimal")
        bd = solution_bounds(
            problem,
            solution=sol,
            reactions=rm,
            muscles=b.get("muscles", "all"),
            actuators=str(b.get("actuators", "fixed")),
            near_optimal=None if near is None else float(near),
            criterion=make_criterion(setup.criterion) if near is not None else None,
        )
        out["bounds_forces"] = bd.muscle_table(data.time)
        if rm is not None:
            out["bounds_contact"] = bd.component_table(data.time)
    return out


def _actuator_units(
    actuators: Sequence[Actuator], coordinate_unit: dict[str, str]
) -> dict[str, str]:
    """The unit of each actuator's generalized force: a CoordinateActuator its coordinate's,
    a PointActuator N, a TorqueActuator N·m."""
    from musclesolve.model.actuators import CoordinateActuator, TorqueActuator

    out = {}
    for a in actuators:
        if isinstance(a, CoordinateActuator):
            out[a.name] = coordinate_unit.get(a.coordinate, "Nm")
        else:
            out[a.name] = "Nm" if isinstance(a, TorqueActuator) else "N"
    return out


def _force_order(setup: Setup) -> tuple[str, ...]:
    """The model file's forces in OpenSim's ForceReporter order
    (:func:`~musclesolve.io.osim.force_order`); () for a model not read from an .osim file."""
    from pathlib import Path

    if setup.model is None:
        return ()
    p = Path(setup.model)
    if p.suffix.lower() != ".osim" or not p.exists():
        return ()
    from musclesolve.io.osim import force_order

    return force_order(p)


def _setup_actuators(setup: Setup, model: Any) -> tuple[Actuator, ...]:
    """The trial's non-muscle actuators: the model's own (unless ``model_actuators`` is false)
    then the force-set file's, whose unset properties take the ``<defaults>`` of the setup and
    model files read before it (:class:`~musclesolve.io.osim.ActuatorDefaults`)."""
    from musclesolve.io.osim import ActuatorDefaults, read_force_set
    from musclesolve.model.actuators import trial_actuators

    force_sets = []
    if setup.actuators is not None:
        defaults = ActuatorDefaults.of(setup.source, setup.model)
        force_sets.append(read_force_set(setup.actuators, defaults=defaults))
    return trial_actuators(
        model.actuators,
        force_sets,
        include_model_actuators=setup.model_actuators,
        muscle_names=model.muscle_names,
        force_names=[f.name for f in model.forces],
        where=f"trial {setup.name}",
    )


def solve_model_trial(setup: Setup) -> TrialResults:
    """Run a model-based trial of a :class:`Setup` (see the module docstring)."""
    from musclesolve.model.dynamics import generalized_force_labels, tree_order
    from musclesolve.staticopt import solve
    from musclesolve.trial.progress import steps

    with steps(6 + bool(setup.contact_joints or setup.compartments), f"trial {setup.name}") as step:
        step("model")
        model, idyn, geo = _model_and_functions(setup)
        step("kinematics")
        kin = trial_kinematics(
            model,
            setup.coordinates,
            lowpass_hz=setup.lowpass_hz,
            time_range=setup.time_range,
            method=setup.processing_method,
            missing_coordinates=setup.missing_coordinates,
        )
        if setup.step_interval > 1:
            # the frames OpenSim's analyses record: the first, those whose row of the states
            # storage is a multiple of step_interval, and the last (analysis_rows)
            from musclesolve.signal.opensim import analysis_rows

            rows = analysis_rows(kin.time.size, kin.first_row, setup.step_interval)
            kin = dataclasses.replace(
                kin, time=kin.time[rows], q=kin.q[rows], u=kin.u[rows], udot=kin.udot[rows]
            )
        step("inverse dynamics, geometry, strength")
        actuators = _setup_actuators(setup, model)
        from musclesolve.trial.inverse_dynamics import body_loads

        ext_loads: Any = setup.external_loads_document()  # read and sampled once (checks too)
        loads = body_loads(model, ext_loads, kin.time)
        problem, data = build_model_problem(
            model,
            kin,
            external_loads=loads,
            actuators=actuators,
            muscle_mode=setup.muscle_mode,
            reserves=setup.reserves,  # type: ignore[arg-type]
            activation_bounds=setup.activation_bounds,
            ignore_wrapping=setup.ignore_wrapping,
            moment_arm_method=setup.moment_arm_method,
            compile=setup.compile,
            dynamics=idyn,
            geometry=geo,
        )
        step("static optimisation")
        criterion = _criterion(setup, model, actuators, problem, data)
        sol = solve(
            problem,
            criterion,
            setup.solver,
            settings=setup.solver_settings or None,
            strict=setup.strict,
        )
        band_notes = emg_band_notes(setup, criterion, problem, sol)
        contact = _contact_tables(setup, model, actuators, sol, data, step, idyn)
        ext = external_load_table(model, loads, data.q, idyn.kin, data.time)
        records = model_force_records(model, idyn, data)
        extra = _extra_tables(setup, model, actuators, problem, sol, data)
        step("checks")
        from musclesolve.trial.checks import model_trial_info

        info = model_trial_info(
            model,
            problem,
            kin,
            external_loads=ext_loads,
            kinematics=getattr(idyn, "kin", None),
            events=setup.events,
            event_threshold_N=setup.event_threshold_N,
            sampled_loads=loads,
        )
    info = dataclasses.replace(info, timings_s=dict(step.timings_s))
    from musclesolve.trial.checks import setup_settings

    notes: list[str] = list(band_notes)
    if data.short_mtu is not None and setup.muscle_mode != "ideal":
        from musclesolve.muscles.strength import describe_short_musculotendon

        note = describe_short_musculotendon(model.muscle_names, data.short_mtu, data.time)
        if note:
            notes.append(note)
    from musclesolve.table import Table, as_table
    from musclesolve.trial.results import TrialResults

    order = tree_order(model)
    names = tuple(model.coordinate_names)
    unit = {c.name: "N" if c.motion_type == "translational" else "Nm" for c in model.coordinates}
    id_table = Table.from_matrix(
        data.time,
        "time_s",
        generalized_force_labels(model),
        data.generalized_forces_all[:, [names.index(c) for c in order]],
    )
    return TrialResults(
        name=setup.name,
        time=data.time,
        solution=sol,
        moments=data.moments,
        inverse_dynamics=id_table,
        contact={k: as_table(v) for k, v in contact.items()},
        external_loads=ext,
        model_forces=records,
        force_order=_force_order(setup),
        extra_tables={k: as_table(v) for k, v in extra.items()},
        settings=setup_settings(setup),
        info=info,
        dof_units=tuple(unit[d] for d in data.dof_names),
        actuator_units=_actuator_units(actuators, unit),
        notes=tuple(notes),
    )
