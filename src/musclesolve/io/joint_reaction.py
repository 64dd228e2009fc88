"""OpenSim JointReaction files: the ``<tool>_<analysis>_ReactionLoads.sto`` writer and the
AnalyzeTool setup (.xml) reader.

The .sto layout is OpenSim's (``JointReaction::constructColumnLabels`` and
``constructDescription``): name ``Joint Reaction Loads``, ``inDegrees=no``, a description, and
nine columns per reaction ``<joint>_on_<body>_in_<frame>_{fx,fy,fz,mx,my,mz,px,py,pz}``.
"""

from __future__ import annotations

import dataclasses
import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from musclesolve.errors import InputError
from musclesolve.io.storage import write_storage
from musclesolve.io.xmlsetup import (
    ToolLoadKinematics,
    child_text,
    parse_bool,
    parse_xml,
    setup_file_path,
    tool_time_range,
    upgrade_abstract_tool,
)

__all__ = [
    "STO_NAME",
    "JointReactionAnalysisSetup",
    "JointReactionSetup",
    "read_joint_reaction_setup",
    "write_joint_reactions",
]

STO_NAME = "Joint Reaction Loads"
_DESCRIPTION = (
    "This file contains the reaction forces and moments",
    "applied to the specified body of a joint pair and expressed  in the specified reference "
    "frame.",
    "Units are S.I. units (seconds, meters, Newtons, ...)",
)


def write_joint_reactions(path: str | os.PathLike[str], result: Any) -> Path:
    """Write a :class:`musclesolve.contact.JointReactionResult` in OpenSim's layout
    (atomically)."""
    return write_storage(
        path, result.time, result.labels, result.data, name=STO_NAME, comments=_DESCRIPTION
    )


@dataclasses.dataclass(frozen=True)
class JointReactionAnalysisSetup:
    """One ``<JointReaction>`` analysis of an AnalyzeTool (an AnalyzeTool may hold several).

    Attributes
    ----------
    name
        The analysis' name: OpenSim writes ``<tool>_<name>_ReactionLoads.sto``.
    forces_file
        Resolved path (None when empty). A path that does not exist is looked up by name in
        the setup's folder (as OpenSim resolves it relative to the working directory).
    time_range
        (start, end) of the analysis [s]: the tool's ``initial_time``/``final_time``, over which
        OpenSim runs it (its own ``start_time``/``end_time`` only where the tool has none;
        :func:`~musclesolve.io.xmlsetup.tool_time_range`).
    joint_names, apply_on_bodies, express_in_frame
        As in the file.
    step_interval
        The analysis records the first frame, every ``step_interval``-th frame after it and
        the last one.
    """

    name: str
    forces_file: Path | None
    time_range: tuple[float, float]
    joint_names: tuple[str, ...]
    apply_on_bodies: tuple[str, ...]
    express_in_frame: tuple[str, ...]
    step_interval: int = 1

    @property
    def output_file_name(self) -> str:
        """``<name>_ReactionLoads.sto`` without the tool's prefix (see
        :meth:`JointReactionSetup.output_file_name`)."""
        return f"{self.name}_ReactionLoads.sto"


@dataclasses.dataclass(frozen=True)
class JointReactionSetup:
    """An AnalyzeTool setup with JointReaction analyses (paths resolved against its folder).

    Attributes
    ----------
    path
        The setup file.
    name
        The tool's name (the prefix of its output files).
    model_file, states_file, coordinates_file, external_loads_file
        Resolved paths (None when empty). OpenSim 4 setups written on Windows use ``\\``; it is
        read as a separator.
    force_set_files
        Extra force sets (reserve actuators).
    replace_force_set
        OpenSim's ``replace_force_set``: true removes the model's forces (muscles too) before
        the force sets are appended (``AbstractTool::updateModelForces``).
    lowpass_cutoff
        ``lowpass_cutoff_frequency_for_coordinates`` [Hz] (negative: none).
    analyses
        The JointReaction analyses that are on, in file order (at least one).
    external_loads_from_tool
        A setup older than ``Version`` 20201: what the tool changes in its ExternalLoads
        document (:class:`musclesolve.io.xmlsetup.ToolLoadKinematics`); None otherwise.

    The properties ``forces_file``, ``time_range``, ``joint_names``, ``apply_on_bodies``,
    ``express_in_frame`` and ``step_interval`` are those of the first analysis.
    """

    path: Path
    name: str
    model_file: Path
    states_file: Path | None
    coordinates_file: Path | None
    external_loads_file: Path | None
    force_set_files: tuple[Path, ...]
    lowpass_cutoff: float
    analyses: tuple[JointReactionAnalysisSetup, ...]
    replace_force_set: bool = False
    external_loads_from_tool: ToolLoadKinematics | None = None

    @property
    def forces_file(self) -> Path | None:
        return self.analyses[0].forces_file

    @property
    def time_range(self) -> tuple[float, float]:
        return self.analyses[0].time_range

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.analyses[0].joint_names

    @property
    def apply_on_bodies(self) -> tuple[str, ...]:
        return self.analyses[0].apply_on_bodies

    @property
    def express_in_frame(self) -> tuple[str, ...]:
        return self.analyses[0].express_in_frame

    @property
    def step_interval(self) -> int:
        return self.analyses[0].step_interval

    def output_file_name(self, analysis: JointReactionAnalysisSetup) -> str:
        """OpenSim's name for an analysis' output: ``<tool>_<analysis>_ReactionLoads.sto``
        (``JointReaction::printResults``)."""
        return f"{self.name}_{analysis.output_file_name}"


