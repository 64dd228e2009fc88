"""Tests of musclesolve.model.paths: lengths, speeds, moment arms against OpenSim 4.6."""

from __future__ import annotations

import dataclasses
import warnings

import casadi as ca
import numpy as np
import pandas as pd
import pytest

from musclesolve.errors import InputError, MuscleSolveWarning
from musclesolve.io.osim import read_osim
from musclesolve.model import ConditionalPathPoint, CoordinateCoupler, PathGeometry
from musclesolve.model.functions import LinearFunction
from tests.conftest import shared_path

# Issue 4's bars: lengths within 1e-7 m, moment arms within 1e-6 m (and exactly 0 where
# OpenSim's file has no column, to 1e-12), lengthening speeds within 1e-4 m/s.
LEN_TOL = 1e-7
MA_TOL = 1e-6
ZERO_TOL = 1e-12
SPEED_TOL = 1e-4


def _ref(case, name):
    return pd.read_csv(shared_path("reference", "opensim-4.6", case, name))


@pytest.fixture(scope="module", params=["g10", "g2392"])
def evaluated(request):
    case = request.param
    model = read_osim(shared_path("reference", "opensim-4.6", case, "model.osim"))
    names = list(model.coordinate_names)
    q = _ref(case, "state_q.csv")[names].to_numpy()
    u = _ref(case, "state_u.csv")[names].to_numpy()
    geo = PathGeometry(model)
    return case, model, geo, q, u, geo.evaluate(q, u)


@pytest.mark.shared
def test_lengths_and_speeds_match_opensim(evaluated):
    case, model, geo, q, _, (L, V, _) = evaluated
    mus = list(model.muscle_names)
    assert np.abs(L - _ref(case, "mtu_length_m.csv")[mus].to_numpy()).max() < LEN_TOL
    assert np.abs(V - _ref(case, "mtu_lengthening_speed_mps.csv")[mus].to_numpy()).max() < SPEED_TOL
    np.testing.assert_array_equal(geo.lengths(q), L)


@pytest.mark.shared
def test_moment_arms_match_opensim_for_every_pair(evaluated):
    case, model, geo, q, _, (_, _, R) = evaluated
    ref = _ref(case, "moment_arms_m.csv")
    cols = set(ref.columns[1:])
    n_pairs = 0
    for i, c in enumerate(model.coordinate_names):
        for j, m in enumerate(model.muscle_names):
            key = f"{m}@{c}"
            if key in cols:
                assert np.abs(R[:, i, j] - ref[key].to_numpy()).max() < MA_TOL, key
                n_pairs += 1
            else:
                assert np.abs(R[:, i, j]).max() < ZERO_TOL, key
    assert n_pairs == len(cols)
    np.testing.assert_array_equal(geo.moment_arms(q), R)


@pytest.mark.shared
def test_speed_is_moment_arms_times_speeds(evaluated):
    # dL/dt = −Σ_j r_j·u_j without couplers (the case README's own check, 7e-16 there).
    _, _, _, _, u, (_, V, R) = evaluated
    np.testing.assert_allclose(V, -np.einsum("fcm,fc->fm", R, u), atol=1e-14)


