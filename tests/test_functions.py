"""Tests of musclesolve.model.functions: OpenSim's functions, NumPy and CasADi faces."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from musclesolve.errors import ModelError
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


def test_unknown_function_and_gcv_evaluation_raise():
    with pytest.raises(ModelError, match="supported"):
        function_from_dict({"type": "StepFunction"})
    with pytest.raises(ModelError, match="GCVSpline"):
        GCVSpline((0.0, 1.0), (0.0, 1.0)).f(0.5)
    with pytest.raises(ModelError, match="same length"):
        SimmSpline((0.0, 1.0), (0.0,))
