"""OpenSim setup files (.xml) read with the meaning OpenSim gives them.

- ``AnalyzeTool`` with a ``StaticOptimization`` analysis → a static-optimisation
  :class:`~musclesolve.trial.setup.Setup` (model, coordinates, external loads, time range, low-pass
  cutoff, force set files with reserve/residual actuators, activation exponent,
  ``use_muscle_physiology``, ``step_interval``, results directory); the model's own actuators
  are included (``use_model_force_set`` true, OpenSim's default) and the force-set file's are
  appended (``replace_force_set`` false), as ``AbstractTool::updateModelForces`` does; with
  ``replace_force_set`` true the model's forces, muscles included, are all removed first (as
  that function does: ``model.updForceSet().setSize(0)``) — ``Setup.model_forces`` false;
- ``InverseDynamicsTool`` → an inverse-dynamics setup (run by
  :func:`musclesolve.trial.inverse_dynamics.run_id_setup`);
- ``AnalyzeTool`` with a ``JointReaction`` analysis → a joint-reaction setup.

Paths are relative to the setup file, as in OpenSim. An ``AnalyzeTool`` document older than
``Version`` 20201 is read with the renamings OpenSim's ``AbstractTool::updateFromXMLNode``
applies (:func:`musclesolve.io.xmlsetup.upgrade_abstract_tool`, each logged at INFO).
Settings that OpenSim has and this library does not reproduce (integrator settings, CMC
controllers) are ignored only where they do not change the answer; anything that would change
it raises an :class:`~musclesolve.errors.InputError` naming the setting.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

from musclesolve.errors import InputError
from musclesolve.io.xmlsetup import (
    child_text,
    parse_bool,
    parse_xml,
    setup_file_path,
    tool_time_range,
    upgrade_abstract_tool,
)
from musclesolve.trial.setup import Setup

__all__ = ["read_opensim_setup"]

_TOOLS = ("AnalyzeTool", "InverseDynamicsTool")


def _float(el: ET.Element | None, tag: str, default: float, where: str) -> float:
    s = child_text(el, tag, "")
    if s == "":
        return default
    try:
        return float(s)
    except ValueError:
        raise InputError(f"{where}: <{tag}> must be a number, got {s!r}") from None


def _bool(el: ET.Element | None, tag: str, default: bool) -> bool:
    return parse_bool(child_text(el, tag, ""), default)


def read_opensim_setup(path: str | os.PathLike[str]) -> Setup:
    """Read an OpenSim tool setup (see the module docstring) into a :class:`Setup`."""
    p = Path(path).resolve()
    root = parse_xml(p, "OpenSim setup")
    tool = None
    for name in _TOOLS:
        tool = (
            root.find(name)
            if root.tag == "OpenSimDocument"
            else (root if root.tag == name else None)
        )
        if tool is not None:
            break
    if tool is None:
        raise InputError(
            f"{p}: not an OpenSim tool setup this library runs; expected one of "
            f"{', '.join(_TOOLS)} (found <{root[0].tag if len(root) else root.tag}>)"
        )
    base = p.parent
    where = str(p)
    from_tool = None
    if tool.tag == "AnalyzeTool":  # the ID tool does not go through AbstractTool's upgrade
        tool, from_tool = upgrade_abstract_tool(root, tool, where)
    from musclesolve.io.results import check_safe_name

    name = check_safe_name(tool.get("name") or p.stem, f"{where}: <{tool.tag} name=…>")
    model = setup_file_path(base, child_text(tool, "model_file"))
    if model is None:
        raise InputError(f"{where}: <model_file> is empty")
    coords = setup_file_path(base, child_text(tool, "coordinates_file"))
    states = child_text(tool, "states_file")
    # a JointReaction-only AnalyzeTool may read a states file instead (its own reader does)
    jr_only = (
        tool.tag == "AnalyzeTool"
        and tool.find("AnalysisSet/objects/JointReaction") is not None
        and tool.find("AnalysisSet/objects/StaticOptimization") is None
    )
    if coords is None and not (jr_only and states):
        raise InputError(
            f"{where}: <coordinates_file> is empty"
            + (
                f" (a states_file {states!r} is given: only coordinates files are supported)"
                if states
                else ""
            )
        )
    loads = setup_file_path(base, child_text(tool, "external_loads_file"))
    cutoff = _float(tool, "lowpass_cutoff_frequency_for_coordinates", -1.0, where)
    results = setup_file_path(base, child_text(tool, "results_directory", ".")) or base
    common = dict(
        name=name,
        source=p,
        model=model,
        coordinates=coords,
        external_loads=loads,
        lowpass_hz=cutoff if cutoff > 0 else None,
        processing_method="opensim",
        moment_arm_method="opensim",  # OpenSim's SO uses its MomentArmSolver's generalized forces
        output_folder=results,
    )
    if tool.tag == "InverseDynamicsTool":
        tr = child_text(tool, "time_range").split()
        try:
            time_range = (float(tr[0]), float(tr[1])) if len(tr) == 2 else None
        except ValueError:
            raise InputError(f"{where}: <time_range> must be two numbers, got {tr}") from None
        # OpenSim writes results_directory/output_gen_force_file (default inverse_dynamics.sto,
        # ".sto" appended when it has no extension); only a file name is meant
        out_name = child_text(tool, "output_gen_force_file") or "inverse_dynamics.sto"
        stem = Path(out_name.replace("\\", "/")).name
        if not Path(stem).suffix:
            stem += ".sto"
        check_safe_name(Path(stem).stem, f"{where}: <output_gen_force_file>")
        return Setup(
            task="inverse_dynamics",
            time_range=time_range,
            id_output_file=stem,
            output_formats=("sto",),  # what OpenSim's tool writes
            **common,  # type: ignore[arg-type]
        )

    # AnalyzeTool
    t0 = _float(tool, "initial_time", float("nan"), where)
    t1 = _float(tool, "final_time", float("nan"), where)
    analyses = tool.find("AnalysisSet/objects")
    so = analyses.find("StaticOptimization") if analyses is not None else None
    jr = analyses.find("JointReaction") if analyses is not None else None
    if so is not None and not _bool(so, "on", True):
        so = None
    if so is None and jr is None:
        found = [c.tag for c in analyses] if analyses is not None else []
        raise InputError(
            f"{where}: the AnalyzeTool has no StaticOptimization or JointReaction analysis that "
            f"is on (found: {', '.join(found) or 'none'})"
        )
    # replace_force_set true: OpenSim empties the model's ForceSet (muscles too) before it
    # appends the force-set files (AbstractTool::updateModelForces) — model_forces false
    replace_forces = _bool(tool, "replace_force_set", False)
    force_files = [
        f
        for f in (setup_file_path(base, s) for s in child_text(tool, "force_set_files").split())
        if f
    ]
    if len(force_files) > 1:
        raise InputError(f"{where}: more than one force set file is not supported: {force_files}")
    ana = so if so is not None else jr
    if ana is not None:
        t0, t1 = tool_time_range(
            child_text(tool, "initial_time"),
            child_text(tool, "final_time"),
            child_text(ana, "start_time"),
            child_text(ana, "end_time"),
            f"{where}: {ana.tag}",
        )
    time_range = (t0, t1) if math.isfinite(t0) and math.isfinite(t1) else None
    if time_range is not None and not t0 < t1:
        raise InputError(f"{where}: the time range {t0:g}–{t1:g} s is empty")
    if so is not None and not _bool(so, "use_model_force_set", True):
        raise InputError(
            f"{where}: StaticOptimization use_model_force_set=false (OpenSim then replaces the "
            "muscles by a unit CoordinateActuator on every unconstrained coordinate) is not "
            "supported; set it to true"
        )
    if so is not None:
        p_exp = _float(so, "activation_exponent", 2.0, where)
        if not (p_exp >= 1 and p_exp < 1e3):
            raise InputError(f"{where}: <activation_exponent> must be ≥ 1, got {p_exp:g}")
        physiology = _bool(so, "use_muscle_physiology", True)
        step_f = _float(so, "step_interval", 1, where)
        if not (step_f >= 1 and step_f == int(step_f)):
            raise InputError(f"{where}: <step_interval> must be a whole number ≥ 1, got {step_f:g}")
        step = int(step_f)
        criterion: object = "sum_squares" if p_exp == 2 else {"name": "power", "p": p_exp}
        return Setup(
            task="static_optimization",
            time_range=time_range,
            actuators=force_files[0] if force_files else None,
            criterion=criterion,
            muscle_mode="rigid_tendon" if physiology else "ideal",
            step_interval=step,
            model_forces=not replace_forces,
            external_loads_from_tool=from_tool,
            missing_coordinates="zero",  # AnalyzeTool: SimbodyEngine::formCompleteStorages
            **common,  # type: ignore[arg-type]
        )
    # JointReaction analyses: the setup file itself is run by
    # musclesolve.contact.run_joint_reaction_analyses (its own reader knows the analyses'
    # options); the first analysis' name is checked here, before any work, as it names a file.
    assert jr is not None
    check_safe_name(jr.get("name") or "JointReaction", f"{where}: <JointReaction name=…>")
    return Setup(
        task="joint_reaction",
        time_range=time_range,
        output_formats=("sto",),  # what OpenSim's tool writes
        external_loads_from_tool=from_tool,
        **common,  # type: ignore[arg-type]
    )
