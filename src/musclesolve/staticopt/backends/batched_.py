"""The project's own solver for the separable QP, all frames at once in numpy.

Problem, for every frame (P_v > 0, bounds possibly infinite)::

    minimise ½ Σ_v P_v z_v² + q_v z_v   subject to   A z = b,   lb ≤ z ≤ ub

Method: a safeguarded semismooth Newton method on the dual. For a multiplier λ ∈ R^{n_eq} the
Lagrangian's minimiser over the box is explicit,

    z(λ) = clip((Aᵀλ − q) / P, lb, ub),

and the dual function θ(λ) = λᵀb + Σ_v [½ P_v z_v² − (Aᵀλ − q)_v z_v] is concave, piecewise
quadratic and C¹ with ∇θ = b − A z(λ). A generalized Hessian is −A D Aᵀ with D = diag(1/P_v) on
the variables strictly inside their bounds (0 elsewhere). Each iteration solves, for all frames
at once, (A D Aᵀ + εI) d = b − A z(λ) (ε = ``regularization`` × the largest diagonal of
A P⁻¹ Aᵀ keeps the system regular when a dof has no free variable) and takes the largest step
t ∈ {1, ½, ¼, …} that satisfies the Armijo condition on θ (or halves the residual). The start is
the multiplier of the problem without bounds (its z(λ) is the unconstrained solution, clipped).
Once the active set is right the full Newton step solves the reduced equality-constrained QP
exactly (the active-set finish), so the iteration ends with KKT residuals at rounding level.
Stationarity and complementarity hold by construction at every iterate; the stopping test is
‖A z − b‖∞ ≤ ``tol``·(1 + ‖b‖∞). Frames that have not converged after ``max_iter`` iterations
(typically infeasible ones, whose dual is unbounded) are returned with status FAILED;
:func:`musclesolve.staticopt.solve` then tells infeasible frames from failures.

Implementation (what makes it fast; see ``benchmarks/solvers.py``):

- *Sparsity.* Moment-arm matrices are sparse (a muscle crosses 1–3 of 23 dofs). The union over
  frames of the nonzero pattern of A is found once; A's nonzeros are kept as a list (values
  (n_nz, n_frames)), so Aᵀλ and A z cost O(n_nz) per frame, and the dual Hessian
  A D Aᵀ = Σ_v D_v a_v a_vᵀ is assembled from the products a_jv·a_kv of the entries sharing a
  column, computed once (O(Σ_v c_v²) per frame and iteration, c_v = entries of column v) instead
  of O(n_eq² n_vars).
- *Frames last.* Every per-frame quantity is stored with the frames on the *last* axis, so each
  numpy operation runs over contiguous memory of length n_frames, and the small SPD systems are
  solved by a Cholesky factorisation written over that axis (n_eq steps of vector operations
  over all frames; no Python loop over frames, no per-matrix LAPACK calls).
- *Shrinking batch.* Frames leave the batch when they converge; later iterations work only on
  the rest.

References: Qi L, Sun J (1993) A nonsmooth version of Newton's method, Math Program 58:353–367;
the dual approach to separable QPs as in Kiwiel KC (2008) Breakpoint searching algorithms for
the continuous quadratic knapsack problem, Math Program 112:473–491.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.sparse as sp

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


# --------------------------------------------------------------------------- sparse structure
def _min_degree(adj: np.ndarray) -> np.ndarray:
    """A minimum-degree elimination order of a small symmetric boolean adjacency matrix."""
    n = adj.shape[0]
    g = adj.copy()
    np.fill_diagonal(g, False)
    alive = np.ones(n, dtype=bool)
    order = np.empty(n, dtype=np.int64)
    for k in range(n):
        deg = np.where(alive, (g & alive).sum(axis=1), n + 1)
        i = int(np.argmin(deg))
        nb = np.flatnonzero(g[i] & alive)
        g[np.ix_(nb, nb)] = True
        g[nb, nb] = False
        alive[i] = False
        order[k] = i
    return order


try:  # the C kernel behind scipy's CSR @ dense, without the Python-level dispatch per call
    from scipy.sparse._sparsetools import csr_matvecs as _csr_matvecs
except ImportError:  # pragma: no cover - scipy moved it: use the public operator
    _csr_matvecs = None


def _spmm(S: sp.csr_matrix, X: np.ndarray) -> np.ndarray:
    """S @ X for a CSR matrix S and a dense (k, n) array X, as a new C-contiguous array."""
    if _csr_matvecs is None:
        return np.ascontiguousarray(S @ X)
    m, k = S.shape
    n = X.shape[1]
    out = np.zeros((m, n))
    _csr_matvecs(m, k, n, S.indptr, S.indices, S.data, np.ascontiguousarray(X).ravel(), out.ravel())
    return out


def _summing(group: np.ndarray, member: np.ndarray, n_groups: int) -> sp.csr_matrix:
    """CSR matrix S (n_groups, n_members) with S[group[i], member[i]] = 1; ``group`` sorted."""
    indptr = np.searchsorted(group, np.arange(n_groups + 1))
    return sp.csr_matrix(
        (np.ones(member.size), member, indptr), shape=(n_groups, member.size), copy=False
    )


def _sel(idx: np.ndarray) -> slice | np.ndarray:
    """A slice when the sorted indices are a contiguous range (a view instead of a gather)."""
    if idx.size and idx[-1] - idx[0] == idx.size - 1:
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


class _Structure:
    """Index structure of a nonzero pattern of A (its union over the frames), built once.

    The rows (equations) are renumbered in a minimum-degree order of the dual Hessian's pattern
    (less fill in its Cholesky factor). ``row``/``col``: the entries, sorted by column then row;
    ``sum_col``, ``sum_row``, ``sum_pair``: 0/1 sparse matrices that add the entries by column
    (Aᵀλ), by row (A z) and the products of entries sharing a column by Hessian element
    (A D Aᵀ, lower triangle); ``chol``: per column j of the Cholesky factor, the columns k < j
    and the rows i > j where it has structural nonzeros.
    """

    def __init__(self, nz: np.ndarray) -> None:
        ne, nv = nz.shape
        self.ne = ne
        hpat = (nz.astype(np.int64) @ nz.T.astype(np.int64)) > 0
        order = _min_degree(hpat)
        self.perm = order  # internal row i is row order[i] of A
        nzp = nz[order]
        col, row = np.nonzero(nzp.T)  # sorted by column, then (internal) row
        self.row, self.col = row, col
        self.src_row = order[row]  # the entries' rows in A's numbering
        n = col.size
        self.sum_col = _summing(col, np.arange(n), nv)
        by_row = np.lexsort((col, row))
        self.sum_row = _summing(row[by_row], by_row, ne)
        # pairs (a, b) of entries of one column with row[a] ≥ row[b] (a = b included)
        start = np.searchsorted(col, np.arange(nv + 1))
        counts = np.diff(start)
        pa_list, pb_list = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
        for c in np.unique(counts[counts > 0]):
            st = start[:-1][counts == c]
            ia, ib = np.tril_indices(int(c))
            pa_list.append((st[:, None] + ia[None, :]).ravel())
            pb_list.append((st[:, None] + ib[None, :]).ravel())
        pa, pb = np.concatenate(pa_list), np.concatenate(pb_list)
        tgt = row[pa] * ne + row[pb]
        o = np.argsort(tgt, kind="stable")
        self.pair_a, self.pair_b, self.pair_col = pa[o], pb[o], col[pa[o]]
        self.sum_pair = _summing(tgt[o], np.arange(o.size), ne * ne)
        self.diag = np.arange(ne) * (ne + 1)
        # symbolic Cholesky of the Hessian pattern in the internal order
        lpat = hpat[np.ix_(order, order)] | np.eye(ne, dtype=bool)
        for j in range(ne):
            nb = np.flatnonzero(lpat[j + 1 :, j]) + j + 1
            lpat[np.ix_(nb, nb)] = True
        self.chol = []
        for j in range(ne):
            ks = np.flatnonzero(lpat[j, :j])
            rs = np.flatnonzero(lpat[j + 1 :, j]) + j + 1
            k_sel, r_sel = _sel(ks), _sel(rs)
            if isinstance(k_sel, np.ndarray) and isinstance(r_sel, np.ndarray):
                blk: tuple[Any, ...] = np.ix_(r_sel, k_sel)
            else:
                blk = (r_sel, k_sel)
            self.chol.append((k_sel, r_sel, blk, ks.size > 0, rs.size > 0))


_CACHE: dict[tuple[tuple[int, ...], bytes], _Structure] = {}


def _structure(nz: np.ndarray) -> _Structure:
    """The :class:`_Structure` of a pattern, cached (the same model gives the same pattern)."""
    key = (nz.shape, np.packbits(nz).tobytes())
    st = _CACHE.get(key)
    if st is None:
        if len(_CACHE) >= 16:
            _CACHE.pop(next(iter(_CACHE)))
        st = _CACHE[key] = _Structure(nz)
    return st


class _Batch:
    """The frames still iterating: every per-frame array is a row block of one (K, n) array
    with the frames on the last (contiguous) axis, so dropping converged frames is one gather.

    Blocks: ``val`` (n_nz) A's entries by column; ``prod`` (n_pairs) products
    val[pair_a]·val[pair_b]; ``inv_p``, ``q``, ``lb``, ``ub`` (n_vars each); ``b`` and ``h0``
    (n_eq each; h0 the diagonal of A P⁻¹ Aᵀ with every variable free); ``eps`` (the dual
    Hessian's regularization) and ``tol`` (the stopping tolerance on ‖Az − b‖∞).
    """

    val: np.ndarray
    prod: np.ndarray
    inv_p: np.ndarray
    q: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    b: np.ndarray
    h0: np.ndarray
    eps: np.ndarray
    tol: np.ndarray

    def __init__(self, data: np.ndarray, sizes: tuple[int, ...], has_q: bool) -> None:
        self.data, self.sizes, self.has_q = data, sizes, has_q
        names = ("val", "prod", "inv_p", "q", "lb", "ub", "b", "h0", "eps", "tol")
        start = 0
        for name, size in zip(names, sizes, strict=True):
            view = data[start : start + size]
            setattr(self, name, view[0] if name in ("eps", "tol") else view)
            start += size

    @property
    def n(self) -> int:
        return int(self.data.shape[1])

    def take(self, keep: np.ndarray) -> _Batch:
        return _Batch(self.data[:, keep], self.sizes, self.has_q)


class _Ops:
    """A z, Aᵀλ, the dual function and the dual Hessian for a :class:`_Batch`."""

    def __init__(self, st: _Structure) -> None:
        self.st = st

    def at_lam(self, B: _Batch, lam: np.ndarray) -> np.ndarray:
        """y = Aᵀλ − q, (n_vars, n)."""
        y = _spmm(self.st.sum_col, B.val * lam[self.st.row])
        return y - B.q if B.has_q else y

    def a_z(self, B: _Batch, z: np.ndarray) -> np.ndarray:
        """A z, (n_eq, n)."""
        return _spmm(self.st.sum_row, B.val * z[self.st.col])

    def dual(
        self, B: _Batch, lam: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """z(λ), the free mask, the residual b − A z(λ) and u = (Aᵀλ − q)/P."""
        u = self.at_lam(B, lam) * B.inv_p
        z = np.minimum(np.maximum(u, B.lb), B.ub)
        free = z == u  # off its bounds (a variable exactly at a bound counts as free)
        r = B.b - self.a_z(B, z)
        return z, free, r, u

    @staticmethod
    def theta(
        B: _Batch, keep: np.ndarray | slice, lam: np.ndarray, z: np.ndarray, r: np.ndarray
    ) -> np.ndarray:
        """θ(λ) = λᵀ(b − A z) + Σ (½ P z + q) z on the frames ``keep`` (the Lagrangian at z(λ))."""
        return np.einsum("ef,ef->f", lam, r) + np.einsum(
            "vf,vf->f", 0.5 * z / B.inv_p[:, keep] + B.q[:, keep], z
        )

    def hessian(
        self,
        B: _Batch,
        free: np.ndarray | bool,
        u: np.ndarray | None = None,
        r: np.ndarray | None = None,
    ) -> np.ndarray:
        """A diag(free/P) Aᵀ + εI, lower triangle, (n_eq, n_eq, n) (upper triangle: zeros).

        A row without free variables (diagonal exactly 0) would get the Newton step r_j/ε: the
        dual is linear along λ_j there. With ``u`` (the unclipped z) and ``r`` given, its
        diagonal is set instead to |r_j|/δ_j, δ_j the smallest step of λ_j that maximises θ
        along λ_j if only one of the row's variables came off its bound (see
        :meth:`_bound_steps`); the step then goes about to where the row's variables come free.
        """
        st = self.st
        ne, n = st.ne, B.n
        h = _spmm(st.sum_pair, B.prod * (free * B.inv_p)[st.pair_col])
        hd = h[st.diag]
        h[st.diag] = hd + B.eps
        if u is not None and r is not None:
            sing = hd == 0.0
            cols = np.flatnonzero(sing.any(axis=0))
            if cols.size:
                step = self._bound_steps(B, cols, u[:, cols], r[:, cols])
                with np.errstate(divide="ignore", invalid="ignore"):
                    c = np.where(sing[:, cols] & np.isfinite(step), np.abs(r[:, cols]) / step, 0.0)
                h[st.diag[:, None], cols] += np.where(np.isfinite(c), c, 0.0)
        return h.reshape(ne, ne, n)

    def _bound_steps(self, B: _Batch, cols: np.ndarray, u: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Per row j and frame in ``cols``: min over the row's variables v at a bound that
        λ_j moving in the direction of r_j frees, of δ_v + |r_j| P_v / A_jv² (δ_v: the move of
        λ_j that brings u_v to its bound; the second term: the 1-D Newton step once v is free);
        inf where there is none."""
        st = self.st
        val = B.val[:, cols]
        rate = val * B.inv_p[:, cols][st.col]  # ∂u_v/∂λ_j per entry
        ue = u[st.col]
        lb = B.lb[:, cols][st.col]
        ub = B.ub[:, cols][st.col]
        re = r[st.row]
        ds = rate * np.sign(re)
        with np.errstate(divide="ignore", invalid="ignore"):
            lo = (ue <= lb) & (ds > 0)
            hi = (ue >= ub) & (ds < 0)
            gap = np.where(lo, lb - ue, np.where(hi, ue - ub, np.inf)) / np.abs(ds)
            cand = gap + np.abs(re) / (val * rate)
        cand = np.where(lo | hi, cand, np.inf)
        out = np.full((st.ne, cols.size), np.inf)
        np.minimum.at(out, st.row, cand)
        return out

    def solve(self, h: np.ndarray, r: np.ndarray, floor: np.ndarray) -> np.ndarray:
        """Solve H x = r for every frame; H (n, n, nf) SPD, lower triangle used (overwritten).

        Cholesky H = L Lᵀ column by column (each step a few vector operations over the frames,
        only on the structural nonzeros of L), then the two triangular solves. A pivot below
        ``floor`` (nf,) (rounding on a nearly singular system) is raised to it.
        """
        L = h
        for j, (ks, rs, blk, has_k, has_r) in enumerate(self.st.chol):
            if has_k:
                Lj = L[j, ks]
                L[j, j] -= np.einsum("kf,kf->f", Lj, Lj)
            L[j, j] = np.sqrt(np.maximum(L[j, j], floor))
            if has_r:
                if has_k:
                    L[rs, j] -= np.einsum("ikf,kf->if", L[blk], Lj)
                L[rs, j] /= L[j, j]
        y = r
        for j, (ks, _, _, has_k, _) in enumerate(self.st.chol):
            if has_k:
                y[j] -= np.einsum("kf,kf->f", L[j, ks], y[ks])
            y[j] /= L[j, j]
        x = y
        for j in range(len(self.st.chol) - 1, -1, -1):
            _, rs, _, _, has_r = self.st.chol[j]
            if has_r:
                x[j] -= np.einsum("kf,kf->f", L[rs, j], x[rs])
            x[j] /= L[j, j]
        return x