@pytest.mark.shared
def test_coupled_coordinate_gives_total_derivative():
    # Make knee_angle_r = 0.5·hip_flexion_r + 0.1 with a coupler: the hip moment arm must be
    # the total derivative −dL/dq_hip along the constraint; the knee row becomes zero.
    base = read_osim(shared_path("reference", "opensim-4.6", "g10", "model.osim"))
    coupler = CoordinateCoupler("c", "knee_angle_r", ("hip_flexion_r",), LinearFunction(0.5, 0.1))
    model = dataclasses.replace(base, couplers=(coupler,))
    assert "knee_angle_r" not in model.independent_coordinate_names
    geo = PathGeometry(model)
    q = _ref("g10", "state_q.csv")[list(model.coordinate_names)].to_numpy()[::10].copy()
    ih, ik = model.coordinate_index("hip_flexion_r"), model.coordinate_index("knee_angle_r")
    q[:, ik] = 0.5 * q[:, ih] + 0.1
    R = geo.moment_arms(q)
    h = 1e-6  # central differences along the coupler: truncation ~1e-12, round-off ~1e-10 m
    qp, qm = q.copy(), q.copy()
    qp[:, ih] += h
    qp[:, ik] += 0.5 * h
    qm[:, ih] -= h
    qm[:, ik] -= 0.5 * h
    fd = -(geo.lengths(qp) - geo.lengths(qm)) / (2 * h)
    np.testing.assert_allclose(R[:, ih, :], fd, atol=1e-8)
    assert np.abs(R[:, ik, :]).max() == 0.0
    # and it differs from the partial derivative (the coupling matters for these muscles)
    Rp = PathGeometry(base).moment_arms(q)
    assert np.abs(Rp[:, ih, :] - R[:, ih, :]).max() > 1e-3


@pytest.mark.shared
def test_conditional_point_boundary_includes_opensim_tolerance():
    # rect_fem_r-P2 is active for knee_angle_r in [−2.61799, −1.45997] widened by 1e-5.
    model = read_osim(shared_path("reference", "opensim-4.6", "g10", "model.osim"))
    geo = PathGeometry(model, muscles=("rect_fem_r",))
    kin = geo.kinematics
    mus = model.muscles[model.muscle_names.index("rect_fem_r")]
    p1, p2, p3 = mus.path.points
    assert isinstance(p2, ConditionalPathPoint)
    ik = model.coordinate_index("knee_angle_r")
    hi = p2.range[1]
    q = np.tile(model.default_q(), (2, 1))
    q[:, ik] = [hi + 0.9e-5, hi + 1.1e-5]
    R, p = kin.body_transforms(q)

    def ground(pt, f):
        k = model.body_index(pt.body)
        if hasattr(pt, "location"):
            loc = pt.location
        else:
            loc = np.array([fn.f(q[f, ik]) for fn in pt.functions])
        return R[f, k] @ loc + p[f, k]

    L = geo.lengths(q)[:, 0]
    with_p2 = np.linalg.norm(ground(p2, 0) - ground(p1, 0)) + np.linalg.norm(
        ground(p3, 0) - ground(p2, 0)
    )
    without = np.linalg.norm(ground(p3, 1) - ground(p1, 1))
    assert abs(L[0] - with_p2) < 1e-14
    assert abs(L[1] - without) < 1e-14


@pytest.mark.shared
def test_wrapped_model_is_computed_and_wrapping_can_be_ignored_or_hooked():
    """Issue 10 removed the ModelError for wrapped paths (arm26: cylinders and ellipsoids);
    ignoring the wrapping stays an explicit option with a warning, and a hook still works."""
    model = read_osim(shared_path("reference", "opensim-4.6", "arm26", "model.osim"))
    q = _ref("arm26", "state_q.csv")[list(model.coordinate_names)].to_numpy()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        wrapped = PathGeometry(model)
    with pytest.warns(MuscleSolveWarning, match=r"wrapping ignored.*TRIlong \(wrap objects: "):
        straight = PathGeometry(model, ignore_wrapping=True)
    seen = []

    def hook(wo, p1, p2):
        seen.append(wo.name)
        return ca.norm_2(p2 - p1)  # distance is frame-independent: equals the straight line

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        hooked = PathGeometry(model, wrap_segment=hook)
    np.testing.assert_allclose(hooked.lengths(q), straight.lengths(q), atol=1e-15)
    assert {"TRI", "BIClonghh"} <= set(seen)  # the first PathWrap covering a segment
    # wrapping lengthens the wrapped muscles where it is active (by more than 1 mm somewhere)
    diff = wrapped.lengths(q) - straight.lengths(q)
    assert diff.min() > -1e-15 and diff.max() > 1e-3
    with pytest.raises(InputError, match="moment_arm_method"):
        PathGeometry(model, moment_arm_method="fd")
