"""The figures drawn in a child process (musclesolve.report.figure_process) and drawn once.

Behaviour only (no timings): the child's PNG bytes are those drawn in the process, a figure
that fails in the child is named in the error, a child that dies is said and the figures are
drawn in the process, a run without figures starts no child, and the joint-loading figures
are rendered once for both the PNG files and the report.
"""

from __future__ import annotations

import base64
import dataclasses

import numpy as np
import pandas as pd
import pytest

from musclesolve.demo.trial import demo_setup_path
from musclesolve.errors import InputError, MuscleSolveWarning
from musclesolve.io.results import write_results
from musclesolve.report import figure_process as fp
from musclesolve.table import Table
from musclesolve.trial.result_tables import TrialTables
from musclesolve.trial.results import TrialResults
from musclesolve.trial.run import read_any_setup, run


@pytest.fixture(scope="module")
def demo_results():
    return run(demo_setup_path(), write=False)


class _BrokenTables(TrialTables):
    """Tables whose reserve table raises (the ``checks`` figure reads it)."""

    @property
    def dof_summary(self) -> Table:
        if getattr(self.results, "error", "value") == "input":
            raise InputError("dof table: no column 'kind'")
        raise ValueError("the dof table is broken")


@dataclasses.dataclass(frozen=True, eq=False)
class _BrokenChecks(TrialResults):
    """Results whose reserve table raises: a bug stand-in; at module level, so that the child
    can unpickle it."""

    error: str = "value"

    @property
    def labelled(self) -> TrialTables:
        return _BrokenTables(self)


def _broken(results: TrialResults, error: str) -> _BrokenChecks:
    fields = {f.name: getattr(results, f.name) for f in dataclasses.fields(results) if f.init}
    return _BrokenChecks(**fields, error=error)


def test_the_child_draws_the_bytes_drawn_in_the_process(demo_results):
    child = fp.FigureProcess.start()
    assert child is not None
    with child:
        got = child.submit(demo_results).result()
    here = fp.run_pngs(demo_results)
    assert list(got.figures) == ["muscle_forces", "activations", "moments", "checks"]
    assert got.figures == here.figures and got.joint_loading == here.joint_loading == {}
    assert all(png[:8] == b"\x89PNG\r\n\x1a\n" for png in got.figures.values())


@pytest.mark.parametrize(("error", "raised"), [("value", fp.FigureProcessError),
                                               ("input", InputError)])  # fmt: skip
def test_a_figure_that_fails_in_the_child_is_named(demo_results, error, raised):
    broken = _broken(demo_results, error)
    with pytest.raises(ValueError, match="dof table"):  # in the process: the error itself
        fp.run_pngs(broken)
    child = fp.FigureProcess.start()
    assert child is not None
    with child, pytest.raises(raised, match=r"^figure checks\b") as info:
        child.submit(broken).result()
    assert "the dof table is broken" in str(info.value) or error == "input"
    if error == "input":
        assert str(info.value) == "figure checks: dof table: no column 'kind'"
    # the child's traceback is chained, naming where it was raised
    assert "dof_summary" in str(info.value.__cause__)


def test_a_child_that_dies_is_said_and_the_figures_drawn_here(demo_results):
    child = fp.FigureProcess.start()
    assert child is not None
    child._proc.kill()
    child._proc.wait()
    with pytest.warns(MuscleSolveWarning, match=r"figure process gave no figures \(exit code"):
        got = child.submit(demo_results).result()
    assert got == fp.run_pngs(demo_results)


_SHARED = """
import os, pickle, sys
from musclesolve.report import figure_process as fp
with open(sys.argv[1], "rb") as f:
    results = pickle.load(f)
if sys.argv[3] == "helper dies":
    fp._helper = lambda *args: os._exit(3)
part = fp._shared(results, fp.figure_jobs(results))
with open(sys.argv[2], "wb") as f:
    pickle.dump(part, f)
"""


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="Linux only")
@pytest.mark.parametrize("case", ["both draw", "helper dies"])
def test_the_figure_process_and_its_fork_draw_the_bytes_of_one_process(
    demo_results, tmp_path, case
):
    """The figure process shares the jobs with a fork of itself (fp._shared; run in a fresh
    process, as the figure process is, whatever the CPUs of this machine): the same PNG bytes
    in the same order as drawn in one process; a helper that dies is said and what it took is
    drawn by the figure process."""
    import os
    import pickle
    import subprocess
    import sys

    src, dst = tmp_path / "results.pickle", tmp_path / "part.pickle"
    src.write_bytes(pickle.dumps(demo_results))
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    subprocess.run([sys.executable, "-c", _SHARED, str(src), str(dst), case], env=env,
                   check=True, timeout=600)  # fmt: skip
    part = pickle.loads(dst.read_bytes())
    here = fp.run_pngs(demo_results)
    assert part.error is None
    assert list(part.pngs.figures) == list(here.figures) == fp.figure_jobs(demo_results)[:-1]
    assert part.pngs == here
    assert sorted(part.done) == sorted(fp.figure_jobs(demo_results))
    said = [message for _, category, message in part.said if category is MuscleSolveWarning]
    if case == "helper dies":
        assert said == [
            "the figure process's helper gave no figures (exit code 3): its figures drawn by "
            "the figure process"
        ]
    else:
        assert said == []


