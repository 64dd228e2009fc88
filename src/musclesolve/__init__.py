"""musclesolve: individual muscle forces from human motion.

Inverse dynamics (2D link-segment and OpenSim models), muscle geometry and Hill-type mechanics,
static optimisation with every classic criterion, and joint contact forces.
"""

from musclesolve.errors import (
    FrameWarning,
    InfeasibleFrameError,
    InputError,
    ModelError,
    MuscleSolveError,
    MuscleSolveWarning,
    SolverError,
    SolverNotFoundError,
)

__version__ = "0.1.0"

__all__ = [
    "FrameWarning",
    "InfeasibleFrameError",
    "InputError",
    "ModelError",
    "MuscleSolveError",
    "MuscleSolveWarning",
    "SolverError",
    "SolverNotFoundError",
    "__version__",
]
