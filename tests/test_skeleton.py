"""Tests of musclesolve.model.skeleton: forward kinematics against OpenSim 4.6."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pandas as pd
import pytest

from musclesolve.errors import InputError, ModelError
from musclesolve.io.osim import read_osim
from musclesolve.model import Kinematics
from musclesolve.model.skeleton import axis_rotation, body_fixed_xyz, joint_axes_for
from tests.conftest import shared_path

# Issue 4's bars: body origins within 1e-7 m and rotation entries within 1e-9 of OpenSim.
POS_TOL = 1e-7
ROT_TOL = 1e-9


def _reference(case):
    model = read_osim(shared_path("reference", "opensim-4.6", case, "model.osim"))
    sq = pd.read_csv(shared_path("reference", "opensim-4.6", case, "state_q.csv"))
    bt = pd.read_csv(shared_path("reference", "opensim-4.6", case, "body_transforms.csv"))
    return model, sq, bt


def _ref_body(bt, b):
    p = bt[[f"{b}.p{a}" for a in "xyz"]].to_numpy()
    R = bt[[f"{b}.R{i}{j}" for i in range(3) for j in range(3)]].to_numpy().reshape(-1, 3, 3)
    return R, p


@pytest.mark.shared
@pytest.mark.parametrize("case", ["g10", "g2392", "arm26"])
def test_body_transforms_match_opensim(case):
    model, sq, bt = _reference(case)
    assert list(sq.columns[1:]) == list(model.coordinate_names)  # CoordinateSet order
    q = sq[list(model.coordinate_names)].to_numpy()
    R, p = Kinematics(model).body_transforms(q)
    assert R.shape == (len(sq), len(model.bodies), 3, 3)
    assert p.shape == (len(sq), len(model.bodies), 3)
    for k, b in enumerate(model.body_names):
        Rr, pr = _ref_body(bt, b)
        assert np.abs(p[:, k] - pr).max() < POS_TOL, b
        assert np.abs(R[:, k] - Rr).max() < ROT_TOL, b


@pytest.mark.shared
def test_old_format_arm26_matches_reference_up_to_the_base_offset():
    # The 3.x arm26 (OpenSim's own test resources) has no 'base' body; the 4.x model welds
    # 'base' 0.8 m above the ground. Otherwise the same joints: same transforms.
    old = read_osim(
        shared_path(
            "data",
            "opensim-core-tests",
            "Applications",
            "Analyze",
            "tests",
            "resources",
            "arm26.osim",
        )
    )
    _, sq, bt = _reference("arm26")
    q = sq[list(old.coordinate_names)].to_numpy()
    R, p = Kinematics(old).body_transforms(q)
    for k, b in enumerate(old.body_names):
        Rr, pr = _ref_body(bt, b)
        assert np.abs(p[:, k] + [0.0, 0.8, 0.0] - pr).max() < POS_TOL
        assert np.abs(R[:, k] - Rr).max() < ROT_TOL


@pytest.mark.shared
def test_symbolic_fk_and_function_agree_with_numeric():
    model, sq, _ = _reference("g2392")
    kin = Kinematics(model)
    q = sq[list(model.coordinate_names)].to_numpy()[:3]
    qs = ca.SX.sym("q", len(model.coordinates))
    sym = kin.symbolic(qs)
    R, p = kin.body_transforms(q)
    b = model.body_names[4]
    F = ca.Function("f", [qs], list(sym[b]))
    Rb, pb = F(q[2])
    np.testing.assert_allclose(np.asarray(Rb), R[2, 4], atol=1e-15)
    np.testing.assert_allclose(np.asarray(pb).ravel(), p[2, 4], atol=1e-15)
    R_all, p_all = kin.fk(q[2])
    np.testing.assert_allclose(np.asarray(R_all)[:, 12:15], R[2, 4], atol=1e-15)
    np.testing.assert_allclose(np.asarray(p_all)[:, 4], p[2, 4], atol=1e-15)


def test_rotation_helpers():
    np.testing.assert_allclose(
        axis_rotation([0, 0, 1], np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15
    )
    t = np.array([0.3, -0.2, 1.1])
    np.testing.assert_allclose(
        body_fixed_xyz(t),
        axis_rotation([1, 0, 0], t[0])
        @ axis_rotation([0, 1, 0], t[1])
        @ axis_rotation([0, 0, 1], t[2]),
        atol=1e-15,
    )


def test_joint_axes_for_types_and_errors():
    assert [a.kind for a in joint_axes_for("PlanarJoint", ["a", "b", "c"])] == [
        "rotation",
        "translation",
        "translation",
    ]
    assert joint_axes_for("WeldJoint", []) == ()
    with pytest.raises(ModelError, match="supported: CustomJoint"):
        joint_axes_for("EllipsoidJoint", ["a"])
    with pytest.raises(ModelError, match="needs 1 coordinates"):
        joint_axes_for("PinJoint", [])


@pytest.mark.shared
def test_bad_q_shape_and_nan_are_named():
    model, _, _ = _reference("g10")
    kin = Kinematics(model)
    with pytest.raises(InputError, match="shape"):
        kin.body_transforms(np.zeros((2, 3)))
    q = np.zeros((2, len(model.coordinates)))
    q[1, 4] = np.nan
    with pytest.raises(InputError, match="frame 1, coordinate 'knee_angle_r'"):
        kin.body_transforms(q)
