"""The model-based trial end to end against OpenSim 4.6 (static optimisation and ID setups).

OpenSim's own test bar for Millard2012EquilibriumMuscle static optimisation is ±0.04 activation
and ±5 N (../shared/data/README.md). OpenSim's IPOPT stops at optimizer_convergence_criterion
1e-4; our solution is the exact optimum (KKT ≤ 1e-9), so differences are OpenSim's convergence
error — shown below by OpenSim's own solution being feasible in our problem with a higher cost.
"""

from __future__ import annotations

import numpy as np
import pytest

from musclesolve.errors import InputError
from musclesolve.io import read_storage
from musclesolve.trial.run import read_any_setup, run
from musclesolve.trial.static_optimization import build_model_problem, trial_kinematics
from tests.conftest import shared_path

REF = ("reference", "opensim-4.6")


@pytest.fixture(scope="module", params=["true", "false"])
def g10_run(request, tmp_path_factory):
    phys = request.param
    setup = shared_path(*REF, "g10", f"setup_so_physiology_{phys}.xml")
    out = tmp_path_factory.mktemp(f"g10_{phys}")
    results = run(setup, output_dir=out)
    ref_a = read_storage(shared_path(*REF, "g10", f"so_physiology_{phys}_activation.sto"))
    ref_f = read_storage(shared_path(*REF, "g10", f"so_physiology_{phys}_force.sto"))
    return phys, results, ref_a, ref_f, out


def test_g10_activations_within_opensims_bar(g10_run):
    _, r, ref_a, _, _ = g10_run
    s = r.solution
    assert s.all_optimal
    assert np.max(np.abs(r.time - ref_a.time)) < 1e-12  # the same frames, OpenSim's times
    a_ref = ref_a.columns(s.muscle_names)
    # OpenSim's bar ±0.04 (measured: 0.0051 physiology on, 0.0063 off; median 4e-5).
    assert np.max(np.abs(s.activations - a_ref)) <= 0.04
    assert np.median(np.abs(s.activations - a_ref)) <= 1e-4


def test_g10_our_optimum_is_at_least_as_good_as_opensims(g10_run):
    phys, r, ref_a, _, _ = g10_run
    s = r.solution
    setup = read_any_setup(shared_path(*REF, "g10", f"setup_so_physiology_{phys}.xml"))
    from musclesolve.io.osim import read_force_set, read_osim

    assert setup.model is not None and setup.actuators is not None
    model = read_osim(setup.model)
    kin = trial_kinematics(model, setup.coordinates, lowpass_hz=6, time_range=setup.time_range)
    prob, _ = build_model_problem(
        model,
        kin,
        external_loads=setup.external_loads,
        actuators=read_force_set(setup.actuators),
        muscle_mode=setup.muscle_mode,
    )
    a = ref_a.columns(prob.muscle_names)
    x = ref_a.columns(prob.actuator_names)
    res = (
        np.einsum("fdm,fm->fd", prob.moment_arms, a * prob.strength)
        + np.einsum("fdk,fk->fd", prob.actuator_matrix, x * prob.actuator_optimal_force)
        - prob.moments
    )
    # OpenSim's solution satisfies our constraints to its own reported constraint violation
    # (≤ 5.3e-6 in the reference README; measured 8.3e-7 here): same problem.
    assert np.max(np.abs(res)) < 1e-5
    # Make OpenSim's point exactly feasible by the least actuator change that removes its tiny
    # residual (every dof of g10 has an actuator), so that costs compare like with like: with
    # reserve controls up to ~100, a residual of 1e-6 N·m alone is worth ~1e-4 in cost.
    B = prob.actuator_matrix * prob.actuator_optimal_force
    dx = np.stack([np.linalg.lstsq(B[f], -res[f], rcond=None)[0] for f in range(len(res))])
    x_feasible = x + dx
    cost_os = (a**2).sum(1) + (x_feasible**2).sum(1)
    cost_us = (s.activations**2).sum(1) + (s.actuator_controls**2).sum(1)
    # Our cost is never higher (measured lower at every frame): OpenSim's IPOPT stops at tol
    # 1e-4, so the differences in forces are its convergence error.
    assert np.all(cost_us <= cost_os + 1e-9), np.max(cost_us - cost_os)
    assert s.kkt_residuals.max() <= 1e-9


