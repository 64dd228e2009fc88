"""musclesolve.table and musclesolve.io.table_files: the numpy tables of a trial, written as
the CSV and Parquet files pandas writes, and a command-line run that never imports pandas.

The reference for every file is pandas itself: ``DataFrame.to_csv`` / ``to_parquet`` of the
same table (its ``to_pandas()``), written in the test. CSV must be byte-identical; Parquet must
read back (``pandas.read_parquet``) equal to the frame (``assert_frame_equal``: index and its
name, dtypes, columns, values exactly) and carry the same pandas schema metadata.
"""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from musclesolve.errors import InputError
from musclesolve.io.table_files import csv_text, write_csv, write_parquet
from musclesolve.table import Table, as_table, hstack
from tests.conftest import shared_path

pq = pytest.importorskip("pyarrow.parquet")


def _g10_so() -> Path:
    return shared_path("reference", "opensim-4.6", "g10", "setup_so_physiology_true.xml")


def _odd_table() -> Table:
    """Every kind of cell the writers meet: NaN, ±inf, −0, tiny and huge floats, empty strings,
    None, strings with commas, quotes and line breaks, bools, ints; labels with commas."""
    n = 6
    return Table.from_columns(
        np.array([-5.000000125043869e-07, 0.0, 0.1, 1e-5, 1e16, 2.5]),
        "time_s",
        {
            "x": np.array([np.nan, np.inf, -np.inf, -0.0, 1e-300, 123456789.123456789]),
            "y, with comma": np.array([1 / 3, 2.0, 1e15, 1e17, 5e-324, -1.5]),
            "s": np.array(["", "a,b", 'say "hi"', "two\nlines", None, "N·m"], dtype=object),
            "ok": np.array([True, False, True, True, False, False]),
            "k": np.arange(n, dtype=np.int64) - 2,
        },
    )


def _string_index_table() -> Table:
    return Table.from_columns(
        np.array(["pelvis_tilt", "hip_flexion_r", "knee,odd"], dtype=object),
        "dof",
        {"kind": np.array(["residual", "joint", "joint"], dtype=object), "v": np.ones(3)},
    )


def _range_index_table() -> Table:
    return Table.from_columns(
        np.arange(3),
        None,
        {"side": np.array(["right", "left", "right"], dtype=object), "t": np.arange(3.0)},
    )


TABLES = {
    "odd": _odd_table,
    "string_index": _string_index_table,
    "range_index": _range_index_table,
    "empty": lambda: Table.from_matrix(np.zeros(0), "time_s", ["a", "b"], np.zeros((0, 2))),
    "nameless_float_index": lambda: Table.from_matrix([0.5, 1.0], None, ["a"], [[1.0], [2.0]]),
}


def _assert_files_are_pandas(table: Table, tmp_path: Path, name: str) -> None:
    df = table.to_pandas()
    ours_csv, theirs_csv = tmp_path / f"{name}_ours.csv", tmp_path / f"{name}_pandas.csv"
    write_csv(table, ours_csv)
    df.to_csv(theirs_csv)
    assert ours_csv.read_bytes() == theirs_csv.read_bytes(), name
    ours_pq, theirs_pq = tmp_path / f"{name}_ours.parquet", tmp_path / f"{name}_pandas.parquet"
    write_parquet(table, ours_pq)
    df.to_parquet(theirs_pq)
    back = pd.read_parquet(ours_pq)
    pd.testing.assert_frame_equal(back, df, check_exact=True)
    pd.testing.assert_frame_equal(back, pd.read_parquet(theirs_pq), check_exact=True)
    meta = [json.loads(pq.read_schema(p).metadata[b"pandas"]) for p in (ours_pq, theirs_pq)]
    assert meta[0] == meta[1], name


@pytest.mark.parametrize("name", list(TABLES))
def test_csv_and_parquet_are_the_files_pandas_writes(name, tmp_path):
    _assert_files_are_pandas(TABLES[name](), tmp_path, name)


