"""Small helpers shared by the readers of OpenSim's XML files (tool setups, ExternalLoads)."""

from __future__ import annotations

import copy
import io
import logging
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from musclesolve.errors import InputError

__all__ = [
    "ToolLoadKinematics",
    "child_text",
    "document_version",
    "has_scoped_tags",
    "parse_bool",
    "parse_xml",
    "parse_xml_data",
    "setup_file_path",
    "upgrade_abstract_tool",
    "upgrade_to_inverse_dynamics_tool",
    "xml_bytes",
]

_LOG = logging.getLogger("musclesolve")

_DTD = re.compile(rb"<!(DOCTYPE|ENTITY)", re.IGNORECASE)
#: OpenSim names the elements of nested classes ``Outer::Inner`` (``<HuntCrossleyForce::
#: ContactParametersSet>``), which XML parsers reject; read as ``Outer.Inner``.
_SCOPED_TAG = re.compile(rb"(</?[A-Za-z_][\w.\-]*)::(?=[A-Za-z_])")


def xml_bytes(path: str | os.PathLike[str], what: str = "XML file") -> bytes:
    """The bytes of an XML file; an :class:`InputError` naming ``what`` if it cannot be read."""
    p = Path(path)
    try:
        return p.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read {what} {p}: {exc.strerror or exc}") from exc


def parse_xml(path: str | os.PathLike[str], what: str = "XML file") -> ET.Element:
    """The root element of an XML file, read safely.

    OpenSim's files never use a document type declaration; one (``<!DOCTYPE``, ``<!ENTITY``)
    is refused, so that entity expansion ("billion laughs") and external entities cannot be
    used against the reader. Element names of OpenSim's nested classes, ``Outer::Inner``, are
    read as ``Outer.Inner``.

    Raises
    ------
    InputError
        The file cannot be read, is not well-formed XML, or declares a DTD or entities.
    """
    return parse_xml_data(xml_bytes(path, what), path, what)


def has_scoped_tags(data: bytes) -> bool:
    """Whether the document ``data`` names an element ``Outer::Inner`` (which
    :func:`parse_xml_data` reads as ``Outer.Inner``)."""
    return b"::" in data and _SCOPED_TAG.search(data) is not None


def parse_xml_data(data: bytes, path: str | os.PathLike[str], what: str = "XML file") -> ET.Element:
    """:func:`parse_xml` of the bytes ``data`` read from ``path`` (named in the errors).

    The checks are a substring search before the regular expressions (``b"::"``; the
    declarations in the lower-cased bytes: ASCII case folding, as ``re.IGNORECASE`` does for
    bytes) and the tree is built by ``ET.parse`` from memory (expat fed in blocks): on
    RajagopalLaiUhlrich2023's 0.95 MB model file 10 ms against 19 ms for ``_DTD.search``,
    ``_SCOPED_TAG.search`` and ``ET.fromstring``; the same tree.
    """
    p = Path(path)
    low = data.lower()
    if (b"<!doctype" in low or b"<!entity" in low) and _DTD.search(data):
        raise InputError(f"{what} {p}: a DTD or entity declaration is not accepted")
    while has_scoped_tags(data):
        data = _SCOPED_TAG.sub(rb"\1.", data)
    try:
        return ET.parse(io.BytesIO(data)).getroot()
    except ET.ParseError as exc:
        raise InputError(f"{what} {p} is not well-formed XML: {exc}") from exc
    except (ValueError, UnicodeError, RecursionError) as exc:
        raise InputError(f"{what} {p} cannot be parsed: {exc}") from exc


def child_text(el: ET.Element | None, tag: str, default: str = "") -> str:
    """The stripped text of ``el``'s child ``tag`` (``default`` when absent or empty)."""
    if el is None:
        return default
    child = el.find(tag)
    if child is None or child.text is None:
        return default
    return child.text.strip()


def tool_time_range(
    initial: str, final: str, start: str, end: str, where: str
) -> tuple[float, float]:
    """The time range [s] an AnalyzeTool runs an analysis over, from the texts of the tool's
    ``initial_time``/``final_time`` and the analysis' ``start_time``/``end_time`` ("" when
    absent): the tool's. OpenSim's AnalyzeTool::run goes from the tool's initial to final
    time, and neither StaticOptimization nor JointReaction looks at its own start and end
    (their begin/step/end ask ``Analysis::proceed`` only: on, step interval; opensim-core
    0435b08). Measured with OpenSim 4.6: opensim-core's arm26_Setup_StaticOptimization.xml
    (tool 0.25-0.75 s, analysis 0-1 s) gives 61 rows from 0.25 to 0.75 s. Where the tool has
    no time the analysis' is used (OpenSim would take its defaults, 0 and 1 s), else ±inf (the
    whole file); a differing analysis range is said at INFO.

    Raises
    ------
    InputError
        A time that is not a number."""

    def num(text: str, tag: str, default: float) -> float:
        if text.strip() == "":
            return default
        try:
            return float(text)
        except ValueError:
            raise InputError(f"{where}: <{tag}> must be a number, got {text!r}") from None

    a0 = num(start, "start_time", float("-inf"))
    a1 = num(end, "end_time", float("inf"))
    t0 = num(initial, "initial_time", a0)
    t1 = num(final, "final_time", a1)
    if start.strip() and end.strip() and (a0, a1) != (t0, t1):
        _LOG.info(
            "%s: start_time-end_time %g-%g s not used: OpenSim's AnalyzeTool runs its analyses "
            "over the tool's initial_time-final_time, %g-%g s",
            where,
            a0,
            a1,
            t0,
            t1,
        )
    return t0, t1


