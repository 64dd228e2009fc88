"""Missing samples (NaN gaps) in marker trajectories: find them, refuse long ones, fill short ones.

Policy (as the GaitAnalysisToolKit reference does): a marker's valid samples are filtered and the
missing frames are filled *after* filtering, by linear interpolation of the filtered signal (and
of its derivatives) at the missing time stamps. Gaps longer than ``max_gap`` frames (default 10)
and gaps at the start or end of a trial (nothing to interpolate from on one side) raise an
:class:`~musclesolve.errors.InputError` naming the marker and the frames.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError
from musclesolve.signal.filters import Smoothed, Smoother

__all__ = [
    "DEFAULT_MAX_GAP",
    "Gap",
    "check_gaps",
    "find_gaps",
    "smooth_markers",
    "smooth_with_gaps",
]

#: Longest gap [frames] filled by default.
DEFAULT_MAX_GAP = 10

FloatArray = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class Gap:
    """A run of missing frames ``start … stop − 1`` (0-based, ``stop`` exclusive)."""

    start: int
    stop: int

    @property
    def length(self) -> int:
        """Number of missing frames."""
        return self.stop - self.start


def find_gaps(missing: npt.ArrayLike) -> tuple[Gap, ...]:
    """The runs of ``True`` in a 1D boolean mask of missing frames."""
    m = np.asarray(missing, dtype=bool)
    if m.ndim != 1:
        raise InputError(f"find_gaps: expected a 1D mask, got shape {m.shape}")
    d = np.diff(np.concatenate(([0], m.astype(np.int8), [0])))
    starts = np.flatnonzero(d == 1)
    stops = np.flatnonzero(d == -1)
    return tuple(Gap(int(a), int(b)) for a, b in zip(starts, stops, strict=True))


def _missing_rows(x: FloatArray, name: str) -> npt.NDArray[np.bool_]:
    bad = ~np.isfinite(x.reshape(x.shape[0], -1))
    rows = bad.any(axis=1)
    partial = rows & ~np.all(bad, axis=1)
    if np.any(partial):
        i = int(np.argmax(partial))
        raise InputError(
            f"marker {name!r}: some but not all coordinates are missing at frame {i}; "
            "expected x and y to be both valid or both NaN"
        )
    return np.asarray(rows, dtype=bool)


def check_gaps(
    x: npt.ArrayLike,
    name: str,
    *,
    max_gap: int = DEFAULT_MAX_GAP,
    time: npt.ArrayLike | None = None,
) -> npt.NDArray[np.bool_]:
    """Validate the gaps of one marker and return its (n_frames,) mask of missing frames.

    Raises
    ------
    InputError
        If a gap is longer than ``max_gap`` frames, touches the first or last frame, or the marker
        has fewer than 2 valid frames; the message names the marker and the frames (and times).
    """
    a = np.asarray(x, dtype=np.float64)
    rows = _missing_rows(a, name)
    t = None if time is None else np.asarray(time, dtype=np.float64)

    def where(g: Gap) -> str:
        s = f"frames {g.start}–{g.stop - 1}"
        if t is not None:
            s += f" (t = {t[g.start]:.6g}–{t[g.stop - 1]:.6g} s)"
        return s

    n = rows.size
    if n - int(rows.sum()) < 2:
        raise InputError(f"marker {name!r}: fewer than 2 valid frames out of {n}")
    for g in find_gaps(rows):
        if g.start == 0 or g.stop == n:
            raise InputError(
                f"marker {name!r}: {g.length} missing frame(s) at the "
                f"{'start' if g.start == 0 else 'end'} of the trial, {where(g)}; a gap at an end "
                "cannot be interpolated: trim the trial"
            )
        if g.length > max_gap:
            raise InputError(
                f"marker {name!r}: gap of {g.length} frames, {where(g)}, is longer than "
                f"max_gap = {max_gap} frames; expected gaps of at most {max_gap} frames "
                "(fill it upstream, trim the trial or raise max_gap)"
            )
    return rows


def _interp_rows(t_all: FloatArray, t_valid: FloatArray, v: FloatArray) -> FloatArray:
    flat = v.reshape(v.shape[0], -1)
    out = np.empty((t_all.size, flat.shape[1]), dtype=np.float64)
    for j in range(flat.shape[1]):  # a handful of columns (x, y), not frames
        out[:, j] = np.interp(t_all, t_valid, flat[:, j])
    return out.reshape((t_all.size, *v.shape[1:]))


def smooth_with_gaps(
    smoother: Smoother,
    time: npt.ArrayLike,
    x: npt.ArrayLike,
    name: str,
    *,
    max_gap: int = DEFAULT_MAX_GAP,
) -> Smoothed:
    """Smooth one marker's trajectory that may contain short NaN gaps, filling them afterwards.

    For a smoother that accepts non-uniform time (``smoother.uniform`` false) only the valid
    frames are passed, with their time stamps, as the reference does. A uniform-sampling filter
    (Butterworth) cannot skip frames: the gaps are bridged by linear interpolation of the raw data
    so that it can run, and then the gap frames are replaced by linear interpolation of the
    filtered valid frames (and of their derivatives). Either way the missing frames are filled
    after filtering.
    """
    t = np.asarray(time, dtype=np.float64)
    a = np.asarray(x, dtype=np.float64)
    missing = check_gaps(a, name, max_gap=max_gap, time=t)
    if not missing.any():
        return smoother(t, a)
    valid = ~missing
    if smoother.uniform:
        bridged = _interp_rows(t, t[valid], a[valid])
        s = smoother(t, bridged)
        parts = [s.value[valid], s.velocity[valid], s.acceleration[valid]]
    else:
        s = smoother(t[valid], a[valid])
        parts = [s.value, s.velocity, s.acceleration]
    filled = [_interp_rows(t, t[valid], p) for p in parts]
    return Smoothed(value=filled[0], velocity=filled[1], acceleration=filled[2])


def smooth_markers(
    smoother: Smoother,
    time: npt.ArrayLike,
    markers: Sequence[npt.ArrayLike],
    names: Sequence[str],
    *,
    max_gap: int = DEFAULT_MAX_GAP,
) -> list[Smoothed]:
    """:func:`smooth_with_gaps` for several markers (each (n_frames, 2))."""
    return [
        smooth_with_gaps(smoother, time, m, n, max_gap=max_gap)
        for m, n in zip(markers, names, strict=True)
    ]
