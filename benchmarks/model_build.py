"""Benchmark: building a model's CasADi functions, from the compiled cache vs symbolically.

What the model step of a static-optimisation trial costs, in fresh processes, side by side in
one run, for gait10dof18musc, gait2392 and RajagopalLaiUhlrich2023 (their
``setup_so_physiology_true.xml`` in ``../shared/reference/opensim-4.6``):

- **cache**: ``model_functions(model, compile="auto")`` with every function the trial uses in
  the compiled cache (``MUSCLESOLVE_CACHE_DIR``, filled first by a ``compile=True`` run:
  minutes the first time for RajagopalLaiUhlrich2023's geometry) — the second run of a model;
- **symbolic**: the same with ``compile=False``: the symbolic graphs built and evaluated by
  CasADi's virtual machine — what a first run does (``"auto"`` on an empty cache also only
  schedules the compile for when the process ends);
- with ``--before SRC``: the **cache** case again with the package imported from ``SRC`` (the
  ``src`` folder of another checkout, e.g. ``git archive <commit> src | tar -x -C /tmp/b``),
  its own cache folder; it shares this run's interpreter and dependencies.

Each timing covers building the InverseDynamics and PathGeometry (OpenSim's moment-arm
method, as the setups ask) and evaluating, on the trial's first frame, every function the
trial evaluates (generalized forces with the external loads, the loads' generalized forces
through the load Jacobians, lengths/speeds/moment arms,
the bodies' poses, the coupling matrix) — a lazily built function is built at its first use,
so the first evaluation is part of the build. Reading the model, the kinematics and the
external loads is not timed; neither are the first calls of the wrapping's Numba kernels (a
throw-away geometry of the wrapped paths evaluates them first: loading them costs 0.5–1 s of
CPU once per process, whatever the functions). Wall and CPU time of that span, the median of
``--repeat`` fresh processes per case, alternating the cases.

Run: ``python benchmarks/model_build.py [--before /tmp/b/src] [--repeat 5]``.
Results: benchmarks/results/model_build.{csv,md}.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
REFERENCE = ROOT.parent / "shared" / "reference" / "opensim-4.6"
MODELS = {"gait10dof18musc": "g10", "gait2392": "g2392", "RajagopalLaiUhlrich2023": "rlu-run"}

CHILD = r"""
import json, sys, time
import numpy as np
setup_path, compile_arg = sys.argv[1], sys.argv[2]
compile = {"auto": "auto", "true": True, "false": False}[compile_arg]
from musclesolve.trial import static_optimization as so
from musclesolve.trial.inverse_dynamics import body_loads
from musclesolve.trial.run import read_any_setup
from musclesolve.model.dynamics import BodyLoad
from musclesolve.model.paths import PathGeometry

setup = read_any_setup(setup_path)
model = so._read_model(setup.model, ignore_unsupported_forces=setup.ignore_unsupported_forces)
kin = so.trial_kinematics(model, setup.coordinates, lowpass_hz=setup.lowpass_hz,
                          time_range=setup.time_range, method=setup.processing_method,
                          missing_coordinates=setup.missing_coordinates)
loads = body_loads(model, setup.external_loads_document(), kin.time)
one = [BodyLoad(ld.body, *(None if x is None else x[:1] for x in (ld.force, ld.point, ld.torque)),
                ld.force_frame, ld.point_frame, ld.name) for ld in loads]
q, u, a = kin.q[:1], kin.u[:1], kin.udot[:1]
wrapped = tuple(m.name for m in model.muscles if m.path.wraps)
if wrapped:  # the wrapping kernels' first calls (Numba's cache loaded), not timed
    PathGeometry(model, muscles=wrapped, compile=False,
                 moment_arm_method=setup.moment_arm_method).evaluate(q, u)
t0, c0 = time.perf_counter(), time.process_time()
idyn, geo = so.model_functions(model, compile=compile, ignore_wrapping=setup.ignore_wrapping,
                               moment_arm_method=setup.moment_arm_method)
