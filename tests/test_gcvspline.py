"""Tests of musclesolve.signal.gcvspline (Woltring's GCVSPL)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import make_interp_spline, make_smoothing_spline

from musclesolve.errors import InputError
from musclesolve.signal.gcvspline import gcvspl

RNG = np.random.default_rng(0)
X = np.sort(RNG.uniform(0.0, 2.0, 40))
Y = np.c_[np.sin(3 * X) + 0.1 * X**2, np.cos(X)]
T = np.linspace(X[0], X[-1], 400)


@pytest.mark.parametrize(("m", "bc"), [(3, [(3, 0.0), (4, 0.0)]), (2, [(2, 0.0)])])
def test_error_variance_zero_is_the_natural_interpolating_spline(m, bc):
    # OpenSim's default (mode 3, variance 0) ends at p·el = 1e-15: the natural interpolating
    # spline of degree 2m−1, which scipy builds independently. Values agree to round-off
    # (1e-12 of a unit-size signal); derivative k loses about a factor 1/h per order
    # (h ≈ 0.05 here), so the bounds grow accordingly.
    s = gcvspl(X, Y, half_order=m)
    assert np.max(np.abs(s(X) - Y)) < 1e-12
    for j in range(2):
        ref = make_interp_spline(X, Y[:, j], k=2 * m - 1, bc_type=(bc, bc))
        for d, tol in enumerate((1e-12, 1e-10, 1e-8)):
            assert np.max(np.abs(s(T, d)[:, j] - ref(T, d))) < tol, (m, j, d)


@pytest.mark.parametrize("m", [1, 2, 3])
@pytest.mark.parametrize("n", [6, 64, 65, 200])
@pytest.mark.parametrize("pel", [1e-15, 1.0])
def test_band_solve_matches_dense_solve_across_blocks(m, n, pel):
    # GCVSPL's system (B + p·WE) c = y solved by block LU on diagonal blocks of _BLOCK = 64
    # rows (n = 6, 64: one block; 65: a second block of one row; 200: four, the last partial),
    # at the interpolating end p·el = 1e-15 (OpenSim's default) and a smoothing p·el = 1,
    # against LAPACK's dense solve of the same matrix. Both are solves of one matrix: their
    # difference is bounded by the condition number times the rounding (‖Δc‖/‖c‖ ≲ κ·n·ε;
    # measured ≤ 7e-16 for these κ ≤ 6e3), and the band solve's residual is at rounding
    # level (bound n·1e-14 of ‖y‖; measured ≤ 9e-16).
    from musclesolve.signal import gcvspline as g

    rng = np.random.default_rng(n + 10 * m)
    x = np.cumsum(rng.uniform(0.5, 1.5, n)) * 0.01
    y = rng.standard_normal((n, 3))
    xl = [0.0, *x.tolist()]
    B, bl = g._basis(m, xl)
    WE, el = g._prep(m, xl, [0.0] + [1.0] * n)
    dp = pel / (el / bl)
    c = g._solve(B, WE, m, n, dp, y)
    E = g._system(B, WE, m, n, dp)
    M = np.zeros((n, n))
    for i in range(1, n + 1):
        for l in range(-min(m, i - 1), min(m, n - i) + 1):
            M[i - 1, i - 1 + l] = E[i][l + m]
    ref = np.linalg.solve(M, y)
    kappa = np.linalg.cond(M)
    assert kappa < 1e6  # a well-posed system (the bound below is meaningful)
    err = np.abs(c - ref).max() / np.abs(ref).max()
    assert err <= max(kappa, 1.0) * n * np.finfo(float).eps, (err, kappa)
    assert np.abs(M @ c - y).max() <= 1e-14 * np.abs(y).max() * n


def test_derivatives_match_finite_differences_and_extrapolate_naturally():
    s = gcvspl(X, Y[:, 0], half_order=3)
    h = 1e-5
    fd = (s(T + h) - s(T - h)) / (2 * h)
    # central difference error ~ h²·f'''/6 ≈ 1e-9 for this signal
    assert np.max(np.abs(fd - s(T, 1))) < 1e-7
    # beyond the ends the quintic natural spline is a quadratic: 3rd derivative 0
    out = np.array([X[0] - 0.3, X[-1] + 0.2])
    assert np.allclose(s(out, 3), 0.0, atol=1e-9)
    assert np.all(s(T, 6) == 0.0)  # orders ≥ 2m vanish identically


def test_gcv_mode_agrees_with_scipy_gcv_cubic_smoothing():
    # Both choose the smoothing parameter by generalized cross-validation for the same cubic
    # smoothing spline; the searches differ (golden section vs scipy's), so the curves agree to
    # a small fraction (1e-3) of the noise level 0.05, not to round-off.
    yn = Y[:, 0] + RNG.normal(0.0, 0.05, X.size)
    g = gcvspl(X, yn, half_order=2, mode=2)
    ref = make_smoothing_spline(X, yn)
    assert np.max(np.abs(g(T)[:, 0] - ref(T))) < 5e-4
    assert g.p[0] > 0


def test_bad_input():
    with pytest.raises(InputError, match="needs ≥ 6 points"):
        gcvspl(X[:5], Y[:5])
    with pytest.raises(InputError, match="increase strictly"):
        gcvspl(np.r_[0.0, 1.0, 1.0, 2.0, 3.0, 4.0], np.zeros(6))
    with pytest.raises(InputError, match="finite"):
        gcvspl(X, np.where(X > 1, np.nan, X))
    with pytest.raises(InputError, match="mode"):
        gcvspl(X, Y, mode=7)


# ---- the vectorised BASIS, PREP and SPLDER against the loops they replaced ----
# The loops below are the element-by-element transcription of GCVSPL's BASIS and PREP that
# musclesolve used until the vectorised versions (kept here as the reference). The vectorised
# code does the same operations in the same order per element, so the comparison is exact
# (np.array_equal, and == for the sums bl and el): any reordering of a sum would show.


def _basis_loop(m: int, x: list[float]) -> tuple[list[list[float]], float]:
    """BASIS as the element loops musclesolve used before (a transcription of gcvspl.f)."""
    n = len(x) - 1  # x is 1-based: x[0] unused
    off = m - 1
    B = [[0.0] * (2 * m - 1) for _ in range(n + 2)]
    if m == 1:
        for i in range(1, n + 1):
            B[i][off] = 1.0
        return B, 1.0
    mm1, mp1, m2 = m - 1, m + 1, 2 * m
    qoff = m - 1  # q(1−m : m) stored at q[j + qoff]
    for l in range(1, n + 1):
        q = [0.0] * (2 * m)
        q[mm1 + qoff] = 1.0
        if l != 1 and l != n:
            q[mm1 + qoff] = 1.0 / (x[l + 1] - x[l - 1])
        arg = x[l]
        for i in range(3, m2 + 1):
            ir = mp1 - i
            v = q[ir + qoff]
            if l < i:
                for j in range(l + 1, i + 1):
                    u = v
                    v = q[ir + 1 + qoff]
                    q[ir + qoff] = u + (x[j] - arg) * v
                    ir += 1
            j1 = max(l - i + 1, 1)
            j2 = min(l - 1, n - i)
            if j1 <= j2:
                if i < m2:
                    for j in range(j1, j2 + 1):
                        y = x[i + j]
                        u = v
                        v = q[ir + 1 + qoff]
                        q[ir + qoff] = u + (v - u) * (y - arg) / (y - x[j])
                        ir += 1
                else:
                    for j in range(j1, j2 + 1):
                        u = v
                        v = q[ir + 1 + qoff]
                        q[ir + qoff] = (arg - x[j]) * u + (x[i + j] - arg) * v
                        ir += 1
            nmip1 = n - i + 1
            if nmip1 < l:
                for j in range(nmip1, l):
                    u = v
                    v = q[ir + 1 + qoff]
                    q[ir + qoff] = (arg - x[j]) * u + v
                    ir += 1
        for j in range(-mm1, mm1 + 1):
            B[l][j + off] = q[j + qoff]
    for i in range(1, mm1 + 1):
        for k in range(i, mm1 + 1):
            B[i][-k + off] = 0.0
            B[n + 1 - i][k + off] = 0.0
    bl = sum(abs(B[i][k]) for i in range(1, n + 1) for k in range(2 * m - 1)) / n
    return B, bl


def _prep_loop(m: int, x: list[float], w: list[float]) -> tuple[list[list[float]], float]:
    """PREP as the element loops musclesolve used before (a transcription of gcvspl.f)."""
    n = len(x) - 1
    m2, mp1, m2m1, m2p1 = 2 * m, m + 1, 2 * m - 1, 2 * m + 1
    nm = n - m
    we = [0.0] * (m2p1 * n + 1)  # 1-based flat storage of WE(−m:m, n)
    f1 = -1.0
    if m != 1:
        for i in range(2, m + 1):
            f1 = -f1 * i
        for i in range(mp1, m2m1 + 1):
            f1 *= i
    i1, i2, jm = 1, m, mp1
    for j in range(1, n + 1):
        inc = m2p1
        if j > nm:
            f1 = -f1
            f = f1
        elif j < mp1:
            inc = 1
            f = f1
        else:
            f = f1 * (x[j + m] - x[j - m])
        if j > mp1:
            i1 += 1
        if i2 < n:
            i2 += 1
        jj = jm
        ff = f
        y = x[i1]
        i1p1 = i1 + 1
        for i in range(i1p1, i2 + 1):
            ff /= y - x[i]
        we[jj] = ff
        jj += m2
        i2m1 = i2 - 1
        if i1p1 <= i2m1:
            for l in range(i1p1, i2m1 + 1):
                ff = f
                y = x[l]
                for i in range(i1, l):
                    ff /= y - x[i]
                for i in range(l + 1, i2 + 1):
                    ff /= y - x[i]
                we[jj] = ff
                jj += m2
        ff = f
        y = x[i2]
        for i in range(i1, i2m1 + 1):
            ff /= y - x[i]
        we[jj] = ff
        jj += m2
        jm += inc
    kl = 1
    n2m = m2p1 * n + 1
    for i in range(1, m + 1):
        ku = kl + m - i
        for k in range(kl, ku + 1):
            we[k] = 0.0
            we[n2m - k] = 0.0
        kl += m2p1
    jj = 0
    el = 0.0
    for i in range(1, n + 1):
        wi = w[i]
        for _ in range(m2p1):
            jj += 1
            we[jj] /= wi
            el += abs(we[jj])
    el /= n
    WE = [[0.0] * m2p1 for _ in range(n + 2)]
    for i in range(1, n + 1):
        for k in range(m2p1):
            WE[i][k] = we[(i - 1) * m2p1 + k + 1]
    return WE, el


def _knots(rng: np.random.Generator, n: int) -> np.ndarray:
    # irregular spacing over six decades of scale: cancellations in x_l − x_i differ per knot
    return np.cumsum(rng.uniform(0.1, 2.0, n)) * 10.0 ** rng.uniform(-3, 2)


@pytest.mark.parametrize("m", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("extra", [0, 1, 2, 3, 4, 5, 6, 7, 43, 190])
def test_basis_prep_system_are_bitwise_the_loops(m, extra):
    # n = 2m … 2m + 7 (every end case of the loops' bounds: windows cut at both ends, the
    # alternating sign of PREP's last m columns) and two longer series; unit and random weights.
    from musclesolve.signal import gcvspline as g

    n = 2 * m + extra
    rng = np.random.default_rng(100 * m + extra)
    for w in (np.ones(n), rng.uniform(0.5, 2.0, n)):
        x = _knots(rng, n)
        xl, wl = [0.0, *x.tolist()], [0.0, *w.tolist()]
        B_ref, bl_ref = _basis_loop(m, xl)
        WE_ref, el_ref = _prep_loop(m, xl, wl)
        B, bl = g._basis(m, np.asarray(xl))
        WE, el = g._prep(m, np.asarray(xl), np.asarray(wl))
        assert np.array_equal(B, np.asarray(B_ref)) and bl == bl_ref
        assert np.array_equal(WE, np.asarray(WE_ref)) and el == el_ref
        for pel in (1e-15, 1.0):
            dp = pel / (el / bl)
            E = g._system(B, WE, m, n, dp)
            E_ref = [[0.0] * (2 * m + 1) for _ in range(n + 2)]  # the loop _system replaced
            for i in range(1, n + 1):
                for l in range(-min(m, i - 1), min(m, n - i) + 1):
                    E_ref[i][l + m] = (
                        dp * WE_ref[i][l + m]
                        if abs(l) == m
                        else B_ref[i][l + m - 1] + dp * WE_ref[i][l + m]
                    )
            assert np.array_equal(np.asarray(E), np.asarray(E_ref))


@pytest.mark.parametrize("m", [1, 2, 3, 4])
@pytest.mark.parametrize("n_knots", [8, 9, 30, 200])
def test_splder_interior_points_are_bitwise_the_general_recurrence(m, n_knots):
    # _splder takes the in-place interior recurrence for 2m − 1 ≤ l ≤ n − 2m + 1 and the
    # general one (every end case) elsewhere; both must give the same bits at interior points,
    # for every derivative order, at knots and between them.
    from musclesolve.signal import gcvspline as g

    n = max(n_knots, 2 * m)
    rng = np.random.default_rng(7 * m + n)
    x = _knots(rng, n)
    c = rng.standard_normal((n, 3))
    t = np.concatenate([rng.uniform(x[0], x[-1], 400), x])
    lv = np.searchsorted(x, t, side="right")
    inner = (lv >= 2 * m - 1) & (lv <= n - 2 * m + 1)
    if n >= 4 * m - 1:
        assert inner.sum() > 0  # the comparison below is not empty
    for d in range(2 * m):
        general = g._splder_general(d, m, x, c, t[inner], lv[inner])
        interior = g._splder_interior(d, m, x, c, t[inner], lv[inner])
        assert np.array_equal(interior, general), d
        everywhere = g._splder(d, m, x, c, t)  # mixed: split, evaluated, put back in order
        assert np.array_equal(everywhere, g._splder_general(d, m, x, c, t, lv)), d