def parse_bool(value: str, default: bool) -> bool:
    """OpenSim's boolean text (``true``/``false``, also ``1``/``yes``); ``default`` when empty."""
    v = value.strip().lower()
    if not v:
        return default
    return v in ("true", "1", "yes")


def setup_file_path(base: Path, name: str) -> Path | None:
    """A file named in a setup, relative to the setup's folder ``base``, as OpenSim reads it.

    Empty and ``Unassigned`` mean no file (None). Windows separators are accepted; when the
    relative path does not exist but a file of that name lies in ``base`` itself, that one is
    used (setups often name a results folder that is not shipped with them).
    """
    v = name.strip()
    if not v or v.lower() == "unassigned":
        return None
    rel = Path(v.replace("\\", "/"))
    if rel.is_absolute():
        return rel
    cand = (base / rel).resolve()
    if not cand.exists() and (base / rel.name).exists():
        return (base / rel.name).resolve()
    return cand


def document_version(root: ET.Element, where: str) -> int:
    """The ``Version`` OpenSim reads a document as (``XMLDocument``): the ``Version`` attribute
    of ``<OpenSimDocument>``; 10500 ("old version pre 1.6", XMLDocument.cpp:247-249) when the
    root is not an ``<OpenSimDocument>``. OpenSim requires the attribute; without it the
    document is taken as current (no renamings), as this library's readers always have."""
    if root.tag != "OpenSimDocument":
        return 10500
    v = root.get("Version")
    if v is None:
        return 40600
    try:
        return int(str(v))
    except ValueError:
        raise InputError(f"{where}: <OpenSimDocument Version={v!r}> is not a number") from None


@dataclass(frozen=True)
class ToolLoadKinematics:
    """What an OpenSim setup older than ``Version`` 20201 changes in the ExternalLoads document
    its ``external_loads_file`` names (AbstractTool.cpp 630-700): a ``<ForceSet>`` document
    object becomes an ``<ExternalLoads>`` (646-653), and the tool's
    ``external_loads_model_kinematics_file`` / ``lowpass_cutoff_frequency_for_load_kinematics``
    replace the document's (656-695). The texts as the setup spells them (None when the setup
    does not have the element); the ExternalLoads reader resolves the file relative to the
    ExternalLoads document, as OpenSim then reads it from there."""

    kinematics_file: str | None = None
    cutoff: str | None = None


# opensim-core 0435b08 (4.6), OpenSim/Simulation/Model/AbstractTool.cpp,
# AbstractTool::updateFromXMLNode, lines 588-702
_SOURCE = "AbstractTool::updateFromXMLNode (opensim-core AbstractTool.cpp:{})"
_RENAMES = (
    (10900, "replace_actuator_set", "replace_force_set", "593-595"),
    (10904, "actuator_set_files", "force_set_files", "596-597"),
)