idyn.generalized_forces(q, u, a, one)
idyn.applied_generalized_forces(q, one)
geo.evaluate(q, u)
idyn.kin.body_transforms(q)
idyn.kin.coupling_matrix(q)
t1, c1 = time.perf_counter(), time.process_time()
print(json.dumps({"wall_s": t1 - t0, "cpu_s": c1 - c0}))
"""


def _child(setup: Path, compile: str, src: Path | None, cache: Path, cwd: Path) -> dict[str, float]:
    env = dict(os.environ, MUSCLESOLVE_CACHE_DIR=str(cache), MUSCLESOLVE_BACKGROUND_COMPILE="0")
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # fresh-process timings with .pyc files
    if src is not None:
        env["PYTHONPATH"] = str(src) + os.pathsep + env.get("PYTHONPATH", "")
    res = subprocess.run(
        [sys.executable, "-c", CHILD, str(setup), compile],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if res.returncode != 0:
        raise RuntimeError(f"{setup} ({compile}, src {src}): {res.stderr[-3000:]}")
    out: dict[str, float] = json.loads(res.stdout.strip().splitlines()[-1])
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="fresh processes per case")
    ap.add_argument("--before", type=Path, help="src folder of the code to compare with")
    ap.add_argument(
        "--cache-dir",
        type=Path,
        default=RESULTS / "model_build-cache",
        help="compiled cache of this checkout (filled first; kept between runs)",
    )
    ap.add_argument(
        "--before-cache-dir",
        type=Path,
        help="compiled cache of the --before code (default: a folder inside --cache-dir)",
    )
    ap.add_argument("--models", nargs="*", default=list(MODELS), choices=list(MODELS))
    args = ap.parse_args(argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    cases: list[tuple[str, str, Path | None, Path]] = [
        ("cache", "auto", None, args.cache_dir),
        ("symbolic", "false", None, args.cache_dir),
    ]
    if args.before is not None:
        before_cache = args.before_cache_dir or args.cache_dir / "before"
        cases.append(("before, cache", "auto", args.before, before_cache))
    rows = []
    with tempfile.TemporaryDirectory(prefix="musclesolve-model-build-") as td:
        for model in args.models:
            work = Path(td) / MODELS[model]
            subprocess.run(["cp", "-r", str(REFERENCE / MODELS[model]), str(work)], check=True)
            setup = work / "setup_so_physiology_true.xml"
            for _, _, src, cache in cases:  # fill the caches (compile=True waits for it)
                _child(setup, "true", src, cache, work)
            times: dict[str, list[dict[str, float]]] = {c[0]: [] for c in cases}
            for _ in range(args.repeat):
                for name, compile, src, cache in cases:
                    times[name].append(_child(setup, compile, src, cache, work))
            row = {"model": model}
            for name in times:
                row[f"{name} wall s"] = statistics.median(t["wall_s"] for t in times[name])
                row[f"{name} cpu s"] = statistics.median(t["cpu_s"] for t in times[name])
            row["symbolic / cache (wall)"] = row["symbolic wall s"] / row["cache wall s"]
            rows.append(row)
            print(
                "  ".join(
                    f"{k}: {v:.3f}" if isinstance(v, float) else f"{k}: {v}" for k, v in row.items()
                ),
                flush=True,
            )
    load_end = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    keys = list(rows[0])
    md = [
        f"model build (functions built + the trial's first frame), median of {args.repeat} fresh "
        f"processes per case, load {load:.1f} → {load_end:.1f}",
        "",
        "| " + " | ".join(keys) + " |",
        "|" + "---|" * len(keys),
    ]
    for r in rows:
        md.append(
            "| "
            + " | ".join(f"{r[k]:.3f}" if isinstance(r[k], float) else str(r[k]) for k in keys)
            + " |"
        )
    (RESULTS / "model_build.md").write_text("\n".join(md) + "\n")
    (RESULTS / "model_build.csv").write_text(
        ",".join(keys) + "\n" + "".join(",".join(str(r[k]) for k in keys) + "\n" for r in rows)
    )
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
