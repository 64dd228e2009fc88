"""rlu-run (RajagopalLaiUhlrich2023, 80 muscles, 44 wrap cylinders) against OpenSim 4.6.

38 wrapped paths have one cylinder (computed as one CasADi expression), 4 (the gastrocnemii)
two (OpenSim's passes and axial tangency iteration, numpy with the compiled kernel). Lengths,
OpenSim's speeds and ``computeMomentArm`` (``moment_arm_method="opensim"``), and −dL/dq
(``"exact"``) against the central differences of ``moment_arms_fd_m.csv``.

The two-cylinder gastrocnemius paths depend on an OpenSim quirk that is reproduced: a
``PathWrapPoint``'s location in ground is cached the first time it is asked for during
``applyWrapObjects`` and not updated when a later pass moves the tangent point, so OpenSim's
length, speed and moment arms use earlier-pass tangent points for the straight parts (up to
6.3 mm of length when it was not reproduced).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from musclesolve.io.osim import read_osim
from musclesolve.model import PathGeometry
from tests.conftest import shared_path

pytestmark = pytest.mark.shared


def _ref(name: str) -> pd.DataFrame:
    return pd.read_csv(shared_path("reference", "opensim-4.6", "rlu-run", name))


@pytest.fixture(scope="module")
def rlu():
    model = read_osim(shared_path("reference", "opensim-4.6", "rlu-run", "model.osim"))
    names = list(model.coordinate_names)
    q = _ref("state_q.csv")[names].to_numpy()
    u = _ref("state_u.csv")[names].to_numpy()
    exact = PathGeometry(model)
    opensim = PathGeometry(model, moment_arm_method="opensim")
    return model, q, u, exact, exact.evaluate(q, u), opensim.evaluate(q, u)


GASTROCNEMII = ("gaslat_r", "gasmed_r", "gaslat_l", "gasmed_l")  # two wrap cylinders each


def _pair_errors(model, R, ref, skip=()) -> dict[str, float]:
    """max |R − ref| per column of ``ref`` (muscles in ``skip`` left out)."""
    out = {}
    cols = set(ref.columns[1:])
    for i, c in enumerate(model.coordinate_names):
        for j, m in enumerate(model.muscle_names):
            key = f"{m}@{c}"
            if m in skip:
                continue
            if key in cols:
                out[key] = float(np.abs(R[:, i, j] - ref[key].to_numpy()).max())
    return out


def _others(model) -> list[int]:
    return [j for j, m in enumerate(model.muscle_names) if m not in GASTROCNEMII]


def test_rlu_lengths_match_opensim(rlu):
    model, q, _, exact, (L, _, _), (Lo, _, _) = rlu
    ref = _ref("mtu_length_m.csv")[list(model.muscle_names)].to_numpy()
    k = _others(model)
    # OpenSim's own algorithms, the same operations: round-off (measured 2e-16 m, all 80
    # muscles 7e-16 m); 1e-9 m is the bar
    assert np.abs(L - ref).max() < 1e-9
    # the same lengths from the two methods' functions (CasADi orders the operations of the
    # two graphs differently: round-off, 3e-16 m measured)
    np.testing.assert_allclose(L, Lo, rtol=0, atol=1e-14)
    assert exact.wrapping_active(q)[:, k].any(axis=0).sum() >= 30  # guard: wraps exercised


def test_rlu_two_cylinder_paths_match_opensim(rlu):
    """The gastrocnemii (two cylinders each): lengths, OpenSim's speeds and computeMomentArm,
    and −dL/dq, with OpenSim's cached tangent points (measured 7e-16 m, 9e-15 m/s, 8e-15 m;
    −dL/dq against the central differences 5e-10 m). Bars as for the other muscles."""
    model, q, _, exact, (L, _, R), (_, Vo, Ro) = rlu
    g = [model.muscle_names.index(m) for m in GASTROCNEMII]
    ref = _ref("mtu_length_m.csv")[list(model.muscle_names)].to_numpy()
    assert np.abs(L - ref)[:, g].max() < 1e-9
    vref = _ref("mtu_lengthening_speed_mps.csv")[list(model.muscle_names)].to_numpy()
    assert np.abs(Vo - vref)[:, g].max() < 1e-9
    others = tuple(m for m in model.muscle_names if m not in GASTROCNEMII)
    err = _pair_errors(model, Ro, _ref("moment_arms_m.csv"), skip=others)
    # the reference has pelvis and hip columns for them (README: computeMomentArm's unit
    # tension along directions between cached locations is not balanced on the leg)
    assert sum(k.endswith("@hip_flexion_r") for k in err) == 2
    assert max(err.values()) < 1e-9, sorted(err.items(), key=lambda kv: -kv[1])[:5]
    err = _pair_errors(model, R, _ref("moment_arms_fd_m.csv"), skip=others)
    assert max(err.values()) < 1e-8, sorted(err.items(), key=lambda kv: -kv[1])[:5]
    # guard: the cached ground locations matter here (measured up to 5.6 mm from the tangent
    # points where the forces act), and are the tangent points themselves on every other path
    cps = exact.current_paths(q)
    assert max(np.abs(cps[m].ground - cps[m].points).max() for m in GASTROCNEMII) > 1e-3
    assert max(np.abs(cp.ground - cp.points).max() for m, cp in cps.items() if m in others) == 0


def test_rlu_opensim_method_reproduces_compute_moment_arm_and_speeds(rlu):
    model, _, _, _, _, (_, Vo, Ro) = rlu
    err = _pair_errors(model, Ro, _ref("moment_arms_m.csv"))
    # computeMomentArm = the generalized force of a unit tension through the current path
    # points: the same chain rule, round-off (1e-9 m bar)
    assert max(err.values()) < 1e-9, sorted(err.items(), key=lambda kv: -kv[1])[:5]
    vref = _ref("mtu_lengthening_speed_mps.csv")[list(model.muscle_names)].to_numpy()
    assert np.abs(Vo - vref).max() < 1e-9


def test_rlu_exact_moment_arms_match_central_differences(rlu):
    model, _, _, _, (_, _, R), (_, _, Ro) = rlu
    err = _pair_errors(model, R, _ref("moment_arms_fd_m.csv"))
    # the reference is a central difference with h = 1e-6: truncation h²·L'''/6 and round-off
    # 1e-16 m / 1e-6 ≈ 1e-10; 1e-8 m still fails on any missing term (computeMomentArm differs
    # from −dL/dq by up to 0.0139 m on the gastrocnemii, README)
    assert max(err.values()) < 1e-8, sorted(err.items(), key=lambda kv: -kv[1])[:5]
    # guard: the two methods really differ on single-cylinder paths (README: 127 columns of
    # computeMomentArm are more than 1e-6 m from −dL/dq)
    fd = _ref("moment_arms_fd_m.csv")
    diff = _pair_errors(model, R - Ro, fd.assign(**{c: 0.0 for c in fd.columns[1:]}))
    assert max(diff.values()) > 1e-4


def test_rlu_geometry_runs_on_the_tape_beside_the_numeric_wrapping(rlu, monkeypatch):
    """The suite compiles the tape interpreter (conftest), as a user's first run does: the
    geometry function (145 000 instructions) is then on the tape, evaluated on a second thread
    while the numeric wrapping runs; the same numbers as one after the other, bit for bit."""
    from musclesolve.model import paths
    from musclesolve.model.tape import TapeFunction

    _, q, u, exact, (L, V, R), _ = rlu
    if not isinstance(exact.geometry_function, TapeFunction):
        pytest.skip("no C compiler: the geometry runs in CasADi's virtual machine")
    if not paths._overlap(exact.geometry_function):
        pytest.skip("one CPU: the geometry is evaluated after the wrapping, not beside it")
    monkeypatch.setattr(paths, "_overlap", lambda f: False)
    L1, V1, R1 = exact.evaluate(q, u)
    for a, b in ((L, L1), (V, V1), (R, R1)):
        assert np.array_equal(a, b)