def upgrade_abstract_tool(
    root: ET.Element, tool: ET.Element, where: str
) -> tuple[ET.Element, ToolLoadKinematics | None]:
    """An ``AnalyzeTool`` element as OpenSim reads it from an older document: a copy of ``tool``
    with the renamings of ``AbstractTool::updateFromXMLNode`` applied, each logged at INFO with
    its source line, and the load-kinematics settings the same function moves into the
    ExternalLoads document (``Version`` < 20201; None when there is nothing to move).

    - ``Version`` < 10900: ``replace_actuator_set`` → ``replace_force_set`` (AbstractTool.cpp
      593-595);
    - ``Version`` < 10904: ``actuator_set_files`` → ``force_set_files`` (596-597);
    - ``Version`` < 20001: an ``external_loads_file`` that is not an ``.xml`` (a motion file with
      ``external_loads_body1``/``body2``) is converted by ``createExternalLoadsFile``
      (AbstractTool.cpp 609-627, 803-858) into ExternalForces on those bodies without data
      identifiers: refused here (:class:`InputError`), write an ExternalLoads ``.xml``;
    - ``Version`` < 20201 with an ``external_loads_file``: :class:`ToolLoadKinematics` for the
      ExternalLoads reader (AbstractTool.cpp 630-700): ``external_loads_model_kinematics_file``
      and ``lowpass_cutoff_frequency_for_load_kinematics`` leave the tool for that document,
      where an OpenSim 3.x document applies them (:mod:`musclesolve.trial.load_kinematics`).

    Only the properties the library's tools read are handled; a 4.x document is returned as
    it is.
    """
    version = document_version(root, where)
    if version >= 20201:
        return tool, None
    tool = copy.deepcopy(tool)
    for below, old, new, lines in _RENAMES:
        el = tool.find(old)
        if version < below and el is not None:
            el.tag = new
            _LOG.info(
                "%s: OpenSim setup Version %d (< %d): <%s> read as <%s>, as %s does",
                where,
                version,
                below,
                old,
                new,
                _SOURCE.format(lines),
            )
    loads = child_text(tool, "external_loads_file")
    named = loads and loads.lower() != "unassigned"
    if version < 20001 and named and not loads.endswith(".xml"):
        raise InputError(
            f"{where}: OpenSim setup Version {version} (< 20001) names the motion file {loads!r} "
            "as <external_loads_file>; OpenSim converts it (createExternalLoadsFile, "
            "opensim-core AbstractTool.cpp:609-627, 803) into ExternalForces on "
            "<external_loads_body1>/<external_loads_body2> with no data identifiers, which is "
            "not reproduced: write an ExternalLoads .xml for it and name that file instead"
        )
    if version >= 20201 or not named:
        return tool, None
    kin = tool.find("external_loads_model_kinematics_file")
    cut = tool.find("lowpass_cutoff_frequency_for_load_kinematics")
    moved = ToolLoadKinematics(
        kinematics_file=(kin.text or "").strip() if kin is not None else None,
        cutoff=(cut.text or "").strip() if cut is not None else None,
    )
    if kin is not None or cut is not None:
        _LOG.info(
            "%s: OpenSim setup Version %d (< 20201): %s moved into the external loads document "
            "%s, as %s does",
            where,
            version,
            " and ".join(
                f"<{e.tag}> {(e.text or '').strip()!r}" for e in (kin, cut) if e is not None
            ),
            loads,
            _SOURCE.format("656-695"),
        )
    return tool, moved


# InverseDynamicsTool::updateFromXMLNode (opensim-core 0435b08, InverseDynamicsTool.cpp:538-648):
# a document older than Version 20202 holding an AnalyzeTool with an InverseDynamics analysis
# becomes an InverseDynamicsTool (lines 555-644); these analysis properties are dropped
_ID_ANALYSIS_SKIPPED = ("on", "in_degrees", "step_interval", "start_time", "end_time")


def upgrade_to_inverse_dynamics_tool(root: ET.Element, where: str) -> ET.Element | None:
    """The ``<InverseDynamicsTool>`` OpenSim's ``InverseDynamicsTool`` makes of an older
    document (``Version`` < 20202; a bare ``<AnalyzeTool>`` root counts as 10500) that holds an
    ``<AnalyzeTool>`` with an ``<InverseDynamics>`` analysis, as
    ``InverseDynamicsTool::updateFromXMLNode`` does (InverseDynamicsTool.cpp:555-644): the tool's
    ``initial_time``, ``final_time``, ``output_precision`` and ``AnalysisSet`` removed; the
    analysis' properties moved to the tool except ``on``, ``in_degrees``, ``step_interval``,
    ``start_time``, ``end_time`` and ``use_model_force_set``; then ``time_range`` = initial and
    final time, ``forces_to_exclude`` = ``Muscles`` unless ``use_model_force_set`` is true,
    ``output_gen_force_file`` = ``<tool name>_InverseDynamics.sto`` and
    ``coordinates_in_degrees`` true. Logged at INFO. None when the document is not such a one.
    (OpenSim's ``AnalyzeTool`` runs the same file as the InverseDynamics *analysis*; this is
    what reading it as an inverse-dynamics setup means.)"""
    tool = root if root.tag == "AnalyzeTool" else root.find("AnalyzeTool")
    if tool is None or document_version(root, where) >= 20202:
        return None
    analysis = tool.find("AnalysisSet/objects/InverseDynamics")
    if analysis is None:
        return None
    name = tool.get("name", "")
    new = ET.Element("InverseDynamicsTool", {"name": name})
    for child in tool:
        if child.tag not in ("initial_time", "final_time", "output_precision", "AnalysisSet"):
            new.append(copy.deepcopy(child))
    use_model_forces = False
    for child in analysis:
        if child.tag == "use_model_force_set":
            use_model_forces = (child.text or "").strip() == "true"
        elif child.tag not in _ID_ANALYSIS_SKIPPED:
            new.append(copy.deepcopy(child))
    added = {
        "time_range": f"{child_text(tool, 'initial_time')} {child_text(tool, 'final_time')}",
        "forces_to_exclude": "" if use_model_forces else "Muscles",
        "output_gen_force_file": f"{name}_InverseDynamics.sto",
        "coordinates_in_degrees": "true",
    }
    for tag, text in added.items():
        ET.SubElement(new, tag).text = text
    _LOG.info(
        "%s: OpenSim setup Version %d (< 20202) with an AnalyzeTool and an InverseDynamics "
        "analysis read as an InverseDynamicsTool (%s), as InverseDynamicsTool::updateFromXMLNode "
        "does (opensim-core InverseDynamicsTool.cpp:555-644)",
        where,
        document_version(root, where),
        ", ".join(f"{k} {v!r}" for k, v in added.items()),
    )
    return new
