"""Inverse dynamics of an OpenSim model from a coordinates file and external loads (the ID tool).

``inverse_dynamics(model, coordinates, external_loads, lowpass_hz=6)`` gives the same numbers
as OpenSim 4.6's InverseDynamicsTool: the coordinates are processed as the tool does
(:func:`musclesolve.signal.opensim.opensim_coordinates`: pad, re-sample, 3rd-order Butterworth
forward–backward, quintic GCV splines → q, u, udot), the external loads are sampled at the same
times (cubic GCV splines, :mod:`musclesolve.io.external_loads`) and the generalized forces come
from :class:`musclesolve.model.dynamics.InverseDynamics` (constraints ignored, gravity from the
model, muscles excluded). ``method="butterworth"`` uses the library's own 4th-order zero-lag
Butterworth and finite differences instead.

:func:`read_id_setup` / :func:`run_id_setup` read and run an OpenSim ``InverseDynamicsTool`` setup
(.xml; paths relative to it); :func:`write_generalized_forces` writes OpenSim's .sto layout.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError, MuscleSolveWarning
from musclesolve.io.external_loads import (
    ExternalLoads,
    read_external_loads,
    sample_external_loads,
)
from musclesolve.io.storage import Storage, read_storage, write_storage
from musclesolve.io.xmlsetup import (
    child_text,
    parse_xml,
    setup_file_path,
    upgrade_to_inverse_dynamics_tool,
)
from musclesolve.model.dynamics import (
    BodyLoad,
    InverseDynamics,
    generalized_force_labels,
    tree_order,
)
from musclesolve.signal.opensim import (
    ProcessedCoordinates,
)

__all__ = [
    "InverseDynamicsResult",
    "InverseDynamicsSetup",
    "InverseDynamicsTaskResult",
    "body_loads",
    "inverse_dynamics",
    "read_id_setup",
    "run_id_setup",
    "write_generalized_forces",
]

FloatArray = npt.NDArray[np.float64]

STO_NAME = "Inverse Dynamics Generalized Forces"

log = logging.getLogger("musclesolve")


@dataclasses.dataclass(frozen=True)
class InverseDynamicsResult:
    """Generalized forces of a trial.

    Attributes
    ----------
    time
        (n_frames,) [s].
    coordinate_names
        Coordinates in multibody-tree order (OpenSim's output order).
    labels
        OpenSim's column names (``<coord>_moment`` / ``<coord>_force``), same order.
    generalized_forces
        (n_frames, n_coords) [N·m for rotational coordinates, N otherwise], same order.
    kinematics
        The q, u, udot used (columns in ``model.coordinate_names`` order).
    """

    time: FloatArray
    coordinate_names: tuple[str, ...]
    labels: tuple[str, ...]
    generalized_forces: FloatArray
    kinematics: ProcessedCoordinates

    def to_dataframe(self) -> Any:  # pandas at the edge
        """The generalized forces as a :class:`pandas.DataFrame` (time index, OpenSim's names)."""
        import pandas as pd

        return pd.DataFrame(
            self.generalized_forces,
            columns=list(self.labels),
            index=pd.Index(self.time, name="time"),
        )

    def column(self, label: str) -> FloatArray:
        """One column by OpenSim name (``knee_angle_r_moment``) or coordinate name."""
        if label in self.labels:
            return self.generalized_forces[:, self.labels.index(label)]
        if label in self.coordinate_names:
            return self.generalized_forces[:, self.coordinate_names.index(label)]
        raise InputError(f"no generalized force {label!r}; columns are {', '.join(self.labels)}")


@dataclasses.dataclass(frozen=True)
class InverseDynamicsSetup:
    """The settings of an OpenSim ``InverseDynamicsTool`` setup file (paths resolved).

    Attributes
    ----------
    path
        The setup file.
    model_file, coordinates_file, external_loads_file
        Resolved paths (external loads None when absent).
    lowpass_cutoff
        ``lowpass_cutoff_frequency_for_coordinates`` [Hz] (negative: no filtering).
    time_range
        (t0, t1) [s] or None.
    forces_to_exclude
        As listed.
    output_file
        Where OpenSim would write the generalized forces (results_directory/output_gen_force_file,
        ``.sto`` appended when it has no extension).
    coordinates_in_degrees
        The 2.x property, as written (None when absent): read, but not applied by
        :func:`run_id_setup`, as OpenSim ≥ 3.0 does not apply it.
    """

    path: Path
    model_file: Path
    coordinates_file: Path
    external_loads_file: Path | None
    lowpass_cutoff: float
    time_range: tuple[float, float] | None
    forces_to_exclude: tuple[str, ...]
    output_file: Path
    coordinates_in_degrees: bool | None = None


def read_id_setup(path: str | os.PathLike[str]) -> InverseDynamicsSetup:
    """Read an InverseDynamicsTool setup (.xml, OpenSim 2.x–4.x); paths relative to its folder.

    A document older than ``Version`` 20202 with an ``AnalyzeTool`` and an ``InverseDynamics``
    analysis is read as OpenSim's ``InverseDynamicsTool`` reads it
    (:func:`musclesolve.io.xmlsetup.upgrade_to_inverse_dynamics_tool`).

    Raises
    ------
    InputError
        Missing file, no ``<InverseDynamicsTool>``, no model or coordinates file, a bad number.
    """
    p = Path(path)
    root = parse_xml(p, "setup file")
    el = root if root.tag == "InverseDynamicsTool" else root.find("InverseDynamicsTool")
    if el is None:  # an older document with an AnalyzeTool + InverseDynamics analysis
        el = upgrade_to_inverse_dynamics_tool(root, str(p))
    if el is None:
        raise InputError(f"{p}: no <InverseDynamicsTool> element")

    def text(tag: str) -> str:
        return child_text(el, tag)

    base = p.parent
    model = text("model_file")
    coords = text("coordinates_file")
    if not model:
        raise InputError(f"{p}: <model_file> is empty")
    if not coords:
        raise InputError(f"{p}: <coordinates_file> is empty")
    ext = text("external_loads_file")
    try:
        cutoff = float(text("lowpass_cutoff_frequency_for_coordinates") or -1.0)
        tr = [float(v) for v in text("time_range").split()]
    except ValueError as exc:
        raise InputError(f"{p}: a number could not be read: {exc}") from exc
    if tr and len(tr) != 2:
        raise InputError(f"{p}: <time_range> needs two numbers, got {tr}")
    out_name = text("output_gen_force_file") or "inverse_dynamics.sto"
    if not Path(out_name).suffix:
        out_name += ".sto"
    results = text("results_directory") or "."
    deg = text("coordinates_in_degrees").lower()
    return InverseDynamicsSetup(
        path=p,
        model_file=setup_file_path(base, model) or base / model,
        coordinates_file=setup_file_path(base, coords) or base / coords,
        external_loads_file=setup_file_path(base, ext),
        lowpass_cutoff=cutoff,
        time_range=(tr[0], tr[1]) if tr else None,
        forces_to_exclude=tuple(text("forces_to_exclude").split()),
        output_file=base / results / Path(out_name).name,
        coordinates_in_degrees=(deg in ("true", "1", "yes")) if deg else None,
    )


def _as_model(model: Any) -> Any:
    if isinstance(model, (str, os.PathLike)):
        from musclesolve.io.osim import read_osim

        return read_osim(Path(model))
    return model


def _as_storage(coordinates: Any) -> Storage:
    if isinstance(coordinates, Storage):
        return coordinates
    return read_storage(coordinates)


def inverse_dynamics(
    model: Any,
    coordinates: Any,
    external_loads: ExternalLoads | str | os.PathLike[str] | None = None,
    *,
    lowpass_hz: float | None = None,
    time_range: Sequence[float] | None = None,
    method: str = "opensim",
    dynamics: InverseDynamics | None = None,
    in_degrees: bool | None = None,
    ignore_extra_columns: bool = False,
    missing_coordinates: str = "error",
    exclude_forces: Sequence[str] = (),
) -> InverseDynamicsResult:
    """Generalized forces of a trial, as OpenSim's InverseDynamicsTool computes them.

    Parameters
    ----------
    model
        A :class:`musclesolve.model.Model` or an .osim path.
    coordinates
        A :class:`musclesolve.io.storage.Storage` or a .mot/.sto path: one column per coordinate
        of the model (degrees for rotational coordinates when the header says ``inDegrees=yes``).
    external_loads
        An :class:`~musclesolve.io.external_loads.ExternalLoads`, an ExternalLoads .xml path, or
        None.
    lowpass_hz
        Low-pass cut-off [Hz]; None = no filtering (OpenSim's default: a negative
        ``lowpass_cutoff_frequency_for_coordinates``). ``method="butterworth"`` needs one.
    time_range
        (t0, t1) [s]; None = the whole file.
    method
        "opensim" (OpenSim's processing, default) or "butterworth" (the library's 4th-order
        zero-lag Butterworth and finite differences on the file's own time stamps).
    dynamics
        A prebuilt :class:`InverseDynamics` for ``model`` (saves building it again).
    in_degrees
        Whether rotational columns are in degrees, for files whose header has no ``inDegrees``
        line (None: OpenSim's rule, :mod:`musclesolve.io.storage`); the header wins otherwise.
    ignore_extra_columns
        Accept file columns that are not coordinates of the model (OpenSim ignores them; by
        default they are an error, since they usually mean the wrong model or file).
    missing_coordinates
        ``"error"`` (default), or ``"default"``: coordinates the file lacks are held at their
        default values with a warning, as OpenSim's InverseDynamicsTool does.
    exclude_forces
        Names of the model's passive forces to leave out; every other one acts
        (``model.forces``, as OpenSim's InverseDynamicsSolver applies every enabled force).

    Raises
    ------
    InputError
        Coordinates missing from the file or extra columns, external-load columns missing, a time
        range outside the data, an external load on a body the model lacks.
    """
    from musclesolve.trial.kinematics import model_kinematics

    mdl = _as_model(model)
    names = tuple(mdl.coordinate_names)
    kin = model_kinematics(
        mdl,
        _as_storage(coordinates),
        tool="inverse_dynamics",
        method=method,
        lowpass_hz=lowpass_hz,
        time_range=time_range,
        in_degrees=in_degrees,
        extra_columns="ignore" if ignore_extra_columns else "error",
        missing_columns=missing_coordinates,
    )
    loads = body_loads(mdl, external_loads, kin.time)
    idyn = dynamics if dynamics is not None else InverseDynamics(mdl)
    tau = idyn.generalized_forces(kin.q, kin.u, kin.udot, loads, exclude_forces=exclude_forces)
    order = tree_order(mdl)
    idx = [names.index(c) for c in order]
    return InverseDynamicsResult(
        time=kin.time,
        coordinate_names=order,
        labels=generalized_force_labels(mdl),
        generalized_forces=np.ascontiguousarray(tau[:, idx]),
        kinematics=kin,
    )


def body_load(sampled: Any) -> BodyLoad:
    """The :class:`BodyLoad` of one sampled external load
    (:func:`musclesolve.io.external_loads.sample_external_loads`), in its file's frames."""
    spec = sampled.spec
    return BodyLoad(
        body=spec.applied_to_body,
        force=sampled.force,
        point=sampled.point,
        torque=sampled.torque,
        force_frame=spec.force_expressed_in_body,
        point_frame=spec.point_expressed_in_body,
        name=spec.name,
    )


def body_loads(
    model: Any,
    external_loads: ExternalLoads | str | os.PathLike[str] | Sequence[BodyLoad] | None,
    time: Any,
) -> list[BodyLoad]:
    """The external loads of a trial as :class:`BodyLoad` objects sampled at ``time`` [s].

    ``external_loads`` is an :class:`ExternalLoads`, an ExternalLoads .xml path, None (no
    loads), or loads already sampled at ``time`` (returned as they are: a trial samples its
    loads once). Raises :class:`InputError` for unknown bodies, missing columns or times
    outside the load data.

    An OpenSim 3.x ExternalLoads document (``Version`` < 40000) that names an
    ``external_loads_model_kinematics_file`` gets 3.x's semantics: its ground-expressed points
    are fixed in their applied bodies with those kinematics
    (:func:`musclesolve.trial.load_kinematics.opensim3_body_loads`, logged at INFO); a 4.x
    document's is ignored, as OpenSim 4.x does (logged at INFO).
    """
    if external_loads is None:
        return []
    if isinstance(external_loads, list | tuple) and all(
        isinstance(x, BodyLoad) for x in external_loads
    ):
        return list(external_loads)
    if isinstance(external_loads, ExternalLoads):
        el = external_loads
    elif isinstance(external_loads, str | os.PathLike):
        el = read_external_loads(external_loads)
    else:
        raise InputError(
            f"external loads: an ExternalLoads, an .xml path or sampled BodyLoads, not "
            f"{type(external_loads).__name__}"
        )
    if el.load_kinematics is not None:  # only read for OpenSim 3.x documents
        from musclesolve.trial.load_kinematics import opensim3_body_loads

        return opensim3_body_loads(model, el, time)
    if el.load_kinematics_file is not None:
        log.info(
            "%s (Version %s) names external_loads_model_kinematics_file %s: ignored, as OpenSim "
            "4.x ignores it",
            el.path,
            el.opensim_version,
            el.load_kinematics_file,
        )
    return [
        body_load(s)
        for s in sample_external_loads(
            el, time, body_names=model.body_names, ground_name=model.ground_name
        )
    ]


def write_generalized_forces(path: str | os.PathLike[str], result: InverseDynamicsResult) -> Path:
    """Write the generalized forces as OpenSim does (``Inverse Dynamics Generalized Forces``)."""
    return write_storage(path, result.time, result.labels, result.generalized_forces, name=STO_NAME)


#: forces_to_exclude keywords (DynamicsTool::disableModelForces, case-insensitive)
_KEYWORDS = ("ALL", "ACTUATORS", "MUSCLES")


def run_id_setup(
    path: str | os.PathLike[str],
    *,
    output: str | os.PathLike[str] | None = None,
    write: bool = True,
    ignore_unsupported_forces: bool = False,
) -> InverseDynamicsResult:
    """Run an OpenSim InverseDynamicsTool setup file.

    ``ignore_unsupported_forces``: leave out model forces the library cannot compute (with a
    warning listing them; OpenSim's ID applies them) instead of raising a ModelError.

    ``forces_to_exclude`` containing ``All`` also drops the external loads (as OpenSim); muscles
    and actuators never act in this computation. The model's passive forces act unless
    ``forces_to_exclude`` names them or says ``All`` (``DynamicsTool::disableModelForces``:
    keywords in any case, names exactly); a name that is none of the model's forces (e.g. a
    force group, which is not read) is warned about. The result is written to ``output``
    (default: the setup's results_directory/output_gen_force_file) when ``write``.

    The coordinates file is read as the tool reads it: columns that are not coordinates of the
    model are ignored (logged at INFO), a coordinate the file lacks is held at its default value
    (with a warning naming it), and the file's own header says whether it is in degrees.
    """
    setup = read_id_setup(path)
    if setup.coordinates_in_degrees is not None:
        log.info(
            "%s: coordinates_in_degrees is ignored, as OpenSim's InverseDynamicsTool has "
            "ignored it since 3.0 (opensim-core 6ec8815: 'the data source now knows about its "
            "own units'): the coordinates file's header decides",
            path,
        )
    ext = setup.external_loads_file
    exclude_all = any(f.lower() == "all" for f in setup.forces_to_exclude)
    if exclude_all:
        ext = None
    from musclesolve.io.osim import read_osim

    model = read_osim(setup.model_file, ignore_unsupported_forces=ignore_unsupported_forces)
    # the ForceSet's: DynamicsTool::disableModelForces does not reach the <components>' forces
    passive = [f.name for f in model.forces if f.name not in set(model.component_forces)]
    # (not `ext is None`: a setup without external loads keeps its passive forces)
    excluded = passive if exclude_all else [n for n in setup.forces_to_exclude if n in passive]
    known = {*passive, *model.muscle_names, *(a.name for a in model.actuators)}
    reached = [n for n in setup.forces_to_exclude if n in set(model.component_forces)]
    if reached:
        warnings.warn(
            f"{path}: forces_to_exclude names {', '.join(map(repr, reached))}, in the model's "
            "<components>: OpenSim's InverseDynamicsTool excludes ForceSet members only, so "
            "they still act",
            MuscleSolveWarning,
            stacklevel=2,
        )
    unknown = [
        n
        for n in setup.forces_to_exclude
        if n.upper() not in _KEYWORDS and n not in known and n not in reached
    ]
    if unknown and passive:
        warnings.warn(
            f"{path}: forces_to_exclude names {', '.join(map(repr, unknown))}, which are not "
            "forces of the model (force groups are not read); the passive forces "
            f"{', '.join(n for n in passive if n not in excluded)} still act",
            MuscleSolveWarning,
            stacklevel=2,
        )
    res = inverse_dynamics(
        model,
        setup.coordinates_file,
        ext,
        lowpass_hz=setup.lowpass_cutoff if setup.lowpass_cutoff >= 0 else None,
        time_range=setup.time_range,
        ignore_extra_columns=True,
        missing_coordinates="default",
        exclude_forces=excluded,
    )
    if write:
        write_generalized_forces(output if output is not None else setup.output_file, res)
    return res


@dataclasses.dataclass(frozen=True, eq=False)
class InverseDynamicsTaskResult:
    """The inverse-dynamics task's :class:`~musclesolve.trial.results.TaskResult`.

    Attributes
    ----------
    name
        The trial's name.
    result
        The generalized forces.
    output_file
        The name of the generalized-forces .sto in the output folder: an OpenSim setup's
        ``output_gen_force_file``, else ``<name>_InverseDynamics.sto``.
    """

    name: str
    result: InverseDynamicsResult
    output_file: str = ""

    supported_formats: ClassVar[tuple[str, ...]] = ("sto", "csv", "parquet", "summary")

    @property
    def n_frames(self) -> int:
        """Frames of generalized forces."""
        return int(self.result.time.size)

    @property
    def n_frames_not_optimal(self) -> int:
        """0: inverse dynamics has no optimiser."""
        return 0

    @property
    def sto_name(self) -> str:
        """The file name of the generalized forces."""
        return self.output_file or f"{self.name}_InverseDynamics.sto"

    def labelled_tables(self) -> dict[str, Any]:
        """:meth:`tables` as :class:`~musclesolve.table.Table` objects (no pandas)."""
        from musclesolve.table import Table

        r = self.result
        return {
            "inverse_dynamics": Table.from_matrix(r.time, "time_s", r.labels, r.generalized_forces)
        }

    def tables(self) -> dict[str, Any]:
        """``inverse_dynamics``: the generalized forces (``time_s`` index, OpenSim's labels)."""
        return {k: t.to_pandas() for k, t in self.labelled_tables().items()}

    def summary_text(self) -> str:
        """Frames, time span, and the peak |generalized force| of each coordinate."""
        r = self.result
        t = r.time
        lines = [f"# {self.name}", ""]
        span = f"{float(t[0]):.4f}–{float(t[-1]):.4f} s" if t.size else "no frames"
        lines.append(
            f"Inverse dynamics: {t.size} frames ({span}), {len(r.labels)} generalized forces."
        )
        lines += ["", "| generalized force | peak abs |", "|---|---:|"]
        peak = np.max(np.abs(r.generalized_forces), axis=0) if t.size else np.zeros(len(r.labels))
        for label, v in zip(r.labels, peak, strict=True):
            unit = "N" if label.endswith("_force") else "N·m"
            lines.append(f"| {label} | {float(v):.3f} {unit} |")
        return "\n".join(lines) + "\n"

    def write(self, folder: str | os.PathLike[str], *, formats: Any = None) -> list[Path]:
        """Write the generalized forces (.sto, OpenSim's layout), the table (.csv/.parquet) and
        the summary, as ``formats`` asks (default all of them)."""
        from musclesolve.io.results import write_task_outputs

        return write_task_outputs(
            folder,
            self.name,
            task="inverse-dynamics",
            formats=formats,
            supported=self.supported_formats,
            sto_files={self.sto_name: lambda path: write_generalized_forces(path, self.result)},
            tables=self.labelled_tables,
            summary=self.summary_text,
        )
