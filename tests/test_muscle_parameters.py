"""Parsing muscle elements of .osim files (ElementTree directly, not the .osim reader)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pandas as pd
import pytest

from musclesolve.errors import ModelError
from musclesolve.muscles.parameters import (
    MillardCurveParameters,
    millard_effective_curves,
    muscle_parameters_from_element,
    stack_parameters,
)
from tests.conftest import shared_path

MUSCLE_TAGS = ("Millard2012EquilibriumMuscle", "Thelen2003Muscle", "DeGrooteFregly2016Muscle")


def _muscles(case: str):
    root = ET.parse(shared_path("reference", "opensim-4.6", case, "model.osim")).getroot()
    return [e for e in root.iter() if e.tag in MUSCLE_TAGS]


@pytest.mark.parametrize("case", ["g10", "g2392", "arm26"])
def test_parameters_match_opensim_getters(case):
    table = pd.read_csv(shared_path("reference", "opensim-4.6", case, "muscle_parameters.csv"))
    table = table.set_index("muscle")
    params = {p.name: p for p in map(muscle_parameters_from_element, _muscles(case))}
    assert set(params) == set(table.index)
    for name, row in table.iterrows():
        p = params[name]
        assert p.class_name == row["class"]
        # The file's values are round-trip doubles (%.17g): exact equality is expected.
        assert p.max_isometric_force == row["max_isometric_force_N"]
        assert p.optimal_fiber_length == row["optimal_fiber_length_m"]
        assert p.tendon_slack_length == row["tendon_slack_length_m"]
        assert p.pennation_angle_at_optimal == row["pennation_angle_at_optimal_rad"]
        assert p.max_contraction_velocity == row["max_contraction_velocity_lopt_per_s"]
        # OpenSim's getMinimumFiberLength (computed, so to round-off).
        assert p.minimum_fiber_length == pytest.approx(row["minimum_fiber_length_m"], abs=1e-15)


def test_millard_nested_curves_and_defaults():
    p = {m.get("name"): muscle_parameters_from_element(m) for m in _muscles("g10")}["hamstrings_r"]
    assert p.fiber_damping == 0.1  # not in the file: OpenSim default
    assert p.maximum_pennation_angle == math.acos(0.1)
    m = p.millard
    assert m is not None
    assert m.active_force_length.minimum_value == 0.0  # given in the file
    assert m.active_force_length.max_norm_active_fiber_length == 1.8123  # class default
    assert m.force_velocity.eccentric_slope_near_vmax == 0.14999999999999999
    assert m.fiber_force_length.stiffness_at_one_norm_force is None  # "all default"
    assert m.tendon_force_length.strain_at_one_norm_force == 0.049


def test_thelen_properties_from_file():
    p = {m.get("name"): muscle_parameters_from_element(m) for m in _muscles("g2392")}["glut_med1_r"]
    assert p.thelen is not None
    assert p.thelen.FmaxTendonStrain == 0.033000000000000002
    assert p.thelen.KshapeActive == 0.5
    assert p.thelen.Flen == 1.8
    assert p.thelen.fv_linear_extrap_threshold == 0.95  # default


def test_old_format_and_curve_class_defaults():
    el = ET.fromstring(
        """<Millard2012EquilibriumMuscle name="m">
             <max_isometric_force>500</max_isometric_force>
             <pennation_angle>0.2</pennation_angle>
             <fiber_damping>0</fiber_damping>
             <ActiveForceLengthCurve name="c"><shallow_ascending_slope>0.5</shallow_ascending_slope>
             </ActiveForceLengthCurve>
           </Millard2012EquilibriumMuscle>"""
    )
    p = muscle_parameters_from_element(el)
    assert p.pennation_angle_at_optimal == 0.2  # pre-3.0 name
    # renamed by OpenSim in documents up to Version 20301 only (Muscle::updateFromXMLNode);
    # in a later one an unknown property, ignored: the default 0
    assert (
        muscle_parameters_from_element(el, document_version=20301).pennation_angle_at_optimal == 0.2
    )
    assert (
        muscle_parameters_from_element(el, document_version=30000).pennation_angle_at_optimal == 0.0
    )
    assert p.optimal_fiber_length == 0.1 and p.tendon_slack_length == 0.2
    assert p.millard is not None
    # A curve element that is present but omits minimum_value gets the class default 0.1;
    # without damping and with an elastic tendon (classic Hill) OpenSim keeps ≥ 0.1.
    assert p.millard.active_force_length.minimum_value == 0.1
    eff = millard_effective_curves(p)
    assert eff.active_force_length.minimum_value == 0.1
    assert eff.force_velocity.concentric_slope_at_vmax == 0.125  # 0.5 × near-vmax slope 0.25


def test_damped_model_zeroes_minimum_value_and_vmax_slopes():
    el = ET.fromstring('<Millard2012EquilibriumMuscle name="m"/>')
    p = muscle_parameters_from_element(el)
    assert p.millard == MillardCurveParameters()
    eff = millard_effective_curves(p)
    assert eff.active_force_length.minimum_value == 0.0
    assert eff.force_velocity.eccentric_slope_at_vmax == 0.0


def test_unsupported_class_names_it_and_lists_supported():
    el = ET.fromstring('<Schutte1993Muscle_Deprecated name="vasti"/>')
    with pytest.raises(ModelError) as exc:
        muscle_parameters_from_element(el)
    msg = str(exc.value)
    assert "vasti" in msg and "Schutte1993Muscle_Deprecated" in msg
    for cls in MUSCLE_TAGS:
        assert cls in msg


def test_bad_number_is_a_model_error():
    el = ET.fromstring(
        '<Thelen2003Muscle name="x"><optimal_fiber_length>abc</optimal_fiber_length>'
        "</Thelen2003Muscle>"
    )
    with pytest.raises(ModelError, match="optimal_fiber_length"):
        muscle_parameters_from_element(el)


def test_partial_optional_curve_properties_rejected():
    el = ET.fromstring(
        '<Millard2012EquilibriumMuscle name="m"><TendonForceLengthCurve name="t">'
        "<curviness>0.5</curviness></TendonForceLengthCurve></Millard2012EquilibriumMuscle>"
    )
    with pytest.raises(ModelError, match="all be set"):
        muscle_parameters_from_element(el)


def test_stack_parameters_arrays_are_readonly_and_ordered():
    ps = [muscle_parameters_from_element(m) for m in _muscles("arm26")]
    s = stack_parameters(ps)
    assert s.names == tuple(p.name for p in ps)
    np.testing.assert_array_equal(s.optimal_fiber_length, [p.optimal_fiber_length for p in ps])
    assert s.max_isometric_force.shape == (len(ps),)
    with pytest.raises(ValueError):
        s.max_isometric_force[0] = 1.0
