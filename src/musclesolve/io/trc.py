"""TRC marker files (the motion-capture text format OpenSim reads): read into SI units.

Layout: line 1 ``PathFileType 4 (X/Y/Z) name``; line 2 the keys ``DataRate CameraRate NumFrames
NumMarkers Units OrigDataRate OrigDataStartFrame OrigNumFrames`` and line 3 their values; line 4
``Frame# Time`` and the marker names (each followed by two empty cells); line 5 the coordinate
names ``X1 Y1 Z1 …``; then (after an optional blank line) one row per frame, tab-separated.
Missing samples are empty cells (or NaN) and become NaN.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError
from musclesolve.signal.derivatives import check_time

__all__ = ["UNIT_SCALE", "MarkerData", "read_trc"]

FloatArray = npt.NDArray[np.float64]

#: Length units understood in marker files, and their factor to metres.
UNIT_SCALE = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}


@dataclasses.dataclass(frozen=True)
class MarkerData:
    """Marker trajectories (time first), in metres.

    Attributes
    ----------
    time
        (n_frames,) [s].
    labels
        Marker names.
    positions
        (n_frames, n_markers, 3) positions [m]; NaN where a marker was not seen.
    rate
        Sampling rate [Hz] stated by the file.
    units
        The length unit of the file (converted to metres here).
    path
        The source file.
    """

    time: FloatArray
    labels: tuple[str, ...]
    positions: FloatArray
    rate: float
    units: str
    path: Path | None = None

    def marker(self, label: str) -> FloatArray:
        """(n_frames, 3) trajectory of ``label`` [m]; an InputError naming the file if absent."""
        try:
            j = self.labels.index(label)
        except ValueError:
            where = f" in {self.path}" if self.path else ""
            raise InputError(
                f"marker {label!r} not found{where}; markers are: {', '.join(self.labels)}"
            ) from None
        return self.positions[:, j, :]

    def to_dataframe(self):  # -> pandas.DataFrame (pandas at the edge)
        """Columns ``time_s`` and ``{marker}_{x,y,z}_m``."""
        import pandas as pd

        cols: dict[str, FloatArray] = {"time_s": self.time}
        for j, lab in enumerate(self.labels):
            for k, ax in enumerate("xyz"):
                cols[f"{lab}_{ax}_m"] = self.positions[:, j, k]
        return pd.DataFrame(cols)


def _num(cell: str) -> float:
    c = cell.strip()
    if not c:
        return math.nan
    return float(c)


def read_trc(path: str | os.PathLike[str]) -> MarkerData:
    """Read a .trc file; positions converted to metres from the file's ``Units``.

    Raises
    ------
    InputError
        For a malformed header, an unknown unit, a row with the wrong number of cells, a
        non-numeric cell, or time stamps that do not strictly increase (all naming file and line).
    """
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise InputError(f"cannot read TRC file {p}: {exc}") from exc
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise InputError(f"{p}: not a TRC file (expected 'PathFileType' on line 1)")
    keys = lines[1].split("\t")
    vals = lines[2].split("\t")
    header = {k.strip(): v.strip() for k, v in zip(keys, vals, strict=False)}
    for req in ("DataRate", "NumMarkers", "Units"):
        if req not in header:
            raise InputError(f"{p}: header key {req!r} missing on line 2; found {list(header)}")
    units = header["Units"]
    if units not in UNIT_SCALE:
        raise InputError(f"{p}: unknown Units {units!r}; expected one of {list(UNIT_SCALE)}")
    names_row = lines[3].split("\t")
    if len(names_row) < 2 or names_row[0].strip() != "Frame#":
        raise InputError(f"{p}: line 4 should start with 'Frame#\\tTime'")
    labels = tuple(c.strip() for c in names_row[2:] if c.strip())
    n_markers = int(float(header["NumMarkers"]))
    if len(labels) != n_markers:
        raise InputError(
            f"{p}: header says NumMarkers={n_markers} but line 4 names {len(labels)} markers"
        )
    ncol = 2 + 3 * n_markers
    rows: list[list[float]] = []
    for lineno, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = line.split("\t")
        if len(cells) < ncol:
            cells = cells + [""] * (ncol - len(cells))
        if len(cells) > ncol and any(c.strip() for c in cells[ncol:]):
            raise InputError(f"{p}, line {lineno}: {len(cells)} cells, expected {ncol}")
        try:
            rows.append([_num(c) for c in cells[:ncol]])
        except ValueError as exc:
            raise InputError(f"{p}, line {lineno}: non-numeric cell ({exc})") from None
    if not rows:
        raise InputError(f"{p}: no data rows")
    data = np.asarray(rows, dtype=np.float64)
    time = check_time(data[:, 1], f"{p} Time column")
    pos = data[:, 2:].reshape(data.shape[0], n_markers, 3) * UNIT_SCALE[units]
    return MarkerData(
        time=time,
        labels=labels,
        positions=pos,
        rate=float(header["DataRate"]),
        units=units,
        path=p,
    )
