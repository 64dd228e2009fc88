"""Passive model forces against OpenSim 4.6 (issue #15, "other model forces"): rlu-run's model
with a CoordinateLimitForce (knee_angle_r), a Ligament across the right knee, a
SpringGeneralizedForce (hip_flexion_l), an ExpressionBasedCoordinateForce (ankle_angle_r) and a
BushingForce across the left knee; OpenSim's ID, SO and JointReaction on the rlu-run trial with
that model (tests/data/opensim-4.6-forces, written by tools/make_forces_reference.py; its setups
read the shared rlu-run inputs through ../shared).

Bars (issue #15): ID ≤ 1e-6 N·m (as the plain rlu-run ID); SO activations within 0.01 and
forces within 15 N of OpenSim's, Σ control² no higher than OpenSim's (× (1 + 1e-6)) on ≥ 90 %
of frames, every frame optimal; joint reactions within 1 % of each column's peak.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from musclesolve.io import read_storage
from musclesolve.trial.run import read_any_setup, run
from tests.conftest import shared_path

pytestmark = pytest.mark.shared

DATA = Path(__file__).parent / "data" / "opensim-4.6-forces"
TIGHT = Path(__file__).parent / "data" / "opensim-4.6-tight"
PLAIN = ("reference", "opensim-4.6", "rlu-run")
FORCES = ("knee_r_limit", "hip_l_spring", "ankle_r_expr", "knee_lig_r", "knee_l_bushing")


@pytest.fixture(scope="module")
def model():
    from musclesolve.io.osim import read_osim

    shared_path(*PLAIN, "motion.mot")  # the setups read the shared inputs
    return read_osim(DATA / "model.osim")


def _states(model, name: str = "so_states.sto"):
    st = read_storage(DATA / name)

    def cols(kind: str) -> np.ndarray:
        labels = [
            next(x for x in st.labels if x.endswith(f"/{c}/{kind}")) for c in model.coordinate_names
        ]
        return st.columns(labels)

    return st.time, cols("value"), cols("speed")


def test_model_reads_every_added_force(model):
    assert tuple(f.name for f in model.forces) == FORCES
    assert [type(f).__name__ for f in model.forces] == [
        "CoordinateLimitForce",
        "SpringGeneralizedForce",
        "ExpressionBasedCoordinateForce",
        "Ligament",
        "BushingForce",
    ]


def test_each_force_matches_opensims_record_values(model):
    """At OpenSim's SO states, every force's value as OpenSim reports it (getRecordValues,
    passive_forces.csv): coordinate forces [N·m], ligament tension [N] and length [m], the
    bushing's force and torque on each body (in ground, torque about the body origin), and
    the CoordinateLimitForce's potential energy [J]. The states and values are printed with
    16–17 digits: 1e-9 of each column's peak is round-off with a wide margin (measured
    ≤ 5.7e-14 of the peak)."""
    from musclesolve.model.dynamics import InverseDynamics
    from musclesolve.model.paths import Muscle, PathGeometry

    _, q, u = _states(model)
    idy = InverseDynamics(model)
    ev = idy.model_force_evaluator().evaluate(q, u)
    ref = pd.read_csv(DATA / "passive_forces.csv")
    worst = []

    def check(label: str, ours: np.ndarray) -> None:
        x = ref[label].to_numpy()
        worst.append((float(np.max(np.abs(ours - x))) / max(float(np.max(np.abs(x))), 1e-9), label))

    check("knee_r_limit|knee_r_limit", ev.values["knee_r_limit"])
    check("hip_l_spring|hip_l_spring_Force", ev.values["hip_l_spring"])
    check("ankle_r_expr|ankle_r_expr", ev.values["ankle_r_expr"])
    check("knee_lig_r|knee_lig_r", ev.values["knee_lig_r"])
    lig = model.forces[3]
    shadow = dataclasses.replace(model, muscles=(Muscle(lig.name, "Ligament", {}, lig.path),))
    check("knee_lig_r|length", PathGeometry(shadow).lengths(q)[:, 0])
    _, _, _, origins = idy.load_jacobians(q, bodies=("femur_l", "tibia_l"), transforms=True)
    k = {b: ev.body_names.index(b) for b in ("femur_l", "tibia_l")}
    for j, (body, frame) in enumerate((("femur_l", "femur_l"), ("tibia_l", "tibia_l"))):
        F = ev.force[:, k[body]]
        T = ev.moment[:, k[body]] - np.cross(origins[:, j], F)
        for i, ax in enumerate("XYZ"):
            check(f"knee_l_bushing|knee_l_bushing.{frame}_offset.force.{ax}", F[:, i])
            check(f"knee_l_bushing|knee_l_bushing.{frame}_offset.torque.{ax}", T[:, i])
    # the record values as the force file writes them (ModelForceLoads.records), the
    # CoordinateLimitForce's PotentialEnergy included (measured ≤ 5.7e-14 of the peak)
    from musclesolve.model.forces import opensim_record_labels

    for f in model.forces:
        for k, label in enumerate(opensim_record_labels(f)):
            check(f"{f.name}|{label}", ev.records[f.name][:, k])
    assert np.max(np.abs(ref["knee_r_limit|PotentialEnergy"])) > 1.0  # the limit is reached
    worst.sort(reverse=True)
    assert worst[0][0] <= 1e-9, worst[:3]
    # the ligament is taut in part of the trial, and every force acts
    assert 0 < np.count_nonzero(ev.values["knee_lig_r"]) < len(q)


# --------------------------------------------------------------------------- inverse dynamics
@pytest.mark.parametrize(
    ("setup", "sto"),
    [
        ("setup_id.xml", "inverse_dynamics.sto"),
        ("setup_id_lowpass15.xml", "inverse_dynamics_lowpass15.sto"),
    ],
)
def test_id_with_passive_forces_matches_opensim(setup, sto, tmp_path):
    """OpenSim's InverseDynamicsTool applies every enabled force (forces_to_exclude: Muscles):
    the passive forces change the ID by up to 45 N·m (knee_angle_r) from the plain rlu-run
    case; ours matches OpenSim's to 1e-6 N·m (measured 5.3e-9 / 5.7e-9, peak |ID| ≈ 2200)."""
    run(DATA / setup, output_dir=tmp_path)
    (written,) = tmp_path.iterdir()
    out = read_storage(written)
    expect = read_storage(DATA / sto)
    assert out.labels == expect.labels
    assert np.max(np.abs(out.time - expect.time)) == 0.0
    assert np.max(np.abs(out.data - expect.data)) <= 1e-6
    plain = read_storage(shared_path(*PLAIN, sto))
    assert np.max(np.abs(plain.data - expect.data)) > 10.0  # the forces matter here