def test_of_two_processes_drawing_the_error_of_the_earlier_figure_is_raised():
    """fp._joined: the error that one process drawing the jobs in order would stop at (the
    earlier job's), the figures in the order of the jobs, the joint-loading figures of the
    process that drew them."""
    jobs = ["a", "b", "c", fp.JOINT_LOADING]
    one = fp._Part(["c", fp.JOINT_LOADING], fp.RunPngs({"c": b"C"}, {"k": b"K"}), [],
                   ("c", ValueError("c"), "tb c"))  # fmt: skip
    two = fp._Part(["a", "b"], fp.RunPngs({"b": b"B", "a": b"A"}, {}), [],
                   ("b", ValueError("b"), "tb b"))  # fmt: skip
    joined = fp._joined(jobs, one, two)
    assert joined.error is not None and joined.error[0] == "b"
    assert list(joined.pngs.figures) == ["a", "b", "c"]
    assert joined.pngs.joint_loading == {"k": b"K"}
    assert fp._joined(jobs, dataclasses.replace(one, error=None), two).error == two.error
    assert fp._joined(jobs, two, dataclasses.replace(one, error=None)).error == two.error


def test_a_run_writes_the_childs_pngs_and_one_without_figures_starts_none(
    demo_results, tmp_path, monkeypatch
):
    started = []
    start = fp.FigureProcess.start.__func__  # type: ignore[attr-defined]

    def counting(cls):
        started.append(1)
        return start(cls)

    monkeypatch.setattr(fp.FigureProcess, "start", classmethod(counting))
    setup = read_any_setup(demo_setup_path())
    no_figs = dataclasses.replace(setup, output_formats=("csv", "summary"))
    run(no_figs, output_dir=tmp_path / "a", figure_process=True)
    assert started == [] and not list((tmp_path / "a").glob("*.png"))
    figs = dataclasses.replace(setup, output_formats=("figures", "report"))
    r = run(figs, output_dir=tmp_path / "b", figure_process=True)
    assert started == [1]
    here = fp.run_pngs(r)
    report = (tmp_path / "b" / f"{r.name}_report.html").read_text()
    for name, png in here.figures.items():
        assert (tmp_path / "b" / f"{r.name}_{name}.png").read_bytes() == png
        assert base64.b64encode(png).decode("ascii") in report


def _with_joint_loading(results: TrialResults) -> TrialResults:
    """``results`` with a knee-compartment table and solution-space bands (the tables a
    joint-loading trial adds), so that the joint-loading figures are drawn."""
    t = pd.Index(np.asarray(results.time, dtype=np.float64), name="time_s")
    med = np.linspace(100.0, 600.0, t.size)
    comp = pd.DataFrame(
        {"medial_N": med, "lateral_N": 0.5 * med, "total_N": 1.5 * med,
         "adduction_moment_Nm": 0.01 * med},
        index=t,
    )  # fmt: skip
    m = results.solution.muscle_names[0]
    f = results.solution.forces[:, 0]
    bounds = pd.DataFrame({f"{m}_min_N": f - 5.0, f"{m}_max_N": f + 5.0}, index=t)
    return dataclasses.replace(
        results, extra_tables={"contact_knee_r_compartments": comp, "bounds_forces": bounds}
    )


def test_the_joint_loading_figures_are_drawn_once_for_files_and_report(
    demo_results, tmp_path, monkeypatch
):
    """Regression: the report's joint-loading section drew its figures again (a run rendered
    them twice, once for the PNG files and once for the report)."""
    from musclesolve.report import joint_loading

    calls = []
    figures = joint_loading.joint_loading_figures

    def counting(tables):
        calls.append(1)
        return figures(tables)

    monkeypatch.setattr(joint_loading, "joint_loading_figures", counting)
    r = _with_joint_loading(demo_results)
    write_results(r, tmp_path, formats=("figures", "report"))
    assert len(calls) == 1
    report = (tmp_path / f"{r.name}_report.html").read_text()
    for name in ("compartments_knee_r", "bounds_forces"):
        png = (tmp_path / f"{r.name}_joint_loading_{name}.png").read_bytes()
        assert base64.b64encode(png).decode("ascii") in report


def test_the_pngs_are_drawn_without_importing_matplotlib_figure():
    """The PNG files are rasterised without a Figure (report.panels.rasterize): a first trial
    does not pay for importing matplotlib.figure, Axes and the projections (0.15 s CPU)."""
    import subprocess
    import sys

    code = (
        "import sys; from musclesolve.demo.trial import demo_setup_path; "
        "from musclesolve.trial.run import run; "
        "from musclesolve.report.figure_process import run_pngs; "
        "pngs = run_pngs(run(demo_setup_path(), write=False)); "
        "assert len(pngs.figures) == 4, pngs.figures.keys(); "
        "print(sorted(m for m in ('matplotlib.figure', 'matplotlib.axes', 'matplotlib.pyplot') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_figure_process_warms_up_without_importing_matplotlib_figure():
    """The child's warm-up draws as figure_png draws (rasterised without a Figure), so it does
    not import matplotlib.figure, Axes and the projections either."""
    import subprocess
    import sys

    code = (
        "import sys; from musclesolve.report.figure_process import _warm_up; _warm_up(); "
        "print(sorted(m for m in ('matplotlib.figure', 'matplotlib.axes', 'matplotlib.pyplot') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
