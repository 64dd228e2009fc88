"""The trial layer and the command line that never lie: every bad input of issue #17 exits 2
with one line naming the file, key or value; no name leaves the output folder; no debris; the
OpenSim tools' own file names and column sets.

Each ``test_exit_2_*`` is a regression test for one case that used to exit 0 or 1 (or end in a
traceback)."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from musclesolve.cli import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_OK, main
from musclesolve.demo.synthetic import write_moments_trial
from musclesolve.errors import InputError
from musclesolve.io.storage import read_storage
from musclesolve.trial.run import TASK_FORMATS, run

from .conftest import shared_path

REF = ("reference", "opensim-4.6")


def _trial(tmp_path: Path, name: str = "t", **kw) -> Path:
    return write_moments_trial(tmp_path, name, seed=3, **kw)


def _edit(setup: Path, old: str, new: str, out: Path | None = None) -> Path:
    text = setup.read_text(encoding="utf-8")
    assert old in text, old
    dest = out or setup
    dest.write_text(text.replace(old, new, 1), encoding="utf-8")
    return dest


def _bad_input(argv: list[str], capsys, *must_name: str) -> str:
    """Runs the CLI, asserts exit 2 and one line ``musclesolve: error: …`` naming each of
    ``must_name``; returns the line."""
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == EXIT_BAD_INPUT, err
    assert err.startswith("musclesolve: error: ") and "\n" not in err, err
    for s in must_name:
        assert s in err, (s, err)
    return err


# ---------------------------------------------------------------------------- exit 2
@pytest.mark.parametrize(
    ("old", "new", "names"),
    [
        ('formats = ["csv", "parquet", "summary"]', "formats = inf", ("[output] formats", "inf")),
        ('formats = ["csv", "parquet", "summary"]', "formats = []", ("[output] formats",)),
        ('formats = ["csv", "parquet", "summary"]', 'formats = ["xls"]', ("xls",)),
        ("[output]", "[contact]\njoints = nan\n[output]", ("[contact] joints", "nan")),
        ('solver = "auto"', 'solver = "auto"\nreserves = {dof0 = "x"}', ("reserve", "'x'")),
        ('solver = "auto"', 'solver = "auto"\nsolver_settings = "abc"', ("solver_settings",)),
        ('solver = "auto"', 'solver = "auto"\nsolver_settings = [1.0, 0.0]', ("solver_settings",)),
        ('solver = "auto"', 'solver = "auto"\nsolver_settings = {tol = -1.0}', ("tol", "-1")),
        ('solver = "auto"', 'solver = "auto"\nsolver_settings = {tol = nan}', ("tol", "nan")),
        ('solver = "auto"', 'solver = "auto"\nsolver_settings = {max_iter = 0}', ("max_iter",)),
        (
            'solver = "auto"',
            'solver = "auto"\nactivation_bounds = [-1, 2]',
            ("activation_bounds", "[-1, 2]"),
        ),
        ('solver = "auto"', 'solver = "auto"\nstrict = "yes"', ("strict",)),
        ('name = "t"', 'name = "/../../x/ESC"', ("[trial] name", "ESC")),
        ('name = "t"', 'name = "../../etc/passwd"', ("[trial] name", "passwd")),
        ('name = "t"', 'name = ".hidden"', ("[trial] name",)),
        ("[output]", "[inputs]\ntime_range = [0.0, nan]\n[output]", ("time_range",)),
    ],
)
def test_exit_2_bad_setup_values(tmp_path, capsys, old, new, names):
    setup = _trial(tmp_path)
    text = setup.read_text()
    if new.startswith("[inputs]"):  # a second [inputs] table is a TOML error: merge it
        text = text.replace("[inputs]\n", "[inputs]\n" + new.split("\n")[1] + "\n", 1)
        setup.write_text(text)
    else:
        _edit(setup, old, new)
    _bad_input(["run", str(setup), "-o", str(tmp_path / "out")], capsys, "t.toml", *names)
    assert not (tmp_path / "out").exists()


def test_exit_2_quadprog_with_a_batched_setting(tmp_path, capsys):
    pytest.importorskip("quadprog")
    setup = _edit(
        _trial(tmp_path),
        'solver = "auto"',
        'solver = "quadprog"\nsolver_settings = {engine = "numpy"}',
    )
    _bad_input(["run", str(setup)], capsys, "engine", "quadprog")


def test_exit_2_invalid_utf8_setup(tmp_path, capsys):
    setup = _trial(tmp_path)
    data = setup.read_bytes().replace(b'name = "t"', b'name = "t\xed"')
    setup.write_bytes(data)
    _bad_input(["run", str(setup)], capsys, "t.toml", "UTF-8")


def test_exit_2_strength_that_is_not_a_number(tmp_path, capsys):
    setup = _trial(tmp_path)
    s = tmp_path / "t_strengths.csv"
    lines = s.read_text().splitlines()
    lines[1] = lines[1].split(",")[0] + ",27O0"
    s.write_text("\n".join(lines) + "\n")
    _bad_input(["run", str(setup), "-o", str(tmp_path / "o")], capsys, "t_strengths.csv", "27O0")


@pytest.mark.parametrize(
    ("content", "names"),
    [
        (b'{"name": "m\xed"}', ("UTF-8",)),
        (b"[1, 2]", ("JSON object",)),
        (b'{"format": 1}', ("musclesolve-model document",)),
        (b"{", ("not valid JSON",)),
        ("no_name", ("m.json",)),
        ("short_array", ("m.json",)),
    ],
)
def test_exit_2_bad_model_json(tmp_path, capsys, content, names):
    import json

    model = tmp_path / "m.json"
    if content in ("no_name", "short_array"):
        root = Path(__file__).resolve().parents[1]
        d = json.loads((root / "muscle_models" / "leg2d.json").read_text())
        if content == "no_name":
            del d["name"]
        else:
            d["bodies"][0]["mass_center"]["value"] = [0.1, 0.0]  # 2 of 3 components
        model.write_text(json.dumps(d))
    else:
        model.write_bytes(content)
    mot = tmp_path / "c.mot"
    mot.write_text("c\nversion=1\nnRows=1\nnColumns=2\ninDegrees=no\nendheader\ntime\tq\n0\t0\n")
    setup = tmp_path / "s.toml"
    setup.write_text('[model]\nfile = "m.json"\n[inputs]\ncoordinates = "c.mot"\n')
    _bad_input(["run", str(setup), "-o", str(tmp_path / "o")], capsys, "m.json", *names)


def test_exit_2_output_folder_is_a_file_before_any_work(tmp_path, capsys, monkeypatch):
    setup = _trial(tmp_path)
    blocker = tmp_path / "out"
    blocker.write_text("a file")
    import musclesolve.trial.run as trial_run

    def no_work(*a, **k):  # the check must come before the computation
        raise AssertionError("computed although the output folder cannot be written")

    monkeypatch.setattr(trial_run, "compute", no_work)
    _bad_input(["run", str(setup), "-o", str(blocker)], capsys, str(blocker), "existing file")
    _bad_input(["run", str(setup), "-o", str(blocker / "sub")], capsys, "existing file")


def test_exit_2_missing_input_named_before_the_model_is_built(tmp_path, capsys, monkeypatch):
    d = shared_path(*REF, "g10")
    setup = tmp_path / "s.toml"
    setup.write_text(
        f'[model]\nfile = "{d / "model.osim"}"\n[inputs]\ncoordinates = "nope.mot"\n'
        f'external_loads = "{d / "external_loads.xml"}"\n'
    )
    import musclesolve.trial.static_optimization as so

    def no_model(*a, **k):
        raise AssertionError("the model was built before the inputs were checked")

    monkeypatch.setattr(so, "_read_model", no_model)
    _bad_input(["run", str(setup)], capsys, "coordinates", "nope.mot", "does not exist")


def test_exit_2_entity_expansion_is_refused(tmp_path, capsys):
    bomb = tmp_path / "setup.xml"
    bomb.write_text(
        '<?xml version="1.0"?><!DOCTYPE l [<!ENTITY a "aaaaaaaaaa">'
        '<!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]>'
        "<OpenSimDocument><AnalyzeTool name='x'>&b;</AnalyzeTool></OpenSimDocument>"
    )
    _bad_input(["run", str(bomb)], capsys, "setup.xml", "DTD")


def test_exit_2_unsafe_analyze_tool_name(tmp_path, capsys):
    d = shared_path(*REF, "g10")
    text = (d / "setup_so_physiology_true.xml").read_text()
    bad = tmp_path / "bad.xml"
    bad.write_text(
        text.replace('<AnalyzeTool name="so_physiology_true">', '<AnalyzeTool name="../ESC">')
    )
    _bad_input(["run", str(bad), "-o", str(tmp_path / "o")], capsys, "bad.xml", "../ESC")
    assert not (tmp_path / "o").exists() and not (tmp_path / "ESC_summary.md").exists()


def test_output_path_stays_in_the_folder(tmp_path):
    from musclesolve.io.results import output_path

    assert output_path(tmp_path, "a_b.sto") == tmp_path.resolve() / "a_b.sto"
    for bad in ("../x", "/etc/passwd", "a/b", ".."):
        with pytest.raises(InputError, match="leave the output folder"):
            output_path(tmp_path, bad)


# ---------------------------------------------------------------------------- exit 3
def test_internal_error_is_one_line_and_traceback_only_with_v(tmp_path, capsys, monkeypatch):
    setup = _trial(tmp_path)
    import musclesolve.trial.run as trial_run

    def boom(*a, **k):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(trial_run, "compute", boom)
    assert main(["run", str(setup), "-o", str(tmp_path / "o")]) == EXIT_INTERNAL
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "internal error: ZeroDivisionError: a bug" in err
    assert "report" in err and "-v" in err
    assert main(["-v", "run", str(setup), "-o", str(tmp_path / "o")]) == EXIT_INTERNAL
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "boom" in err


# ---------------------------------------------------------------------------- outputs
def test_a_run_removes_stale_staging_folders_and_files_get_the_umask_mode(tmp_path):
    setup = _trial(tmp_path, formats=("sto", "csv", "summary"))
    out = tmp_path / "out"
    out.mkdir()
    # an interrupted run's staging folder: this host, a process that no longer exists
    p = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True)
    dead = int(p.stdout)
    from musclesolve.io.results import _stage_tag

    tag = _stage_tag().rsplit("-", 2)[0]
    stale = out / f"{tag}-{dead}-abcd1234"
    stale.mkdir()
    (stale / "t_forces.csv").write_text("half")
    alive = out / f"{tag}-{os.getpid()}-live0000"  # a live run's (this process): kept
    alive.mkdir()
    old = os.umask(0o022)
    try:
        run(setup, output_dir=out)
    finally:
        os.umask(old)
    assert not stale.exists() and alive.exists()
    files = [f for f in out.iterdir() if f.is_file()]
    assert files and {f.name for f in files} >= {"t_StaticOptimization_force.sto", "t_summary.md"}
    # 0666 less the umask 022, also for the .sto files written atomically (were 0600)
    assert {stat.S_IMODE(f.stat().st_mode) for f in files} == {0o644}


def test_every_task_declares_what_it_writes():
    from musclesolve.trial.inverse_dynamics import InverseDynamicsTaskResult
    from musclesolve.trial.joint_reaction import JointReactionTaskResult
    from musclesolve.trial.results import TrialResults

    assert TASK_FORMATS["static_optimization"] == TrialResults.supported_formats
    assert TASK_FORMATS["inverse_dynamics"] == InverseDynamicsTaskResult.supported_formats
    assert TASK_FORMATS["joint_reaction"] == JointReactionTaskResult.supported_formats


def test_a_format_the_task_cannot_write_is_refused_before_work(tmp_path):
    d = shared_path(*REF, "g10")
    setup = tmp_path / "id.toml"
    setup.write_text(
        f'[trial]\nname = "w"\ntask = "inverse_dynamics"\n[model]\nfile = "{d / "model.osim"}"\n'
        f'[inputs]\ncoordinates = "{d / "motion.mot"}"\n[output]\nformats = ["figures"]\n'
    )
    with pytest.raises(InputError, match="nothing a inverse dynamics task writes"):
        run(setup, output_dir=tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_so_setup_writes_opensims_files_and_columns(tmp_path):
    """The g10 AnalyzeTool setup writes <name>_StaticOptimization_force.sto and _activation.sto
    with OpenSim's column sets: the force file has the external loads' 18 columns after the
    actuators (47 in all), as OpenSim's ModelForces."""
    d = shared_path(*REF, "g10")
    res = run(d / "setup_so_physiology_true.xml", output_dir=tmp_path)
    force = read_storage(tmp_path / "so_physiology_true_StaticOptimization_force.sto")
    act = read_storage(tmp_path / "so_physiology_true_StaticOptimization_activation.sto")
    ref_f = read_storage(d / "so_physiology_true_force.sto")
    ref_a = read_storage(d / "so_physiology_true_activation.sto")
    assert force.labels == ref_f.labels and len(force.labels) == 47 - 1  # + time
    assert act.labels == ref_a.labels
    assert force.name == ref_f.name == "ModelForces"
    # the external loads are the same data OpenSim applied: GRF sampled with OpenSim's cubic
    # GCV splines at the same times; 1e-6 N / m / N·m is far below the data's 1e-4 precision
    ext = [c for c in ref_f.labels if c.startswith(("calcn_r_right_", "calcn_l_left_"))]
    assert len(ext) == 18
    got = force.columns(ext)
    want = ref_f.columns(ext)
    assert np.max(np.abs(got - want)) < 1e-6
    assert res.n_frames == 151 and res.n_frames_not_optimal == 0
    # the CSV tables carry units in their labels (the .sto files keep OpenSim's names)
    import pandas as pd

    fcsv = pd.read_csv(tmp_path / "so_physiology_true_forces.csv", index_col="time_s")
    assert "soleus_r_force_N" in fcsv.columns and "FX_force_N" in fcsv.columns  # PointActuator
    assert "MZ_moment_Nm" in fcsv.columns  # TorqueActuator
    assert "knee_angle_r_reserve_moment_Nm" in fcsv.columns  # CoordinateActuator, rotational
    mcsv = pd.read_csv(tmp_path / "so_physiology_true_moments.csv", index_col="time_s")
    assert "pelvis_tx_net_N" in mcsv.columns and "knee_angle_r_net_Nm" in mcsv.columns
    acsv = pd.read_csv(tmp_path / "so_physiology_true_activations.csv", index_col="time_s")
    assert "soleus_r_activation" in acsv.columns and "FX_control" in acsv.columns
    np.testing.assert_array_equal(fcsv["soleus_r_force_N"].to_numpy(), res.forces["soleus_r"])


