"""The project's own solver for the separable QP, all frames at once in numpy.

Problem, for every frame (P_v > 0, bounds possibly infinite)::

    minimise ½ Σ_v P_v z_v² + q_v z_v   subject to   A z = b,   lb ≤ z ≤ ub

Method: a safeguarded semismooth Newton method on the dual. For a multiplier λ ∈ R^{n_eq} the
Lagrangian's minimiser over the box is explicit,

    z(λ) = clip((Aᵀλ − q) / P, lb, ub),

and the dual function θ(λ) = λᵀb + Σ_v [½ P_v z_v² − (Aᵀλ − q)_v z_v] is concave, piecewise
quadratic and C¹ with ∇θ = b − A z(λ). A generalized Hessian is −A D Aᵀ with D = diag(1/P_v) on
the variables strictly inside their bounds (0 elsewhere). Each iteration solves, for all frames
at once, (A D Aᵀ + εI) d = b − A z(λ) (batched small dense solves; ε = ``regularization`` ×
the largest diagonal of A P⁻¹ Aᵀ keeps the system regular when a dof has no free variable) and
takes the largest step t ∈ {1, ½, ¼, …} that satisfies the Armijo condition on θ (or halves the
residual). Once the active set is right the full Newton step solves the reduced equality-
constrained QP exactly (the active-set finish), so the iteration ends with KKT residuals at
rounding level. Stationarity and complementarity hold by construction at every iterate; the
stopping test is ‖A z − b‖∞ ≤ ``tol``·(1 + ‖b‖∞). Frames that have not converged after
``max_iter`` iterations (typically infeasible ones, whose dual is unbounded) are returned with
status FAILED; :func:`musclesolve.staticopt.solve` then tells infeasible frames from failures.

References: Qi L, Sun J (1993) A nonsmooth version of Newton's method, Math Program 58:353–367;
the dual approach to separable QPs as in Kiwiel KC (2008) Breakpoint searching algorithms for
the continuous quadratic knapsack problem, Math Program 112:473–491.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from musclesolve.errors import SolverError
from musclesolve.staticopt.backends.base import FAILED, OPTIMAL, BackendResult
from musclesolve.staticopt.frameproblem import FrameProblem

__all__ = ["DEFAULT_SETTINGS", "BatchedBackend", "batched_solve_problem", "solve_separable_qp"]

DEFAULT_SETTINGS: dict[str, Any] = {
    "tol": 1e-13,  # stop when ‖Az − b‖∞ ≤ tol·(1 + ‖b‖∞)
    "max_iter": 100,
    "regularization": 1e-12,  # relative to the largest diagonal of A P⁻¹ Aᵀ
    "armijo": 1e-4,
    "max_backtracks": 50,
}


def _dual_value(
    lam: np.ndarray,
    A: np.ndarray,
    b: np.ndarray,
    P: np.ndarray,
    q: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """θ(λ), z(λ), the free mask and the residual b − A z(λ)."""
    y = np.einsum("fev,fe->fv", A, lam) - q
    u = y / P
    z = np.clip(u, lb, ub)
    free = (u > lb) & (u < ub)
    theta = np.einsum("fe,fe->f", lam, b) + np.sum(0.5 * P * z * z - y * z, axis=1)
    r = b - np.einsum("fev,fv->fe", A, z)
    return theta, z, free, r


def solve_separable_qp(
    P: np.ndarray,
    q: np.ndarray,
    A: np.ndarray,
    b: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    *,
    lam0: np.ndarray | None = None,
    tol: float = DEFAULT_SETTINGS["tol"],
    max_iter: int = DEFAULT_SETTINGS["max_iter"],
    regularization: float = DEFAULT_SETTINGS["regularization"],
    armijo: float = DEFAULT_SETTINGS["armijo"],
    max_backtracks: int = DEFAULT_SETTINGS["max_backtracks"],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Solve every frame's separable QP (see the module docstring).

    Returns
    -------
    z : (n_frames, n_vars), lam : (n_frames, n_eq) with P z + q = Aᵀλ on the free variables,
    converged : (n_frames,) bool, iterations : (n_frames,) int
    """
    nf, ne, nv = A.shape
    if not np.all(P > 0):
        raise SolverError("batched solver: every variable needs a positive quadratic cost (P > 0)")
    if lam0 is None:
        # start from the multiplier of the problem without bounds: (A P⁻¹ Aᵀ) λ = b + A P⁻¹ q
        AP = A / P[:, None, :]
        H0 = np.matmul(AP, np.transpose(A, (0, 2, 1)))
        s0 = np.max(np.diagonal(H0, axis1=1, axis2=2), axis=1, initial=0.0)
        H0 += (regularization * np.maximum(s0, 1.0))[:, None, None] * np.eye(ne)
        rhs = b + np.einsum("fev,fv->fe", AP, q)
        lam = np.linalg.solve(H0, rhs[:, :, None])[:, :, 0]
    else:
        lam = np.array(lam0, dtype=np.float64)
    z_out = np.empty((nf, nv))
    lam_out = lam.copy()
    conv = np.zeros(nf, dtype=bool)
    iters = np.zeros(nf, dtype=np.int64)
    tol_f = tol * (1.0 + np.abs(b).max(axis=1, initial=0.0))
    scale = np.max(np.einsum("fev,fev->fe", A, A / P[:, None, :]), axis=1, initial=0.0)
    eps = regularization * np.maximum(scale, 1.0)
    if not np.all(np.isfinite(lam)):
        lam = np.where(np.isfinite(lam), lam, 0.0)
    eye = np.eye(ne)

    idx = np.arange(nf)
    cA, cb, cP, cq, clb, cub, ceps, ctol = A, b, P, q, lb, ub, eps, tol_f
    theta, z, free, r = _dual_value(lam, cA, cb, cP, cq, clb, cub)
    for it in range(max_iter + 1):
        rn = np.abs(r).max(axis=1, initial=0.0)
        done = rn <= ctol
        if done.any():
            z_out[idx[done]] = z[done]
            lam_out[idx[done]] = lam[done]
            conv[idx[done]] = True
            iters[idx[done]] = it
            keep = ~done
            idx = idx[keep]
            if idx.size == 0:
                break
            cA, cb, cP, cq, clb, cub = cA[keep], cb[keep], cP[keep], cq[keep], clb[keep], cub[keep]
            ceps, ctol, lam, theta, z, free, r, rn = (
                ceps[keep],
                ctol[keep],
                lam[keep],
                theta[keep],
                z[keep],
                free[keep],
                r[keep],
                rn[keep],
            )
        if it == max_iter:
            break
        D = free / cP
        H = np.matmul(cA * D[:, None, :], np.transpose(cA, (0, 2, 1)))
        H += ceps[:, None, None] * eye
        d = np.linalg.solve(H, r[:, :, None])[:, :, 0]
        slope = np.einsum("fe,fe->f", r, d)
        bad = ~(np.isfinite(slope) & (slope > 0))
        if bad.any():  # safeguard: steepest ascent
            d[bad] = r[bad]
            slope[bad] = np.einsum("fe,fe->f", r[bad], r[bad])
        t = np.ones(idx.size)
        lam_t = lam + d
        th_t, z_t, fr_t, r_t = _dual_value(lam_t, cA, cb, cP, cq, clb, cub)
        ok = (th_t - theta >= armijo * t * slope) | (
            np.abs(r_t).max(axis=1, initial=0.0) <= 0.5 * rn
        )
        todo = np.flatnonzero(~ok)
        for _ in range(max_backtracks):
            if todo.size == 0:
                break
            t[todo] *= 0.5
            lt = lam[todo] + t[todo, None] * d[todo]
            th2, z2, fr2, r2 = _dual_value(
                lt, cA[todo], cb[todo], cP[todo], cq[todo], clb[todo], cub[todo]
            )
            lam_t[todo], th_t[todo], z_t[todo], fr_t[todo], r_t[todo] = lt, th2, z2, fr2, r2
            ok2 = th2 - theta[todo] >= armijo * t[todo] * slope[todo]
            todo = todo[~ok2]
        lam, theta, z, free, r = lam_t, th_t, z_t, fr_t, r_t
    if idx.size:
        z_out[idx] = z
        lam_out[idx] = lam
        iters[idx] = max_iter
    return z_out, lam_out, conv, iters


