"""OpenSim storage files: reading the shared references, writing and reading back."""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np
import pytest

from musclesolve.errors import InputError, MuscleSolveWarning
from musclesolve.io import read_storage, write_storage
from tests.conftest import shared_path


def test_reads_opensim_inverse_dynamics_output():
    s = read_storage(shared_path("reference", "opensim-4.6", "g10", "inverse_dynamics.sto"))
    assert s.name == "Inverse Dynamics Generalized Forces"
    assert s.data.shape == (151, 10)
    assert not s.in_degrees
    assert s.labels[0] == "pelvis_tilt_moment"
    assert s.time[0] == pytest.approx(-5.000000125043869e-07, abs=0)


def test_reads_degrees_flag_and_older_header():
    s = read_storage(shared_path("reference", "opensim-4.6", "g10", "motion.mot"))
    assert s.in_degrees
    old = read_storage(
        shared_path(
            "data",
            "opensim-core-tests",
            "Applications",
            "Analyze",
            "tests",
            "resources",
            "std_arm26_StaticOptimization_force.sto",
        )
    )
    assert old.labels == ("TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA")


def test_round_trip_is_exact_to_printed_precision(tmp_path):
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 11)
    d = rng.normal(size=(11, 3))
    p = write_storage(tmp_path / "x.sto", t, ["a", "b", "c"], d, name="Test")
    s = read_storage(p)
    assert s.labels == ("a", "b", "c")
    # %.15e keeps 16 significant digits: relative error below 1e-15.
    np.testing.assert_allclose(s.data, d, rtol=1e-15, atol=0)
    np.testing.assert_allclose(s.time, t, rtol=1e-15, atol=1e-300)


@pytest.mark.parametrize("special", [None, np.nan, np.inf, -np.inf])
def test_rows_are_written_value_by_value_as_percent_15e(tmp_path, special):
    """Every value as ``%.15e`` (signed zeros, tiny and huge magnitudes), NaN / Inf / -Inf as
    OpenSim writes them; the whole-block formatting (all values finite) writes the same text
    as the value-by-value one (a file with a non-finite value)."""
    t = np.array([0.0, 0.01, 0.02])
    d = np.array([[-0.0, 1e-300, 1.5], [-2.5e300, 0.1, 7.0], [3.0, -1.0 / 3.0, 1e-5]])
    if special is not None:
        d[1, 1] = special
    p = write_storage(tmp_path / "x.sto", t, ["a", "b", "c"], d, name="Test")
    rows = p.read_text().split("endheader\n")[1].splitlines()
    assert rows[0] == "time\ta\tb\tc"

    def text(v: float) -> str:
        if np.isnan(v):
            return "NaN"
        if np.isinf(v):
            return "Inf" if v > 0 else "-Inf"
        return f"{v:.15e}"

    expected = ["\t".join(text(float(v)) for v in (t[i], *d[i])) for i in range(3)]
    assert rows[1:] == expected
    assert rows[1].split("\t")[1] == "-0.000000000000000e+00"


def test_bad_files_name_what_is_wrong(tmp_path):
    f = tmp_path / "bad.sto"
    f.write_text("x\nendheader\ntime\ta\n0\t1\n0.2\t2\n0.1\t2\n")
    with pytest.raises(InputError, match=r"line 6: time stamps must increase; t = 0\.1 s follows"):
        read_storage(f)
    f.write_text("x\nendheader\ntime\ta\n0\t1\t3\n")
    with pytest.raises(InputError, match="line 4: 3 values, expected 2"):
        read_storage(f)
    with pytest.raises(InputError, match="cannot read"):
        read_storage(tmp_path / "missing.sto")
    s_missing = tmp_path / "m.sto"
    s_missing.write_text("x\nendheader\ntime\ta\n0\t1\n")
    with pytest.raises(InputError, match="column 'b' not found"):
        read_storage(s_missing).column("b")


