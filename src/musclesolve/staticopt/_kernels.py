"""Compiled kernels of static optimisation (Numba): the batched solver's compiled engine — the
same dual semismooth Newton method as :mod:`musclesolve.staticopt.backends.batched_`, in
machine code — and one-pass helpers (the equality rows with the pattern of A over the frames,
the KKT residual, the moment residuals). Reached through
:func:`musclesolve.staticopt._accel.kernel`, which gives None without Numba.

Per frame the work is tiny (a 6 × 18 or 23 × 92 problem, 2–5 Newton steps), so in numpy it is
the fixed cost of each array operation that dominates, and in a frame-by-frame loop it is the
index arithmetic of the sparse operations. Here 16–32 frames are solved side by side: each
sparse operation — the (n_eq × n_eq) dual Hessian on its pattern, its Cholesky factor in a
fill-reducing order, Aᵀλ and A z over the pattern of A — walks its index arrays once for all
lanes, the innermost loop (over the lanes, contiguous in memory) in vector instructions. Each
lane keeps its own iterate, step length and stopping test; the exact line search over the
breakpoints, taken in time order, runs lane by lane. The mathematics (start, Newton system
with its regularization and curvature floor, the full step where it halves ‖b − A z‖∞ and
the exact line search elsewhere, the stopping test) is that of the numpy engine, see its
module docstring; from the same start the two take the same steps and agree to rounding
(tested).

Each kernel is compiled for one signature (:mod:`musclesolve.staticopt._precompiled`): by the
package's build, whose machine code ships in the wheel, or else by Numba on first use, cached on
disk (``cache=True``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "DRIFT_TOL",
    "SHRINK",
    "WARM_ACCEPT",
    "abs_max_over_frames",
    "build_rows",
    "kkt_residuals",
    "moment_residuals",
    "rows_abs_max",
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
# a frame that passes the stopping test is tested again at u = (Aᵀλ − q)/P where the
# iteration's u (updated by its steps) differs from it by more than this fraction of the terms
# of Aᵀλ: rounding accumulated over steps much larger than the answer (an elastic problem's
# multipliers pass through 1e9 on the way to 1e-2: 1e-6 in an activation); the terms' own
# rounding (a free muscle on two rows with multipliers ±1e10: 1e-5 of 1e11) is not drift
DRIFT_TOL = 1e-10
# the compiled engine skips that test where no multiplier λ_j has shrunk by more than this factor
# from the largest of its iterates: each step's update of u_v rounds by a few ε of
# Σ_j |A_jv|·max_k |λ_j^(k)|/P_v, so after at most 100 steps (max_iter) the drift is below
# 100·ε·(a few)·SHRINK ≈ 1e-11 of the terms Σ_j |A_jv λ_j|/P_v: the test would find no drift
SHRINK = 100.0
#: the stopping test's second half: a frame whose ‖A z − b‖∞ meets ``tol`` stops once its
#: duality gap |λᵀ(b − A z)| is at most tol ** GAP_TOL_POWER · (1 + |f(z)|) too (3.2e-7 at the
#: default tol 1e-13). On ordinary frames the gap is far below that when the residual test
#: passes (|λ| ~ 1e-2, a residual ~ 1e-10): the same iterations, the same bits on the four
#: reference trials with both engines. On nearly dependent moment-arm rows (their multipliers
#: large along the near-null direction) a looser ``tol`` stopped with a gap of 5.6e-5 and a cost
#: 1.3e-5 off the optimum (the bench's high accuracy, tol 2.4e-12), now 5e-9 or less. The gap
#: is a lower bound of the distance to the optimum, not an upper one: under the bench's mid and
#: low accuracy (tol 2.4e-9, 2.4e-6) that case still stops 0.03 and 0.11 off, its gap within
#: this bound (a Newton-decrement test, rᵀH⁻¹r, would bound it; not done).
GAP_TOL_POWER = 0.5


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


# frames solved side by side in solve_frames (the lanes of its vector arithmetic): a multiple
# of 16, the compiler's vector loop here (4 doubles × 4); 32 measured faster than 16 and as
# fast as 64 on the benchmark problems
LANES = 32


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _chol_solve_lanes(
    U: np.ndarray,
    x: np.ndarray,
    floor: np.ndarray,
    lp: np.ndarray,
    li: np.ndarray,
    ne: int,
    il: np.ndarray,
) -> None:
    """Per lane l: overwrite x[:, l] with H⁻¹x[:, l], H symmetric positive definite given by
    its upper triangle U[:, :, l] (overwritten by the factor U = Lᵀ, H = L Lᵀ), on the
    factor's symbolic pattern: row j of U has its nonzeros off the diagonal at columns
    ``li[lp[j]:lp[j+1]]`` (ascending; the rows are in a fill-reducing order). Pivots are
    raised to ``floor[l]`` (rounding on a nearly singular system). ``il``: scratch (LANES,)."""
    nl = x.shape[1]
    for j in range(ne):
        for l in range(nl):
            s = U[j, j, l]
            if not s > floor[l]:  # also NaN
                s = floor[l]
            ljj = np.sqrt(s)
            U[j, j, l] = ljj
            il[l] = 1.0 / ljj
        for a in range(lp[j], lp[j + 1]):
            k = li[a]
            for l in range(nl):
                U[j, k, l] *= il[l]
        for a in range(lp[j], lp[j + 1]):
            k = li[a]
            for c in range(a, lp[j + 1]):
                i = li[c]
                for l in range(nl):
                    U[k, i, l] -= U[j, i, l] * U[j, k, l]
    for j in range(ne):  # L y = x
        for l in range(nl):
            x[j, l] /= U[j, j, l]
        for a in range(lp[j], lp[j + 1]):
            i = li[a]
            for l in range(nl):
                x[i, l] -= U[j, i, l] * x[j, l]
    for j in range(ne - 1, -1, -1):  # Lᵀ x = y
        for a in range(lp[j], lp[j + 1]):
            i = li[a]
            for l in range(nl):
                x[j, l] -= U[j, i, l] * x[i, l]
        for l in range(nl):
            x[j, l] /= U[j, j, l]


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _hessian_lanes(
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
    """Per lane: the upper triangle of A diag(free/P) Aᵀ (no regularization) on the factor's
    pattern, from the products ``prod[p, l]`` = a_iv a_kv / P_v of the pairs (i ≤ k) of
    Hessian entries sharing column v; ``free[v, l]`` is 1.0 (free) or 0.0."""
    nl = prod.shape[1]
    for j in range(ne):
        for l in range(nl):
            U[j, j, l] = 0.0
        for a in range(lp[j], lp[j + 1]):
            k = li[a]
            for l in range(nl):
                U[j, k, l] = 0.0
    for v in range(nv):
        for p in range(pair_ptr[v], pair_ptr[v + 1]):
            i = pair_i[p]
            k = pair_k[p]
            for l in range(nl):
                U[i, k, l] += prod[p, l] * free[v, l]


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _at_lanes(
    val: np.ndarray, x: np.ndarray, nz_ptr: np.ndarray, nz_row: np.ndarray, out: np.ndarray, nv: int
) -> None:
    """out[:, l] = Aᵀx[:, l] over the pattern of A, per lane."""
    nl = out.shape[1]
    for v in range(nv):
        for l in range(nl):
            out[v, l] = 0.0
        for k in range(nz_ptr[v], nz_ptr[v + 1]):
            j = nz_row[k]
            for l in range(nl):
                out[v, l] += val[k, l] * x[j, l]


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _residual_lanes(
    val: np.ndarray,
    bf: np.ndarray,
    z: np.ndarray,
    nz_ptr: np.ndarray,
    nz_row: np.ndarray,
    r: np.ndarray,
    rn: np.ndarray,
    ne: int,
    nv: int,
) -> None:
    """r = b − A z over the pattern of A and rn = ‖r‖∞ (NaN if r has a NaN), per lane."""
    nl = r.shape[1]
    for j in range(ne):
        for l in range(nl):
            r[j, l] = bf[j, l]
    for v in range(nv):
        for k in range(nz_ptr[v], nz_ptr[v + 1]):
            j = nz_row[k]
            for l in range(nl):
                r[j, l] -= val[k, l] * z[v, l]
    for l in range(nl):
        rn[l] = 0.0
    for j in range(ne):
        for l in range(nl):
            rn[l] = _nanmax(rn[l], abs(r[j, l]))


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _z_and_residual_lanes(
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
    rn: np.ndarray,
    ne: int,
    nv: int,
) -> None:
    """u = (Aᵀλ − q)/P, z = clip(u, lb, ub), the free mask (1.0/0.0), r = b − A z and
    rn = ‖r‖∞, per lane."""
    nl = u.shape[1]
    _at_lanes(val, lam, nz_ptr, nz_row, u, nv)
    for v in range(nv):
        for l in range(nl):
            uv = (u[v, l] - qf[v, l]) * inv_p[v, l]
            zv = min(max(uv, lbf[v, l]), ubf[v, l])
            u[v, l] = uv
            z[v, l] = zv
            free[v, l] = 1.0 if zv == uv else 0.0
    _residual_lanes(val, bf, z, nz_ptr, nz_row, r, rn, ne, nv)


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _refresh_lane(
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
    rn: np.ndarray,
    ue: np.ndarray,
    ne: int,
    nv: int,
    l: int,
) -> None:
    """Lane l, at a frame that passes the stopping test: u = (Aᵀλ − q)/P recomputed (into
    ``ue``); where the iteration's u (updated by its steps, u + t·w) has drifted from it by more
    than DRIFT_TOL of the scale Σ_j |A_jv λ_j|/P_v + |q_v|/P_v, u, z, the free mask, r and rn
    are replaced by the exact ones (see ``_Ops.drift`` of the numpy engine)."""
    drifted = False
    for v in range(nv):
        s = 0.0
        a = 0.0
        for k in range(nz_ptr[v], nz_ptr[v + 1]):
            t = val[k, l] * lam[nz_row[k], l]
            s += t
            a += abs(t)
        uv = (s - qf[v, l]) * inv_p[v, l]
        ue[v] = uv
        if abs(uv - u[v, l]) > DRIFT_TOL * (a + abs(qf[v, l])) * inv_p[v, l]:
            drifted = True
    if not drifted:
        return
    for j in range(ne):
        r[j, l] = bf[j, l]
    for v in range(nv):
        uv = ue[v]
        zv = min(max(uv, lbf[v, l]), ubf[v, l])
        u[v, l] = uv
        z[v, l] = zv
        free[v, l] = 1.0 if zv == uv else 0.0
        for k in range(nz_ptr[v], nz_ptr[v + 1]):
            r[nz_row[k], l] -= val[k, l] * zv
    m = 0.0
    for j in range(ne):
        m = _nanmax(m, abs(r[j, l]))
    rn[l] = m


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _gap_small_lane(
    lam: np.ndarray,
    r: np.ndarray,
    z: np.ndarray,
    Pf: np.ndarray,
    qf: np.ndarray,
    ne: int,
    nv: int,
    l: int,
    gtol: float,
) -> bool:
    """Whether lane ``l``'s duality gap |λᵀ(b − A z)| is at most ``gtol``·(1 + |f(z)|), f the
    criterion ½ Σ P z² + q z: the second half of the stopping test (:data:`GAP_TOL_POWER`)."""
    gap = 0.0
    for j in range(ne):
        gap += lam[j, l] * r[j, l]
    f = 0.0
    for v in range(nv):
        zv = z[v, l]
        f += zv * (0.5 * Pf[v, l] * zv + qf[v, l])
    return abs(gap) <= gtol * (1.0 + abs(f))


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _curvature_floor_lane(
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
    l: int,
) -> None:
    """Lane l, per row j: |r_j|/δ_j (see ``_Ops.curvature_floor`` of the numpy engine);
    written to out[j, l]."""
    for j in range(ne):
        delta[j] = abs(r[j, l]) / hd[j, l] if hd[j, l] > 0.0 else np.inf
    for v in range(nv):
        for k in range(nz_ptr[v], nz_ptr[v + 1]):
            if not in_h[k]:
                continue
            j = nz_row[k]
            rate = val[k, l] * inv_p[v, l]
            if rate == 0.0:
                continue
            dist = lb[v, l] - u[v, l] if rate * r[j, l] > 0.0 else u[v, l] - ub[v, l]
            gap = dist / abs(rate)
            rest = abs(r[j, l]) - hd[j, l] * gap
            if gap >= 0.0 and rest > 0.0:
                cand = gap + rest / (hd[j, l] + val[k, l] * rate)
                if cand < delta[j]:
                    delta[j] = cand
    for j in range(ne):
        ar = abs(r[j, l])
        c = ar / delta[j] if ar > 0.0 else 0.0
        out[j, l] = c if np.isfinite(c) else 0.0


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _line_search_lane(
    lb: np.ndarray,
    ub: np.ndarray,
    u: np.ndarray,
    w: np.ndarray,
    P: np.ndarray,
    dphi0: float,
    nv: int,
    t_ev: np.ndarray,
    d_ev: np.ndarray,
    l: int,
) -> float:
    """Lane l: the maximiser t* > 0 of φ(t) = θ(λ + t d) (see ``_Ops.line_search`` of the
    numpy engine): φ'(t) is piecewise linear and non-increasing, its slope changes by the
    curvature c_v w_v = P_v w_v² of a variable where it comes free (−) or reaches a bound
    (+). The breakpoints are taken in time order by selection (the root is usually within
    the first few), then by a sort of the rest. The slope of φ' is the exact sum over the
    variables free for every t > 0 (``s_fix``: no bound ahead, an elastic problem's slacks)
    plus a running sum over the others, zero below 1e-13 of their own Σ c_v w_v (rounding)."""
    total = 0.0  # Σ cw of the variables with a breakpoint: the running sum's rounding scale
    s_fix = 0.0
    s0 = 0.0
    n_ev = 0
    first = np.inf
    for v in range(nv):
        wv = w[v, l]
        if wv == 0.0:
            continue
        cw = P[v, l] * wv * wv
        ta = (lb[v, l] - u[v, l]) / wv
        tb = (ub[v, l] - u[v, l]) / wv
        t_in = min(ta, tb)
        t_out = max(ta, tb)
        if t_in <= 0.0 and t_out > 0.0:
            if t_out < np.inf:
                s0 -= cw
            else:
                s_fix -= cw
        moves = False
        if t_in > 0.0 and t_in < np.inf:
            t_ev[n_ev] = t_in
            d_ev[n_ev] = -cw
            n_ev += 1
            first = min(first, t_in)
            moves = True
        if t_out > 0.0 and t_out < np.inf:
            t_ev[n_ev] = t_out
            d_ev[n_ev] = cw
            n_ev += 1
            first = min(first, t_out)
            moves = True
        if moves:
            total += cw
    t = dphi0 / -(s_fix + s0) if s_fix + s0 < 0.0 else np.inf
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
            sl = (slope if slope < floor else 0.0) + s_fix
            phi_k = phi + sl * (tk - t_prev)
            if phi_k <= 0.0:
                t = t_prev + phi / -sl
                found = True
                break
            phi = phi_k
            t_prev = tk
            slope += d_ev[k]
        if not found:
            sl = (slope if slope < floor else 0.0) + s_fix
            t = t_prev + phi / -sl if sl < 0.0 else max(1.0, 2.0 * t_prev)
    if not (np.isfinite(t) and t > 0.0):
        t = 1.0
    if abs(t - 1.0) <= 1e-9:
        t = 1.0
    return t


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def solve_frames(
    P: np.ndarray,
    q: np.ndarray,
    R: np.ndarray,
    F: np.ndarray,
    Ga: np.ndarray,
    g: np.ndarray,
    b: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    lam0: np.ndarray,
    use_lam0: bool,
    warm: bool,
    monotone: bool,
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
    res_out: np.ndarray,
    lanes: int = LANES,
) -> None:
    """Solve every frame's separable QP; results written into ``z_out``, ``lam_out``,
    ``conv``, ``iters`` (Newton steps), ``short`` (steps with t* < 1), ``kkt_out`` (the KKT
    residual at the returned z and λ, the formula of ``FrameProblem.kkt_residual``, over A's
    pattern: the entries outside it are zero) and ``res_out`` (A z − b at the returned z).

    A is given in factored form, A_f = [R_f·diag(F_f), Ga_f·diag(g), 0] (see
    ``frameproblem.EqualityRows``; a dense A is R = A, F = 1 and no Ga columns): the kernel
    reads the entries of its pattern and never builds it.

    The frames are split into 16–``lanes`` contiguous runs, solved side by side: lane l takes the
    frames of run l in order, and every arithmetic step is done for all lanes at once (the
    innermost loop, over lanes, is what the compiler turns into vector instructions). Each
    lane has its own iterate, step length and stopping test; a lane that has converged stays
    as it is while the others go on. The warm start takes a lane's previous frame.

    Structure (the union over the frames of A's pattern, from ``batched_._kernel_structure``),
    with the rows renumbered in a fill-reducing order (internal row i is row ``perm[i]`` of A):
    ``nz_ptr``/``nz_row`` the entries by column (internal rows ascending), ``in_h`` whether an
    entry enters the dual Hessian, ``pair_ptr``/``pair_a``/``pair_b`` per column the pairs of
    its Hessian entries (a's row ≤ b's row), ``lp``/``li`` the Cholesky factor's pattern.
    """
    nf, ne = b.shape
    nv = P.shape[1]
    nm = R.shape[2]
    na = g.size
    if nf == 0:
        return
    n_nz = nz_row.size
    n_pair = pair_a.size
    gtol = tol**GAP_TOL_POWER
    # lanes of at least 8 frames (each lane's first frame starts cold) down to 16 lanes;
    # below 16 frames one lane per frame (then the arithmetic is not in vector instructions)
    L = lanes
    while L > 16 and nf < 8 * L:
        L //= 2
    if nf < L:
        L = 16 if nf >= 16 else nf
    pair_i = np.empty(n_pair, dtype=np.int64)
    pair_k = np.empty(n_pair, dtype=np.int64)
    for p in range(n_pair):
        pair_i[p] = nz_row[pair_a[p]]
        pair_k[p] = nz_row[pair_b[p]]
    col = np.empty(n_nz, dtype=np.int64)
    for v in range(nv):
        for k in range(nz_ptr[v], nz_ptr[v + 1]):
            col[k] = v
    src_row = np.empty(n_nz, dtype=np.int64)
    for k in range(n_nz):
        src_row[k] = perm[nz_row[k]]
    val = np.empty((n_nz, L))
    prod = np.empty((n_pair, L))
    U = np.zeros((ne, ne, L))
    hd = np.empty((ne, L))
    fl = np.zeros((ne, L))
    delta = np.empty(ne)
    lam = np.zeros((ne, L))
    lam_c = np.empty((ne, L))
    d = np.empty((ne, L))
    r = np.empty((ne, L))
    r_t = np.empty((ne, L))
    bf = np.empty((ne, L))
    Pf = np.empty((nv, L))
    qf = np.empty((nv, L))
    lbf = np.empty((nv, L))
    ubf = np.empty((nv, L))
    inv_p = np.empty((nv, L))
    u = np.empty((nv, L))
    u_t = np.empty((nv, L))
    w = np.empty((nv, L))
    z = np.empty((nv, L))
    z_t = np.empty((nv, L))
    free = np.empty((nv, L))
    ones = np.ones((nv, L))
    uex = np.empty(nv)
    lmx = np.empty((ne, L))
    t_ev = np.empty(2 * nv)
    d_ev = np.empty(2 * nv)
    eps = np.empty(L)
    tolf = np.empty(L)
    bmax = np.empty(L)
    rn = np.zeros(L)
    rn_t = np.empty(L)
    slope = np.empty(L)
    dphi1 = np.empty(L)
    t = np.empty(L)
    il = np.empty(L)
    # lane l: frames first[l] + s for the steps s < count[l]
    run = (nf + L - 1) // L
    first = np.empty(L, dtype=np.int64)
    count = np.empty(L, dtype=np.int64)
    for l in range(L):
        first[l] = min(l * run, nf)
        count[l] = min(run, nf - first[l])
    frame = np.empty(L, dtype=np.int64)
    active = np.zeros(L, dtype=np.bool_)  # lane has a frame at this step
    going = np.zeros(L, dtype=np.bool_)  # ... and is still iterating
    started = np.zeros(L, dtype=np.bool_)
    done = np.zeros(L, dtype=np.bool_)
    prev_ok = np.zeros(L, dtype=np.bool_)  # the lane's previous frame converged
    it = np.zeros(L, dtype=np.int64)
    skip = np.zeros(L, dtype=np.int64)
    rejects = np.zeros(L, dtype=np.int64)
    for s in range(run):
        for l in range(L):
            active[l] = s < count[l]
            # a lane without a frame at this step repeats a frame of the problem (its
            # arithmetic is done and discarded)
            frame[l] = first[l] + s if active[l] else 0
        for l in range(L):
            f = frame[l]
            for j in range(ne):
                bf[j, l] = b[f, perm[j]]
            for v in range(nv):
                Pf[v, l] = P[f, v]
                qf[v, l] = q[f, v]
                lbf[v, l] = lb[f, v]
                ubf[v, l] = ub[f, v]
            for k in range(n_nz):
                c = col[k]
                if c < nm:
                    val[k, l] = R[f, src_row[k], c] * F[f, c]
                elif c < nm + na:
                    val[k, l] = Ga[f, src_row[k], c - nm] * g[c - nm]
                else:
                    val[k, l] = 0.0
        for v in range(nv):
            for l in range(L):
                inv_p[v, l] = 1.0 / Pf[v, l]
        for p in range(n_pair):
            ka = pair_a[p]
            kb = pair_b[p]
            c = col[ka]
            for l in range(L):
                prod[p, l] = val[ka, l] * val[kb, l] * inv_p[c, l]
        for l in range(L):
            bmax[l] = 0.0
        for j in range(ne):
            for l in range(L):
                bmax[l] = max(bmax[l], abs(bf[j, l]))
        for l in range(L):
            tolf[l] = tol * (1.0 + bmax[l])
        # regularization: relative to the largest diagonal of A P⁻¹ Aᵀ (all variables free)
        for j in range(ne):
            for l in range(L):
                hd[j, l] = 0.0
        for k in range(n_nz):
            if in_h[k]:
                j = nz_row[k]
                c = col[k]
                for l in range(L):
                    hd[j, l] += val[k, l] * val[k, l] * inv_p[c, l]
        for l in range(L):
            hmax = 1.0
            for j in range(ne):
                hmax = max(hmax, hd[j, l])
            eps[l] = regularization * hmax
        # start: λ₀ given; or the lane's previous λ (still in ``lam``) if its residual is
        # already small (after k rejections in a row, the lane's next 2^k − 1 frames start
        # cold); or the multiplier of the problem without bounds
        for l in range(L):
            started[l] = False
        if use_lam0:
            for l in range(L):
                for j in range(ne):
                    lam[j, l] = lam0[frame[l], perm[j]]
        else:
            trying = False
            for l in range(L):
                if warm and s > 0 and prev_ok[l]:
                    if skip[l] > 0:
                        skip[l] -= 1
                    else:
                        trying = True
                        started[l] = True  # tentatively
            if trying:
                _z_and_residual_lanes(
                    val, qf, inv_p, lbf, ubf, bf, lam, nz_ptr, nz_row, u, z, free, r, rn, ne, nv
                )
                for l in range(L):
                    if started[l]:
                        if rn[l] <= WARM_ACCEPT * (1.0 + bmax[l]):
                            rejects[l] = 0
                        else:
                            started[l] = False
                            rejects[l] = min(rejects[l] + 1, 6)
                            skip[l] = (1 << rejects[l]) - 1
        cold = False
        for l in range(L):
            if not started[l]:
                cold = True
        if cold:
            if not use_lam0:
                # (A P⁻¹ Aᵀ + εI) λ = b + A P⁻¹ q, for the lanes not started
                _hessian_lanes(prod, ones, pair_ptr, pair_i, pair_k, lp, li, U, ne, nv)
                for j in range(ne):
                    for l in range(L):
                        U[j, j, l] += eps[l]
                        lam_c[j, l] = bf[j, l]
                for v in range(nv):
                    for k in range(nz_ptr[v], nz_ptr[v + 1]):
                        j = nz_row[k]
                        for l in range(L):
                            lam_c[j, l] += val[k, l] * (qf[v, l] * inv_p[v, l])
                _chol_solve_lanes(U, lam_c, eps, lp, li, ne, il)
                for l in range(L):
                    if not started[l]:
                        for j in range(ne):
                            lam[j, l] = lam_c[j, l]
            for l in range(L):
                if not started[l]:
                    for j in range(ne):
                        if not np.isfinite(lam[j, l]):
                            lam[j, l] = 0.0
            _z_and_residual_lanes(
                val, qf, inv_p, lbf, ubf, bf, lam, nz_ptr, nz_row, u, z, free, r, rn, ne, nv
            )
        for l in range(L):
            it[l] = 0
            done[l] = False
            going[l] = active[l]
        for j in range(ne):  # the largest |λ_j| of the lane's iterates (u is exact here)
            for l in range(L):
                lmx[j, l] = abs(lam[j, l])
        while True:
            any_going = False
            for l in range(L):
                if going[l]:
                    # tested again at the exact u, unless no multiplier has shrunk from
                    # its largest by more than SHRINK (then the drift of u is below DRIFT_TOL)
                    shrunk = False
                    if rn[l] <= tolf[l] and it[l] > 0:
                        for j in range(ne):
                            if lmx[j, l] > SHRINK * abs(lam[j, l]):
                                shrunk = True
                    if shrunk:
                        _refresh_lane(
                            val,
                            qf,
                            inv_p,
                            lbf,
                            ubf,
                            bf,
                            lam,
                            nz_ptr,
                            nz_row,
                            u,
                            z,
                            free,
                            r,
                            rn,
                            uex,
                            ne,
                            nv,
                            l,
                        )
                    if rn[l] <= tolf[l] and _gap_small_lane(lam, r, z, Pf, qf, ne, nv, l, gtol):
                        done[l] = True
                        going[l] = False
                    elif it[l] == max_iter:
                        going[l] = False
                    else:
                        any_going = True
            if not any_going:
                break
            # Newton direction: (A D Aᵀ + εI) d = r, with the curvature floor in a lane with
            # a row without free variables
            _hessian_lanes(prod, free, pair_ptr, pair_i, pair_k, lp, li, U, ne, nv)
            for j in range(ne):
                for l in range(L):
                    hd[j, l] = U[j, j, l]
                    U[j, j, l] = hd[j, l] + eps[l]
            for l in range(L):
                empty = False
                for j in range(ne):
                    if hd[j, l] == 0.0:
                        empty = True
                if empty and going[l]:
                    _curvature_floor_lane(
                        val, inv_p, lbf, ubf, u, r, hd, nz_ptr, nz_row, in_h, delta, fl, ne, nv, l
                    )
                    for j in range(ne):
                        U[j, j, l] = max(hd[j, l] + eps[l], fl[j, l])
            for j in range(ne):
                for l in range(L):
                    d[j, l] = r[j, l]
            _chol_solve_lanes(U, d, eps, lp, li, ne, il)
            for l in range(L):
                slope[l] = 0.0
            for j in range(ne):
                for l in range(L):
                    slope[l] += r[j, l] * d[j, l]
            for l in range(L):
                if not slope[l] > 0.0:  # safeguard (NaN or no ascent): steepest ascent
                    sl = 0.0
                    for j in range(ne):
                        d[j, l] = r[j, l]
                        sl += r[j, l] * r[j, l]
                    slope[l] = sl
            for l in range(L):
                if not going[l]:  # a lane that has stopped: no step (u, z, r stay as they are)
                    for j in range(ne):
                        d[j, l] = 0.0
            _at_lanes(val, d, nz_ptr, nz_row, w, nv)
            for v in range(nv):
                for l in range(L):
                    wv = w[v, l] * inv_p[v, l]
                    w[v, l] = wv
                    ut = u[v, l] + wv
                    u_t[v, l] = ut
                    z_t[v, l] = min(max(ut, lbf[v, l]), ubf[v, l])
            _residual_lanes(val, bf, z_t, nz_ptr, nz_row, r_t, rn_t, ne, nv)
            for l in range(L):
                dphi1[l] = 0.0  # φ'(1) = dᵀ(b − A z(λ + d))
            if monotone:
                for j in range(ne):
                    for l in range(L):
                        dphi1[l] += d[j, l] * r_t[j, l]
            searched = False
            for l in range(L):
                t[l] = 1.0
                # the Newton step where it halves ‖r‖∞ (``monotone``: and θ still rises at its
                # end, φ'(1) ≥ 0, or it converges), else the exact line search
                full = rn_t[l] <= 0.5 * rn[l] and (dphi1[l] >= 0.0 or rn_t[l] <= tolf[l])
                if going[l] and not full:
                    t[l] = _line_search_lane(lbf, ubf, u, w, Pf, slope[l], nv, t_ev, d_ev, l)
                    if t[l] < 1.0:
                        short[frame[l]] += 1
                    if t[l] != 1.0:
                        searched = True
                        for v in range(nv):
                            ut = u[v, l] + t[l] * w[v, l]
                            u_t[v, l] = ut
                            z_t[v, l] = min(max(ut, lbf[v, l]), ubf[v, l])
            if searched:
                _residual_lanes(val, bf, z_t, nz_ptr, nz_row, r_t, rn_t, ne, nv)
            for j in range(ne):
                for l in range(L):
                    lj = lam[j, l] + t[l] * d[j, l]
                    lam[j, l] = lj
                    lmx[j, l] = max(lmx[j, l], abs(lj))
            u, u_t = u_t, u
            z, z_t = z_t, z
            r, r_t = r_t, r
            for v in range(nv):
                for l in range(L):
                    free[v, l] = 1.0 if z[v, l] == u[v, l] else 0.0
            for l in range(L):
                rn[l] = rn_t[l]
                if going[l]:
                    it[l] += 1
        # KKT residual: ‖A z − b‖∞ (r is b − A z at this z), then per variable the
        # stationarity / dual-sign violation of P z + q − Aᵀλ and the bound violations
        _at_lanes(val, lam, nz_ptr, nz_row, w, nv)
        for l in range(L):
            prev_ok[l] = done[l]
            if not active[l]:
                continue
            f = frame[l]
            conv[f] = done[l]
            iters[f] = it[l]
            for v in range(nv):
                z_out[f, v] = z[v, l]
            for j in range(ne):
                lam_out[f, perm[j]] = lam[j, l]
                res_out[f, perm[j]] = -r[j, l]
            res = 0.0
            for j in range(ne):
                res = _nanmax(res, abs(r[j, l]))
            for v in range(nv):
                zv = z[v, l]
                res = _nanmax(
                    res,
                    _variable_violation(
                        Pf[v, l] * zv + qf[v, l] - w[v, l], zv, lbf[v, l], ubf[v, l]
                    ),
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
def rows_abs_max(
    R: np.ndarray, F: np.ndarray, Ga: np.ndarray, g: np.ndarray, out: np.ndarray
) -> None:
    """out = max over the frames of |A| for A_f = [R_f·diag(F_f), Ga_f·diag(g), 0] (``out``
    zeroed by the caller; its columns after the actuators stay 0), without building A."""
    nf, nd, nm = R.shape
    na = g.size
    for f in range(nf):
        for d in range(nd):
            for m in range(nm):
                out[d, m] = max(out[d, m], abs(R[f, d, m] * F[f, m]))
            for k in range(na):
                out[d, nm + k] = max(out[d, nm + k], abs(Ga[f, d, k] * g[k]))


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def build_rows(R: np.ndarray, F: np.ndarray, G: np.ndarray, g: np.ndarray, A: np.ndarray) -> None:
    """A[f] = [R[f]·diag(F[f]), G[f]·diag(g), 0] in one pass (the equality rows of a
    static-optimisation problem: moment arms × strengths, actuator matrix × optimal forces,
    zero columns for auxiliary variables)."""
    nf, nd, nm = R.shape
    na = G.shape[2]
    nv = A.shape[2]
    for f in range(nf):
        for d in range(nd):
            for m in range(nm):
                A[f, d, m] = R[f, d, m] * F[f, m]
            for k in range(na):
                A[f, d, nm + k] = G[f, d, k] * g[k]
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