def test_g10_lumbar_reserve_carries_the_lumbar_moment(g10_run):
    _, r, ref_a, _, _ = g10_run
    s = r.solution
    k = s.actuator_names.index("lumbar_extension_reserve")
    j = s.dof_names.index("lumbar_extension")
    # No muscle crosses the lumbar joint: the reserve (optimal force 1 N·m) is the moment.
    np.testing.assert_allclose(s.actuator_forces[:, k], r.moments[:, j], atol=1e-9)
    # …as in OpenSim, to its convergence (measured 3.2e-4 N·m; peak moment 35 N·m).
    ref = ref_a.column("lumbar_extension_reserve")
    assert np.max(np.abs(s.actuator_controls[:, k] - ref)) < 1e-3


@pytest.mark.xfail(
    strict=True,
    reason="OpenSim's ±5 N bar is not met at ~7 % of frames (max 9.6 N physiology on, 13.8 N "
    "off): OpenSim's IPOPT stops at tol 1e-4 with a higher cost than the exact optimum (see "
    "test_g10_our_optimum_is_at_least_as_good_as_opensims)",
)
def test_g10_forces_within_opensims_5N_bar(g10_run):
    _, r, _, ref_f, _ = g10_run
    s = r.solution
    assert np.max(np.abs(s.forces - ref_f.columns(s.muscle_names))) <= 5.0


def test_g10_writes_opensim_layout(g10_run):
    phys, r, _, _, out = g10_run
    f = read_storage(out / f"so_physiology_{phys}_StaticOptimization_force.sto")
    assert f.labels[: len(r.solution.muscle_names)] == r.solution.muscle_names
    np.testing.assert_allclose(f.data[:, :18], r.solution.forces, rtol=1e-14, atol=1e-9)
    idf = read_storage(out / f"so_physiology_{phys}_InverseDynamics.sto")
    ref = read_storage(shared_path(*REF, "g10", "inverse_dynamics.sto"))
    assert idf.labels == ref.labels
    assert not list(out.glob(".*"))  # no staging leftovers


TUTORIAL = ("data", "opensim-models", "Tutorials", "Estimating_Joint_Reaction_Loads")


@pytest.fixture(scope="module")
def tutorial_so(tmp_path_factory):
    """The tutorial's own SO setup (model path corrected as its README says), run by us."""
    d = shared_path(*TUTORIAL)
    tmp = tmp_path_factory.mktemp("tutorial")
    xml = (d / "setup_static_optimization.xml").read_text()
    xml = xml.replace("subject01_simbody_adjusted.osim", "subject01_simbody_adjusted_StaticOp.osim")
    for name in (
        "subject01_simbody_adjusted_StaticOp.osim",
        "gait2392_SO_weak_Residual_Actuators.xml",
        "foot_floor_loads.xml",
        "subject01_walk1_Kinematics.sto",
    ):
        xml = xml.replace(name, str(d / name))
    setup = tmp / "setup_so.xml"
    setup.write_text(xml)
    return d, run(setup, output_dir=tmp / "out")


def test_gait2392_joint_reaction_tutorial_static_optimization(tutorial_so):
    """Against the tutorial's stored result; the ±0.04 / ±5 N bar (measured 0.0064, 4.3 N)."""
    d, r = tutorial_so
    ref_dir = d / "OutputReference" / "ResultsStaticOptimization"
    ra = read_storage(ref_dir / "subject01_StaticOptimization_activation.sto")
    rf = read_storage(ref_dir / "subject01_StaticOptimization_force.sto")
    s = r.solution
    assert r.time.size == ra.time.size == 151  # step_interval 10, plus the final frame
    np.testing.assert_allclose(r.time, ra.time, atol=1e-9)
    assert np.max(np.abs(s.activations - ra.columns(s.muscle_names))) <= 0.04
    assert np.max(np.abs(s.forces - rf.columns(s.muscle_names))) <= 5.0


