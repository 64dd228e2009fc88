"""Backends through qpsolvers' ``Problem``/``solve_problem`` API, one frame at a time.

Every backend's tolerances are set explicitly (``SETTINGS``): the defaults of several of them are
far too loose for activations that must agree to 1e-6 (OSQP's eps_abs = eps_rel = 1e-3 misses by
~1e-3). The values were chosen by running ``benchmarks/solvers.py`` (gait10dof18musc- and
gait2392-shaped problems) and checking agreement with the batched solver, which is exact to
rounding (KKT residual ≤ 1e-9); see that script's output for the measured deviations.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

from musclesolve.errors import SolverError
from musclesolve.staticopt.backends.base import FAILED, INFEASIBLE, OPTIMAL, BackendResult
from musclesolve.staticopt.frameproblem import FrameProblem

__all__ = ["QPSOLVERS_BACKENDS", "SETTINGS", "QpsolversBackend", "qpsolvers_solve_problem"]

#: The qpsolvers backends this project knows, with the settings it passes to each.
SETTINGS: dict[str, dict[str, Any]] = {
    # ADMM: defaults eps 1e-3; solution polishing (an active-set refinement) recovers the exact
    # active-set solution when it succeeds.
    "osqp": {
        "eps_abs": 1e-10,
        "eps_rel": 1e-10,
        "max_iter": 100_000,
        "polishing": True,
        "polish_refine_iter": 10,
    },
    # interior point: defaults 1e-8. Looser than 1e-12 misses 1e-6 in activations on the real
    # gait2392 problem (1e-10: 1.9e-4; 1e-12: 4e-6, its reserves' controls reach ~100). On rare
    # frames 1e-12 is out of reach and Clarabel stops "AlmostSolved" (its reduced tolerances met):
    # accepted when the solution satisfies the equality rows (see _ALMOST_SOLVED).
    "clarabel": {
        "tol_gap_abs": 1e-12,
        "tol_gap_rel": 1e-12,
        "tol_feas": 1e-12,
        "tol_ktratio": 1e-10,
        "max_iter": 200,
    },
    # dual active set: exact up to its tolerances (default primal_tol 1e-6).
    "daqp": {"primal_tol": 1e-12, "dual_tol": 1e-12},
    # HiGHS QP (active set); 1e-10 is the smallest tolerance HiGHS accepts.
    # its QP solver regularises the Hessian by qp_regularization_value (default 1e-7, which
    # moves activations by ~3e-6): set to 1e-12.
    "highs": {
        "primal_feasibility_tolerance": 1e-10,
        "dual_feasibility_tolerance": 1e-10,
        "qp_regularization_value": 1e-12,
    },
    # interior point (defaults 1e-8).
    "piqp": {
        "eps_abs": 1e-12,
        "eps_rel": 1e-12,
        "eps_duality_gap_abs": 1e-12,
        "eps_duality_gap_rel": 1e-12,
    },
    # proximal augmented Lagrangian (default eps_abs 1e-5).
    "proxqp": {"eps_abs": 1e-12, "eps_rel": 0.0, "max_iter": 10_000},
    # Goldfarb–Idnani dual active set, dense, no tolerance parameter: exact to rounding;
    # needs a positive definite P (no LPs, no variables without quadratic cost).
    "quadprog": {},
}
QPSOLVERS_BACKENDS = tuple(SETTINGS)
_SPARSE = {"osqp", "clarabel", "highs", "piqp"}
#: Backend statuses accepted as solved when the equality rows hold to _ALMOST_TOL·(1 + ‖b‖∞).
_ALMOST_SOLVED = {"clarabel": "AlmostSolved"}
_ALMOST_TOL = 1e-9
_WARM_START = {"osqp", "proxqp"}  # the others ignore initvals (HiGHS warns)


def qpsolvers_solve_problem(
    fp: FrameProblem,
    solver: str,
    settings: Mapping[str, Any] | None = None,
    initvals: np.ndarray | None = None,
) -> BackendResult:
    """Solve every frame of ``fp`` with the qpsolvers backend ``solver``.

    Each frame is one ``qpsolvers.Problem(P, q, G, h, A, b, lb, ub)``; the previous frame's
    solution is passed as ``initvals`` (used by the solvers that accept a warm start).
    A frame the solver does not solve gets status INFEASIBLE (``found`` False) or FAILED (an
    exception from the solver, with its message), not an exception.
    """
    try:
        import qpsolvers
        import scipy.sparse as sp
    except ImportError as exc:  # pragma: no cover - qpsolvers is a dependency
        raise SolverError("qpsolvers is not installed") from exc
    if fp.kind == "nlp":
        raise SolverError(f"qpsolvers backend {solver!r}: power terms need the 'casadi' backend")
    opts = dict(SETTINGS.get(solver, {}))
    opts.update(settings or {})
    nf, ne, nv = fp.A.shape
    z = np.zeros((nf, nv))
    lam = np.zeros((nf, ne))
    status = np.full(nf, OPTIMAL)
    reasons = [""] * nf
    sparse = solver in _SPARSE
    x0 = initvals if solver in _WARM_START else None
    n_almost = 0
    for f in range(nf):
        P = np.diag(fp.P[f])
        A = fp.A[f]
        G = None if fp.G is None else fp.G[f]
        h = None if fp.h is None else fp.h[f]
        if sparse:
            P = sp.csc_matrix(P)
            A = sp.csc_matrix(A)
            G = None if G is None else sp.csc_matrix(G)
        prob = qpsolvers.Problem(P, fp.q[f], G, h, A, fp.b[f], fp.lb[f], fp.ub[f])
        try:
            with warnings.catch_warnings():
                # qpsolvers/backends warn about non-convergence; it is reported in the status
                warnings.simplefilter("ignore", PendingDeprecationWarning)
                warnings.simplefilter("ignore", UserWarning)
                sol = qpsolvers.solve_problem(prob, solver=solver, initvals=x0, **opts)
        except Exception as exc:  # any backend failure becomes a frame status
            status[f] = FAILED
            reasons[f] = f"{solver}: {type(exc).__name__}: {exc}"
            z[f] = np.clip(0.0, fp.lb[f], fp.ub[f])
            continue
        if (
            not sol.found
            and sol.x is not None
            and solver in _ALMOST_SOLVED
            and str(sol.extras.get("status", "")).endswith(_ALMOST_SOLVED[solver])
            and np.all(np.isfinite(sol.x))
            and np.max(np.abs(fp.A[f] @ sol.x - fp.b[f]), initial=0.0)
            <= _ALMOST_TOL * (1.0 + np.max(np.abs(fp.b[f]), initial=0.0))
        ):
            sol.found = True
            n_almost += 1
        if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
            status[f] = INFEASIBLE
            st = sol.extras.get("status", "") if isinstance(sol.extras, dict) else ""
            reasons[f] = f"{solver}: no solution found (found={sol.found}; status {st})"
            z[f] = np.clip(0.0, fp.lb[f], fp.ub[f])
            continue
        z[f] = sol.x
        if sol.y is not None and np.all(np.isfinite(sol.y)):
            lam[f] = -np.asarray(sol.y)  # qpsolvers: ∇f + Aᵀy + … = 0
        if solver in _WARM_START:
            x0 = sol.x
    return BackendResult(
        z=z,
        status=status,
        reasons=reasons,
        lam=None,
        settings=opts,
        extras={"y": -lam, "almost_solved_frames": n_almost},
    )


class QpsolversBackend:
    """Backend ``name`` (one of :data:`QPSOLVERS_BACKENDS`) through qpsolvers."""

    kinds = frozenset({"separable_qp", "qp"})

    def __init__(self, name: str) -> None:
        self.name = name

    def solve(self, fp: FrameProblem, settings: Mapping[str, Any] | None = None) -> BackendResult:
        return qpsolvers_solve_problem(fp, self.name, settings)