def test_id_forces_to_exclude_by_name(tmp_path):
    """forces_to_exclude naming the passive forces (DynamicsTool::disableModelForces) gives the
    plain model's ID (OpenSim's rlu-run file, ≤ 1e-6 N·m); an unknown name is warned about."""
    from musclesolve.errors import MuscleSolveWarning
    from musclesolve.trial.inverse_dynamics import run_id_setup

    text = (DATA / "setup_id.xml").read_text()
    text = text.replace("../../../../shared", str(shared_path().resolve()))
    text = text.replace("<model_file>model.osim", f"<model_file>{DATA / 'model.osim'}")
    excl = text.replace(
        "<forces_to_exclude> Muscles</forces_to_exclude>",
        "<forces_to_exclude> Muscles " + " ".join(FORCES) + "</forces_to_exclude>",
    )
    assert excl != text
    (tmp_path / "excl.xml").write_text(excl)
    res = run_id_setup(tmp_path / "excl.xml", write=False)
    plain = read_storage(shared_path(*PLAIN, "inverse_dynamics.sto"))
    assert np.max(np.abs(res.generalized_forces - plain.data)) <= 1e-6
    (tmp_path / "group.xml").write_text(
        text.replace(
            "<forces_to_exclude> Muscles</forces_to_exclude>",
            "<forces_to_exclude> Muscles knee_r_limit ligaments</forces_to_exclude>",
        )
    )
    with pytest.warns(MuscleSolveWarning, match=r"'ligaments'.*hip_l_spring, ankle_r_expr"):
        run_id_setup(tmp_path / "group.xml", write=False)


