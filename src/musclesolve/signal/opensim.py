"""OpenSim-compatible processing of coordinate trajectories (q, u, udot for inverse dynamics).

What OpenSim 4.6's InverseDynamicsTool does to its coordinates file (``InverseDynamicsTool::run``,
``Storage::pad``, ``Storage::lowpassIIR``, ``Storage::resample``, ``Signal::LowpassIIR``,
``GCVSplineSet``), reproduced step by step:

1. if a cut-off ≥ 0 is given: ``pad(n/2)`` — each end extended by n//2 samples point-reflected
   about the end sample (2·x_0 − x_k), the time column included;
2. ``lowpassIIR(fc)``: if the time steps are not uniform (mean step − smallest step > machine
   epsilon, which 8-decimal IK time stamps always trigger) the padded data are re-sampled at the
   smallest step with a quintic GCV spline (:func:`resample`), time stamps accumulated as
   t ← t + dt from the first one; then a 3rd-order Butterworth low-pass (bilinear transform with
   pre-warping) run forward, the result reversed, run again and reversed back, the first three
   samples of each pass copied from its input (:func:`lowpass_iir`);
3. degrees → radians for the Rotational coordinates (when the file says ``inDegrees=yes``);
4. ``GCVSplineSet(5, ·)``: a quintic GCVSPL spline per column, mode 3 with error variance 0
   (:mod:`musclesolve.signal.gcvspline`); q, u, udot = the spline and its 1st and 2nd derivatives
   at the rows of the processed table inside the time range (``findIndex``: the last row at or
   before the start time through the last row at or before the end time).

:func:`butterworth_coordinates` is the library's own alternative: the standard 4th-order zero-lag
Butterworth (:class:`musclesolve.signal.filters.ButterworthSmoother`, Winter's double-pass cut-off
correction) and finite-difference derivatives on the original time stamps. It differs from
OpenSim's processing in the filter (4th- vs 6th-order total, with vs without the cut-off
correction: OpenSim's forward–backward 3rd-order filter is −6 dB at fc), in the end handling
(scipy's odd extension vs OpenSim's n/2 point reflection) and in the derivatives (finite
differences vs an interpolating quintic spline), so its moments differ from OpenSim's by a few
per cent of their peak.

:func:`process_coordinates` is the one entry point the tasks use (tool, method, cut-off or
none).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Collection, Sequence

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError, MuscleSolveWarning
from musclesolve.signal.gcvspline import gcvspl

__all__ = [
    "METHODS",
    "TOOLS",
    "ProcessedCoordinates",
    "analysis_rows",
    "analyze_tool_coordinates",
    "butterworth_coordinates",
    "lowpass_iir",
    "opensim_coordinates",
    "pad",
    "process_coordinates",
    "resample",
    "time_window",
]

FloatArray = npt.NDArray[np.float64]

_DBL_EPS = float(np.finfo(np.float64).eps)  # SimTK::Eps
_DEG = math.pi / 180.0


@dataclasses.dataclass(frozen=True)
class ProcessedCoordinates:
    """Coordinate trajectories with their first two time derivatives.

    Attributes
    ----------
    time
        (n_frames,) time stamps [s] (OpenSim's: the processed table's rows).
    labels
        Column names (coordinate names), in the order of the input columns.
    q, u, udot
        (n_frames, n_columns) values [rad or m], speeds [/s] and accelerations [/s²].
    first_row
        The row of the first frame in the processed table (OpenSim's states storage: the
        file's rows, padded by half their number before and after and re-sampled when
        low-pass filtered), which OpenSim's analyses count for their ``step_interval``
        (:func:`analysis_rows`).
    """

    time: FloatArray
    labels: tuple[str, ...]
    q: FloatArray
    u: FloatArray
    udot: FloatArray
    first_row: int = 0


def analysis_rows(n_rows: int, first_row: int, step_interval: int) -> npt.NDArray[np.intp]:
    """The rows (0 … n_rows − 1) of a tool's run over the states-storage rows
    ``first_row`` … ``first_row + n_rows − 1`` at which an OpenSim analysis records: the
    first (``Analysis::begin``), those between whose storage row is a multiple of
    ``step_interval`` (``AnalysisSet::step(s, i)`` with the row ``i``;
    ``Analysis::proceed``: ``i % step_interval == 0``) and the last (``Analysis::end``) —
    AnalyzeTool::run, OpenSim/Tools/AnalyzeTool.cpp:666-706 (opensim-core 0435b08). So the
    frames are not every ``step_interval``-th one from the first unless the first row is a
    multiple of it (opensim-core's testStaticOptimization "testModelWithPassiveForces":
    its standard's rows 507, 510, 520, …, 1320, 1326)."""
    if step_interval < 1:
        raise InputError(f"step_interval must be a whole number ≥ 1, got {step_interval}")
    rows = np.arange(n_rows, dtype=np.intp)
    if step_interval == 1 or n_rows <= 2:
        return rows
    keep = (rows == 0) | (rows == n_rows - 1) | ((first_row + rows) % step_interval == 0)
    return rows[keep]


def pad(time: npt.ArrayLike, data: npt.ArrayLike, n_pad: int) -> tuple[FloatArray, FloatArray]:
    """OpenSim's ``Storage::pad`` / ``Signal::Pad``: point reflection about both end samples.

    s[i] = 2·x_0 − x_(n_pad − i) before, s[n_pad + n + i] = 2·x_(n−1) − x_(n−2−i) after; the time
    column gets the same treatment, so the padded times are mirrored about the end times.

    Parameters
    ----------
    time
        (n,) time stamps [s].
    data
        (n, k) samples.
    n_pad
        Points to add at each end (OpenSim's tools use n // 2); 0 ≤ n_pad ≤ n − 1.
    """
    t = np.asarray(time, dtype=np.float64).reshape(-1)
    x = np.asarray(data, dtype=np.float64)
    if x.ndim == 1:
        x = x.reshape(-1, 1)
    n = t.size
    if x.shape[0] != n:
        raise InputError(f"pad: data has {x.shape[0]} rows, time has {n}")
    if n_pad == 0:
        return t.copy(), x.copy()
    if n_pad < 0 or n_pad > n - 1:
        raise InputError(f"pad: pad size {n_pad} must be in [0, {n - 1}] for {n} samples")

    def one(a: FloatArray) -> FloatArray:
        head = 2.0 * a[0] - a[n_pad:0:-1]
        tail = 2.0 * a[n - 1] - a[n - 2 : n - 2 - n_pad : -1] if n - 2 - n_pad >= 0 else None
        if tail is None:  # n_pad == n − 1: the slice must run to index 0 inclusive
            tail = 2.0 * a[n - 1] - a[n - 2 :: -1]
        return np.concatenate([head, a, tail])

    tp = one(t)
    xp = np.stack([one(x[:, j]) for j in range(x.shape[1])], axis=1) if x.shape[1] else x
    return tp, xp


def resample(
    time: npt.ArrayLike, data: npt.ArrayLike, dt: float, *, degree: int = 5
) -> tuple[FloatArray, FloatArray]:
    """OpenSim's ``Storage::resample(dt, degree)``: GCV splines evaluated on a uniform grid.

    A GCVSPL spline of ``degree`` (error variance 0) is fitted to each column and evaluated at
    t_0, t_0 + dt, … while t ≤ t_last, the grid accumulated by repeated addition as
    ``GCVSplineSet::constructStorage`` does (so it drifts from t_0 + k·dt by round-off, and the
    last grid point is generally before t_last).
    """
    t = np.asarray(time, dtype=np.float64).reshape(-1)
    x = np.asarray(data, dtype=np.float64)
    if x.ndim == 1:
        x = x.reshape(-1, 1)
    if not dt > 0:
        raise InputError(f"resample: time step must be positive, got {dt}")
    spline = gcvspl(t, x, half_order=(degree + 1) // 2)
    n_max = int((t[-1] - t[0]) / dt) + 3
    steps = np.full(n_max, dt)
    steps[0] = t[0]
    grid = np.cumsum(steps)  # sequential additions: x ← x + dt, as the C++ loop
    grid = grid[grid <= t[-1]]
    return grid, spline(grid, 0)


def lowpass_iir(data: npt.ArrayLike, dt: float, cutoff: float) -> FloatArray:
    """OpenSim's ``Signal::LowpassIIR``: 3rd-order Butterworth low-pass, forward and backward.

    Coefficients from the bilinear transform with pre-warping, w_a = tan(π·fc·T):
    a = w_a³·(1, 3, 3, 1)/d, b = (1, (3w_a³ + 2w_a² − 2w_a − 3)/d, (3w_a³ − 2w_a² − 2w_a + 3)/d,
    (w_a − 1)(w_a² − w_a + 1)/d), d = (w_a + 1)(w_a² + w_a + 1);
    y_i = Σ_k a_k x_(i−k) − Σ_k b_k y_(i−k) for i ≥ 3, y_0..2 = x_0..2; the output is reversed,
    filtered again the same way and reversed back. A cut-off at or above half the sampling rate
    is replaced by 0.49·fs with a warning, as OpenSim.

    Parameters
    ----------
    data
        (n, k) uniformly sampled signal, n ≥ 4.
    dt
        Sampling interval T [s].
    cutoff
        Cut-off frequency fc [Hz].
    """
    x = np.asarray(data, dtype=np.float64)
    squeeze = x.ndim == 1
    if squeeze:
        x = x.reshape(-1, 1)
    n = x.shape[0]
    if n < 4:
        raise InputError(f"lowpass_iir: needs at least 4 samples, got {n}")
    if not dt > 0:
        raise InputError(f"lowpass_iir: sampling interval must be positive, got {dt}")
    fs = 1.0 / dt
    fc = float(cutoff)
    if fc >= 0.5 * fs:
        fc = 0.49 * fs
        warnings.warn(
            f"lowpass_iir: cut-off {cutoff} Hz ≥ half the sampling rate {fs:g} Hz; using "
            f"0.49·fs = {fc:g} Hz as OpenSim does",
            MuscleSolveWarning,
            stacklevel=2,
        )
    wc = 2.0 * math.pi * fc
    wa = math.tan(wc * dt / 2.0)
    wa2 = wa * wa
    wa3 = wa * wa * wa
    denom = (wa + 1) * (wa * wa + wa + 1.0)
    a0 = wa3 / denom
    a1 = 3 * wa3 / denom
    a2 = 3 * wa3 / denom
    a3 = wa3 / denom
    b1 = (3 * wa3 + 2 * wa2 - 2 * wa - 3) / denom
    b2 = (3 * wa3 - 2 * wa2 - 2 * wa + 3) / denom
    b3 = (wa - 1) * (wa2 - wa + 1) / denom

    b_rev = np.array([[b3], [b2], [b1]])

    def one_pass(s: FloatArray) -> FloatArray:
        # Signal.cpp's sum, left to right: ((((a0·s_i + a1·s_(i−1)) + a2·s_(i−2)) + a3·s_(i−3))
        # − b1·f_(i−1)) − b2·f_(i−2)) − b3·f_(i−3). Its first four terms (the inputs) for all i
        # at once; then per row i the three products in one call and the three subtractions,
        # in that order, as one subtract.reduce over [g_i, b1·f_(i−1), b2·f_(i−2), b3·f_(i−3)]
        # (a reduction other than addition folds left to right): bitwise Signal.cpp's.
        f = np.empty_like(s)
        f[:3] = s[:3]
        terms = np.empty((n, 4, *s.shape[1:]))  # row i: g_i, then the products, b1 first
        terms[3:, 0] = a0 * s[3:] + a1 * s[2:-1] + a2 * s[1:-2] + a3 * s[:-3]
        for i in range(3, n):
            t = terms[i]
            np.multiply(f[i - 3 : i], b_rev, out=t[3:0:-1])  # b3·f_(i−3), b2·f_(i−2), b1·f_(i−1)
            np.subtract.reduce(t, axis=0, out=f[i])
        return f

    y = one_pass(x)[::-1].copy()
    y = one_pass(y)[::-1].copy()
    return y[:, 0] if squeeze else y


def time_window(
    time: FloatArray, time_range: Sequence[float] | None, *, what: str = "coordinates"
) -> tuple[int, int]:
    """Rows [i0, i1] (inclusive) OpenSim's tools use for ``time_range``.

    start = max(first time, t0), end = min(last time, t1); each is mapped to the last row at or
    before it (``Storage::findIndex``).

    Raises
    ------
    InputError
        The range is reversed or does not overlap the data.
    """
    if time_range is None:
        return 0, time.size - 1
    t0, t1 = float(time_range[0]), float(time_range[1])
    if t1 < t0:
        raise InputError(f"time range [{t0}, {t1}] s is reversed")
    if t0 > time[-1] or t1 < time[0]:
        raise InputError(
            f"time range [{t0}, {t1}] s lies outside the {what} data ({time[0]}–{time[-1]} s)"
        )
    start = max(time[0], t0)
    end = min(time[-1], t1)
    i0 = max(int(np.searchsorted(time, start, side="right")) - 1, 0)
    i1 = max(int(np.searchsorted(time, end, side="right")) - 1, 0)
    return i0, i1


def _whole_file(time: npt.ArrayLike, time_range: Sequence[float] | None) -> Sequence[float]:
    """``time_range``, or the file's own first and last time when None: the whole file, not the
    padded rows OpenSim's padding adds before and after it."""
    if time_range is not None:
        return time_range
    t = np.asarray(time, dtype=np.float64).reshape(-1)
    if t.size == 0:
        raise InputError("coordinates: no rows")
    return (float(t[0]), float(t[-1]))


def _to_radians(
    x: FloatArray, labels: Sequence[str], rotational: Collection[str] | None
) -> FloatArray:
    y = x.copy()
    for j, lab in enumerate(labels):
        if rotational is None or lab in rotational:
            y[:, j] *= _DEG
    return y


def opensim_coordinates(
    time: npt.ArrayLike,
    data: npt.ArrayLike,
    labels: Sequence[str],
    *,
    lowpass_cutoff: float = -1.0,
    in_degrees: bool = False,
    rotational: Collection[str] | None = None,
    time_range: Sequence[float] | None = None,
) -> ProcessedCoordinates:
    """q, u, udot exactly as OpenSim 4.6's InverseDynamicsTool derives them from a coordinates file.

    Parameters
    ----------
    time
        (n,) time stamps of the file [s], increasing.
    data
        (n, k) coordinate columns as in the file (degrees for rotations when ``in_degrees``).
    labels
        k column names.
    lowpass_cutoff
        ``lowpass_cutoff_frequency_for_coordinates`` [Hz]; negative = no padding and no filter.
    in_degrees
        The file's ``inDegrees`` flag.
    rotational
        Names of the columns to convert from degrees (OpenSim converts the model's Rotational
        coordinates only; Coupled and translational ones stay as they are). None = all columns.
    time_range
        (t0, t1) [s]; None = the whole file (its rows only, not the padding).

    Returns
    -------
    ProcessedCoordinates
        At the processed table's time stamps inside the range (padding and re-sampling shift
        them from the file's by up to ~1e-6 s, exactly as OpenSim's).
    """
    time_range = _whole_file(time, time_range)
    t, x = _filtered_table(time, data, labels, lowpass_cutoff, in_degrees, rotational, time_range)
    spline = gcvspl(t, x, half_order=3)
    i0, i1 = time_window(t, time_range)
    tw = t[i0 : i1 + 1].copy()
    return ProcessedCoordinates(
        time=tw,
        labels=tuple(labels),
        q=spline(tw, 0),
        u=spline(tw, 1),
        udot=spline(tw, 2),
        first_row=i0,
    )


def _filtered_table(
    time: npt.ArrayLike,
    data: npt.ArrayLike,
    labels: Sequence[str],
    lowpass_cutoff: float,
    in_degrees: bool,
    rotational: Collection[str] | None,
    time_range: Sequence[float] | None,
) -> tuple[FloatArray, FloatArray]:
    """The padded, re-sampled, low-pass filtered table in radians (OpenSim's tools' first step)."""
    t = np.asarray(time, dtype=np.float64).reshape(-1)
    x = np.asarray(data, dtype=np.float64)
    if x.ndim == 1:
        x = x.reshape(-1, 1)
    labels = tuple(labels)
    if x.shape != (t.size, len(labels)):
        raise InputError(
            f"opensim_coordinates: data shape {x.shape} does not match {t.size} times and "
            f"{len(labels)} labels"
        )
    if not np.all(np.isfinite(x)):
        i, j = np.argwhere(~np.isfinite(x))[0]
        raise InputError(f"coordinates: non-finite value in column {labels[j]!r} at row {i}")
    if np.any(np.diff(t) <= 0):
        raise InputError("coordinates: time stamps must increase strictly")
    time_window(t, time_range)  # validates the range against the file's own times
    if lowpass_cutoff >= 0:
        t, x = pad(t, x, t.size // 2)
        dtmin = float(np.min(np.diff(t)))
        if dtmin < _DBL_EPS:
            raise InputError("coordinates: time step too small to resample")
        avg = (t[-1] - t[0]) / (t.size - 1)
        if avg - dtmin > _DBL_EPS:
            t, x = resample(t, x, dtmin, degree=5)
        x = lowpass_iir(x, dtmin, lowpass_cutoff)
    if in_degrees:
        x = _to_radians(x, labels, rotational)
    return t, x


def analyze_tool_coordinates(
    time: npt.ArrayLike,
    data: npt.ArrayLike,
    labels: Sequence[str],
    *,
    lowpass_cutoff: float = -1.0,
    in_degrees: bool = False,
    rotational: Collection[str] | None = None,
    time_range: Sequence[float] | None = None,
) -> ProcessedCoordinates:
    """q, u, udot as OpenSim 4.6's AnalyzeTool hands them to StaticOptimization.

    The same padding and low-pass filter as :func:`opensim_coordinates`, then: q = the filtered
    samples themselves; u = the first derivative of a quintic GCV spline through them; udot =
    the first derivative of a second quintic GCV spline through u (sampled at every row of the
    processed table) — not the second derivative of the first spline, which is what the
    InverseDynamicsTool uses. Parameters as :func:`opensim_coordinates`.
    """
    time_range = _whole_file(time, time_range)
    t, x = _filtered_table(time, data, labels, lowpass_cutoff, in_degrees, rotational, time_range)
    spline = gcvspl(t, x, half_order=3)
    u_all = spline(t, 1)
    spline_u = gcvspl(t, u_all, half_order=3)
    i0, i1 = time_window(t, time_range)
    tw = t[i0 : i1 + 1].copy()
    return ProcessedCoordinates(
        time=tw,
        labels=tuple(labels),
        q=x[i0 : i1 + 1].copy(),
        u=u_all[i0 : i1 + 1].copy(),
        udot=spline_u(tw, 1),
        first_row=i0,
    )


def butterworth_coordinates(
    time: npt.ArrayLike,
    data: npt.ArrayLike,
    labels: Sequence[str],
    *,
    cutoff: float,
    in_degrees: bool = False,
    rotational: Collection[str] | None = None,
    time_range: Sequence[float] | None = None,
    order: int = 4,
) -> ProcessedCoordinates:
    """The library's own processing: zero-lag Butterworth, finite-difference derivatives.

    :class:`musclesolve.signal.filters.ButterworthSmoother` (``order``-th order zero-lag,
    Winter's double-pass cut-off correction) on the original time stamps, then the rows inside
    ``time_range``. See the module docstring for how it differs from OpenSim's processing.
    """
    from musclesolve.signal.filters import ButterworthSmoother

    t = np.asarray(time, dtype=np.float64).reshape(-1)
    x = np.asarray(data, dtype=np.float64)
    if x.ndim == 1:
        x = x.reshape(-1, 1)
    labels = tuple(labels)
    if in_degrees:
        x = _to_radians(x, labels, rotational)
    sm = ButterworthSmoother(cutoff=cutoff, order=order)(t, x)
    i0, i1 = time_window(t, time_range)
    sl = slice(i0, i1 + 1)
    return ProcessedCoordinates(
        time=t[sl].copy(),
        labels=labels,
        q=np.asarray(sm.value[sl]),
        u=np.asarray(sm.velocity[sl]),
        udot=np.asarray(sm.acceleration[sl]),
        first_row=i0,
    )


#: the tools whose coordinate processing :func:`process_coordinates` reproduces
TOOLS = ("analyze", "inverse_dynamics")
METHODS = ("opensim", "butterworth")


def process_coordinates(
    time: npt.ArrayLike,
    data: npt.ArrayLike,
    labels: Sequence[str],
    *,
    tool: str = "analyze",
    method: str = "opensim",
    lowpass_hz: float | None = None,
    in_degrees: bool = False,
    rotational: Collection[str] | None = None,
    time_range: Sequence[float] | None = None,
) -> ProcessedCoordinates:
    """Coordinates → q, u, u̇: the one entry point every task uses.

    Parameters
    ----------
    time, data, labels
        As :func:`opensim_coordinates`.
    tool
        ``"analyze"`` (OpenSim's AnalyzeTool, for static optimisation and joint reactions:
        :func:`analyze_tool_coordinates`) or ``"inverse_dynamics"`` (the InverseDynamicsTool:
        :func:`opensim_coordinates`); only with ``method="opensim"``.
    method
        ``"opensim"`` (the tool's own processing) or ``"butterworth"`` (the library's zero-lag
        Butterworth and finite differences: :func:`butterworth_coordinates`).
    lowpass_hz
        Low-pass cut-off [Hz]; None: no filter (and, as OpenSim, no padding). OpenSim's setups
        say "none" with a negative ``lowpass_cutoff_frequency_for_coordinates``: pass None.
        ``method="butterworth"`` needs one.
    in_degrees, rotational, time_range
        As :func:`opensim_coordinates` (``time_range`` None: the whole file).

    Raises
    ------
    InputError
        An unknown tool or method, a negative or non-finite cut-off, Butterworth without one,
        and what the processing itself raises.
    """
    if tool not in TOOLS:
        raise InputError(f"unknown tool {tool!r}; known: {', '.join(TOOLS)}")
    if method not in METHODS:
        raise InputError(f"unknown processing method {method!r}; known: {', '.join(METHODS)}")
    if lowpass_hz is not None and not (math.isfinite(lowpass_hz) and lowpass_hz >= 0):
        raise InputError(f"low-pass cut-off must be a number ≥ 0 [Hz] or none, got {lowpass_hz}")
    if method == "butterworth":
        if lowpass_hz is None or lowpass_hz <= 0:
            raise InputError("processing method 'butterworth' needs a positive lowpass_hz [Hz]")
        return butterworth_coordinates(
            time,
            data,
            labels,
            cutoff=float(lowpass_hz),
            in_degrees=in_degrees,
            rotational=rotational,
            time_range=time_range,
        )
    fn = analyze_tool_coordinates if tool == "analyze" else opensim_coordinates
    return fn(
        time,
        data,
        labels,
        lowpass_cutoff=-1.0 if lowpass_hz is None else float(lowpass_hz),
        in_degrees=in_degrees,
        rotational=rotational,
        time_range=time_range,
    )
