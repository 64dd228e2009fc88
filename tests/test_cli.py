"""The command line: help, exit codes that tell success, bad input and solver failure apart, and
no partial outputs on failure."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import numpy as np
import pytest

from musclesolve import cli
from musclesolve.cli import EXIT_BAD_INPUT, EXIT_OK, EXIT_SOLVER, main
from musclesolve.demo.synthetic import write_moments_trial


def test_help_of_every_subcommand_says_what_it_does(capsys):
    for argv in (["--help"], ["run", "--help"], ["demo", "--help"], ["batch", "--help"]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 0
    out = capsys.readouterr().out
    assert "static optimisation" in out and "OpenSim setup XML" in out and "Dask" in out


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == EXIT_BAD_INPUT
    assert "usage: musclesolve" in capsys.readouterr().out


def test_run_a_net_moment_trial(tmp_path, capsys):
    setup = write_moments_trial(tmp_path, "t1", seed=3)
    assert main(["run", str(setup), "-o", str(tmp_path / "out")]) == EXIT_OK
    assert "Frames not optimal: 0" in capsys.readouterr().out
    assert (tmp_path / "out" / "t1_forces.csv").exists()


def test_missing_file_is_bad_input_with_a_one_line_message(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml")]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "nope.toml" in err and err.startswith("musclesolve: error")


def test_broken_inputs_are_bad_input_and_leave_no_outputs(tmp_path, capsys):
    for kind in ("missing_input", "unknown_muscle"):
        setup = write_moments_trial(tmp_path / kind, kind, broken=kind)
        out = tmp_path / kind / "out"
        assert main(["run", str(setup), "-o", str(out)]) == EXIT_BAD_INPUT
        assert not out.exists() or not any(out.iterdir())
    err = capsys.readouterr().err
    assert "not_a_muscle" in err  # the unknown muscle's column, by name


def test_unknown_criterion_and_solver_are_bad_input(tmp_path, capsys):
    setup = write_moments_trial(tmp_path, "t2", seed=1)
    text = setup.read_text()
    bad = tmp_path / "bad_criterion.toml"
    bad.write_text(text.replace("[optimization]", '[optimization]\ncriterion = "magic"'))
    assert main(["run", str(bad)]) == EXIT_BAD_INPUT
    assert "unknown criterion 'magic'" in capsys.readouterr().err
    bad2 = tmp_path / "bad_solver.toml"
    bad2.write_text(text.replace('solver = "auto"', 'solver = "nosuchsolver"'))
    assert main(["run", str(bad2), "-o", str(tmp_path / "o2")]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    # names the file and the solver, and lists what is available
    assert "bad_solver.toml" in err and "nosuchsolver" in err and "batched" in err


def test_strict_infeasible_trial_exits_with_solver_failure(tmp_path, capsys):
    setup = write_moments_trial(tmp_path, "t3", seed=2)
    moments = tmp_path / "t3_moments.sto"
    from musclesolve.io import read_storage, write_storage

    st = read_storage(moments)
    write_storage(moments, st.time, st.labels, np.asarray(st.data) * 1e4)  # far too strong
    assert main(["run", str(setup), "--strict", "-o", str(tmp_path / "o3")]) == EXIT_SOLVER
    assert "infeasible" in capsys.readouterr().err


def test_console_script_runs():
    r = subprocess.run(
        [sys.executable, "-m", "musclesolve.cli", "--help"], capture_output=True, text=True
    )
    assert r.returncode == 0 and "musclesolve" in r.stdout


def test_python_dash_m_musclesolve_is_the_command_line():
    """``python -m musclesolve`` (musclesolve/__main__.py) runs the same command line: its
    help, and its exit code for bad input."""
    r = subprocess.run(
        [sys.executable, "-m", "musclesolve", "--help"], capture_output=True, text=True
    )
    assert r.returncode == 0 and "usage: musclesolve" in r.stdout
    r = subprocess.run(
        [sys.executable, "-m", "musclesolve", "run", "no-such-setup.toml"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == EXIT_BAD_INPUT
    assert r.stderr.startswith("musclesolve: error:") and "no-such-setup.toml" in r.stderr


_COMMAND = """
import atexit, sys
class TornDown:  # says when the interpreter's teardown frees it
    def __del__(self):
        print("torn down")
kept = TornDown()
atexit.register(lambda: print("exit functions ran"))
from musclesolve.cli import main
code = main()
print("main returned")
sys.exit(code)
"""


def test_the_command_ends_a_run_without_teardown_after_its_exit_functions(tmp_path):
    """``musclesolve run`` as the command (``main()`` without argv) ends its process once the
    outputs are written (cli._end_process): the exit functions run (atexit: the start of a
    background compile), stdout, a pipe here and so block-buffered, is flushed whole, the
    exit code is kept, and the interpreter's teardown (which frees ``kept``) is skipped; a
    run through ``main(argv)`` returns (the other tests of this file)."""
    setup = write_moments_trial(tmp_path, "t4", seed=3)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-c", _COMMAND, "run", str(setup), "-o", str(out)],
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == EXIT_OK, r.stderr[-2000:]
    assert "Frames not optimal: 0" in r.stdout
    assert r.stdout.rstrip().endswith("exit functions ran")
    assert "main returned" not in r.stdout and "torn down" not in r.stdout
    assert (out / "t4_forces.csv").exists()
    r = subprocess.run([sys.executable, "-c", _COMMAND, "run", str(tmp_path / "nope.toml")],
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == EXIT_BAD_INPUT and "nope.toml" in r.stderr
    assert r.stdout.strip() == "exit functions ran"
    # another command ends as Python ends, and so does a run under a profiler (which writes
    # its results at the interpreter's exit: python -m cProfile)
    r = subprocess.run([sys.executable, "-c", _COMMAND], capture_output=True, text=True)
    assert r.returncode == EXIT_BAD_INPUT
    assert r.stdout.splitlines()[-3:] == ["main returned", "exit functions ran", "torn down"]
    profiled = _COMMAND.replace(
        "from musclesolve", "sys.setprofile(lambda *a: None)\nfrom musclesolve"
    )
    r = subprocess.run([sys.executable, "-c", profiled, "run", str(setup), "-o", str(out)],
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == EXIT_OK, r.stderr[-2000:]
    assert r.stdout.rstrip().endswith("main returned\nexit functions ran")


_BLAS_THREADS = """
import atexit, ctypes, os, sys
def said():  # the thread count of the OpenBLAS numpy loaded (the first such library mapped)
    with open("/proc/self/maps") as fh:
        libs = sorted({l.split()[-1] for l in fh if "openblas" in l.lower() and ".so" in l})
    lib = ctypes.CDLL(libs[0])
    get = next(getattr(lib, n) for n in ("scipy_openblas_get_num_threads64_",
               "openblas_get_num_threads64_", "openblas_get_num_threads") if hasattr(lib, n))
    print("blas threads", get(), os.environ.get("OPENBLAS_NUM_THREADS"))
