"""OpenSim's own static-optimisation tests, run through musclesolve.

opensim-core's Applications/Analyze/tests/testStaticOptimization.cpp runs AnalyzeTool setups of
../shared/data/opensim-core-tests/Applications/Analyze/tests/resources and checks the results
against the ``std_*`` files beside them with ``CHECK_STORAGE_AGAINST_STANDARD``: per column, the
RMS of the differences at the result's rows (``Storage::compareColumnRMS``, which divides the
sum of squares by the number of rows less one) must be below the test's tolerance. Here the same
setups run through :func:`musclesolve.trial.run.run` and are held to the same bars, except where
a bar is missed and the reason is shown instead (the passive-forces case below).
"""

from __future__ import annotations

import dataclasses
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from musclesolve.errors import FrameWarning
from musclesolve.io.storage import read_storage
from musclesolve.trial.run import read_any_setup, run
from tests.conftest import shared_path

pytestmark = pytest.mark.shared
RES = ("data", "opensim-core-tests", "Applications", "Analyze", "tests", "resources")


def _column_rms(table, std) -> dict[str, float]:
    """``Storage::compareColumnRMS`` of each column of ``std`` (a Storage) that ``table`` has:
    over the rows of ``table`` inside both time ranges, the differences to ``std`` at the same
    times (OpenSim interpolates ``std`` with a GCV spline through its rows: at a row of ``std``
    that is the row's value; asserted here: every such time is a row of ``std``), their sum of
    squares over the number of rows less one."""
    t = np.asarray(table.index, dtype=float)
    inside = (t >= max(t[0], std.time[0])) & (t <= min(t[-1], std.time[-1]))
    k = np.searchsorted(std.time, t[inside] - 1e-9)
    assert np.abs(std.time[k] - t[inside]).max() <= 1e-9  # the standard's own rows
    cols = [str(c) for c in table.columns]
    m = table.matrix()[inside]
    out = {}
    for j, label in enumerate(std.labels):
        if label in cols:
            d = m[:, cols.index(label)] - std.data[k, j]
            out[label] = float(np.sqrt(np.sum(d * d) / (d.size - 1)))
    return out


def _solve_spy(monkeypatch) -> dict:
    """Record the problem and criterion the trial hands to the solver."""
    import musclesolve.staticopt as S

    seen: dict = {}
    solve = S.solve

    def spy(problem, criterion, *args, **kwargs):
        seen["problem"], seen["criterion"], seen["solve"] = problem, criterion, solve
        return solve(problem, criterion, *args, **kwargs)

    monkeypatch.setattr(S, "solve", spy)
    return seen


@pytest.mark.parametrize("setup", ["arm26", "arm26_bounds"])
def test_arm26_thelen2003_within_opensims_bars(setup):
    """testArm26("Thelen2003Muscle", 0.025, 4.0): activations within 0.025 and forces within
    4.0 N (RMS per column) of std_Thelen2003Muscle_<setup>_StaticOptimization_*.sto, on the
    rows of the run: the tool's initial_time-final_time (0.25-0.75 s, 0.4-0.9 s; 61 rows, as
    OpenSim 4.6 runs it: the analysis' own 0-1 s is not used), which the standard (written
    over 0-1 s by an older OpenSim) covers. Measured: activations ≤ 0.0017, forces ≤ 1.08 N
    (BRA, arm26)."""
    res = run(
        read_any_setup(shared_path(*RES, f"{setup}_Setup_StaticOptimization.xml")), write=False
    )
    assert res.time.size == 61
    std = f"std_Thelen2003Muscle_{setup}_StaticOptimization"
    act = _column_rms(
        res.labelled.activation_file, read_storage(shared_path(*RES, f"{std}_activation.sto"))
    )
    force = _column_rms(
        res.labelled.force_file, read_storage(shared_path(*RES, f"{std}_force.sto"))
    )
    assert len(act) == len(force) == 6  # the six muscles, every column of the standards
    assert max(act.values()) < 0.025, act
    assert max(force.values()) < 4.0, force


