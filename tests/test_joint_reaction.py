"""OpenSim JointReaction files (musclesolve.io.joint_reaction)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from musclesolve.contact import JointReactionResult, ReactionSpec
from musclesolve.errors import InputError
from musclesolve.io.joint_reaction import (
    STO_NAME,
    read_joint_reaction_setup,
    write_joint_reactions,
)
from musclesolve.io.storage import read_storage
from tests.conftest import shared_path

ANALYZE = ("data", "opensim-core-tests", "Applications", "Analyze", "tests", "resources")
TUTORIAL = ("data", "opensim-models", "Tutorials", "Estimating_Joint_Reaction_Loads")


def _result() -> JointReactionResult:
    rng = np.random.default_rng(1)
    nf = 4
    specs = (
        ReactionSpec("knee_r", "child", "tibia_r", "ground", "ground"),
        ReactionSpec("hip_r", "parent", "pelvis", "femur_r", "femur_r"),
    )
    return JointReactionResult(
        time=np.linspace(0.0, 0.3, nf),
        specs=specs,
        force=rng.standard_normal((nf, 2, 3)) * 1000,
        moment=rng.standard_normal((nf, 2, 3)),
        point=rng.standard_normal((nf, 2, 3)) * 0.1,
        body_weight=700.0,
        udot=np.zeros((nf, 3)),
    )


def test_write_round_trip_in_opensim_layout(tmp_path):
    res = _result()
    p = write_joint_reactions(tmp_path / "x_JointReaction_ReactionLoads.sto", res)
    st = read_storage(p)
    text = p.read_text()
    assert text.splitlines()[0] == STO_NAME
    assert "inDegrees=no" in text
    assert st.labels[:9] == tuple(
        f"knee_r_on_tibia_r_in_ground_{c}"
        for c in ("fx", "fy", "fz", "mx", "my", "mz", "px", "py", "pz")
    )
    assert st.labels[9] == "hip_r_on_pelvis_in_femur_r_fx"
    # %.15e keeps 16 significant digits: relative round-off ≤ 5e-16
    np.testing.assert_allclose(st.data, res.data, rtol=1e-15, atol=0)
    np.testing.assert_allclose(st.time, res.time, rtol=0, atol=1e-15)
    # same column order as the stored OpenSim file of the single-pin test
    std = read_storage(shared_path(*ANALYZE, "std_SinglePin_JointReaction_ReactionLoads.sto"))
    assert [lab.rsplit("_", 1)[1] for lab in std.labels[:9]] == [
        lab.rsplit("_", 1)[1] for lab in st.labels[:9]
    ]


def test_read_single_pin_setup():
    s = read_joint_reaction_setup(shared_path(*ANALYZE, "SinglePin_Setup_JointReaction.xml"))
    assert s.model_file.name == "SinglePin.osim" and s.model_file.exists()
    assert s.states_file is not None and s.states_file.name == "SinglePin_states.sto"
    assert s.coordinates_file is None and s.forces_file is None
    assert s.joint_names == ("pin1", "pin1", "pin1")
    assert s.apply_on_bodies == ("child",) * 3
    assert s.express_in_frame == ("rod1", "pin1/rod1_offset", "ground")
    assert s.time_range == (0.0, 3.0) and s.step_interval == 1
    assert s.lowpass_cutoff == -1.0


def test_an_analysis_runs_over_the_tools_time_range(tmp_path, caplog):
    """OpenSim's AnalyzeTool runs its analyses from the tool's initial_time to final_time;
    a JointReaction's own start_time/end_time are not used (io.xmlsetup.tool_time_range;
    OpenSim 4.6 on opensim-core's arm26_Setup_StaticOptimization.xml, whose analysis says
    0-1 s, writes the tool's 0.25-0.75 s). Said at INFO."""
    import logging

    text = shared_path(*ANALYZE, "SinglePin_Setup_JointReaction.xml").read_text()
    text, n = re.subn(r"<start_time>[^<]*</start_time>", "<start_time>1</start_time>", text)
    assert n == 1
    text = re.sub(r"<end_time>[^<]*</end_time>", "<end_time>2</end_time>", text)
    p = tmp_path / "setup.xml"
    p.write_text(text)
    with caplog.at_level(logging.INFO, logger="musclesolve"):
        s = read_joint_reaction_setup(p)
    assert s.time_range == (0.0, 3.0)
    assert "start_time-end_time 1-2 s not used" in caplog.text


def test_read_tutorial_setup_windows_paths():
    s = read_joint_reaction_setup(shared_path(*TUTORIAL, "setup_JointReaction.xml"))
    # forces_file is written with a backslash: resolved as a path separator
    assert (
        s.forces_file is not None and s.forces_file.name == "subject01_StaticOptimization_force.sto"
    )
    assert s.external_loads_file is not None and s.external_loads_file.exists()
    assert [f.name for f in s.force_set_files] == ["gait2392_SO_weak_Residual_Actuators.xml"]
    assert s.joint_names == ("ground_pelvis", "hip_r", "hip_r")
    assert s.apply_on_bodies == ("child", "child", "parent")
    assert s.express_in_frame == ("ground", "child", "child")
    assert s.step_interval == 10
    assert s.time_range == pytest.approx((0.5, 1.999))


def test_setup_errors(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_joint_reaction_setup(tmp_path / "missing.xml")
    p = tmp_path / "bad.xml"
    p.write_text(
        "<OpenSimDocument><AnalyzeTool name='x'><model_file>m.osim</model_file>"
        "</AnalyzeTool></OpenSimDocument>"
    )
    with pytest.raises(InputError, match="JointReaction"):
        read_joint_reaction_setup(p)