def test_data_rows_parsed_at_once_keep_line_numbers_and_the_first_error(tmp_path):
    # The rows are converted in one pass over all tokens (Python's float, as line by line);
    # blank lines are skipped without shifting the line numbers, and a bad file still names
    # its first bad line, whichever kind of fault comes first.
    f = tmp_path / "rows.sto"
    f.write_text("x\nendheader\ntime\ta\n\n0\t1e-3\n  \n0.1\t-2.5\n0.2\tnan\n")
    st = read_storage(f)
    assert np.array_equal(st.time, [0.0, 0.1, 0.2])
    assert st.data[0, 0] == float("1e-3") and st.data[1, 0] == -2.5 and np.isnan(st.data[2, 0])
    f.write_text("x\nendheader\ntime\ta\n0\t1\n0.1\tabc\n0.2\t1\t2\n")
    with pytest.raises(InputError, match=r"line 5: a value is not a number: '0\.1\\tabc'"):
        read_storage(f)
    f.write_text("x\nendheader\ntime\ta\n0\t1\n\n0.1\t1\t2\n0.2\tabc\n")
    with pytest.raises(InputError, match="line 6: 3 values, expected 2"):
        read_storage(f)
    f.write_text("x\nendheader\ntime\ta\n0\t1\n0.2\t2\n\n0.1\t2\n")
    with pytest.raises(
        InputError,
        match=r"line 7: time stamps must increase; t = 0\.1 s follows t = 0\.2 s \(line 5\)",
    ):
        read_storage(f)
    f.write_text("x\nendheader\ntime\ta\n\n  \n")
    with pytest.raises(InputError, match="no data rows"):
        read_storage(f)


def test_write_is_atomic_on_shape_error(tmp_path):
    with pytest.raises(InputError):
        write_storage(tmp_path / "y.sto", [0, 1], ["a"], np.zeros((3, 1)))
    assert list(tmp_path.iterdir()) == []


#: header variants → OpenSim 4.6's ``opensim.Storage(file).isInDegrees()``, measured with the
#: oracle (/work/osim-venv, 2026-12-17) on these exact files (a 3-row table after the header)
DEGREES_BY_OPENSIM = [
    ("a.mot", ["name", "nRows=3", "nColumns=2"], True),  # no version: a SIMM .mot, degrees
    ("b.sto", ["name", "nRows=3", "nColumns=2"], False),
    ("c.mot", ["name", "version=1", "nRows=3", "nColumns=2"], False),
    ("d.sto", ["name", "version=1", "nRows=3", "nColumns=2"], False),
    ("e.mot", ["name", "version=1", "nRows=3", "nColumns=2", "inDegrees=yes"], True),
    ("f.mot", ["name", "version=1", "nRows=3", "nColumns=2", "inDegrees=true"], False),
    ("g.mot", ["name", "version=1", "nRows=3", "nColumns=2", "inDegrees=Y"], True),
    ("h.sto", ["name", "version=2", "nRows=3", "nColumns=2"], False),
    ("i.sto", ["name", "version=2", "nRows=3", "nColumns=2", "inDegrees=yes"], True),
    ("j.mot", ["name", "nRows=3", "nColumns=2", "inDegrees=no"], True),  # no version wins
    ("k.sto", ["name", "nRows=3", "nColumns=2", "Angles are in degrees."], True),
    ("l.mot", ["name", "version=1", "nRows=3", "nColumns=2", "inDegrees=1"], False),
    ("m.mot", ["name", "version=2", "nRows=3", "nColumns=2"], False),
]


@pytest.mark.parametrize("name, header, degrees", DEGREES_BY_OPENSIM)
def test_degrees_as_opensim_storage_reads_them(tmp_path, caplog, name, header, degrees):
    f = tmp_path / name
    f.write_text("\n".join(header) + "\nendheader\ntime\tq\n0.0\t10\n0.1\t20\n0.2\t30\n")
    with caplog.at_level(logging.INFO, logger="musclesolve"):
        assert read_storage(f).in_degrees is degrees
    said = any(h.startswith(("inDegrees", "Angles")) for h in header)
    # the assumption made for a header that says nothing is logged at INFO, naming the file
    infos = [r.getMessage() for r in caplog.records if r.levelno == logging.INFO]
    assert any("no inDegrees line" in m and str(f) in m for m in infos) is not said, infos
    # a header that says something else than what OpenSim reads is a warning
    warns = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert bool(warns) is (name in ("f.mot", "j.mot", "l.mot")), warns


def _with_repeated_row(src, dst, row: int, change: float | None = None) -> None:
    """A copy of the storage file ``src`` with data row ``row`` (0-based) written twice, the
    second copy's values changed by ``change`` (None: identical) and nRows updated."""
    lines = src.read_text().splitlines()
    end = next(i for i, x in enumerate(lines) if x.strip().lower() == "endheader")
    k = end + 2 + row
    second = lines[k]
    if change is not None:
        vals = second.split()
        second = "\t".join([vals[0], *(f"{float(v) + change:.10f}" for v in vals[1:])])
    out = [*lines[: k + 1], second, *lines[k + 1 :]]
    out = [
        re.sub(r"\d+", lambda m: str(int(m.group()) + 1), x, count=1)
        if x.startswith("nRows")
        else x
        for x in out
    ]
    dst.write_text("\n".join(out) + "\n")


