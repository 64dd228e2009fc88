"""SmoothSphereHalfSpaceForce contacts against OpenSim 4.6 (issue #15, "contact geometry"):
opensim-core's Moco example 2D_gait (4 contact spheres on the floor) with its reference
coordinates (tests/data/opensim-4.6-contact, written by tools/make_contact_reference.py).

Bars (issue #15): ID ≤ 1e-6 N·m, the contact forces per frame ≤ 1e-9 of each column's peak
against OpenSim's record values.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from musclesolve.errors import ModelError
from musclesolve.io import read_storage
from musclesolve.trial.run import run

DATA = Path(__file__).parent / "data" / "opensim-4.6-contact"
CONTACTS = ("contactHeel_r", "contactHeel_l", "contactFront_r", "contactFront_l")


@pytest.fixture(scope="module")
def model():
    from musclesolve.io.osim import read_osim

    return read_osim(DATA / "model.osim")


def test_model_reads_the_contacts_and_their_geometry(model):
    """The four forces, with their ContactSphere (frame calcn_*, location, radius) and the
    floor ContactHalfSpace (ground, orientation (0, 0, −π/2): its x axis points down)."""
    assert tuple(f.name for f in model.forces) == CONTACTS
    assert {type(f).__name__ for f in model.forces} == {"SmoothSphereHalfSpaceForce"}
    heel, front_l = model.forces[0], model.forces[3]
    assert (heel.sphere_body, heel.half_space_body) == ("calcn_r", "ground")
    assert heel.radius == 0.035000000000000003 and front_l.radius == 0.014999999999999999
    np.testing.assert_array_equal(
        front_l.center, [0.17740932296428019, -0.015653763790965898, -0.0052179212636552993]
    )
    np.testing.assert_allclose(heel.R_half_space[:, 0], [0.0, -1.0, 0.0], atol=1e-15)  # cos(π/2)
    assert (heel.stiffness, heel.dissipation, heel.viscous_friction) == (3067776, 2, 0.5)
    assert heel.transition_velocity == 0.20000000000000001
    # not in the file (its <derivative_smoothing> is no 4.6 property): OpenSim's defaults
    assert (heel.constant_contact_force, heel.hertz_smoothing) == (1e-5, 300.0)
    assert len(model.muscles) == 18


def test_contact_forces_match_opensims_record_values(model):
    """At the q, u of contact_forces.csv, each contact's getRecordValues (force and torque
    about the body origin on calcn_* and on the ground, in ground). Printed with 17 digits:
    1e-9 of each column's peak is round-off with a wide margin (measured ≤ 3.7e-13)."""
    from musclesolve.model.dynamics import InverseDynamics
    from musclesolve.model.forces import opensim_record_labels

    ref = pd.read_csv(DATA / "contact_forces.csv")
    q = ref[[f"{c}/value" for c in model.coordinate_names]].to_numpy()
    u = ref[[f"{c}/speed" for c in model.coordinate_names]].to_numpy()
    ev = InverseDynamics(model).model_force_evaluator().evaluate(q, u)
    for f in model.forces:
        x = ref[list(opensim_record_labels(f))].to_numpy()
        peak = np.abs(x).max(axis=0)
        err = np.abs(ev.values[f.name] - x).max(axis=0)
        assert np.all(err <= 1e-9 * peak), (f.name, err / np.where(peak > 0, peak, 1))
    # the trial has the heels and forefeet in contact: up to 1135 N under the right heel
    heel = ref["contactHeel_r.Sphere.force.Y"].to_numpy()
    assert heel.max() > 1000.0 and np.count_nonzero(heel > 10.0) > 30