# --------------------------------------------------------------------------- the solver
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

    Parameters
    ----------
    P, q, lb, ub : (n_frames, n_vars)
        Diagonal of the Hessian (> 0), linear cost, bounds (may be infinite).
    A : (n_frames, n_eq, n_vars); b : (n_frames, n_eq)
        Equality rows A z = b.
    lam0 : (n_frames, n_eq), optional
        Starting multipliers (default: those of the problem without bounds).

    Returns
    -------
    z : (n_frames, n_vars), lam : (n_frames, n_eq) with P z + q = Aᵀλ on the free variables,
    converged : (n_frames,) bool, iterations : (n_frames,) int (Newton steps taken)
    """
    z, lam, conv, iters, _ = _solve_core(
        P,
        q,
        A,
        b,
        lb,
        ub,
        lam0=lam0,
        tol=tol,
        max_iter=max_iter,
        regularization=regularization,
        armijo=armijo,
        max_backtracks=max_backtracks,
    )
    return z, lam, conv, iters


def _solve_core(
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
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`solve_separable_qp`, also returning the step halvings per frame."""
    nf, ne, nv = A.shape
    if not np.all(P > 0):
        raise SolverError("batched solver: every variable needs a positive quadratic cost (P > 0)")
    z_out = np.empty((nv, nf))
    lam_out = np.empty((ne, nf))
    conv = np.zeros(nf, dtype=bool)
    iters = np.full(nf, max_iter, dtype=np.int64)
    halvings = np.zeros(nf, dtype=np.int64)
    if nf == 0:
        return z_out.T, lam_out.T, conv, iters, halvings

    st = _structure(np.any(A != 0, axis=0))
    ops = _Ops(st)
    bt = np.ascontiguousarray(b.T[st.perm])
    n_nz, n_pairs = st.row.size, st.pair_a.size
    sizes = (n_nz, n_pairs, nv, nv, nv, nv, ne, ne, 1, 1)
    data = np.empty((sum(sizes), nf))
    B = _Batch(data, sizes, has_q=bool(np.any(q != 0)))
    B.val[:] = A[:, st.src_row, st.col].T
    np.multiply(B.val[st.pair_a], B.val[st.pair_b], out=B.prod)
    np.divide(1.0, P.T, out=B.inv_p)
    B.q[:] = q.T
    B.lb[:] = lb.T
    B.ub[:] = ub.T
    B.b[:] = b.T[st.perm]
    B.tol[:] = tol * (1.0 + np.abs(B.b).max(axis=0, initial=0.0))
    B.h0[:] = 0.0
    B.eps[:] = 0.0
    inv_p, bt = B.inv_p, B.b
    # regularization: relative to the largest diagonal of A P⁻¹ Aᵀ (all variables free)
    h0 = ops.hessian(B, True)
    B.h0[:] = h0.reshape(ne * ne, nf)[st.diag]
    B.eps[:] = regularization * np.maximum(B.h0.max(axis=0), 1.0)
    if lam0 is None:
        # start from the multiplier of the problem without bounds: (A P⁻¹ Aᵀ) λ = b + A P⁻¹ q
        h0.reshape(ne * ne, nf)[st.diag] += B.eps
        rhs = bt + ops.a_z(B, B.q * inv_p) if B.has_q else bt.copy()
        lam = ops.solve(h0, rhs, B.eps)
    else:
        lam = np.array(np.asarray(lam0, dtype=np.float64).T[st.perm])
    if not np.all(np.isfinite(lam)):
        lam = np.where(np.isfinite(lam), lam, 0.0)

    idx = np.arange(nf)
    z, free, r, u = ops.dual(B, lam)
    every = slice(None)
    for it in range(max_iter + 1):
        rn = np.abs(r).max(axis=0)
        done = rn <= B.tol
        if done.any():
            fin = idx[done]
            z_out[:, fin] = z[:, done]
            lam_out[:, fin] = lam[:, done]
            conv[fin] = True
            iters[fin] = it
            keep = ~done
            idx = idx[keep]
            if idx.size == 0:
                break
            B = B.take(keep)
            lam, z, free, r, u = lam[:, keep], z[:, keep], free[:, keep], r[:, keep], u[:, keep]
            rn = rn[keep]
        if it == max_iter:
            break
        d = ops.solve(ops.hessian(B, free, u, r), r.copy(), B.eps)
        slope = np.einsum("ef,ef->f", r, d)
        bad = ~(slope > 0)
        bad |= ~np.isfinite(slope)
        if bad.any():  # safeguard: steepest ascent
            d[:, bad] = r[:, bad]
            slope[bad] = np.einsum("ef,ef->f", r[:, bad], r[:, bad])
        lam_t = lam + d
        z_t, fr_t, r_t, u_t = ops.dual(B, lam_t)
        # accept the full step where it halves the residual, else where θ rises enough
        todo = np.flatnonzero(np.abs(r_t).max(axis=0) > 0.5 * rn)
        if todo.size:
            th0 = ops.theta(B, todo, lam[:, todo], z[:, todo], r[:, todo])
            th1 = ops.theta(B, todo, lam_t[:, todo], z_t[:, todo], r_t[:, todo])
            fail = th1 - th0 < armijo * slope[todo]
            todo, th0 = todo[fail], th0[fail]
            t = 1.0
            for _ in range(max_backtracks):
                if todo.size == 0:
                    break
                t *= 0.5
                halvings[idx[todo]] += 1
                Bs = B.take(todo)
                lt = lam[:, todo] + t * d[:, todo]
                z2, fr2, r2, u2 = ops.dual(Bs, lt)
                lam_t[:, todo], z_t[:, todo], fr_t[:, todo], r_t[:, todo] = lt, z2, fr2, r2
                u_t[:, todo] = u2
                ok2 = ops.theta(Bs, every, lt, z2, r2) - th0 >= armijo * t * slope[todo]
                todo, th0 = todo[~ok2], th0[~ok2]
        lam, z, free, r, u = lam_t, z_t, fr_t, r_t, u_t
    if idx.size:
        z_out[:, idx] = z
        lam_out[:, idx] = lam
    lam_a = np.empty((nf, ne))
    lam_a[:, st.perm] = lam_out.T
    return np.ascontiguousarray(z_out.T), lam_a, conv, iters, halvings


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
    z, lam, conv, iters, halvings = _solve_core(
        fp.P, fp.q, fp.A, fp.b, fp.lb, fp.ub, lam0=lam0, **opts
    )
    status = np.where(conv, OPTIMAL, FAILED)
    reasons = [""] * fp.n_frames
    for i in np.flatnonzero(~conv):
        reasons[i] = (
            f"batched: not converged in {opts['max_iter']} iterations "
            f"(‖Az−b‖∞ = {np.abs(fp.b[i] - fp.A[i] @ z[i]).max():.3g})"
        )
    return BackendResult(
        z=z,
        status=status,
        reasons=reasons,
        lam=lam,
        iterations=iters,
        settings=opts,
        extras={"step_halvings": halvings},
    )
