"""Solution-space bounds (musclesolve.staticopt.bounds)."""

from __future__ import annotations

import numpy as np
import pytest

from musclesolve.errors import InputError
from musclesolve.staticopt import LinearForce, StaticOptimizationProblem, solve
from musclesolve.staticopt.backends import available_backends
from musclesolve.staticopt.bounds import solution_bounds


def _two_muscles(nf=25, seed=0):
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.01, 0.06, size=(nf, 1, 2))
    S = rng.uniform(300, 3000, size=(nf, 2))
    cap = (r[:, 0] * S).sum(axis=1)
    tau = rng.uniform(0.05, 0.95, nf) * cap
    return (
        StaticOptimizationProblem.create(r, tau[:, None], S, activation_bounds=(0.0, 1.0)),
        r,
        S,
        tau,
    )


def test_two_muscle_closed_form():
    """One dof, two agonists: r1 F1 + r2 F2 = τ, 0 ≤ F_i ≤ S_i, so
    F1 ∈ [max(0, (τ − r2 S2)/r1), min(S1, τ/r1)] (and symmetrically)."""
    p, r, S, tau = _two_muscles()
    B = solution_bounds(p)
    r1, r2 = r[:, 0, 0], r[:, 0, 1]
    S1, S2 = S[:, 0], S[:, 1]
    lo1 = np.maximum(0, (tau - r2 * S2) / r1)
    hi1 = np.minimum(S1, tau / r1)
    lo2 = np.maximum(0, (tau - r1 * S1) / r2)
    hi2 = np.minimum(S2, tau / r2)
    # simplex vertices: exact to HiGHS's feasibility tolerance 1e-9 × strength (≤ 3 kN): 1e-5 N
    np.testing.assert_allclose(B.force_min[:, 0], lo1, atol=1e-5)
    np.testing.assert_allclose(B.force_max[:, 0], hi1, atol=1e-5)
    np.testing.assert_allclose(B.force_min[:, 1], lo2, atol=1e-5)
    np.testing.assert_allclose(B.force_max[:, 1], hi2, atol=1e-5)
    assert set(B.status) == {"optimal"}
    df = B.muscle_table(np.arange(p.n_frames) * 0.01)
    assert list(df.columns) == ["muscle0_min_N", "muscle0_max_N", "muscle1_min_N", "muscle1_max_N"]


def _g10():
    from tests.test_joint_load import _case, _map

    prob = _case()[0]
    return prob, _map("fy")


