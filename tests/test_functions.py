"""Tests of musclesolve.model.functions: OpenSim's functions, NumPy and CasADi faces."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.interpolate import CubicSpline, make_interp_spline

from musclesolve.errors import ModelError
from musclesolve.io.osim import read_osim
from musclesolve.model.functions import (
    Constant,
    GCVSpline,
    LinearFunction,
    MultiplierFunction,
    NaturalCubicSpline,
    PiecewiseLinearFunction,
    PolynomialFunction,
    SimmSpline,
    function_from_dict,
)
from musclesolve.signal.gcvspline import gcvspl
from tests.conftest import shared_path

# Knots of the g10 rect_fem_r MovingPathPoint x_location (uneven spacing, 17 knots).
KX = (
    -2.0944,
    -1.99997,
    -1.5708,
    -1.45752,
    -1.39626,
    -1.0472,
    -0.698132,
    -0.526391,
    -0.349066,
    -0.174533,
    0,
    0.00017453,
    0.00034907,
    0.0279253,
    0.0872665,
    0.174533,
    2.0944,
)
KY = (
    0.0155805,
    0.0179938,
    0.0275081,
    0.0296564,
    0.0307615,
    0.0365695,
    0.0422074,
    0.0450902,
    0.048391,
    0.0534299,
    0.0617576,
    0.0617669,
    0.0617762,
    0.0633083,
    0.066994,
    0.0733035,
    0.0573481,
)

X_TEST = np.concatenate([np.linspace(-2.5, 2.5, 401), np.asarray(KX)])


def _casadi_eval(fn, x):
    s = ca.SX.sym("x")
    e = fn.casadi(s)
    F = ca.Function("f", [s], [e, ca.jacobian(e, s), ca.hessian(e, s)[0]])
    v, d1, d2 = F.map(len(x))(x)
    return np.asarray(v).ravel(), np.asarray(d1).ravel(), np.asarray(d2).ravel()


ALL = [
    Constant(0.02),
    LinearFunction(2.5, -0.3),
    PolynomialFunction((0.5, -1.0, 2.0, 0.25)),
    SimmSpline(KX, KY),
    NaturalCubicSpline(KX, KY),
    PiecewiseLinearFunction(KX, KY),
    MultiplierFunction(SimmSpline(KX, KY), 0.988523),
    SimmSpline((-2.0944, 0.1745), (0.0014, 0.0014)),
    SimmSpline((0.0, 1.0, 2.0), (0.0, 1.0, 0.5)),
    GCVSpline(KX, KY),  # quintic, error variance 0 (OpenSim's default)
    GCVSpline(KX, KY, 2, 0.0),  # cubic
]


@pytest.mark.parametrize("fn", ALL, ids=lambda f: type(f).__name__)
def test_casadi_matches_numpy_value_and_derivatives(fn):
    # CasADi's AD of the symbolic form must equal OpenSim's analytic calcDerivative (NumPy
    # port) to round-off: 1e-12 relative to the function's scale.
    v, d1, d2 = _casadi_eval(fn, X_TEST)
    # At knots the 2nd derivative of piecewise-linear is a jump; compare away from knots.
    off_knots = np.min(np.abs(X_TEST[:, None] - np.asarray(KX)[None, :]), axis=1) > 1e-9
    np.testing.assert_allclose(v, fn.f(X_TEST), rtol=0, atol=1e-12)
    np.testing.assert_allclose(d1[off_knots], fn.derivative(X_TEST, 1)[off_knots], atol=1e-10)
    np.testing.assert_allclose(d2[off_knots], fn.derivative(X_TEST, 2)[off_knots], atol=1e-8)


def test_simm_spline_interpolates_knots_and_extrapolates_linearly():
    f = SimmSpline(KX, KY)
    np.testing.assert_allclose(f.f(np.asarray(KX)), KY, atol=1e-15)
    # outside the knots: y_end + slope_end·(x − x_end), slope constant (OpenSim's calcValue)
    left = f.f(np.array([-3.0, -4.0]))
    b0 = f.derivative(np.array([KX[0]]))[0]
    np.testing.assert_allclose(left, KY[0] + (np.array([-3.0, -4.0]) - KX[0]) * b0, atol=1e-15)
    assert f.derivative(np.array([-3.0]), 2)[0] == 0.0


def test_simm_spline_reproduces_a_cubic_exactly():
    # The end conditions match the third derivative by divided differences, which are exact
    # for a cubic; so the spline through samples of a cubic is that cubic (to round-off).
    x = np.array([0.0, 0.3, 0.7, 1.2, 2.0, 2.1, 3.0])
    p = np.array([0.4, -1.1, 0.3, 2.0])
    f = SimmSpline(tuple(x), tuple(np.polyval(p, x)))
    xt = np.linspace(0, 3, 97)
    np.testing.assert_allclose(f.f(xt), np.polyval(p, xt), atol=1e-12)
    np.testing.assert_allclose(f.derivative(xt), np.polyval(np.polyder(p), xt), atol=1e-11)


def test_piecewise_linear_and_polynomial_values():
    f = PiecewiseLinearFunction((0.0, 1.0, 3.0), (0.0, 2.0, 3.0))
    np.testing.assert_allclose(f.f(np.array([-1.0, 0.5, 2.0, 4.0])), [-2.0, 1.0, 2.5, 3.5])
    g = PolynomialFunction((2.0, 0.0, -1.0))  # highest order first: 2x² − 1
    np.testing.assert_allclose(g.f(np.array([0.0, 1.0, 2.0])), [-1.0, 1.0, 7.0])


@pytest.mark.parametrize("fn", ALL, ids=lambda f: type(f).__name__)
def test_dict_round_trip(fn):
    g = function_from_dict(fn.to_dict())
    assert g == fn
    np.testing.assert_array_equal(g.f(X_TEST), fn.f(X_TEST))


def test_unknown_function_and_bad_spline_raise():
    with pytest.raises(ModelError, match="supported"):
        function_from_dict({"type": "StepFunction"})
    with pytest.raises(ModelError, match="same length"):
        SimmSpline((0.0, 1.0), (0.0,))


# --------------------------------------------------------------------------------- GCVSpline
# Knots of gait2392's knee_r translation1 (tibia x translation vs knee angle; g2392 model.osim,
# a SimmSpline there): well spaced, 12 knots.
KNEE_X = (
    -2.0944,
    -1.74533,
    -1.39626,
    -1.0472,
    -0.698132,
    -0.349066,
    -0.174533,
    0.197344,
    0.337395,
    0.490178,
    1.52146,
    2.0944,
)
KNEE_Y = (
    -0.0032,
    0.00179,
    0.00411,
    0.0041,
    0.00212,
    -0.001,
    -0.0031,
    -0.005227,
    -0.005435,
    -0.005574,
    -0.005435,
    -0.00525,
)
# On and between the knots and 0.9 rad beyond either end (OpenSim's natural extrapolation).
T_KNEE = np.concatenate([np.linspace(-3.0, 3.0, 601), np.asarray(KNEE_X)])
NATURAL_QUINTIC_BC = ([(3, 0.0), (4, 0.0)], [(3, 0.0), (4, 0.0)])


def _casadi_derivatives(fn, x, orders):
    """CasADi value and AD derivatives of orders 1..orders of fn.casadi, at the points x."""
    s = ca.SX.sym("x")
    outs = [fn.casadi(s)]
    for _ in range(orders):
        outs.append(ca.jacobian(outs[-1], s))
    F = ca.Function("f", [s], outs)
    return [np.asarray(v).ravel() for v in F.map(len(x))(x)]


@pytest.mark.parametrize("half_order", [1, 2, 3, 4])
@pytest.mark.parametrize("knots", ["knee", "rect_fem"])
def test_gcv_casadi_matches_splder_on_between_and_outside_knots(half_order, knots):
    # The CasADi form (Taylor coefficients at each interval's left knot, Horner) and GCVSPL's
    # SPLDER (de Boor's recurrence on the coefficients) are two evaluations of the same
    # polynomial pieces: values, 1st and 2nd derivatives agree to round-off, 1e-12 absolute
    # (values ~1e-2 m, 2nd derivatives up to ~0.3 m/rad²; measured ≤ 3e-16 for m ≤ 3, 2e-14
    # for the heptic on the rect_fem knots, some only 1.7e-4 rad apart). Includes the
    # knots themselves (both faces take the interval to the right of a knot, and the right
    # continuation at x_n) and points outside [x_1, x_n].
    X, Y = (KNEE_X, KNEE_Y) if knots == "knee" else (KX, KY)
    t = np.concatenate([np.linspace(-3.0, 3.0, 601), np.asarray(X)])
    g = GCVSpline(X, Y, half_order)
    v, d1, d2 = _casadi_derivatives(g, t, 2)
    np.testing.assert_allclose(v, g.f(t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(d1, g.derivative(t, 1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(d2, g.derivative(t, 2), rtol=0, atol=1e-12)


@pytest.mark.parametrize("half_order", [2, 3])
def test_gcv_casadi_ad_equals_every_analytic_derivative_off_the_knots(half_order):
    # AD of the CasADi expression up to the top order 2m − 1 (piecewise constant, jumps at the
    # knots, so compared off the knots) equals SPLDER's analytic derivatives; orders ≥ m are
    # zero outside the knots. Tolerance 1e-12 relative to each derivative's largest magnitude
    # (round-off of the Taylor coefficients s^(j)(x_k)/j!; measured ≤ 1e-15 relative).
    g = GCVSpline(KNEE_X, KNEE_Y, half_order)
    X = np.asarray(KNEE_X)
    t = T_KNEE[np.min(np.abs(T_KNEE[:, None] - X[None, :]), axis=1) > 1e-9]
    ad = _casadi_derivatives(g, t, 2 * half_order - 1)
    for j in range(1, 2 * half_order):
        ref = g.derivative(t, j)
        scale = np.abs(ref).max()
        assert scale > 0
        np.testing.assert_allclose(ad[j], ref, rtol=0, atol=1e-12 * scale, err_msg=f"order {j}")
    outside = (t < X[0]) | (t > X[-1])
    for j in range(half_order, 2 * half_order + 1):
        assert np.all(g.derivative(t[outside], j) == 0.0), j


def test_gcv_zero_error_variance_is_the_interpolating_natural_spline():
    # OpenSim's default error variance 0 → GCVSPL mode 3, val 0: p ends at 1e-15/el, i.e. the
    # natural interpolating spline (derivatives m … 2m − 2 vanish at both ends). Independent
    # check against SciPy's natural splines on the well-spaced knee knots: cubic (m = 2,
    # CubicSpline 'natural') and quintic (m = 3, make_interp_spline k = 5 with 3rd and 4th
    # derivatives 0 at the ends). Derivatives 0 … 2m − 2 (continuous) agree to 1e-12 relative
    # to each one's magnitude (the residual p·penalty term and round-off; measured ≤ 4e-14).
    # (On the rect_fem knots, 1.7e-4 rad apart, the two differ by up to 4e-10: the p·penalty
    # term is amplified there, so those knots are not used for this check.)
    X = np.asarray(KNEE_X)
    t = np.linspace(X[0], X[-1], 1001)
    ref = {
        2: CubicSpline(X, KNEE_Y, bc_type="natural"),
        3: make_interp_spline(X, KNEE_Y, k=5, bc_type=NATURAL_QUINTIC_BC),
    }
    for m, sp in ref.items():
        g = GCVSpline(KNEE_X, KNEE_Y, m)
        # interpolates: 1e-16 m (the data are ~5e-3 m; p·el = 1e-15 leaves ~1e-18)
        np.testing.assert_allclose(g.f(X), KNEE_Y, rtol=0, atol=1e-16)
        for j in range(2 * m - 1):
            mine = g.f(t) if j == 0 else g.derivative(t, j)
            want = sp(t, j)
            tol = 1e-12 * np.abs(want).max()
            np.testing.assert_allclose(mine, want, rtol=0, atol=tol, err_msg=f"m={m}, order {j}")


def test_gcv_extrapolates_with_the_end_polynomial_of_degree_m_minus_1():
    # Outside [x_1, x_n] SPLDER continues the natural spline with the polynomial of degree
    # m − 1 matching derivatives 0 … m − 1 at the end knot (no clamping; Simbody's range
    # assert is debug-only). End derivatives from SciPy's natural quintic (independent of
    # GCVSPL); tolerance 1e-12 (values ~5e-3 m, curvature ~3e-2 m/rad²; the fits agree to
    # ~1e-16 at the knot and the quadratic multiplies that by at most ~1).
    X = np.asarray(KNEE_X)
    sp = make_interp_spline(X, KNEE_Y, k=5, bc_type=NATURAL_QUINTIC_BC)
    g = GCVSpline(KNEE_X, KNEE_Y, 3)
    for xe, t in ((X[0], np.array([-3.0, -2.5, -2.1])), (X[-1], np.array([2.1, 2.5, 3.0]))):
        want = sum(sp(xe, j) / math.factorial(j) * (t - xe) ** j for j in range(3))
        np.testing.assert_allclose(g.f(t), want, rtol=0, atol=1e-12)
        np.testing.assert_allclose(g.derivative(t, 2), np.full(3, sp(xe, 2)), rtol=0, atol=1e-12)
    # the cubic GCV spline extrapolates linearly (unlike SciPy's CubicSpline, which continues
    # the end cubic): the slope at the end knot, zero second derivative
    c = GCVSpline(KNEE_X, KNEE_Y, 2)
    b = c.derivative(X[[-1]])[0]
    tr = np.array([2.5, 3.0])
    np.testing.assert_allclose(c.f(tr), KNEE_Y[-1] + b * (tr - X[-1]), rtol=0, atol=1e-15)
    assert np.all(c.derivative(tr, 2) == 0.0)


def test_gcv_error_variance_selects_the_gcvspl_mode():
    # OpenSim's createSimTKFunction: error_variance ≥ 0 → fitFromErrorVariance (mode 3, val =
    # error_variance), < 0 → fitFromGCV (mode 2); unit weights always. The same fit must come
    # out exactly (same code path); a positive variance smooths (no longer interpolates).
    t = np.linspace(-2.5, 2.5, 51)
    for ev, mode, val in ((1e-7, 3, 1e-7), (-1.0, 2, 0.0)):
        g = GCVSpline(KNEE_X, KNEE_Y, 3, ev)
        ref = gcvspl(KNEE_X, KNEE_Y, half_order=3, mode=mode, val=val)
        np.testing.assert_array_equal(g.f(t), ref(t)[:, 0])
        np.testing.assert_array_equal(g.derivative(t, 2), ref(t, 2)[:, 0])
    smooth = GCVSpline(KNEE_X, KNEE_Y, 3, 1e-7)
    assert np.abs(smooth.f(np.asarray(KNEE_X)) - KNEE_Y).max() > 1e-5


def test_gcv_vectorized_shapes_and_scalar_casadi():
    g = GCVSpline(KNEE_X, KNEE_Y)
    grid = np.linspace(-1.0, 1.0, 12).reshape(3, 4)
    assert g.f(grid).shape == (3, 4) and g.derivative(grid, 1).shape == (3, 4)
    assert g.f(0.3).shape == ()
    # a DM or a plain float argument gives a DM equal to the NumPy value (1e-15: round-off)
    assert abs(float(g.casadi(0.3)) - float(g.f(0.3))) < 1e-15
    assert abs(float(g.casadi(ca.DM(0.0))) - float(g.f(0.0))) < 1e-15


def test_gcv_invalid_data_raise():
    with pytest.raises(ModelError, match=r"GCVSpline.*needs ≥ 6 points"):
        GCVSpline((0.0, 1.0), (0.0, 1.0))
    with pytest.raises(ModelError, match="same length"):
        GCVSpline(KNEE_X, KNEE_Y[:-1])
    with pytest.raises(ModelError, match="increase strictly"):
        GCVSpline((*KNEE_X[:5], KNEE_X[4], *KNEE_X[6:]), KNEE_Y)
    with pytest.raises(ModelError, match="half_order"):
        GCVSpline(KNEE_X, KNEE_Y, 0)
    with pytest.raises(ValueError, match="order"):
        GCVSpline(KNEE_X, KNEE_Y).derivative(0.0, 0)
    # no y values (a pre-4.0 file that stored only coefficients): kept, raises when evaluated
    old = GCVSpline(KNEE_X, ())
    for call in (lambda: old.f(0.0), lambda: old.derivative(0.0), lambda: old.casadi(0.0)):
        with pytest.raises(ModelError, match="no y values"):
            call()


@pytest.mark.shared
def test_gcv_spline_element_parses_from_an_osim_file(tmp_path):
    # OpenSim 4.x writes every GCVSpline property: half_order, error_variance, x, y, weights and
    # coefficients. Only x, y, half_order and error_variance matter (createSimTKFunction refits
    # with unit weights and overwrites coefficients), so the junk weights/coefficients below
    # must not change the function. Put it in place of g2392's knee_r translation1 SimmSpline.
    src = shared_path("reference", "opensim-4.6", "g2392", "model.osim").read_text()
    i = src.index("<x> -2.0944 -1.74533 -1.39626 -1.0472 -0.698132 -0.349066 -0.174533 0.197344")
    i = src.rindex("<SimmSpline>", 0, i)
    j = src.index("</SimmSpline>", i) + len("</SimmSpline>")
    n = len(KNEE_X)
    gcv = (
        '<GCVSpline name="knee_tx">\n'
        "  <half_order>3</half_order>\n"
        "  <error_variance>0</error_variance>\n"
        f"  <x> {' '.join(repr(v) for v in KNEE_X)}</x>\n"
        f"  <y> {' '.join(repr(v) for v in KNEE_Y)}</y>\n"
        f"  <weights> {' '.join(['7'] * n)}</weights>\n"
        f"  <coefficients> {' '.join(['123'] * n)}</coefficients>\n"
        "</GCVSpline>"
    )
    path = tmp_path / "gcv_knee.osim"
    path.write_text(src[:i] + gcv + src[j:])
    model = read_osim(path)
    knee = next(jt for jt in model.joints if jt.name == "knee_r")
    fns = [a.function for a in knee.axes if a.kind == "translation"]
    inner = [f.function if isinstance(f, MultiplierFunction) else f for f in fns]
    gcvs = [f for f in inner if isinstance(f, GCVSpline)]
    assert len(gcvs) == 1
    assert gcvs[0] == GCVSpline(KNEE_X, KNEE_Y, 3, 0.0)
    np.testing.assert_array_equal(gcvs[0].f(T_KNEE), GCVSpline(KNEE_X, KNEE_Y).f(T_KNEE))
