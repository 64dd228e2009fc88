"""Compiled kernels of static optimisation (Numba): the batched solver's compiled engine — the
same dual semismooth Newton method as :mod:`musclesolve.staticopt.backends.batched_`, frame by
frame in machine code — and one-pass helpers (the equality rows with the pattern of A over the
frames, the KKT residual, the moment residuals). Reached through
:func:`musclesolve.staticopt._accel.kernel`, which gives None without Numba.

Per frame the work is tiny (a 6 × 18 or 23 × 92 problem, 2–5 Newton steps), so in numpy it is
the fixed cost of each array operation that dominates; here every frame runs its iteration in
one compiled loop: a sparse Cholesky factor of the (n_eq × n_eq) dual Hessian in a
fill-reducing order, Aᵀλ and A z over the sparse pattern of A, the exact line search over the
breakpoints in time order. The mathematics (start, Newton system with its regularization and
curvature floor, the full step where it halves ‖b − A z‖∞ and the exact line search elsewhere,
the stopping test) is that of the numpy engine, see its module docstring; from the same start
the two take the same steps and agree to rounding (tested).

Numba compiles each kernel on first use and caches it on disk (``cache=True``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "WARM_ACCEPT",
    "abs_max_over_frames",
    "build_rows",
    "kkt_residuals",
    "moment_residuals",
    "solve_frames",
]

# reassociation and contraction (vectorized sums, fused multiply-add), reciprocals and no
# signed zeros; not "nnan"/"ninf": NaN and inf keep their IEEE meaning (they are tested for)
_FAST = {"reassoc", "contract", "arcp", "nsz"}
# warm start: the previous frame's multiplier is kept when ‖b − A z(λ)‖∞ ≤ WARM_ACCEPT·(1 + ‖b‖∞).
# On the reference gait trials (smooth in time) that is nearly every frame and the Newton steps
# fall from 3.7 to 2.4 per frame (gait10dof18musc) and 5.6 to 3.5 (gait2392); on problems
# whose moments jump from frame to frame it rejects, and the backoff stops trying
WARM_ACCEPT = 0.7


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _chol_solve(
    U: np.ndarray, x: np.ndarray, floor: float, lp: np.ndarray, li: np.ndarray, ne: int
) -> None:
    """Overwrite x with H⁻¹x, H symmetric positive definite given by its upper triangle U
    (overwritten by the factor U = Lᵀ, H = L Lᵀ), on the factor's symbolic pattern: row j of
    U has its nonzeros off the diagonal at columns ``li[lp[j]:lp[j+1]]`` (ascending; the rows
    are in a fill-reducing order). Pivots are raised to ``floor`` (rounding on a nearly
    singular system)."""
    for j in range(ne):
        s = U[j, j]
        if not s > floor:  # also NaN
            s = floor
        ljj = np.sqrt(s)
        U[j, j] = ljj
        il = 1.0 / ljj
        for a in range(lp[j], lp[j + 1]):
            U[j, li[a]] *= il
        for a in range(lp[j], lp[j + 1]):
            k = li[a]
            lkj = U[j, k]
            for c in range(a, lp[j + 1]):
                i = li[c]
                U[k, i] -= U[j, i] * lkj
    for j in range(ne):  # L y = x
        y = x[j] / U[j, j]
        x[j] = y
        for a in range(lp[j], lp[j + 1]):
            x[li[a]] -= U[j, li[a]] * y
    for j in range(ne - 1, -1, -1):  # Lᵀ x = y
        t = x[j]
        for a in range(lp[j], lp[j + 1]):
            t -= U[j, li[a]] * x[li[a]]
        x[j] = t / U[j, j]


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _hessian(
    prod: np.ndarray,
    free: np.ndarray,
    pair_ptr: np.ndarray,
    pair_i: np.ndarray,
    pair_k: np.ndarray,
    lp: np.ndarray,
    li: np.ndarray,
    U: np.ndarray,
    ne: int,
    nv: int,
) -> None:
    """Upper triangle of A diag(free/P) Aᵀ (no regularization) on the factor's pattern, from
    the per-frame products ``prod`` = a_iv a_kv / P_v of the pairs (i ≤ k) of Hessian entries
    sharing column v."""
    for j in range(ne):
        U[j, j] = 0.0
        for a in range(lp[j], lp[j + 1]):
            U[j, li[a]] = 0.0
    for v in range(nv):
        if free[v]:
            for p in range(pair_ptr[v], pair_ptr[v + 1]):
                U[pair_i[p], pair_k[p]] += prod[p]


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _curvature_floor(
    val: np.ndarray,
    inv_p: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    u: np.ndarray,
    r: np.ndarray,
    hd: np.ndarray,
    nz_ptr: np.ndarray,
    nz_row: np.ndarray,
    in_h: np.ndarray,
    delta: np.ndarray,
    out: np.ndarray,
    ne: int,
    nv: int,
) -> None:
    """Per row j: |r_j|/δ_j (see ``_Ops.curvature_floor`` of the numpy engine)."""
    for j in range(ne):
        delta[j] = abs(r[j]) / hd[j] if hd[j] > 0.0 else np.inf
    for v in range(nv):
        for k in range(nz_ptr[v], nz_ptr[v + 1]):
            if not in_h[k]:
                continue
            j = nz_row[k]
            rate = val[k] * inv_p[v]
            if rate == 0.0:
                continue
            dist = lb[v] - u[v] if rate * r[j] > 0.0 else u[v] - ub[v]
            gap = dist / abs(rate)
            rest = abs(r[j]) - hd[j] * gap
            if gap >= 0.0 and rest > 0.0:
                cand = gap + rest / (hd[j] + val[k] * rate)
                if cand < delta[j]:
                    delta[j] = cand
    for j in range(ne):
        ar = abs(r[j])
        c = ar / delta[j] if ar > 0.0 else 0.0
        out[j] = c if np.isfinite(c) else 0.0


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _line_search(
    lb: np.ndarray,
    ub: np.ndarray,
    u: np.ndarray,
    w: np.ndarray,
    P: np.ndarray,
    dphi0: float,
    nv: int,
    t_ev: np.ndarray,
    d_ev: np.ndarray,
) -> float:
    """The maximiser t* > 0 of φ(t) = θ(λ + t d) (see ``_Ops.line_search`` of the numpy
    engine): φ'(t) is piecewise linear and non-increasing, its slope changes by the curvature
    c_v w_v = P_v w_v² of a variable where it comes free (−) or reaches a bound (+). The
    breakpoints are taken in time order by selection (the root is usually within the first
    few), then by a sort of the rest."""
    total = 0.0
    s0 = 0.0
    n_ev = 0
    first = np.inf
    for v in range(nv):
        wv = w[v]
        if wv == 0.0:
            continue
        cw = P[v] * wv * wv
        total += cw
        ta = (lb[v] - u[v]) / wv
        tb = (ub[v] - u[v]) / wv
        t_in = min(ta, tb)
        t_out = max(ta, tb)
        if t_in <= 0.0 and t_out > 0.0:
            s0 -= cw
        if t_in > 0.0 and t_in < np.inf:
            t_ev[n_ev] = t_in
            d_ev[n_ev] = -cw
            n_ev += 1
            first = min(first, t_in)
        if t_out > 0.0 and t_out < np.inf:
            t_ev[n_ev] = t_out
            d_ev[n_ev] = cw
            n_ev += 1
            first = min(first, t_out)
    t = dphi0 / -s0 if s0 < 0.0 else np.inf
    if not t <= first:
        floor = -1e-13 * total  # rounding in the running sum: curvature below it is zero
        slope = s0
        phi = dphi0  # φ' at the start of the current piece
        t_prev = 0.0
        found = False
        for k in range(n_ev):
            if k < 8:  # bring the k-th earliest breakpoint to position k
                m = k
                for i in range(k + 1, n_ev):
                    if t_ev[i] < t_ev[m]:
                        m = i
                t_ev[k], t_ev[m] = t_ev[m], t_ev[k]
                d_ev[k], d_ev[m] = d_ev[m], d_ev[k]
            elif k == 8:
                o = np.argsort(t_ev[8:n_ev]) + 8
                t_ev[8:n_ev] = t_ev[o]
                d_ev[8:n_ev] = d_ev[o]
            tk = t_ev[k]
            sl = slope if slope < floor else 0.0
            phi_k = phi + sl * (tk - t_prev)
            if phi_k <= 0.0:
                t = t_prev + phi / -sl
                found = True
                break
            phi = phi_k
            t_prev = tk
            slope += d_ev[k]
        if not found:
            sl = slope if slope < floor else 0.0
            t = t_prev + phi / -sl if sl < 0.0 else max(1.0, 2.0 * t_prev)
    if not (np.isfinite(t) and t > 0.0):
        t = 1.0
    if abs(t - 1.0) <= 1e-9:
        t = 1.0
    return t


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _at(
    val: np.ndarray, x: np.ndarray, nz_ptr: np.ndarray, nz_row: np.ndarray, out: np.ndarray, nv: int
) -> None:
    """out = Aᵀx over the pattern of A."""
    for v in range(nv):
        s = 0.0
        for k in range(nz_ptr[v], nz_ptr[v + 1]):
            s += val[k] * x[nz_row[k]]
        out[v] = s


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _residual(
    val: np.ndarray,
    bf: np.ndarray,
    z: np.ndarray,
    nz_ptr: np.ndarray,
    nz_row: np.ndarray,
    r: np.ndarray,
    ne: int,
    nv: int,
) -> float:
    """r = b − A z over the pattern of A; returns ‖r‖∞ (NaN if r has a NaN)."""
    for j in range(ne):
        r[j] = bf[j]
    for v in range(nv):
        zv = z[v]
        if zv != 0.0:
            for k in range(nz_ptr[v], nz_ptr[v + 1]):
                r[nz_row[k]] -= val[k] * zv
    rn = 0.0
    for j in range(ne):
        a = abs(r[j])
        if a > rn or a != a:
            rn = a
            if a != a:
                break
    return rn


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _nanmax(acc: float, x: float) -> float:
    """max(acc, x) that keeps a NaN (from either) — as numpy's maximum."""
    if acc != acc or x != x:
        return np.nan
    return x if x > acc else acc


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _variable_violation(r: float, z: float, lo: float, hi: float) -> float:
    """One variable's part of the KKT residual (``FrameProblem.kkt_residual``): with
    r = ∂f/∂z − (Aᵀλ), |r| off its bounds, −r at the lower bound only, r at the upper bound
    only, nothing when fixed at both (within 1e-7 of the bound span, at least 1e-7); and the
    bound violations lb − z, z − ub."""
    span = hi - lo
    tolb = 1e-7 * max(span if np.isfinite(span) else 1.0, 1.0)
    at_lo = z <= lo + tolb
    at_hi = z >= hi - tolb
    if at_lo and at_hi:
        viol = 0.0
    elif at_lo:
        viol = -r
    elif at_hi:
        viol = r
    else:
        viol = abs(r)
    viol = _nanmax(viol, lo - z)
    return _nanmax(viol, z - hi)


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _z_and_residual(
    val: np.ndarray,
    qf: np.ndarray,
    inv_p: np.ndarray,
    lbf: np.ndarray,
    ubf: np.ndarray,
    bf: np.ndarray,
    lam: np.ndarray,
    nz_ptr: np.ndarray,
    nz_row: np.ndarray,
    u: np.ndarray,
    z: np.ndarray,
    free: np.ndarray,
    r: np.ndarray,
    ne: int,
    nv: int,
) -> float:
    """u = (Aᵀλ − q)/P, z = clip(u, lb, ub), the free mask and r = b − A z; returns ‖r‖∞."""
    _at(val, lam, nz_ptr, nz_row, u, nv)
    for v in range(nv):
        u[v] = (u[v] - qf[v]) * inv_p[v]
        z[v] = min(max(u[v], lbf[v]), ubf[v])
        free[v] = z[v] == u[v]
    return _residual(val, bf, z, nz_ptr, nz_row, r, ne, nv)


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def solve_frames(
    P: np.ndarray,
    q: np.ndarray,
    A: np.ndarray,
    b: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    lam0: np.ndarray,
    use_lam0: bool,
    warm: bool,
    perm: np.ndarray,
    nz_ptr: np.ndarray,
    nz_row: np.ndarray,
    in_h: np.ndarray,
    pair_ptr: np.ndarray,
    pair_a: np.ndarray,
    pair_b: np.ndarray,
    lp: np.ndarray,
    li: np.ndarray,
    tol: float,
    max_iter: int,
    regularization: float,
    z_out: np.ndarray,
    lam_out: np.ndarray,
    conv: np.ndarray,
    iters: np.ndarray,
    short: np.ndarray,
    kkt_out: np.ndarray,
) -> None:
    """Solve every frame's separable QP; results written into ``z_out``, ``lam_out``,
    ``conv``, ``iters`` (Newton steps), ``short`` (steps with t* < 1) and ``kkt_out`` (the KKT
    residual at the returned z and λ, the formula of ``FrameProblem.kkt_residual``, over A's
    pattern: the entries outside it are zero).

    Structure (the union over the frames of A's pattern, from ``batched_._kernel_structure``),
    with the rows renumbered in a fill-reducing order (internal row i is row ``perm[i]`` of A):
    ``nz_ptr``/``nz_row`` the entries by column (internal rows ascending), ``in_h`` whether an
    entry enters the dual Hessian, ``pair_ptr``/``pair_a``/``pair_b`` per column the pairs of
    its Hessian entries (a's row ≤ b's row), ``lp``/``li`` the Cholesky factor's pattern.
    """
    nf, ne, nv = A.shape
    n_nz = nz_row.size
    n_pair = pair_a.size
    val = np.empty(n_nz)
    prod = np.empty(n_pair)
    pair_i = np.empty(n_pair, dtype=np.int64)
    pair_k = np.empty(n_pair, dtype=np.int64)
    for p in range(n_pair):
        pair_i[p] = nz_row[pair_a[p]]
        pair_k[p] = nz_row[pair_b[p]]
    col = np.empty(n_nz, dtype=np.int64)
    for v in range(nv):
        for k in range(nz_ptr[v], nz_ptr[v + 1]):
            col[k] = v
    U = np.empty((ne, ne))
    hd = np.empty(ne)
    fl = np.empty(ne)
    delta = np.empty(ne)
    lam = np.empty(ne)
    d = np.empty(ne)
    r = np.empty(ne)
    r_t = np.empty(ne)
    inv_p = np.empty(nv)
    u = np.empty(nv)
    u_t = np.empty(nv)
    w = np.empty(nv)
    z = np.empty(nv)
    z_t = np.empty(nv)
    free = np.empty(nv, dtype=np.bool_)
    t_ev = np.empty(2 * nv)
    d_ev = np.empty(2 * nv)
    bf = np.empty(ne)
    free_all = np.ones(nv, dtype=np.bool_)
    skip = 0
    rejects = 0
    rn = 0.0
    for f in range(nf):
        for j in range(ne):
            bf[j] = b[f, perm[j]]
        Pf = P[f]
        qf = q[f]
        lbf = lb[f]
        ubf = ub[f]
        for k in range(n_nz):
            val[k] = A[f, perm[nz_row[k]], col[k]]
        for v in range(nv):
            inv_p[v] = 1.0 / Pf[v]
        for p in range(n_pair):
            prod[p] = val[pair_a[p]] * val[pair_b[p]] * inv_p[col[pair_a[p]]]
        bmax = 0.0
        for j in range(ne):
            bmax = max(bmax, abs(bf[j]))
        tolf = tol * (1.0 + bmax)
        # regularization: relative to the largest diagonal of A P⁻¹ Aᵀ (all variables free)
        for j in range(ne):
            hd[j] = 0.0
        for k in range(n_nz):
            if in_h[k]:
                hd[nz_row[k]] += val[k] * val[k] * inv_p[col[k]]
        hmax = 1.0
        for j in range(ne):
            hmax = max(hmax, hd[j])
        eps = regularization * hmax
        started = False
        if use_lam0:
            for j in range(ne):
                lam[j] = lam0[f, perm[j]]
        elif warm and f > 0 and conv[f - 1]:
            if skip > 0:
                skip -= 1
            else:
                # the previous frame's λ (still in ``lam``), kept if its residual is already
                # small; after k rejections in a row the next 2^k − 1 frames start cold
                rn = _z_and_residual(
                    val, qf, inv_p, lbf, ubf, bf, lam, nz_ptr, nz_row, u, z, free, r, ne, nv
                )
                if rn <= WARM_ACCEPT * (1.0 + bmax):
                    started = True
                    rejects = 0
                else:
                    rejects = min(rejects + 1, 6)
                    skip = (1 << rejects) - 1
        if not started:
            if not use_lam0:
                # the multiplier of the problem without bounds: (A P⁻¹ Aᵀ + εI) λ = b + A P⁻¹ q
                _hessian(prod, free_all, pair_ptr, pair_i, pair_k, lp, li, U, ne, nv)
                for j in range(ne):
                    U[j, j] += eps
                    lam[j] = bf[j]
                for v in range(nv):
                    qv = qf[v] * inv_p[v]
                    if qv != 0.0:
                        for k in range(nz_ptr[v], nz_ptr[v + 1]):
                            lam[nz_row[k]] += val[k] * qv
                _chol_solve(U, lam, eps, lp, li, ne)
            for j in range(ne):
                if not np.isfinite(lam[j]):
                    lam[j] = 0.0
            rn = _z_and_residual(
                val, qf, inv_p, lbf, ubf, bf, lam, nz_ptr, nz_row, u, z, free, r, ne, nv
            )
        done = False
        it = 0
        while True:
            if rn <= tolf:
                done = True
                break
            if it == max_iter:
                break
            # Newton direction: (A D Aᵀ + εI) d = r, with the curvature floor on a frame with
            # a row without free variables
            _hessian(prod, free, pair_ptr, pair_i, pair_k, lp, li, U, ne, nv)
            empty = False
            for j in range(ne):
                hd[j] = U[j, j]
                if hd[j] == 0.0:
                    empty = True
            if empty:
                _curvature_floor(
                    val, inv_p, lbf, ubf, u, r, hd, nz_ptr, nz_row, in_h, delta, fl, ne, nv
                )
                for j in range(ne):
                    U[j, j] = max(hd[j] + eps, fl[j])
            else:
                for j in range(ne):
                    U[j, j] = hd[j] + eps
            for j in range(ne):
                d[j] = r[j]
            _chol_solve(U, d, eps, lp, li, ne)
            slope = 0.0
            for j in range(ne):
                slope += r[j] * d[j]
            if not slope > 0.0:  # safeguard (NaN or no ascent from rounding): steepest ascent
                slope = 0.0
                for j in range(ne):
                    d[j] = r[j]
                    slope += r[j] * r[j]
            _at(val, d, nz_ptr, nz_row, w, nv)
            for v in range(nv):
                w[v] *= inv_p[v]
                u_t[v] = u[v] + w[v]
                z_t[v] = min(max(u_t[v], lbf[v]), ubf[v])
            rn_t = _residual(val, bf, z_t, nz_ptr, nz_row, r_t, ne, nv)
            t = 1.0
            if not rn_t <= 0.5 * rn:  # the Newton step where it halves ‖r‖∞, else exact
                t = _line_search(lbf, ubf, u, w, Pf, slope, nv, t_ev, d_ev)
                if t < 1.0:
                    short[f] += 1
                for v in range(nv):
                    u_t[v] = u[v] + t * w[v]
                    z_t[v] = min(max(u_t[v], lbf[v]), ubf[v])
                rn_t = _residual(val, bf, z_t, nz_ptr, nz_row, r_t, ne, nv)
            for j in range(ne):
                lam[j] += t * d[j]
                r[j] = r_t[j]
            for v in range(nv):
                u[v] = u_t[v]
                z[v] = z_t[v]
                free[v] = z[v] == u[v]
            rn = rn_t
            it += 1
        conv[f] = done
        iters[f] = it
        for v in range(nv):
            z_out[f, v] = z[v]
        for j in range(ne):
            lam_out[f, perm[j]] = lam[j]
        # KKT residual: ‖A z − b‖∞ (r is b − A z at this z), then per variable the
        # stationarity / dual-sign violation of P z + q − Aᵀλ and the bound violations
        res = 0.0
        for j in range(ne):
            res = _nanmax(res, abs(r[j]))
        _at(val, lam, nz_ptr, nz_row, w, nv)
        for v in range(nv):
            res = _nanmax(
                res, _variable_violation(Pf[v] * z[v] + qf[v] - w[v], z[v], lbf[v], ubf[v])
            )
        kkt_out[f] = res


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def kkt_residuals(
    A: np.ndarray,
    b: np.ndarray,
    P: np.ndarray,
    q: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    z: np.ndarray,
    lam: np.ndarray,
    out: np.ndarray,
) -> None:
    """``FrameProblem.kkt_residual(z, lam)`` for a QP without inequality rows or power terms,
    in one pass per frame (the same formula; see that method)."""
    nf, ne, nv = A.shape
    Az = np.empty(ne)
    At = np.empty(nv)  # Aᵀλ
    for f in range(nf):
        for v in range(nv):
            At[v] = 0.0
        for j in range(ne):  # row by row: contiguous in A
            s = 0.0
            lj = lam[f, j]
            for v in range(nv):
                a = A[f, j, v]
                s += a * z[f, v]
                At[v] += a * lj
            Az[j] = s
        res = 0.0
        for v in range(nv):
            zv = z[f, v]
            lo = lb[f, v]
            hi = ub[f, v]
            res = _nanmax(res, _variable_violation(P[f, v] * zv + q[f, v] - At[v], zv, lo, hi))
        for j in range(ne):
            res = _nanmax(res, abs(Az[j] - b[f, j]))
        out[f] = res


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def abs_max_over_frames(A: np.ndarray, out: np.ndarray) -> None:
    """out[j, v] = max_f |A[f, j, v]| (NaN if any is NaN), in one pass over A."""
    nf, ne, nv = A.shape
    for j in range(ne):
        for v in range(nv):
            out[j, v] = 0.0
    for f in range(nf):
        for j in range(ne):
            for v in range(nv):
                out[j, v] = _nanmax(out[j, v], abs(A[f, j, v]))


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def build_rows(
    R: np.ndarray, F: np.ndarray, G: np.ndarray, g: np.ndarray, A: np.ndarray, mag: np.ndarray
) -> None:
    """A[f] = [R[f]·diag(F[f]), G[f]·diag(g), 0] in one pass (the equality rows of a
    static-optimisation problem: moment arms × strengths, actuator matrix × optimal forces,
    zero columns for auxiliary variables), and mag = max over the frames of |A| (the inputs
    are finite: the problem checks them)."""
    nf, nd, nm = R.shape
    na = G.shape[2]
    nv = A.shape[2]
    for d in range(nd):
        for v in range(nv):
            mag[d, v] = 0.0
    for f in range(nf):
        for d in range(nd):
            for m in range(nm):
                a = R[f, d, m] * F[f, m]
                A[f, d, m] = a
                mag[d, m] = max(mag[d, m], abs(a))
            for k in range(na):
                a = G[f, d, k] * g[k]
                A[f, d, nm + k] = a
                mag[d, nm + k] = max(mag[d, nm + k], abs(a))
            for v in range(nm + na, nv):
                A[f, d, v] = 0.0


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def moment_residuals(
    R: np.ndarray,
    forces: np.ndarray,
    G: np.ndarray,
    act: np.ndarray,
    tau: np.ndarray,
    reserve: np.ndarray,
    out: np.ndarray,
) -> None:
    """reserve = G·act (the actuators' generalized forces) and out = R·forces + reserve − τ
    per frame, in one pass over R."""
    nf, nd, nm = R.shape
    na = G.shape[2]
    for f in range(nf):
        for d in range(nd):
            s = 0.0
            for m in range(nm):
                s += R[f, d, m] * forces[f, m]
            g = 0.0
            for k in range(na):
                g += G[f, d, k] * act[f, k]
            reserve[f, d] = g
            out[f, d] = s + g - tau[f, d]
