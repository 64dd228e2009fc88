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
A P⁻¹ Aᵀ keeps the system regular when a dof has no free variable). A row without any free
variable gets instead the secant curvature of θ along λ_j up to where its variables come free
(``_Ops.curvature_floor``). The full Newton step is taken where it halves ‖b − A z‖∞ (with the
setting ``monotone``, only where θ also still rises at its end); elsewhere an exact line
search: φ(t) = θ(λ + t d) is concave and piecewise quadratic, its maximiser is the root of the
piecewise-linear φ', found from the sorted breakpoints (where a variable reaches or leaves a
bound; the slope of φ' of the variables free for every t, such as an elastic problem's slacks,
is kept exact). A frame that passes the stopping test is tested again at u = (Aᵀλ − q)/P
where the u updated by the steps has drifted from it (``DRIFT_TOL``). The start is the
multiplier of the problem without bounds (its z(λ) is the unconstrained solution, clipped).
Once the active set is right the full Newton step solves the reduced equality-constrained QP
exactly (the active-set finish), so the iteration ends with KKT residuals at rounding level.
Stationarity and complementarity hold by construction at every iterate; the stopping test is
‖A z − b‖∞ ≤ ``tol``·(1 + ‖b‖∞) and a duality gap |λᵀ(b − A z)| ≤ √tol·(1 + |f(z)|), which
on ordinary frames holds with the first (``_kernels.GAP_TOL_POWER``). Frames that have not
converged after ``max_iter`` iterations (typically infeasible ones, whose dual is unbounded) are
returned with status FAILED;
:func:`musclesolve.staticopt.solve` then tells infeasible frames from failures.

Two engines run this method (setting ``engine``):

- ``"compiled"``: :mod:`musclesolve.staticopt._kernels`,
  in machine code with a sparse Cholesky factor in a fill-reducing order, 16–32 frames side by
  side (runs of consecutive frames, one per lane of its vector arithmetic), optionally
  warm-started from the lane's previous frame's multiplier (a trial is smooth in time: a
  fifth to a third fewer Newton steps on the reference gait trials) and split over threads by
  blocks of frames. It reads A from its factored form (``FrameProblem.rows``) without building
  it. Its machine code is compiled by the package's build and shipped in the wheel
  (:mod:`musclesolve.staticopt._precompiled`); a package built elsewhere (another CPU or
  Numba version) compiles it on first use (about 20 s on a 2-core machine), cached on disk.
  Loading it costs Numba's start-up, about a second per process.
- ``"numpy"``: all frames at once in numpy, described below; the fallback without Numba.
- ``"auto"`` (the default): the numpy engine while the work this process has solved stays
  below what loading the compiled kernels costs, the compiled engine from then on and for
  larger problems (:func:`musclesolve.staticopt._accel.use_compiled`): a single gait trial
  from the command line (0.015–0.12 s in numpy) does not pay a second to load Numba's
  kernels, and a batch of trials loads them once.

Both take the same steps from the same start (tested), so they agree to rounding.

Implementation of the numpy engine (what makes it fast; see ``benchmarks/solvers.py``):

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
- *Shrinking batch.* Frames are recorded when they converge and leave the batch once they are
  a quarter of it (copying the batch for a few frames costs more than carrying them through
  one more iteration); later iterations work only on the rest. With few frames left (≲ 150)
  a Hessian without independent blocks is solved by LAPACK frame by frame (``np.linalg.solve``
  on the stacked matrices: one numpy call instead of the sweeps' tens, whose fixed cost
  dominates there).
- *Real models.* Moment arms of rounding size (1e-18–1e-15 m: a muscle on a pelvis dof it does
  not cross) are kept in A z and Aᵀλ but left out of the dual Hessian (``hessian_drop_tol``), so
  its pattern splits into independent blocks (pelvis residuals, each leg, the lumbar joint),
  solved as a stack of small dense systems over (blocks × frames). Weak actuators (optimal force
  1 N·m beside muscles of 1000 N) make the plain Newton step of a row whose muscles are at
  their bounds overshoot by orders of magnitude: the exact line search replaces the backtracking
  (gait2392: 54 step halvings per frame before, none now).

References: Qi L, Sun J (1993) A nonsmooth version of Newton's method, Math Program 58:353–367;
the dual approach to separable QPs as in Kiwiel KC (2008) Breakpoint searching algorithms for
the continuous quadratic knapsack problem, Math Program 112:473–491.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from musclesolve.errors import SolverError
from musclesolve.staticopt import _accel
from musclesolve.staticopt._graph import connected_components
from musclesolve.staticopt.backends.base import FAILED, OPTIMAL, BackendResult
from musclesolve.staticopt.frameproblem import EqualityRows, FrameProblem

__all__ = ["DEFAULT_SETTINGS", "BatchedBackend", "batched_solve_problem", "solve_separable_qp"]

DEFAULT_SETTINGS: dict[str, Any] = {
    "tol": 1e-13,  # stop when ‖Az − b‖∞ ≤ tol·(1 + ‖b‖∞)
    "max_iter": 100,
    "regularization": 1e-12,  # relative to the largest diagonal of A P⁻¹ Aᵀ
    # entries of A below this fraction of their row's largest (|A_jv|/√P_v, over the frames)
    # are left out of the dual Hessian only (rounding-level moment arms; see _hessian_pattern)
    "hessian_drop_tol": 1e-10,
    # "compiled": the Numba kernel (frames side by side in machine code, staticopt/_kernels.py);
    # "numpy": all frames at once in numpy; "auto": compiled when Numba is installed and loading
    # its kernels pays for this process (staticopt._accel.use_compiled), else numpy
    "engine": "auto",
    # compiled engine only: start each frame from the previous frame's multiplier (in its run
    # of frames: each run's first frame starts cold) when that is already close (see
    # staticopt._kernels.WARM_ACCEPT); the numpy engine always starts cold
    "warm_start": True,
    # compiled engine only: threads over blocks of frames ("auto": the cores this process may
    # use, as many as the problem's size pays for; see _WORK_PER_THREAD)
    "threads": "auto",
    # take the full Newton step only where the dual function still rises at its end (else the
    # exact line search): the dual never falls, so on a strongly concave dual (the elastic
    # problem of solve's least-violation re-solve, which sets it) the iterates stay bounded
    # and converge; off by default (1.4–3.6× the line searches on the benchmark problems)
    "monotone": False,
}
ENGINES = ("auto", "compiled", "numpy")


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


