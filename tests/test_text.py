"""Plain text / CSV tables."""

from __future__ import annotations

import pytest

from musclesolve.errors import InputError
from musclesolve.io.text import read_text_table
from tests.conftest import shared_path


def test_reference_formats():
    raw = read_text_table(shared_path("data", "gaitanalysistoolkit-leg2d", "rawdata.txt"))
    assert raw.labels[0] == "TimeStamp" and raw.data.shape == (301, 16)
    assert raw.column("RSHO.PosX").size == 301
    csv = read_text_table(shared_path("data", "gaitanalysistoolkit-leg2d", "refresults.csv"))
    assert csv.labels[1] == "hip_angle_rad" and csv.data.shape == (301, 16)
    kin = read_text_table(shared_path("data", "isb-invdyn-running", "all.kin"))
    assert kin.data.shape == (6001, 8) and kin.labels[0] == "col0"


def test_errors(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("a,b\n1,2\n3\n")
    with pytest.raises(InputError, match="line 3: 1 cells, expected 2"):
        read_text_table(p)
    p.write_text("a,b\n1,2\n")
    with pytest.raises(InputError, match="'c' not found"):
        read_text_table(p).column("c")