def test_a_repeated_label_is_read_as_its_first_column_and_said(tmp_path):
    """Two columns of one label (OpenSim writes two ``PotentialEnergy`` columns for a model
    with two CoordinateLimitForces): reading that label takes the first, as OpenSim's
    Storage::getStateIndex does, with a warning naming it and the file; other labels read
    without one."""
    p = tmp_path / "twice.sto"
    data = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    write_storage(p, [0.0, 0.01], ["PotentialEnergy", "x", "PotentialEnergy"], data)
    st = read_storage(p)
    with pytest.warns(MuscleSolveWarning, match=r"'PotentialEnergy' appears 2 times.*twice\.sto"):
        np.testing.assert_array_equal(st.column("PotentialEnergy"), [1.0, 4.0])
    with pytest.warns(MuscleSolveWarning, match="'PotentialEnergy' appears 2 times"):
        np.testing.assert_array_equal(
            st.columns(["x", "PotentialEnergy"]), [[2.0, 1.0], [5.0, 4.0]]
        )
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(st.column("x"), [2.0, 5.0])


def test_repeated_time_rows_are_read_as_opensim_storage_does(tmp_path):
    """A row at the previous row's time replaces it (Storage::append): the last is kept. Checked
    with OpenSim 4.6 (oracle): Storage reads g10's motion.mot with row 50 written twice as 151
    rows, and a run of three equal times as its last row."""
    src = shared_path("reference", "opensim-4.6", "g10", "motion.mot")
    orig = read_storage(src)
    twice = tmp_path / "motion_twice.mot"
    _with_repeated_row(src, twice, 50)
    with pytest.warns(MuscleSolveWarning, match=r"1 row\(s\) have the same time.*last row"):
        st = read_storage(twice)
    assert st.time.size == 151 and st.in_degrees
    np.testing.assert_array_equal(st.time, orig.time)
    np.testing.assert_array_equal(st.data, orig.data)
    # the second copy differs: it is the one kept
    changed = tmp_path / "motion_changed.mot"
    _with_repeated_row(src, changed, 50, change=1.0)
    with pytest.warns(MuscleSolveWarning, match="same time"):
        st = read_storage(changed)
    np.testing.assert_allclose(st.data[50], orig.data[50] + 1.0, atol=1e-9)
    np.testing.assert_array_equal(np.delete(st.data, 50, 0), np.delete(orig.data, 50, 0))


def test_inverse_dynamics_of_a_file_with_a_repeated_row_is_opensims(tmp_path):
    """OpenSim 4.6's InverseDynamicsTool (oracle) on g10 with a coordinate row or a GRF row
    written twice gives its output on the original files (to the .sto's digits, 5e-9 N·m); so
    does ours — the same rows are read."""
    from musclesolve.trial.inverse_dynamics import run_id_setup

    ref = shared_path("reference", "opensim-4.6", "g10")
    for f in ("model.osim", "setup_id.xml"):
        (tmp_path / f).write_bytes((ref / f).read_bytes())
    _with_repeated_row(ref / "motion.mot", tmp_path / "motion.mot", 50)
    _with_repeated_row(ref / "grf.mot", tmp_path / "grf.mot", 500)
    (tmp_path / "external_loads.xml").write_text((ref / "external_loads.xml").read_text())
    with pytest.warns(MuscleSolveWarning, match="same time"):
        res = run_id_setup(tmp_path / "setup_id.xml", output=tmp_path / "id.sto")
    opensim = read_storage(ref / "inverse_dynamics.sto")
    assert res.time.size == 151
    # the bar of test_inverse_dynamics' g10 check (measured there 6e-10): same input rows
    assert np.abs(res.generalized_forces - opensim.data).max() < 1e-6


def test_static_optimisation_of_a_file_with_a_repeated_row_is_that_of_the_file(tmp_path):
    """OpenSim 4.6's AnalyzeTool (oracle, g10 SO setup) gives bit-identical forces on motion.mot
    and on it with row 50 written twice; ours too: the trial reads the same rows."""
    from musclesolve.trial.run import run
    from musclesolve.trial.setup import read_setup
    from tests.test_joint_loading_trial import _opensim_so_setup

    ref = shared_path("reference", "opensim-4.6", "g10")
    _with_repeated_row(ref / "motion.mot", tmp_path / "motion_twice.mot", 50)
    setup = Path(_opensim_so_setup(tmp_path, "g10", (0.6, 1.0), ""))
    plain = run(read_setup(setup), write=False)
    text = setup.read_text().replace(str(ref / "motion.mot"), str(tmp_path / "motion_twice.mot"))
    setup.write_text(text)
    with pytest.warns(MuscleSolveWarning, match="same time"):
        twice = run(read_setup(setup), write=False)
    np.testing.assert_array_equal(twice.time, plain.time)
    np.testing.assert_array_equal(twice.solution.forces, plain.solution.forces)
