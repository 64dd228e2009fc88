"""What every backend returns, and the per-frame status codes."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from musclesolve.staticopt.frameproblem import FrameProblem

__all__ = ["FAILED", "INFEASIBLE", "OPTIMAL", "Backend", "BackendResult"]

OPTIMAL = 0
INFEASIBLE = 1  # the backend reports (or suspects) that A z = b cannot be met within the bounds
FAILED = 2


@dataclass
class BackendResult:
    """Per-frame result of a backend.

    z : (n_frames, n_vars) solution (finite; the backend's best point where it did not converge)
    status : (n_frames,) int, OPTIMAL / INFEASIBLE / FAILED
    reasons : list of str, "" where optimal
    lam : (n_frames, n_eq) equality multipliers (cost-gradient convention ∇f = Aᵀλ + …) or None
    iterations : (n_frames,) int or None
    settings : the solver settings actually used
    kkt : (n_frames,) the KKT residual at (z, lam) by the formula of
        :meth:`FrameProblem.kkt_residual`, where the backend computes it itself (else None)
    eq_residual : (n_frames, n_eq) A z − b at z, where the backend computes it itself (else
        None)
    """

    z: np.ndarray
    status: np.ndarray
    reasons: list[str]
    lam: np.ndarray | None = None
    iterations: np.ndarray | None = None
    settings: Mapping[str, Any] = field(default_factory=dict)
    extras: dict[str, Any] = field(default_factory=dict)
    kkt: np.ndarray | None = None
    eq_residual: np.ndarray | None = None


class Backend(Protocol):
    """A solver backend: ``name``, the problem kinds it accepts, and ``solve``."""

    name: str
    kinds: frozenset[str]

    def solve(
        self, fp: FrameProblem, settings: Mapping[str, Any] | None = None
    ) -> BackendResult: ...