@pytest.mark.parametrize(
    ("setup", "sto"),
    [
        ("setup_id.xml", "inverse_dynamics.sto"),
        ("setup_id_no_contact.xml", "inverse_dynamics_no_contact.sto"),
    ],
)
def test_id_with_contacts_matches_opensim(setup, sto, tmp_path):
    """OpenSim's InverseDynamicsTool applies the contact forces (forces_to_exclude Muscles;
    no external loads file): ours matches to 1e-6 N·m (measured 5.1e-9, peak |ID| ≈ 1100);
    excluding the four contacts by name removes up to 1137 N (pelvis_ty) from OpenSim's ID,
    and ours follows. Guards the regression where a setup without an external loads file
    dropped every passive force."""
    run(DATA / setup, output_dir=tmp_path)
    (written,) = tmp_path.iterdir()
    out = read_storage(written)
    expect = read_storage(DATA / sto)
    assert out.labels == expect.labels
    assert np.max(np.abs(out.time - expect.time)) == 0.0
    assert np.max(np.abs(out.data - expect.data)) <= 1e-6
    other = read_storage(
        DATA
        / ("inverse_dynamics_no_contact.sto" if "no_contact" not in sto else "inverse_dynamics.sto")
    )
    assert np.max(np.abs(other.data - expect.data)) > 1000.0  # the contacts matter here


def test_forces_in_components_are_read_in_opensims_order():
    """The unchanged 2D_gait.osim keeps its forces in the Model's <components>: OpenSim
    applies them in every tool, none solved for, out of forces_to_exclude's reach. They are
    read in OpenSim's ForceReporter order (components, then ForceSet): the four contacts,
    lumbarAct (no controller: zero force), the 18 rigid-tendon DeGrooteFregly2016Muscles at
    their default_activation 0.01; the model has no muscles to solve for."""
    from musclesolve.io.osim import force_order, read_osim
    from musclesolve.model.forces import DefaultStateMuscle, IdleActuator

    m = read_osim(DATA / "2D_gait.osim")
    assert m.muscles == () and m.actuators == ()
    names = tuple(f.name for f in m.forces)
    assert names[:5] == (*CONTACTS, "lumbarAct") and len(names) == 23
    assert m.component_forces == names == force_order(DATA / "2D_gait.osim")
    assert isinstance(m.forces[4], IdleActuator)
    muscles = m.forces[5:]
    assert all(isinstance(f, DefaultStateMuscle) and f.activation == 0.01 for f in muscles)
    ref = read_osim(DATA / "model.osim")  # the ForceSet copy: the same muscles
    assert tuple(f.name for f in muscles) == ref.muscle_names


def test_replace_force_set_keeps_the_components_forces():
    """replace_force_set empties the ForceSet (AbstractTool::updateModelForces): the forces of
    the Model's <components> are not in it and stay; the ForceSet copy loses all of them."""
    import warnings

    from musclesolve.errors import MuscleSolveWarning
    from musclesolve.io.osim import read_osim
    from musclesolve.model.actuators import without_model_forces

    m = read_osim(DATA / "2D_gait.osim")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing removed: nothing to warn about
        kept = without_model_forces(m)
    assert kept.forces == m.forces and len(kept.forces) == 23
    with pytest.warns(MuscleSolveWarning, match="18 muscles, 1 actuators, 4 forces"):
        bare = without_model_forces(read_osim(DATA / "model.osim"))
    assert bare.forces == () and bare.muscles == () and bare.actuators == ()


def test_components_unsupported_there_are_refused(tmp_path):
    """A muscle in <components> that is not a rigid-tendon DeGrooteFregly2016Muscle with
    activation dynamics (its default state is not computed here) is refused, named; the
    ignore option leaves it out with a warning."""
    from musclesolve.io.osim import read_osim

    text = (DATA / "2D_gait.osim").read_text()
    first = text.index("<ignore_tendon_compliance>true</ignore_tendon_compliance>")
    bad = (
        text[:first]
        + "<ignore_tendon_compliance>false</ignore_tendon_compliance>"
        + text[first + len("<ignore_tendon_compliance>true</ignore_tendon_compliance>") :]
    )
    (tmp_path / "m.osim").write_text(bad)
    with pytest.raises(ModelError, match=r"<components>.*'hamstrings_r' \(DeGroote"):
        read_osim(tmp_path / "m.osim")
    with pytest.warns(UserWarning, match=r"'hamstrings_r'.*left out"):
        m = read_osim(tmp_path / "m.osim", ignore_unsupported_forces=True)
    assert "hamstrings_r" not in {f.name for f in m.forces} and len(m.forces) == 22


