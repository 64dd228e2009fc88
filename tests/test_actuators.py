"""Tests of musclesolve.model.actuators: the actuator union and how a trial combines them."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from musclesolve.errors import MuscleSolveWarning
from musclesolve.model.actuators import (
    CoordinateActuator,
    PointActuator,
    TorqueActuator,
    trial_actuators,
)
from tests.conftest import shared_path


def test_defaults_are_opensims():
    # OpenSim 4.6 constructProperties: PointActuator frames body, TorqueActuator axis global.
    p = PointActuator("FX", "pelvis")
    assert (p.point_is_global, p.force_is_global, p.direction) == (False, False, (1.0, 0.0, 0.0))
    t = TorqueActuator("MZ", "pelvis", "ground")
    assert t.torque_is_global is True and t.axis == (0.0, 0.0, 1.0)
    c = CoordinateActuator("r", "knee")
    assert c.optimal_force == 1.0 and c.min_control == -np.inf and c.max_control == np.inf
    assert {type(a).opensim_class for a in (p, t, c)} == {
        "PointActuator",
        "TorqueActuator",
        "CoordinateActuator",
    }


def test_trial_actuators_model_first_then_each_file():
    own = (CoordinateActuator("lumbar_ext", "lumbar_extension"),)
    fs = (PointActuator("FX", "pelvis"), CoordinateActuator("knee_r_reserve", "knee_r"))
    assert [a.name for a in trial_actuators(own, [fs])] == ["lumbar_ext", "FX", "knee_r_reserve"]
    assert trial_actuators(own, [fs], include_model_actuators=False) == fs


def test_a_force_set_actuator_of_a_taken_name_is_not_added_as_opensim_does():
    """OpenSim's AnalyzeTool appends a force-set file to the model's ForceSet with
    ForceSet::append(ForceSet&), which skips a force whose name the set already holds (a muscle,
    a model actuator or force, an earlier file's actuator): OpenSim 4.6 optimises the ten
    reserves of opensim-core's staticoptimization_spring_Setup.xml, held by its model and its
    force-set file, once each (test_opensim_core_static_optimization.py). Said in a warning."""
    own = (CoordinateActuator("ankle_angle_l_coordAct", "ankle_angle_l"),)
    weak = (CoordinateActuator("ankle_angle_l_coordAct", "ankle_angle_l", optimal_force=2.0),)
    with pytest.warns(MuscleSolveWarning, match=r"not added.*'ankle_angle_l_coordAct'"):
        both = trial_actuators(own, [weak])
    assert both == own  # the model's own is kept, the file's is not added
    with pytest.warns(MuscleSolveWarning, match=r"not added.*'soleus_r'"):
        r = trial_actuators(
            (), [(CoordinateActuator("soleus_r", "ankle"),)], muscle_names=["soleus_r"]
        )
    assert r == ()
    with pytest.warns(MuscleSolveWarning, match=r"not added.*'spring'"):
        r = trial_actuators((), [(CoordinateActuator("spring", "ankle"),)], force_names=["spring"])
    assert r == ()
    twice = (CoordinateActuator("x", "knee"), CoordinateActuator("x", "hip"))
    with pytest.warns(MuscleSolveWarning, match=r"not added.*'x'"):
        assert trial_actuators((), [twice]) == twice[:1]  # the file's second of one name


def test_a_model_actuator_of_a_taken_name_is_renamed_as_opensim_does():
    """Two components of one name in the model file itself: OpenSim 4.6 keeps both and renames
    the later '<name>_0' (Component::finalizeFromProperties), a muscle's name included."""
    own = (
        CoordinateActuator("ankle_angle_l_coordAct", "ankle_angle_l"),
        CoordinateActuator("ankle_angle_l_coordAct", "ankle_angle_l"),
    )
    with pytest.warns(
        MuscleSolveWarning, match=r"'ankle_angle_l_coordAct' → 'ankle_angle_l_coordAct_0'"
    ):
        both = trial_actuators(own)
    assert [a.name for a in both] == ["ankle_angle_l_coordAct", "ankle_angle_l_coordAct_0"]
    assert both[1] == CoordinateActuator("ankle_angle_l_coordAct_0", "ankle_angle_l")
    with pytest.warns(MuscleSolveWarning, match=r"'soleus_r' → 'soleus_r_0'"):
        r = trial_actuators((CoordinateActuator("soleus_r", "ankle"),), muscle_names=["soleus_r"])
    assert r[0].name == "soleus_r_0"


def _g10_toml(tmp_path, model, actuators):
    d = shared_path("reference", "opensim-4.6", "g10")
    setup = tmp_path / "g10.toml"
    setup.write_text(
        f"""
[trial]
name = "g10"
[model]
file = "{model}"
[inputs]
coordinates = "{d / "motion.mot"}"
external_loads = "{d / "external_loads.xml"}"
time_range = [0.5, 1.0]
[processing]
lowpass_hz = 6.0
[optimization]
actuators = "{actuators}"
[contact]
joints = ["knee_r"]
[output]
folder = "out"
formats = ["csv"]
"""
    )
    return setup


@pytest.mark.shared
def test_model_actuators_with_a_force_set_and_contact_count_once(tmp_path):
    """Guards issue #15's 'actuators defined twice' with a force set AND a [contact] section:
    the lumbar reserve moved from g10's reserve file into the model's own ForceSet gives the
    same SO and the same knee contact forces as when the file holds it."""
    from musclesolve.trial.run import run

    d = shared_path("reference", "opensim-4.6", "g10")
    fs_text = (d / "reserve_actuators.xml").read_text()
    m = re.search(
        r"\s*<CoordinateActuator name=\"lumbar_extension_reserve\">.*?</CoordinateActuator>",
        fs_text,
        re.S,
    )
    assert m is not None
    (tmp_path / "fs.xml").write_text(fs_text.replace(m.group(0), ""))
    tree = ET.parse(d / "model.osim")
    objs = tree.getroot().find("Model/ForceSet/objects")
    assert objs is not None
    objs.append(ET.fromstring(m.group(0).strip()))
    tree.write(tmp_path / "model.osim")
    both = run(_g10_toml(tmp_path, d / "model.osim", d / "reserve_actuators.xml"))
    split = run(_g10_toml(tmp_path, tmp_path / "model.osim", tmp_path / "fs.xml"))
    assert sorted(split.solution.actuator_names) == sorted(both.solution.actuator_names)
    k = [split.solution.actuator_names.index(n) for n in both.solution.actuator_names]
    # the same problem up to the column order: the same optimum to the solver's tolerance
    np.testing.assert_allclose(split.solution.activations, both.solution.activations, atol=1e-9)
    np.testing.assert_allclose(
        split.solution.actuator_forces[:, k], both.solution.actuator_forces, atol=1e-7
    )
    a, b = split.contact["knee_r"].to_pandas(), both.contact["knee_r"].to_pandas()
    np.testing.assert_allclose(a.to_numpy(), b[a.columns].to_numpy(), atol=1e-6)
    # the same actuator in both places: the model's kept, the file's not added (as OpenSim's
    # ForceSet::append): the same problem as with the actuator in one place
    with pytest.warns(MuscleSolveWarning, match="not added.*'lumbar_extension_reserve'"):
        twice = run(_g10_toml(tmp_path, tmp_path / "model.osim", d / "reserve_actuators.xml"))
    assert sorted(twice.solution.actuator_names) == sorted(both.solution.actuator_names)
    np.testing.assert_allclose(twice.solution.activations, both.solution.activations, atol=1e-9)
