"""Solver backends: a registry keyed by name; each backend imports its library only when used.

Names: ``"batched"`` (the project's own vectorized solver for the separable QP), ``"casadi"``
(CasADi + IPOPT, every criterion), ``"linprog"`` (SciPy HiGHS, linear programs) and the qpsolvers
backends ``"osqp"``, ``"clarabel"``, ``"daqp"``, ``"proxqp"``, ``"quadprog"``, ``"highs"``,
``"piqp"``. An unknown or not installed name raises :class:`SolverNotFoundError` listing what is
available.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable

from musclesolve.errors import SolverNotFoundError
from musclesolve.staticopt.backends.base import (
    FAILED,
    INFEASIBLE,
    OPTIMAL,
    Backend,
    BackendResult,
)

__all__ = [
    "FAILED",
    "INFEASIBLE",
    "KNOWN_BACKENDS",
    "OPTIMAL",
    "QPSOLVERS_NAMES",
    "Backend",
    "BackendResult",
    "available_backends",
    "get_backend",
]

QPSOLVERS_NAMES = ("osqp", "clarabel", "daqp", "proxqp", "quadprog", "highs", "piqp")
# qpsolvers' solver name → the Python module it needs
_QPSOLVERS_MODULES = {
    "osqp": "osqp",
    "clarabel": "clarabel",
    "daqp": "daqp",
    "proxqp": "proxsuite",
    "quadprog": "quadprog",
    "highs": "highspy",
    "piqp": "piqp",
}
KNOWN_BACKENDS = ("batched", "casadi", "linprog", *QPSOLVERS_NAMES)


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def _factory(name: str) -> Callable[[], Backend] | None:
    if name == "batched":
        from musclesolve.staticopt.backends.batched_ import BatchedBackend

        return BatchedBackend
    if name == "casadi":
        if not _installed("casadi"):
            return None
        from musclesolve.staticopt.backends.casadi_ import CasadiBackend

        return CasadiBackend
    if name == "linprog":
        from musclesolve.staticopt.backends.scipy_ import LinprogBackend

        return LinprogBackend
    if name in QPSOLVERS_NAMES:
        if not (_installed("qpsolvers") and _installed(_QPSOLVERS_MODULES[name])):
            return None
        from musclesolve.staticopt.backends.qpsolvers_ import QpsolversBackend

        return lambda: QpsolversBackend(name)
    return None


def available_backends() -> list[str]:
    """Names of the backends that are installed here."""
    return [n for n in KNOWN_BACKENDS if _factory(n) is not None]


def get_backend(name: str) -> Backend:
    """The backend called ``name``; SolverNotFoundError (listing what is installed) otherwise."""
    key = str(name).lower()
    fac = _factory(key) if key in KNOWN_BACKENDS else None
    if fac is None:
        what = "not installed" if key in KNOWN_BACKENDS else "unknown"
        raise SolverNotFoundError(
            f"solver backend {name!r} is {what}; available: {', '.join(available_backends())} "
            f"(known: {', '.join(KNOWN_BACKENDS)})"
        )
    return fac()
