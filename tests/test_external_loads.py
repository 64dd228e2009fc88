"""musclesolve.io.external_loads: ExternalLoads .xml + data, sampled as OpenSim's ExternalForce."""

from __future__ import annotations

import numpy as np
import pytest

from musclesolve.errors import InputError
from musclesolve.io.external_loads import (
    identifier_columns,
    read_external_loads,
    sample_external_loads,
)
from tests.conftest import shared_path

BODIES = ("pelvis", "calcn_r", "calcn_l", "torso")


def test_reads_reference_and_old_format_files():
    new = read_external_loads(shared_path("reference", "opensim-4.6", "g10", "external_loads.xml"))
    old = read_external_loads(
        shared_path(
            "data",
            "opensim-models",
            "Pipelines",
            "Gait10dof18musc",
            "ExperimentalData",
            "subject01_walk_grf.xml",
        )
    )
    for el in (new, old):
        assert [f.name for f in el.forces] == ["right", "left"]
        r = el.forces[0]
        assert (r.applied_to_body, r.force_expressed_in_body, r.point_expressed_in_body) == (
            "calcn_r",
            "ground",
            "ground",
        )
        assert (r.force_identifier, r.point_identifier, r.torque_identifier) == (
            "ground_force_v",
            "ground_force_p",
            "ground_torque_",
        )
        assert el.data is not None and el.forces[1].applies
    assert identifier_columns(new.data, "1_ground_force_v") == (
        "1_ground_force_vx",
        "1_ground_force_vy",
        "1_ground_force_vz",
    )
    v4 = read_external_loads(
        shared_path(
            "data",
            "opensim-core-tests",
            "Applications",
            "ID",
            "tests",
            "resources",
            "subject01_walk1_grf.xml",
        )
    )
    assert v4.forces[1].torque_identifier == "l_ground_torque" and v4.forces[0].applies


def test_sampling_interpolates_the_samples():
    el = read_external_loads(shared_path("reference", "opensim-4.6", "g10", "external_loads.xml"))
    t = el.data.time
    s = sample_external_loads(el, t[100:110], body_names=BODIES)
    # the cubic GCV spline with error variance 0 interpolates: at the sample times it returns
    # the samples (round-off of a banded solve on forces of ~1e3 N)
    fy = el.data.column("ground_force_vy")[100:110]
    assert np.max(np.abs(s[0].force[:, 1] - fy)) < 1e-9
    # between samples it is smooth and close to linear interpolation (600 Hz data)
    mid = 0.5 * (t[100:109] + t[101:110])
    s2 = sample_external_loads(el, mid, body_names=BODIES)
    lin = np.interp(mid, t, el.data.column("ground_force_vy"))
    assert np.max(np.abs(s2[0].force[:, 1] - lin)) < 5.0


def test_bad_input(tmp_path):
    src = shared_path("reference", "opensim-4.6", "g10", "external_loads.xml")
    el = read_external_loads(src)
    with pytest.raises(InputError, match="not a body of the model"):
        sample_external_loads(el, [0.5], body_names=("pelvis", "calcn_r"))
    with pytest.raises(InputError, match="span"):
        sample_external_loads(el, [3.5], body_names=BODIES)
    text = src.read_text().replace("ground_force_p", "nosuch_p", 1)
    bad = tmp_path / "bad.xml"
    bad.write_text(text.replace("<datafile>grf.mot", f"<datafile>{src.parent / 'grf.mot'}"))
    with pytest.raises(InputError, match="'nosuch_p': 0 column"):
        sample_external_loads(read_external_loads(bad), [0.5], body_names=BODIES)
    nodata = tmp_path / "nodata.xml"
    nodata.write_text(text.replace("<datafile>grf.mot", "<datafile>missing.mot"))
    with pytest.raises(InputError, match="not found"):
        read_external_loads(nodata)


def test_median_of_the_sample_spacing_is_numpys():
    # io.external_loads._median replaces np.median (whose NaN check imports numpy.ma in a
    # fresh run): the same value for odd and even sizes, NaN when a NaN is present.
    from musclesolve.io.external_loads import _median

    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 4, 11, 1000, 1001):
        x = rng.random(n)
        assert _median(x) == np.median(x)
    assert np.isnan(_median(np.array([0.1, np.nan, 0.2])))
