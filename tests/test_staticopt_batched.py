"""The batched separable-QP solver (backends/batched_.py): its sparse pieces against dense numpy,
its answers against quadprog and against the KKT conditions, frame independence, warm starts,
the safeguards (rows without free variables, infeasible frames) and the structure cache — for
both engines (numpy, and the compiled Numba kernel of staticopt/_kernels.py)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from musclesolve.errors import FrameWarning, SolverError
from musclesolve.staticopt import StaticOptimizationProblem, SumSquares, _accel, _precompiled, solve
from musclesolve.staticopt.backends import OPTIMAL, available_backends
from musclesolve.staticopt.backends import batched_ as bm
from musclesolve.staticopt.frameproblem import FrameProblem


# ---------------------------------------------------------------- named fixtures (size in name)
def get_sparse_f40e5v14_qp(seed: int = 0, reserves: bool = False) -> FrameProblem:
    """40 frames, 5 equality rows, 14 variables (12 "muscles" crossing 1–3 rows, +2 free
    variables on rows 0 and 3 when ``reserves``); a column of zeros (muscle 11) and moment arms
    that vanish in some frames; feasible (b = A z₀ with z₀ inside the bounds)."""
    rng = np.random.default_rng(seed)
    nf, ne, nm = 40, 5, 12
    mask = np.zeros((ne, nm), dtype=bool)
    for i in range(nm - 1):
        mask[rng.choice(ne, rng.integers(1, 4), replace=False), i] = True
    mask[np.arange(ne), np.arange(ne)] = True
    A = rng.uniform(-300.0, 300.0, (nf, ne, nm)) * mask
    A[: nf // 2, 0, 5] = 0.0  # an entry of the pattern that is zero in some frames
    P = np.tile(2.0 * rng.uniform(0.5, 2.0, nm), (nf, 1))
    lb, ub = np.zeros((nf, nm)), np.ones((nf, nm))
    if reserves:
        G = np.zeros((nf, ne, 2))
        G[:, 0, 0] = 5.0
        G[:, 3, 1] = 2.0
        A = np.concatenate([A, G], axis=2)
        P = np.concatenate([P, np.full((nf, 2), 2.0)], axis=1)
        lb = np.concatenate([lb, np.full((nf, 2), -np.inf)], axis=1)
        ub = np.concatenate([ub, np.full((nf, 2), np.inf)], axis=1)
    nv = A.shape[2]
    z0 = rng.uniform(0.0, 0.7, (nf, nv))
    b = np.einsum("fev,fv->fe", A, z0)
    q = np.zeros((nf, nv))
    q[:, 2] = 0.3  # a linear term on one variable
    return FrameProblem(P=P, q=q, A=A, b=b, lb=lb, ub=ub, n_muscles=nm, n_actuators=nv - nm)


ENGINES = ["numpy", "compiled"] if _accel.compiled_available() else ["numpy"]


@pytest.fixture(params=ENGINES)
def engine(request) -> str:
    return request.param


def _solve(fp: FrameProblem, **kw):
    return bm.solve_separable_qp(fp.P, fp.q, fp.A, fp.b, fp.lb, fp.ub, **kw)


def _quadprog(fp: FrameProblem) -> np.ndarray:
    import qpsolvers

    out = np.empty((fp.n_frames, fp.n_vars))
    for f in range(fp.n_frames):
        x = qpsolvers.solve_qp(
            np.diag(fp.P[f]),
            fp.q[f],
            A=fp.A[f],
            b=fp.b[f],
            lb=fp.lb[f],
            ub=fp.ub[f],
            solver="quadprog",
        )
        assert x is not None
        out[f] = x
    return out


# ---------------------------------------------------------------- the sparse pieces
def test_structure_operators_match_dense():
    fp = get_sparse_f40e5v14_qp(1, reserves=True)
    st = bm._structure(np.any(fp.A != 0, axis=0))
    assert sorted(st.perm) == list(range(fp.n_eq))  # a permutation of the rows
    nf, ne, nv = fp.A.shape
    sizes = (st.row.size, st.pair_a.size, nv, nv, nv, nv, ne, ne, 1, 1)
    B = bm._Batch(np.zeros((sum(sizes), nf)), sizes, has_q=True)
    B.val[:] = fp.A[:, st.src_row, st.col].T
    np.multiply(B.val[st.pair_a], B.val[st.pair_b], out=B.prod)
    B.inv_p[:] = 1.0 / fp.P.T
    B.q[:] = fp.q.T
    ops = bm._Ops(st)
    rng = np.random.default_rng(2)
    lam_a = rng.standard_normal((nf, ne))  # in A's row order
    z = rng.standard_normal((nf, nv))
    Ap = fp.A[:, st.perm]  # A with its rows in the internal order
    # 1e-10: sums of ≤ 14 products of entries ≤ 300 in magnitude, rounding only
    np.testing.assert_allclose(
        ops.at_lam(B, lam_a.T[st.perm]).T,
        np.einsum("fev,fe->fv", fp.A, lam_a) - fp.q,
        rtol=0,
        atol=1e-10,
    )
    np.testing.assert_allclose(
        ops.a_z(B, z.T).T, np.einsum("fev,fv->fe", Ap, z), rtol=0, atol=1e-10
    )
    free = rng.random((nv, nf)) < 0.6
    h = ops.hessian(B, free)  # lower triangle, internal order
    dense = np.einsum("fev,fv,fgv->feg", Ap, free.T / fp.P, Ap)
    # 1e-7 relative to entries up to ~1e5 (products of two 300s over ~10 variables)
    for f in range(nf):
        np.testing.assert_allclose(np.tril(h[:, :, f]), np.tril(dense[f]), rtol=0, atol=1e-7)
        assert np.all(np.triu(h[:, :, f], 1) == 0)


@pytest.mark.parametrize("ne", [1, 4, 9])
def test_sparse_cholesky_solve_matches_numpy(ne):
    rng = np.random.default_rng(ne)
    nv, nf = 3 * ne, 25
    nz = rng.random((ne, nv)) < 0.35
    nz[np.arange(ne), np.arange(ne)] = True
    st = bm._Structure(nz)
    ops = bm._Ops(st)
    Ap = (rng.standard_normal((nf, ne, nv)) * nz)[:, st.perm]
    H = np.einsum("fev,fgv->feg", Ap, Ap) + 1e-3 * np.eye(ne)
    r = rng.standard_normal((nf, ne))
    x = ops.solve(np.ascontiguousarray(np.tril(H).transpose(1, 2, 0)), r.T.copy(), np.zeros(nf))
    ref = np.linalg.solve(H, r[:, :, None])[:, :, 0]
    # relative 1e-9: condition numbers here are below ~1e5, Cholesky is backward stable
    np.testing.assert_allclose(x.T, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_structure_cache_reuses_and_distinguishes_patterns():
    nz = np.array([[True, False, True], [False, True, True]])
    assert bm._structure(nz) is bm._structure(nz.copy())
    other = nz.copy()
    other[0, 1] = True
    assert bm._structure(other) is not bm._structure(nz)


# ---------------------------------------------------------------- answers
@pytest.mark.parametrize("reserves", [False, True], ids=["muscles", "with-reserves"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_quadprog_and_kkt(seed, reserves, engine):
    if "quadprog" not in available_backends():
        pytest.skip("quadprog is not installed")
    fp = get_sparse_f40e5v14_qp(seed, reserves)
    z, lam, conv, _iters = _solve(fp, engine=engine)
    assert conv.all()
    # the batched solver's promise: KKT residuals ≤ 1e-9 (with its own multipliers)
    assert fp.kkt_residual(z, lam).max() <= 1e-9
    # quadprog (dual active set, exact to rounding) agrees to 1e-8, the benchmark's target
    np.testing.assert_allclose(z, _quadprog(fp), rtol=0, atol=1e-8)
    assert np.all(z >= fp.lb) and np.all(z <= fp.ub)


def test_frames_are_independent(engine):
    # the shrinking batch must not mix frames: each frame alone gives the same answer (the
    # compiled engine's warm start chains frames on purpose; without it they are independent)
    fp = get_sparse_f40e5v14_qp(3, reserves=True)
    z, _lam, _conv, iters = _solve(fp, engine=engine, warm_start=False)
    for f in (0, 7, 39):
        zf, _lf, _cf, itf = _solve(fp.subset(np.array([f])), engine=engine)
        # 1e-12: same arithmetic, only the batch composition differs
        np.testing.assert_allclose(zf[0], z[f], rtol=0, atol=1e-12)
        assert itf[0] == iters[f]


def test_warm_start_from_the_solution_takes_no_step(engine):
    fp = get_sparse_f40e5v14_qp(4)
    z, lam, _conv, _iters = _solve(fp, engine=engine)
    z2, _lam2, conv2, iters2 = _solve(fp, lam0=lam, engine=engine)
    assert conv2.all() and np.all(iters2 == 0)
    np.testing.assert_allclose(z2, z, rtol=0, atol=1e-12)


def test_summing_operator_adds_rows_by_group_in_member_order():
    # S @ X of the 0/1 summing matrix, against its closed form: each group's rows added one
    # after the other in member order from +0.0 (a Python loop over floats, the order of a CSR
    # product): equal bit for bit. Groups of 0 (empty: zero rows), 1 and up to 9 members, a
    # member order that is not the identity, and values from 1e-20 to 1e20 (order matters).
    rng = np.random.default_rng(7)
    for trial in range(30):
        n_groups = int(rng.integers(1, 12))
        group = np.sort(rng.integers(0, n_groups, int(rng.integers(0, 60))))
        member = rng.permutation(group.size) if trial % 2 else np.arange(group.size)
        X = rng.standard_normal((group.size, 5)) * 10.0 ** rng.integers(-20, 21, (group.size, 1))
        X[rng.random(X.shape) < 0.1] = -0.0
        want = np.zeros((n_groups, 5))
        for g in range(n_groups):
            for c in range(5):
                acc = 0.0
                for i in np.flatnonzero(group == g):
                    acc += float(X[member[i], c])
                want[g, c] = acc
        got = bm._Summing(group, member, n_groups) @ X
        assert got.shape == want.shape
        assert np.array_equal(got.view(np.int64), want.view(np.int64))  # +0.0 ≠ −0.0 too
    for n_groups in (1, 3):  # no member at all: zeros
        empty = np.zeros(0, dtype=np.int64)
        got = bm._Summing(empty, empty, n_groups) @ np.zeros((0, 4))
        assert got.shape == (n_groups, 4) and not got.any()


def test_connected_components_numbered_by_smallest_node():
    from musclesolve.staticopt._graph import connected_components

    # 0–3, 1–4–5 (an edge given one way only), 2 alone, 6–7: 4 components, numbered in the
    # order of their smallest node, as scipy's csgraph numbers them
    adj = np.zeros((8, 8), dtype=bool)
    for i, j in ((0, 3), (4, 1), (4, 5), (6, 7)):
        adj[i, j] = True
    n, label = connected_components(adj)
    assert n == 4
    assert label.tolist() == [0, 1, 2, 0, 1, 1, 3, 3]
    assert connected_components(np.zeros((0, 0), dtype=bool))[0] == 0
    with pytest.raises(ValueError, match="square"):
        connected_components(np.zeros((2, 3)))


def test_row_without_free_variable_at_start(engine):
    # the unconstrained start puts both variables of row 0 on their bounds (u₀ = −0.06 < 0,
    # u₁ = 0.39 < 0.5): row 0 of the Newton system has no free variable. Its diagonal must be
    # |r₀|/δ₀ (δ₀: smallest λ₀ move that frees a variable, plus that variable's 1-D Newton
    # step), not ε — with ε the step is ~1e12 and the line search has to cut it back to ~1e-12
    A = np.array([[[1.0, -1.0, 0.0, 0.0], [1.0, 0.0, 1.0, 1.0]]]) * 100.0
    b = np.array([[-45.0, 60.0]])
    P, q = np.full((1, 4), 2.0), np.zeros((1, 4))
    lb, ub = np.array([[0.0, 0.5, 0.0, 0.0]]), np.ones((1, 4))
    fp = FrameProblem(P=P, q=q, A=A, b=b, lb=lb, ub=ub, n_muscles=4)
    res = bm.batched_solve_problem(fp, {"engine": engine})
    assert res.status[0] == OPTIMAL and fp.kkt_residual(res.z, res.lam).max() <= 1e-9
    # the solution: z₁ on its bound 0.5, z₀ = 0.05, z₂ = z₃ = 0.275 (1e-12: rounding)
    np.testing.assert_allclose(res.z[0], [0.05, 0.5, 0.275, 0.275], rtol=0, atol=1e-12)
    assert res.iterations is not None and res.iterations[0] <= 3
    assert res.extras["short_steps"][0] <= 2
    # the diagonal itself, at the unconstrained start
    st = bm._structure(np.any(A != 0, axis=0))
    sizes = (st.row.size, st.pair_a.size, 4, 4, 4, 4, 2, 2, 1, 1)
    B = bm._Batch(np.zeros((sum(sizes), 1)), sizes, has_q=False)
    B.val[:] = A[:, st.src_row, st.col].T
    np.multiply(B.val[st.pair_a], B.val[st.pair_b], out=B.prod)
    B.inv_p[:], B.lb[:], B.ub[:], B.b[:] = 0.5, lb.T, ub.T, b.T[st.perm]
    lam0 = np.linalg.solve((A[0] / P[0]) @ A[0].T, b[0])
    ops = bm._Ops(st)
    _z, free, r, u = ops.dual(B, lam0[st.perm, None])
    row0 = int(np.flatnonzero(st.perm == 0)[0])  # row 0 of A in the internal order
    assert not free[:2, 0].any() and r[row0, 0] != 0.0
    h = ops.hessian(B, free, u, r)
    # r₀ = −45 − (0 − 100·0.5) = 5 > 0 moves λ₀ up: z₁ (∂u₁/∂λ₀ = −100/2) goes further below
    # its bound, z₀ (∂u₀/∂λ₀ = +50) comes free after δ = (0 − u₀)/50; then its 1-D Newton
    # step is |r₀|·P₀/A₀₀² = |r₀|·2/100²
    assert r[row0, 0] == pytest.approx(5.0, abs=1e-12)
    delta = (0.0 - u[0, 0]) / 50.0 + abs(r[row0, 0]) * 2.0 / 100.0**2
    assert h[row0, row0, 0] == pytest.approx(abs(r[row0, 0]) / delta, rel=1e-12)


def test_benchmark_shaped_problem_needs_few_short_steps(engine):
    # 23 rows × 92 variables, 1000 frames, shaped like gait2392 (benchmarks/solvers.py): the
    # first version of this solver spent 37 step halvings on one frame (a row without free
    # variables); with the curvature floor few steps are shorter than the Newton step
    rng = np.random.default_rng(20240601)
    nd, nm, nf = 23, 92, 1000
    R0 = np.zeros((nd, nm))
    for i in range(nm):
        dofs = np.unique(np.r_[i % nd, rng.integers(0, nd, rng.integers(1, 4) - 1)])
        R0[dofs, i] = rng.choice([-1.0, 1.0], dofs.size) * rng.uniform(0.01, 0.06, dofs.size)
    t = np.linspace(0.0, 1.0, nf)[:, None, None]
    R = R0 * (1.0 + 0.3 * np.sin(2 * np.pi * t + rng.uniform(0, 2 * np.pi, (nd, nm))))
    F = rng.uniform(300.0, 5000.0, nm)
    tau = np.einsum("fdm,fm->fd", R, rng.uniform(0.0, 0.6, (nf, nm)) * F)
    fp = SumSquares().build(StaticOptimizationProblem.create(R, tau, F))
    res = bm.batched_solve_problem(fp, {"engine": engine})
    assert np.all(res.status == OPTIMAL)
    assert fp.kkt_residual(res.z, res.lam).max() <= 1e-9
    assert res.extras["short_steps"].max() <= 5
    assert res.iterations is not None and res.iterations.max() <= 8


def test_infeasible_frame_not_converged_but_finite(engine):
    # row needs 100 but the variables give at most 50 + 24 = 74
    A = np.array([[[50.0, 24.0]], [[50.0, 24.0]]])
    b = np.array([[30.0], [100.0]])
    P, q = np.full((2, 2), 2.0), np.zeros((2, 2))
    z, _lam, conv, iters = bm.solve_separable_qp(
        P, q, A, b, np.zeros((2, 2)), np.ones((2, 2)), max_iter=30, engine=engine
    )
    assert list(conv) == [True, False] and iters[1] == 30
    assert np.all(np.isfinite(z)) and np.all((z >= 0) & (z <= 1))


def _dual_value(fp: FrameProblem, lam: np.ndarray) -> np.ndarray:
    """θ(λ) = λᵀb + Σ_v [½ P_v z_v² − (Aᵀλ − q)_v z_v] at z = clip((Aᵀλ − q)/P, lb, ub)."""
    y = np.einsum("fev,fe->fv", fp.A, lam) - fp.q
    z = np.clip(y / fp.P, fp.lb, fp.ub)
    return np.einsum("fe,fe->f", lam, fp.b) + np.sum(0.5 * fp.P * z * z - y * z, axis=1)


def test_monotone_steps_never_lower_the_dual_of_an_elastic_problem(engine):
    """``monotone`` (what solve's least-violation re-solve sets): the full Newton step only
    where θ still rises at its end (φ'(1) ≥ 0), so θ(λ_k) never falls — the iterates stay in
    a level set of the strongly concave elastic dual, bounded. Seeded gait-shaped moments × 3:
    35 of 40 frames infeasible. Measured over the first 29 iterates (max_iter = k): without it
    θ falls 10 times (by more than 1e-12 of itself: beyond the rounding of its sums), with it
    never; both converge on every frame."""
    from musclesolve.bench.generate import gait_like_problem

    base = SumSquares().build(gait_like_problem(6, 18, 40, 7))
    fe = base.replace(b=base.b * 3.0).elastic(1e8)
    thetas, conv = [], None
    for k in range(1, 30):
        _z, lam, conv, _it = bm.solve_separable_qp(
            fe.P,
            fe.q,
            fe.A,
            fe.b,
            fe.lb,
            fe.ub,
            engine=engine,
            max_iter=k,
            warm_start=False,
            monotone=True,
        )
        thetas.append(_dual_value(fe, lam))
    th = np.array(thetas)
    assert np.all(np.diff(th, axis=0) >= -1e-12 * np.abs(th[1:]))
    assert conv is not None and conv.all()


def test_backend_rejects_bad_settings_and_kinds():
    fp = get_sparse_f40e5v14_qp(0)
    with pytest.raises(SolverError, match="unknown settings"):
        bm.batched_solve_problem(fp, {"tolerance": 1e-9})
    P = fp.P.copy()
    P[0, 0] = 0.0
    with pytest.raises(SolverError, match="separable QPs only"):
        bm.batched_solve_problem(FrameProblem(P=P, q=fp.q, A=fp.A, b=fp.b, lb=fp.lb, ub=fp.ub))
    res = bm.batched_solve_problem(fp)
    assert np.all(res.status == OPTIMAL) and res.reasons == [""] * fp.n_frames


def test_solve_objective_is_the_criterion_value():
    # solve() evaluates the objective from the FrameProblem it built (no second build): it must
    # equal the criterion's own evaluate()
    rng = np.random.default_rng(6)
    R = rng.uniform(-0.05, 0.05, (30, 3, 7))
    F = rng.uniform(500, 3000, 7)
    tau = np.einsum("fdm,fm->fd", R, rng.uniform(0, 0.5, (30, 7)) * F)
    p = StaticOptimizationProblem.create(R, tau, F, reserves=[2.0, None, 1.0])
    sol = solve(p)
    crit = SumSquares()
    ref = crit.evaluate(p, sol.activations, sol.actuator_controls)
    np.testing.assert_array_equal(sol.objective, ref)
    assert list(sol.status) == ["optimal"] * 30


# ---------------------------------------------------------------- the two engines
@pytest.mark.skipif("compiled" not in ENGINES, reason="Numba is not installed")
@pytest.mark.parametrize("reserves", [False, True], ids=["muscles", "with-reserves"])
def test_compiled_engine_is_the_numpy_method(reserves):
    # the same iteration from the same (cold) start: the same Newton steps and short steps, and
    # the same answer to rounding (1e-12; the kernel sums in another order)
    fp = get_sparse_f40e5v14_qp(7, reserves)
    zn, ln, cn, itn, shn = bm._solve_core(fp.P, fp.q, fp.A, fp.b, fp.lb, fp.ub, engine="numpy")
    zc, lc, cc, itc, shc = bm._solve_core(
        fp.P, fp.q, fp.A, fp.b, fp.lb, fp.ub, engine="compiled", warm_start=False
    )
    assert cn.all() and cc.all()
    np.testing.assert_array_equal(itc, itn)
    np.testing.assert_array_equal(shc, shn)
    np.testing.assert_allclose(zc, zn, rtol=0, atol=1e-12)
    np.testing.assert_allclose(lc, ln, rtol=1e-9, atol=1e-12)


@pytest.mark.skipif("compiled" not in ENGINES, reason="Numba is not installed")
@pytest.mark.parametrize("seed, scale", [(7, 3.0), (3, 5.0)])
def test_both_engines_solve_an_elastic_problem_alike(seed, scale):
    """The least-violation re-solve's problem (seeded gait-shaped moments × 3 or × 5, most
    frames infeasible; slacks of cost 2e8): the engines agree on every frame. Its dual Hessian
    spans 1e12 (muscles A²/P ~ 1e4, slacks 5e-9), so the rounding of the two engines' Newton
    systems (the numpy engine's LAPACK solve for few frames, the kernel's Cholesky) moves the
    last step across the stopping test on a few frames: measured 6–11 of 40 frames differ by
    1–2 Newton steps. The answers do not: z to 1e-9 (measured ≤ 9.4e-11, the slacks being
    O(100) N·m), λ to 1e-10 of 1 + |λ| (measured ≤ 7.3e-12; |λ| up to 1e10)."""
    from musclesolve.bench.generate import gait_like_problem

    base = SumSquares().build(gait_like_problem(6, 18, 40, seed))
    fe = base.replace(b=base.b * scale).elastic(1e8)
    for monotone in (False, True):
        zn, ln, cn, itn, _ = bm._solve_core(
            fe.P, fe.q, fe.A, fe.b, fe.lb, fe.ub, engine="numpy", monotone=monotone
        )
        zc, lc, cc, itc, _ = bm._solve_core(
            fe.P,
            fe.q,
            fe.A,
            fe.b,
            fe.lb,
            fe.ub,
            engine="compiled",
            warm_start=False,
            monotone=monotone,
        )
        assert cn.all() and cc.all(), monotone
        assert np.abs(itn - itc).max() <= 2, monotone
        np.testing.assert_allclose(zc, zn, rtol=0, atol=1e-9)
        assert np.all(np.abs(lc - ln) <= 1e-10 * (1.0 + np.abs(ln))), monotone


@pytest.mark.skipif("compiled" not in ENGINES, reason="Numba is not installed")
def test_compiled_engine_threads_and_warm_start_give_the_same_answer():
    # 600 smooth frames (moments varying slowly, as in a trial): warm starts are taken and save
    # Newton steps; 1, 2 or 3 threads (blocks of frames, each block's first frame cold) give
    # the same optimum to 1e-10 (each is converged to ‖Az − b‖∞ ≤ 1e-13·(1 + ‖b‖∞) on a
    # strictly convex problem)
    rng = np.random.default_rng(11)
    nf, nd, nm = 600, 4, 10
    t = np.linspace(0.0, 1.0, nf)[:, None, None]
    R = rng.uniform(-0.05, 0.05, (nd, nm)) * (1.0 + 0.3 * np.sin(2 * np.pi * t))
    F = rng.uniform(500.0, 3000.0, nm)
    a0 = 0.3 + 0.25 * np.sin(2 * np.pi * t[:, :, 0] + rng.uniform(0, 6, nm))
    tau = np.einsum("fdm,fm->fd", R, a0 * F)
    fp = SumSquares().build(StaticOptimizationProblem.create(R, tau, F))
    cold = bm.batched_solve_problem(fp, {"engine": "compiled", "warm_start": False})
    assert np.all(cold.status == OPTIMAL)
    assert cold.iterations is not None
    for threads in (1, 2, 3):
        warm = bm.batched_solve_problem(fp, {"engine": "compiled", "threads": threads})
        assert np.all(warm.status == OPTIMAL) and warm.settings["threads"] == threads
        assert fp.kkt_residual(warm.z, warm.lam).max() <= 1e-9
        np.testing.assert_allclose(warm.z, cold.z, rtol=0, atol=1e-10)
        assert warm.iterations is not None
        assert warm.iterations.sum() < cold.iterations.sum()


def test_engine_and_threads_settings_are_checked(monkeypatch):
    fp = get_sparse_f40e5v14_qp(0)
    with pytest.raises(SolverError, match="unknown engine"):
        bm.batched_solve_problem(fp, {"engine": "gpu"})
    with pytest.raises(SolverError, match="threads must be"):
        bm.batched_solve_problem(fp, {"engine": "compiled", "threads": 0})
    monkeypatch.setattr(_accel, "compiled_available", lambda: False)
    with pytest.raises(SolverError, match="needs Numba"):
        bm.batched_solve_problem(fp, {"engine": "compiled"})
    # "auto" falls back to numpy, and says so in the settings it records
    res = bm.batched_solve_problem(fp)
    assert res.settings["engine"] == "numpy" and np.all(res.status == OPTIMAL)


@pytest.mark.skipif("compiled" not in ENGINES, reason="Numba is not installed")
def test_compiled_kkt_residual_is_the_numpy_formula(monkeypatch):
    # FrameProblem.kkt_residual with multipliers given runs the compiled one-pass kernel: it must
    # give the numpy formula's values (1e-12 relative: summation order) on points that are not
    # optimal — on bounds, near bounds, outside them, with infinite bounds — and keep a NaN
    fp = get_sparse_f40e5v14_qp(8, reserves=True)
    rng = np.random.default_rng(8)
    z = rng.uniform(-0.2, 1.2, (fp.n_frames, fp.n_vars))
    z[:, :4] = np.clip(z[:, :4], 0.0, 1.0)  # exactly on the bounds
    z[:3, 5] = 1.0 + 5e-8  # within the bound tolerance
    lam = rng.normal(0.0, 0.01, (fp.n_frames, fp.n_eq))
    z[7, 2] = np.nan
    compiled = fp.kkt_residual(z, lam)
    monkeypatch.setattr(_accel, "compiled_available", lambda: False)
    reference = fp.kkt_residual(z, lam)
    assert np.isnan(compiled[7]) and np.isnan(reference[7])
    ok = np.arange(fp.n_frames) != 7
    np.testing.assert_allclose(compiled[ok], reference[ok], rtol=1e-12, atol=0)
    assert np.all(reference[ok] > 0)


@pytest.mark.skipif("compiled" not in ENGINES, reason="Numba is not installed")
@pytest.mark.parametrize("reserves", [False, True], ids=["muscles", "with-reserves"])
def test_compiled_engine_reports_the_kkt_residual_of_its_answer(reserves):
    # the kernel computes the KKT residual at the z and λ it returns (solve() then uses it):
    # it must equal FrameProblem.kkt_residual(z, λ) — the same formula, summed in another order
    # over A's pattern only (the other entries are zero): both are O(1e-11) here and agree to
    # 1e-11, a few hundred ulps of the N·m-sized sums they come from
    fp = get_sparse_f40e5v14_qp(9, reserves)
    res = bm.batched_solve_problem(fp, {"engine": "compiled"})
    assert res.kkt is not None and np.all(res.status == OPTIMAL)
    ref = fp.kkt_residual(res.z, res.lam)
    assert ref.max() <= 1e-9
    np.testing.assert_allclose(res.kkt, ref, rtol=0, atol=1e-11)
    # and solve() reports it
    p = StaticOptimizationProblem.create(
        np.full((3, 1, 2), 0.05), np.array([[10.0], [20.0], [30.0]]), np.array([1000.0, 500.0])
    )
    sol = solve(p, settings={"engine": "compiled"})
    fp1 = SumSquares().build(p)
    z = np.concatenate([sol.activations, sol.actuator_controls], axis=1)
    np.testing.assert_allclose(
        sol.kkt_residuals,
        fp1.kkt_residual(z, bm.batched_solve_problem(fp1).lam),
        rtol=0,
        atol=1e-11,
    )


@pytest.mark.skipif("compiled" not in ENGINES, reason="Numba is not installed")
def test_compiled_engine_moment_residuals_are_the_recomputed_ones():
    # the kernel returns A z − b at its answer and solve() reports it as the moment residuals
    # R·F + G·x·F^opt − τ (equal by construction: b = τ − R·F^passive); recomputed from the
    # Solution's forces they agree to rounding (1e-9 N·m against moments of ~100 N·m), here
    # with passive forces, reserves and frames that cannot all be met (then solve() recomputes)
    rng = np.random.default_rng(5)
    nf, nd, nm = 40, 3, 8
    R = rng.uniform(-0.05, 0.05, (nf, nd, nm))
    F = rng.uniform(500.0, 3000.0, nm)
    tau = np.einsum("fdm,fm->fd", R, rng.uniform(0, 0.5, (nf, nm)) * F)
    passive = rng.uniform(0.0, 50.0, (nf, nm))
    reserves = [5.0, None, 2.0]
    p = StaticOptimizationProblem.create(R, tau, F, passive_force=passive, reserves=reserves)
    sol = solve(p, settings={"engine": "compiled"})
    assert sol.all_optimal
    again = (
        np.einsum("fdm,fm->fd", R, sol.forces)
        + np.einsum("fdk,fk->fd", p.actuator_matrix, sol.actuator_forces)
        - tau
    )
    np.testing.assert_allclose(sol.moment_residuals, again, rtol=0, atol=1e-9)
    np.testing.assert_allclose(
        sol.reserve_moments,
        np.einsum("fdk,fk->fd", p.actuator_matrix, sol.actuator_forces),
        rtol=0,
        atol=1e-12,
    )
    # after one Newton step (not converged: residuals of N·m) the kernel's A z − b is still
    # that of its z, row by row (its rows are in a fill-reducing order inside)
    fp = SumSquares().build(p)
    one = bm.batched_solve_problem(fp, {"engine": "compiled", "max_iter": 1})
    assert one.eq_residual is not None and np.abs(one.eq_residual).max() > 1.0
    np.testing.assert_allclose(
        one.eq_residual, np.einsum("fev,fv->fe", fp.A, one.z) - fp.b, rtol=0, atol=1e-9
    )
    # frames out of reach (no reserves, moments 50× what the muscles give): solve() re-solves
    # them and recomputes the residuals, which are then the violation, not rounding
    big = StaticOptimizationProblem.create(R[:4], 50.0 * tau[:4], F)
    with pytest.warns(FrameWarning):
        bad = solve(big, settings={"engine": "compiled"})
    again = np.einsum("fdm,fm->fd", R[:4], bad.forces) - 50.0 * tau[:4]
    np.testing.assert_allclose(bad.moment_residuals, again, rtol=0, atol=1e-9)
    assert np.abs(bad.moment_residuals).max() > 1.0


@pytest.mark.skipif("compiled" not in ENGINES, reason="Numba is not installed")
def test_first_compile_of_the_solver_is_announced_once(monkeypatch, caplog):
    # the first use after installation compiles for ~20 s: say so (INFO, which the CLI shows),
    # once per process, and only when neither the package nor Numba has it cached on disk
    import logging

    cached_on_disk = _accel._cached_on_disk
    monkeypatch.setattr(_accel, "_KERNELS", {})
    monkeypatch.setattr(_accel, "_cached_on_disk", lambda fn, sig: False)
    with caplog.at_level(logging.INFO, logger="musclesolve"):
        _accel.kernel("solve_frames")
        _accel.kernel("solve_frames")
        _accel.kernel("build_rows")
    notes = [r for r in caplog.records if "compiling the static-optimisation solver" in r.message]
    assert len(notes) == 1
    # loaded (compiled) now: a new load says nothing
    monkeypatch.setattr(_accel, "_cached_on_disk", cached_on_disk)
    monkeypatch.setattr(_accel, "_KERNELS", {})
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="musclesolve"):
        k = _accel.kernel("solve_frames")
    assert _precompiled.is_cached(k.dispatcher, _precompiled.signature("solve_frames"))
    assert not [r for r in caplog.records if "compiling" in r.message]


@pytest.mark.skipif("compiled" not in ENGINES, reason="Numba is not installed")
def test_one_specialization_per_kernel_for_read_only_and_writable_inputs():
    # Numba compiles a function per exact argument types, and read-only arrays are their own
    # types: the solver kernel (tens of seconds to compile) was compiled again for each mix of
    # read-only inputs (factored rows of a trial, a dense A, lam0). Now every such call runs the
    # one signature of _precompiled (read-only inputs, to which writable arrays convert).
    p = get_sparse_f40e5v14_qp(0)
    ro = p.subset(np.arange(5))
    for arr in (ro.P, ro.q, ro.A, ro.b, ro.lb, ro.ub):
        arr.flags.writeable = False
    rw = p.subset(np.arange(5, 10))
    bm.batched_solve_problem(ro, {"engine": "compiled"})
    bm.batched_solve_problem(rw, {"engine": "compiled"})
    bm.batched_solve_problem(rw, {"engine": "compiled"}, lam0=np.zeros((5, rw.A.shape[1])))
    k = _accel.kernel("solve_frames")
    assert k.dispatcher.signatures == [_precompiled.signature("solve_frames").args]


@pytest.mark.skipif("compiled" not in ENGINES, reason="Numba is not installed")
def test_kernel_with_strided_arrays_still_runs():
    # arrays that do not convert to the kernel's one signature (here strided) get their own
    # specialization, compiled on the spot, as Numba would without the one signature
    k = _accel.kernel("abs_max_over_frames")
    A = np.arange(2.0 * 3 * 8).reshape(2, 3, 8) - 20.0
    out = np.empty((3, 4))
    k(A[:, :, ::2], out)
    np.testing.assert_array_equal(out, np.abs(A[:, :, ::2]).max(axis=0))


@pytest.mark.skipif("compiled" not in ENGINES, reason="Numba is not installed")
@pytest.mark.slow
def test_kernels_compiled_by_the_build_are_loaded_not_compiled(tmp_path):
    # what the wheel's build does (setup.py: _precompiled.precompile into the package's
    # _kernel_cache), for one small kernel, into a folder; then a new process with an empty
    # Numba cache that looks there loads the kernel from it instead of compiling it
    import subprocess
    import sys

    shipped, numba_cache = tmp_path / "shipped", tmp_path / "numba"
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    build = (
        "import sys; from musclesolve.staticopt import _precompiled as p; "
        "print(p.precompile(sys.argv[1], ['abs_max_over_frames']))"
    )
    subprocess.run([sys.executable, "-c", build, str(shipped)], check=True, env=env)
    assert sorted(f.suffix for f in shipped.iterdir()) == [".nbc", ".nbi"]
    use = (
        "import sys, pathlib, numpy as np; from musclesolve.staticopt import _accel, _precompiled"
        " as p; p.SHIPPED = pathlib.Path(sys.argv[1]); k = _accel.kernel('abs_max_over_frames');"
        " out = np.empty((1, 2)); k(np.array([[[1.0, -3.0]], [[-2.0, 2.0]]]), out);"
        " assert out.tolist() == [[2.0, 3.0]], out;"
        " print(sum(k.dispatcher.stats.cache_hits.values()),"
        " sum(k.dispatcher.stats.cache_misses.values()))"
    )
    r = subprocess.run(
        [sys.executable, "-c", use, str(shipped)],
        check=True,
        env=dict(env, NUMBA_CACHE_DIR=str(numba_cache)),
        capture_output=True,
        text=True,
    )
    assert r.stdout.split() == ["1", "0"]  # one load from the shipped folder, no compile
    assert not list(numba_cache.rglob("*.nb[ic]"))  # and nothing compiled into Numba's cache


@pytest.mark.skipif("compiled" not in ENGINES, reason="Numba is not installed")
def test_threaded_solve_works_in_a_forked_child():
    # the thread pool of the parent does not survive a fork (its threads are gone): a child
    # process forked after a threaded solve must start its own pool, not wait forever
    import multiprocessing as mp

    rng = np.random.default_rng(13)
    R = rng.uniform(-0.05, 0.05, (600, 4, 10))
    F = rng.uniform(500.0, 3000.0, 10)
    tau = np.einsum("fdm,fm->fd", R, rng.uniform(0.0, 0.5, (600, 10)) * F)
    fp = SumSquares().build(StaticOptimizationProblem.create(R, tau, F))
    parent = bm.batched_solve_problem(fp, {"engine": "compiled", "threads": 2})
    assert parent.settings["threads"] == 2
    ctx = mp.get_context("fork")
    with ctx.Pool(1) as pool:
        z = pool.apply_async(_threaded_z, (fp,)).get(timeout=120)
    np.testing.assert_array_equal(z, parent.z)


def _threaded_z(fp: FrameProblem) -> np.ndarray:
    return bm.batched_solve_problem(fp, {"engine": "compiled", "threads": 2}).z


@pytest.mark.skipif("compiled" not in ENGINES, reason="Numba is not installed")
def test_auto_engine_loads_the_kernels_only_when_that_pays(monkeypatch):
    """Guards the rule of engine="auto" (staticopt._accel.use_compiled): in a process without
    the kernels loaded, small solves run the numpy engine until their work reaches the budget,
    then the kernels load; once loaded they are always used."""
    import sys

    monkeypatch.setattr(_accel, "_KERNELS", {})
    monkeypatch.setattr(_accel, "_numpy_work_done", 0)
    budget = _accel.NUMPY_WORK_BUDGET[
        "numba imported" if "numba" in sys.modules else "numba not imported"
    ]
    fp = get_sparse_f40e5v14_qp(0)
    work = fp.n_frames * fp.n_eq * fp.n_vars
    assert 0 < work < budget // 2
    res = bm.batched_solve_problem(fp)
    assert res.settings["engine"] == "numpy" and np.all(res.status == OPTIMAL)
    assert _accel._numpy_work_done == work
    assert not _accel._KERNELS  # no kernel loaded, not even the helpers'
    assert _accel.use_compiled(budget) is True  # would pass the budget: load them
    assert _accel._numpy_work_done == work  # (not counted)
    res = bm.batched_solve_problem(fp, {"engine": "compiled"})
    assert "solve_frames" in _accel._KERNELS
    again = bm.batched_solve_problem(fp)
    assert again.settings["engine"] == "compiled"
    assert _accel.use_compiled(1) is True


def test_run_blocks_runs_the_last_block_in_the_calling_thread_and_raises_errors():
    # the blocks' results come back in order; the last block runs in the calling thread (one
    # hand-off fewer: the caller would otherwise only wait), the others on the pool; an error
    # in any block is raised in the caller
    import threading

    where: dict[tuple[int, int], int] = {}

    def block(a: int, b: int) -> tuple[int, int]:
        where[(a, b)] = threading.get_ident()
        return a, b

    out = _accel.run_blocks(block, 10, 3)
    assert out == [(0, 3), (3, 6), (6, 10)]
    assert where[(6, 10)] == threading.get_ident()
    assert where[(0, 3)] != threading.get_ident() and where[(3, 6)] != threading.get_ident()
    assert _accel.run_blocks(block, 10, 1) == [(0, 10)]

    def failing(at: int) -> object:
        def fn(a: int, b: int) -> tuple[int, int]:
            if a == at:
                raise ValueError(f"block {a}")
            return a, b

        return fn

    for at in (0, 6):  # a pool block, the caller's block
        with pytest.raises(ValueError, match=f"block {at}"):
            _accel.run_blocks(failing(at), 10, 3)


def test_the_numpy_engine_keeps_the_kernels_constants():
    from musclesolve.staticopt import _kernels as K

    assert (bm.DRIFT_TOL, bm.SHRINK, bm.GAP_TOL_POWER) == (K.DRIFT_TOL, K.SHRINK, K.GAP_TOL_POWER)


@pytest.mark.parametrize("engine", ENGINES)
def test_a_looser_tolerance_does_not_stop_at_a_large_duality_gap(engine):
    # the shipped test set's nearly dependent moment arms (rows 1e-8 apart), under the bench's
    # high-accuracy tolerance (1e-9 absolute: tol 2.4e-12, looser than the default 1e-13): the
    # residual test alone stopped every frame with a duality gap of 5.6e-5 and a cost 1.3e-5 off
    # the stored optimum, reported optimal; with the gap test the frames go on to the optimum
    # (measured: cost error 5.1e-9 numpy, 0 compiled; the stored optimum's own gap is ~1e-7).
    # Bar 1e-8: twice the numpy engine's, three orders of magnitude below the old stop's
    from musclesolve.bench import load_test_set
    from musclesolve.bench.metrics import frame_metrics

    case = next(c for c in load_test_set() if c.name == "hard-near-dependent-arms")
    fp = case.frame_problem()
    tol = 1e-9 / (1.0 + float(np.abs(fp.b).max()))
    res = bm.batched_solve_problem(fp, {"engine": engine, "tol": tol})
    opt = case.optimum
    assert opt is not None and np.all(opt.feasible)
    m = frame_metrics(fp, res.z, opt.objective, opt.z, multipliers=res.lam)
    assert np.all(res.status == OPTIMAL)
    assert m.cost_error.max() <= 1e-8
