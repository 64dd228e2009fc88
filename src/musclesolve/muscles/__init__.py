"""Muscle mechanics: parameters, Hill-type curves, pennation, strength for static optimisation.

Modules: :mod:`~musclesolve.muscles.parameters` (from .osim elements), :mod:`~.bezier` and
:mod:`~.curves` (Millard2012, Thelen2003, DeGroote2016), :mod:`~.pennation`
(constant thickness), :mod:`~.strength` (rigid-tendon strength and SO modes),
:mod:`~.compliant` (compliant-tendon static optimisation with CasADi, imported lazily).
"""

from musclesolve.muscles.curves import (
    CompositeCurves,
    DeGrooteCurves,
    MillardCurves,
    MuscleCurves,
    ThelenCurves,
    curves_for,
)
from musclesolve.muscles.parameters import (
    SUPPORTED_MUSCLE_CLASSES,
    MuscleParameterArrays,
    MuscleParameters,
    muscle_parameters_from_element,
    stack_parameters,
)
from musclesolve.muscles.strength import (
    MODES,
    MuscleStrength,
    RigidTendonState,
    muscle_strength,
    rigid_tendon_state,
)

__all__ = [
    "MODES",
    "SUPPORTED_MUSCLE_CLASSES",
    "CompositeCurves",
    "DeGrooteCurves",
    "MillardCurves",
    "MuscleCurves",
    "MuscleParameterArrays",
    "MuscleParameters",
    "MuscleStrength",
    "RigidTendonState",
    "ThelenCurves",
    "curves_for",
    "muscle_parameters_from_element",
    "muscle_strength",
    "rigid_tendon_state",
    "stack_parameters",
]