def test_to_pandas_and_back_keeps_everything():
    t = _odd_table()
    df = t.to_pandas()
    assert df.index.name == "time_s" and list(df.columns) == list(t.columns)
    back = as_table(df)
    assert back.columns == t.columns and back.index_name == "time_s"
    np.testing.assert_array_equal(back.index, t.index)
    for a, b in zip(back.data, t.data, strict=True):
        if b.dtype == object:  # a missing string comes back from pandas as NaN
            assert [None if x != x else x for x in a] == list(b)
        else:
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)  # NaN equal to NaN
    assert isinstance(_range_index_table().to_pandas().index, pd.RangeIndex)


def test_repeated_labels_select_rename_stack_rows():
    a = Table.from_matrix([0.0, 1.0], "time_s", ["p", "q"], [[1.0, 2.0], [3.0, 4.0]])
    b = Table.from_matrix([9.0, 9.0], "other", ["p"], [[5.0], [6.0]])
    s = hstack([a, b])  # OpenSim's force file repeats labels (PotentialEnergy): kept
    assert s.columns == ("p", "q", "p") and s.index_name == "time_s"
    np.testing.assert_array_equal(s.matrix(), [[1, 2, 5], [3, 4, 6]])
    np.testing.assert_array_equal(s.column("p"), [1.0, 3.0])  # the first of the label
    df = s.to_pandas()
    assert list(df.columns) == ["p", "q", "p"]
    np.testing.assert_array_equal(df.to_numpy(), s.matrix())
    assert s.select(["q"]).rename(str.upper).columns == ("Q",)
    np.testing.assert_array_equal(s.rows(s.column("q") > 3).index, [1.0])
    with pytest.raises(KeyError, match="no column 'z'; columns: p, q, p"):
        s.column("z")
    with pytest.raises(InputError, match="3 rows beside 2"):
        hstack([a, Table.from_matrix([0, 1, 2], None, ["z"], np.zeros((3, 1)))])
    with pytest.raises(InputError, match="column 'p' has shape"):
        Table(np.zeros(2), None, ("p",), (np.zeros(3),))
    with pytest.raises(InputError, match="distinct column labels"):
        write_parquet(s, io.BytesIO())


def test_parquet_without_pyarrow_is_an_input_error(monkeypatch, tmp_path):
    from musclesolve.errors import InputError
    from musclesolve.io import table_files
    from musclesolve.io.results import staged_output, write_tables

    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow raises ImportError
    with pytest.raises(InputError, match=r"pip install 'musclesolve\[parquet\]'"):
        table_files.write_parquet(_odd_table(), io.BytesIO())
    out = tmp_path / "out"  # a trial's writer: the error before any file, nothing left behind
    with pytest.raises(InputError, match=r"^Parquet output needs pyarrow"):
        with staged_output(out) as stage:
            write_tables(stage, "t", {"a": _odd_table()}, {"csv", "parquet"})
            stage.commit()
    assert list(out.iterdir()) == []


@pytest.fixture(scope="module")
def g10_results():
    from musclesolve.trial.run import run

    return run(_g10_so(), write=False)


def test_every_table_of_a_trial_is_written_as_pandas_writes_it(g10_results, tmp_path):
    tables = g10_results.labelled.tables()
    assert {"forces", "status", "dof_summary", "residual_summary", "events"} <= set(tables)
    frames = g10_results.tables()  # the public API: DataFrames, the same tables
    assert list(frames) == list(tables)
    for name, t in tables.items():
        assert csv_text(t) == frames[name].to_csv(), name
        _assert_files_are_pandas(t, tmp_path, name)


