"""Surface EMG → normalised excitation envelopes for EMG-informed static optimisation.

The processing chain, each step a pure function over channels (time first):

1. band-pass 20–450 Hz, zero lag (4th-order Butterworth run forward and backward): removes
   movement artefact below 20 Hz and noise above the EMG band (De Luca CJ, Gilmore LD,
   Kuznetsov M, Roy SH (2010). Filtering the surface EMG signal: movement artifact and baseline
   noise contamination. J Biomech 43(8):1573–1579 — 20 Hz high-pass; SENIAM's 10–500 Hz band
   narrowed to 450 Hz below the Nyquist limit of 1 kHz recordings);
2. full-wave rectification (|x|, after removing the channel's mean);
3. low-pass 6 Hz, zero lag: the linear envelope (Lloyd DG, Besier TF (2003). An EMG-driven
   musculoskeletal model to estimate muscle forces and knee joint moments in vivo. J Biomech
   36(6):765–776, the processing CEINMS inherited; 6 Hz in Pizzolato et al. 2015, CEINMS);
4. normalisation to the peak envelope of the trial, or of an MVC trial's envelope;
5. electromechanical delay τ_d: the excitation at time t is the envelope at t − τ_d (default
   0.05 s: Cavanagh PR, Komi PV (1979). Electromechanical delay in human skeletal muscle under
   concentric and eccentric contractions. Eur J Appl Physiol 42:159–163, ≈ 50 ms; CEINMS
   calibrates it in 10–100 ms);
6. resampling at the analysis frames (linear interpolation), clipped to [0, 1].

A channel may drive several muscles (a "vastus" electrode for the three vasti): the mapping is
channel → muscles.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import scipy.signal as sps

from musclesolve.errors import InputError

if TYPE_CHECKING:
    from musclesolve.table import Table

__all__ = [
    "DEFAULT_BAND_HZ",
    "DEFAULT_DELAY_S",
    "DEFAULT_ENVELOPE_HZ",
    "MuscleExcitations",
    "emg_envelope",
    "muscle_excitations",
]

FloatArray = npt.NDArray[np.float64]

#: [Hz] band-pass of the raw EMG (De Luca et al. 2010; see the module docstring)
DEFAULT_BAND_HZ = (20.0, 450.0)
#: [Hz] low-pass of the rectified EMG: the linear envelope (Lloyd & Besier 2003)
DEFAULT_ENVELOPE_HZ = 6.0
#: [s] electromechanical delay (Cavanagh & Komi 1979)
DEFAULT_DELAY_S = 0.05


def _signal(x: npt.ArrayLike, what: str) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] < 16:
        raise InputError(f"{what}: expected (n_samples ≥ 16, n_channels), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        i, j = np.argwhere(~np.isfinite(a))[0]
        raise InputError(f"{what}: channel {j} is not finite at sample {i}")
    return a


def emg_envelope(
    raw: npt.ArrayLike,
    rate: float,
    *,
    band: tuple[float, float] | None = DEFAULT_BAND_HZ,
    envelope_hz: float = DEFAULT_ENVELOPE_HZ,
    order: int = 4,
) -> FloatArray:
    """The linear envelope of raw EMG: band-pass, full-wave rectification, low-pass.

    Parameters
    ----------
    raw
        (n_samples, n_channels) raw EMG [V or mV], uniformly sampled.
    rate
        Sampling rate [Hz].
    band
        (low, high) band-pass [Hz]; None: no band-pass (already filtered signals).
    envelope_hz
        Low-pass cut-off of the rectified signal [Hz].
    order
        Total order of each zero-lag Butterworth filter (even).

    Returns
    -------
    (n_samples, n_channels) envelope, in the units of ``raw`` (≥ 0 up to filter ripple, which
    is clipped to 0).

    Raises
    ------
    InputError
        Cut-offs outside (0, rate/2), bad shapes, non-finite samples.
    """
    x = _signal(raw, "EMG")
    fs = float(rate)
    if order < 2 or order % 2:
        raise InputError(f"EMG filter order must be even and ≥ 2, got {order}")
    x = x - x.mean(axis=0)
    if band is not None:
        lo, hi = float(band[0]), float(band[1])
        if not (0 < lo < hi < fs / 2):
            raise InputError(
                f"EMG band-pass {lo:g}–{hi:g} Hz must lie inside (0, {fs / 2:g}) Hz "
                f"(the Nyquist range at {fs:g} Hz)"
            )
        sos = sps.butter(order // 2, [lo, hi], btype="bandpass", fs=fs, output="sos")
        x = sps.sosfiltfilt(sos, x, axis=0)
    x = np.abs(x)
    if not (0 < envelope_hz < fs / 2):
        raise InputError(f"EMG envelope cut-off {envelope_hz:g} Hz must lie in (0, {fs / 2:g}) Hz")
    sos = sps.butter(order // 2, envelope_hz, btype="low", fs=fs, output="sos")
    env = sps.sosfiltfilt(sos, x, axis=0)
    return np.asarray(np.maximum(env, 0.0), dtype=np.float64)


@dataclasses.dataclass(frozen=True)
class MuscleExcitations:
    """Normalised EMG excitations of some muscles at the analysis frames.

    Attributes
    ----------
    time
        (n_frames,) [s].
    muscle_names
        The muscles with EMG.
    values
        (n_frames, n_muscles) excitations e_i ∈ [0, 1] [1].
    channels
        The channel of each muscle.
    peak
        Per channel, the normalisation peak [units of the raw EMG].
    delay
        The electromechanical delay used [s].
    """

    time: FloatArray
    muscle_names: tuple[str, ...]
    values: FloatArray
    channels: tuple[str, ...]
    peak: Mapping[str, float]
    delay: float

    def to_table(self) -> Table:
        """Columns ``<muscle>_excitation``, index ``time_s``, as a
        :class:`~musclesolve.table.Table`."""
        from musclesolve.table import Table

        return Table.from_matrix(
            self.time, "time_s", [f"{m}_excitation" for m in self.muscle_names], self.values
        )

    def to_dataframe(self) -> object:  # pandas at the edge
        """Columns ``<muscle>_excitation``, index ``time_s``."""
        return self.to_table().to_pandas()


def muscle_excitations(
    time: npt.ArrayLike,
    raw: npt.ArrayLike,
    labels: Sequence[str],
    mapping: Mapping[str, str | Sequence[str]],
    frames: npt.ArrayLike,
    *,
    rate: float | None = None,
    mvc_peak: Mapping[str, float] | None = None,
    delay: float = DEFAULT_DELAY_S,
    band: tuple[float, float] | None = DEFAULT_BAND_HZ,
    envelope_hz: float = DEFAULT_ENVELOPE_HZ,
    processed: bool = False,
) -> MuscleExcitations:
    """Excitations of the mapped muscles at ``frames`` from raw EMG channels.

    Parameters
    ----------
    time
        (n_samples,) sample times [s], uniform.
    raw
        (n_samples, n_channels) the channels ``labels`` (raw EMG; with ``processed`` already
        envelopes).
    mapping
        channel → muscle name or list of muscle names.
    frames
        (n_frames,) analysis times [s].
    rate
        [Hz]; default from ``time``.
    mvc_peak
        Per channel, the peak envelope of an MVC trial (same units; :func:`emg_envelope` of
        that trial, max over time); default: this trial's peak.
    delay
        Electromechanical delay [s] ≥ 0.
    band, envelope_hz
        As :func:`emg_envelope`.
    processed
        The channels are envelopes already (skip filtering and rectification).

    Raises
    ------
    InputError
        Unknown channels, a muscle mapped twice, frames outside the EMG after the delay, a
        zero peak, non-uniform sampling.
    """
    t = np.asarray(time, dtype=np.float64).reshape(-1)
    x = _signal(raw, "EMG")
    lab = tuple(str(s) for s in labels)
    if x.shape != (t.size, len(lab)):
        raise InputError(
            f"EMG has shape {x.shape}; expected ({t.size}, {len(lab)}) for its times and labels"
        )
    dt = np.diff(t)
    if np.any(dt <= 0) or np.ptp(dt) > 1e-6 * float(np.mean(dt)) + 1e-12:
        raise InputError("EMG samples must be uniformly spaced in time")
    fs = float(rate) if rate is not None else 1.0 / float(np.mean(dt))
    if not (np.isfinite(delay) and delay >= 0):
        raise InputError(f"electromechanical delay must be ≥ 0 [s], got {delay!r}")
    unknown = [c for c in mapping if c not in lab]
    if unknown:
        raise InputError(
            f"EMG channel(s) {', '.join(map(repr, unknown))} not found; channels are "
            + ", ".join(lab)
        )
    chans = list(mapping)
    cols = [lab.index(c) for c in chans]
    env = (
        x[:, cols]
        if processed
        else emg_envelope(x[:, cols], fs, band=band, envelope_hz=envelope_hz)
    )
    peaks: dict[str, float] = {}
    for j, c in enumerate(chans):
        p = float(mvc_peak[c]) if mvc_peak is not None and c in mvc_peak else float(env[:, j].max())
        if not (np.isfinite(p) and p > 0):
            raise InputError(f"EMG channel {c!r}: normalisation peak is {p!r} (expected > 0)")
        peaks[c] = p
    fr = np.asarray(frames, dtype=np.float64).reshape(-1)
    ts = fr - delay
    tol = 0.5 / fs
    if ts.size and (ts.min() < t[0] - tol or ts.max() > t[-1] + tol):
        raise InputError(
            f"frames {fr.min():g}–{fr.max():g} s minus the {delay:g} s delay fall outside the "
            f"EMG's {t[0]:g}–{t[-1]:g} s"
        )
    muscles: list[str] = []
    owner: list[str] = []
    vals: list[FloatArray] = []
    for j, c in enumerate(chans):
        targets = mapping[c]
        names = [targets] if isinstance(targets, str) else list(targets)
        e = np.clip(np.interp(ts, t, env[:, j] / peaks[c]), 0.0, 1.0)
        for m in names:
            if m in muscles:
                raise InputError(f"muscle {m!r} is mapped to two EMG channels")
            muscles.append(m)
            owner.append(c)
            vals.append(e)
    return MuscleExcitations(
        time=fr,
        muscle_names=tuple(muscles),
        values=np.stack(vals, axis=1) if vals else np.zeros((fr.size, 0)),
        channels=tuple(owner),
        peak=peaks,
        delay=float(delay),
    )