def test_id_with_forces_in_components_matches_opensim(tmp_path):
    """OpenSim's ID on 2D_gait.osim (setup_id_components.xml, forces_to_exclude Muscles, which
    does not reach muscles outside the ForceSet): the contacts act and the muscles at their
    default state, T = cos α·F0·(0.01·f_L·f_V + f_PE + β·ṽ); ours matches to 1e-6 N·m (measured
    5.1e-9, peak |ID| ≈ 1100), 13.2 N·m from the ForceSet copy's ID (hip_flexion_l).
    forces_to_exclude naming a force in <components> warns and leaves it acting, as OpenSim's
    DynamicsTool::disableModelForces searches the ForceSet only."""
    from musclesolve.errors import MuscleSolveWarning
    from musclesolve.trial.inverse_dynamics import run_id_setup

    run(DATA / "setup_id_components.xml", output_dir=tmp_path / "out")
    (written,) = (tmp_path / "out").iterdir()
    out = read_storage(written)
    expect = read_storage(DATA / "inverse_dynamics_components.sto")
    assert out.labels == expect.labels
    assert np.max(np.abs(out.data - expect.data)) <= 1e-6
    plain = read_storage(DATA / "inverse_dynamics.sto")
    assert np.max(np.abs(plain.data - expect.data)) > 10.0
    text = (DATA / "setup_id_components.xml").read_text()
    text = text.replace("<model_file>2D_gait.osim", f"<model_file>{DATA / '2D_gait.osim'}")
    text = text.replace(
        "<coordinates_file>coordinates.mot", f"<coordinates_file>{DATA}/coordinates.mot"
    )
    excl = text.replace("> Muscles<", "> Muscles contactHeel_r hamstrings_r<")
    assert excl != text
    (tmp_path / "excl.xml").write_text(excl)
    with pytest.warns(MuscleSolveWarning, match=r"'contactHeel_r', 'hamstrings_r'.*still act"):
        res = run_id_setup(tmp_path / "excl.xml", write=False)
    assert np.max(np.abs(res.generalized_forces - expect.data)) <= 1e-6


def test_so_and_jr_with_forces_in_components(tmp_path):
    """AnalyzeTool on 2D_gait.osim with one reserve per coordinate (setup_so_components.xml):
    the force file has OpenSim's 77 columns in its order — the 67 of the components (contacts'
    records, lumbarAct, the 18 muscles' forces at their default state), then the reserves —
    and the components' values, which depend on q and u only, within 1e-9 of each column's
    peak (measured 4.7e-13). The reserves are not compared: OpenSim's IPOPT fails from the
    third frame on ("Restoration failed", zeros written) on this case, ours solves every frame.
    JointReaction with the components and OpenSim's reserve forces (setup_jr_components.xml)
    matches OpenSim's to 1e-6 N, N·m (measured 5.3e-11, peak 1564 N), and runs on our own SO
    force file as its forces file (the components' columns recognised, left out)."""
    import shutil

    run(DATA / "setup_so_components.xml", output_dir=tmp_path / "so")
    ours = read_storage(tmp_path / "so" / "so_components_StaticOptimization_force.sto")
    ref = read_storage(DATA / "so_components_StaticOptimization_force.sto")
    assert list(ours.labels) == list(ref.labels) and len(ref.labels) == 77
    comps = [c for c in ref.labels if not c.startswith("reserve_")]
    assert len(comps) == 67
    x, y = ours.columns(comps), ref.columns(comps)
    assert np.all(np.abs(x - y).max(axis=0) <= 1e-9 * np.abs(y).max(axis=0))
    assert np.abs(ours.column("soleus_r")).max() > 100.0  # the muscles pull
    jr = tmp_path / "jr"
    jr.mkdir()
    for name in (
        "2D_gait.osim",
        "coordinates.mot",
        "reserve_actuators_components.xml",
        "setup_jr_components.xml",
        "so_components_force_actuators.sto",
    ):
        shutil.copy(DATA / name, jr / name)
    run(jr / "setup_jr_components.xml", output_dir=jr / "a")
    name = "joint_reaction_components_jr_ReactionLoads.sto"
    got, want = read_storage(jr / "a" / name), read_storage(DATA / name)
    assert got.labels == want.labels
    assert np.max(np.abs(got.data - want.data)) <= 1e-6
    shutil.copy(
        tmp_path / "so" / "so_components_StaticOptimization_force.sto",
        jr / "so_components_force_actuators.sto",
    )
    run(jr / "setup_jr_components.xml", output_dir=jr / "b")
    assert read_storage(jr / "b" / name).labels == want.labels


