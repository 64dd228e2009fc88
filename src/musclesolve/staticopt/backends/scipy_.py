"""Backend ``"linprog"``: linear programs with SciPy's HiGHS (``scipy.optimize.linprog``).

Used for the stage-1 LP of min/max and for linear criteria without actuators. The dual values
(HiGHS marginals) are kept in ``extras["duals"]`` so that optimality can be checked by LP duality.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from musclesolve.errors import SolverError
from musclesolve.staticopt.backends.base import FAILED, INFEASIBLE, OPTIMAL, BackendResult
from musclesolve.staticopt.frameproblem import FrameProblem

__all__ = ["SETTINGS", "LinprogBackend", "linprog_solve_problem"]

SETTINGS: dict[str, Any] = {
    "method": "highs",
    # HiGHS' default feasibility tolerances are 1e-7; tighten to what HiGHS accepts.
    "options": {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
}


def linprog_solve_problem(
    fp: FrameProblem, settings: Mapping[str, Any] | None = None
) -> BackendResult:
    """Solve every frame's LP (P = 0) with ``scipy.optimize.linprog``."""
    from scipy.optimize import linprog

    if not fp.is_lp:
        raise SolverError("linprog backend: only linear programs (no quadratic or power terms)")
    opts: dict[str, Any] = {**SETTINGS, **(settings or {})}
    nf, _, nv = fp.A.shape
    z = np.zeros((nf, nv))
    status = np.full(nf, OPTIMAL)
    reasons = [""] * nf
    duals: list[dict[str, np.ndarray] | None] = []
    for f in range(nf):
        bounds = [
            (None if not np.isfinite(lo) else lo, None if not np.isfinite(hi) else hi)
            for lo, hi in zip(fp.lb[f], fp.ub[f], strict=True)
        ]
        res = linprog(
            fp.q[f],
            A_ub=None if fp.G is None else fp.G[f],
            b_ub=None if fp.h is None else fp.h[f],
            A_eq=fp.A[f],
            b_eq=fp.b[f],
            bounds=bounds,
            **opts,
        )
        if res.status == 0:
            z[f] = res.x
            duals.append(
                {
                    "eq": np.asarray(res.eqlin.marginals),
                    "ineq": np.asarray(res.ineqlin.marginals) if fp.G is not None else np.zeros(0),
                    "lower": np.asarray(res.lower.marginals),
                    "upper": np.asarray(res.upper.marginals),
                }
            )
        else:
            status[f] = INFEASIBLE if res.status == 2 else FAILED
            reasons[f] = f"linprog: {res.message}"
            z[f] = np.clip(0.0, fp.lb[f], fp.ub[f])
            duals.append(None)
    return BackendResult(
        z=z, status=status, reasons=reasons, settings=opts, extras={"duals": duals}
    )


class LinprogBackend:
    """Backend ``"linprog"``."""

    name = "linprog"
    kinds = frozenset({"qp"})

    def solve(self, fp: FrameProblem, settings: Mapping[str, Any] | None = None) -> BackendResult:
        return linprog_solve_problem(fp, settings)