def read_joint_reaction_setup(path: str | os.PathLike[str]) -> JointReactionSetup:
    """Read an AnalyzeTool setup (.xml, OpenSim 2.x–4.x) holding ``<JointReaction>`` analyses.

    Raises
    ------
    InputError
        Unreadable file, no ``<AnalyzeTool>`` or no ``<JointReaction>`` that is on, no model
        file, a bad number, two analyses with the same name.
    """
    p = Path(path)
    root = parse_xml(p, "setup file")
    tool = root if root.tag == "AnalyzeTool" else root.find("AnalyzeTool")
    if tool is None:
        raise InputError(f"{p}: no <AnalyzeTool> element")
    tool, from_tool = upgrade_abstract_tool(root, tool, str(p))
    elements = [
        el
        for el in tool.findall(".//JointReaction")
        if (child_text(el, "on") or "true").strip().lower() != "false"
    ]
    if not elements:
        raise InputError(f"{p}: no <JointReaction> analysis (that is on) in its AnalysisSet")
    base = p.parent

    def text(el: ET.Element, tag: str) -> str:
        return child_text(el, tag)

    def resolve(name: str) -> Path | None:
        return setup_file_path(base, name)

    model = text(tool, "model_file")
    if not model:
        raise InputError(f"{p}: <model_file> is empty")
    analyses = []
    try:
        cutoff = float(text(tool, "lowpass_cutoff_frequency_for_coordinates") or -1.0)
        for jr in elements:
            # the tool's initial_time-final_time: OpenSim's AnalyzeTool runs its analyses over
            # those, not their own start_time-end_time (tool_time_range)
            t0, t1 = tool_time_range(
                text(tool, "initial_time"),
                text(tool, "final_time"),
                text(jr, "start_time"),
                text(jr, "end_time"),
                f"{p}: {jr.get('name') or 'JointReaction'}",
            )
            step = int(text(jr, "step_interval") or 1)
            analyses.append(
                JointReactionAnalysisSetup(
                    name=jr.get("name") or "JointReaction",
                    forces_file=resolve(text(jr, "forces_file")),
                    time_range=(t0, t1),
                    joint_names=tuple(text(jr, "joint_names").split()) or ("all",),
                    apply_on_bodies=tuple(text(jr, "apply_on_bodies").split()) or ("child",),
                    express_in_frame=tuple(text(jr, "express_in_frame").split()) or ("ground",),
                    step_interval=max(step, 1),
                )
            )
    except ValueError as exc:
        raise InputError(f"{p}: a number could not be read: {exc}") from exc
    names = [a.name for a in analyses]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"{p}: JointReaction analyses named twice: {', '.join(dup)}")
    model_path = resolve(model)
    assert model_path is not None
    return JointReactionSetup(
        path=p,
        name=tool.get("name") or p.stem,
        model_file=model_path,
        states_file=resolve(text(tool, "states_file")),
        coordinates_file=resolve(text(tool, "coordinates_file")),
        external_loads_file=resolve(text(tool, "external_loads_file")),
        force_set_files=tuple(
            q for q in (resolve(f) for f in text(tool, "force_set_files").split()) if q
        ),
        lowpass_cutoff=cutoff,
        analyses=tuple(analyses),
        replace_force_set=parse_bool(text(tool, "replace_force_set"), False),
        external_loads_from_tool=from_tool,
    )