class _Summing:
    """The 0/1 matrix S (n_groups, n_members) with S[group[i], member[i]] = 1 (``group``
    sorted), applied as ``S @ X``: the sums of the rows of a dense (n_members, n) X by group.

    Numpy only (no SciPy import on a static optimisation's path). The groups are ordered by
    decreasing size and X's rows gathered rank by rank (every group's first member, then every
    second member, ...), so the sum is a few in-place additions of contiguous slices: rank r
    adds to the first ``counts[r]`` groups. Each group's rows are added one after the other in
    member order, starting from +0.0, as a CSR product's accumulator does: the two agree bit
    for bit (``np.add.reduceat`` does not: it may sum pairwise). Empty groups give 0.
    """

    def __init__(self, group: np.ndarray, member: np.ndarray, n_groups: int) -> None:
        group = np.asarray(group, dtype=np.int64)
        member = np.asarray(member, dtype=np.int64)
        self.shape = (int(n_groups), int(member.size))
        size = np.bincount(group, minlength=n_groups)
        start = np.concatenate(([0], np.cumsum(size)))
        by_size = np.argsort(-size, kind="stable")  # groups, largest first
        top = int(size.max(initial=0))
        # per rank r: the members of rank r of the groups with more than r members
        self.counts = [int(np.count_nonzero(size > r)) for r in range(top)]
        parts = [member[start[by_size[:c]] + r] for r, c in enumerate(self.counts)]
        gather = np.concatenate(parts) if parts else np.zeros(0, np.int64)
        # None: already in that order, no gather
        self.gather = None if np.array_equal(gather, np.arange(member.size)) else gather
        # row g of the result is row place[g] of the accumulator (n_active: an extra zero row)
        n_active = self.counts[0] if top else 0
        place = np.full(n_groups, n_active, dtype=np.int64)
        place[by_size[:n_active]] = np.arange(n_active)
        self.n_active = n_active
        identity = n_active == n_groups and np.array_equal(place, np.arange(n_groups))
        self.place = None if identity else place

    def __matmul__(self, X: np.ndarray) -> np.ndarray:
        k = self.shape[1]
        if X.shape[0] != k:
            raise ValueError(f"_Summing: X has {X.shape[0]} rows, expected {k}")
        Xg = X if self.gather is None else X[self.gather]
        acc = np.empty((self.n_active + (self.place is not None), *X.shape[1:]))
        if not self.counts:
            acc[:] = 0.0
            return acc if self.place is None else acc[self.place]
        c0 = self.counts[0]
        np.add(Xg[:c0], 0.0, out=acc[:c0])  # 0.0 + x: the CSR accumulator's first step
        acc[c0:] = 0.0  # the zero row of the empty groups
        pos = c0
        for c in self.counts[1:]:
            acc[:c] += Xg[pos : pos + c]
            pos += c
        return acc if self.place is None else acc[self.place]


def _spmm(S: _Summing, X: np.ndarray) -> np.ndarray:
    """S @ X for a summing matrix S and a dense (k, n) array X, as a new C-contiguous array."""
    return np.ascontiguousarray(S @ X)


def _summing(group: np.ndarray, member: np.ndarray, n_groups: int) -> _Summing:
    """The 0/1 matrix S (n_groups, n_members) with S[group[i], member[i]] = 1; ``group`` sorted."""
    return _Summing(group, member, n_groups)


def _sel(idx: np.ndarray) -> slice | np.ndarray:
    """A slice when the sorted indices are a contiguous range (a view instead of a gather)."""
    if idx.size and idx[-1] - idx[0] == idx.size - 1:
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


class _Structure:
    """Index structure of a nonzero pattern of A (its union over the frames), built once.

    The rows (equations) are renumbered in a minimum-degree order of the dual Hessian's pattern
    (less fill in its Cholesky factor). ``row``/``col``: the entries, sorted by column then row;
    ``sum_col``, ``sum_row``, ``sum_pair``: 0/1 matrices (:class:`_Summing`) that add the entries
    by column (Aᵀλ), by row (A z) and the products of entries sharing a column by Hessian element
    (A D Aᵀ, lower triangle); ``chol``: per column j of the Cholesky factor, the columns k < j
    and the rows i > j where it has structural nonzeros.
    """

    def __init__(self, nz: np.ndarray, hz: np.ndarray | None = None) -> None:
        ne, nv = nz.shape
        self.ne = ne
        hz = nz if hz is None else (hz & nz)
        hpat = (hz.astype(np.int64) @ hz.T.astype(np.int64)) > 0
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
        self.sum_row_members = by_row
        # pairs (a, b) of Hessian entries of one column with row[a] ≥ row[b] (a = b included)
        in_h = np.flatnonzero(hz[order][row, col])  # the entries that enter the Hessian
        hcol = col[in_h]
        start = np.searchsorted(hcol, np.arange(nv + 1))
        counts = np.diff(start)
        pa_list, pb_list = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
        for c in np.unique(counts[counts > 0]):
            st = start[:-1][counts == c]
            ia, ib = np.tril_indices(int(c))
            pa_list.append(in_h[(st[:, None] + ia[None, :]).ravel()])
            pb_list.append(in_h[(st[:, None] + ib[None, :]).ravel()])
        pa, pb = np.concatenate(pa_list), np.concatenate(pb_list)
        tgt = row[pa] * ne + row[pb]
        o = np.argsort(tgt, kind="stable")
        self.pair_a, self.pair_b, self.pair_col = pa[o], pb[o], col[pa[o]]
        # the Hessian entries by row, and where each row starts (for reductions per row)
        h_ent = in_h[np.lexsort((col[in_h], row[in_h]))]
        self.h_ent, self.h_row, self.h_col = h_ent, row[h_ent], col[h_ent]
        # (n_eq, k) the Hessian entries of each row, padded with the index n_h (an extra inf)
        per_row = np.bincount(self.h_row, minlength=ne)
        start = np.searchsorted(self.h_row, np.arange(ne))
        k = np.arange(max(int(per_row.max(initial=0)), 1))
        self.h_pad = np.where(k < per_row[:, None], start[:, None] + k, h_ent.size)
        self.sum_pair = _summing(tgt[o], np.arange(o.size), ne * ne)
        self.pair_tgt = tgt[o]
        self._store_in_summing_order()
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
        self._blocks(hpat[np.ix_(order, order)])

    def _store_in_summing_order(self) -> None:
        """Renumber A's entries in the order ``sum_col`` gathers them (and the Hessian pairs in
        the order of ``sum_pair``), so that Aᵀλ and A D Aᵀ sum their terms without a gather:
        the same terms added in the same order (bit for bit the same results), a copy less."""
        ent = self.sum_col.gather
        if ent is not None:
            inv = np.empty_like(ent)
            inv[ent] = np.arange(ent.size)
            col_sorted = self.col  # still in the old numbering: sorted by column
            self.sum_col = _summing(col_sorted, inv, self.sum_col.shape[0])
            by_row = self.sum_row_members
            self.sum_row = _summing(self.row[by_row], inv[by_row], self.ne)
            self.row, self.col, self.src_row = self.row[ent], self.col[ent], self.src_row[ent]
            self.pair_a, self.pair_b = inv[self.pair_a], inv[self.pair_b]
            self.h_ent = inv[self.h_ent]
        pairs = self.sum_pair.gather
        if pairs is not None:
            inv = np.empty_like(pairs)
            inv[pairs] = np.arange(pairs.size)
            self.sum_pair = _summing(self.pair_tgt, inv, self.sum_pair.shape[0])
            self.pair_a, self.pair_b = self.pair_a[pairs], self.pair_b[pairs]
            self.pair_col = self.pair_col[pairs]
        del self.sum_row_members, self.pair_tgt

    def _blocks(self, hp: np.ndarray) -> None:
        """The Hessian's independent blocks (connected components of its pattern, e.g. the
        pelvis residuals, each leg, the lumbar joint), each padded to the largest size s and
        stacked: the Newton system is then solved as a batch of dense s × s systems (s steps
        of a few vector operations over blocks × frames instead of n_eq sparse steps).
        ``blk_idx`` (s·s, n_blocks): the flat (lower-triangle) Hessian element of each block
        entry; ``blk_pad``: padding entries (identity); ``blk_row`` (s, n_blocks): the row of
        each block position; ``blk_pos``: (block position, block) of every row."""
        ne = self.ne
        n_comp, label = connected_components(hp)
        sizes = np.bincount(label, minlength=n_comp)
        s = int(sizes.max())
        self.blk_size, self.n_blk = s, int(n_comp)
        self.use_blocks = n_comp > 1 and s <= _MAX_BLOCK
        rows = np.zeros((s, n_comp), dtype=np.int64)
        valid = np.zeros((s, n_comp), dtype=bool)
        pos = np.zeros(ne, dtype=np.int64)
        for c in range(n_comp):
            members = np.flatnonzero(label == c)
            rows[: members.size, c] = members
            valid[: members.size, c] = True
            pos[members] = np.arange(members.size)
        self.blk_row, self.blk_valid = rows, valid
        self.blk_pos = (pos, label)
        a, b = rows[:, None, :], rows[None, :, :]
        flat = np.maximum(a, b) * ne + np.minimum(a, b)  # (s, s, n_comp), lower triangle
        both = valid[:, None, :] & valid[None, :, :]
        self.blk_idx = np.where(both, flat, 0).reshape(s * s, n_comp)
        self.blk_keep = both.reshape(s * s, n_comp, 1).astype(np.float64)
        eye = np.eye(s, dtype=bool)[:, :, None] & ~both
        self.blk_eye = eye.reshape(s * s, n_comp, 1).astype(np.float64)


