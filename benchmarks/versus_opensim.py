"""Benchmark: musclesolve versus OpenSim 4.6, one run, same machine, same trial and settings.

For gait10dof18musc (g10), gait2392 and RajagopalLaiUhlrich2023 running (rlu-run; 80 muscles,
wrapping) (../shared/reference/opensim-4.6/{g10,g2392,rlu-run}), with the case's
``setup_so_physiology_true.xml`` (AnalyzeTool + StaticOptimization, low-pass, reserve
actuators) and ``setup_id.xml``:

- **whole SO trial, as the user sees it** (the headline): ``musclesolve run
  setup_so_physiology_true.xml -o DIR`` with no options, a fresh process from the setup file to
  the written default outputs (tables, figures), versus OpenSim's AnalyzeTool on the same setup
  in a fresh process (``import opensim``, the tool, ``run()``, its outputs written) — wall
  time of each process, in the same run (``--whole-repeat`` rounds, alternating; the first
  round of ours is reported apart: it may fill caches, e.g. a model build cache);

- inverse dynamics: OpenSim's InverseDynamicsTool run (whole tool / frame) versus our ID
  evaluation for all frames;
- geometry: OpenSim's ``getLength`` + ``computeMomentArm`` loop over muscles × coordinates
  (per frame) versus our lengths, speeds and moment arms for all frames;
- static optimisation: OpenSim's AnalyzeTool run (whole tool / frame) versus ours; the largest
  force [N] and activation differences between the two results of this run.

Ours is also reported as the **SO pipeline in this process** (reading the files, building the
CasADi functions, kinematics, ID, geometry, strength, solve; no outputs) and as the
**per-frame marginal** cost with the functions prebuilt, with the default settings (what
``musclesolve run`` does with no options: ``compile`` as ``MUSCLESOLVE_COMPILE`` leaves it,
the label says which) and, labelled as an option, compiled to C (``compile = true``:
musclesolve.model.compiled, cached on disk; the compile time of the first build is printed
separately). The static optimisation step is geometry + strength + actuator matrix + solve;
OpenSim's per-frame SO is its AnalyzeTool ``run()`` (inside the fresh process) / frames. The
marginal steps are timed in every ``--whole-repeat`` round, after that round's OpenSim run,
and each step's best of all rounds is reported, as OpenSim's best round is: both sides are
then measured across the same stretch of time (one window of ours alone could be caught whole
by a slow spell of a shared machine).

OpenSim's pip wheel bundles its own CasADi library (for Moco), which cannot be loaded into the
same process as the ``casadi`` package; so the OpenSim part runs in a child process of this run
(``--opensim-python``, default: this interpreter if it can import opensim, else
``$MUSCLESOLVE_OPENSIM_PYTHON``), on the same machine and the same files, and writes its
results to a temporary folder. Without a Python that imports ``opensim`` the figures recorded
in ../shared/DESIGN.md are printed instead, labelled "recorded".
Run: ``python benchmarks/versus_opensim.py``. Results: benchmarks/results/versus_opensim.{csv,md}.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REF = (ROOT / ".." / "shared" / "reference" / "opensim-4.6").resolve()
RESULTS = ROOT / "benchmarks" / "results"
#: compiled and interpreted geometry must agree to this [m] for the compiled rows to be shown
GEOMETRY_AGREE_M = 1e-9
#: IPOPT tolerance of the optional second, untimed OpenSim SO run (``--tight``; the setups' 1e-4)
TIGHT_CONVERGENCE = 1e-6
#: OpenSim 4.6 figures recorded in ../shared/DESIGN.md ("Speed"), ms per frame.
RECORDED_MS = {
    "g10": {"id": 1.5, "geometry": 10.0, "so": 22.0},
    "g2392": {"id": 1.5, "geometry": 311.0, "so": 190.0},
    "rlu-run": {"id": 1.5, "geometry": 600.0, "so": 1006.0},  # rlu-run/README.md: 72.4 s / 72
}


def _default_label() -> str:
    """The settings of the default rows: what `musclesolve run` does without options."""
    from musclesolve.model.compiled import compile_setting

    setting = compile_setting(None)
    return f"defaults (compile={setting if isinstance(setting, str) else str(setting).lower()})"


def _compiled_count(*functions: Any) -> str:
    """How many of ``functions`` run as compiled C (loaded from the cache: casadi.external)."""
    n = sum(f.class_name() != "SXFunction" for f in functions)
    return f"{n} of {len(functions)} functions compiled (from the cache)"


#: the fresh OpenSim process of the "whole SO trial" row: wall time is measured outside;
#: inside, the AnalyzeTool's run() alone (its per-frame SO)
OPENSIM_SO_PROCESS = """
import json, os, sys, time
import opensim
case, out = sys.argv[1], sys.argv[2]
os.chdir(case)
tool = opensim.AnalyzeTool("setup_so_physiology_true.xml")
tool.setResultsDir(out)
t0 = time.perf_counter()
tool.run()
run_s = time.perf_counter() - t0
with open(os.path.join(out, "opensim_so.json"), "w") as f:
    json.dump({"run_s": run_s, "name": tool.getName()}, f)