# --------------------------------------------------------------------------- static optimisation
@pytest.fixture(scope="module")
def so(model):
    from musclesolve.staticopt import solve
    from musclesolve.trial.setup import make_criterion
    from musclesolve.trial.static_optimization import (
        _setup_actuators,
        build_model_problem,
        trial_kinematics,
    )

    setup = read_any_setup(DATA / "setup_so.xml")
    kin = trial_kinematics(
        model, setup.coordinates, lowpass_hz=setup.lowpass_hz, time_range=setup.time_range
    )
    prob, data = build_model_problem(
        model,
        kin,
        external_loads=setup.external_loads,
        actuators=_setup_actuators(setup, model),
        muscle_mode=setup.muscle_mode,
        moment_arm_method=setup.moment_arm_method,
    )
    sol = solve(prob, make_criterion(setup.criterion), setup.solver)
    ra = read_storage(DATA / "so_activation.sto")
    rf = read_storage(DATA / "so_force.sto")
    return prob, sol, ra, rf, (setup, kin, data)


def _cost(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.sum(a**2, axis=1) + np.sum(x**2, axis=1)


def test_so_balances_the_passive_forces_as_opensim(so):
    """OpenSim's SO solution satisfies our problem's constraints to 6.8e-4 N·m (median 3.7e-7;
    the plain rlu-run case: 6.6e-4, the AnalyzeTool's assembly): the net moments the muscles
    must produce are OpenSim's, passive forces included. 2e-3 N·m as in tests/test_rlu_run.py.
    Without the passive forces the same check is off by tens of N·m."""
    prob, _sol, ra, _rf, _ = so
    a = ra.columns(prob.muscle_names)
    x = ra.columns(prob.actuator_names)
    produced = np.einsum("fdm,fm->fd", prob.moment_arms, a * prob.strength) + np.einsum(
        "fdk,fk->fd", prob.actuator_matrix, x * prob.actuator_optimal_force
    )
    assert np.max(np.abs(produced - prob.moments)) <= 2e-3
    assert np.median(np.abs(produced - prob.moments)) <= 1e-6


def test_so_matches_opensim(so):
    """Activations within 0.01 (measured 0.0064), every frame optimal, Σ control² ≤ OpenSim's
    × (1 + 1e-6) on ≥ 90 % of frames (measured 98.6 %)."""
    prob, sol, ra, rf, _ = so
    assert sol.all_optimal
    assert np.max(np.abs(sol.activations - ra.columns(prob.muscle_names))) <= 0.01
    assert np.max(np.abs(sol.actuator_controls - ra.columns(prob.actuator_names))) <= 0.01
    assert np.max(np.abs(sol.actuator_forces - rf.columns(prob.actuator_names))) <= 15.0
    ours = _cost(sol.activations, sol.actuator_controls)
    theirs = _cost(ra.columns(prob.muscle_names), ra.columns(prob.actuator_names))
    assert np.mean(ours <= theirs * (1 + 1e-6)) >= 0.9


@pytest.mark.xfail(
    strict=True,
    reason="soleus_r differs by 19.2 N at frame 10 (t = 0.93 s; next: gasmed_r 13.4 N), where "
    "our Σ control² is 2.4e-6 (relative) below OpenSim's with the same constraints (OpenSim's "
    "solution satisfies ours to 6.8e-4 N·m): IPOPT's 1e-4 stop, along the flat soleus/"
    "gastrocnemius/tibialis-posterior direction of the ankle; against OpenSim's SO at 1e-5 "
    "every force is within 15 N (test_so_muscle_forces_within_15_N_of_opensim_at_1e_5)",
)
def test_so_muscle_forces_within_15_N(so):
    prob, sol, ra, rf, _ = so
    d = np.abs(sol.forces - rf.columns(prob.muscle_names))
    f = int(np.unravel_index(d.argmax(), d.shape)[0])
    ours = _cost(sol.activations, sol.actuator_controls)
    theirs = _cost(ra.columns(prob.muscle_names), ra.columns(prob.actuator_names))
    assert ours[f] <= theirs[f]  # where they differ most, ours is the better optimum
    assert np.max(d) <= 15.0


def test_so_muscle_forces_within_15_N_of_opensim_at_1e_5(so):
    """Which answer is the minimum where the two differ by 19 N: OpenSim's SO of the same
    setup re-run at IPOPT tolerance 1e-5 (tests/data/opensim-4.6-tight/rlu-forces, converged
    on all 72 frames; made by tools/make_tight_reference.py) moves to ours — every muscle force
    within the issue's 15 N (measured 2.9 N, vaslat_l; soleus_r at t = 0.93 s was 19.2 N at
    1e-4), activations within 0.01 (measured 0.0022). The two objectives then agree to
    ~4e-7 relative, below what OpenSim's 6.8e-4 N·m constraint residual can move, so no
    ordering of the objectives is asserted here (the 1e-4 comparison is
    test_so_matches_opensim)."""
    prob, sol, _ra, _rf, _ = so
    tight = TIGHT / "rlu-forces"
    ra, rf = read_storage(tight / "so_activation.sto"), read_storage(tight / "so_force.sto")
    assert np.max(np.abs(sol.forces - rf.columns(prob.muscle_names))) <= 15.0
    assert np.max(np.abs(sol.activations - ra.columns(prob.muscle_names))) <= 0.01


def test_so_force_file_columns_and_passive_records(so, model):
    """The SO force file (:attr:`TrialResults.force_file`, what ``musclesolve run`` writes as
    ``<name>_StaticOptimization_force.sto``) has OpenSim's 148 columns in its order: the
    model's muscles and actuators, the five passive forces' 17 record columns (knee_r_limit,
    PotentialEnergy, hip_l_spring_Force, ankle_r_expr, knee_lig_r, the bushing's 12), the
    force-set file's actuators, the external loads. The passive columns depend on q and u
    only: within 1e-5 of each column's peak (measured 2.3e-6, the ligament: the trial's
    coordinate processing, not OpenSim's states — at those states they agree to 5.7e-14,
    test_each_force_matches_opensims_record_values); the actuator columns keep the bars of
    test_so_matches_opensim (15 N on the non-muscle actuators, the muscles' xfail)."""
    from musclesolve.io.osim import force_order
    from musclesolve.model.dynamics import InverseDynamics
    from musclesolve.model.forces import opensim_record_labels
    from musclesolve.trial.inverse_dynamics import body_loads
    from musclesolve.trial.results import TrialResults
    from musclesolve.trial.static_optimization import external_load_table, model_force_records

    prob, sol, _ra, rf, (setup, _kin, data) = so
    idy = InverseDynamics(model)
    loads = body_loads(model, setup.external_loads_document(), data.time)
    res = TrialResults(
        name="so",
        time=data.time,
        solution=sol,
        moments=data.moments,
        external_loads=external_load_table(model, loads, data.q, idy.kin, data.time),
        model_forces=model_force_records(model, idy, data),
        force_order=force_order(DATA / "model.osim"),
    )
    ff = res.force_file
    assert list(ff.columns) == list(rf.labels) and len(rf.labels) == 148
    records = [c for f in model.forces for c in opensim_record_labels(f)]
    assert len(records) == 17
    x, y = ff[records].to_numpy(), rf.columns(records)
    rel = np.abs(x - y).max(axis=0) / np.abs(y).max(axis=0)
    assert rel.max() <= 1e-5, sorted(zip(rel, records, strict=True))[-3:]
    acts = list(prob.actuator_names)
    assert np.max(np.abs(ff[acts].to_numpy() - rf.columns(acts))) <= 15.0


# --------------------------------------------------------------------------- joint reactions
def _column_errors(ours, ref) -> list[tuple[float, str, float]]:
    out = []
    for lab in ref.labels:
        x = ref.column(lab)
        err = float(np.max(np.abs(ours.column(lab) - x)))
        out.append((err / max(float(np.max(np.abs(x))), 1e-6), lab, err))
    return sorted(out, reverse=True)


def test_setup_jr_with_passive_forces_matches_opensim(tmp_path):
    """``musclesolve run setup_jr.xml`` (forces file: OpenSim's SO forces): the ligament's path
    forces, the bushing's loads on femur and tibia and the coordinate forces in the forward
    dynamics and the reactions — every column of both analyses within 1 % of its peak
    (measured 2.6e-5 of the peak at worst, mtp_l mz in ground, 8.8e-5 N·m — as in the
    plain rlu-run case)."""
    run(DATA / "setup_jr.xml", output_dir=tmp_path)
    for analysis in ("child", "ground"):
        ours = read_storage(tmp_path / f"joint_reaction_{analysis}_ReactionLoads.sto")
        ref = read_storage(DATA / f"joint_reaction_{analysis}.sto")
        assert list(ours.labels) == list(ref.labels)
        worst = _column_errors(ours, ref)
        assert worst[0][0] <= 0.01, worst[:3]
        plain = read_storage(shared_path(*PLAIN, f"joint_reaction_{analysis}.sto"))
        assert (
            max(float(np.max(np.abs(ref.column(c) - plain.column(c)))) for c in ref.labels) > 100.0
        )  # the model differs: the reactions do


def test_jr_at_opensims_states_with_so_force_file(model):
    """The analysis at OpenSim's states with SO's own force file, whose passive-force record
    columns (knee_r_limit, PotentialEnergy, …, knee_l_bushing.*) are recognised and left out:
    every column within 1e-4 of its peak (as tests/test_joint_reaction_opensim.py at OpenSim's
    states; measured ≤ 5.5e-12 N·m absolute, at the round-off-zero ground_pelvis columns'
    1e-6 floor)."""
    from musclesolve.contact import JointReactionAnalysis, forces_from_file
    from musclesolve.io.external_loads import read_external_loads
    from musclesolve.io.osim import jointset_order, read_force_set
    from musclesolve.trial.inverse_dynamics import body_loads

    t, q, u = _states(model)
    ana = JointReactionAnalysis(
        model,
        read_force_set(shared_path(*PLAIN, "reserve_actuators.xml")),
        joint_order=jointset_order(DATA / "model.osim"),
    )
    ext = shared_path(*PLAIN, "external_loads.xml")
    known = (*model.muscle_names, *(a.name for a in ana.actuators))
    forces = forces_from_file(DATA / "so_force.sto", known, read_external_loads(ext), model.forces)
    loads = body_loads(model, ext, t)
    for frame in ("child", "ground"):
        r = ana.compute(
            q, u, forces, time=t, external_loads=loads, joints=list(ana.joint_order),
            on="child", in_frame=frame,
        )  # fmt: skip
        ref = read_storage(DATA / f"joint_reaction_{frame}.sto")
        worst = _column_errors(r, ref)
        assert worst[0][0] <= 1e-4, worst[:3]
    from musclesolve.errors import InputError

    with pytest.raises(InputError, match="knee_r_limit"):
        forces_from_file(DATA / "so_force.sto", known, read_external_loads(ext))
