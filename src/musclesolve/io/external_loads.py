"""OpenSim ExternalLoads (.xml) with their data file (.mot): read and sample at given times.

An ``<ExternalLoads>`` document lists ``<ExternalForce>`` objects; each names the body the load is
applied to (``applied_to_body``), the frames its force and point are expressed in
(``force_expressed_in_body``, ``point_expressed_in_body``; "ground" by default), and the column
identifiers of the force, point and torque in the data file: an identifier selects the columns whose
label *starts with* it (``ground_force_v`` → ``ground_force_vx``, ``…vy``, ``…vz``), exactly three
(OpenSim's ``Storage::getDataForIdentifier``). ``<datafile>`` is relative to the .xml file.
Both the 3.x (``isDisabled``) and 4.x (``appliesForce``) switches are understood. The 3.x
``external_loads_model_kinematics_file`` and ``lowpass_cutoff_frequency_for_load_kinematics`` are
read into :class:`ExternalLoads` (the kinematics file, relative to the .xml as OpenSim's tools
resolve it after changing to its folder, is read only for a document whose ``Version`` is below
40000): OpenSim 3.x then fixes ground-expressed points in their applied bodies
(:mod:`musclesolve.trial.load_kinematics`); OpenSim 4.x ignores both ("not supported anymore",
ExternalLoads.cpp), and so does this library for 4.x documents. Documents older than
``Version`` 20301 list ``<PrescribedForce>`` objects instead; they are converted as OpenSim does
(see :func:`read_external_loads`).

Sampling follows ``ExternalForce::extendConnectToModel``: each data column becomes a cubic GCVSPL
spline with error variance 0 — the interpolating natural cubic spline through all samples — (a
linear interpolant with 2 or 3 samples, a constant with 1), evaluated at the requested times.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import xml.etree.ElementTree as ET
from collections.abc import Collection, Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError
from musclesolve.io.storage import Storage, read_storage
from musclesolve.io.xmlsetup import (
    ToolLoadKinematics,
    child_text,
    parse_bool,
    parse_xml,
    setup_file_path,
)
from musclesolve.signal.gcvspline import gcvspl

_LOG = logging.getLogger("musclesolve")

__all__ = [
    "ExternalForceSpec",
    "ExternalLoads",
    "SampledExternalForce",
    "external_loads_datafile",
    "identifier_columns",
    "read_external_loads",
    "sample_external_loads",
]

FloatArray = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class ExternalForceSpec:
    """One ``<ExternalForce>``: where it acts and which data columns hold it.

    Attributes
    ----------
    name
        The ExternalForce's name.
    applied_to_body
        Body the load acts on.
    force_expressed_in_body, point_expressed_in_body
        Frames ("ground" or a body name) the force/torque and the point are expressed in.
    force_identifier, point_identifier, torque_identifier
        Column-label prefixes in the data file ("" = not applied).
    data_source_name
        As in the file (informative; the ExternalLoads ``datafile`` supplies the data).
    applies
        False when the force is switched off (``appliesForce`` false or 3.x ``isDisabled`` true).
    """

    name: str
    applied_to_body: str
    force_expressed_in_body: str = "ground"
    point_expressed_in_body: str = "ground"
    force_identifier: str = ""
    point_identifier: str = ""
    torque_identifier: str = ""
    data_source_name: str = ""
    applies: bool = True


@dataclasses.dataclass(frozen=True)
class ExternalLoads:
    """An ExternalLoads document and its data.

    Attributes
    ----------
    name
        The ExternalLoads' name.
    forces
        The ExternalForce specifications, in file order.
    datafile
        Resolved path of the data file (None if the document names none).
    data
        The data file's table (None when ``datafile`` is None).
    path
        The .xml file.
    opensim_version
        The ``Version`` of the enclosing ``<OpenSimDocument>`` (None without one).
    load_kinematics_file
        ``external_loads_model_kinematics_file`` resolved against the .xml's folder (None when
        empty or "Unassigned").
    load_kinematics_cutoff_hz
        ``lowpass_cutoff_frequency_for_load_kinematics`` [Hz] (negative: no filtering; OpenSim's
        default −1).
    load_kinematics
        The kinematics file's table, read only for OpenSim 3.x documents (``opensim_version``
        < 40000), which use it; None otherwise.
    """

    name: str
    forces: tuple[ExternalForceSpec, ...]
    datafile: Path | None
    data: Storage | None
    path: Path | None = None
    opensim_version: int | None = None
    load_kinematics_file: Path | None = None
    load_kinematics_cutoff_hz: float = -1.0
    load_kinematics: Storage | None = None

    @property
    def is_opensim3(self) -> bool:
        """Whether the document was written by OpenSim 3.x or older (``Version`` < 40000)."""
        return self.opensim_version is not None and self.opensim_version < 40000


@dataclasses.dataclass(frozen=True)
class SampledExternalForce:
    """One external load sampled at the kinematics' time stamps.

    Attributes
    ----------
    spec
        Its specification.
    time
        (n_frames,) [s].
    force
        (n_frames, 3) force [N] in ``spec.force_expressed_in_body`` (None if no force).
    point
        (n_frames, 3) point of application [m] in ``spec.point_expressed_in_body`` (None: the
        applied body's origin).
    torque
        (n_frames, 3) free torque [N·m] in ``spec.force_expressed_in_body`` (None if none).
    """

    spec: ExternalForceSpec
    time: FloatArray
    force: FloatArray | None
    point: FloatArray | None
    torque: FloatArray | None


def read_external_loads(
    path: str | os.PathLike[str],
    *,
    datafile: str | os.PathLike[str] | None = None,
    from_tool: ToolLoadKinematics | None = None,
) -> ExternalLoads:
    """Read an OpenSim ExternalLoads .xml and its data file.

    Parameters
    ----------
    path
        The .xml file.
    datafile
        Overrides the document's ``<datafile>`` (relative paths are taken relative to the
        current directory, as given).
    from_tool
        The document is named by an OpenSim setup older than ``Version`` 20201
        (:func:`musclesolve.io.xmlsetup.upgrade_abstract_tool`): as OpenSim's
        ``AbstractTool::updateFromXMLNode`` then rewrites the document, a ``<ForceSet>`` under
        its ``<OpenSimDocument>`` is read as the ``<ExternalLoads>``, and the tool's
        load-kinematics settings replace the document's.

    Raises
    ------
    InputError
        Missing/unparsable file, no ``<ExternalLoads>``, an ExternalForce without a body or without
        a force or torque identifier, a point without a force, a missing data file, a 3.x
        document whose ``external_loads_model_kinematics_file`` is missing or whose
        ``lowpass_cutoff_frequency_for_load_kinematics`` is not a number.
    """
    p = Path(path)
    root = parse_xml(p, "external loads file")
    el = root if root.tag == "ExternalLoads" else root.find("ExternalLoads")
    if el is None and from_tool is not None and root.tag == "OpenSimDocument":
        el = root.find("ForceSet")
        if el is not None:
            _LOG.info(
                "%s: <ForceSet> read as <ExternalLoads>, as OpenSim does for a setup older than "
                "Version 20201 (AbstractTool::updateFromXMLNode, opensim-core "
                "AbstractTool.cpp:646-653)",
                p,
            )
    if el is None:
        raise InputError(f"{p}: no <ExternalLoads> element")
    version: int | None = None
    if root.tag == "OpenSimDocument" and root.get("Version") is not None:
        try:
            version = int(str(root.get("Version")))
        except ValueError:
            raise InputError(f"{p}: Version attribute {root.get('Version')!r}") from None
    forces = _prescribed_forces(el, p, version)
    for f in el.iter("ExternalForce"):
        name = f.get("name", "")
        body = child_text(f, "applied_to_body")
        if not body:
            raise InputError(f"{p}: ExternalForce {name!r} has no <applied_to_body>")
        applies = parse_bool(child_text(f, "appliesForce"), True)
        if parse_bool(child_text(f, "isDisabled"), False):
            applies = False
        spec = ExternalForceSpec(
            name=name,
            applied_to_body=body,
            force_expressed_in_body=child_text(f, "force_expressed_in_body") or "ground",
            point_expressed_in_body=child_text(f, "point_expressed_in_body") or "ground",
            force_identifier=child_text(f, "force_identifier"),
            point_identifier=child_text(f, "point_identifier"),
            torque_identifier=child_text(f, "torque_identifier"),
            data_source_name=child_text(f, "data_source_name"),
            applies=applies,
        )
        if not spec.force_identifier and not spec.torque_identifier:
            raise InputError(f"{p}: ExternalForce {name!r} identifies neither a force nor a torque")
        if spec.point_identifier and not spec.force_identifier:
            raise InputError(f"{p}: ExternalForce {name!r} has a point but no force identifier")
        forces.append(spec)
    df_text = str(datafile) if datafile is not None else child_text(el, "datafile")
    dpath: Path | None = None
    data: Storage | None = None
    if df_text and df_text.lower() != "unassigned":
        dpath = Path(df_text) if datafile is not None else p.parent / df_text
        if not dpath.exists():
            raise InputError(f"{p}: data file {dpath} (from <datafile>) not found")
        data = read_storage(dpath)
    kin_text = child_text(el, "external_loads_model_kinematics_file")
    cut_text = child_text(el, "lowpass_cutoff_frequency_for_load_kinematics")
    if from_tool is not None:  # the tool's values replace the document's (AbstractTool.cpp:656-695)
        if from_tool.kinematics_file is not None:
            kin_text = from_tool.kinematics_file
        if from_tool.cutoff is not None:
            cut_text = from_tool.cutoff
    kin_path = setup_file_path(p.parent, kin_text)
    try:
        cutoff = float(cut_text) if cut_text else -1.0
    except ValueError:
        raise InputError(
            f"{p}: <lowpass_cutoff_frequency_for_load_kinematics> must be a number, got "
            f"{cut_text!r}"
        ) from None
    kin: Storage | None = None
    if kin_path is not None and version is not None and version < 40000:
        if not kin_path.exists():
            raise InputError(
                f"{p}: external_loads_model_kinematics_file {kin_path} not found (OpenSim 3.x "
                "stops too: 'could not find external loads kinematics file')"
            )
        kin = read_storage(kin_path)
    return ExternalLoads(
        el.get("name", ""),
        tuple(forces),
        dpath,
        data,
        p,
        opensim_version=version,
        load_kinematics_file=kin_path,
        load_kinematics_cutoff_hz=cutoff,
        load_kinematics=kin,
    )


def _prescribed_forces(el: ET.Element, p: Path, version: int | None) -> list[ExternalForceSpec]:
    """The ``<PrescribedForce>`` objects of a pre-2.3.1 ExternalLoads document, as OpenSim 3.x
    converts them (``ExternalLoads::updateFromXMLNode``, documents with ``Version`` < 20301,
    v3.2.0 ExternalLoads.cpp 437–460): applied to ``<body>``, force and point expressed in
    ground whatever ``pointIsGlobal``/``forceIsGlobal`` say, each identifier the first function
    name without its last character (``ground_force_vx`` → ``ground_force_v``; a ``#n`` name
    is the data file's n-th label, which is not supported here)."""
    old = [f for f in el.iter("PrescribedForce")]
    if not old:
        return []
    if version is None or version >= 20301:
        raise InputError(
            f"{p}: <PrescribedForce> in an ExternalLoads document of Version {version}: only "
            "documents older than 20301 hold them (OpenSim converts those to ExternalForces)"
        )
    out = []
    for f in old:
        name = f.get("name", "")
        body = child_text(f, "body")
        if not body:
            raise InputError(f"{p}: PrescribedForce {name!r} has no <body>")
        ids = []
        for fs in ("forceFunctions", "pointFunctions", "torqueFunctions"):
            funcs = f.find(f"FunctionSet[@name='{fs}']/objects")
            first = funcs[0].get("name", "") if funcs is not None and len(funcs) else ""
            if first.startswith("#"):
                raise InputError(
                    f"{p}: PrescribedForce {name!r}: function {first!r} names a column by number"
                )
            ids.append(first[:-1])
        out.append(
            ExternalForceSpec(
                name=name,
                applied_to_body=body,
                force_identifier=ids[0],
                point_identifier=ids[1],
                torque_identifier=ids[2],
            )
        )
    return out


def identifier_columns(data: Storage, identifier: str, *, what: str = "") -> tuple[str, str, str]:
    """The three column labels that start with ``identifier`` (OpenSim's getDataForIdentifier).

    Raises
    ------
    InputError
        Not exactly three such columns; the message lists the data file's columns.
    """
    found = tuple(lab for lab in data.labels if lab.startswith(identifier))
    if len(found) != 3:
        where = f" in {data.path}" if data.path else ""
        raise InputError(
            f"{what}identifier {identifier!r}: {len(found)} column(s) start with it{where} "
            f"({', '.join(found) or 'none'}), exactly 3 are needed; columns are: "
            f"{', '.join(data.labels)}"
        )
    return (found[0], found[1], found[2])


def _interpolant(t: FloatArray, y: FloatArray, tq: FloatArray) -> FloatArray:
    """OpenSim's ExternalForce function for a column: cubic GCV spline, linear, or constant."""
    n = t.size
    if n == 1:
        return np.repeat(y[:1], tq.size, axis=0)
    if n < 4:
        return np.stack([np.interp(tq, t, y[:, j]) for j in range(y.shape[1])], axis=1)
    return gcvspl(t, y, half_order=2)(tq, 0)


def sample_external_loads(
    loads: ExternalLoads,
    time: npt.ArrayLike,
    *,
    body_names: Collection[str] | None = None,
    ground_name: str = "ground",
    extrapolate: bool = False,
) -> tuple[SampledExternalForce, ...]:
    """Sample every applied ExternalForce at ``time`` (the kinematics' time stamps).

    Parameters
    ----------
    loads
        From :func:`read_external_loads`.
    time
        (n_frames,) [s].
    body_names
        The model's bodies; when given, every body an ExternalForce names must be one of them
        (or the ground).
    ground_name
        Name of the ground frame.
    extrapolate
        Allow times beyond half a sample outside the data (the splines' natural polynomial
        extrapolation, as OpenSim's GCVSpline evaluates them); OpenSim 3.x's point
        transformation samples the loads at the load kinematics' rows, which its padding can
        put one row outside the data.

    Raises
    ------
    InputError
        No data file; identifier columns missing or ambiguous; a body not in the model; times
        outside the data's time span (unless ``extrapolate``).
    """
    tq = np.asarray(time, dtype=np.float64).reshape(-1)
    active = [f for f in loads.forces if f.applies]
    if not active:
        return ()
    data = loads.data
    if data is None:
        raise InputError(f"{loads.path}: the external loads name no <datafile>")
    if body_names is not None:
        allowed = set(body_names) | {ground_name}
        for f in active:
            for role, b in (
                ("applied_to_body", f.applied_to_body),
                ("force_expressed_in_body", f.force_expressed_in_body),
                ("point_expressed_in_body", f.point_expressed_in_body),
            ):
                if b not in allowed:
                    raise InputError(
                        f"{loads.path}: ExternalForce {f.name!r}: {role} {b!r} is not a body of "
                        f"the model; bodies are: {', '.join(sorted(allowed))}"
                    )
    t = np.asarray(data.time, dtype=np.float64)
    # OpenSim's splines extrapolate silently; allow half a sample beyond the ends (the tools'
    # padding and re-sampling shift the kinematics' time stamps by ~1e-6 s), refuse more.
    tol = 0.5 * _median(np.diff(t)) if t.size > 1 else 0.0
    if not extrapolate and tq.size and (tq.min() < t[0] - tol or tq.max() > t[-1] + tol):
        raise InputError(
            f"external loads data {data.path} span {t[0]}–{t[-1]} s but are needed on "
            f"{tq.min()}–{tq.max()} s"
        )
    # Fit every needed column once (all columns share the time stamps).
    needed: list[str] = []
    Cols = tuple[str, ...] | None
    groups: list[tuple[ExternalForceSpec, Cols, Cols, Cols]] = []
    for f in active:
        cols: list[tuple[str, ...] | None] = []
        for ident, kind in (
            (f.force_identifier, "force"),
            (f.point_identifier, "point"),
            (f.torque_identifier, "torque"),
        ):
            if ident:
                c = identifier_columns(data, ident, what=f"ExternalForce {f.name!r} {kind} ")
                cols.append(c)
                needed.extend(lab for lab in c if lab not in needed)
            else:
                cols.append(None)
        groups.append((f, cols[0], cols[1], cols[2]))
    values = _interpolant(t, data.columns(needed), tq)
    index = {lab: i for i, lab in enumerate(needed)}

    def pick(c: Sequence[str] | None) -> FloatArray | None:
        if c is None:
            return None
        return np.ascontiguousarray(values[:, [index[lab] for lab in c]])

    return tuple(
        SampledExternalForce(
            spec=g[0], time=tq.copy(), force=pick(g[1]), point=pick(g[2]), torque=pick(g[3])
        )
        for g in groups
    )


def external_loads_datafile(path: str | os.PathLike[str]) -> Path | None:
    """The ``<datafile>`` an ExternalLoads XML names (resolved relative to the XML), without
    reading the data; None when the file cannot be read or names none."""
    p = Path(path)
    try:
        root = parse_xml(p, "external loads file")
    except InputError:
        return None
    el = root if root.tag == "ExternalLoads" else root.find("ExternalLoads")
    text = child_text(el, "datafile") if el is not None else ""
    if not text:
        return None
    d = Path(text)
    return d if d.is_absolute() else (p.parent / d).resolve()


def _median(x: np.ndarray) -> float:
    """``np.median`` of a non-empty 1-D array, the same value, without its NaN check (which
    imports ``numpy.ma``, ~10 ms of a fresh run); NaN when ``x`` has any."""
    if np.isnan(x).any():
        return float("nan")
    d = np.sort(x)
    n = d.size
    return float(d[n // 2]) if n % 2 else float((d[n // 2 - 1] + d[n // 2]) / 2.0)
