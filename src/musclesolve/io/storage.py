"""OpenSim Storage files (.sto, .mot): read and write.

The format (OpenSim's ``Storage``/``TimeSeriesTable``): an optional first line naming the table,
``key=value`` header lines (``version``, ``nRows``, ``nColumns``, ``inDegrees``) and free text,
a line ``endheader``, a line of tab-separated column labels (the first is ``time``), then one row
of numbers a line. Older files omit ``version`` and may separate columns with any white space.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError
from musclesolve.io.atomic import atomic_write

__all__ = ["Storage", "read_storage", "write_storage"]


@dataclasses.dataclass(frozen=True)
class Storage:
    """A table read from a .sto/.mot file.

    Attributes
    ----------
    name
        The table's name (the first header line), may be empty.
    time
        (n_rows,) time stamps [s].
    labels
        Column labels, without ``time``.
    data
        (n_rows, n_columns) values, in the units of the file (see ``in_degrees``).
    in_degrees
        Whether the file's header says ``inDegrees=yes``.
    header
        Every ``key=value`` pair of the header, as strings.
    path
        The file it came from (None when built in memory).
    """

    name: str
    time: npt.NDArray[np.float64]
    labels: tuple[str, ...]
    data: npt.NDArray[np.float64]
    in_degrees: bool = False
    header: Mapping[str, str] = dataclasses.field(default_factory=dict)
    path: Path | None = None

    def column(self, label: str) -> npt.NDArray[np.float64]:
        """The column named ``label``; an :class:`InputError` naming the file if it is absent."""
        try:
            j = self.labels.index(label)
        except ValueError:
            where = f" in {self.path}" if self.path else ""
            raise InputError(
                f"column {label!r} not found{where}; columns are: {', '.join(self.labels)}"
            ) from None
        return self.data[:, j]

    def columns(self, labels: Sequence[str]) -> npt.NDArray[np.float64]:
        """Several columns as an (n_rows, len(labels)) array, in the order asked for."""
        missing = [lab for lab in labels if lab not in self.labels]
        if missing:
            where = f" in {self.path}" if self.path else ""
            raise InputError(
                f"column(s) {', '.join(map(repr, missing))} not found{where}; "
                f"columns are: {', '.join(self.labels)}"
            )
        idx = [self.labels.index(lab) for lab in labels]
        return self.data[:, idx]

    def to_dataframe(self):  # -> pandas.DataFrame (pandas imported lazily: an edge type)
        """The table as a :class:`pandas.DataFrame` indexed by ``time``."""
        import pandas as pd

        return pd.DataFrame(
            self.data, columns=list(self.labels), index=pd.Index(self.time, name="time")
        )


def read_storage(path: str | os.PathLike[str]) -> Storage:
    """Read an OpenSim .sto or .mot file.

    Raises
    ------
    InputError
        The file is missing, has no ``endheader``, no ``time`` column, ragged rows, non-numeric
        values, or time stamps that are not increasing; the message names the file and the line.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"cannot read storage file {p}: {exc.strerror or exc}") from exc
    lines = text.splitlines()
    header: dict[str, str] = {}
    name = ""
    end = None
    for i, line in enumerate(lines):
        s = line.strip()
        if s.lower() == "endheader":
            end = i
            break
        if "=" in s:
            key, _, value = s.partition("=")
            header[key.strip()] = value.strip()
        elif i == 0:
            name = s
    if end is None:
        raise InputError(f"{p}: no 'endheader' line; not an OpenSim storage file")
    # Column labels: the first non-blank line after endheader.
    k = end + 1
    while k < len(lines) and not lines[k].strip():
        k += 1
    if k >= len(lines):
        raise InputError(f"{p}: no column labels after 'endheader'")
    label_line = lines[k]
    labels = label_line.split("\t") if "\t" in label_line else label_line.split()
    labels = [lab.strip() for lab in labels]
    while labels and labels[-1] == "":
        labels.pop()
    if not labels or labels[0].lower() != "time":
        raise InputError(f"{p}, line {k + 1}: the first column must be 'time', found {labels[:1]}")
    n_cols = len(labels)
    rows: list[list[float]] = []
    for j in range(k + 1, len(lines)):
        s = lines[j].strip()
        if not s:
            continue
        parts = s.split()
        if len(parts) != n_cols:
            raise InputError(
                f"{p}, line {j + 1}: {len(parts)} values, expected {n_cols} (one per column label)"
            )
        try:
            rows.append([float(x) for x in parts])
        except ValueError:
            raise InputError(f"{p}, line {j + 1}: a value is not a number: {s[:80]!r}") from None
    if not rows:
        raise InputError(f"{p}: no data rows")
    arr = np.asarray(rows, dtype=np.float64)
    time = arr[:, 0].copy()
    if np.any(~np.isfinite(time)):
        raise InputError(f"{p}: the time column has non-finite values")
    dt = np.diff(time)
    if np.any(dt <= 0):
        bad = int(np.argmax(dt <= 0))
        raise InputError(
            f"{p}: time stamps must increase; row {bad + 2} (t = {time[bad + 1]!r} s) "
            f"does not follow row {bad + 1} (t = {time[bad]!r} s)"
        )
    in_degrees = header.get("inDegrees", "no").strip().lower() in ("yes", "true", "1")
    data = arr[:, 1:].copy()
    time.flags.writeable = False
    data.flags.writeable = False
    return Storage(
        name=name,
        time=time,
        labels=tuple(labels[1:]),
        data=data,
        in_degrees=in_degrees,
        header=header,
        path=p,
    )


def _fmt(x: float) -> str:
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "Inf" if x > 0 else "-Inf"
    return f"{x:.15e}"


def write_storage(
    path: str | os.PathLike[str],
    time: npt.ArrayLike,
    labels: Sequence[str],
    data: npt.ArrayLike,
    *,
    name: str = "",
    in_degrees: bool = False,
    comments: Sequence[str] = (),
) -> Path:
    """Write an OpenSim storage file (version 1 header, tab separated, ``%.15e``), atomically.

    Parameters
    ----------
    time
        (n_rows,) time stamps [s].
    labels
        Column labels, without ``time``.
    data
        (n_rows, len(labels)) values.
    name
        First header line (OpenSim writes e.g. ``Inverse Dynamics Generalized Forces``).
    in_degrees
        Written as ``inDegrees=yes``/``no``.
    comments
        Free-text header lines (no ``=``).
    """
    t = np.asarray(time, dtype=np.float64).reshape(-1)
    d = np.asarray(data, dtype=np.float64)
    if d.ndim == 1:
        d = d.reshape(-1, 1)
    if d.shape != (t.size, len(labels)):
        raise InputError(
            f"write_storage: data has shape {d.shape}, expected ({t.size}, {len(labels)}) "
            "for the time stamps and labels given"
        )
    for c in comments:
        if "=" in c or c.strip().lower() == "endheader":
            raise InputError(
                f"write_storage: a comment may not contain '=' or be 'endheader': {c!r}"
            )
    p = Path(path)
    with atomic_write(p) as fh:
        fh.write(f"{name or p.stem}\n")
        fh.write("version=1\n")
        fh.write(f"nRows={t.size}\n")
        fh.write(f"nColumns={len(labels) + 1}\n")
        fh.write(f"inDegrees={'yes' if in_degrees else 'no'}\n")
        for c in comments:
            fh.write(f"{c}\n")
        fh.write("endheader\n")
        fh.write("\t".join(["time", *labels]) + "\n")
        for i in range(t.size):
            fh.write("\t".join([_fmt(t[i]), *(_fmt(v) for v in d[i])]) + "\n")
    return p