_CACHE: dict[tuple[tuple[int, ...], bytes, bytes], _Structure] = {}


def _structure(nz: np.ndarray, hz: np.ndarray | None = None) -> _Structure:
    """The :class:`_Structure` of a pattern (``hz``: the entries that enter the dual Hessian,
    default all of ``nz``), cached: the same model gives the same pattern."""
    hz = nz if hz is None else (hz & nz)
    key = (nz.shape, np.packbits(nz).tobytes(), np.packbits(hz).tobytes())
    st = _CACHE.get(key)
    if st is None:
        if len(_CACHE) >= 16:
            _CACHE.pop(next(iter(_CACHE)))
        st = _CACHE[key] = _Structure(nz, hz)
    return st


def _hessian_pattern(
    A: np.ndarray | None, P: np.ndarray, drop_tol: float, mag: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The nonzero pattern of A (union over the frames) and the part of it used in the dual
    Hessian.

    Moment arms computed from a model are often exactly zero in theory but 1e-17–1e-14 m in
    floating point (a muscle and a pelvis dof it does not cross); such entries would fill the
    Hessian A D Aᵀ and its Cholesky factor (gait2392: 674 instead of 279 entries, 237 instead
    of 95 Hessian nonzeros). In the scaling of the dual Hessian (a_jv/√P_v), an entry below
    ``drop_tol`` × the largest of its row, over all frames, is left out of the Hessian. Aᵀλ, A z
    and the dual function keep every entry, so the iteration still converges to the exact
    solution of the given problem: the Newton system is only perturbed at the relative level
    ``drop_tol`` (an inexact Newton step, still an ascent direction, followed by the exact line
    search). ``mag``: max over the frames of |A| when already known (then A may be None).
    """
    if mag is not None:
        pass
    elif A is None:
        raise ValueError("_hessian_pattern needs A or mag")
    elif (abs_max := _accel.kernel_if_loaded("abs_max_over_frames")) is not None:
        mag = np.empty(A.shape[1:])  # one pass over A instead of two
        abs_max(np.ascontiguousarray(A, dtype=np.float64), mag)
    else:
        mag = np.maximum(A.max(axis=0, initial=0.0), -A.min(axis=0, initial=0.0))  # max_f |A_fjv|
    nz = mag > 0.0
    if drop_tol <= 0.0:
        return nz, nz
    # |a_jv|/√P_v bounded over the frames by max_f |A_fjv| / √(min_f P_fv)
    scaled = mag / np.sqrt(P.min(axis=0, initial=np.inf))
    top = scaled.max(axis=1, keepdims=True, initial=0.0)
    return nz, nz & (scaled > drop_tol * top)


#: see musclesolve.staticopt._kernels.DRIFT_TOL, SHRINK and GAP_TOL_POWER (the same values:
#: this module imports no Numba)
DRIFT_TOL = 1e-10
SHRINK = 100.0
GAP_TOL_POWER = 0.5
_MAX_BLOCK = 12  # largest independent block solved densely (else the sparse Cholesky)
# up to this many frames (and 2300/n_eq) a Hessian without independent blocks is solved by LAPACK,
# frame by frame (measured crossover with the column sweeps: ~150 frames at n_eq = 6, ~100 at
# n_eq = 23; the stacked small blocks stay cheaper than LAPACK at every batch size)
_FEW_FRAMES = 150


def _breakpoint_root(
    e_in: np.ndarray,
    e_out: np.ndarray,
    cw: np.ndarray,
    s0: np.ndarray,
    dphi0: np.ndarray,
    total: np.ndarray,
    s_fix: np.ndarray,
    first: int = 24,
) -> np.ndarray:
    """The root t* of the piecewise-linear, non-increasing φ'(t) (see ``_Ops.line_search``).

    ``e_in``/``e_out`` (n_vars, n): when each variable comes free / reaches a bound (inf: never),
    ``cw`` its curvature c_v·w_v, ``dphi0`` φ'(0). The slope of φ' is ``s_fix`` (n,), the exact
    sum over the variables free for every t > 0 (no breakpoint ahead: an elastic problem's
    slacks), plus a running sum over the others that starts at ``s0`` (n,) and changes at their
    breakpoints; ``total`` (n,) is the scale of the running sum's rounding (Σ cw of the variables
    with a breakpoint): below 1e-13 of it the running sum is zero. (Not the total of every cw:
    a slack's curvature 1/(2·elastic weight) is 1e-13 of a muscle's, and zeroing it made the
    step run to twice the last breakpoint, far past the maximum.) The ``first`` earliest
    breakpoints of each frame are
    selected and sorted (their index rides in the lowest bits of the times' bit patterns: an
    integer partition and sort instead of an argsort; the times are then rounded by at most
    2^(bits−52) relative) and φ' is followed piece by piece; frames whose root lies beyond them
    are done again with all their breakpoints. Where φ' never reaches 0 (dual unbounded along d)
    the step is twice the last breakpoint, at least 1.
    """
    nv, n = e_in.shape
    E = 2 * nv
    keys = np.empty((n, E))
    keys[:, :nv] = e_in.T
    keys[:, nv:] = e_out.T
    bits = max(int(E - 1).bit_length(), 1)
    if bits > 16:  # pragma: no cover - more than 32768 breakpoints per frame
        raise SolverError("batched solver: too many variables for the line search")
    low = np.int64((1 << bits) - 1)
    ik = keys.view(np.int64)
    ik &= ~low
    ik |= np.arange(E, dtype=np.int64)
    K = min(first, E)
    if K < E:
        sel = np.partition(ik, K - 1, axis=1)[:, :K]
        sel.sort(axis=1)
    else:
        sel = np.sort(ik, axis=1)
    o = sel & low
    T = (sel & ~low).view(np.float64).T  # (K, n): frames on the last axis from here on
    o = o.T
    D = np.where(o < nv, -1.0, 1.0) * cw[o % nv, np.arange(n)]
    fin = np.isfinite(T)
    D[~fin] = 0.0
    slopes = np.empty((K, n))
    slopes[0] = s0
    np.cumsum(D[:-1], axis=0, out=slopes[1:])
    slopes[1:] += s0
    # rounding in the running sum: curvature below 1e-13 of the total is zero
    slopes[slopes >= -1e-13 * total] = 0.0
    slopes += s_fix
    T0 = np.zeros((K, n))
    T0[1:] = T[:-1]
    with np.errstate(invalid="ignore", over="ignore"):
        grow = slopes * (T - T0)  # inf − inf, 0·inf: NaN, never a root
        phi = np.cumsum(grow, axis=0)
    phi += dphi0  # φ'(T_k)
    hit = phi <= 0.0
    found = hit.any(axis=0)
    k = np.argmax(hit, axis=0)
    cols = np.arange(n)
    phi_prev = np.where(k > 0, phi[k - 1, cols], dphi0)
    th = T0[k, cols] + phi_prev / -np.where(found, slopes[k, cols], -1.0)
    last = np.where(fin, T, 0.0).max(axis=0, initial=0.0)
    out = np.where(found, th, np.maximum(1.0, 2.0 * last))
    if K < E:
        more = np.flatnonzero(~found & fin[-1])  # the root may lie beyond the K-th breakpoint
        if more.size:
            out[more] = _breakpoint_root(
                e_in[:, more],
                e_out[:, more],
                cw[:, more],
                s0[more],
                dphi0[more],
                total[more],
                s_fix[more],
                E,
            )
    return out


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

    def at_dir(self, B: _Batch, d: np.ndarray) -> np.ndarray:
        """Aᵀd, (n_vars, n)."""
        return _spmm(self.st.sum_col, B.val * d[self.st.row])

    def drift(self, B: _Batch, lam: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """u_e = (Aᵀλ − q)/P, and per frame whether the iteration's u (updated by its steps,
        u + t·w) has drifted from it by more than ``_kernels.DRIFT_TOL`` of the scale
        Σ_j |A_jv λ_j|/P_v + |q_v|/P_v of some variable (the rounding of steps much larger than
        the answer, not of the terms themselves)."""
        terms = B.val * lam[self.st.row]
        ue = _spmm(self.st.sum_col, terms)
        scale = _spmm(self.st.sum_col, np.abs(terms))
        if B.has_q:
            ue -= B.q
            scale += np.abs(B.q)
        ue *= B.inv_p
        scale *= B.inv_p
        return ue, (np.abs(ue - u) > DRIFT_TOL * scale).any(axis=0)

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

    def hessian(
        self,
        B: _Batch,
        free: np.ndarray | bool,
        u: np.ndarray | None = None,
        r: np.ndarray | None = None,
        every: bool = True,
    ) -> np.ndarray:
        """A diag(free/P) Aᵀ + εI, lower triangle, (n_eq, n_eq, n) (upper triangle: zeros).

        With ``u`` (the unclipped z) and ``r`` (the residual) given, each diagonal element is
        raised to the secant curvature of θ along λ_j (:meth:`curvature_floor`): on all frames
        when ``every``, else only on the frames with a row without free variables (diagonal
        exactly 0, where the Newton step would be r_j/ε: the dual is linear along λ_j there).
        """
        st = self.st
        ne, n = st.ne, B.n
        h = _spmm(st.sum_pair, B.prod * (free * B.inv_p)[st.pair_col])
        hd = h[st.diag]
        if u is None or r is None:
            h[st.diag] = hd + B.eps
            return h.reshape(ne, ne, n)
        if every:
            h[st.diag] = np.maximum(hd + B.eps, self.curvature_floor(B, hd, u, r))
            return h.reshape(ne, ne, n)
        h[st.diag] = hd + B.eps
        cols = np.flatnonzero((hd == 0.0).any(axis=0))
        if cols.size:
            Bs = B.take(cols)
            c = self.curvature_floor(Bs, hd[:, cols], u[:, cols], r[:, cols])
            h[st.diag[:, None], cols] = np.maximum(h[st.diag[:, None], cols], c)
        return h.reshape(ne, ne, n)

    def curvature_floor(
        self, B: _Batch, hd: np.ndarray, u: np.ndarray, r: np.ndarray
    ) -> np.ndarray:
        """Per row j and frame: |r_j|/δ_j, δ_j the step of λ_j towards sign(r_j) that
        maximises θ along λ_j if at most one of the row's variables at a bound came free.

        Along λ_j, θ' starts at |r_j| and falls with slope H_jj (the current free variables)
        until a variable v at a bound comes free after a move g_v = dist_v/|A_jv/P_v|; from
        there the slope is H_jj + A_jv²/P_v. δ_j is the smallest over v of the root of that
        model (|r_j|/H_jj when no variable comes free before it). |r_j|/δ_j ≥ H_jj, and equals
        it when no bound is crossed (the Newton step is kept near the solution). The pure Newton
        step r_j/H_jj of a row whose variables are mostly at their bounds (curvature from a
        weak actuator only, or none) overshoots by orders of magnitude; the floor brings it back
        to about where the row's variables come free.
        """
        st = self.st
        col, hrow_i = st.h_col, st.h_row
        val = B.val[st.h_ent]
        rate = val * B.inv_p[col]  # ∂u_v/∂λ_j per entry
        mov = rate * r[hrow_i]  # > 0: u_v rises when λ_j moves towards sign(r_j)
        dist = np.where(mov > 0.0, (B.lb - u)[col], (u - B.ub)[col])  # ≥ 0: v is at that bound
        ar = np.abs(r)
        cand = np.empty((col.size + 1, B.n))
        cand[-1] = np.inf
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            gap = dist / np.abs(rate)
            hrow = hd[hrow_i]
            rest = ar[hrow_i] - hrow * gap  # θ' along λ_j when v comes free
            np.divide(rest, hrow + val * rate, out=cand[:-1])
            cand[:-1] += gap
            cand[:-1][~((gap >= 0.0) & (rest > 0.0))] = np.inf
            delta = np.minimum(ar / hd, cand[st.h_pad].min(axis=1))
            c = ar / delta
        return np.where(np.isfinite(c), c, 0.0)

    @staticmethod
    def line_search(
        B: _Batch,
        bnd: np.ndarray | slice,
        unb: np.ndarray | slice,
        u: np.ndarray,
        w: np.ndarray,
        cw: np.ndarray,
        dphi0: np.ndarray,
    ) -> np.ndarray:
        """The maximiser t* > 0 of φ(t) = θ(λ + t d) for every frame (exact line search).

        φ is concave and piecewise quadratic: φ'(t) = dᵀ(b − A z(λ + t d)) with
        z_v(t) = clip(u_v + t w_v, lb_v, ub_v), w = Aᵀd / P, so φ'' = −Σ c_v w_v (c = Aᵀd) over
        the variables free at t; it changes only where a variable reaches or leaves a bound.
        ``cw`` = c·w ≥ 0, ``dphi0`` = φ'(0) = dᵀr > 0, ``bnd`` the variables with a finite
        bound, ``unb`` the others (free for every t). First the root of φ' on its first linear
        piece; where a breakpoint comes before it, the breakpoints are sorted and φ' followed
        piece by piece to its root. Where φ' never reaches 0 (the dual is unbounded along d: an
        infeasible frame) the step is twice the last breakpoint (at least 1).
        """
        lb, ub_b, w_b, u_b, cw_b = B.lb[bnd], B.ub[bnd], w[bnd], u[bnd], cw[bnd]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inv_w = 1.0 / w_b
            ta = (lb - u_b) * inv_w
            tb = (ub_b - u_b) * inv_w
            t_in = np.fmin(ta, tb)  # NaN (w = 0, u on the bound): no event
            t_out = np.fmax(ta, tb)
            free0 = (t_in <= 0.0) & (t_out > 0.0)
            e_in = np.where(t_in > 0.0, t_in, np.inf)
            e_out = np.where(t_out > 0.0, t_out, np.inf)
            # the variables free for every t > 0 (no bound, or none ahead) give φ' an exact
            # slope; the others' slope is a running sum over their breakpoints, whose rounding
            # scale is their own Σ cw (see _breakpoint_root)
            stay = free0 & (e_out == np.inf)
            moves = (e_in < np.inf) | (e_out < np.inf)
            s_fix = -cw[unb].sum(axis=0) - np.einsum("vf,vf->f", cw_b, stay)
            s_var = -np.einsum("vf,vf->f", cw_b, free0 & ~stay)
            total = np.einsum("vf,vf->f", cw_b, moves)
            s0 = s_fix + s_var
            t0 = np.where(s0 < 0.0, dphi0 / -s0, np.inf)
            first = np.minimum(e_in.min(axis=0, initial=np.inf), e_out.min(axis=0, initial=np.inf))
            t = t0.copy()
            hard = np.flatnonzero(~(t0 <= first))
            if hard.size:
                t[hard] = _breakpoint_root(
                    e_in[:, hard],
                    e_out[:, hard],
                    cw_b[:, hard],
                    s_var[hard],
                    dphi0[hard],
                    total[hard],
                    s_fix[hard],
                )
        t = np.where(np.isfinite(t) & (t > 0.0), t, 1.0)
        return np.where(np.abs(t - 1.0) <= 1e-9, 1.0, t)  # the Newton step, up to rounding

    def solve(
        self,
        h: np.ndarray,
        r: np.ndarray,
        floor: np.ndarray,
    ) -> np.ndarray:
        """Solve H x = r for every frame; H (n, n, nf) SPD, lower triangle used (overwritten).

        Cholesky H = L Lᵀ column by column (each step a few vector operations over the frames,
        only on the structural nonzeros of L), then the two triangular solves. A pivot below
        ``floor`` (nf,) (rounding on a nearly singular system) is raised to it.
        """
        ne, n = r.shape
        if not self.st.use_blocks and n <= min(_FEW_FRAMES, 2300 // ne):
            x = self._solve_lapack(h, r)
            if x is not None:
                return x
        if self.st.use_blocks:
            return self._solve_blocks(h, r, floor)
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

    @staticmethod
    def _solve_lapack(h: np.ndarray, r: np.ndarray) -> np.ndarray | None:
        """:meth:`solve` for a few frames: one LAPACK call per frame (``np.linalg.solve`` on
        the stacked symmetric matrices) costs less than the column sweeps' numpy calls there.
        None when a system is singular or gives a non-finite solution (then the Cholesky with
        its pivot floor is used)."""
        H = h.transpose(2, 0, 1)
        full = H + H.transpose(0, 2, 1)  # h holds the lower triangle, zeros above
        di = np.arange(r.shape[0])
        full[:, di, di] = H[:, di, di]
        try:
            x = np.linalg.solve(full, r.T[:, :, None])[:, :, 0].T
        except np.linalg.LinAlgError:
            return None
        return np.ascontiguousarray(x) if np.isfinite(x).all() else None

    def _solve_blocks(
        self,
        h: np.ndarray,
        r: np.ndarray,
        floor: np.ndarray,
    ) -> np.ndarray:
        """:meth:`solve` on the Hessian's independent blocks, as dense s × s systems stacked
        over (blocks, frames): a right-looking Cholesky with the right-hand side carried along
        (forward substitution for free), then the backward substitution."""
        st = self.st
        s, nb = st.blk_size, st.n_blk
        n = r.shape[1]
        N = nb * n
        hf = h.reshape(st.ne * st.ne, n)
        M = (hf[st.blk_idx] * st.blk_keep + st.blk_eye).reshape(s, s, N)
        rows = st.blk_row
        y = (r[rows] * st.blk_valid[:, :, None]).reshape(s, N)
        fl = np.broadcast_to(floor, (nb, n)).reshape(N)
        diag = np.empty((s, N))
        for j in range(s):
            lj = np.sqrt(np.maximum(M[j, j], fl))
            diag[j] = lj
            y[j] /= lj
            if j + 1 < s:
                c = M[j + 1 :, j]
                c /= lj
                M[j + 1 :, j + 1 :] -= c[:, None, :] * c[None, :, :]
                y[j + 1 :] -= c * y[j]
        for j in range(s - 1, -1, -1):
            if j + 1 < s:
                y[j] -= np.einsum("if,if->f", M[j + 1 :, j], y[j + 1 :])
            y[j] /= diag[j]
        pos, comp = st.blk_pos
        return y.reshape(s, nb, n)[pos, comp]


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
    hessian_drop_tol: float = DEFAULT_SETTINGS["hessian_drop_tol"],
    armijo: float | None = None,
    max_backtracks: int | None = None,
    engine: str = DEFAULT_SETTINGS["engine"],
    warm_start: bool = DEFAULT_SETTINGS["warm_start"],
    threads: int | str = DEFAULT_SETTINGS["threads"],
    monotone: bool = DEFAULT_SETTINGS["monotone"],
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
    tol, max_iter, regularization, hessian_drop_tol, engine, warm_start, threads, monotone
        See ``DEFAULT_SETTINGS``.
    armijo, max_backtracks
        Ignored (the backtracking line search they tuned is now an exact line search); kept so
        that existing calls still work.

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
        hessian_drop_tol=hessian_drop_tol,
        engine=engine,
        warm_start=warm_start,
        threads=threads,
        monotone=monotone,
    )
    return z, lam, conv, iters


def _gap_small(
    inv_p: np.ndarray, q: np.ndarray, lam: np.ndarray, r: np.ndarray, z: np.ndarray, gtol: float
) -> np.ndarray:
    """Per frame (the last axis): whether the duality gap |λᵀ(b − A z)| is at most
    ``gtol``·(1 + |f(z)|), f = ½ Σ P z² + q z (as ``_kernels._gap_small_lane``)."""
    gap = np.abs(np.einsum("jn,jn->n", lam, r))
    f = np.einsum("vn,vn->n", z, 0.5 * z / inv_p + q)
    return np.asarray(gap <= gtol * (1.0 + np.abs(f)))


def _solve_core(
    P: np.ndarray,
    q: np.ndarray,
    A: np.ndarray | None,
    b: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    *,
    lam0: np.ndarray | None = None,
    tol: float = DEFAULT_SETTINGS["tol"],
    max_iter: int = DEFAULT_SETTINGS["max_iter"],
    regularization: float = DEFAULT_SETTINGS["regularization"],
    hessian_drop_tol: float = DEFAULT_SETTINGS["hessian_drop_tol"],
    engine: str = DEFAULT_SETTINGS["engine"],
    warm_start: bool = DEFAULT_SETTINGS["warm_start"],
    threads: int | str = DEFAULT_SETTINGS["threads"],
    monotone: bool = DEFAULT_SETTINGS["monotone"],
    info: dict[str, Any] | None = None,
    a_abs_max: np.ndarray | None = None,
    rows: EqualityRows | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`solve_separable_qp`, also returning the short steps (t* < 1) per frame (and in
    ``info``, when given, the number of threads the compiled engine used, its KKT residuals
    and A z − b); ``a_abs_max``: max over the frames of |A| when known; ``rows``: A in
    factored form (then ``A`` may be None; the compiled engine does not build it)."""
    nf, ne = b.shape
    nv = P.shape[1]
    if not np.all(P > 0):
        raise SolverError("batched solver: every variable needs a positive quadratic cost (P > 0)")
    if _engine(engine, nf * ne * nv) == "compiled":
        return _solve_compiled(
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
            hessian_drop_tol=hessian_drop_tol,
            warm_start=warm_start,
            threads=threads,
            monotone=monotone,
            info=info,
            a_abs_max=a_abs_max,
            rows=rows,
        )
    if A is None:
        assert rows is not None
        A = rows.dense()
    z_out = np.empty((nf, nv))  # frames first (the result's layout)
    lam_out = np.empty((nf, ne))
    conv = np.zeros(nf, dtype=bool)
    iters = np.full(nf, max_iter, dtype=np.int64)
    short = np.zeros(nf, dtype=np.int64)
    if nf == 0:
        return z_out, lam_out, conv, iters, short

    st = _structure(*_hessian_pattern(A, P, hessian_drop_tol, a_abs_max))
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
    fin_lb, fin_ub = np.isfinite(B.lb).any(axis=1), np.isfinite(B.ub).any(axis=1)
    bnd = _sel(np.flatnonzero(fin_lb | fin_ub))
    unb = _sel(np.flatnonzero(~(fin_lb | fin_ub)))
    # frames of the batch already converged (recorded, still carried until the batch shrinks)
    gone = np.zeros(nf, dtype=bool)
    rn = np.abs(r).max(axis=0)  # ‖b − A z‖∞ per frame
    lmx = np.abs(lam)  # the largest |λ_j| of each frame's iterates (u is exact here)
    gtol = tol**GAP_TOL_POWER
    for it in range(max_iter + 1):
        done = rn <= B.tol
        if done.any():  # the test's second half, the duality gap (see _kernels.GAP_TOL_POWER)
            k = np.flatnonzero(done)
            done[k] = _gap_small(B.inv_p[:, k], B.q[:, k], lam[:, k], r[:, k], z[:, k], gtol)
        new = done & ~gone
        # tested again at the exact u = (Aᵀλ − q)/P where the steps' update u + t·w may have
        # drifted from it: where a multiplier has shrunk by more than SHRINK from its largest
        # (see _kernels.DRIFT_TOL, SHRINK); a frame that fails there goes on from the exact u
        nw = np.flatnonzero(new & (lmx > SHRINK * np.abs(lam)).any(axis=0)) if it > 0 else idx[:0]
        if nw.size:
            if 2 * nw.size >= B.n:  # most of the batch: computed on all of it, no gather
                us, drift = ops.drift(B, lam, u)
                us, drift = us[:, nw], drift[nw]
            else:
                us, drift = ops.drift(B.take(nw), lam[:, nw], u[:, nw])
            if drift.any():
                nd = nw[drift]
                Bd = B.take(nd)
                ud = us[:, drift]
                zd = np.minimum(np.maximum(ud, Bd.lb), Bd.ub)
                rd = Bd.b - ops.a_z(Bd, zd)
                z[:, nd], free[:, nd], r[:, nd], u[:, nd] = zd, zd == ud, rd, ud
                rn[nd] = np.abs(rd).max(axis=0, initial=0.0)
                new[nd] = (rn[nd] <= Bd.tol) & _gap_small(Bd.inv_p, Bd.q, lam[:, nd], rd, zd, gtol)
        if new.any():
            fin = idx[new]
            z_out[fin] = z.T[new]
            lam_out[fin] = lam.T[new]
            conv[fin] = True
            iters[fin] = it
            gone |= new
        n_gone = int(np.count_nonzero(gone))
        if n_gone == gone.size:
            idx = idx[:0]
            break
        # drop the converged frames once they are a quarter of the batch: carrying a few
        # through one more iteration costs less than copying the batch
        if 4 * n_gone >= gone.size:
            keep = ~gone
            idx = idx[keep]
            B = B.take(keep)
            lam, z, free, r, u = lam[:, keep], z[:, keep], free[:, keep], r[:, keep], u[:, keep]
            lmx = lmx[:, keep]
            rn = rn[keep]
            gone = gone[keep]
        if it == max_iter:
            break
        d = ops.solve(ops.hessian(B, free, u, r, False), r.copy(), B.eps)
        slope = np.einsum("ef,ef->f", r, d)
        bad = ~(slope > 0)
        if bad.any():  # safeguard (NaN or no ascent from rounding): steepest ascent
            d[:, bad] = r[:, bad]
            slope[bad] = np.einsum("ef,ef->f", r[:, bad], r[:, bad])
        w = ops.at_dir(B, d) * B.inv_p  # ∂u/∂t along λ + t d
        # the Newton step where it halves the residual (``monotone``: and θ still rises at
        # its end, φ'(1) = dᵀ(b − A z(λ + d)) ≥ 0, or it converges), else the exact line search
        lam_t = lam + d
        u_t = u + w
        z_t = np.minimum(np.maximum(u_t, B.lb), B.ub)
        r_t = B.b - ops.a_z(B, z_t)
        rn_t = np.abs(r_t).max(axis=0)
        full = rn_t <= 0.5 * rn  # (a NaN residual: the line search, as the compiled engine)
        if monotone:
            full &= (np.einsum("ef,ef->f", d, r_t) >= 0.0) | (rn_t <= B.tol)
        redo = np.flatnonzero(~full & ~gone)
        if redo.size:
            Bs = B.take(redo)
            ws = w[:, redo]
            t = ops.line_search(Bs, bnd, unb, u[:, redo], ws, ws * ws / Bs.inv_p, slope[redo])
            sh = t < 1.0
            short[idx[redo[sh]]] += 1
            lam_t[:, redo] = lam[:, redo] + t * d[:, redo]
            us = u[:, redo] + t * ws
            zs = np.minimum(np.maximum(us, Bs.lb), Bs.ub)
            u_t[:, redo], z_t[:, redo] = us, zs
            r_t[:, redo] = rs = Bs.b - ops.a_z(Bs, zs)
            rn_t[redo] = np.abs(rs).max(axis=0)
        lam, u, z, r, rn = lam_t, u_t, z_t, r_t, rn_t
        np.maximum(lmx, np.abs(lam), out=lmx)
        free = z == u
    if idx.size:
        left = ~gone
        z_out[idx[left]] = z.T[left]
        lam_out[idx[left]] = lam.T[left]
    lam_a = np.empty((nf, ne))
    lam_a[:, st.perm] = lam_out
    return z_out, lam_a, conv, iters, short