def test_jr_setup_writes_opensims_reaction_loads_file(tmp_path):
    """``<name>_<analysis>_ReactionLoads.sto`` (JointReaction::printResults) for each of the
    setup's two analyses, with OpenSim's columns in OpenSim's order; the numbers are tested in
    test_joint_reaction_opensim.py."""
    d = shared_path(*REF, "g10")
    res = run(d / "setup_jr.xml", output_dir=tmp_path)
    files = sorted(p.name for p in tmp_path.iterdir())
    assert files == [
        "joint_reaction_child_ReactionLoads.sto",
        "joint_reaction_ground_ReactionLoads.sto",
    ]
    out = read_storage(tmp_path / files[0])
    ref = read_storage(d / "joint_reaction_child.sto")
    assert list(out.labels) == list(ref.labels) and out.name == ref.name
    assert res.n_frames == ref.time.size


def test_cli_runs_every_task_kind_and_prints_its_summary(tmp_path, capsys):
    d = shared_path(*REF, "g10")
    assert main(["run", str(d / "setup_id.xml"), "-o", str(tmp_path / "id")]) == EXIT_OK
    out = capsys.readouterr().out
    assert "Inverse dynamics: 151 frames" in out and "knee_angle_r_moment" in out
    assert (tmp_path / "id" / "inverse_dynamics.sto").is_file()


