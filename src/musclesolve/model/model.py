"""The musculoskeletal model: skeleton, constraints, muscles, wrap objects, actuators and the
passive forces (:mod:`musclesolve.model.forces`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from musclesolve.errors import InputError
from musclesolve.model.actuators import Actuator
from musclesolve.model.forces import ModelForce
from musclesolve.model.paths import Muscle, WrapObject
from musclesolve.model.skeleton import Body, Coordinate, CoordinateCoupler, Joint

__all__ = ["Model"]


@dataclass(frozen=True, eq=False)
class Model:
    """A musculoskeletal model (SI units throughout).

    ``joints`` are in topological order (each parent before its children); ``coordinates`` in
    OpenSim's CoordinateSet order, which is the order of the columns of every ``q`` array.
    ``forces`` act in the inverse dynamics, static optimisation and joint reactions as in
    OpenSim's tools (:mod:`musclesolve.model.model_forces`).
    """

    name: str
    source: str
    ground_name: str
    gravity: NDArray[np.float64]
    bodies: tuple[Body, ...]
    joints: tuple[Joint, ...]
    coordinates: tuple[Coordinate, ...]
    couplers: tuple[CoordinateCoupler, ...] = ()
    muscles: tuple[Muscle, ...] = ()
    wrap_objects: tuple[WrapObject, ...] = ()
    actuators: tuple[Actuator, ...] = ()
    #: Passive (non-actuator) forces: ligaments, coordinate limit forces, springs, bushings,
    #: sphere-half-space contacts.
    forces: tuple[ModelForce, ...] = ()
    #: Names of the ``forces`` that were in the OpenSim model's ``<components>`` rather than
    #: its ForceSet: OpenSim's ``forces_to_exclude`` and ``replace_force_set`` do not reach
    #: them (:mod:`musclesolve.model.forces`).
    component_forces: tuple[str, ...] = ()
    credits: str = ""
    publications: str = ""
    extra: dict[str, str] = field(default_factory=dict)

    @property
    def body_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.bodies)

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.coordinates)

    @property
    def muscle_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.muscles)

    @property
    def dependent_coordinate_names(self) -> tuple[str, ...]:
        return tuple(c.dependent for c in self.couplers)

    @property
    def independent_coordinate_names(self) -> tuple[str, ...]:
        """Coordinates that are neither coupled-dependent nor locked (OpenSim's SO columns)."""
        dep = set(self.dependent_coordinate_names)
        return tuple(c.name for c in self.coordinates if c.name not in dep and not c.locked)

    def coordinate_index(self, name: str) -> int:
        try:
            return self.coordinate_names.index(name)
        except ValueError:
            raise InputError(
                f"model {self.name!r} has no coordinate {name!r}; it has "
                f"{list(self.coordinate_names)}"
            ) from None

    def body_index(self, name: str) -> int:
        try:
            return self.body_names.index(name)
        except ValueError:
            raise InputError(
                f"model {self.name!r} has no body {name!r}; it has {list(self.body_names)}"
            ) from None

    def default_q(self) -> NDArray[np.float64]:
        """The coordinates' default values, (n_coords,) [rad or m]."""
        return np.array([c.default_value for c in self.coordinates], dtype=np.float64)