def _without_contacts(tmp_path: Path) -> Path:
    """setup_jr.xml on a copy of model.osim without the four contacts (in tmp_path)."""
    import xml.etree.ElementTree as ET

    tree = ET.parse(DATA / "model.osim")
    objects = tree.getroot().find("Model/ForceSet/objects")
    assert objects is not None
    for f in list(objects):
        if f.tag == "SmoothSphereHalfSpaceForce":
            objects.remove(f)
    tree.write(tmp_path / "model.osim", encoding="UTF-8", xml_declaration=True)
    for name in ("coordinates.mot", "actuator_forces.sto"):
        (tmp_path / name).write_bytes((DATA / name).read_bytes())
    (tmp_path / "setup_jr.xml").write_text((DATA / "setup_jr.xml").read_text())
    return tmp_path / "setup_jr.xml"


def test_jr_with_contacts_matches_opensim(tmp_path):
    """AnalyzeTool + JointReaction (all joints, on the child, in ground) with a synthetic
    forces file for the 18 muscles and lumbarAct: the contacts act in the forward dynamics
    that give the accelerations and on the calcn bodies. Every column within 1e-6 N (N·m) of
    OpenSim's (measured 5.3e-11, peak 1410 N: the same numbers through two implementations);
    without the contacts the reactions are off by more than 100 N (measured 1200 N)."""
    out_dir = tmp_path / "with"
    run(DATA / "setup_jr.xml", output_dir=out_dir)
    ours = read_storage(out_dir / "joint_reaction_jr_ReactionLoads.sto")
    ref = read_storage(DATA / "joint_reaction_jr_ReactionLoads.sto")
    assert list(ours.labels) == list(ref.labels)
    assert np.max(np.abs(ours.time - ref.time)) == 0.0
    assert np.max(np.abs(ours.data - ref.data)) <= 1e-6
    bare_dir = tmp_path / "bare"
    bare_dir.mkdir()
    run(_without_contacts(bare_dir), output_dir=bare_dir / "out")
    bare = read_storage(bare_dir / "out" / "joint_reaction_jr_ReactionLoads.sto")
    assert np.max(np.abs(bare.data - ref.data)) > 100.0


