"""A small labelled table backed by numpy: what the trial layer builds and the writers write.

Importing pandas costs about 0.3 s on the benchmarks' 2-core machine, more than a whole
static-optimisation trial's solve; the command line never needs it. Inside the library a trial's
tables are :class:`Table` objects (an index, its name, column labels and one numpy array per
column); :meth:`Table.to_pandas` (pandas imported there) gives the
:class:`pandas.DataFrame` the public API hands out, and :mod:`musclesolve.io.table_files`
writes them as CSV and Parquet files equal to pandas' own.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError

__all__ = ["Table", "as_table", "hstack"]


def _column(values: Any, n: int, label: str) -> np.ndarray:
    a = np.asarray(values)
    if a.dtype.kind == "U":  # numpy strings: objects, as pandas stores them
        a = a.astype(object)
    if a.shape != (n,):
        raise InputError(f"column {label!r} has shape {a.shape}, the index has {n} rows")
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class Table:
    """A table: an index (time [s] or labels), its name, column labels and one (n_rows,)
    array per column (float64, int, bool or objects: strings).

    Labels may repeat (OpenSim's force file repeats ``PotentialEnergy``): selection by label
    takes the first. Build it with :meth:`from_matrix` (numbers) or :meth:`from_columns`.
    """

    index: np.ndarray
    index_name: str | None
    columns: tuple[str, ...]
    data: tuple[np.ndarray, ...]

    def __post_init__(self) -> None:
        idx = _column(self.index, np.asarray(self.index).shape[0], "index")
        object.__setattr__(self, "index", idx)
        object.__setattr__(self, "columns", tuple(self.columns))
        cols = tuple(
            _column(v, idx.shape[0], c) for c, v in zip(self.columns, self.data, strict=True)
        )
        object.__setattr__(self, "data", cols)

    # ------------------------------------------------------------------ building
    @classmethod
    def from_matrix(
        cls,
        index: npt.ArrayLike,
        index_name: str | None,
        columns: Sequence[str],
        values: npt.ArrayLike,
    ) -> Table:
        """A table of numbers: ``values`` (n_rows, len(columns)), each column a view of it."""
        v = np.asarray(values, dtype=np.float64)
        idx = np.asarray(index)
        if v.ndim != 2 or v.shape[1] != len(columns):
            raise InputError(f"values of shape {v.shape} for {len(columns)} columns")
        if v.shape[0] != idx.shape[0]:
            raise InputError(f"values have {v.shape[0]} rows, the index {idx.shape[0]}")
        return cls(idx, index_name, tuple(columns), tuple(v[:, j] for j in range(v.shape[1])))

    @classmethod
    def from_columns(
        cls, index: npt.ArrayLike, index_name: str | None, columns: Mapping[str, Any]
    ) -> Table:
        """A table from label → (n_rows,) values (any of the column types)."""
        return cls(np.asarray(index), index_name, tuple(columns), tuple(columns.values()))

    @classmethod
    def from_pandas(cls, df: Any) -> Table:
        """A :class:`pandas.DataFrame` (a flat index and flat column labels) as a Table."""
        cols = tuple(str(c) for c in df.columns)
        data = tuple(df.iloc[:, j].to_numpy() for j in range(df.shape[1]))
        return cls(df.index.to_numpy(), df.index.name, cols, data)

    # ------------------------------------------------------------------ reading
    @property
    def n_rows(self) -> int:
        """Rows."""
        return int(self.index.shape[0])

    def __len__(self) -> int:
        return self.n_rows

    def column(self, label: str) -> np.ndarray:
        """The (first) column labelled ``label``; KeyError naming the labels if none is."""
        try:
            return self.data[self.columns.index(label)]
        except ValueError:
            raise KeyError(f"no column {label!r}; columns: {', '.join(self.columns)}") from None

    def __contains__(self, label: object) -> bool:
        return label in self.columns

    def is_range_index(self) -> bool:
        """Whether the index is a nameless ``0 … n-1`` (pandas' default RangeIndex)."""
        idx = self.index
        return (
            self.index_name is None
            and idx.dtype.kind in "iu"
            and bool(np.array_equal(idx, np.arange(idx.shape[0])))
        )

    def matrix(self) -> npt.NDArray[np.float64]:
        """Every column as an (n_rows, n_columns) float64 array."""
        if not self.data:
            return np.zeros((self.n_rows, 0))
        return np.column_stack([np.asarray(c, dtype=np.float64) for c in self.data])

    # ------------------------------------------------------------------ deriving
    def select(self, labels: Iterable[str]) -> Table:
        """The columns ``labels`` (each the first of that label), in that order."""
        labels = tuple(labels)
        return Table(self.index, self.index_name, labels, tuple(self.column(c) for c in labels))

    def rename(self, label: Callable[[str], str]) -> Table:
        """Every column label mapped by ``label``."""
        return Table(self.index, self.index_name, tuple(map(label, self.columns)), self.data)

    def with_index(self, index: npt.ArrayLike, index_name: str | None) -> Table:
        """The same columns on another index of as many rows."""
        return Table(np.asarray(index), index_name, self.columns, self.data)

    def rows(self, keep: npt.ArrayLike) -> Table:
        """The rows where the boolean ``keep`` is true (or at the integer positions ``keep``)."""
        k = np.asarray(keep)
        return Table(self.index[k], self.index_name, self.columns, tuple(c[k] for c in self.data))

    # ------------------------------------------------------------------ the public edge
    def to_pandas(self) -> Any:  # -> pandas.DataFrame (pandas imported here: the edge)
        """The table as a :class:`pandas.DataFrame` (the index named :attr:`index_name`)."""
        import pandas as pd

        if self.is_range_index():
            index: Any = pd.RangeIndex(self.n_rows)
        else:
            index = pd.Index(self.index, name=self.index_name)
        if len(set(self.columns)) == len(self.columns):
            return pd.DataFrame(dict(zip(self.columns, self.data, strict=True)), index=index)
        df = pd.DataFrame({j: c for j, c in enumerate(self.data)}, index=index)
        df.columns = pd.Index(list(self.columns))
        return df


def as_table(obj: Any) -> Table:
    """``obj`` if it is a :class:`Table`, else a :class:`pandas.DataFrame` converted."""
    return obj if isinstance(obj, Table) else Table.from_pandas(obj)


def hstack(tables: Sequence[Table]) -> Table:
    """The columns of ``tables`` side by side, on the first one's index (all as many rows)."""
    if not tables:
        raise InputError("hstack of no tables")
    first = tables[0]
    for t in tables[1:]:
        if t.n_rows != first.n_rows:
            raise InputError(f"hstack: {t.n_rows} rows beside {first.n_rows}")
    cols = tuple(c for t in tables for c in t.columns)
    data = tuple(d for t in tables for d in t.data)
    return Table(first.index, first.index_name, cols, data)