@pytest.mark.parametrize("setup", ["arm26", "arm26_bounds"])
def test_arm26_millard2012_within_opensims_bars(setup, tmp_path):
    """testArm26("Millard2012EquilibriumMuscle", 0.04, 5.0): the same models read as
    Millard2012EquilibriumMuscle (the class renamed in a copy in tmp_path, as
    Object::renameType reads them). Against OpenSim 4.6's own result on the same input
    (tests/data/opensim-4.6-arm26-millard-so, tools/make_millard_arm26_so_reference.py):
    activations within 0.04 and forces within 5 N (measured 0.0016 and 0.94 N). Against the
    test's std_Millard2012EquilibriumMuscle standards (an older OpenSim): activations within
    0.04 (measured 0.025); their forces are not asserted: OpenSim 4.6 itself is 4.91 N from
    them on arm26 (measured, one column, BICshort), ours 5.03 N (3.37 N with bounds)."""
    model = tmp_path / f"{setup}.osim"
    text = shared_path(*RES, f"{setup}.osim").read_text()
    model.write_text(text.replace("Thelen2003Muscle", "Millard2012EquilibriumMuscle"))
    s = read_any_setup(shared_path(*RES, f"{setup}_Setup_StaticOptimization.xml"))
    res = run(dataclasses.replace(s, model=model), write=False)
    ours = {"activation": res.labelled.activation_file, "force": res.labelled.force_file}
    here = Path(__file__).parent / "data" / "opensim-4.6-arm26-millard-so"
    for kind, bar in (("activation", 0.04), ("force", 5.0)):
        osim46 = read_storage(here / f"{setup}_StaticOptimization_{kind}.sto")
        assert osim46.time.size == 61  # the tool's 0.25-0.75 s / 0.4-0.9 s at 120 Hz
        d = _column_rms(ours[kind], osim46)
        assert len(d) == 6 and max(d.values()) < bar, (kind, d)
    std = read_storage(
        shared_path(
            *RES, f"std_Millard2012EquilibriumMuscle_{setup}_StaticOptimization_activation.sto"
        )
    )
    d = _column_rms(ours["activation"], std)
    assert len(d) == 6 and max(d.values()) < 0.04, d


def test_arm26_disabled_muscles_leave_the_outputs(tmp_path):
    """testArm26DisabledMuscles: TRIlat and TRImed with appliesForce false are not in the
    activation and force files (4 muscle columns each): a muscle that applies no force is
    left out of the trial. (The model with the two muscles disabled, as the test sets them,
    is written to tmp_path.)"""
    text = shared_path(*RES, "arm26.osim").read_text()
    for name in ("TRIlat", "TRImed"):
        text, n = re.subn(
            rf'(<Thelen2003Muscle name="{name}">)', r"\1<appliesForce>false</appliesForce>", text
        )
        assert n == 1
    model = tmp_path / "arm26_disabled.osim"
    model.write_text(text)
    s = read_any_setup(shared_path(*RES, "arm26_Setup_StaticOptimization.xml"))
    # two of the three elbow extensors gone: frames the other muscles cannot balance are
    # reported infeasible (OpenSim's test asserts only the columns)
    with pytest.warns(FrameWarning, match="infeasible"):
        res = run(dataclasses.replace(s, model=model), write=False)
    for table in (res.labelled.activation_file, res.labelled.force_file):
        cols = [str(c) for c in table.columns]
        assert cols == ["TRIlong", "BIClong", "BICshort", "BRA"], cols


