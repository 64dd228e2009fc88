"""Time derivatives of sampled signals (time on the first axis).

Interior points use the second-order central difference on a possibly non-uniform grid
(``numpy.gradient``), ends the second-order one-sided formula. For uniform sampling the second
derivative's interior is the classic three-point formula ``(x[i+1] − 2x[i] + x[i−1]) / h²``
(Winter 2009, §3.4.2).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError

__all__ = ["check_time", "derivative", "sampling_rate", "second_derivative"]

FloatArray = npt.NDArray[np.float64]


def check_time(time: npt.ArrayLike, what: str = "time") -> FloatArray:
    """Return ``time`` as a float array; an :class:`InputError` unless it strictly increases.

    Names the first offending frame for duplicate or decreasing time stamps, and refuses NaN.
    """
    t = np.asarray(time, dtype=np.float64)
    if t.ndim != 1:
        raise InputError(f"{what}: expected a 1D array of time stamps [s], got shape {t.shape}")
    if t.size < 2:
        raise InputError(f"{what}: expected at least 2 time stamps, got {t.size}")
    if not np.all(np.isfinite(t)):
        i = int(np.argmax(~np.isfinite(t)))
        raise InputError(f"{what}: time stamp at frame {i} is not finite ({t[i]})")
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0))
        kind = "duplicate" if dt[i] == 0 else "decreasing"
        raise InputError(
            f"{what}: {kind} time stamps at frames {i} and {i + 1} ({t[i]!r} s, {t[i + 1]!r} s); "
            "expected strictly increasing time"
        )
    return t


def sampling_rate(time: npt.ArrayLike, *, rtol: float = 1e-3, what: str = "time") -> float:
    """Sampling rate [Hz] of a uniformly sampled time vector.

    Raises :class:`InputError` if the steps differ from their mean by more than ``rtol``
    (relative), since the digital filters assume uniform sampling.
    """
    t = check_time(time, what)
    dt = np.diff(t)
    h = float(np.mean(dt))
    worst = float(np.max(np.abs(dt - h)))
    if worst > rtol * h:
        i = int(np.argmax(np.abs(dt - h)))
        raise InputError(
            f"{what}: non-uniform sampling (step {dt[i]:.6g} s between frames {i} and {i + 1}, "
            f"mean step {h:.6g} s); expected uniform sampling within {rtol:g} relative"
        )
    return 1.0 / h


def _check_accuracy(accuracy: int, t: FloatArray) -> float:
    if accuracy not in (2, 4):
        raise InputError(f"derivative accuracy must be 2 or 4, got {accuracy}")
    if accuracy == 4:
        if t.size < 5:
            raise InputError("fourth-order differences need at least 5 samples")
        return 1.0 / sampling_rate(t)
    return float("nan")


def derivative(x: npt.ArrayLike, time: npt.ArrayLike, *, accuracy: int = 2) -> FloatArray:
    """First time derivative dx/dt along the first axis [units of x per s].

    ``accuracy=2``: second-order central differences inside (non-uniform grids allowed),
    second-order one-sided differences at the ends. ``accuracy=4`` (uniform sampling only):
    the five-point stencil ``(−x₊₂ + 8x₊₁ − 8x₋₁ + x₋₂) / (12h)`` inside, the second-order
    formulas on the two first and last samples.
    """
    t = check_time(time)
    a = np.asarray(x, dtype=np.float64)
    if a.shape[0] != t.size:
        raise InputError(f"derivative: {a.shape[0]} samples but {t.size} time stamps")
    h = _check_accuracy(accuracy, t)
    if t.size < 3:
        return np.asarray(np.gradient(a, t, axis=0), dtype=np.float64)
    out = np.asarray(np.gradient(a, t, axis=0, edge_order=2), dtype=np.float64)
    if accuracy == 4:
        out[2:-2] = (-a[4:] + 8.0 * a[3:-1] - 8.0 * a[1:-3] + a[:-4]) / (12.0 * h)
    return out


def second_derivative(x: npt.ArrayLike, time: npt.ArrayLike, *, accuracy: int = 2) -> FloatArray:
    """Second time derivative d²x/dt² along the first axis.

    For uniform sampling the interior equals ``(x[i+1] − 2x[i] + x[i−1]) / h²`` exactly; in
    general it is the derivative (as :func:`derivative`) applied to a three-point first
    difference at the midpoints, i.e. the non-uniform three-point formula
    ``2·[(x₊ − x)/h₊ − (x − x₋)/h₋] / (h₊ + h₋)``. The ends use the second difference of the
    nearest interior point. ``accuracy=4`` (uniform sampling only): the five-point stencil
    ``(−x₊₂ + 16x₊₁ − 30x + 16x₋₁ − x₋₂) / (12h²)`` inside, the three-point formula on the
    second and second-to-last samples.
    """
    t = check_time(time)
    a = np.asarray(x, dtype=np.float64)
    if a.shape[0] != t.size:
        raise InputError(f"second_derivative: {a.shape[0]} samples but {t.size} time stamps")
    if t.size < 3:
        raise InputError("second_derivative: needs at least 3 samples")
    shape = (-1,) + (1,) * (a.ndim - 1)
    hm = np.diff(t)[:-1].reshape(shape)
    hp = np.diff(t)[1:].reshape(shape)
    inner = 2.0 * ((a[2:] - a[1:-1]) / hp - (a[1:-1] - a[:-2]) / hm) / (hp + hm)
    out = np.empty_like(a)
    out[1:-1] = inner
    out[0] = inner[0]
    out[-1] = inner[-1]
    h = _check_accuracy(accuracy, t)
    if accuracy == 4:
        out[2:-2] = (-a[4:] + 16.0 * a[3:-1] - 30.0 * a[2:-2] + 16.0 * a[1:-3] - a[:-4]) / (
            12.0 * h * h
        )
    return out