# --------------------------------------------------------------------------- static optimisation
@pytest.fixture(scope="module")
def so_residuals(model):
    """|OpenSim's SO solution's moments − our SO problem's net moments| (n_frames, n_dofs),
    with the model's contacts and without them; and the problem with them, with OpenSim's
    activations and actuator controls."""
    import dataclasses

    from musclesolve.trial.run import read_any_setup
    from musclesolve.trial.static_optimization import (
        _setup_actuators,
        build_model_problem,
        trial_kinematics,
    )

    setup = read_any_setup(DATA / "setup_so.xml")
    ra = read_storage(DATA / "so_StaticOptimization_activation.sto")
    out = {}
    with_contacts = None
    for key, m in (("with", model), ("without", dataclasses.replace(model, forces=()))):
        kin = trial_kinematics(
            m, setup.coordinates, lowpass_hz=setup.lowpass_hz, time_range=setup.time_range
        )
        prob, _ = build_model_problem(
            m,
            kin,
            external_loads=setup.external_loads,
            actuators=_setup_actuators(setup, m),
            muscle_mode=setup.muscle_mode,
            moment_arm_method=setup.moment_arm_method,
        )
        a = ra.columns(prob.muscle_names)
        x = ra.columns(prob.actuator_names)
        produced = np.einsum("fdm,fm->fd", prob.moment_arms, a * prob.strength) + np.einsum(
            "fdk,fk->fd", prob.actuator_matrix, x * prob.actuator_optimal_force
        )
        out[key] = np.abs(produced - prob.moments)
        if key == "with":
            with_contacts = (prob, a, x)
    return tuple(prob.dof_names), out, with_contacts


UNMUSCLED = ("pelvis_tilt", "pelvis_tx", "pelvis_ty", "lumbar")


def test_so_balances_the_contacts_as_opensim(so_residuals):
    """On the coordinates no muscle crosses (the pelvis's three, which carry the contacts'
    whole load, and lumbar: residuals and lumbarAct only), OpenSim's SO solution satisfies our
    SO problem's constraints to 1e-6 (measured 2.1e-8 N·m / N): the contacts are in the net
    moments the SO balances, as OpenSim's; without them the same check is off by 1137 N."""
    dofs, res, _ = so_residuals
    idx = [dofs.index(d) for d in UNMUSCLED]
    assert np.max(res["with"][:, idx]) <= 1e-6
    assert np.max(res["without"][:, idx]) > 1000.0


def test_so_muscle_dofs_balanced_as_opensim(so_residuals):
    """On the muscle-actuated coordinates OpenSim's SO solution satisfies our SO problem's
    constraints to 2e-3 N·m (measured 3.2e-9, hip_flexion_r): our DeGrooteFregly2016Muscle
    strength is OpenSim's SO one, F0·f_L·f_V *without* the cos α projection
    (DeGrooteFregly2016Muscle::calcInextensibleTendonActiveFiberForce returns
    mdi.activeFiberForce, along the fibre; tools/compare_degroote_strength.py). With cos α,
    as before, OpenSim's solution left 5.7 N·m on ankle_angle_r (soleus, α ≈ 25°)."""
    dofs, res, _ = so_residuals
    idx = [k for k, d in enumerate(dofs) if d not in UNMUSCLED]
    assert np.max(res["with"][:, idx]) <= 2e-3


def test_so_optimum_no_worse_than_opensims(so_residuals):
    """OpenSim's point is feasible for our problem (the two tests above: to 2e-8 N·m), so our
    exact optimum is never worse than it (1e-6: that violation times the multipliers, largest
    on lumbar, 2·|x|/optimal force ≤ 26 per N·m with lumbarAct at |x| ≤ 12.8 (1 N·m), is below
    3.2e-7) and OpenSim's IPOPT, stopped at optimizer_convergence_criterion 1e-4, is close:
    measured J_os − J 8.3e-5 … 3.5e-4 (relative ≤ 0.11 %); 1e-3 bounds that with margin, as
    for gait10dof18musc (test_staticopt_opensim.py). Activations: median 8.8e-5, max 5.6e-3
    (frame 48, bifemsh_l: OpenSim 0.0156 where ours is at the 0.01 bound), bounded by 1e-4 and
    1e-2 as there; actuator controls max 1.5e-4 (bar 1e-3)."""
    from musclesolve.staticopt import SumSquares, solve

    _, _, (prob, a_os, x_os) = so_residuals
    sol = solve(prob)
    assert sol.all_optimal
    J_os = SumSquares().evaluate(prob, a_os, x_os)
    assert np.all(sol.objective <= J_os + 1e-6)
    assert np.max(J_os - sol.objective) <= 1e-3
    d = np.abs(sol.activations - a_os)
    assert np.median(d) <= 1e-4
    assert d.max() <= 1e-2
    assert np.abs(sol.actuator_controls - x_os).max() <= 1e-3


