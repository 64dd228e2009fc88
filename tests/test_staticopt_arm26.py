"""arm26 static optimisation (wrapped muscle paths) against OpenSim 4.6 and the tutorial.

The whole chain is ours: read_osim → Kinematics → PathGeometry (wrapping) → muscle_strength →
InverseDynamics → StaticOptimizationProblem → solve. OpenSim's SO uses the generalized forces of
a unit muscle tension from the current path points (its MomentArmSolver kind), which for wrapped
paths is ``moment_arm_method="opensim"``; the exact −∂L/∂q differs by up to 2.6e-4 m here.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from musclesolve.io.osim import read_osim
from musclesolve.io.storage import read_storage
from musclesolve.model import PathGeometry
from musclesolve.model.dynamics import InverseDynamics
from musclesolve.muscles.strength import muscle_strength
from musclesolve.staticopt import StaticOptimizationProblem, solve
from tests.conftest import shared_path

pytestmark = pytest.mark.shared
# OpenSim's own arm26 StaticOptimization test (testStaticOptimization, Thelen2003Muscle):
# activations ±0.025, forces ±4 N
ACT_TOL = 0.025
FORCE_TOL = 4.0


def _ref(name: str):
    return shared_path("reference", "opensim-4.6", "arm26", name)


@pytest.fixture(scope="module")
def arm26():
    model = read_osim(_ref("model.osim"))
    names, mus = list(model.coordinate_names), list(model.muscle_names)
    q = pd.read_csv(_ref("state_q.csv"))[names].to_numpy()
    u = pd.read_csv(_ref("state_u.csv"))[names].to_numpy()
    # SO's target accelerations: OpenSim's solution reproduces the ID tool's moments
    # (inverse_dynamics.sto) to 1.9e-6 N·m, i.e. its udot are the ID tool's (the second
    # derivative of the quintic GCV spline through the filtered q; id_kinematics_q/u equal
    # state_q/u to 1e-15). A GCV spline fitted through the unpadded u differs by 2.5e-3 rad/s².
    udot = pd.read_csv(_ref("id_kinematics_udot.csv"))[names].to_numpy()
    tau = InverseDynamics(model).generalized_forces(q, u, udot)
    geo = {m: PathGeometry(model, moment_arm_method=m) for m in ("exact", "opensim")}
    return model, names, mus, q, u, tau, {m: g.evaluate(q, u) for m, g in geo.items()}


def _solve(arm26, method: str, physiology: bool):
    model, names, mus, _, _, tau, geom = arm26
    L, V, R = geom[method]
    params = [m.parameters for m in model.muscles]
    if physiology:  # activation × calcInextensibleTendonActiveFiberForce (rigid tendon, no fpe)
        strength = muscle_strength("rigid_tendon", params, L, V).strength
    else:  # activation × max isometric force
        strength = np.broadcast_to([p.max_isometric_force for p in params], L.shape)
    # Thelen2003Muscle's minimum activation 0.01 is SO's lower bound (OpenSim's outputs >= 0.01)
    p = StaticOptimizationProblem.create(
        R, tau, strength, activation_bounds=(0.01, 1.0), dof_names=names, muscle_names=mus
    )
    return p, solve(p), strength


def test_strength_matches_opensim(arm26):
    """With OpenSim's lengthening speeds (tangent points fixed), the rigid-tendon strength is
    OpenSim's calcInextensibleTendonActiveFiberForce."""
    _, _, mus, _, _, _, _ = arm26
    _, _, strength = _solve(arm26, "opensim", True)
    ref = pd.read_csv(_ref("so_optimal_force_N.csv"))[mus].to_numpy()
    # OpenSim inverts Thelen's f-v by Newton iteration to 1e-6 (README): measured 5.9e-11 rel
    assert np.abs(strength / ref - 1.0).max() < 1e-6


@pytest.mark.parametrize("physiology", [True, False], ids=["physiology", "no-physiology"])
@pytest.mark.parametrize("method", ["opensim", "exact"])
def test_static_optimisation_matches_opensim(arm26, method, physiology):
    _model, _names, mus, _, _, tau, geom = arm26
    _p, sol, _ = _solve(arm26, method, physiology)
    assert np.all(sol.status == "optimal")
    tag = "true" if physiology else "false"
    a_ref = read_storage(_ref(f"so_physiology_{tag}_activation.sto")).columns(mus)
    f_ref = read_storage(_ref(f"so_physiology_{tag}_force.sto")).columns(mus)
    da = np.abs(sol.activations - a_ref).max(axis=0)
    df = np.abs(sol.forces - f_ref).max(axis=0)
    # measured (max over frames, per muscle TRIlong TRIlat TRImed BIClong BICshort BRA):
    #   opensim, physiology: act 5.0e-5 1.8e-3 2.6e-3 1.1e-3 4.4e-3 2.3e-3; F <= 2.2 N
    #   exact,   physiology: act 5.0e-5 3.4e-3 3.3e-3 3.7e-3 4.3e-3 2.3e-3; F <= 2.2 N
    assert da.max() < ACT_TOL, da
    assert df.max() < FORCE_TOL, df
    if method == "opensim":
        # OpenSim's forces satisfy our moment equations (OpenSim's constraint violation and
        # the 8-decimal files): measured 1.9e-6 N·m
        _, _, R = geom["opensim"]
        assert np.abs(np.einsum("fdm,fm->fd", R, f_ref) - tau).max() < 1e-5
        # and, OpenSim stopping at optimizer_convergence_criterion 1e-4, our optimum is no
        # worse than its solution: Σ a² within round-off (checked per frame)
        ours = np.sum(sol.activations**2, axis=1)
        theirs = np.sum(a_ref**2, axis=1)
        assert np.all(ours <= theirs + 1e-9)


def test_against_the_tutorial_results_report_only(arm26):
    """The tutorial's stored results come from an older OpenSim (README: up to 0.06 from 4.6)."""
    _, _, mus, _, _, _, _ = arm26
    base = shared_path(
        "data",
        "opensim-models",
        "Tutorials",
        "Computed_Muscle_Control",
        "OutputReference",
        "StaticOptimization",
        "PhysiologicalResults",
        "arm26_StaticOptimization_activation.sto",
    )
    ref = read_storage(base)
    _, sol, _ = _solve(arm26, "opensim", True)
    t = pd.read_csv(_ref("state_q.csv"))["time"].to_numpy()
    a_ref = np.column_stack([np.interp(t, ref.time, ref.column(m)) for m in mus])
    diff = np.abs(sol.activations - a_ref).max()
    # report only: the 4.6 reference differs from these by up to 0.0601 (BIClong)
    print(f"arm26 SO vs tutorial (older OpenSim): max |Δa| = {diff:.4f}")
    assert diff < 0.1