def test_gait2392_joint_reactions_with_our_own_forces(tutorial_so):
    """The tutorial's joint reactions recomputed with OUR static-optimisation forces: hip
    reaction peaks within the issue's 1 % of the stored file (measured ≤ 0.25 %, fx; the largest
    difference at any frame 6.8 N of 2525 N) — our forces differ from the tutorial's by ≤ 4.3 N."""
    from musclesolve.contact import ActuatorForces, run_joint_reaction_setup
    from musclesolve.io.osim import read_osim

    d, r = tutorial_so
    model = read_osim(d / "subject01_simbody_adjusted_StaticOp.osim")
    jr = run_joint_reaction_setup(
        d / "setup_JointReaction.xml",
        forces=ActuatorForces.from_solution(r.solution, r.time),
        model=model,
    )
    ref = read_storage(
        d
        / "OutputReference"
        / "ResultsStaticOptimization"
        / "subject01_JointReaction_ReactionLoads.sto"
    )
    for lab in ref.labels:
        if lab.startswith("hip_r") and lab.endswith(("_fx", "_fy", "_fz")):
            peak_ref = np.max(np.abs(ref.column(lab)))
            peak = np.max(np.abs(jr.column(lab)))
            assert abs(peak - peak_ref) <= 0.01 * peak_ref, (lab, peak, peak_ref)


def test_id_setup_through_run(tmp_path):
    res = run(shared_path(*REF, "g10", "setup_id.xml"), output_dir=tmp_path)
    # the setup's <output_gen_force_file> (inverse_dynamics.sto), as OpenSim's tool writes it,
    # and nothing else (the tool writes only that file)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["inverse_dynamics.sto"]
    out = read_storage(tmp_path / "inverse_dynamics.sto")
    ref = read_storage(shared_path(*REF, "g10", "inverse_dynamics.sto"))
    assert out.labels == ref.labels and out.name == ref.name
    # The ID tests show 6e-10 N·m for the tool; the .sto's %.15e keeps that.
    assert np.max(np.abs(out.data - ref.data)) < 1e-8
    assert res.n_frames == 151
    assert res.tables()["inverse_dynamics"].shape == (151, 10)


def test_bad_inputs_are_named(tmp_path):
    d = shared_path(*REF, "g10")
    good = (d / "setup_so_physiology_true.xml").read_text()
    bad = tmp_path / "bad_model.xml"
    bad.write_text(good.replace("<model_file>model.osim", f"<model_file>{d}/nope.osim"))
    with pytest.raises(InputError, match=r"nope\.osim"):
        run(bad, output_dir=tmp_path / "o1")
    bad2 = tmp_path / "bad_time.xml"
    bad2.write_text(
        good.replace("<model_file>model.osim", f"<model_file>{d}/model.osim")
        .replace("<coordinates_file>motion.mot", f"<coordinates_file>{d}/motion.mot")
        .replace(
            "<external_loads_file>external_loads.xml",
            f"<external_loads_file>{d}/external_loads.xml",
        )
        .replace(
            "<force_set_files> reserve_actuators.xml", f"<force_set_files>{d}/reserve_actuators.xml"
        )
        .replace("<final_time>2.5", "<final_time>9.0")
        .replace("<end_time>2.5", "<end_time>9.0")
        .replace("<initial_time>0<", "<initial_time>8.0<")
        .replace("<start_time>0<", "<start_time>8.0<")
    )
    with pytest.raises(InputError, match="outside"):
        run(bad2, output_dir=tmp_path / "o2")
    assert not (tmp_path / "o1").exists() or not any((tmp_path / "o1").iterdir())
    assert not (tmp_path / "o2").exists() or not any((tmp_path / "o2").iterdir())


