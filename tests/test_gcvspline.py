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