@pytest.fixture(scope="module")
def so_output(tmp_path_factory):
    """``musclesolve run setup_so.xml``'s output folder."""
    out = tmp_path_factory.mktemp("so")
    run(DATA / "setup_so.xml", output_dir=out)
    return out


def test_so_force_file_is_opensims(so_output, model):
    """The SO force file is OpenSim's ForceReporter's (issue #15): its 76 columns in OpenSim's
    order — the four contacts' 12 record columns each (first, as in the model's ForceSet),
    lumbarAct, the 18 muscles, the reserves — and the contacts' record values, which depend on
    q and u only, within 1e-9 of each column's peak (printed with 15 digits; measured 4.7e-13);
    the actuator columns keep this file's SO bars: muscles within issue #15's 15 N (measured
    9.9 N), the other actuators within 1e-3 N·m / N (measured 1.5e-4, knee_angle_l). The
    activation file has OpenSim's columns in its order too."""
    from musclesolve.model.forces import opensim_record_labels

    ours = read_storage(so_output / "so_StaticOptimization_force.sto")
    ref = read_storage(DATA / "so_StaticOptimization_force.sto")
    assert list(ours.labels) == list(ref.labels) and len(ref.labels) == 76
    assert ours.name == ref.name == "ModelForces"
    assert np.max(np.abs(ours.time - ref.time)) == 0.0
    records = [c for f in model.forces for c in opensim_record_labels(f)]
    assert list(ref.labels[: len(records)]) == records
    x, y = ours.columns(records), ref.columns(records)
    assert np.all(np.abs(x - y).max(axis=0) <= 1e-9 * np.abs(y).max(axis=0))
    muscles = list(model.muscle_names)
    assert np.max(np.abs(ours.columns(muscles) - ref.columns(muscles))) <= 15.0
    others = [c for c in ref.labels if c not in set(records) | set(muscles)]
    assert len(others) == 10  # lumbarAct and the reserves
    assert np.max(np.abs(ours.columns(others) - ref.columns(others))) <= 1e-3
    # the activation file too: the ForceSet's actuators in its order (lumbarAct first)
    act = read_storage(so_output / "so_StaticOptimization_activation.sto")
    ref_act = read_storage(DATA / "so_StaticOptimization_activation.sto")
    assert list(act.labels) == list(ref_act.labels) and act.labels[0] == "lumbarAct"


