"""OpenSim Storage files (.sto, .mot): read and write.

The format (OpenSim's ``Storage``/``TimeSeriesTable``): an optional first line naming the table,
``key=value`` header lines (``version``, ``nRows``, ``nColumns``, ``inDegrees``) and free text,
a line ``endheader``, a line of tab-separated column labels (the first is ``time``), then one row
of numbers a line. Older files omit ``version`` and may separate columns with any white space.

Two rules follow OpenSim 4.6's ``Storage(fileName)`` — what its InverseDynamicsTool and
AnalyzeTool (static optimisation, joint reaction) read coordinates and external-load data with:

- **Degrees.** ``inDegrees=yes`` (or ``y``, any case) means degrees, any other value radians
  (so does a version-0 file's ``Angles are in degrees.`` / ``... radians.`` line, the last of
  them deciding); with neither, radians; and a ``.mot`` file with no ``version`` ≥ 1 (a SIMM
  motion file) is in degrees whatever its header says (``Storage.cpp``: ``parseHeaders``, and the
  constructor's ``if (_fileVersion < 1 && isMotFile) _inDegrees = true;``). Which of these
  decided is logged at INFO when the header has no ``inDegrees`` line.
- **Repeated time stamps.** A row with the same time as the row before it replaces that row
  (``Storage::append``'s duplicate-time check: ``_storage.updLast() = aStateVector``), so the
  last of a run of equal times is kept; a warning says how many rows were dropped. (OpenSim's
  TimeSeriesTable refuses such files; Storage then falls back to the reader above for a .sto,
  and fails for a version-2 .mot.) Time stamps that go back are an error here (OpenSim's
  Storage keeps them, and its splines then fit a function that is not one).
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import os
import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError, MuscleSolveWarning
from musclesolve.io.atomic import atomic_write

__all__ = ["Storage", "read_storage", "write_storage"]

log = logging.getLogger("musclesolve")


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
        Whether OpenSim reads the file's rotations as degrees (the module docstring's rule).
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
        self._say_repeated([label])
        return self.data[:, j]

    def _say_repeated(self, labels: Sequence[str]) -> None:
        """A warning for each of ``labels`` the file has more than once: the first such column
        is the one read, as OpenSim's ``Storage::getStateIndex`` takes the first label that
        matches (``TableUtilities::findStateLabelIndex``) — say, the two ``PotentialEnergy``
        columns of a model with two CoordinateLimitForces."""
        if len(set(self.labels)) == len(self.labels):
            return
        for lab in dict.fromkeys(labels):
            n = self.labels.count(lab)
            if n > 1:
                where = f" of {self.path}" if self.path else ""
                warnings.warn(
                    f"column {lab!r} appears {n} times in the labels{where}: the first is read "
                    "(as OpenSim's Storage reads it)",
                    MuscleSolveWarning,
                    stacklevel=3,
                )

    def columns(self, labels: Sequence[str]) -> npt.NDArray[np.float64]:
        """Several columns as an (n_rows, len(labels)) array, in the order asked for."""
        missing = [lab for lab in labels if lab not in self.labels]
        if missing:
            where = f" in {self.path}" if self.path else ""
            raise InputError(
                f"column(s) {', '.join(map(repr, missing))} not found{where}; "
                f"columns are: {', '.join(self.labels)}"
            )
        self._say_repeated(labels)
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
        values, or time stamps that go back; the message names the file and the line.

    Rows that repeat the previous row's time are dropped but the last, with a
    :class:`~musclesolve.errors.MuscleSolveWarning` (as OpenSim's Storage reads them).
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
    arr, row_lines = _data_rows(p, lines, k + 1, n_cols)
    time = arr[:, 0].copy()
    if np.any(~np.isfinite(time)):
        raise InputError(f"{p}: the time column has non-finite values")
    dt = np.diff(time)
    if np.any(dt < 0):
        bad = int(np.argmax(dt < 0))
        raise InputError(
            f"{p}, line {row_lines[bad + 1]}: time stamps must increase; t = "
            f"{float(time[bad + 1])!r} s follows t = {float(time[bad])!r} s (line {row_lines[bad]})"
        )
    same = np.flatnonzero(dt == 0)
    if same.size:  # Storage::append: a row at the previous row's time replaces it
        keep = np.ones(time.size, dtype=bool)
        keep[same] = False
        warnings.warn(
            f"{p}: {same.size} row(s) have the same time as the next row (first t = "
            f"{float(time[same[0]])!r} s, lines {row_lines[same[0]]} and "
            f"{row_lines[same[0] + 1]}): "
            "of each run of equal times the last row is kept, as OpenSim's Storage reads it",
            MuscleSolveWarning,
            stacklevel=2,
        )
        arr, time = arr[keep], time[keep]
    in_degrees = _opensim_in_degrees(p, lines[:end])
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


def _data_rows(
    p: Path, lines: list[str], start: int, n_cols: int
) -> tuple[npt.NDArray[np.float64], list[int]]:
    """The numbers of the data lines ``lines[start:]`` (blank lines skipped) as an (n, n_cols)
    array, and the file line (1-based) of each row.

    Every value is Python's ``float`` of its token, converted in one pass over all tokens; a
    line with the wrong number of values or a value that is not a number is then looked for
    line by line, so that the error names the first such line.
    """
    rows = [(start + 1 + j, q) for j, line in enumerate(lines[start:]) if (q := line.split())]
    if all(len(q) == n_cols for _, q in rows):
        if not rows:
            raise InputError(f"{p}: no data rows")
        tokens = itertools.chain.from_iterable(q for _, q in rows)
        try:
            values = np.fromiter(map(float, tokens), dtype=np.float64, count=len(rows) * n_cols)
        except ValueError:
            pass
        else:
            return values.reshape(-1, n_cols), [r for r, _ in rows]
    for r, q in rows:  # the first bad line, named as before
        if len(q) != n_cols:
            raise InputError(
                f"{p}, line {r}: {len(q)} values, expected {n_cols} (one per column label)"
            )
        try:
            [float(x) for x in q]
        except ValueError:
            s = lines[r - 1].strip()
            raise InputError(f"{p}, line {r}: a value is not a number: {s[:80]!r}") from None
    raise AssertionError("unreachable: a bad line was found above")  # pragma: no cover


def _leading_int(text: str) -> int:
    """C's ``atoi``: the leading integer of ``text``, 0 if none."""
    m = re.match(r"\s*([+-]?\d+)", text)
    return int(m.group(1)) if m else 0


