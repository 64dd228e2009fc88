"""Generate ``tests/data/opensim-4.6-tight/``: OpenSim 4.6's static optimisation re-run with a
tight IPOPT convergence tolerance, and OpenSim's JointReaction fed with those forces.

Why: the shared references (``../shared/reference/opensim-4.6/{g10,g2392,rlu-run}``) were made
with StaticOptimization's default ``optimizer_convergence_criterion`` 1e-4, at which OpenSim's
own SO run twice differs by up to 4.3 N. To tell whether musclesolve's SO (whose Σ control² is
lower than OpenSim's on most frames) or OpenSim's 1e-4 answer is the minimum, OpenSim's SO is run
again here with ``optimizer_convergence_criterion`` = ``TOL`` (and ``optimizer_max_iterations``
raised so that no frame stops on the iteration limit); every frame must converge (no "OPTIMIZATION
FAILED" in OpenSim's log, checked). OpenSim's JointReaction is then run on those forces with the
case's own ``setup_jr.xml`` (``forces_file`` pointed at the new force file).

Variants (part 2 of issue #15, how OpenSim combines actuators):

* ``g10-replace``: g10's SO setup with ``replace_force_set`` true — OpenSim's
  ``AbstractTool::updateModelForces`` then replaces the model's whole ForceSet (muscles too)
  by the actuators of ``reserve_actuators.xml``; SO has the reserves only. Its JR setup
  (``replace_force_set`` true as well) is fed that SO's forces.
* ``g10-nomodelforces``: g10's SO setup with StaticOptimization's ``use_model_force_set`` false.

How it runs: the shared case folders are read in place (absolute paths in the setups); only the
setups are written, into a temporary folder that is also OpenSim's results directory. Each OpenSim
tool runs in a fresh process (OpenSim 4.6 makes the ``<defaults>`` of every XML file it reads the
default for the rest of the process). Run with OpenSim's Python from the project root::

    /work/osim-venv/bin/python tools/make_tight_reference.py [case ...]

It writes, per case, ``so_force.sto``, ``so_activation.sto``, ``joint_reaction_child.sto``,
``joint_reaction_ground.sto``, ``opensim_so.log`` (the per-frame lines of OpenSim's log),
``provenance.json`` (OpenSim version, settings, sha256 of every shared input, run checks).
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SHARED = (ROOT / ".." / "shared" / "reference" / "opensim-4.6").resolve()
OUT = ROOT / "tests" / "data" / "opensim-4.6-tight"
PYTHON = "/work/osim-venv/bin/python"

#: IPOPT convergence tolerances (StaticOptimization's optimizer_convergence_criterion) tried in
#: this order; the first at which IPOPT converges on every frame is kept (the scan is logged in
#: provenance.json). OpenSim 4.6's IPOPT fails ("Restoration failed (status -2)") on g10's first
#: frame already at 2e-5: Simbody sets tol, dual_inf_tol and compl_inf_tol all to this value, and
#: dual_inf_tol is absolute while the objective is ~1e4 (reserves of optimal force 1).
TOLS = (1e-8, 1e-6, 1e-5, 2e-5, 5e-5)
TOL = TOLS[0]
#: iteration limit per frame: high enough that no frame stops on it (checked in the log)
MAX_ITERATIONS = 3000

#: case → (shared folder, SO setup overrides, JR setup overrides, StaticOptimization overrides)
CASES: dict[str, dict[str, Any]] = {
    "g10": {"folder": "g10"},
    "g2392": {"folder": "g2392"},
    "rlu-run": {"folder": "rlu-run"},
    # the setups as they are (OpenSim's default tolerance): these test how actuators combine
    "g10-replace": {"folder": "g10", "tool": {"replace_force_set": "true"}, "tols": (1e-4,)},
    # (Not generated: JointReaction with replace_force_set true fed the shared muscles +
    # reserves forces. OpenSim 4.6 reads only the first n_actuators values of each row
    # (JointReaction::record, ``getDataAtTime(t, nA, forces)``) and then indexes that array with
    # each actuator's column in the whole file — past its end when muscle columns come first:
    # NaN and 1e256 values in its output. Its answer there is undefined.)
    # rlu-run's model with five passive forces added (tests/data/opensim-4.6-forces, made by
    # tools/make_forces_reference.py) at rlu-run's converging tolerance 1e-5: to tell which SO
    # answer is the minimum where ours and OpenSim's 1e-4 one differ by more than 15 N. No JR:
    # that force file holds the passive forces' columns before the reserves, which OpenSim
    # 4.6's JointReaction misreads (see g10-replace above).
    "rlu-forces": {
        "folder": "rlu-run",
        "tool": {"model_file": str(ROOT / "tests" / "data" / "opensim-4.6-forces" / "model.osim")},
        "so": {"optimizer_convergence_criterion": "1e-05", "optimizer_max_iterations": "3000"},
        "jr": False,
        "tols": (1e-5,),
    },
    "g10-nomodelforces": {
        "folder": "g10",
        "so": {"use_model_force_set": "false"},
        "jr": False,
        "tols": (1e-4,),
    },
}

#: the shared inputs whose sha256 provenance.json records
INPUTS = (
    "model.osim",
    "motion.mot",
    "grf.mot",
    "external_loads.xml",
    "reserve_actuators.xml",
    "setup_so_physiology_true.xml",
    "setup_jr.xml",
)

RUN_TOOL = """
import sys, opensim
print(opensim.GetVersionAndDate(), flush=True)
opensim.AnalyzeTool(sys.argv[1]).run()
"""


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def set_text(root: ET.Element, tag: str, value: str) -> None:
    nodes = root.findall(f".//{tag}")
    if not nodes:
        raise SystemExit(f"setup has no <{tag}>")
    for n in nodes:
        n.text = value


def write_setup(
    source: Path, folder: Path, target: Path, tool: dict[str, str], analysis: dict[str, str]
) -> None:
    """Copy an AnalyzeTool setup with its input paths made absolute (the shared folder) and its
    results directory set to ``target.parent``; ``tool``/``analysis`` override element texts."""
    tree = ET.parse(source)
    root = tree.getroot()
    set_text(root, "model_file", str(folder / "model.osim"))
    set_text(root, "force_set_files", str(folder / "reserve_actuators.xml"))
    set_text(root, "external_loads_file", str(folder / "external_loads.xml"))
    set_text(root, "coordinates_file", str(folder / "motion.mot"))
    set_text(root, "results_directory", str(target.parent))
    for k, v in {**tool, **analysis}.items():
        set_text(root, k, v)
    tree.write(target, encoding="UTF-8", xml_declaration=True)


class SolveFailed(Exception):
    """IPOPT failed on a frame."""


def run_tool(setup: Path, log: Path) -> float:
    """Run one AnalyzeTool setup in a fresh process; stops it at the first frame IPOPT fails on
    (the run is then useless as a reference: every frame must converge)."""
    t0 = time.perf_counter()
    with log.open("w") as f:
        proc = subprocess.Popen(
            [PYTHON, "-c", RUN_TOOL, str(setup)],
            cwd=setup.parent,
            stdout=f,
            stderr=subprocess.STDOUT,
        )
        while proc.poll() is None:
            time.sleep(0.5)
            if "OPTIMIZATION FAILED" in log.read_text():
                proc.kill()
                proc.wait()
                break
    text = log.read_text()
    if "OPTIMIZATION FAILED" in text:
        failed = re.findall(
            r"(Optimizer failed: .*)\n.*\n.*could not find a solution at time = (\S+)\.", text
        )
        raise SolveFailed(f"{failed[0][0]} at t = {failed[0][1]}" if failed else "failed")
    if proc.returncode != 0:
        raise SolveFailed(f"OpenSim exited with status {proc.returncode}")
    return time.perf_counter() - t0


FRAME = re.compile(r"time = (\S+) Performance = (\S+) Constraint violation = (\S+)")


def so_log_summary(log: Path) -> dict[str, Any]:
    text = log.read_text()
    frames = [tuple(float(x) for x in m.groups()) for m in FRAME.finditer(text)]
    failed = re.findall(r"could not find a solution at time = (\S+)\.", text)
    return {
        "frames": len(frames),
        "failed_frames": [float(t) for t in failed],
        "max_constraint_violation": max(f[2] for f in frames) if frames else None,
        "lines": [m.group(0) for m in FRAME.finditer(text)]
        + [ln for ln in text.splitlines() if "FAILED" in ln or "could not find" in ln],
    }


def make(case: str, tol: float, tried: list[dict[str, Any]]) -> dict[str, Any]:
    spec = CASES[case]
    folder = SHARED / spec["folder"]
    out = OUT / case
    out.mkdir(parents=True, exist_ok=True)
    tool = dict(spec.get("tool", {}))
    tight = {
        "optimizer_convergence_criterion": repr(tol),
        "optimizer_max_iterations": str(MAX_ITERATIONS),
    }
    so_over = {**({} if "tols" in spec else tight), **spec.get("so", {})}
    prov: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix=f"tight-{case}-") as tmp:
        work = Path(tmp)
        if spec.get("jr_forces"):  # JointReaction only, fed a shared force file
            return make_jr_only(case, spec, folder, out, work, tool)
        so_setup = work / "setup_so.xml"
        write_setup(folder / "setup_so_physiology_true.xml", folder, so_setup, tool, so_over)
        so_log = work / "so.log"
        so_seconds = run_tool(so_setup, so_log)
        version = so_log.read_text().splitlines()[0].strip()
        summary = so_log_summary(so_log)
        name = ET.parse(so_setup).getroot().find("AnalyzeTool").get("name")  # type: ignore[union-attr]
        force = work / f"{name}_StaticOptimization_force.sto"
        activation = work / f"{name}_StaticOptimization_activation.sto"
        shutil.copyfile(force, out / "so_force.sto")
        shutil.copyfile(activation, out / "so_activation.sto")
        (out / "opensim_so.log").write_text("\n".join(summary.pop("lines")) + "\n")
        prov["so"] = {
            "setup": f"{spec['folder']}/setup_so_physiology_true.xml with {tool | so_over}",
            "seconds": round(so_seconds, 1),
            **summary,
        }
        if spec.get("jr", True):
            jr_setup = work / "setup_jr.xml"
            write_setup(
                folder / "setup_jr.xml",
                folder,
                jr_setup,
                tool,
                {"forces_file": str(out / "so_force.sto")},
            )
            jr_log = work / "jr.log"
            jr_seconds = run_tool(jr_setup, jr_log)
            for frame in ("child", "ground"):
                shutil.copyfile(
                    work / f"joint_reaction_{frame}_ReactionLoads.sto",
                    out / f"joint_reaction_{frame}.sto",
                )
            prov["jr"] = {
                "setup": f"{spec['folder']}/setup_jr.xml with forces_file so_force.sto "
                f"(this folder) and {tool}",
                "seconds": round(jr_seconds, 1),
                "warnings": _warnings(jr_log),
            }
    prov = {
        "opensim": version,
        "generator": "tools/make_tight_reference.py",
        "case": case,
        "shared_folder": f"../shared/reference/opensim-4.6/{spec['folder']}",
        "optimizer_convergence_criterion": tol,
        "tolerances_tried_before": tried,
        "optimizer_max_iterations": MAX_ITERATIONS,
        "setup_overrides": {"tool": tool, "static_optimization": so_over},
        "inputs_sha256": {f: sha256(folder / f) for f in INPUTS},
        **prov,
    }
    # paths inside the project (a model override) are written relative to the project root
    text = json.dumps(prov, indent=1).replace(str(ROOT) + "/", "")
    (out / "provenance.json").write_text(text + "\n")
    return prov


def make_jr_only(
    case: str, spec: dict[str, Any], folder: Path, out: Path, work: Path, tool: dict[str, str]
) -> dict[str, Any]:
    """OpenSim's JointReaction of the case's setup_jr.xml (with ``tool`` overrides) fed the
    shared force file ``spec["jr_forces"]``."""
    jr_setup = work / "setup_jr.xml"
    forces = folder / spec["jr_forces"]
    write_setup(folder / "setup_jr.xml", folder, jr_setup, tool, {"forces_file": str(forces)})
    jr_log = work / "jr.log"
    seconds = run_tool(jr_setup, jr_log)
    for frame in ("child", "ground"):
        shutil.copyfile(
            work / f"joint_reaction_{frame}_ReactionLoads.sto", out / f"joint_reaction_{frame}.sto"
        )
    version = jr_log.read_text().splitlines()[0].strip()
    prov = {
        "opensim": version,
        "generator": "tools/make_tight_reference.py",
        "case": case,
        "shared_folder": f"../shared/reference/opensim-4.6/{spec['folder']}",
        "jr": {
            "setup": f"{spec['folder']}/setup_jr.xml with forces_file {spec['jr_forces']} "
            f"(the shared folder's) and {tool}",
            "seconds": round(seconds, 1),
            "warnings": _warnings(jr_log),
        },
        "inputs_sha256": {f: sha256(folder / f) for f in (*INPUTS, spec["jr_forces"])},
    }
    (out / "provenance.json").write_text(json.dumps(prov, indent=1) + "\n")
    return {"so": None, **prov}


def _warnings(log: Path) -> list[str]:
    return sorted(
        {
            ln.split("] ", 2)[-1]
            for ln in log.read_text().splitlines()
            if "[warning]" in ln and ".vtp" not in ln
        }
    )


def main(argv: list[str]) -> int:
    global TOLS, OUT
    status = 0
    args = list(argv)
    if "--tol" in args:  # one tolerance only
        i = args.index("--tol")
        TOLS = (float(args[i + 1]),)
        del args[i : i + 2]
    if "--out" in args:
        i = args.index("--out")
        OUT = Path(args[i + 1])
        del args[i : i + 2]
    cases = args or list(CASES)
    for case in cases:
        tried = []
        for tol in CASES[case].get("tols", TOLS):
            try:
                prov = make(case, tol, tried)
                break
            except SolveFailed as e:
                tried.append({"optimizer_convergence_criterion": tol, "failed": str(e)})
                print(f"{case}: {tol:g}: {e}", flush=True)
        else:
            (OUT / case).mkdir(parents=True, exist_ok=True)
            (OUT / case / "scan.json").write_text(json.dumps(tried, indent=1) + "\n")
            print(f"{case}: IPOPT failed at every tolerance tried", file=sys.stderr)
            status = 1
            continue
        so = prov["so"]
        if so is None:
            print(f"{case}: JointReaction {prov['jr']['seconds']} s", flush=True)
            continue
        print(
            f"{case}: SO {so['frames']} frames, failed {so['failed_frames']}, max constraint "
            f"violation {so['max_constraint_violation']:.3g}, {so['seconds']} s",
            flush=True,
        )
    return status


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
