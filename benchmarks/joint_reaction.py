"""Benchmark: JointReaction, musclesolve versus OpenSim 4.6, one run, same machine and files.

For each case of ../shared/reference/opensim-4.6 (g10, g2392, rlu-run) its ``setup_jr.xml``
(AnalyzeTool with two JointReaction analyses, child and ground frames, OpenSim's SO forces):

- OpenSim: ``AnalyzeTool(setup_jr.xml).run()`` timed inside a child process (OpenSim's wheel
  bundles a CasADi library that cannot share a process with the ``casadi`` package), in a
  temporary copy of the case folder;
- ours, **whole run**: :func:`musclesolve.contact.run_joint_reaction_analyses` (reading the
  files, building the CasADi functions, kinematics, both analyses);
- ours, **per analysis, prebuilt**: the first analysis computed again from the inputs the run
  computes from (:func:`musclesolve.contact.joint_reaction.prepare_joint_reaction_analyses`)
  with the functions built (best of 3), with the defaults (``compile="auto"``: a function's
  compiled library from the cache when it has one, as a run uses it; else interpreted, or on
  the tape) and compiled to C (``compile=True``, musclesolve.model.compiled; cached on disk),
  and the ratio to OpenSim's time per analysis (its run time / 2, an upper bound on what one
  analysis costs it).

The largest difference between the two results of this run (ours against OpenSim's), as a
fraction of each column's peak, is printed beside the times.
Run: ``python benchmarks/joint_reaction.py [--opensim-python P]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REF = (ROOT / ".." / "shared" / "reference" / "opensim-4.6").resolve()
CASES = ("g10", "g2392", "rlu-run")
FILES = (
    "setup_jr.xml",
    "model.osim",
    "reserve_actuators.xml",
    "motion.mot",
    "external_loads.xml",
    "grf.mot",
    "so_physiology_true_force.sto",
)
CHILD = """
import sys, time
import opensim
tool = opensim.AnalyzeTool(sys.argv[1])
t0 = time.perf_counter()
tool.run()
print(time.perf_counter() - t0)
"""


def opensim_seconds(python: str, case: str) -> tuple[float, Path]:
    """OpenSim's AnalyzeTool.run() time [s] and the folder with its outputs."""
    folder = Path(tempfile.mkdtemp(prefix=f"jr_{case}_"))
    for name in FILES:
        shutil.copy(REF / case / name, folder / name)
    out = subprocess.run(
        [python, "-c", CHILD, "setup_jr.xml"],
        cwd=folder,
        capture_output=True,
        text=True,
        check=True,
    )
    return float(out.stdout.strip().splitlines()[-1]), folder


def worst_fraction(ours, ref) -> float:
    """max over columns of max |ours − ref| / max(peak |ref|, 1e-6)."""
    out = 0.0
    for lab in ref.labels:
        x = ref.column(lab)
        err = float(np.max(np.abs(ours.column(lab) - x)))
        out = max(out, err / max(float(np.max(np.abs(x))), 1e-6))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--opensim-python",
        default=os.environ.get("MUSCLESOLVE_OPENSIM_PYTHON", "/work/osim-venv/bin/python"),
    )
    ap.add_argument("--cases", nargs="*", default=list(CASES))
    args = ap.parse_args()

    from musclesolve.contact import run_joint_reaction_analyses
    from musclesolve.contact.joint_reaction import (
        JointReactionAnalysis,
        prepare_joint_reaction_analyses,
    )
    from musclesolve.io.storage import read_storage

    print(
        "| case | frames | OpenSim run [s] | ours whole run [s] | ours per analysis, prebuilt "
        "[s] (compiled) | ratio per analysis (compiled) | worst |Δ| / peak |"
    )
    print("|---|---|---|---|---|---|---|")
    for case in args.cases:
        t_os, folder = opensim_seconds(args.opensim_python, case)
        setup_path = REF / case / "setup_jr.xml"
        t0 = time.perf_counter()
        run = run_joint_reaction_analyses(setup_path)
        t_whole = time.perf_counter() - t0
        worst = max(
            worst_fraction(
                run.results[a], read_storage(folder / f"joint_reaction_{a}_ReactionLoads.sto")
            )
            for a in ("child", "ground")
        )
        # the first analysis again, its inputs read and the functions prebuilt (what the
        # whole run computes from: contact.joint_reaction.prepare_joint_reaction_analyses)
        _, ana, jobs = prepare_joint_reaction_analyses(setup_path)
        job = jobs[0]
        best = {}
        for compiled in (False, True):
            this = (
                JointReactionAnalysis(ana.model, joint_order=ana.joint_order, compile=True)
                if compiled
                else ana
            )
            job.compute(this)  # builds (or loads) the functions
            best[compiled] = min(_timed(lambda a=this, j=job: j.compute(a)) for _ in range(3))
        n = next(iter(run.results.values())).time.size
        print(
            f"| {case} | {n} | {t_os:.2f} | {t_whole:.2f} | {best[False]:.3f} "
            f"({best[True]:.3f}) | {t_os / 2 / best[False]:.1f}× ({t_os / 2 / best[True]:.1f}×) "
            f"| {worst:.2e} |"
        )
        shutil.rmtree(folder, ignore_errors=True)
    print(f"\nmachine: {os.cpu_count()} cores, {sys.platform}; OpenSim in a child process")
    return 0


def _timed(fn) -> float:  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    raise SystemExit(main())