atexit.register(said)
from musclesolve.cli import main
sys.exit(main())
"""


@pytest.mark.skipif(
    not sys.platform.startswith("linux") or (os.cpu_count() or 1) < 2,
    reason="reads the OpenBLAS of numpy's wheel through /proc/self/maps; needs ≥ 2 CPUs",
)
def test_the_command_runs_a_trial_with_one_blas_thread_unless_told(tmp_path):
    """``musclesolve run`` as the command sets ``OPENBLAS_NUM_THREADS=1`` before numpy is
    imported (cli._one_blas_thread: idle OpenBLAS workers spin on the cores the figure
    process and the geometry thread use), so numpy's OpenBLAS runs one thread; a thread count
    the user set is kept."""
    setup = write_moments_trial(tmp_path, "t5", seed=4)
    env = {k: v for k, v in os.environ.items() if k not in cli.BLAS_THREAD_VARIABLES}
    argv = [sys.executable, "-c", _BLAS_THREADS, "run", str(setup), "-o", str(tmp_path / "o")]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == EXIT_OK, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "blas threads 1 1"
    r = subprocess.run(
        argv, capture_output=True, text=True, timeout=600, env={**env, "OPENBLAS_NUM_THREADS": "2"}
    )
    assert r.returncode == EXIT_OK, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "blas threads 2 2"


def test_the_command_says_musclesolve_warnings_on_one_line(tmp_path, shared):
    """As the command, musclesolve's warnings are said as its errors are, ``musclesolve:
    warning: …`` on one line each, without Python's file, line and source line; under -q
    too (they are not progress). opensim-core's staticoptimization_spring_Setup.xml warns
    twice: its coordinates file's repeated row, and the force-set reserves its model holds."""
    setup = shared(
        "data", "opensim-core-tests", "Applications", "Analyze", "tests", "resources",
        "staticoptimization_spring_Setup.xml",
    )  # fmt: skip
    r = subprocess.run(
        [sys.executable, "-c", "from musclesolve.cli import main; main()", "-q", "run",
         str(setup), "-o", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert r.returncode == EXIT_OK, r.stderr[-2000:]
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 2, lines
    assert all(line.startswith("musclesolve: warning: ") for line in lines), lines
    assert "the same time as the next row" in lines[0]
    assert "force-set actuators not added" in lines[1] and "'lumbar_extension_reserve'" in lines[1]


def test_verbose_shows_musclesolve_stages_with_times_and_no_library_debug(tmp_path):
    """-vv: musclesolve's INFO (each stage's time) and DEBUG lines; matplotlib's and other
    libraries' debug output (findfont …) stays off."""
    from musclesolve.demo.trial import demo_setup_path

    proc = subprocess.run(
        [sys.executable, "-m", "musclesolve.cli", "-vv", "run", str(demo_setup_path()),
         "-o", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=600,
        env={**__import__("os").environ, "MPLBACKEND": "Agg"},
    )  # fmt: skip
    assert proc.returncode == EXIT_OK, proc.stderr[-2000:]
    err = proc.stderr
    for stage in ("model", "kinematics", "static optimisation", "checks"):
        assert re.search(rf"INFO musclesolve: trial gait_cycle: {stage} \d+\.\d\d s", err), stage
    assert "DEBUG musclesolve: step: model" in err
    assert "findfont" not in err and "DEBUG matplotlib" not in err
    assert (tmp_path / "out" / "gait_cycle_report.html").is_file()


def test_a_missing_default_format_is_said_once_with_the_install_command(monkeypatch, caplog):
    import dataclasses
    import importlib.util
    import logging

    from musclesolve.trial import run as trial_run
    from musclesolve.trial.setup import Setup

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda n, *a: None if n == "pyarrow" else real(n, *a)
    )
    monkeypatch.setattr(trial_run, "_SKIPPED_SAID", set())
    s = Setup(name="x")
    with caplog.at_level(logging.WARNING, logger="musclesolve"):
        assert "parquet" not in trial_run.writable_formats(s)
        assert "parquet" not in trial_run.writable_formats(s)
    msgs = [r.getMessage() for r in caplog.records if "pyarrow" in r.getMessage()]
    assert len(msgs) == 1 and "pip install 'musclesolve[parquet]'" in msgs[0]
    # asked for explicitly: kept (its writer then says what is missing, as an error)
    given = dataclasses.replace(s, output_formats=("csv", "parquet"), output_formats_given=True)
    assert trial_run.writable_formats(given) == ("csv", "parquet")