def _opensim_in_degrees(path: Path, header_lines: Sequence[str]) -> bool:
    """Whether OpenSim 4.6's ``Storage(fileName)`` reads the file as degrees (the module
    docstring; opensim-core ``OpenSim/Common/Storage.cpp``, ``parseHeaders`` — the key is the
    line up to the first space, tab or '=', the header read in order — and the constructor's
    ``if (_fileVersion < 1 && isMotFile) _inDegrees = true;``, ``isMotFile`` meaning that the
    lower-cased file name contains ".mot")."""
    version, degrees, said = 0, False, None
    for raw in header_lines:
        line = raw.strip()
        key = re.split(r"[ \t=]", line, maxsplit=1)[0]
        rest = line[len(key) :].lstrip(" \t=")
        if key == "version":
            version = _leading_int(rest)
        elif key == "inDegrees":
            degrees, said = rest.lower() in ("yes", "y"), f"inDegrees={rest}"
            if rest.lower() not in ("yes", "y", "no", "n"):
                log.warning(
                    "%s: %s is neither yes nor no: read as radians, as OpenSim does", path, said
                )
        elif key == "Angles" and version == 0 and line in _ANGLES:
            degrees, said = _ANGLES[line], repr(line)
    if version < 1 and ".mot" in str(path).lower():
        if said is not None and not degrees:
            log.warning(
                "%s: a .mot file without version ≥ 1 is read as degrees, as OpenSim's Storage "
                "does (a SIMM motion file), although its header says %s",
                path,
                said,
            )
        elif said is None:
            log.info(
                "%s: no inDegrees line; rotations read as degrees, as OpenSim's Storage reads a "
                ".mot file without version ≥ 1 (a SIMM motion file)",
                path,
            )
        return True
    if said is None:
        log.info(
            "%s: no inDegrees line; rotations read as radians, OpenSim Storage's default", path
        )
    return degrees


#: the version-0 header lines that set the angle unit (Storage.cpp, parseHeaders)
_ANGLES = {"Angles are in degrees.": True, "Angles are in radians.": False}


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
        fh.write(_rows_text(np.column_stack([t, d])))
    return p


def _rows_text(block: npt.NDArray[np.float64]) -> str:
    """The rows of ``block`` as tab-separated ``%.15e`` lines (NaN, Inf, -Inf as OpenSim
    writes them): one ``%`` formatting of the whole block when every value is finite (the
    same text as :func:`_fmt` value by value, a third faster)."""
    if block.size and np.isfinite(block).all():
        line = "\t".join(["%.15e"] * block.shape[1]) + "\n"
        return (line * block.shape[0]) % tuple(block.ravel().tolist())
    return "".join("\t".join([_fmt(v) for v in row]) + "\n" for row in block)
