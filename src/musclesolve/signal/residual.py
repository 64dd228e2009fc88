"""Winter's residual analysis: choosing a low-pass cutoff frequency from the data.

For each trial cutoff f_c the residual between the raw and filtered signal is

    R(f_c) = sqrt( (1/N) Σ_i (x_i − x̂_i(f_c))² )

(Winter 2009, §3.4.4.3). At high cutoffs the residual is dominated by white noise and falls on a
straight line in f_c; the line's intercept at f_c = 0, ``a``, estimates the RMS of the noise. The
chosen cutoff is where the residual curve comes down to ``a``: below it, more signal than noise
would be removed.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError
from musclesolve.signal.filters import butterworth_lowpass

__all__ = ["ResidualAnalysis", "residual_analysis"]

FloatArray = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class ResidualAnalysis:
    """Result of :func:`residual_analysis`.

    Attributes
    ----------
    cutoffs
        (n_cutoffs,) trial cutoff frequencies [Hz].
    residuals
        (n_cutoffs, n_channels) RMS residual at each trial cutoff [units of x].
    noise_band
        (low, high) cutoffs [Hz] over which the noise line was fitted.
    intercept
        (n_channels,) intercept ``a`` of the noise line at 0 Hz: the noise RMS estimate.
    slope
        (n_channels,) slope of the noise line [units of x per Hz].
    cutoff
        (n_channels,) chosen cutoff per channel [Hz].
    """

    cutoffs: FloatArray
    residuals: FloatArray
    noise_band: tuple[float, float]
    intercept: FloatArray
    slope: FloatArray
    cutoff: FloatArray


def residual_analysis(
    x: npt.ArrayLike,
    fs: float,
    *,
    cutoffs: npt.ArrayLike | None = None,
    noise_band: tuple[float, float] | None = None,
    order: int = 4,
) -> ResidualAnalysis:
    """Winter's residual analysis of each column of ``x`` with the zero-lag Butterworth filter.

    Parameters
    ----------
    x
        (n_frames,) or (n_frames, n_channels) raw signal, finite, uniformly sampled.
    fs
        Sampling rate [Hz].
    cutoffs
        Trial cutoffs [Hz]; default 0.5 Hz steps of 0.1 Hz up to 0.4·fs (the highest a 4th-order
        corrected double pass allows below Nyquist).
    noise_band
        Range of trial cutoffs [Hz] where the residual is taken to be noise and a straight line is
        fitted; default (0.2·fs, 0.4·fs), the upper half of the usable range.
    order
        Total order of the zero-lag Butterworth filter (see
        :func:`~musclesolve.signal.filters.butterworth_lowpass`).

    Returns
    -------
    ResidualAnalysis
        The residual curves, the noise lines and the chosen cutoff of each channel: the lowest
        trial cutoff at which the residual has fallen to the intercept (linear interpolation
        between trial cutoffs).
    """
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise InputError(f"residual_analysis: expected (n_frames, n_channels), got {a.shape}")
    fmax = 0.4 * fs
    fc = np.arange(0.5, fmax + 1e-9, 0.1) if cutoffs is None else np.asarray(cutoffs, float)
    if fc.ndim != 1 or fc.size < 4 or np.any(np.diff(fc) <= 0):
        raise InputError("residual_analysis: cutoffs must be ≥ 4 increasing frequencies [Hz]")
    lo, hi = (0.2 * fs, 0.4 * fs) if noise_band is None else noise_band
    band = (fc >= lo - 1e-9) & (fc <= hi + 1e-9)
    if band.sum() < 2:
        raise InputError(
            f"residual_analysis: noise band ({lo:g}, {hi:g}) Hz holds fewer than 2 trial cutoffs"
        )
    res = np.empty((fc.size, a.shape[1]), dtype=np.float64)
    for k, f in enumerate(fc):  # one filter call per trial cutoff, vectorized over channels
        y = butterworth_lowpass(a, fs, float(f), order=order)
        res[k] = np.sqrt(np.mean((a - y) ** 2, axis=0))
    # Least-squares line residual ≈ intercept + slope·f over the noise band, per channel.
    G = np.stack([np.ones(band.sum()), fc[band]], axis=1)
    coef, *_ = np.linalg.lstsq(G, res[band], rcond=None)
    intercept, slope = coef[0], coef[1]
    chosen = np.empty(a.shape[1], dtype=np.float64)
    for j in range(a.shape[1]):
        below = np.flatnonzero(res[:, j] <= intercept[j])
        if below.size == 0:
            chosen[j] = fc[-1]
            continue
        k = int(below[0])
        if k == 0:
            chosen[j] = fc[0]
            continue
        r0, r1 = res[k - 1, j], res[k, j]
        w = (r0 - intercept[j]) / (r0 - r1) if r0 != r1 else 0.0
        chosen[j] = fc[k - 1] + w * (fc[k] - fc[k - 1])
    return ResidualAnalysis(
        cutoffs=fc,
        residuals=res,
        noise_band=(float(lo), float(hi)),
        intercept=np.asarray(intercept),
        slope=np.asarray(slope),
        cutoff=chosen,
    )