def test_toml_setup_with_contact_forces(tmp_path):
    """The project's own TOML setup on the g10 reference trial, with knee contact forces from
    our SO forces written as tables and .sto (OpenSim's JointReaction layout)."""
    d = shared_path(*REF, "g10")
    setup = tmp_path / "g10.toml"
    setup.write_text(
        f"""
[trial]
name = "g10"
[model]
file = "{d / "model.osim"}"
[inputs]
coordinates = "{d / "motion.mot"}"
external_loads = "{d / "external_loads.xml"}"
time_range = [0.0, 2.5]
[processing]
lowpass_hz = 6.0
[optimization]
actuators = "{d / "reserve_actuators.xml"}"
[contact]
joints = ["knee_r"]
on = "child"
in_frame = "child"
[output]
folder = "out"
formats = ["sto", "csv"]
"""
    )
    r = run(setup)
    knee = r.contact["knee_r"].to_pandas()
    bw = knee.filter(like="resultant_BW").to_numpy()
    # Knee contact in walking is a few body weights (OpenSim's JointReaction with OpenSim's own
    # forces gives 4.84 BW at push-off for this trial, see tests/test_contact.py).
    assert 2.0 < bw.max() < 6.0
    out = tmp_path / "out"
    sto = read_storage(out / "g10_JointReaction_knee_r.sto")
    assert sto.labels[0].startswith("knee_r_on_tibia_r_in_tibia_r")
    assert (out / "g10_contact_knee_r.csv").exists()
    ref = read_storage(d / "so_physiology_true_activation.sto")
    assert np.max(np.abs(r.solution.activations - ref.columns(r.solution.muscle_names))) <= 0.04


@pytest.mark.parametrize("phys", ["true", "false"])
def test_arm26_opensim_setup_through_run(phys):
    """arm26 (Thelen2003Muscle, every muscle wraps) from OpenSim's own setup file: OpenSim's test
    bar for Thelen2003Muscle is ±0.025 activation and ±4 N (measured 0.0044/0.0046, 2.2/2.5 N;
    the setup reader uses OpenSim's moment-arm method, tangent points held fixed)."""
    ref = shared_path(*REF, "arm26")
    r = run(ref / f"setup_so_physiology_{phys}.xml", write=False)
    s = r.solution
    a = read_storage(ref / f"so_physiology_{phys}_activation.sto")
    f = read_storage(ref / f"so_physiology_{phys}_force.sto")
    assert s.all_optimal and r.time.size == a.time.size == 121
    assert np.max(np.abs(s.activations - a.columns(s.muscle_names))) <= 0.025
    assert np.max(np.abs(s.forces - f.columns(s.muscle_names))) <= 4.0