def test_the_public_frames_are_pandas_frames_of_the_same_tables(g10_results):
    """The DataFrame API is kept: each property is its Table's to_pandas(), string columns
    pandas strings; frames_not_optimal of an all-optimal trial keeps the status table's dtypes
    (regression: an empty selection of object arrays came back as object columns)."""
    import dataclasses

    r = g10_results
    st = r.status
    assert pd.api.types.is_string_dtype(st["status"]) and st.index.name == "time_s"
    none_bad = r.frames_not_optimal
    assert len(none_bad) == 0 and none_bad.dtypes.equals(st.dtypes)
    pd.testing.assert_frame_equal(r.dof_summary, r.labelled.dof_summary.to_pandas())
    assert r.dof_summary.index.name == "dof"
    # a DataFrame given for a table field is held as a Table
    again = dataclasses.replace(r, inverse_dynamics=r.inverse_dynamics.to_pandas())
    assert isinstance(again.inverse_dynamics, Table)
    np.testing.assert_array_equal(again.inverse_dynamics.matrix(), r.inverse_dynamics.matrix())


def _cli_in_a_fresh_process(setup: Path, out: Path) -> str:
    """Run ``musclesolve run setup -o out`` in a new interpreter; its last line says the exit
    code and whether pandas and pyarrow were imported. The figures are drawn in the process
    (child_can_help patched to False): the path that reads the most tables."""
    code = (
        "import sys\n"
        "import musclesolve.report.figure_process as fp\n"
        "fp.child_can_help = lambda: False\n"
        "from musclesolve.cli import main\n"
        f"rc = main(['run', {str(setup)!r}, '-o', {str(out)!r}])\n"
        "print('RC', rc, 'PANDAS', 'pandas' in sys.modules, 'PYARROW', 'pyarrow' in sys.modules)\n"
    )
    p = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=600, check=False
    )
    assert p.returncode == 0, p.stderr[-3000:]
    return p.stdout.strip().splitlines()[-1]


def test_a_command_line_so_run_imports_no_pandas(tmp_path):
    """g10's static optimisation from the command line: every output written (tables as CSV
    and Parquet, figures, report) and pandas never imported (~0.3 s of a ~1 s run)."""
    out = tmp_path / "out"
    last = _cli_in_a_fresh_process(_g10_so(), out)
    assert last == "RC 0 PANDAS False PYARROW True", last  # pyarrow: the Parquet files
    stem = "so_physiology_true"
    for suffix in ("_StaticOptimization_force.sto", "_forces.csv", "_forces.parquet",
                   "_summary.md", "_report.html", "_checks.png"):  # fmt: skip
        assert (out / f"{stem}{suffix}").stat().st_size > 0, suffix
    df = pd.read_parquet(out / f"{stem}_dof_summary.parquet")
    assert df.index.name == "dof" and "reserve_share_pct" in df.columns


@pytest.mark.parametrize(("setup", "sto"), [("setup_id.xml", "inverse_dynamics.sto"),
                                             ("setup_jr.xml", "_ReactionLoads")])  # fmt: skip
def test_a_command_line_id_or_jr_run_imports_no_pandas(setup, sto, tmp_path):
    """g10's inverse dynamics and joint reactions (OpenSim setups: the .sto files) too."""
    path = shared_path("reference", "opensim-4.6", "g10", setup)
    out = tmp_path / "out"
    last = _cli_in_a_fresh_process(path, out)
    assert last.startswith("RC 0 PANDAS False"), last
    written = [p.name for p in out.iterdir()]
    assert any(sto in n and n.endswith(".sto") for n in written), written


def test_distribution_version_is_importlib_metadata_s():
    """The version strings written into the Parquet metadata (pandas') and the report
    (musclesolve's), read without importing importlib.metadata, are
    importlib.metadata.version's; None when it finds none."""
    import importlib.metadata

    from musclesolve.io._metadata import distribution_version

    for name in ("pandas", "numpy", "musclesolve", "pyarrow", "pandas-stubs", "Pandas", "no-x"):
        try:
            want: str | None = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            want = None
        assert distribution_version(name) == want, name
    assert distribution_version("no-such-distribution-x") is None
