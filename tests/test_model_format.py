"""Tests of the project's own model format (musclesolve.model.format, io.model_file)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from musclesolve.errors import ModelError
from musclesolve.io.model_file import read_model_file, write_model_file
from musclesolve.io.osim import read_osim
from musclesolve.model import PathGeometry
from musclesolve.model.format import model_from_dict
from tests.conftest import PROJECT_ROOT, shared_path


@pytest.mark.shared
@pytest.mark.parametrize("case", ["g10", "g2392"])
def test_round_trip_gives_identical_geometry(case, tmp_path):
    m = read_osim(shared_path("reference", "opensim-4.6", case, "model.osim"))
    out = tmp_path / "m.json"
    write_model_file(out, m, publication="test")
    m2 = read_model_file(out)
    assert m2.muscles == m.muscles and m2.joints == m.joints and m2.bodies == m.bodies
    assert m2.coordinates == m.coordinates
    assert m2.muscles[0].parameters == m.muscles[0].parameters
    q = pd.read_csv(shared_path("reference", "opensim-4.6", case, "state_q.csv"))[
        list(m.coordinate_names)
    ].to_numpy()
    u = pd.read_csv(shared_path("reference", "opensim-4.6", case, "state_u.csv"))[
        list(m.coordinate_names)
    ].to_numpy()
    a = PathGeometry(m).evaluate(q, u)
    b = PathGeometry(m2).evaluate(q, u)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)  # identical, not merely close
    d = json.loads(out.read_text())
    mass = d["bodies"][0]["mass"]
    assert mass["unit"] == "kg" and mass["source"] == "osim"
    assert d["sources"]["osim"]["publication"] == "test"


@pytest.mark.shared
def test_bundled_gait10dof18musc_matches_opensim():
    path = PROJECT_ROOT / "muscle_models" / "gait10dof18musc.json"
    m = read_model_file(path)
    d = json.loads(Path(path).read_text())
    assert "Delp" in d["sources"]["osim"]["publication"]
    assert d["sources"]["osim"]["sha256"].startswith("e85ef0d3")
    q = pd.read_csv(shared_path("reference", "opensim-4.6", "g10", "state_q.csv"))[
        list(m.coordinate_names)
    ].to_numpy()
    L = PathGeometry(m).lengths(q)
    Lr = pd.read_csv(shared_path("reference", "opensim-4.6", "g10", "mtu_length_m.csv"))[
        list(m.muscle_names)
    ].to_numpy()
    assert np.abs(L - Lr).max() < 1e-7  # issue 4's length bar


def test_wrong_format_is_rejected():
    with pytest.raises(ModelError, match="not a musclesolve-model"):
        model_from_dict({"format": "other"})
    with pytest.raises(ModelError, match="format_version"):
        model_from_dict({"format": "musclesolve-model", "format_version": 99})
