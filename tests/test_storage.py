"""OpenSim storage files: reading the shared references, writing and reading back."""

from __future__ import annotations

import numpy as np
import pytest

from musclesolve.errors import InputError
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


def test_bad_files_name_what_is_wrong(tmp_path):
    f = tmp_path / "bad.sto"
    f.write_text("x\nendheader\ntime\ta\n0\t1\n0\t2\n")
    with pytest.raises(InputError, match="time stamps must increase"):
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


def test_write_is_atomic_on_shape_error(tmp_path):
    with pytest.raises(InputError):
        write_storage(tmp_path / "y.sto", [0, 1], ["a"], np.zeros((3, 1)))
    assert list(tmp_path.iterdir()) == []