def test_passive_forces_model_rows_columns_and_activations():
    """testModelWithPassiveForces (staticoptimization_spring_Setup.xml: gait10dof18musc with an
    ankle CoordinateLimitForce, step_interval 10, a force-set file whose ten reserve actuators
    the model holds too):

    - the rows are the standard's 84: the first, those whose row of the states storage is a
      multiple of 10 (rows 510, 520 … of the coordinates file, which starts the range at row
      507) and the last (AnalyzeTool::run; musclesolve.signal.opensim.analysis_rows);
    - the columns are the standard's 28 and 48: the file's actuators whose names the model's
      ForceSet holds are not added (ForceSet::append), each reserve is optimised once;
    - activations within the test's 0.025 (RMS per column); measured ≤ 0.0024.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the file's duplicate row, the skipped actuators
        res = run(
            read_any_setup(shared_path(*RES, "staticoptimization_spring_Setup.xml")), write=False
        )
    std = "std_walk_subject01_ankle_spring_StaticOptimization"
    std_act = read_storage(shared_path(*RES, f"{std}_activation.sto"))
    std_force = read_storage(shared_path(*RES, f"{std}_force.sto"))
    assert [str(c) for c in res.labelled.activation_file.columns] == list(std_act.labels)
    assert [str(c) for c in res.labelled.force_file.columns] == list(std_force.labels)
    for table in (res.labelled.activation_file, res.labelled.force_file):
        t = np.asarray(table.index, dtype=float)
        assert t.shape == std_act.time.shape and np.abs(t - std_act.time).max() <= 1e-9
    act = _column_rms(res.labelled.activation_file, std_act)
    assert len(act) == 28 and max(act.values()) < 0.025, act


def test_passive_forces_model_forces_differ_by_opensims_convergence(monkeypatch):
    """The test's force bar (3 N RMS per column) is missed on a few muscle columns (tib_ant_l
    5.3 N, soleus_l 3.0 N; measured), because OpenSim's optimiser stops at its convergence
    criterion (1e-4), not at the optimum — shown as for gait10dof18musc
    (test_staticopt_opensim.py): OpenSim's activations and controls achieve moments that
    differ from the trial's by its constraint residual (≤ 5e-4 N·m, measured); for the problem
    with exactly those moments OpenSim's point is feasible (to rounding) and its criterion
    value is above our optimum on every frame (by 7e-5 … 3.6e-4, measured; below 1e-2,
    relative ≤ 1e-6), while our forces for that problem and for the trial's differ by ≤ 0.01
    N (bound 0.05 N): the force differences are OpenSim's unconverged optimum."""
    seen = _solve_spy(monkeypatch)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(
            read_any_setup(shared_path(*RES, "staticoptimization_spring_Setup.xml")), write=False
        )
    p, c, solve = seen["problem"], seen["criterion"], seen["solve"]
    sol = res.solution
    std = "std_walk_subject01_ankle_spring_StaticOptimization"
    std_act = read_storage(shared_path(*RES, f"{std}_activation.sto"))
    a_os = std_act.columns(list(sol.muscle_names))
    x_os = std_act.columns(list(sol.actuator_names))
    z_os = np.concatenate([a_os, x_os], axis=1)
    fp = c.build(p)
    assert z_os.shape[1] == fp.A.shape[2]  # no auxiliary variables in Σ a²
    r = np.einsum("fev,fv->fe", fp.A, z_os) - fp.b
    assert np.abs(r).max() < 1e-3  # OpenSim's constraint residual (8 digits in its files)
    p_os = dataclasses.replace(p, moments=p.moments + r)  # the moments OpenSim's point makes
    fp_os = c.build(p_os)
    assert np.abs(np.einsum("fev,fv->fe", fp_os.A, z_os) - fp_os.b).max() <= 1e-9
    assert np.all(z_os >= fp_os.lb - 1e-7) and np.all(z_os <= fp_os.ub + 1e-7)  # 8 digits
    best = solve(p_os, c)
    assert best.all_optimal and best.kkt_residuals.max() <= 1e-9
    gap = c.evaluate(p, a_os, x_os) - best.objective
    assert np.all(gap >= -1e-9), gap.min()  # never worse than OpenSim's point
    assert gap.max() < 1e-2 and np.all(gap / best.objective < 1e-6), gap.max()
    assert np.abs(best.forces - sol.forces).max() < 0.05
    # and the bar itself: met by every column but those this test explains
    std_force = read_storage(shared_path(*RES, f"{std}_force.sto"))
    force = _column_rms(res.labelled.force_file, std_force)
    assert len(force) == len(std_force.labels) == 48
    over = {k for k, v in force.items() if v >= 3.0}
    assert over <= set(sol.muscle_names), force  # muscles only: reserves, springs within 3 N