def test_solver_settings_checker_knows_the_batched_settings():
    from musclesolve.staticopt.backends.batched_ import DEFAULT_SETTINGS
    from musclesolve.trial.solver_settings import BATCHED_SETTINGS, check_solver_settings

    assert set(BATCHED_SETTINGS) == set(DEFAULT_SETTINGS)
    assert check_solver_settings("batched", {"tol": 1e-10, "engine": "numpy"}) == {
        "tol": 1e-10,
        "engine": "numpy",
    }
    with pytest.raises(InputError, match="colour is not a setting of the batched solver"):
        check_solver_settings("batched", {"colour": 1})
    with pytest.raises(InputError, match="engine must be one of"):
        check_solver_settings("auto", {"engine": "gpu"})


def test_setup_lists_the_criteria_staticopt_knows():
    from musclesolve.staticopt import criteria
    from musclesolve.trial import setup

    assert setup.CRITERIA == tuple(criteria.CRITERIA)


def test_messages_show_plain_numbers():
    """No ``np.float64(…)`` in messages: numbers as numbers."""
    from musclesolve.errors import plain
    from musclesolve.model.functions import SimmSpline
    from musclesolve.staticopt import criteria

    assert plain(np.float64(0.5)) == "0.5" and plain(np.int64(3)) == "3"
    assert plain((np.float64(-1.0), 1.0)) == "(-1, 1)" and plain(np.array([1.0, 2.5])) == "[1, 2.5]"
    with pytest.raises(InputError) as e:
        criteria.Composite(linear=np.float64(-1.0))
    assert "got (-1, 1, 0)" in str(e.value)
    from musclesolve.errors import ModelError

    with pytest.raises(ModelError) as e2:
        SimmSpline(x=np.array([0.0, 2.0, 1.0]), y=np.array([0.0, 1.0, 2.0]))
    assert "got [0, 2, 1]" in str(e2.value) and "np." not in str(e2.value)