def _numba_available() -> bool:
    return _accel.compiled_available()


def _engine(engine: str, work: int) -> str:
    """The engine that runs a problem of ``work`` (frames × equality rows × variables):
    ``"auto"`` is ``"compiled"`` when Numba is installed and loading its kernels pays
    (:func:`musclesolve.staticopt._accel.use_compiled`), else ``"numpy"``."""
    if engine not in ENGINES:
        raise SolverError(f"batched solver: unknown engine {engine!r}; known: {list(ENGINES)}")
    if engine == "auto":
        return "compiled" if _accel.use_compiled(work) else "numpy"
    if engine == "compiled" and not _numba_available():
        raise SolverError(
            "batched solver: engine 'compiled' needs Numba (pip install numba); "
            "engine 'numpy' runs without it"
        )
    return engine


_KCACHE: dict[tuple[tuple[int, ...], bytes, bytes], tuple[np.ndarray, ...]] = {}


def _kernel_structure(nz: np.ndarray, hz: np.ndarray) -> tuple[np.ndarray, ...]:
    """The compiled kernel's index arrays for a pattern (cached, like :func:`_structure`).

    Rows are renumbered in a minimum-degree order of the dual Hessian's pattern (``perm``:
    internal row i is row perm[i] of A). Then: A's entries by column (``nz_ptr``, ``nz_row``;
    internal rows ascending), whether each enters the dual Hessian (``in_h``), per column the
    pairs of its Hessian entries (``pair_ptr``, ``pair_a``, ``pair_b``; a's row ≤ b's row,
    a = b included), and the symbolic Cholesky factor (``lp``, ``li``: the columns of the
    nonzeros right of the diagonal in each row of Lᵀ, ascending)."""
    key = (nz.shape, np.packbits(nz).tobytes(), np.packbits(hz).tobytes())
    got = _KCACHE.get(key)
    if got is not None:
        return got
    ne, nv = nz.shape
    hpat = (hz.astype(np.int64) @ hz.T.astype(np.int64)) > 0
    perm = _min_degree(hpat)
    nzp, hzp = nz[perm], hz[perm]
    cols, rows = np.nonzero(nzp.T)  # by column, internal rows ascending
    nz_ptr = np.searchsorted(cols, np.arange(nv + 1)).astype(np.int64)
    in_h = hzp[rows, cols]
    pa, pb, ptr = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)], [0]
    for v in range(nv):
        ks = np.flatnonzero(in_h[nz_ptr[v] : nz_ptr[v + 1]]) + nz_ptr[v]
        ia, ib = np.triu_indices(ks.size)
        pa.append(ks[ia])
        pb.append(ks[ib])
        ptr.append(ptr[-1] + ia.size)
    lpat = hpat[np.ix_(perm, perm)] | np.eye(ne, dtype=bool)
    for j in range(ne):  # symbolic elimination: the fill of the Cholesky factor
        nb = np.flatnonzero(lpat[j + 1 :, j]) + j + 1
        lpat[np.ix_(nb, nb)] = True
    upper = np.triu(lpat.T, 1)  # row j: the rows i > j where L[i, j] ≠ 0
    ucols, urows = np.nonzero(upper.T)
    order = np.lexsort((ucols, urows))
    lp = np.searchsorted(urows[order], np.arange(ne + 1)).astype(np.int64)
    got = (
        perm.astype(np.int64),
        nz_ptr,
        rows.astype(np.int64),
        in_h.astype(np.bool_),
        np.asarray(ptr, dtype=np.int64),
        np.concatenate(pa).astype(np.int64),
        np.concatenate(pb).astype(np.int64),
        lp,
        ucols[order].astype(np.int64),
    )
    if len(_KCACHE) >= 16:
        _KCACHE.pop(next(iter(_KCACHE)))
    _KCACHE[key] = got
    return got


