"""Non-muscle actuators: a small union of frozen dataclasses, one per OpenSim class.

``Actuator = CoordinateActuator | PointActuator | TorqueActuator``; callers tell them apart with
``isinstance`` (or ``match``), never by a class-name string. Each carries OpenSim's name of its
class in the class variable ``opensim_class`` (for messages and for writing files only).

Defaults are OpenSim 4.6's (``constructProperties`` of OpenSim/Actuators/PointActuator.cpp,
TorqueActuator.cpp, CoordinateActuator.cpp; ScalarActuator in
OpenSim/Simulation/Model/Actuator.cpp): optimal force 1, controls unbounded; a PointActuator's
point is the body origin, its direction (1, 0, 0), and both are in the **body** frame
(``point_is_global = force_is_global = false``); a TorqueActuator's axis is (0, 0, 1) in
**ground** (``torque_is_global = true``). What each applies (``implProduceForces``):

- CoordinateActuator: generalized force x·F_opt on its coordinate;
- PointActuator: force x·F_opt·unit(direction) at ``point`` on ``body`` (direction re-expressed
  from the body to ground unless ``force_is_global``; point from ground to the body when
  ``point_is_global``);
- TorqueActuator: torque x·F_opt·unit(axis) on ``body_a`` (re-expressed from body A's frame
  when not ``torque_is_global``) and its opposite on ``body_b``.

Vectors are tuples of three floats [m or 1] so that the actuators compare and hash by value.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, ClassVar, TypeAlias

from musclesolve.errors import MuscleSolveWarning

__all__ = [
    "ACTUATOR_TYPES",
    "Actuator",
    "CoordinateActuator",
    "PointActuator",
    "TorqueActuator",
    "Vec3",
    "trial_actuators",
]

Vec3: TypeAlias = tuple[float, float, float]


@dataclass(frozen=True)
class CoordinateActuator:
    """A generalized force on one coordinate: x·``optimal_force`` [N·m or N]."""

    name: str
    coordinate: str
    optimal_force: float = 1.0
    min_control: float = -math.inf
    max_control: float = math.inf
    opensim_class: ClassVar[str] = "CoordinateActuator"


@dataclass(frozen=True)
class PointActuator:
    """A force x·``optimal_force``·unit(``direction``) [N] at ``point`` [m] on ``body``.

    ``point`` is in the body frame unless ``point_is_global``; ``direction`` in the body frame
    unless ``force_is_global`` (OpenSim's defaults: both false, i.e. body frame).
    """

    name: str
    body: str
    point: Vec3 = (0.0, 0.0, 0.0)
    direction: Vec3 = (1.0, 0.0, 0.0)
    point_is_global: bool = False
    force_is_global: bool = False
    optimal_force: float = 1.0
    min_control: float = -math.inf
    max_control: float = math.inf
    opensim_class: ClassVar[str] = "PointActuator"


@dataclass(frozen=True)
class TorqueActuator:
    """A torque x·``optimal_force``·unit(``axis``) [N·m] on ``body_a``, its opposite on
    ``body_b``; ``axis`` in ground when ``torque_is_global`` (OpenSim's default), else in the
    frame of ``body_a``."""

    name: str
    body_a: str
    body_b: str
    axis: Vec3 = (0.0, 0.0, 1.0)
    torque_is_global: bool = True
    optimal_force: float = 1.0
    min_control: float = -math.inf
    max_control: float = math.inf
    opensim_class: ClassVar[str] = "TorqueActuator"


Actuator: TypeAlias = CoordinateActuator | PointActuator | TorqueActuator

#: The actuator types, for ``isinstance`` checks and error messages.
ACTUATOR_TYPES: tuple[type[CoordinateActuator], type[PointActuator], type[TorqueActuator]] = (
    CoordinateActuator,
    PointActuator,
    TorqueActuator,
)


def trial_actuators(
    model_actuators: Sequence[Actuator],
    force_sets: Sequence[Sequence[Actuator]] = (),
    *,
    include_model_actuators: bool = True,
    muscle_names: Sequence[str] = (),
    force_names: Sequence[str] = (),
    where: str = "",
) -> tuple[Actuator, ...]:
    """The non-muscle actuators of a trial, combined as OpenSim's tools combine them.

    OpenSim's AnalyzeTool (``AbstractTool::updateModelForces``, OpenSim 4.6) appends every
    force-set file's forces to the model's ForceSet when ``replace_force_set`` is false, and
    StaticOptimization with ``use_model_force_set`` true (its default) optimises every
    ScalarActuator of that ForceSet (``StaticOptimizationTarget::prepareToOptimize``): the
    model's own actuators (e.g. the 17 CoordinateActuators of RajagopalLaiUhlrich2023, which
    drive its arms and lumbar joint) come first, then each file's, in order — each actuator
    once.

    Names already taken:

    - a force-set file's actuator whose name the ForceSet already holds (a muscle, a model
      force or actuator, an earlier file's actuator) is not added: ``ForceSet::append(ForceSet&,
      aAllowDuplicateNames = false)`` skips it (OpenSim/Simulation/Model/ForceSet.cpp:165-183
      in opensim-core 0435b08; OpenSim 4.6 on opensim-core's testStaticOptimization
      "testModelWithPassiveForces", whose model and force-set file both hold FX … the
      reserves, optimises each once). OpenSim says nothing; here a
      :class:`~musclesolve.errors.MuscleSolveWarning` names each one;
    - among the model's own (its file holding two components of one name), the later is
      renamed ``<name>_0`` and both are kept, as ``Component::finalizeFromProperties``
      renames duplicate subcomponents (OpenSim/Common/Component.cpp), with a warning.

    Parameters
    ----------
    model_actuators
        The model's own actuators (``Model.actuators``).
    force_sets
        The actuators of each force-set file, in the setup's order.
    include_model_actuators
        False leaves the model's own actuators out (a musclesolve option; OpenSim's tools
        always keep them unless ``replace_force_set`` is true).
    muscle_names, force_names
        The model's muscles (they precede the actuators in OpenSim's ForceSet) and its other
        forces (``Model.forces``: springs, limit forces …), whose names a file's actuator
        cannot take either.
    where
        Prefix of the warnings (e.g. the trial's name).
    """
    out: list[Actuator] = []
    taken = {*muscle_names, *force_names}
    renamed: list[str] = []
    for a in model_actuators if include_model_actuators else ():
        name, count = a.name, 0
        while name in taken:
            name = f"{a.name}_{count}"
            count += 1
        if name != a.name:
            renamed.append(f"{a.name!r} → {name!r}")
            a = replace(a, name=name)
        taken.add(name)
        out.append(a)
    skipped: list[str] = []
    for a in (x for fs in force_sets for x in fs):
        if a.name in taken:
            skipped.append(repr(a.name))
            continue
        taken.add(a.name)
        out.append(a)
    head = f"{where}: " if where else ""
    if renamed:
        warnings.warn(
            head + "model actuators with a name already taken (by a muscle, a force or another "
            "of its actuators) renamed, as OpenSim renames duplicate components (both are "
            "kept): " + ", ".join(renamed),
            MuscleSolveWarning,
            stacklevel=2,
        )
    if skipped:
        warnings.warn(
            head + "force-set actuators not added, their names already taken in the model's "
            "ForceSet (by a muscle, a force, a model actuator or an earlier force-set "
            "actuator; OpenSim's ForceSet::append skips them too, silently): " + ", ".join(skipped),
            MuscleSolveWarning,
            stacklevel=2,
        )
    return tuple(out)


#: The fields of :class:`~musclesolve.model.model.Model` that hold members of OpenSim's
#: ForceSet (what ``replace_force_set`` true removes): muscles, actuators, passive forces.
MODEL_FORCE_FIELDS = ("muscles", "actuators", "forces")


def without_model_forces(model: Any, where: str = "") -> Any:
    """The model with every force of its ForceSet removed — muscles too — as OpenSim's
    AnalyzeTool does with ``replace_force_set`` true before it appends the force-set files.

    ``AbstractTool::updateModelForces`` (OpenSim/Simulation/Model/AbstractTool.cpp, OpenSim
    4.6)::

        if (_replaceForceSet) { model.cleanup(); model.updForceSet().setSize(0); }
        for (...) model.updForceSet().append(ForceSet(_forceSetFiles[i], true));

    so StaticOptimization then optimises the force-set file's actuators only (reserves and
    residuals: the generalized forces of inverse dynamics), and JointReaction applies no
    muscle force. A :class:`~musclesolve.errors.MuscleSolveWarning` says so, naming how many
    muscles and actuators were removed. Forces of the Model's ``<components>``
    (``model.component_forces``) are not in the ForceSet: they stay.
    """
    kept = set(getattr(model, "component_forces", ()))  # <components>: not in the ForceSet
    removed = {
        f: len([x for x in getattr(model, f) if x.name not in kept])
        for f in MODEL_FORCE_FIELDS
        if any(x.name not in kept for x in getattr(model, f))
    }
    if removed:
        warnings.warn(
            (f"{where}: " if where else "")
            + "replace_force_set: the model's forces are removed ("
            + ", ".join(f"{n} {f}" for f, n in removed.items())
            + "), as OpenSim's AbstractTool::updateModelForces does; only the force set's "
            "actuators act (static optimisation has reserves/residuals only)",
            MuscleSolveWarning,
            stacklevel=2,
        )
    out = replace(model, **{f: () for f in MODEL_FORCE_FIELDS})
    if kept:  # the Model's <components>' forces stay
        out = replace(out, forces=tuple(f for f in model.forces if f.name in kept))
    return out