class _Stream:
    """A text stream that says whether it is a terminal."""

    def __init__(self, tty: bool) -> None:
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty

    def write(self, s: str) -> int:
        return len(s)

    def flush(self) -> None:
        pass


@pytest.mark.parametrize("tty", [False, True])
def test_the_progress_bar_only_on_a_terminal_and_tqdm_imported_only_then(monkeypatch, tty):
    """The steps' bar is tqdm's on a terminal; on a file or a pipe there is none (tqdm's own
    ``disable=None`` rule) and tqdm is not imported for it (a regression test of the start-up
    time of a run whose standard error is not a terminal)."""
    from musclesolve.trial import progress

    monkeypatch.setattr(sys, "stderr", _Stream(tty))
    monkeypatch.delitem(sys.modules, "tqdm", raising=False)
    with progress.steps(2, "trial t") as step:
        step("a")
        step("b")
        assert (step._bar is not None) == tty
    assert ("tqdm" in sys.modules) == tty
    assert set(step.timings_s) == {"a", "b"}


def test_importing_the_model_and_the_so_task_imports_no_heavy_library():
    """``musclesolve.model`` and the SO task's module import neither SciPy, pandas,
    matplotlib nor Numba (each is imported where a run needs it: SciPy by the splines and the
    solver, pandas by the tables, matplotlib by the figures, Numba by the wrapping kernels);
    a regression test of the command line's start-up (issue #16)."""
    code = (
        "import sys; import musclesolve.model, musclesolve.trial.static_optimization; "
        "print(sorted(m for m in ('scipy', 'pandas', 'matplotlib', 'numba') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
