"""A :class:`~musclesolve.table.Table` as a CSV or Parquet file, without pandas.

The files are those pandas writes for the table's :meth:`~musclesolve.table.Table.to_pandas`
(``DataFrame.to_csv(path)``, ``DataFrame.to_parquet(path)``), so that files written before and
after this module existed compare equal, and readers of them see no difference:

- **CSV**: byte-identical to ``to_csv``: the same :mod:`csv` writer settings (``,``, ``"``,
  minimal quoting, ``\\n`` line ends), a header of the index name (empty when it has none) and
  the column labels, floats as numpy's shortest repr (``values.astype(str)``, as pandas'
  ``get_values_for_csv``), NaN and None as empty fields, bools ``True``/``False``.
- **Parquet**: written with pyarrow directly, with the ``pandas`` schema metadata that
  ``pyarrow.Table.from_pandas`` writes (index columns, column types, versions), so that
  ``pandas.read_parquet`` gives back a frame equal to the table's (index and its name, dtypes,
  columns); a nameless ``0 … n-1`` index is stored as pandas stores a RangeIndex: in the
  metadata only. Compression snappy, as pandas' default.
"""

from __future__ import annotations

import csv
import functools
import io
import json
from typing import IO, Any

import numpy as np

from musclesolve.errors import InputError
from musclesolve.table import Table

__all__ = ["csv_text", "require_pyarrow", "write_csv", "write_parquet"]


def _cells(values: np.ndarray) -> list[Any]:
    """One column's cells as pandas' CSV writer renders them."""
    if values.dtype.kind == "f":
        out = values.astype(str).astype(object)
        out[np.isnan(values)] = ""
        return out.tolist()
    if values.dtype.kind in "biu":
        return values.tolist()
    return ["" if v is None or (isinstance(v, float) and v != v) else v for v in values.tolist()]


def csv_text(table: Table) -> str:
    """The CSV text of ``table``, as ``table.to_pandas().to_csv()`` writes it."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n", delimiter=",", quotechar='"')
    w.writerow(["" if table.index_name is None else table.index_name, *table.columns])
    w.writerows(zip(_cells(table.index), *(_cells(c) for c in table.data), strict=True))
    return buf.getvalue()


def write_csv(table: Table, target: str | Any | IO[str]) -> None:
    """Write ``table`` as CSV to a path or an open text file."""
    text = csv_text(table)
    if hasattr(target, "write"):
        target.write(text)
        return
    with open(target, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)


def require_pyarrow(what: str = "Parquet output") -> Any:
    """The ``pyarrow`` module; an :class:`InputError` saying how to install it if it is
    missing."""
    try:
        import pyarrow
    except ImportError as exc:
        raise InputError(
            f"{what} needs pyarrow: pip install 'musclesolve[parquet]' "
            "(or drop 'parquet' from the output formats)"
        ) from exc
    return pyarrow


@functools.lru_cache(maxsize=1)
def _pandas_major_version() -> tuple[str, int]:
    """The installed pandas' version (read from its metadata: pandas is not imported)."""
    from musclesolve.io._metadata import distribution_version

    v = distribution_version("pandas")
    if v is None:  # pragma: no cover - pandas is a dependency
        return "3.0.0", 3
    return v, int(v.split(".")[0])


def _kind(values: np.ndarray) -> str:
    k = values.dtype.kind
    if k == "f":
        return "float64"
    if k == "b":
        return "bool"
    if k in "iu":
        return "int64"
    return "str"


def _validity(pa: Any, missing: np.ndarray) -> Any:
    """An Arrow validity bitmap (LSB first) of the cells not ``missing``, or None."""
    if not missing.any():
        return None
    return pa.py_buffer(np.packbits(~missing, bitorder="little"))