def test_real_problem_against_an_independent_lp_solver():
    """g10 (18 muscles, reserves fixed at the SO solution): every bound against Clarabel
    (interior point, through qpsolvers) solving the same LP."""
    import qpsolvers

    if "clarabel" not in available_backends():
        pytest.skip("clarabel is not installed")
    prob, rm = _g10()
    sub = prob.frames(np.arange(0, prob.n_frames, 8))
    rmf = type(rm)(rm.K[::8], rm.k[::8], rm.labels, rm.scale, rm.muscle_names, rm.actuator_names)
    sol = solve(sub)
    B = solution_bounds(sub, solution=sol, reactions=rmf)
    from musclesolve.staticopt.criteria import base_frame_problem

    fp = base_frame_problem(sub)
    nm = sub.n_muscles
    worst = 0.0
    for f in range(sub.n_frames):
        lb, ub = fp.lb[f].copy(), fp.ub[f].copy()
        lb[nm:] = ub[nm:] = sol.actuator_controls[f]
        for j in range(nm):
            for sign, ref in ((1.0, B.force_min[f, j]), (-1.0, B.force_max[f, j])):
                c = np.zeros(fp.n_vars)
                c[j] = sign
                z = qpsolvers.solve_qp(
                    np.zeros((fp.n_vars, fp.n_vars)),
                    c,
                    A=fp.A[f],
                    b=fp.b[f],
                    lb=lb,
                    ub=ub,
                    solver="clarabel",
                    tol_gap_abs=1e-11,
                    tol_gap_rel=1e-11,
                    tol_feas=1e-11,
                )
                a = z[j]  # activation units
                got = (ref - sub.passive_force[f, j]) / sub.strength[f, j]
                worst = max(worst, abs(a - got))
        for j in range(len(rmf.labels)):
            for sign, ref in ((1.0, B.component_min[f, j]), (-1.0, B.component_max[f, j])):
                z = qpsolvers.solve_qp(
                    np.zeros((fp.n_vars, fp.n_vars)),
                    sign * rmf.K[f, j],
                    A=fp.A[f],
                    b=fp.b[f],
                    lb=lb,
                    ub=ub,
                    solver="clarabel",
                    tol_gap_abs=1e-11,
                    tol_gap_rel=1e-11,
                    tol_feas=1e-11,
                )
                val = rmf.K[f, j] @ z + rmf.k[f, j]
                # components in N (≈ 5 kN): 1e-6 relative
                assert abs(val - ref) <= 1e-6 * (1 + abs(ref)), (f, j, val, ref)
    # activations: 1e-6 (the brief's figure; measured 1.1e-12)
    assert worst <= 1e-6, worst
    # the solution lies inside its bounds, and so does its knee force
    assert np.all(B.force_min <= sol.forces + 1e-6) and np.all(sol.forces <= B.force_max + 1e-6)
    y = rmf.evaluate(sol.activations, sol.actuator_controls)
    assert np.all(B.component_min <= y + 1e-6) and np.all(y <= B.component_max + 1e-6)


def test_near_optimal_bounds_shrink_to_the_optimal_face():
    p, *_ = _two_muscles(nf=10, seed=4)
    crit = LinearForce()
    full = solution_bounds(p)
    tight = solution_bounds(p, criterion=crit, near_optimal=0.0)
    loose = solution_bounds(p, criterion=crit, near_optimal=0.05)
    w = lambda B: B.force_max - B.force_min  # noqa: E731
    assert np.all(w(tight) <= w(loose) + 1e-6) and np.all(w(loose) <= w(full) + 1e-6)
    # Σ F minimal with one dof: the muscle of the larger moment arm does all it can — a unique
    # optimum, so the ε = 0 bounds collapse to it (to the feasibility tolerance, 1e-5 N)
    assert np.all(w(tight) <= 1e-5)


def test_errors():
    p, *_ = _two_muscles(nf=3)
    with pytest.raises(InputError, match="muscle9"):
        solution_bounds(p, muscles=["muscle9"])
    from musclesolve.staticopt import MinMax

    with pytest.raises(InputError, match="separable"):
        solution_bounds(p, near_optimal=0.1, criterion=MinMax())
    with pytest.raises(InputError, match="fixed"):
        solution_bounds(p, actuators="loose")


def test_engines_agree_on_a_real_problem():
    """The batched simplex (compiled and numpy engines) against HiGHS frame by frame."""
    from musclesolve.staticopt._simplex import solve_lps

    prob, rm = _g10()
    sub = prob.frames(np.arange(0, prob.n_frames, 4))
    rmf = type(rm)(rm.K[::4], rm.k[::4], rm.labels, rm.scale, rm.muscle_names, rm.actuator_names)
    sol = solve(sub)
    a = solution_bounds(sub, solution=sol, reactions=rmf, engine="simplex")
    h = solution_bounds(sub, solution=sol, reactions=rmf, engine="highs")
    # two simplex codes reach the same vertices' values: forces to 1e-6 N (measured ≈ 1e-11)
    for x, y in ((a.force_min, h.force_min), (a.force_max, h.force_max)):
        np.testing.assert_allclose(x, y, atol=1e-6)
    for x, y in ((a.component_min, h.component_min), (a.component_max, h.component_max)):
        np.testing.assert_allclose(x, y, atol=1e-6)
    # the numpy engine takes the same steps as the compiled one (rounding apart)
    rng = np.random.default_rng(5)
    A = rng.normal(size=(6, 3, 9))
    b = np.einsum("fmn,fn->fm", A, rng.uniform(0.2, 0.8, size=(6, 9)))
    lo, hi = np.zeros((6, 9)), np.ones((6, 9))
    C = rng.normal(size=(30, 9))
    frame = np.repeat(np.arange(6), 5)
    x1, c1, _ = solve_lps(A, b, lo, hi, C, frame, engine="numpy")
    x2, c2, _ = solve_lps(A, b, lo, hi, C, frame)
    assert c1.all() and c2.all()
    np.testing.assert_allclose(
        np.einsum("kn,kn->k", C, x1), np.einsum("kn,kn->k", C, x2), atol=1e-12
    )