"""


def _best(fn: Callable[[], Any], repeat: int) -> float:
    fn()
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


@contextlib.contextmanager
def _cwd(path: Path) -> Iterator[None]:
    old = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


# ------------------------------------------------------------------------------- OpenSim
def _opensim_tight_run(opensim: Any, case: str, outdir: Path) -> None:
    """OpenSim's SO once more (not timed) with IPOPT asked for ``TIGHT_CONVERGENCE`` instead of
    the setup's 1e-4: how far OpenSim's default answer is from the optimum of its own problem.

    The property has to be in the setup file (set through the API after loading, the tool runs
    with the file's value), so the case folder is copied and its setup edited. OpenSim's IPOPT
    reports failure on most frames at this tolerance and keeps its last iterate."""
    import re
    import shutil

    work = outdir / "case"
    shutil.copytree(REF / case, work)
    setup = work / "setup_so_physiology_true.xml"
    text = setup.read_text()
    text = re.sub(
        r"<optimizer_convergence_criterion>[^<]*<",
        f"<optimizer_convergence_criterion>{TIGHT_CONVERGENCE:g}<",
        text,
    )
    text = re.sub(r"<optimizer_max_iterations>[^<]*<", "<optimizer_max_iterations>1000<", text)
    setup.write_text(text)
    with _cwd(work):
        tool = opensim.AnalyzeTool(setup.name)
        tool.setResultsDir(str(outdir))
        tool.run()


def _opensim_worker(case: str, outdir: Path, tight: bool = False) -> None:
    """Child process: OpenSim only (no casadi). Times ID and geometry; writes JSON."""
    import json

    import opensim

    opensim.Logger.setLevelString("error")
    with contextlib.suppress(Exception):
        opensim.Logger.removeFileSink()
    res: dict[str, Any] = {}
    with _cwd(REF / case):
        tool = opensim.InverseDynamicsTool("setup_id.xml")
        tool.setResultsDir(str(outdir))
        t0 = time.perf_counter()
        tool.run()
        res["id_s"] = time.perf_counter() - t0
    if tight:
        _opensim_tight_run(opensim, case, outdir / "tight")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from geometry import opensim_geometry_s_per_frame  # the same loop as benchmarks/geometry.py

    res["geometry_s_per_frame"] = opensim_geometry_s_per_frame(opensim, REF / case)
    (outdir / "opensim.json").write_text(json.dumps(res))


def _opensim_python(explicit: str | None) -> str | None:
    import subprocess
    import sys

    cands = (
        [explicit] if explicit else [sys.executable, os.environ.get("MUSCLESOLVE_OPENSIM_PYTHON")]
    )
    for py in cands:
        if py and Path(py).exists():
            r = subprocess.run([py, "-c", "import opensim"], capture_output=True, check=False)
            if r.returncode == 0:
                return py
    return None


def _opensim(
    py: str, case: str, n_frames: int, tight: bool = False
) -> tuple[dict[str, float], Any]:
    """Run the worker; OpenSim's ID and geometry seconds per frame and (with ``tight``, else
    None) its SO forces with IPOPT asked for ``TIGHT_CONVERGENCE``."""
    import json
    import subprocess

    from musclesolve.io.storage import read_storage

    with tempfile.TemporaryDirectory() as td:
        subprocess.run(
            [
                py,
                str(Path(__file__).resolve()),
                "--opensim-worker",
                case,
                td,
                *(["--tight"] if tight else []),
            ],
            check=True,
            cwd=td,
            stdout=subprocess.DEVNULL,  # OpenSim prints model summaries
        )
        res = json.loads((Path(td) / "opensim.json").read_text())
        f_tight = None
        if tight:
            (sto,) = (Path(td) / "tight").glob("*_StaticOptimization_force.sto")
            f_tight = read_storage(sto)
    per_frame = {"id": res["id_s"] / n_frames, "geometry": res["geometry_s_per_frame"]}
    return per_frame, f_tight


def _opensim_so_fresh(py: str, case: str) -> tuple[float, float, Any, Any]:
    """OpenSim's SO as a user runs it: a fresh process, AnalyzeTool on the case's setup,
    outputs written. Wall time of the process, time of its run(), forces, activations."""
    import json
    import subprocess

    from musclesolve.io.storage import read_storage

    with tempfile.TemporaryDirectory() as td:
        t0 = time.perf_counter()
        subprocess.run(
            [py, "-c", OPENSIM_SO_PROCESS, str(REF / case), td],
            check=True,
            cwd=td,
            stdout=subprocess.DEVNULL,
        )
        wall = time.perf_counter() - t0
        res = json.loads((Path(td) / "opensim_so.json").read_text())
        name = res["name"]
        f = read_storage(Path(td) / f"{name}_StaticOptimization_force.sto")
        a = read_storage(Path(td) / f"{name}_StaticOptimization_activation.sto")
    return wall, res["run_s"], f, a


def _musclesolve_command() -> list[str]:
    exe = Path(sys.executable).with_name("musclesolve")
    if exe.exists():
        return [str(exe)]
    return [sys.executable, "-c", "import sys; from musclesolve.cli import main; sys.exit(main())"]


def _ours_fresh(case: str) -> tuple[float, list[str]]:
    """``musclesolve run setup_so_physiology_true.xml -o DIR``, no options, in a fresh process:
    its wall time and the files it wrote."""
    import subprocess

    with tempfile.TemporaryDirectory() as td:
        out = Path(td) / "out"
        t0 = time.perf_counter()
        r = subprocess.run(
            [
                *_musclesolve_command(),
                "run",
                str(REF / case / "setup_so_physiology_true.xml"),
                "-o",
                str(out),
            ],
            cwd=td,
            capture_output=True,
            text=True,
            check=False,
        )
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise RuntimeError(f"musclesolve run failed ({r.returncode}): {r.stderr[-1500:]}")
        files = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    return wall, files


# ------------------------------------------------------------------------------- ours
def _ours(case: str, repeat: int, compile_: bool) -> dict[str, Any]:
    from _trial import so_trial

    from musclesolve.model.compiled import compile_requested
    from musclesolve.model.dynamics import InverseDynamics
    from musclesolve.model.paths import PathGeometry
    from musclesolve.muscles.strength import muscle_strength
    from musclesolve.staticopt import solve
    from musclesolve.trial.inverse_dynamics import body_loads
    from musclesolve.trial.setup import make_criterion
    from musclesolve.trial.static_optimization import (
        _setup_actuators,
        actuator_matrix,
        build_model_problem,
    )

    out: dict[str, Any] = {}

    def whole() -> Any:
        # the setup, model and kinematics, and the actuators as the trial combines them (the
        # model's own, then the force set's: trial.static_optimization._setup_actuators)
        setup, model, kin = so_trial(case)
        acts = _setup_actuators(setup, model)
        prob, data = build_model_problem(
            model,
            kin,
            external_loads=setup.external_loads,
            actuators=acts,
            muscle_mode=setup.muscle_mode,
            reserves=setup.reserves,
            activation_bounds=setup.activation_bounds,
            ignore_wrapping=setup.ignore_wrapping,
            moment_arm_method=setup.moment_arm_method,  # "opensim" for OpenSim setups
        )
        return setup, model, kin, acts, prob, data, solve(prob, make_criterion(setup.criterion))

    t0 = time.perf_counter()
    setup, model, kin, acts, prob, _, sol = whole()
    out["whole_trial_s"] = time.perf_counter() - t0
    nf = kin.time.size
    out["n_frames"] = nf
    out["solution"] = sol
    crit = make_criterion(setup.criterion)

    # prebuilt functions, default settings (what `musclesolve run` does without options):
    # the marginal cost of one more trial in a process that runs many (a batch): there the
    # solver's engine="auto" has loaded its compiled kernels (staticopt._accel.use_compiled),
    # so they are loaded here first; a single trial from the command line solves in numpy
    from musclesolve.staticopt import _accel

    _accel.load_solver_kernels()
    t0 = time.perf_counter()
    idyn = InverseDynamics(model)
    geo = PathGeometry(model, idyn.kin, moment_arm_method=setup.moment_arm_method)
    # the functions a trial evaluates, built or loaded from the cache (compile="auto")
    fns = (idyn.function, geo.geometry_function)
    out["build_s"] = time.perf_counter() - t0
    out["default_compiled"] = _compiled_count(*fns)
    all_compiled = all(f.class_name() != "SXFunction" for f in fns)
    loads = body_loads(model, setup.external_loads, kin.time)
    params = [m.parameters for m in model.muscles]
    L, V, _ = geo.evaluate(kin.q, kin.u)
    steps: dict[str, Callable[[], Any]] = {
        "id": lambda: idyn.generalized_forces(kin.q, kin.u, kin.udot, loads),
        "geometry": lambda: geo.evaluate(kin.q, kin.u),
        "strength": lambda: muscle_strength(setup.muscle_mode, params, L, V),
        "actuators": lambda: actuator_matrix(model, acts, kin.q, idyn),
        "solve": lambda: solve(prob, crit),
    }
    out["steps"] = {"default": steps}
    out["default"] = _time_steps(steps, repeat, nf)
    if compile_ and not compile_requested(None) and not all_compiled:
        try:
            _compiled_steps(out, model, geo, kin, loads, steps, acts, nf, repeat)
        except Exception as exc:  # e.g. a wrapped model without a compiled geometry function
            out["compile_note"] = f"compile=true variant not measured: {type(exc).__name__}: {exc}"
    return out


def _compiled_steps(
    out: dict[str, Any],
    model: Any,
    geo: Any,
    kin: Any,
    loads: Any,
    steps: dict[str, Callable[[], Any]],
    acts: Any,
    nf: int,
    repeat: int,
) -> None:
    """The prebuilt steps with the model's functions compiled to C (``compile = true``)."""
    from musclesolve.model.compiled import compile_function, evaluate
    from musclesolve.model.dynamics import InverseDynamics
    from musclesolve.trial.static_optimization import actuator_matrix

    t0 = time.perf_counter()
    cid = InverseDynamics(model, compile=True)
    cid.load_jacobians(kin.q[:1], bodies=cid.body_names[:1])  # compile before timing
    g_c = compile_function(geo.geometry_function)
    out["compile_s"] = time.perf_counter() - t0
    maps: dict[Any, Any] = {}
    # The geometry as PathGeometry.evaluate would run it with the proposed hook (models
    # without wrapping: g10, g2392): the compiled function, called through buffers.
    Lc, Vc, Rc = evaluate(g_c, nf, kin.q, kin.u, cache=maps)
    L0, V0, R0 = geo.evaluate(kin.q, kin.u)
    out["compiled_geometry_max_diff"] = float(
        max(np.abs(Lc - L0).max(), np.abs(Vc - V0).max(), np.abs(Rc - R0).max())
    )
    tau_c = cid.generalized_forces(kin.q, kin.u, kin.udot, loads)
    out["compiled_id_max_diff"] = float(np.abs(tau_c - steps["id"]()).max())
    csteps = dict(steps)
    csteps["id"] = lambda: cid.generalized_forces(kin.q, kin.u, kin.udot, loads)
    csteps["geometry"] = lambda: evaluate(g_c, nf, kin.q, kin.u, cache=maps)
    csteps["actuators"] = lambda: actuator_matrix(model, acts, kin.q, cid)
    out["steps"]["compiled"] = csteps
    out["compiled"] = _time_steps(csteps, repeat, nf)


