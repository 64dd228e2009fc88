"""Static optimisation: muscle forces from net joint moments, every classic criterion, many
solvers (see :func:`solve`)."""

from musclesolve.staticopt.backends import available_backends, get_backend
from musclesolve.staticopt.criteria import (
    Composite,
    Criterion,
    LinearForce,
    MinMax,
    Power,
    StressPower,
    SumSquares,
    VolumeWeighted,
)
from musclesolve.staticopt.frameproblem import FrameProblem
from musclesolve.staticopt.problem import StaticOptimizationProblem
from musclesolve.staticopt.solution import Solution
from musclesolve.staticopt.solve import choose_backend, solve

__all__ = [
    "Composite",
    "Criterion",
    "FrameProblem",
    "LinearForce",
    "MinMax",
    "Power",
    "Solution",
    "StaticOptimizationProblem",
    "StressPower",
    "SumSquares",
    "VolumeWeighted",
    "available_backends",
    "choose_backend",
    "get_backend",
    "solve",
]
