"""Constant-thickness (parallelogram) pennation model, vectorised over frames and muscles.

The fibre and the tendon direction form a parallelogram of constant height
h = l_opt · sin α_opt (OpenSim's ``MuscleFixedWidthPennationModel``):

    sin α = h / l,      l_MT = l · cos α + l_T,

so with a rigid tendon (l_T = l_ts) the fibre length is l = sqrt(h² + (l_MT − l_ts)²), and the
fibre velocity follows from differentiating both relations: v = (v_MT − v_T) · cos α, with
pennation angular velocity α̇ = −(v / l) · tan α. The angle is clamped at α_max (OpenSim default
acos(0.1) ≈ 84.26°), which defines the minimum fibre length l_min = h / sin α_max (1 % of l_opt
for α_max = 0) and its projection l_min · cos α_max on the tendon; a rigid-tendon fibre shorter
than that is set to l_min, as OpenSim's ``calcFiberLength`` does.

Arrays are (n_frames, n_muscles); parameters (n_muscles,) broadcast along the frames.
Source: OpenSim 4.x ``MuscleFixedWidthPennationModel.cpp``; Zajac (1989), Crit Rev Biomed Eng 17.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "fiber_length_rigid_tendon",
    "fiber_velocity",
    "minimum_fiber_length",
    "pennation_angle",
    "pennation_angular_velocity",
]

Array = NDArray[np.float64]
_EPS = float(np.finfo(float).eps)
_SIGNIFICANT_REAL = float(_EPS ** (7.0 / 8.0))


def minimum_fiber_length(
    optimal_fiber_length: ArrayLike,
    pennation_angle_at_optimal: ArrayLike,
    maximum_pennation: ArrayLike,
) -> Array:
    """Minimum fibre length of the pennation model [m]: h / sin α_max, or 0.01·l_opt."""
    lopt = np.asarray(optimal_fiber_length, dtype=float)
    h = lopt * np.sin(np.asarray(pennation_angle_at_optimal, dtype=float))
    amax = np.asarray(maximum_pennation, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(amax > _SIGNIFICANT_REAL, h / np.sin(amax), 0.01 * lopt)


def fiber_length_rigid_tendon(
    mtu_length: ArrayLike,
    tendon_slack_length: ArrayLike,
    optimal_fiber_length: ArrayLike,
    pennation_angle_at_optimal: ArrayLike,
    maximum_pennation: ArrayLike,
) -> Array:
    """Fibre length with the tendon at its slack length [m].

    l = sqrt(h² + (l_MT − l_ts)²) if l_MT − l_ts ≥ l_min·cos α_max, else l_min (OpenSim's
    ``MuscleFixedWidthPennationModel::calcFiberLength``).

    Parameters
    ----------
    mtu_length
        Musculotendon length l_MT [m], (n_frames, n_muscles).
    tendon_slack_length, optimal_fiber_length, pennation_angle_at_optimal, maximum_pennation
        Per-muscle parameters [m, m, rad, rad], (n_muscles,).
    """
    L = np.asarray(mtu_length, dtype=float)
    lts = np.asarray(tendon_slack_length, dtype=float)
    lopt = np.asarray(optimal_fiber_length, dtype=float)
    h = lopt * np.sin(np.asarray(pennation_angle_at_optimal, dtype=float))
    amax = np.asarray(maximum_pennation, dtype=float)
    lmin = minimum_fiber_length(lopt, pennation_angle_at_optimal, amax)
    l_at = L - lts
    return np.where(l_at >= lmin * np.cos(amax), np.sqrt(h * h + l_at * l_at), lmin + 0.0 * L)


def pennation_angle(
    fiber_length: ArrayLike,
    optimal_fiber_length: ArrayLike,
    pennation_angle_at_optimal: ArrayLike,
    maximum_pennation: ArrayLike,
) -> Array:
    """Pennation angle α [rad] at a fibre length (OpenSim's ``calcPennationAngle``).

    α = asin(h / l), clamped at α_max (also for l ≤ l_min); exactly 0 for α_opt ≤ eps.
    """
    l = np.asarray(fiber_length, dtype=float)
    lopt = np.asarray(optimal_fiber_length, dtype=float)
    aopt = np.asarray(pennation_angle_at_optimal, dtype=float)
    amax = np.asarray(maximum_pennation, dtype=float)
    h = lopt * np.sin(aopt)
    lmin = minimum_fiber_length(lopt, aopt, amax)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = h / l
        phi = np.where((l > lmin) & (s < np.sin(amax)), np.arcsin(np.clip(s, -1.0, 1.0)), amax)
    return np.where(aopt > _EPS, phi, 0.0)


def fiber_velocity(
    cos_pennation: ArrayLike, mtu_velocity: ArrayLike, tendon_velocity: ArrayLike = 0.0
) -> Array:
    """Fibre lengthening velocity v = (v_MT − v_T)·cos α [m/s] (OpenSim's ``calcFiberVelocity``)."""
    return (np.asarray(mtu_velocity, dtype=float) - np.asarray(tendon_velocity, dtype=float)) * (
        np.asarray(cos_pennation, dtype=float)
    )


def pennation_angular_velocity(
    fiber_length: ArrayLike, fiber_velocity: ArrayLike, pennation: ArrayLike
) -> Array:
    """α̇ = −(v / l)·tan α [rad/s]."""
    return -(np.asarray(fiber_velocity, dtype=float) / np.asarray(fiber_length, dtype=float)) * (
        np.tan(np.asarray(pennation, dtype=float))
    )