def test_near_optimal_quadratic_two_muscle_closed_form():
    """Σ a² within (1 + ε) of its optimum, one dof: on the line r1 S1 a1 + r2 S2 a2 = τ the
    optimum a* is the point nearest the origin, and |a|² = J* + t²|d|² along the line's
    direction d, so a_i ranges over a*_i ± √(ε J*)·|d_i|/|d| (bounds inactive)."""
    rng = np.random.default_rng(7)
    nf = 6
    r = rng.uniform(0.02, 0.05, size=(nf, 1, 2))
    S = rng.uniform(800, 1500, size=(nf, 2))
    g = r[:, 0] * S  # the line's normal
    tau = 0.3 * (g**2).sum(axis=1) / g.sum(axis=1)  # a* well inside (0, 1)
    p = StaticOptimizationProblem.create(r, tau[:, None], S, activation_bounds=(0.0, 1.0))
    eps = 0.05
    B = solution_bounds(p, near_optimal=eps)
    a_star = g * (tau / (g**2).sum(axis=1))[:, None]
    J = (a_star**2).sum(axis=1)
    d = np.stack([g[:, 1], -g[:, 0]], axis=1)
    half = np.sqrt(eps * J)[:, None] * np.abs(d) / np.linalg.norm(d, axis=1, keepdims=True)
    assert np.all(a_star - half > 0) and np.all(a_star + half < 1)
    # Clarabel at 1e-10 gap/feasibility: activations to 1e-6 (forces ≤ 1.5 kN: 2e-3 N)
    np.testing.assert_allclose(B.force_min / S, a_star - half, atol=1e-6)
    np.testing.assert_allclose(B.force_max / S, a_star + half, atol=1e-6)
    assert set(B.status) == {"optimal"}


def test_near_optimal_quadratic_on_a_real_problem():
    """g10, Σa² within ε of its optimum (the muscles' part; reserves fixed): ε = 0 leaves only
    the unique optimum, the bands grow with ε and always contain the solution."""
    prob, _ = _g10()
    sub = prob.frames(np.arange(0, prob.n_frames, 10))
    sol = solve(sub)
    widths = []
    for eps in (0.0, 0.01, 0.05):
        B = solution_bounds(sub, solution=sol, near_optimal=eps)
        assert set(B.status) == {"optimal"}
        # Clarabel's 1e-9 tolerances: the solution inside its band to 1e-5 N for ε > 0
        # (measured 1.0e-6 N); at ε = 0 the band is the solution itself (no cone program:
        # one of radius 0 is degenerate for an interior-point method), exactly
        tol = 0.0 if eps == 0 else 1e-5
        assert np.all(B.force_min <= sol.forces + tol) and np.all(sol.forces <= B.force_max + tol)
        widths.append(B.force_max - B.force_min)
    # ε = 0: the strictly convex optimum is unique — the band has width 0
    assert np.all(widths[0] == 0.0)
    assert np.all(widths[1] >= widths[0] - 0.5) and np.all(widths[2] >= widths[1] - 1e-3)
    assert np.median(widths[2]) > 10.0