def _arrow_array(pa: Any, values: np.ndarray, kind: str, large_string: bool) -> Any:
    """One column as an Arrow array, built from its buffers: ``pyarrow.array`` imports pandas
    (to recognise pandas objects), this does not. NaN and None are nulls, as in
    ``Table.from_pandas``."""
    n = values.shape[0]
    if kind == "float64":
        v = np.ascontiguousarray(values, dtype=np.float64)
        missing = np.isnan(v)
        return pa.Array.from_buffers(
            pa.float64(), n, [_validity(pa, missing), pa.py_buffer(v)], int(missing.sum())
        )
    if kind == "int64":
        v = np.ascontiguousarray(values, dtype=np.int64)
        return pa.Array.from_buffers(pa.int64(), n, [None, pa.py_buffer(v)])
    if kind == "bool":
        bits = np.packbits(np.asarray(values, dtype=bool), bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), n, [None, pa.py_buffer(bits)])
    cells = values.tolist()
    missing = np.array(
        [v is None or (isinstance(v, float) and v != v) for v in cells], dtype=bool
    ).reshape(n)
    data = [b"" if m else str(v).encode("utf-8") for v, m in zip(cells, missing, strict=True)]
    offsets = np.zeros(n + 1, dtype=np.int64 if large_string else np.int32)
    np.cumsum([len(b) for b in data], out=offsets[1:])
    return pa.Array.from_buffers(
        pa.large_string() if large_string else pa.string(),
        n,
        [_validity(pa, missing), pa.py_buffer(offsets), pa.py_buffer(b"".join(data))],
        int(missing.sum()),
    )


def _arrow_and_meta(pa: Any, values: np.ndarray, name: str | None, field: str) -> tuple[Any, dict]:
    kind = _kind(values)
    _, major = _pandas_major_version()
    arr = _arrow_array(pa, values, kind, large_string=major >= 3)
    if kind == "str":
        ptype, ntype = ("object", "str") if major >= 3 else ("unicode", "object")
    else:
        ptype = ntype = kind
    meta = {
        "name": name,
        "field_name": field,
        "pandas_type": ptype,
        "numpy_type": ntype,
        "metadata": None,
    }
    return arr, meta


def arrow_table(table: Table) -> Any:
    """``table`` as a :class:`pyarrow.Table` with pandas' schema metadata (what
    ``pyarrow.Table.from_pandas(table.to_pandas())`` gives)."""
    pa = require_pyarrow()
    if len(set(table.columns)) != len(table.columns):
        raise InputError(f"Parquet needs distinct column labels: {table.columns}")
    arrays, fields, metas = [], [], []
    for label, values in zip(table.columns, table.data, strict=True):
        arr, meta = _arrow_and_meta(pa, values, label, label)
        arrays.append(arr)
        fields.append(label)
        metas.append(meta)
    if table.is_range_index():
        index_columns: list[Any] = [
            {"kind": "range", "name": None, "start": 0, "stop": table.n_rows, "step": 1}
        ]
    else:
        field = "__index_level_0__" if table.index_name is None else table.index_name
        arr, meta = _arrow_and_meta(pa, table.index, table.index_name, field)
        arrays.append(arr)
        fields.append(field)
        metas.append(meta)
        index_columns = [field]
    version, major = _pandas_major_version()
    pandas_meta = {
        "index_columns": index_columns,
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "str" if major >= 3 else "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": metas,
        "attributes": {},
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": version,
    }
    schema = pa.schema(
        [pa.field(f, a.type) for f, a in zip(fields, arrays, strict=True)],
        metadata={b"pandas": json.dumps(pandas_meta).encode("utf-8")},
    )
    return pa.Table.from_arrays(arrays, schema=schema)


def write_parquet(table: Table, target: str | Any) -> None:
    """Write ``table`` as a Parquet file (a path or an open binary file), as pandas'
    ``to_parquet`` does (pyarrow, snappy); an :class:`InputError` if pyarrow is missing."""
    require_pyarrow()
    import pyarrow.parquet as pq

    pq.write_table(arrow_table(table), target, compression="snappy")