def test_model_functions_are_built_once_per_process(tmp_path):
    # a second trial of the same model file (same path, size and mtime, same options) reuses
    # the model and its CasADi functions; the answer is the same; a changed file is rebuilt
    import os
    import shutil
    from pathlib import Path

    import pandas as pd

    from musclesolve.demo.bundled import bundled_model_path
    from musclesolve.demo.trial import data_dir, demo_setup_path
    from musclesolve.trial import static_optimization as mp

    folder = tmp_path / "trial"
    shutil.copytree(data_dir(), folder)
    shutil.copy(bundled_model_path("gait10dof18musc"), folder / "model.json")
    toml = folder / demo_setup_path().name
    text = toml.read_text()
    assert 'file = "bundled:gait10dof18musc"' in text
    toml.write_text(text.replace('file = "bundled:gait10dof18musc"', 'file = "model.json"'))
    setup = read_any_setup(toml)
    mp._MODEL_CACHE.clear()
    first = run(setup, write=False)
    assert len(mp._MODEL_CACHE) == 1
    (entry,) = mp._MODEL_CACHE.values()
    second = run(setup, write=False)
    (again,) = mp._MODEL_CACHE.values()
    assert all(a is b for a, b in zip(entry, again, strict=True))
    pd.testing.assert_frame_equal(first.forces, second.forces)
    # touching the model file (new modification time) builds it again
    model_file = Path(setup.model)
    st = model_file.stat()
    os.utime(model_file, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    run(setup, write=False)
    assert len(mp._MODEL_CACHE) == 2


def test_so_setup_reads_coordinates_as_opensims_analyze_tool(tmp_path):
    """A coordinates file without lumbar_extension and with a column that is no coordinate
    (tests/data/opensim-4.6-id-columns, tools/make_id_columns_reference.py): OpenSim 4.6's
    AnalyzeTool ignores the extra column and holds the missing coordinate at 0
    (SimbodyEngine::formCompleteStorages); so does musclesolve's run of the same SO setup,
    with a warning naming the coordinate."""
    import warnings
    from pathlib import Path

    from musclesolve.errors import MuscleSolveWarning

    d = shared_path(*REF, "g10")
    data = Path(__file__).parent / "data" / "opensim-4.6-id-columns"
    text = (d / "setup_so_physiology_true.xml").read_text()
    for name in ("model.osim", "reserve_actuators.xml", "grf.mot"):
        text = text.replace(f">{name}<", f">{d / name}<").replace(f"> {name}<", f"> {d / name}<")
    text = text.replace(">motion.mot<", f">{data / 'motion_variant.mot'}<")
    text = text.replace(">external_loads.xml<", f">{tmp_path / 'external_loads.xml'}<")
    (tmp_path / "external_loads.xml").write_text(
        (d / "external_loads.xml").read_text().replace(">grf.mot<", f">{d / 'grf.mot'}<")
    )
    (tmp_path / "setup.xml").write_text(text)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        r = run(tmp_path / "setup.xml", write=False)
    said = [str(w.message) for w in seen if issubclass(w.category, MuscleSolveWarning)]
    assert any("lacks coordinates" in m and "lumbar_extension" in m for m in said), said
    s = r.solution
    assert s.all_optimal
    ref_f = read_storage(data / "so_force.sto")
    ref_a = read_storage(data / "so_activation.sto")
    assert np.max(np.abs(r.time - ref_f.time)) < 1e-12
    # the frames where OpenSim's IPOPT reported no solution (4 of 151; it writes its last
    # iterate there) are left out of the comparison
    failed = np.loadtxt(data / "so_failed_times.txt")
    ok = np.all(np.abs(r.time[:, None] - failed[None, :]) > 1e-9, axis=1)
    assert ok.sum() == r.time.size - failed.size
    # the lumbar coordinate held at 0: its reserve carries the moment of a trunk at 0 rad,
    # which differs from the full trial's by far more than the bars below (measured 99 N·m at
    # most); against OpenSim's on the same file: measured 5e-5, bar 1e-3 as in the test above
    k = s.actuator_names.index("lumbar_extension_reserve")
    full = read_storage(shared_path(*REF, "g10", "so_physiology_true_activation.sto"))
    assert np.max(np.abs(s.actuator_controls[:, k] - full.column("lumbar_extension_reserve"))) > 1.0
    assert (
        np.max(np.abs(s.actuator_controls[ok, k] - ref_a.column("lumbar_extension_reserve")[ok]))
        < 1e-3
    )
    # OpenSim's bars of this module (±0.04 activation) and issue #15's 15 N on muscle forces:
    # OpenSim's IPOPT stops at 1e-4, as on the full trial (there: 0.0051 and 9.6 N; here
    # measured 0.0042 and 5.2 N)
    da = np.abs(s.activations[ok] - ref_a.columns(s.muscle_names)[ok])
    df = np.abs(s.forces[ok] - ref_f.columns(s.muscle_names)[ok])
    assert da.max() <= 0.04 and df.max() <= 15.0, (da.max(), df.max())