# ------------------------------------------------------------------------------- report
def _fmt_ratio(r: float | None) -> str:
    """A ratio: two significant digits below 10 (a 0.5× is not a 1×), whole numbers above."""
    if r is None:
        return ""
    return f"{r:.2g}×" if r < 10 else f"{r:.0f}×"


def _time_steps(steps: dict[str, Callable[[], Any]], repeat: int, nf: int) -> dict[str, float]:
    """Each step's best of ``repeat`` [s per frame]."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {k: _best(fn, repeat) / nf for k, fn in steps.items()}


def _time_again(ours: dict[str, Any], repeat: int) -> None:
    """Time the prebuilt steps once more and keep each step's best of all the rounds, so that
    the marginal rows are measured in every round, between the OpenSim runs of that round
    (a slow spell of the machine then meets both sides, not ours alone)."""
    for label, steps in ours["steps"].items():
        again = _time_steps(steps, repeat, ours["n_frames"])
        ours[label] = {k: min(v, again[k]) for k, v in ours[label].items()}


def _fmt_ms(x: float | None) -> str:
    return "" if x is None else f"{x * 1e3:.4g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="*", default=["g10", "g2392", "rlu-run"])
    ap.add_argument(
        "--whole-repeat", type=int, default=2, help="rounds of the fresh-process whole trials"
    )
    ap.add_argument(
        "--repeat",
        type=int,
        default=20,
        help="best of N for the marginal timings (20: on the shared 2-core machine a best of 7 "
        "was at times caught whole by a slow spell, e.g. g10's SO step 0.0127 against 0.0082-"
        "0.0091 ms/frame in the runs around it; a repeat costs ~10 ms)",
    )
    ap.add_argument("--no-compile", action="store_true", help="skip the compiled variant")
    ap.add_argument("--opensim-python", help="a Python that can import opensim")
    ap.add_argument(
        "--tight",
        action="store_true",
        help=f"also run OpenSim's SO (untimed) with IPOPT tolerance {TIGHT_CONVERGENCE:g} "
        "instead of the setup's 1e-4 and report our distance to it (slow: minutes)",
    )
    ap.add_argument("--opensim-worker", nargs=2, metavar=("CASE", "OUTDIR"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.opensim_worker:
        _opensim_worker(args.opensim_worker[0], Path(args.opensim_worker[1]), args.tight)
        return
    osim = _opensim_python(args.opensim_python)
    rows: list[dict[str, Any]] = []
    notes: list[str] = []
    for case in args.cases:
        # the whole trial, fresh processes, alternating (the headline)
        ours_walls: list[float] = []
        os_walls: list[float] = []
        os_runs: list[float] = []
        files: list[str] = []
        f_os = a_os = None
        ours_failed = False
        ours: dict[str, Any] | None = None
        for k in range(max(1, args.whole_repeat)):
            if not ours_failed:
                try:
                    w, files = _ours_fresh(case)
                    ours_walls.append(w)
                except RuntimeError as exc:
                    notes.append(f"{case}: {exc}")
                    ours_failed = True
            if osim is not None:
                w, run_s, f_os, a_os = _opensim_so_fresh(osim, case)
                os_walls.append(w)
                os_runs.append(run_s)
            # the in-process steps, timed in every round, after its OpenSim run
            if k == 0:
                try:
                    ours = _ours(case, args.repeat, not args.no_compile)
                except Exception as exc:  # e.g. a model this version cannot run yet
                    notes.append(f"{case}: in-process steps failed: {type(exc).__name__}: {exc}")
            elif ours is not None:
                _time_again(ours, args.repeat)
        if ours is not None:
            nf = ours["n_frames"]
        elif f_os is not None:
            nf = len(f_os.time)
        else:
            continue
        if osim is not None and os_runs:
            os_ms, f_tight = _opensim(osim, case, nf, args.tight)
            os_ms["so"] = min(os_runs) / nf
            os_ms["whole"] = min(os_walls) / nf
            src = "measured"
        else:
            f_tight = None
            os_ms = {k: v / 1e3 for k, v in RECORDED_MS[case].items()}
            os_ms["whole"] = None
            src = "recorded (DESIGN.md)"
            notes.append(f"{case}: {nf} frames; OpenSim not importable: recorded figures")
        if ours_walls:
            best = min(ours_walls)
            theirs = os_ms["whole"]
            rows.append(
                {
                    "case": case,
                    "step": "whole SO trial (fresh process: setup → written outputs)",
                    "ours": f"musclesolve run, defaults, best of {len(ours_walls)}",
                    "ours_ms_per_frame": best / nf * 1e3,
                    "opensim_ms_per_frame": None if theirs is None else theirs * 1e3,
                    "opensim_source": "" if theirs is None else "measured (fresh process)",
                    "ratio": None if theirs is None else theirs / (best / nf),
                }
            )
            notes.append(
                f"{case}: whole SO trial, fresh processes, alternating: ours "
                + ", ".join(f"{w:.1f}" for w in ours_walls)
                + " s (wrote "
                + f"{len(files)} files: {', '.join(files)}); OpenSim "
                + (", ".join(f"{w:.1f}" for w in os_walls) or "not measured")
                + " s (its run(): "
                + (", ".join(f"{w:.1f}" for w in os_runs) or "-")
                + " s)"
            )
        if ours is None:
            continue
        sol = ours["solution"]
        names = list(sol.muscle_names)
        if f_os is not None and a_os is not None:
            dfs = np.abs(sol.forces - f_os.columns(names)).max(axis=1)
            da = float(np.abs(sol.activations - a_os.columns(names)).max())
            notes.append(
                f"{case}: {nf} frames; largest difference to OpenSim's SO of this run: "
                f"force {dfs.max():.3g} N ({int((dfs > 5).sum())} frames over 5 N), activation "
                f"{da:.3g}; our SO all optimal: {sol.all_optimal}"
            )
            if f_tight is not None:
                dts = np.abs(sol.forces - f_tight.columns(names)).max(axis=1)
                dd = float(np.abs(f_tight.columns(names) - f_os.columns(names)).max())
                notes.append(
                    f"{case}: OpenSim's SO with optimizer_convergence_criterion "
                    f"{TIGHT_CONVERGENCE:g} (untimed) moves {dd:.3g} N from its default answer; "
                    f"ours differs from it by {dts.max():.3g} N ({int((dts > 5).sum())} frames "
                    "over 5 N)"
                )
        notes.append(
            f"{case}: ours SO pipeline in this process {ours['whole_trial_s']:.3f} s "
            f"({ours['whole_trial_s'] / nf * 1e3:.3g} ms/frame, incl. reading files and "
            f"building functions, no outputs); function build {ours['build_s']:.2f} s "
            f"(defaults: {ours['default_compiled']})"
            + (
                f"; compile (first time only, cached after) {ours['compile_s']:.1f} s; "
                f"compiled − interpreted: ID {ours['compiled_id_max_diff']:.1e}, geometry "
                f"{ours['compiled_geometry_max_diff']:.1e}"
                if "compile_s" in ours
                else ""
            )
            + (f"; {ours['compile_note']}" if "compile_note" in ours else "")
        )
        variants = [(f"prebuilt, {_default_label()}", ours["default"])]
        if "compiled" in ours and ours["compiled_geometry_max_diff"] > GEOMETRY_AGREE_M:
            # the compiled geometry function alone is not the model's geometry (wrapping)
            notes.append(
                f"{case}: compile=true rows left out: the compiled geometry function differs "
                f"from PathGeometry.evaluate by {ours['compiled_geometry_max_diff']:.2g} "
                "(wrapped paths are not in it)"
            )
        elif "compiled" in ours:
            variants.append(("prebuilt, compile=true (option)", ours["compiled"]))
        for label, t in variants:
            so = t["geometry"] + t["strength"] + t["actuators"] + t["solve"]
            for step, mine, theirs in (
                ("inverse dynamics", t["id"], os_ms["id"]),
                ("geometry", t["geometry"], os_ms["geometry"]),
                ("strength", t["strength"], None),
                ("actuator matrix", t["actuators"], None),
                ("solve", t["solve"], None),
                ("SO step (geometry+strength+actuators+solve)", so, os_ms["so"]),
            ):
                rows.append(
                    {
                        "case": case,
                        "step": step,
                        "ours": label,
                        "ours_ms_per_frame": mine * 1e3,
                        "opensim_ms_per_frame": None if theirs is None else theirs * 1e3,
                        "opensim_source": src if theirs is not None else "",
                        "ratio": None if theirs is None else theirs / mine,
                    }
                )
        rows.append(
            {
                "case": case,
                "step": "SO pipeline in this process (files … solve, no outputs)",
                "ours": "one run",
                "ours_ms_per_frame": ours["whole_trial_s"] / nf * 1e3,
                "opensim_ms_per_frame": os_ms["so"] * 1e3,
                "opensim_source": src,
                "ratio": os_ms["so"] / (ours["whole_trial_s"] / nf),
            }
        )
    header = (
        f"{'case':7} {'step':56} {'ours':36} {'ours ms/fr':>11} {'OpenSim ms/fr':>14} {'ratio':>8}"
    )
    print(header)
    lines = []
    for r in rows:
        ratio = _fmt_ratio(r["ratio"])
        mine_s = _fmt_ms(r["ours_ms_per_frame"] / 1e3)
        osv = r["opensim_ms_per_frame"]
        theirs_s = _fmt_ms(None if osv is None else osv / 1e3)
        line = f"{r['case']:7} {r['step']:56} {r['ours']:36} {mine_s:>11} {theirs_s:>14} {ratio:>8}"
        print(line)
        lines.append(r)
    notes.append(
        "OpenSim columns: inverse dynamics = InverseDynamicsTool.run() / frames (whole tool, "
        "incl. its file reading and filtering); geometry = getLength + computeMomentArm over "
        "muscles × coordinates per frame; SO = AnalyzeTool.run() / frames (whole tool, in the "
        "fresh process of the whole-trial row, best of --whole-repeat); whole SO trial = wall "
        "time of a fresh `python -c 'import opensim; AnalyzeTool(setup).run()'`. Ours: whole SO "
        "trial = wall time of a fresh `musclesolve run setup -o DIR` (no options); 'prebuilt' "
        "rows = marginal cost per frame with the functions built (best of --repeat in each "
        "of the --whole-repeat rounds, timed after that round's OpenSim run), "
        f"'{_default_label()}' = what `musclesolve run` does without options; 'compile=true' "
        "geometry = the compiled geometry function called through buffers, 'compile=true' "
        "strength/solve = the same code as the default."
    )
    for n in notes:
        print(n)
    RESULTS.mkdir(parents=True, exist_ok=True)
    import pandas as pd

    df_out = pd.DataFrame(rows)
    df_out.to_csv(RESULTS / "versus_opensim.csv", index=False)
    md = ["# musclesolve versus OpenSim 4.6 (one run, same machine)", ""]
    md.append("| case | step | ours | ours ms/frame | OpenSim ms/frame | OpenSim | ratio |")
    md.append("|---|---|---|---|---|---|---|")
    for r in rows:
        osv = "" if r["opensim_ms_per_frame"] is None else f"{r['opensim_ms_per_frame']:.4g}"
        ratio = _fmt_ratio(r["ratio"])
        md.append(
            f"| {r['case']} | {r['step']} | {r['ours']} | {r['ours_ms_per_frame']:.4g} | {osv} "
            f"| {r['opensim_source']} | {ratio} |"
        )
    md += ["", *[f"- {n}" for n in notes], ""]
    (RESULTS / "versus_opensim.md").write_text("\n".join(md))


if __name__ == "__main__":
    main()