# work (frames × (entries of A + Hessian pairs + factor entries + variables)) per thread below
# which a thread's start costs more than it saves (measured: gait10dof18musc, 151 frames, 22 000:
# no gain; gait2392, 91 frames, 125 000, and 1000 frames of 6 × 18, 110 000: 1.3–1.6× on 2 cores)
_WORK_PER_THREAD = 50_000


def _threads(threads: int | str, n_frames: int, work: int | None = None) -> int:
    """The number of threads (see ``DEFAULT_SETTINGS["threads"]``); ``work``: the problem's
    size as ``_WORK_PER_THREAD`` counts it (default: 1000 per frame)."""
    if threads == "auto":
        total = n_frames * 1000 if work is None else work
        return max(1, min(_accel.cores(), total // _WORK_PER_THREAD, n_frames))
    if isinstance(threads, bool) or not isinstance(threads, int | np.integer) or threads < 1:
        raise SolverError(
            f"batched solver: threads must be 'auto' or an integer ≥ 1, got {threads!r}"
        )
    return max(1, min(int(threads), n_frames))


def _solve_compiled(
    P: np.ndarray,
    q: np.ndarray,
    A: np.ndarray | None,
    b: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    *,
    lam0: np.ndarray | None,
    tol: float,
    max_iter: int,
    regularization: float,
    hessian_drop_tol: float,
    warm_start: bool,
    threads: int | str,
    monotone: bool = False,
    info: dict[str, Any] | None = None,
    a_abs_max: np.ndarray | None = None,
    rows: EqualityRows | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_solve_core` by the compiled kernel (``LANES`` frames side by side; with several
    threads, each takes a contiguous block of frames — the kernel releases the GIL). A is
    read from its factored ``rows`` when given (then ``A`` may be None), and ``info`` also
    gets ``eq_residual``, A z − b per frame."""
    solve_frames = _accel.kernel("solve_frames")
    assert solve_frames is not None
    nf, ne = b.shape
    nv = P.shape[1]
    f64 = np.float64
    mag: np.ndarray | None
    if rows is not None:
        mag = rows.abs_max() if a_abs_max is None else a_abs_max
        factors = (
            rows.moment_arms,
            rows.strength,
            rows.actuator_matrix,
            rows.actuator_force,
        )
    else:
        assert A is not None
        A = np.ascontiguousarray(A, dtype=f64)
        mag = a_abs_max
        factors = (A, np.ones((nf, nv)), np.zeros((nf, ne, 0)), np.zeros(0))
    nz, hz = _hessian_pattern(A, P, hessian_drop_tol, mag)
    structure = _kernel_structure(nz, hz)
    z = np.empty((nf, nv))
    lam = np.empty((nf, ne))
    conv = np.zeros(nf, dtype=np.bool_)
    iters = np.zeros(nf, dtype=np.int64)
    short = np.zeros(nf, dtype=np.int64)
    kkt = np.empty(nf)
    eq_res = np.empty((nf, ne))
    use_lam0 = lam0 is not None
    ins = [np.ascontiguousarray(x, dtype=f64) for x in (P, q)]
    ins += list(factors)
    ins += [np.ascontiguousarray(x, dtype=f64) for x in (b, lb, ub)]
    lam_in = np.ascontiguousarray(lam0, dtype=f64) if use_lam0 else np.zeros((nf, ne))
    outs = (z, lam, conv, iters, short, kkt, eq_res)

    def run(f0: int, f1: int) -> None:
        solve_frames(
            *(x[f0:f1] if x.ndim > 1 else x for x in ins),
            lam_in[f0:f1],
            use_lam0,
            bool(warm_start),
            bool(monotone),
            *structure,
            float(tol),
            int(max_iter),
            float(regularization),
            *(o[f0:f1] for o in outs),
        )

    n_thr = _threads(
        threads, nf, nf * (structure[2].size + structure[5].size + structure[8].size + nv)
    )
    if info is not None:
        info["threads"] = n_thr
        info["kkt"] = kkt
        info["eq_residual"] = eq_res
    _accel.run_blocks(run, nf, n_thr)
    return z, lam, conv, iters, short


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
    # what ran, as recorded in Solution.settings
    opts["engine"] = _engine(str(opts["engine"]), fp.n_frames * fp.n_eq * fp.n_vars)
    if fp.kind != "separable_qp":
        raise SolverError(
            f"batched solver handles separable QPs only (got a {fp.kind!r} problem: inequality "
            "rows, power terms or variables without quadratic cost)"
        )
    info: dict[str, Any] = {}
    z, lam, conv, iters, short = _solve_core(
        fp.P,
        fp.q,
        # the compiled engine reads A's factors; the numpy engine builds A (kept in fp)
        fp.A if fp.has_dense_A or opts["engine"] == "numpy" else None,
        fp.b,
        fp.lb,
        fp.ub,
        lam0=lam0,
        info=info,
        rows=fp.rows,
        **opts,
    )
    kkt = info.pop("kkt", None)
    eq_residual = info.pop("eq_residual", None)
    opts.update(info)  # the threads that ran
    status = np.where(conv, OPTIMAL, FAILED)
    reasons = [""] * fp.n_frames
    for i in np.flatnonzero(~conv):
        if not (np.all(np.isfinite(z[i])) and np.all(np.isfinite(lam[i]))):
            reasons[i] = f"batched: diverged (non-finite iterate after {int(iters[i])} iterations)"
            continue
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
        extras={"short_steps": short},
        kkt=kkt,
        eq_residual=eq_residual,
    )
