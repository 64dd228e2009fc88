"""Backend ``"casadi"``: CasADi + IPOPT, for the nonlinear criteria (and usable for every QP).

The NLP is built once per call with the frame data as parameters (A, b, P, q, C, G, h), then
solved frame after frame, each warm-started from the previous frame's primal and dual solution
(IPOPT ``warm_start_init_point``). Objective ½ Σ P z² + qᵀz + Σ C |z|^p, constraints A z = b and
G z ≤ h, bounds lb ≤ z ≤ ub. ``bound_relax_factor`` = 0 keeps the iterates inside the bounds.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from musclesolve.errors import SolverError
from musclesolve.staticopt.backends.base import FAILED, INFEASIBLE, OPTIMAL, BackendResult
from musclesolve.staticopt.frameproblem import FrameProblem

__all__ = ["SETTINGS", "CasadiBackend", "casadi_solve_problem"]

#: IPOPT options (IPOPT's default tol 1e-8 leaves activations off by ~1e-6..1e-5 here).
SETTINGS: dict[str, Any] = {
    "tol": 1e-12,
    "constr_viol_tol": 1e-10,
    "dual_inf_tol": 1e-10,
    "compl_inf_tol": 1e-10,
    "acceptable_iter": 0,  # no "acceptable" early stop
    "bound_relax_factor": 0.0,
    "mu_strategy": "adaptive",
    "max_iter": 1000,
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
    "print_level": 0,
    "sb": "yes",
}

_INFEASIBLE_STATUSES = {"Infeasible_Problem_Detected", "Restoration_Failed"}


def casadi_solve_problem(
    fp: FrameProblem, settings: Mapping[str, Any] | None = None
) -> BackendResult:
    """Solve every frame of ``fp`` with IPOPT through CasADi (one NLP built, warm-started)."""
    try:
        import casadi as ca
    except ImportError as exc:  # pragma: no cover - casadi is a dependency
        raise SolverError("casadi is not installed") from exc
    opts = {**SETTINGS, **(settings or {})}
    nf, ne, nv = fp.A.shape
    ni = fp.n_ineq
    z = ca.SX.sym("z", nv)
    A = ca.SX.sym("A", ne, nv)
    b = ca.SX.sym("b", ne)
    P = ca.SX.sym("P", nv)
    q = ca.SX.sym("q", nv)
    obj = 0.5 * ca.dot(P, z * z) + ca.dot(q, z)
    pars = [ca.vec(A), b, P, q]
    # the power terms on the variables that have them in some frame only: 0·|z|^p has the
    # Hessian 0·p(p−1)|z|^(p−2) = NaN at z = 0 for p < 2 (an actuator at 0 would stop IPOPT)
    powered = (
        np.flatnonzero(np.any(fp.C != 0, axis=0))
        if fp.p is not None and fp.C is not None
        else np.zeros(0, dtype=np.int64)
    )
    if powered.size and fp.p is not None:
        C = ca.SX.sym("C", powered.size)
        obj = obj + ca.dot(C, ca.fabs(z[powered.tolist()]) ** float(fp.p))
        pars.append(C)
    g = [ca.mtimes(A, z) - b]
    if ni:
        G = ca.SX.sym("G", ni, nv)
        h = ca.SX.sym("h", ni)
        g.append(ca.mtimes(G, z) - h)
        pars += [ca.vec(G), h]
    nlp = {"x": z, "p": ca.vertcat(*pars), "f": obj, "g": ca.vertcat(*g)}
    try:
        solver = ca.nlpsol(
            "so", "ipopt", nlp, {"ipopt": opts, "print_time": False, "error_on_fail": False}
        )
    except Exception as exc:
        raise SolverError(f"casadi: could not build the IPOPT solver: {exc}") from exc
    lbg = np.concatenate([np.zeros(ne), np.full(ni, -np.inf)])
    ubg = np.zeros(ne + ni)
    zs = np.zeros((nf, nv))
    lam = np.zeros((nf, ne))
    status = np.full(nf, OPTIMAL)
    reasons = [""] * nf
    iters = np.zeros(nf, dtype=np.int64)
    lo = np.where(np.isfinite(fp.lb), fp.lb, -np.inf)
    hi = np.where(np.isfinite(fp.ub), fp.ub, np.inf)
    x0 = np.clip(0.5 * (np.nan_to_num(lo, neginf=0.0) + np.nan_to_num(hi, posinf=0.0)), lo, hi)[0]
    lam_x0 = np.zeros(nv)
    lam_g0 = np.zeros(ne + ni)
    for f in range(nf):
        pv = [fp.A[f].ravel(order="F"), fp.b[f], fp.P[f], fp.q[f]]
        if powered.size:
            assert fp.C is not None
            pv.append(fp.C[f, powered])
        if ni:
            assert fp.G is not None and fp.h is not None
            pv += [fp.G[f].ravel(order="F"), fp.h[f]]
        try:
            sol = solver(
                x0=x0,
                p=np.concatenate(pv),
                lbx=lo[f],
                ubx=hi[f],
                lbg=lbg,
                ubg=ubg,
                lam_x0=lam_x0,
                lam_g0=lam_g0,
            )
        except Exception as exc:  # any IPOPT failure becomes a frame status
            status[f] = FAILED
            reasons[f] = f"casadi/ipopt: {type(exc).__name__}: {exc}"
            zs[f] = np.clip(x0, lo[f], hi[f])
            continue
        st = solver.stats()
        x = np.asarray(sol["x"]).ravel()
        iters[f] = int(st.get("iter_count", 0))
        if not np.all(np.isfinite(x)):
            status[f] = FAILED
            reasons[f] = f"casadi/ipopt: non-finite solution ({st.get('return_status')})"
            zs[f] = np.clip(x0, lo[f], hi[f])
            continue
        zs[f] = x
        lam[f] = -np.asarray(sol["lam_g"]).ravel()[:ne]
        if not st.get("success", False):
            rs = str(st.get("return_status"))
            status[f] = INFEASIBLE if rs in _INFEASIBLE_STATUSES else FAILED
            reasons[f] = f"casadi/ipopt: {rs}"
        else:
            x0 = x
            lam_x0 = np.asarray(sol["lam_x"]).ravel()
            lam_g0 = np.asarray(sol["lam_g"]).ravel()
    return BackendResult(
        z=zs,
        status=status,
        reasons=reasons,
        lam=lam if fp.G is None else None,
        iterations=iters,
        settings=opts,
    )


class CasadiBackend:
    """Backend ``"casadi"``."""

    name = "casadi"
    kinds = frozenset({"separable_qp", "qp", "nlp"})

    def solve(self, fp: FrameProblem, settings: Mapping[str, Any] | None = None) -> BackendResult:
        return casadi_solve_problem(fp, settings)
