"""Tests of musclesolve.batch: many trials on Dask (LocalCluster and an external scheduler).

The trials are generated in tmp_path by :func:`musclesolve.demo.synthetic.write_moments_trial`
(moments-mode, feasible by construction, different seeds and sizes so that a mix-up of trials
shows), plus trials broken on purpose (a moment-arm column naming an unknown muscle, a missing
strengths file).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest

from musclesolve.batch import (
    MARKER_NAME,
    ManifestError,
    markers,
    read_manifest,
    run_many,
    trial_hash,
)
from musclesolve.batch import run as batch
from musclesolve.cli import main
from musclesolve.demo.synthetic import write_moments_trial
from musclesolve.errors import InputError
from musclesolve.staticopt import available_backends
from musclesolve.trial.run import run
from musclesolve.trial.setup import read_setup

distributed = pytest.importorskip("distributed")

# (name, seed, n_frames, n_dofs, n_muscles): 2–3 dofs, 4–6 muscles, a few dozen frames
GOOD = [
    ("walk_a", 1, 30, 2, 4),
    ("walk_b", 2, 40, 3, 6),
    ("walk_c", 3, 25, 3, 5),
    ("walk_d", 4, 36, 2, 6),
]
# An exact active-set QP method when installed, so that these tests of the batch runner do not
# depend on the convergence of the iterative default solver (tested in test_staticopt_*).
SOLVER = "quadprog" if "quadprog" in available_backends() else "auto"
# The batch runs the same code on the same inputs in another process; only the floating-point
# summation order may differ (BLAS threads: Dask's workers run single-threaded BLAS), so results
# agree to round-off: 1e-12 relative, and 1e-9 absolute (N for forces, 1 for activations) for
# values that are zero in exact arithmetic (seen: 0 vs 6.5e-15 N) — many orders of magnitude
# below any force or activation difference that matters, and far below a mixed-up trial.
RTOL = 1e-12
ATOL = 1e-9


def _write_trials(folder: Path, *, broken: bool = True) -> dict[str, Path]:
    setups = {
        name: write_moments_trial(
            folder,
            name,
            seed=seed,
            n_frames=nf,
            n_dofs=nd,
            n_muscles=nm,
            formats=("csv", "parquet", "summary"),
            solver=SOLVER,
        )
        for name, seed, nf, nd, nm in GOOD
    }
    if broken:
        setups["broken"] = write_moments_trial(
            folder, "broken", seed=9, solver=SOLVER, broken="unknown_muscle"
        )
    return setups


def _csv_manifest(path: Path, setups: dict[str, Path]) -> Path:
    lines = ["setup,name"] + [f"{os.path.relpath(p, path.parent)},{n}" for n, p in setups.items()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _assert_same_as_pipeline(out: Path, name: str, setup: Path) -> None:
    expected = run(read_setup(setup), write=False).tables()
    for table in ("forces", "activations"):
        got = pd.read_parquet(out / f"{name}_{table}.parquet")
        pd.testing.assert_frame_equal(got, expected[table], check_exact=False, rtol=RTOL, atol=ATOL)


@pytest.fixture
def trials(tmp_path: Path) -> tuple[Path, dict[str, Path]]:
    setups = _write_trials(tmp_path / "trials")
    return _csv_manifest(tmp_path / "manifest.csv", setups), setups


# ------------------------------------------------------------------ LocalCluster (the default)
@pytest.mark.slow
def test_local_cluster_results_failures_resume_and_force(trials, tmp_path):
    manifest, setups = trials
    root = tmp_path / "out"
    report = run_many(manifest, output_root=root, n_workers=2, progress=False)

    # the broken trial is reported by name with its error; the others carry on
    assert [t.name for t in report.trials] == [*(g[0] for g in GOOD), "broken"]
    assert [t.name for t in report.failed] == ["broken"], report.summary_text()
    bad = report["broken"]
    assert bad.error_type == "InputError"
    assert "not_a_muscle" in (bad.error or "")
    assert report.exit_code == 1
    for name, _, n_frames, _, n_muscles in GOOD:
        t = report[name]
        assert t.status == "ok", t.error
        assert t.frames == n_frames and t.frames_not_optimal == 0
        assert len(t.peak_force_N) == n_muscles
        _assert_same_as_pipeline(root / name, name, setups[name])
        # the marker is written after the results it vouches for
        marker = root / name / MARKER_NAME
        m = json.loads(marker.read_text())
        assert m["content_hash"] == trial_hash(report_setup(setups[name], name))
        newest = max((root / name / f).stat().st_mtime_ns for f in m["files"])
        assert marker.stat().st_mtime_ns >= newest
    assert not (root / "broken" / MARKER_NAME).exists()

    # the combined summary, CSV and Parquet
    summary = pd.read_csv(root / "batch_summary.csv", index_col="trial")
    assert list(summary.index) == [t.name for t in report.trials]
    assert summary.loc["broken", "status"] == "failed"
    assert "not_a_muscle" in str(summary.loc["broken", "error"])
    assert summary.loc["walk_b", "frames"] == 40
    assert summary.loc["walk_a", "peak_force_N_m0"] == pytest.approx(
        report["walk_a"].peak_force_N["m0"],
        rel=1e-15,  # written with full precision
    )
    assert pd.isna(summary.loc["walk_a", "peak_force_N_m5"])  # walk_a has 4 muscles
    pq = pd.read_parquet(root / "batch_summary.parquet")
    assert list(pq.index) == list(summary.index)
    # the index page: one row per trial (these trials write no report: no links)
    index = (root / "index.html").read_text()
    assert index.count("<tr><td>") == len(report.trials)
    assert "<a href=" not in index and "walk_b" in index

    # second run: unchanged trials are skipped; a trial whose input changed reruns
    strengths = setups["walk_c"].parent / "walk_c_strengths.csv"
    st = pd.read_csv(strengths)
    st.loc[st["muscle"] == "m0", "strength_N"] *= 1.5  # stronger: still feasible
    st.to_csv(strengths, index=False)
    forces_before = (root / "walk_a" / "walk_a_forces.parquet").stat().st_mtime_ns
    again = run_many(manifest, output_root=root, n_workers=2, progress=False)
    status = {t.name: t.status for t in again.trials}
    assert status == {
        "walk_a": "skipped",
        "walk_b": "skipped",
        "walk_c": "ok",
        "walk_d": "skipped",
        "broken": "failed",
    }, again.summary_text()
    assert (root / "walk_a" / "walk_a_forces.parquet").stat().st_mtime_ns == forces_before
    assert again["walk_a"].frames == 30  # figures of a skipped trial come from its marker
    _assert_same_as_pipeline(root / "walk_c", "walk_c", setups["walk_c"])

    # --force reruns everything
    forced = run_many(manifest, output_root=root, n_workers=2, force=True, progress=False)
    assert [t.status for t in forced.trials] == ["ok"] * 4 + ["failed"], forced.summary_text()
    assert (root / "walk_a" / "walk_a_forces.parquet").stat().st_mtime_ns > forces_before


def report_setup(setup_file: Path, name: str):
    """The setup as the batch runs it (the manifest's name)."""
    import dataclasses

    return dataclasses.replace(read_setup(setup_file), name=name)


# ------------------------------------------------------------------ an external cluster
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _dask_cli(sub: str) -> list[str]:
    exe = Path(sys.executable).with_name("dask")
    if exe.exists():
        return [str(exe), sub]
    module = {
        "scheduler": "distributed.cli.dask_scheduler",
        "worker": "distributed.cli.dask_worker",
    }
    return [sys.executable, "-m", module[sub]]


@pytest.fixture
def external_cluster(tmp_path: Path) -> Iterator[str]:
    """A scheduler and two single-threaded worker processes on 127.0.0.1, started from the CLI."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path / "dask_logs"
    logs.mkdir()
    procs: list[subprocess.Popen] = []
    with contextlib.ExitStack() as stack:

        def start(cmd: list[str], log: str) -> None:
            fh = stack.enter_context(open(logs / log, "wb"))
            procs.append(subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, cwd=tmp_path))

        try:
            start(
                [
                    *_dask_cli("scheduler"),
                    "--host",
                    "127.0.0.1",
                    "--port",
                    str(port),
                    "--no-dashboard",
                ],
                "scheduler.log",
            )
            start(
                [
                    *_dask_cli("worker"),
                    address,
                    "--host",
                    "127.0.0.1",
                    "--nworkers",
                    "2",
                    "--nthreads",
                    "1",
                    "--no-dashboard",
                    "--local-directory",
                    str(tmp_path / "dask_workers"),
                ],
                "workers.log",
            )
            deadline = time.monotonic() + 60  # bounded wait for the scheduler and both workers
            while True:
                try:
                    with distributed.Client(address, timeout=5) as c:
                        c.wait_for_workers(2, timeout=max(1.0, deadline - time.monotonic()))
                    break
                except (OSError, TimeoutError):
                    if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
                        raise RuntimeError(
                            "dask cluster did not start: "
                            + " | ".join(f.read_text()[-500:] for f in logs.iterdir())
                        ) from None
                    time.sleep(0.5)
            yield address
        finally:
            # a clean shutdown (scheduler and workers exit on their own; a SIGTERM during the
            # nanny's graceful close can leave a worker hanging), then bounded escalation
            with contextlib.suppress(Exception):
                with distributed.Client(address, timeout=5) as c:
                    c.shutdown()
            for p in reversed(procs):  # workers first, then the scheduler
                for stop, wait_s in ((None, 15), (p.terminate, 10), (p.kill, 10)):
                    if stop is not None:
                        stop()
                    try:
                        p.wait(timeout=wait_s)
                        break
                    except subprocess.TimeoutExpired:
                        continue


@pytest.mark.slow
def test_cli_on_external_scheduler(trials, tmp_path, external_cluster, capsys):
    manifest, setups = trials
    root = tmp_path / "cli_out"
    args = ["batch", str(manifest), "--output", str(root), "--scheduler", external_cluster]
    assert main(args) == 1  # one trial failed
    out, err = capsys.readouterr()
    assert "broken" in err and "InputError" in err and "not_a_muscle" in err
    assert "4 ran, 0 skipped (current), 1 failed" in out, out + err
    for name, *_ in GOOD:
        _assert_same_as_pipeline(root / name, name, setups[name])

    # a TOML manifest of the good trials only: defaults + per-trial files; exit 0
    lines = ['[defaults.output]\nformats = ["csv", "parquet"]\n']
    for name, *_ in GOOD:
        rel = os.path.relpath(setups[name].parent, tmp_path)
        lines.append(
            f'[[trial]]\nname = "{name}"\n[trial.inputs]\nmoments = "{rel}/{name}_moments.sto"\n'
            f'moment_arms = "{rel}/{name}_moment_arms.csv"\n'
            f'strengths = "{rel}/{name}_strengths.csv"\n'
        )
    toml = tmp_path / "manifest.toml"
    toml.write_text("\n".join(lines), encoding="utf-8")
    root2 = tmp_path / "toml_out"
    args2 = ["-q", "batch", str(toml), "--output", str(root2), "--scheduler", external_cluster]
    assert main(args2) == 0
    for name, *_ in GOOD:
        _assert_same_as_pipeline(root2 / name, name, setups[name])
        assert not (root2 / name / f"{name}_summary.md").exists()  # formats from [defaults]
    assert main(args2) == 0
    summary = pd.read_csv(root2 / "batch_summary.csv", index_col="trial")
    assert set(summary["status"]) == {"skipped"}
    assert main([*args2, "--force"]) == 0
    summary = pd.read_csv(root2 / "batch_summary.csv", index_col="trial")
    assert set(summary["status"]) == {"ok"}


# ------------------------------------------------------------------ manifests (no cluster)
def test_toml_manifest_layers_and_relative_paths(tmp_path):
    setups = _write_trials(tmp_path / "data", broken=False)
    (tmp_path / "base.toml").write_text(
        '[optimization]\nreserves = 5.0\nsolver = "batched"\nstrict = true\n'
        '[output]\nformats = ["csv"]\n'
    )
    (tmp_path / "m.toml").write_text(
        '[defaults]\nsetup = "base.toml"\n[defaults.optimization]\nreserves = 2.0\n\n'
        '[[trial]]\nsetup = "data/walk_a.toml"\n\n'
        '[[trial]]\nname = "b2"\nsetup = "data/walk_b.toml"\noutput = "elsewhere/b"\n'
        "[trial.optimization]\nreserves = 3.0\n"
        '[trial.inputs]\nstrengths = "data/walk_a_strengths.csv"\n'
    )
    a, b = read_manifest(tmp_path / "m.toml", output_root=tmp_path / "root")
    assert a.setup is not None and b.setup is not None
    assert a.name == "walk_a" and a.output_dir == tmp_path / "root" / "walk_a"
    assert a.setup.reserves == 2.0  # defaults' sections override the defaults' setup file
    assert a.setup.strict is True  # from the defaults' setup file
    assert a.setup.solver == SOLVER  # the trial's setup file overrides the defaults
    # the trial's setup file overrides the defaults ([output] formats of the generated setup)
    assert a.setup.output_formats == ("csv", "parquet", "summary")
    assert a.setup.moments == setups["walk_a"].parent / "walk_a_moments.sto"  # rel. to its file
    assert b.name == "b2" and b.setup.name == "b2"
    assert b.output_dir == tmp_path / "elsewhere" / "b"
    assert b.setup.reserves == 3.0  # the trial's sections override everything
    assert b.setup.strengths == tmp_path / "data" / "walk_a_strengths.csv"  # rel. to manifest
    assert b.setup.moment_arms == tmp_path / "data" / "walk_b_moment_arms.csv"


def test_folder_manifest_and_unreadable_setup_is_a_failing_trial(tmp_path):
    _write_trials(tmp_path, broken=False)
    (tmp_path / "zz_bad.toml").write_text("[inputs\n")  # not TOML
    ts = read_manifest(tmp_path)
    assert [t.name for t in ts] == ["walk_a", "walk_b", "walk_c", "walk_d", "zz_bad"]
    assert ts[0].output_dir == tmp_path / "batch_results" / "walk_a"
    assert ts[-1].setup is None and ts[-1].error is not None
    assert ts[-1].error[0] == "InputError" and "not valid TOML" in ts[-1].error[1]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("file,name\na.toml,a\n", "needs a column 'setup'"),
        ("setup,colour\na.toml,red\n", "unknown column"),
        ("setup,name\ndata/walk_a.toml,x\ndata/walk_b.toml,x\n", "used twice"),
        ("setup\n\n", "no trials"),
    ],
)
def test_bad_csv_manifest_is_exit_2(tmp_path, capsys, text, match):
    _write_trials(tmp_path / "data", broken=False)
    m = tmp_path / "m.csv"
    m.write_text(text)
    with pytest.raises(ManifestError, match=match):
        read_manifest(m)
    assert main(["-q", "batch", str(m)]) == 2
    assert match in capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[defaults]\n", "one or more \\[\\[trial\\]\\]"),
        ('[[trial]]\nname = "a"\ncolour = "red"\n', "unknown key 'colour'"),
        ('[[trial]]\nname = "a/b"\nsetup = "x.toml"\n', "is not a plain file name"),
        ("[settings]\n", "unknown key"),
        ("[[trial]\n", "not valid TOML"),
        ('[trial]\nname = "a"\n[inputs]\nmoments = "m.sto"\n', "looks like a setup file"),
    ],
)
def test_bad_toml_manifest(tmp_path, text, match):
    m = tmp_path / "m.toml"
    m.write_text(text)
    with pytest.raises(ManifestError, match=match):
        read_manifest(m)


def test_missing_manifest_and_bad_workers(tmp_path):
    with pytest.raises(ManifestError, match="does not exist"):
        read_manifest(tmp_path / "nope.csv")
    with pytest.raises(InputError, match="at least 1"):
        run_many(tmp_path / "nope.csv", n_workers=0)


def test_missing_dask_is_a_clear_input_error(trials, monkeypatch):
    manifest, _ = trials
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed → ImportError
    with pytest.raises(InputError, match=r"musclesolve\[batch\]"):
        run_many(manifest, progress=False)


# ------------------------------------------------------------------ hashing and one trial
def test_hash_follows_inputs_and_settings(tmp_path):
    import dataclasses

    p = write_moments_trial(tmp_path, "h", seed=5)
    s = read_setup(p)
    h0 = trial_hash(s)
    assert trial_hash(read_setup(p)) == h0  # deterministic
    assert trial_hash(dataclasses.replace(s, reserves=1.0)) != h0
    assert trial_hash(dataclasses.replace(s, output_folder=tmp_path / "x")) == h0  # not an input
    arms = tmp_path / "h_moment_arms.csv"
    arms.write_bytes(arms.read_bytes() + b"\n")
    assert trial_hash(s) != h0  # one byte of one input file
    arms.unlink()
    assert trial_hash(s) != h0  # missing is hashed too (no crash)


def test_hash_covers_the_data_file_of_external_loads(tmp_path):
    from musclesolve.trial.setup import Setup

    (tmp_path / "grf.mot").write_text("a\n")
    (tmp_path / "loads.xml").write_text(
        "<OpenSimDocument><ExternalLoads><datafile>grf.mot</datafile></ExternalLoads>"
        "</OpenSimDocument>"
    )
    s = Setup(
        name="x",
        model=tmp_path / "m.osim",
        coordinates=tmp_path / "q.mot",
        external_loads=tmp_path / "loads.xml",
    )
    assert tmp_path / "grf.mot" in markers.input_files(s)
    h0 = trial_hash(s)
    (tmp_path / "grf.mot").write_text("b\n")  # only the GRF data changed
    assert trial_hash(s) != h0


def test_run_trial_in_process_marker_and_skip(tmp_path):
    p = write_moments_trial(tmp_path, "one", seed=6, solver=SOLVER)
    s = read_setup(p)
    out = tmp_path / "res"
    first = batch.run_trial(s, out)
    assert first.status == "ok" and first.frames == 40
    assert batch.run_trial(s, out).status == "skipped"
    (out / "one_forces.csv").unlink()  # a result file gone: the marker no longer vouches
    assert batch.run_trial(s, out).status == "ok"
    assert batch.run_trial(s, out, force=True).status == "ok"
    bad = batch.run_trial(
        read_setup(write_moments_trial(tmp_path, "b", broken="missing_input")), tmp_path / "bres"
    )
    assert bad.status == "failed" and bad.error_type == "InputError"
    assert "does not exist" in (bad.error or "") and bad.traceback
    assert not (tmp_path / "bres" / MARKER_NAME).exists()


def test_run_trial_hands_its_pending_compiles_over_before_it_returns(tmp_path, monkeypatch):
    """A Dask worker may be ended without its exit handlers: each trial starts the background
    compile of what it ran interpreted itself, succeeded or failed."""
    from musclesolve.model import compiled

    calls: list[bool] = []
    monkeypatch.setattr(compiled, "start_background_compiles", lambda: calls.append(True) or [])
    s = read_setup(write_moments_trial(tmp_path, "one", seed=6, solver=SOLVER))
    assert batch.run_trial(s, tmp_path / "res").status == "ok" and calls == [True]
    bad = read_setup(write_moments_trial(tmp_path, "b", broken="missing_input"))
    assert batch.run_trial(bad, tmp_path / "bres").status == "failed" and calls == [True, True]


def test_run_trial_of_an_inverse_dynamics_setup(tmp_path):
    """Regression: an ID trial was reported failed after writing its output
    ('InverseDynamicsResult' object has no attribute 'solution')."""
    from musclesolve.trial.run import read_any_setup

    from .conftest import shared_path

    s = read_any_setup(shared_path("reference", "opensim-4.6", "g10", "setup_id.xml"))
    out = tmp_path / "id"
    o = batch.run_trial(s, out)
    assert o.status == "ok", o.error
    assert o.frames == 151 and o.frames_not_optimal == 0 and o.peak_force_N == {}
    assert (out / "inverse_dynamics.sto").is_file()
    marker = json.loads((out / MARKER_NAME).read_text())
    assert marker["files"] == ["inverse_dynamics.sto"]
    assert batch.run_trial(s, out).status == "skipped"


def test_setups_sharing_a_tool_name_are_told_apart_by_their_file(tmp_path):
    """An OpenSim habit: copy a setup, change the times; both keep the AnalyzeTool's name."""
    one = write_moments_trial(tmp_path / "d", "walk", seed=1, solver=SOLVER)
    two = tmp_path / "d" / "walk_late.toml"
    two.write_text(one.read_text(encoding="utf-8"), encoding="utf-8")
    trials = read_manifest(tmp_path / "d", output_root=tmp_path / "out")
    assert [t.name for t in trials] == ["walk-walk", "walk-walk_late"]
    assert [t.output_dir.name for t in trials] == ["walk-walk", "walk-walk_late"]
    assert all(t.setup is not None and t.setup.name == "walk" for t in trials)  # file prefix


def test_a_second_batch_into_the_same_root_is_refused_clearly(tmp_path):
    from musclesolve.io.lock import folder_lock

    root = tmp_path / "root"
    code = (
        "import sys, time\n"
        "from musclesolve.io.lock import folder_lock\n"
        "with folder_lock(sys.argv[1]):\n"
        "    print('locked', flush=True)\n"
        "    time.sleep(60)\n"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", code, str(root)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        with pytest.raises(InputError, match=rf"another musclesolve batch \(pid {holder.pid}\)"):
            with folder_lock(root):
                pass
        p = write_moments_trial(tmp_path / "d", "x", seed=1, solver=SOLVER)
        with pytest.raises(InputError, match="another musclesolve batch"):
            run_many([p], output_root=root, progress=False)
    finally:
        holder.kill()
        holder.wait()
    with folder_lock(root):  # released when its holder died
        pass