def test_jr_reads_our_so_force_file(so_output, model, tmp_path):
    """``musclesolve run`` of a JointReaction setup whose forces_file is our own SO force file:
    its contact record columns are recognised and left out (the contacts act from the states),
    every actuator is taken by name — the reactions equal those from a file holding only the
    actuator columns (≤ 1e-9 N, N·m: the same numbers), and differ from the setup's synthetic
    forces' (the file was read)."""
    import xml.etree.ElementTree as ET

    from musclesolve.io.storage import write_storage
    from musclesolve.model.forces import opensim_record_labels

    for name in ("model.osim", "coordinates.mot", "reserve_actuators.xml"):
        (tmp_path / name).write_bytes((DATA / name).read_bytes())
    ours = read_storage(so_output / "so_StaticOptimization_force.sto")
    records = {c for f in model.forces for c in opensim_record_labels(f)}
    keep = [c for c in ours.labels if c not in records]
    write_storage(tmp_path / "actuators.sto", ours.time, keep, ours.columns(keep), name="x")
    (tmp_path / "so_force.sto").write_bytes(
        (so_output / "so_StaticOptimization_force.sto").read_bytes()
    )
    results = {}
    for forces in ("so_force.sto", "actuators.sto"):
        tree = ET.parse(DATA / "setup_jr.xml")
        tool = tree.getroot().find("AnalyzeTool")
        assert tool is not None
        tool.find("force_set_files").text = "reserve_actuators.xml"  # type: ignore[union-attr]
        tool.find(".//forces_file").text = forces  # type: ignore[union-attr]
        tree.write(tmp_path / "setup_jr.xml", encoding="UTF-8", xml_declaration=True)
        out = tmp_path / f"out_{forces[:-4]}"
        run(tmp_path / "setup_jr.xml", output_dir=out)
        results[forces] = read_storage(out / "joint_reaction_jr_ReactionLoads.sto")
    a, b = results["so_force.sto"], results["actuators.sto"]
    assert a.labels == b.labels
    assert np.max(np.abs(a.data - b.data)) <= 1e-9
    synthetic = read_storage(DATA / "joint_reaction_jr_ReactionLoads.sto")
    assert np.max(np.abs(a.data - synthetic.data)) > 100.0


# --------------------------------------------------------------------------- HuntCrossleyForce
def test_hunt_crossley_forces_match_opensims_record_values():
    """model_hc.osim: two HuntCrossleyForces (floor + each foot's two spheres, two materials
    that combine). At the q, u of hunt_crossley_forces.csv, each force's getRecordValues (the
    force and torque about the body origin on the body of each geometry, in ground; columns
    compared by position: the two spheres of a foot share their frame's label). 1e-9 of each
    column's peak (measured 1.4e-14); frames 7-8 of hc_l have a contact whose Hunt-Crossley
    force is negative (separating fast), where Simbody applies nothing."""
    from musclesolve.io.osim import read_osim
    from musclesolve.model.dynamics import InverseDynamics

    model = read_osim(DATA / "model_hc.osim")
    assert [type(f).__name__ for f in model.forces] == ["HuntCrossleyForce"] * 2
    ref = pd.read_csv(DATA / "hunt_crossley_forces.csv")
    n = len(model.coordinate_names)
    q = ref[[f"{c}/value" for c in model.coordinate_names]].to_numpy()
    u = ref[[f"{c}/speed" for c in model.coordinate_names]].to_numpy()
    ev = InverseDynamics(model).model_force_evaluator().evaluate(q, u)
    ours = np.concatenate([ev.values[f.name] for f in model.forces], axis=1)
    x = ref.to_numpy()[:, 1 + 2 * n :]
    assert ours.shape == x.shape == (50, 36)
    peak = np.abs(x).max(axis=0)
    assert np.all(np.abs(ours - x).max(axis=0) <= 1e-9 * peak)
    assert peak[1] > 2000.0  # the floor under the right foot: 2020 N
    assert np.all(x[7:9, 18:36] == 0.0)  # hc_l at frames 7-8: the f < 0 contact gives nothing


def test_id_with_hunt_crossley_matches_opensim(tmp_path):
    """OpenSim's InverseDynamicsTool on model_hc.osim (forces_to_exclude Muscles): ours within
    1e-6 N·m (measured 5.0e-9); the contacts change the ID by more than 500 N (measured 2030 N,
    pelvis_ty)."""
    run(DATA / "setup_id_hc.xml", output_dir=tmp_path)
    (written,) = tmp_path.iterdir()
    out = read_storage(written)
    expect = read_storage(DATA / "inverse_dynamics_hc.sto")
    assert out.labels == expect.labels
    assert np.max(np.abs(out.data - expect.data)) <= 1e-6
    bare = read_storage(DATA / "inverse_dynamics_no_contact.sto")
    assert np.max(np.abs(bare.data - expect.data)) > 500.0
