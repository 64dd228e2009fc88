"""C3D files through ezc3d: marker trajectories (in metres) and analog channels.

ezc3d (pyomeco/ezc3d) parses the binary format; this module only turns its dictionaries into
time-first arrays with names: ``points`` (4, n_markers, n_frames) → (n_frames, n_markers, 3) [m]
(scaled from ``POINT:UNITS``), samples with a negative residual (``meta_points.residuals``: the
C3D convention for an invalid point) → NaN; ``analogs`` (1, n_channels, n_samples) →
(n_samples, n_channels) in the file's units (``ANALOG:UNITS``).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError
from musclesolve.io.trc import UNIT_SCALE, MarkerData

__all__ = ["AnalogData", "C3DData", "read_c3d"]

FloatArray = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class AnalogData:
    """Analog channels (force plates, EMG), time first.

    Attributes
    ----------
    time
        (n_samples,) [s] from the first frame.
    labels, units
        Channel names and their units as the file states them.
    values
        (n_samples, n_channels).
    rate
        [Hz].
    """

    time: FloatArray
    labels: tuple[str, ...]
    units: tuple[str, ...]
    values: FloatArray
    rate: float

    def channel(self, label: str) -> FloatArray:
        """(n_samples,) values of ``label``; an InputError listing the channels if absent."""
        try:
            return self.values[:, self.labels.index(label)]
        except ValueError:
            raise InputError(
                f"analog channel {label!r} not found; channels are: {', '.join(self.labels)}"
            ) from None


@dataclasses.dataclass(frozen=True)
class C3DData:
    """What :func:`read_c3d` returns: markers and analogs."""

    markers: MarkerData
    analogs: AnalogData


def _strings(params: dict, group: str, name: str) -> list[str]:
    try:
        return [str(s).strip() for s in params[group][name]["value"]]
    except KeyError:
        return []


def read_c3d(path: str | os.PathLike[str]) -> C3DData:
    """Read a C3D file with ezc3d; marker positions in metres, invalid samples NaN."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"C3D file {p} does not exist")
    try:
        import ezc3d
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise InputError("reading C3D files needs the 'ezc3d' package") from exc
    try:
        c = ezc3d.c3d(str(p), extract_forceplat_data=False)
    except Exception as exc:  # ezc3d raises plain RuntimeError/IOError
        raise InputError(f"{p}: ezc3d could not read the file ({exc})") from exc
    params = c["parameters"]
    units_list = _strings(params, "POINT", "UNITS") or ["mm"]
    units = units_list[0]
    if units not in UNIT_SCALE:
        raise InputError(f"{p}: POINT:UNITS {units!r} not understood; expected {list(UNIT_SCALE)}")
    pts = np.asarray(c["data"]["points"], dtype=np.float64)  # (4, n_markers, n_frames)
    labels = tuple(_strings(params, "POINT", "LABELS"))[: pts.shape[1]]
    if len(labels) < pts.shape[1]:
        labels = labels + tuple(f"marker{j}" for j in range(len(labels), pts.shape[1]))
    pos = np.transpose(pts[:3], (2, 1, 0)) * UNIT_SCALE[units]
    res = c["data"].get("meta_points", {}).get("residuals")
    if res is not None:
        bad = np.asarray(res)[0].T < 0  # (n_frames, n_markers)
        pos[bad] = np.nan
    rate = float(c["header"]["points"]["frame_rate"])
    first = int(c["header"]["points"]["first_frame"])
    time = (first + np.arange(pos.shape[0])) / rate
    markers = MarkerData(time=time, labels=labels, positions=pos, rate=rate, units=units, path=p)

    an = np.asarray(c["data"]["analogs"], dtype=np.float64)
    a_rate = float(c["header"]["analogs"]["frame_rate"])
    a_vals = an[0].T if an.size else np.zeros((0, 0))
    a_labels = tuple(_strings(params, "ANALOG", "LABELS"))[: a_vals.shape[1]]
    a_units = tuple(_strings(params, "ANALOG", "UNITS"))[: a_vals.shape[1]]
    a_time = first / rate + np.arange(a_vals.shape[0]) / a_rate if a_rate > 0 else np.zeros(0)
    analogs = AnalogData(time=a_time, labels=a_labels, units=a_units, values=a_vals, rate=a_rate)
    return C3DData(markers=markers, analogs=analogs)