class BatchedBackend:
    """Backend ``"batched"``: :func:`solve_separable_qp` on every frame at once."""

    name = "batched"
    kinds = frozenset({"separable_qp"})

    def solve(self, fp: FrameProblem, settings: Mapping[str, Any] | None = None) -> BackendResult:
        return batched_solve_problem(fp, settings)


def batched_solve_problem(
    fp: FrameProblem, settings: Mapping[str, Any] | None = None, lam0: np.ndarray | None = None
) -> BackendResult:
    """Solve a separable :class:`FrameProblem` with the batched semismooth Newton method."""
    opts = dict(DEFAULT_SETTINGS)
    unknown = set(settings or {}) - set(opts)
    if unknown:
        raise SolverError(
            f"batched solver: unknown settings {sorted(unknown)}; known: {sorted(opts)}"
        )
    opts.update(settings or {})
    if fp.kind != "separable_qp":
        raise SolverError(
            f"batched solver handles separable QPs only (got a {fp.kind!r} problem: inequality "
            "rows, power terms or variables without quadratic cost)"
        )
    z, lam, conv, iters = solve_separable_qp(
        fp.P, fp.q, fp.A, fp.b, fp.lb, fp.ub, lam0=lam0, **opts
    )
    status = np.where(conv, OPTIMAL, FAILED)
    reasons = [
        ""
        if c
        else f"batched: not converged in {opts['max_iter']} iterations "
        f"(‖Az−b‖∞ = {np.abs(fp.b[i] - fp.A[i] @ z[i]).max():.3g})"
        for i, c in enumerate(conv)
    ]
    return BackendResult(
        z=z, status=status, reasons=reasons, lam=lam, iterations=iters, settings=opts
    )
