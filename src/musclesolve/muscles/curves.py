"""Hill-type muscle curves of OpenSim's muscle classes, vectorised over muscles.

Every curve set holds the curves of n muscles and evaluates column j of an input of shape
(..., n_muscles) with muscle j's curve. All return dimensionless multipliers of F0 and have
derivatives with respect to their argument. Arguments:

* ``l`` normalised fibre length l/l_opt;
* ``v`` normalised fibre velocity v/(v_max·l_opt), positive when lengthening;
* ``lt`` normalised tendon length l_t/l_ts (tendon strain ε = lt − 1).

Classes
-------
:class:`MillardCurves`
    Millard2012EquilibriumMuscle: quintic Bézier curves built as OpenSim's
    ``SmoothSegmentedFunctionFactory`` builds them (see :mod:`musclesolve.muscles.bezier`).
:class:`ThelenCurves`
    Thelen2003Muscle (Thelen 2003, J Biomech Eng 125:70, as coded in OpenSim's
    Thelen2003Muscle.cpp): f_L = exp(−(l−1)²/γ); f_PE = (exp(k_PE(l−1)/ε0) − 1)/(exp(k_PE) − 1)
    for l > 1 else 0; tendon exponential toe to ε_toe = 99·ε0·e³/(166·e³ − 67), then linear;
    force–velocity from the closed-form inverse of Thelen's Eq. 6–7 with OpenSim's linear
    extrapolation (see :meth:`ThelenCurves.force_velocity`).
:class:`DeGrooteCurves`
    DeGrooteFregly2016Muscle (De Groote et al. 2016, Ann Biomed Eng 44:2922, constants as in
    OpenSim's DeGrooteFregly2016Muscle.h).
:class:`CompositeCurves`
    A model with several classes: each class's curves on its columns.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from musclesolve.muscles.bezier import (
    BezierCurveSet,
    BezierSegments,
    corner_control_points,
    scale_curviness,
)
from musclesolve.muscles.parameters import (
    MillardActiveForceLength,
    MillardFiberForceLength,
    MillardForceVelocity,
    MillardTendonForceLength,
    MuscleParameters,
    millard_effective_curves,
)

__all__ = [
    "CompositeCurves",
    "DeGrooteCurves",
    "MillardCurves",
    "MuscleCurves",
    "ThelenCurves",
    "curves_for",
    "millard_active_force_length_curve",
    "millard_fiber_force_length_curve",
    "millard_force_velocity_curve",
    "millard_tendon_force_length_curve",
]

Array = NDArray[np.float64]


def _as(x: ArrayLike) -> Array:
    return np.asarray(x, dtype=float)


class MuscleCurves:
    """Interface of a set of muscle curves (see the module docstring for the arguments)."""

    n_muscles: int

    def active_force_length(self, l: ArrayLike) -> Array:
        """Active force–length multiplier f_L(l̃)."""
        raise NotImplementedError

    def active_force_length_derivative(self, l: ArrayLike) -> Array:
        """d f_L / d l̃."""
        raise NotImplementedError

    def force_velocity(self, v: ArrayLike, activation: ArrayLike = 1.0) -> Array:
        """Force–velocity multiplier f_V(ṽ) (Thelen's also depends on activation)."""
        raise NotImplementedError

    def force_velocity_derivative(self, v: ArrayLike, activation: ArrayLike = 1.0) -> Array:
        """d f_V / d ṽ."""
        raise NotImplementedError

    def passive_force_length(self, l: ArrayLike) -> Array:
        """Passive (elastic) fibre force–length multiplier f_PE(l̃)."""
        raise NotImplementedError

    def passive_force_length_derivative(self, l: ArrayLike) -> Array:
        """d f_PE / d l̃."""
        raise NotImplementedError

    def tendon_force_length(self, lt: ArrayLike) -> Array:
        """Tendon force–length multiplier f_T(l̃_t) with l̃_t = l_t / l_ts."""
        raise NotImplementedError

    def tendon_force_length_derivative(self, lt: ArrayLike) -> Array:
        """d f_T / d l̃_t."""
        raise NotImplementedError


# --------------------------------------------------------------------------------------------
# Millard2012EquilibriumMuscle
# --------------------------------------------------------------------------------------------


def millard_active_force_length_curve(p: MillardActiveForceLength) -> BezierSegments:
    """``createFiberActiveForceLengthCurve(x0, x1, 1, x3, ylow, slope, curviness=1)``.

    Five corner sections: ascending limb from (x0, ylow) to the shallow-slope plateau starting at
    the transition length x1, the shoulder at 1 − 0.05, the peak (1, 1), the descending limb to
    (x3, ylow); linear (flat at ylow) outside [x0, x3].
    """
    x0 = p.min_norm_active_fiber_length
    x1 = p.transition_norm_fiber_length
    x2 = 1.0
    x3 = p.max_norm_active_fiber_length
    ylow = p.minimum_value
    dydx = p.shallow_ascending_slope
    c = scale_curviness(1.0)
    x_delta = 0.05 * x2
    xs = x2 - x_delta
    y0 = 0.0
    dydx0 = 0.0
    y1 = 1.0 - dydx * (xs - x1)
    dydx01 = 1.25 * (y1 - y0) / (x1 - x0)
    x01 = x0 + 0.5 * (x1 - x0)
    y01 = y0 + 0.5 * (y1 - y0)
    x1s = x1 + 0.5 * (xs - x1)
    y1s = y1 + 0.5 * (1.0 - y1)
    dydx1s = dydx
    y2 = 1.0
    dydx2 = 0.0
    y3 = 0.0
    dydx3 = 0.0
    x23 = (x2 + x_delta) + 0.5 * (x3 - (x2 + x_delta))
    y23 = y2 + 0.5 * (y3 - y2)
    dydx23 = (y3 - y2) / ((x3 - x_delta) - (x2 + x_delta))
    sections = [
        corner_control_points(x0, ylow, dydx0, x01, y01, dydx01, c),
        corner_control_points(x01, y01, dydx01, x1s, y1s, dydx1s, c),
        corner_control_points(x1s, y1s, dydx1s, x2, y2, dydx2, c),
        corner_control_points(x2, y2, dydx2, x23, y23, dydx23, c),
        corner_control_points(x23, y23, dydx23, x3, ylow, dydx3, c),
    ]
    return BezierSegments(
        np.array([s[0] for s in sections]),
        np.array([s[1] for s in sections]),
        x0,
        x3,
        ylow,
        ylow,
        0.0,
        0.0,
    )


def millard_force_velocity_curve(p: MillardForceVelocity) -> BezierSegments:
    """``createFiberForceVelocityCurve``: four corners through (−1, 0), (−0.9, ·), (0, 1),
    (0.9, ·), (1, fmaxE); linear with the end slopes outside [−1, 1]."""
    fmax_e = p.max_eccentric_velocity_force_multiplier
    dydx_c = p.concentric_slope_at_vmax
    dydx_near_c = p.concentric_slope_near_vmax
    dydx_iso = p.isometric_slope
    dydx_e = p.eccentric_slope_at_vmax
    dydx_near_e = p.eccentric_slope_near_vmax
    c_c = scale_curviness(p.concentric_curviness)
    c_e = scale_curviness(p.eccentric_curviness)
    x_c, y_c = -1.0, 0.0
    x_near_c = -0.9
    y_near_c = y_c + 0.5 * dydx_near_c * (x_near_c - x_c) + 0.5 * dydx_c * (x_near_c - x_c)
    x_iso, y_iso = 0.0, 1.0
    x_e, y_e = 1.0, fmax_e
    x_near_e = 0.9
    y_near_e = y_e + 0.5 * dydx_near_e * (x_near_e - x_e) + 0.5 * dydx_e * (x_near_e - x_e)
    sections = [
        corner_control_points(x_c, y_c, dydx_c, x_near_c, y_near_c, dydx_near_c, c_c),
        corner_control_points(x_near_c, y_near_c, dydx_near_c, x_iso, y_iso, dydx_iso, c_c),
        corner_control_points(x_iso, y_iso, dydx_iso, x_near_e, y_near_e, dydx_near_e, c_e),
        corner_control_points(x_near_e, y_near_e, dydx_near_e, x_e, y_e, dydx_e, c_e),
    ]
    return BezierSegments(
        np.array([s[0] for s in sections]),
        np.array([s[1] for s in sections]),
        x_c,
        x_e,
        y_c,
        y_e,
        dydx_c,
        dydx_e,
    )


def millard_fiber_force_length_curve(p: MillardFiberForceLength) -> BezierSegments:
    """``createFiberForceLengthCurve(e0, e1, kLow, kIso, curviness)``.

    Without the optional properties OpenSim uses kIso = 2/(e1 − e0), kLow = 0.2, curviness 0.75
    (FiberForceLengthCurve.cpp). Zero below 1 + e0, linear with slope kIso above 1 + e1.
    """
    e0 = p.strain_at_zero_force
    e1 = p.strain_at_one_norm_force
    if p.stiffness_at_one_norm_force is None:
        k_iso = 2.0 / (e1 - e0)
        k_low = 0.2
        curviness = 0.75
    else:
        k_iso = p.stiffness_at_one_norm_force
        k_low = float(p.stiffness_at_low_force)  # type: ignore[arg-type]
        curviness = float(p.curviness)  # type: ignore[arg-type]
    c = scale_curviness(curviness)
    x_zero, y_zero = 1.0 + e0, 0.0
    x_iso, y_iso = 1.0 + e1, 1.0
    delta_x = min(0.1 * (1.0 / k_iso), 0.1 * (x_iso - x_zero))
    x_low = x_zero + delta_x
    x_foot = x_zero + 0.5 * (x_low - x_zero)
    y_foot = 0.0
    y_low = y_foot + k_low * (x_low - x_foot)
    p0 = corner_control_points(x_zero, y_zero, 0.0, x_low, y_low, k_low, c)
    p1 = corner_control_points(x_low, y_low, k_low, x_iso, y_iso, k_iso, c)
    return BezierSegments(
        np.array([p0[0], p1[0]]), np.array([p0[1], p1[1]]), x_zero, x_iso, y_zero, y_iso, 0.0, k_iso
    )


def millard_tendon_force_length_curve(p: MillardTendonForceLength) -> BezierSegments:
    """``createTendonForceLengthCurve(eIso, kIso, fToe, curviness)``.

    Without the optional properties OpenSim uses kIso = 1.375/eIso, fToe = 2/3, curviness 0.5
    (TendonForceLengthCurve.cpp). Zero below slack, linear with slope kIso beyond the toe.
    """
    e_iso = p.strain_at_one_norm_force
    if p.stiffness_at_one_norm_force is None:
        k_iso = 1.375 / e_iso
        f_toe = 2.0 / 3.0
        curviness = 0.5
    else:
        k_iso = p.stiffness_at_one_norm_force
        f_toe = float(p.norm_force_at_toe_end)  # type: ignore[arg-type]
        curviness = float(p.curviness)  # type: ignore[arg-type]
    c = scale_curviness(curviness)
    x0, y0, dydx0 = 1.0, 0.0, 0.0
    x_iso, y_iso = 1.0 + e_iso, 1.0
    y_toe = f_toe
    x_toe = (y_toe - 1.0) / k_iso + x_iso
    x_foot = 1.0 + (x_toe - 1.0) / 10.0
    y_foot = 0.0
    y_toe_mid = y_toe * 0.5
    x_toe_mid = (y_toe_mid - y_iso) / k_iso + x_iso
    dydx_toe_mid = (y_toe_mid - y_foot) / (x_toe_mid - x_foot)
    x_toe_ctrl = x_foot + 0.5 * (x_toe_mid - x_foot)
    y_toe_ctrl = y_foot + dydx_toe_mid * (x_toe_ctrl - x_foot)
    p0 = corner_control_points(x0, y0, dydx0, x_toe_ctrl, y_toe_ctrl, dydx_toe_mid, c)
    p1 = corner_control_points(x_toe_ctrl, y_toe_ctrl, dydx_toe_mid, x_toe, y_toe, k_iso, c)
    return BezierSegments(
        np.array([p0[0], p1[0]]), np.array([p0[1], p1[1]]), x0, x_toe, y0, y_toe, dydx0, k_iso
    )


class MillardCurves(MuscleCurves):
    """Millard2012EquilibriumMuscle curves of a set of muscles (effective parameters, see
    :func:`~musclesolve.muscles.parameters.millard_effective_curves`)."""

    def __init__(self, params: Sequence[MuscleParameters]) -> None:
        eff = [millard_effective_curves(p) for p in params]
        self.n_muscles = len(eff)
        self.fal = BezierCurveSet(
            [millard_active_force_length_curve(e.active_force_length) for e in eff]
        )
        self.fv = BezierCurveSet([millard_force_velocity_curve(e.force_velocity) for e in eff])
        self.fpe = BezierCurveSet(
            [millard_fiber_force_length_curve(e.fiber_force_length) for e in eff]
        )
        self.fse = BezierCurveSet(
            [millard_tendon_force_length_curve(e.tendon_force_length) for e in eff]
        )

    def active_force_length(self, l: ArrayLike) -> Array:
        return self.fal.value(l)

    def active_force_length_derivative(self, l: ArrayLike) -> Array:
        return self.fal.derivative(l)

    def force_velocity(self, v: ArrayLike, activation: ArrayLike = 1.0) -> Array:
        return self.fv.value(v)

    def force_velocity_derivative(self, v: ArrayLike, activation: ArrayLike = 1.0) -> Array:
        return self.fv.derivative(v)

    def passive_force_length(self, l: ArrayLike) -> Array:
        return self.fpe.value(l)

    def passive_force_length_derivative(self, l: ArrayLike) -> Array:
        return self.fpe.derivative(l)

    def tendon_force_length(self, lt: ArrayLike) -> Array:
        return self.fse.value(lt)

    def tendon_force_length_derivative(self, lt: ArrayLike) -> Array:
        return self.fse.derivative(lt)


# --------------------------------------------------------------------------------------------
# Thelen2003Muscle
# --------------------------------------------------------------------------------------------


class ThelenCurves(MuscleCurves):
    """Thelen2003Muscle curves of a set of muscles (parameters per muscle).

    Force–velocity: Thelen (2003) Eq. 6–7 give the normalised velocity ṽ of a fibre producing
    active force F = a·f_L·f_V (b = a·f_L + F/A_f concentric, b = (2 + 2/A_f)(a·f_L·F_len − F)/
    (F_len − 1) eccentric; ṽ = (0.25 + 0.75a)(F − a·f_L)/b), with OpenSim's linear
    extrapolation below F = 0 and above F = threshold·F_len·a·f_L. OpenSim inverts it with
    Newton iterations (``calcfvInv``, tolerance 1e-6 on ṽ); here it is inverted in closed form.
    With k = 0.25 + 0.75a:

    * concentric, −k < ṽ ≤ 0:  f_V = (k + ṽ) / (k − ṽ/A_f);
    * eccentric, 0 < ṽ < ṽ_t:  f_V = (k + ṽ·c·F_len) / (k + ṽ·c),  c = (2 + 2/A_f)/(F_len − 1);
    * beyond either end, f_V is linear in ṽ with slope 1/(dṽ/dF) at the end (OpenSim's
      extrapolation): below ṽ = −k from f_V = 0, above ṽ_t from f_V = threshold·F_len.
    """

    def __init__(self, params: Sequence[MuscleParameters]) -> None:
        th = []
        for p in params:
            if p.thelen is None:
                raise ValueError(f"muscle {p.name!r} has no Thelen2003Muscle parameters")
            th.append(p.thelen)
        self.n_muscles = len(th)

        def arr(name: str) -> Array:
            return np.array([getattr(t, name) for t in th], dtype=float)

        self.e0_tendon = arr("FmaxTendonStrain")
        self.e0_muscle = arr("FmaxMuscleStrain")
        self.k_active = arr("KshapeActive")
        self.k_passive = arr("KshapePassive")
        self.af = arr("Af")
        self.flen = arr("Flen")
        self.fv_threshold = arr("fv_linear_extrap_threshold")
        e3 = math.exp(3.0)
        self.e_toe = 99.0 * self.e0_tendon * e3 / (166.0 * e3 - 67.0)
        self.k_lin = 0.67 / (self.e0_tendon - self.e_toe)
        self.k_toe = 3.0
        self.f_toe = 0.33

    def active_force_length(self, l: ArrayLike) -> Array:
        x = _as(l) - 1.0
        return np.exp(-(x * x) / self.k_active)

    def active_force_length_derivative(self, l: ArrayLike) -> Array:
        x = _as(l) - 1.0
        return -2.0 * x / self.k_active * np.exp(-(x * x) / self.k_active)

    def passive_force_length(self, l: ArrayLike) -> Array:
        la = _as(l)
        with np.errstate(over="ignore"):
            f = np.expm1(self.k_passive * (la - 1.0) / self.e0_muscle) / np.expm1(self.k_passive)
        return np.where(la > 1.0, f, 0.0)

    def passive_force_length_derivative(self, l: ArrayLike) -> Array:
        la = _as(l)
        with np.errstate(over="ignore"):
            d = (
                self.k_passive
                / self.e0_muscle
                * np.exp(self.k_passive * (la - 1.0) / self.e0_muscle)
                / np.expm1(self.k_passive)
            )
        return np.where(la > 1.0, d, 0.0)

    def tendon_force_length(self, lt: ArrayLike) -> Array:
        x = _as(lt) - 1.0
        toe = (
            self.f_toe
            / math.expm1(self.k_toe)
            * np.expm1(self.k_toe * np.minimum(x, self.e_toe) / self.e_toe)
        )
        lin = self.k_lin * (x - self.e_toe) + self.f_toe
        return np.where(x > self.e_toe, lin, np.where(x > 0.0, toe, 0.0))

    def tendon_force_length_derivative(self, lt: ArrayLike) -> Array:
        x = _as(lt) - 1.0
        toe = (
            self.f_toe
            / math.expm1(self.k_toe)
            * (self.k_toe / self.e_toe)
            * np.exp(self.k_toe * np.minimum(x, self.e_toe) / self.e_toe)
        )
        return np.where(x > self.e_toe, self.k_lin * np.ones_like(x), np.where(x > 0.0, toe, 0.0))

    # Force-velocity -----------------------------------------------------------------------

    def _fv_pieces(self, activation: ArrayLike) -> dict[str, Any]:
        a = _as(activation)
        k = 0.25 + 0.75 * a
        af = self.af
        flen = self.flen
        c = (2.0 + 2.0 / af) / (flen - 1.0)
        # Concentric end (F = 0): ṽ = −k, dṽ/dF·(a·f_L) = k/(0) ... per unit a·f_L:
        # dṽ/df at f = 0 is k/b − k(f − 1)/b² · db with b = 1 + f/A_f → k + k/A_f.
        dvdf_c = k * (1.0 + 1.0 / af)
        # Eccentric end f_t = threshold·F_len: b = c'(F_len − f_t) with c' = (2 + 2/A_f)/(F_len−1)
        f_t = self.fv_threshold * flen
        b_t = c * (flen - f_t)
        v_t = k * (f_t - 1.0) / b_t
        dvdf_e = k / b_t + k * (f_t - 1.0) / (b_t * b_t) * c
        return {"k": k, "c": c, "dvdf_c": dvdf_c, "f_t": f_t, "v_t": v_t, "dvdf_e": dvdf_e}

    def force_velocity(self, v: ArrayLike, activation: ArrayLike = 1.0) -> Array:
        """Force–velocity multiplier f_V(ṽ; a), the inverse of Thelen's Eq. 6–7 (see class)."""
        va = _as(v)
        q = self._fv_pieces(activation)
        k, c = q["k"], q["c"]
        flen, af = self.flen, self.af
        with np.errstate(divide="ignore", invalid="ignore"):
            conc = (k + va) / (k - va / af)
            ecc = (k + va * c * flen) / (k + va * c)
        below = (va + k) / q["dvdf_c"]  # linear from (ṽ = −k, f = 0)
        above = q["f_t"] + (va - q["v_t"]) / q["dvdf_e"]
        out = np.where(
            va <= -k,
            below,
            np.where(va <= 0.0, conc, np.where(va < q["v_t"], ecc, above)),
        )
        return np.asarray(out, dtype=float)

    def force_velocity_derivative(self, v: ArrayLike, activation: ArrayLike = 1.0) -> Array:
        """d f_V / d ṽ of :meth:`force_velocity`."""
        va = _as(v)
        q = self._fv_pieces(activation)
        k, c = q["k"], q["c"]
        flen, af = self.flen, self.af
        with np.errstate(divide="ignore", invalid="ignore"):
            d_conc = (k - va / af + (k + va) / af) / (k - va / af) ** 2
            d_ecc = (c * flen * (k + va * c) - c * (k + va * c * flen)) / (k + va * c) ** 2
        out = np.where(
            va <= -k,
            1.0 / q["dvdf_c"] + 0.0 * va,
            np.where(
                va <= 0.0, d_conc, np.where(va < q["v_t"], d_ecc, 1.0 / q["dvdf_e"] + 0.0 * va)
            ),
        )
        return np.asarray(out, dtype=float)

    def force_velocity_newton(
        self, v: ArrayLike, activation: ArrayLike = 1.0, tol: float = 1e-6, max_iter: int = 100
    ) -> Array:
        """f_V as OpenSim's ``calcfvInv`` computes it: Newton on F from f_V = 1 (for checks).

        Replicates OpenSim's loop (the residual is tested *before* each update, so one step is
        taken after the residual falls below ``tol``); with f_L = 1 without loss of generality,
        since Thelen's relation is homogeneous in a·f_L.
        """
        va = _as(v)
        a = np.broadcast_to(_as(activation), np.broadcast_shapes(va.shape, np.shape(activation)))
        a_b, v_b = np.broadcast_arrays(a, va)
        af = np.broadcast_to(self.af, v_b.shape)
        flen = np.broadcast_to(self.flen, v_b.shape)
        thr = np.broadcast_to(self.fv_threshold, v_b.shape)
        fm = a_b * 1.0  # a·f_L·f_V with f_V = 1
        active = np.ones(v_b.shape, dtype=bool)
        afl = a_b
        for _ in range(max_iter):
            k = 0.25 + 0.75 * a_b
            asy_e = afl * flen
            inside = (fm > 0.0) & (fm < asy_e * thr)
            fm0 = np.where(fm <= 0.0, 0.0, thr * asy_e)
            fm_b = np.where(inside, fm, fm0)
            conc = fm_b <= afl
            b = np.where(conc, afl + fm_b / af, (2 + 2 / af) * (afl * flen - fm_b) / (flen - 1))
            db = np.where(conc, 1 / af, (2 + 2 / af) * (-1) / (flen - 1))
            d0 = k * (fm_b - afl) / b
            dd = k / b - k * (fm_b - afl) / (b * b) * db
            dl = np.where(inside, d0, d0 + dd * (fm - fm0))
            ferr = dl - v_b
            step = np.where(np.abs(dd) > 1e-12, -ferr / dd, 0.0)
            fm = np.where(active, fm + step, fm)
            active = active & (np.abs(ferr) >= tol)
            if not np.any(active):
                break
        return np.maximum(0.0, fm / afl)


# --------------------------------------------------------------------------------------------
# DeGrooteFregly2016Muscle
# --------------------------------------------------------------------------------------------

_B = (
    (0.8150671134243542, 1.055033428970575, 0.162384573599574, 0.063303448465465),
    (0.433004984392647, 0.716775413397760, -0.029947116970696, 0.200356847296188),
    (0.1, 1.0, 0.353553390593274, 0.0),
)
_D1, _D2, _D3, _D4 = -0.3211346127989808, -8.149, -0.374, 0.8825327733249912
_C1, _C2, _C3 = 0.200, 1.0, 0.200
_KPE = 4.0
_MIN_NORM_FIBER_LENGTH = 0.2


class DeGrooteCurves(MuscleCurves):
    """DeGrooteFregly2016Muscle curves (De Groote et al. 2016, OpenSim's constants).

    f_L = Σ_{i=1}^{3} b1i·exp(−½(x − b2i)²/(b3i + b4i·x)²), x = (l̃ − 1)/s + 1 (s the width scale);
    f_V = d1·ln(d2ṽ + d3 + sqrt((d2ṽ + d3)² + 1)) + d4;
    f_PE = (exp(k_PE(l̃ − 1)/ε0) − o)/(exp(k_PE) − o), o = exp(k_PE(0.2 − 1)/ε0);
    f_T = c1·exp(k_T(l̃_t − c2)) − c3, k_T = ln((1 + c3)/c1)/(1 + ε_T0 − c2).
    """

    def __init__(self, params: Sequence[MuscleParameters]) -> None:
        dg = []
        for p in params:
            if p.degroote is None:
                raise ValueError(f"muscle {p.name!r} has no DeGrooteFregly2016Muscle parameters")
            dg.append(p.degroote)
        self.n_muscles = len(dg)
        self.width = np.array([d.active_force_width_scale for d in dg], dtype=float)
        self.e0 = np.array([d.passive_fiber_strain_at_one_norm_force for d in dg], dtype=float)
        self.no_passive = np.array([d.ignore_passive_fiber_force for d in dg], dtype=bool)
        et = np.array([d.tendon_strain_at_one_norm_force for d in dg], dtype=float)
        self.k_t = np.log((1.0 + _C3) / _C1) / (1.0 + et - _C2)

    def active_force_length(self, l: ArrayLike) -> Array:
        x = (_as(l) - 1.0) / self.width + 1.0
        out = np.zeros(np.broadcast_shapes(x.shape, self.width.shape))
        for b1, b2, b3, b4 in _B:
            out = out + b1 * np.exp(-0.5 * (x - b2) ** 2 / (b3 + b4 * x) ** 2)
        return out

    def active_force_length_derivative(self, l: ArrayLike) -> Array:
        x = (_as(l) - 1.0) / self.width + 1.0
        out = np.zeros(np.broadcast_shapes(x.shape, self.width.shape))
        for b1, b2, b3, b4 in _B:
            s = b3 + b4 * x
            out = (
                out + b1 * np.exp(-((b2 - x) ** 2) / (2 * s * s)) * (b2 - x) * (b3 + b2 * b4) / s**3
            )
        return out / self.width

    def force_velocity(self, v: ArrayLike, activation: ArrayLike = 1.0) -> Array:
        t = _D2 * _as(v) + _D3
        return _D1 * np.log(t + np.sqrt(t * t + 1.0)) + _D4 + np.zeros(self.width.shape)

    def force_velocity_derivative(self, v: ArrayLike, activation: ArrayLike = 1.0) -> Array:
        t = _D2 * _as(v) + _D3
        return _D1 * _D2 / np.sqrt(t * t + 1.0) + np.zeros(self.width.shape)

    def passive_force_length(self, l: ArrayLike) -> Array:
        offset = np.exp(_KPE * (_MIN_NORM_FIBER_LENGTH - 1.0) / self.e0)
        f = (np.exp(_KPE * (_as(l) - 1.0) / self.e0) - offset) / (math.exp(_KPE) - offset)
        return np.where(self.no_passive, 0.0, f)

    def passive_force_length_derivative(self, l: ArrayLike) -> Array:
        offset = np.exp(_KPE * (_MIN_NORM_FIBER_LENGTH - 1.0) / self.e0)
        d = _KPE * np.exp(_KPE * (_as(l) - 1.0) / self.e0) / (self.e0 * (math.exp(_KPE) - offset))
        return np.where(self.no_passive, 0.0, d)

    def tendon_force_length(self, lt: ArrayLike) -> Array:
        return _C1 * np.exp(self.k_t * (_as(lt) - _C2)) - _C3

    def tendon_force_length_derivative(self, lt: ArrayLike) -> Array:
        return _C1 * self.k_t * np.exp(self.k_t * (_as(lt) - _C2))


# --------------------------------------------------------------------------------------------
# Mixed models
# --------------------------------------------------------------------------------------------

_CLASSES: dict[str, Any] = {
    "Millard2012EquilibriumMuscle": MillardCurves,
    "Thelen2003Muscle": ThelenCurves,
    "DeGrooteFregly2016Muscle": DeGrooteCurves,
}


class CompositeCurves(MuscleCurves):
    """Curves of muscles of several classes: each class's curve set on its own columns."""

    def __init__(self, params: Sequence[MuscleParameters]) -> None:
        self.n_muscles = len(params)
        self.groups: list[tuple[NDArray[np.intp], MuscleCurves]] = []
        for cls_name, cls in _CLASSES.items():
            idx = np.array(
                [i for i, p in enumerate(params) if p.class_name == cls_name], dtype=np.intp
            )
            if idx.size:
                self.groups.append((idx, cls([params[i] for i in idx])))
        covered = sum(g[0].size for g in self.groups)
        if covered != self.n_muscles:
            unknown = sorted({p.class_name for p in params} - set(_CLASSES))
            raise ValueError(f"no curves for muscle classes {unknown}; supported: {list(_CLASSES)}")
        self._single = self.groups[0][1] if len(self.groups) == 1 else None

    def _apply(self, method: str, x: ArrayLike, *extra: ArrayLike) -> Array:
        if self._single is not None:  # one class, columns in order: no gather/scatter
            return np.asarray(getattr(self._single, method)(x, *extra), dtype=float)
        xa = _as(x)
        if xa.ndim == 0 or xa.shape[-1] != self.n_muscles:
            xa = np.broadcast_to(
                xa, (*xa.shape[:-1], self.n_muscles) if xa.ndim else (self.n_muscles,)
            )
        out = np.empty(xa.shape)
        for idx, curves in self.groups:
            args = [np.broadcast_to(_as(e), xa.shape)[..., idx] for e in extra]
            out[..., idx] = getattr(curves, method)(xa[..., idx], *args)
        return out

    def active_force_length(self, l: ArrayLike) -> Array:
        return self._apply("active_force_length", l)

    def active_force_length_derivative(self, l: ArrayLike) -> Array:
        return self._apply("active_force_length_derivative", l)

    def force_velocity(self, v: ArrayLike, activation: ArrayLike = 1.0) -> Array:
        return self._apply("force_velocity", v, activation)

    def force_velocity_derivative(self, v: ArrayLike, activation: ArrayLike = 1.0) -> Array:
        return self._apply("force_velocity_derivative", v, activation)

    def passive_force_length(self, l: ArrayLike) -> Array:
        return self._apply("passive_force_length", l)

    def passive_force_length_derivative(self, l: ArrayLike) -> Array:
        return self._apply("passive_force_length_derivative", l)

    def tendon_force_length(self, lt: ArrayLike) -> Array:
        return self._apply("tendon_force_length", lt)

    def tendon_force_length_derivative(self, lt: ArrayLike) -> Array:
        return self._apply("tendon_force_length_derivative", lt)


def curves_for(params: Sequence[MuscleParameters]) -> MuscleCurves:
    """The curves of a list of muscles (any mix of the supported classes), column j = muscle j."""
    return CompositeCurves(list(params))
