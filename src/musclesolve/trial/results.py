"""What one trial produces, as tables: muscle forces, activations, actuators, moments, summary.

The core hands over arrays (a :class:`~musclesolve.staticopt.Solution` and the net moments it was
asked to produce); this module turns them into tables with units in the column names, and a
summary a researcher reads first: peak force per muscle, the share of each joint moment carried
by reserve actuators against the 10 % rule of thumb, residuals and the frames not solved optimally.

Inside, the tables are numpy-backed :class:`~musclesolve.table.Table` objects
(:attr:`TrialResults.labelled`, :mod:`musclesolve.trial.result_tables`): the summary, the writers,
the report and the figures read those, so a run never imports pandas. The DataFrame properties
(:attr:`~TrialResults.forces`, :meth:`~TrialResults.tables` …) import it when called.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import numpy as np

from musclesolve.staticopt.solution import Solution
from musclesolve.table import Table, as_table
from musclesolve.trial.checks import TrialInfo
from musclesolve.trial.result_tables import TrialTables, descending_order

if TYPE_CHECKING:
    import pandas as pd

    from musclesolve.report.figure_process import FigureProcess

__all__ = ["RESERVE_SHARE_LIMIT", "TaskResult", "TrialResults", "reserve_share"]


class TaskResult(Protocol):
    """What every task of :func:`musclesolve.trial.run.run` returns, and all that the command
    line and the batch runner use of it.

    Implemented by :class:`TrialResults` (static optimisation),
    :class:`musclesolve.trial.inverse_dynamics.InverseDynamicsTaskResult` and
    :class:`musclesolve.trial.joint_reaction.JointReactionTaskResult`.
    """

    @property
    def name(self) -> str:
        """The trial's name: a safe file-name stem, the prefix of its output files."""
        ...

    @property
    def n_frames(self) -> int:
        """Frames the task produced."""
        ...

    @property
    def n_frames_not_optimal(self) -> int:
        """Frames not solved to optimality (0 for tasks without an optimiser)."""
        ...

    #: the output formats this task can write (a subset of :data:`musclesolve.io.results.FORMATS`)
    supported_formats: ClassVar[tuple[str, ...]]

    def tables(self) -> dict[str, pd.DataFrame]:
        """Every table by name (``time_s`` index)."""
        ...

    def summary_text(self) -> str:
        """A short human-readable summary."""
        ...

    def write(
        self, folder: str | os.PathLike[str], *, formats: Iterable[str] | None = None
    ) -> list[Path]:
        """Write the outputs into ``folder`` (atomically); returns the files written."""
        ...


#: The rule of thumb for reserve actuators: they should carry no more than about 10 % of the net
#: joint moment (Hicks, Uchida, Seth, Rajagopal & Delp 2015, "Is my model good enough?",
#: J Biomech Eng 137:020905, Table 2: reserve actuator moments below ~10 % of the net moment).
RESERVE_SHARE_LIMIT = 0.10


def reserve_share(reserve: np.ndarray, net: np.ndarray) -> np.ndarray:
    """Share of each dof's net moment carried by reserves: max|reserve| / max|net| per column.

    Parameters
    ----------
    reserve, net : (n_frames, n_dofs) [N·m or N]

    Returns
    -------
    (n_dofs,) [1]; 0 where the net moment is zero throughout and the reserve is too, inf where
    only the reserve is nonzero.
    """
    r = np.max(np.abs(reserve), axis=0)
    n = np.max(np.abs(net), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.where(n > 0, r / np.where(n > 0, n, 1.0), np.where(r > 0, np.inf, 0.0))
    return share


@dataclasses.dataclass(frozen=True, eq=False)
class TrialResults:
    """Everything one trial produced.

    Attributes
    ----------
    name
        The trial's name (used as the output files' prefix).
    time
        (n_frames,) [s].
    solution
        The static-optimisation solution.
    moments
        (n_frames, n_dofs) net generalized forces that were distributed [N·m or N].
    inverse_dynamics
        The inverse-dynamics table (OpenSim column names), if the pipeline computed it.
        This and the other tables given (``contact``, ``extra_tables``, ``external_loads``,
        ``model_forces``, ``emg``) are held as :class:`~musclesolve.table.Table` objects
        (pandas DataFrames given are converted; ``.to_pandas()`` gives them back).
    contact
        Joint contact/reaction tables keyed by joint name, if computed.
    extra_tables
        Any other tables (e.g. muscle lengths, moment arms), keyed by a short name.
    external_loads
        The external loads applied, as OpenSim's force file records them (``<body>_<load>_Fx``
        … ``_Tz``, see :func:`musclesolve.trial.static_optimization.external_load_table`;
        appended to ``<name>_StaticOptimization_force.sto`` as OpenSim's ForceReporter does),
        if the trial had any.
    model_forces
        Per passive force of the model, its columns in OpenSim's force file (its record values,
        :func:`musclesolve.trial.static_optimization.model_force_records`).
    force_order
        The model file's forces in OpenSim's ForceReporter order
        (:func:`musclesolve.io.osim.force_order`): the order of :attr:`force_file`'s columns;
        empty: muscles, actuators, then the passive forces.
    settings
        The settings the trial ran with (for the summary and reproducibility).
    info
        What the checks and figures need beyond the solution
        (:class:`~musclesolve.trial.checks.TrialInfo`: dof kinds and units, residual actuators,
        peak external force, COM height, gait events, timings); None: every dof a joint in N·m.
    emg
        EMG envelopes to draw over the activations: time_s index, one column per muscle,
        normalised to [0, 1]; None: none.
    notes
        Things the run noticed and handled that a reader should know (e.g. muscles shorter
        than their tendon slack length in some frames); listed in the summary.
    dof_units
        Per dof, the unit of its generalized force: ``"Nm"`` (rotational) or ``"N"``
        (translational); empty: ``"Nm"`` for every dof.
    actuator_units
        Per other actuator, the unit of its generalized force (``"N"`` or ``"Nm"``); a reserve
        ``<dof>_reserve`` not listed has its dof's unit, any other actuator not listed ``"N"``.
    """

    name: str
    time: np.ndarray
    solution: Solution
    moments: np.ndarray
    inverse_dynamics: Table | None = None
    contact: Mapping[str, Table] = dataclasses.field(default_factory=dict)
    extra_tables: Mapping[str, Table] = dataclasses.field(default_factory=dict)
    external_loads: Table | None = None
    model_forces: Mapping[str, Table] = dataclasses.field(default_factory=dict)
    force_order: tuple[str, ...] = ()
    settings: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    info: TrialInfo | None = None
    emg: Table | None = None
    notes: tuple[str, ...] = ()
    dof_units: tuple[str, ...] = ()
    actuator_units: Mapping[str, str] = dataclasses.field(default_factory=dict)

    supported_formats: ClassVar[tuple[str, ...]] = (
        "sto",
        "csv",
        "parquet",
        "summary",
        "figures",
        "report",
    )

    def __post_init__(self) -> None:
        for name in ("inverse_dynamics", "external_loads", "emg"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, as_table(v))
        for name in ("contact", "extra_tables", "model_forces"):
            object.__setattr__(self, name, {k: as_table(v) for k, v in getattr(self, name).items()})

    @property
    def labelled(self) -> TrialTables:
        """Every table of the trial as a :class:`~musclesolve.table.Table` (no pandas):
        ``results.labelled.forces`` is :attr:`forces` before ``to_pandas()``."""
        return TrialTables(self)

    @property
    def n_frames(self) -> int:
        """Frames solved (or attempted)."""
        return int(self.solution.n_frames)

    @property
    def n_frames_not_optimal(self) -> int:
        """Frames whose status is not optimal."""
        return int((~self.solution.ok).sum())

    def write(
        self,
        folder: str | os.PathLike[str],
        *,
        formats: Iterable[str] | None = None,
        figure_process: FigureProcess | None = None,
    ) -> list[Path]:
        """Write every table, OpenSim's two .sto files, the summary and the figures (see
        :func:`musclesolve.io.results.write_results`; ``figure_process`` draws the figures)."""
        from musclesolve.io.results import FORMATS, write_results

        return write_results(
            self,
            folder,
            formats=FORMATS if formats is None else formats,
            figure_process=figure_process,
        )

    # ------------------------------------------------------------------ tables
    def dof_unit(self, j: int) -> str:
        """``"Nm"`` or ``"N"``: the unit of dof ``j``'s generalized force."""
        return self.dof_units[j] if self.dof_units else "Nm"

    def actuator_unit(self, name: str) -> str:
        """``"Nm"`` or ``"N"``: the unit of actuator ``name``'s generalized force."""
        if name in self.actuator_units:
            return self.actuator_units[name]
        dofs = self.solution.dof_names
        if name.endswith("_reserve") and name[: -len("_reserve")] in dofs:
            return self.dof_unit(dofs.index(name[: -len("_reserve")]))
        return "N"

    @property
    def forces(self) -> pd.DataFrame:
        """Muscle forces [N] (columns: muscle names), then actuator forces [N·m or N]."""
        return self.labelled.forces.to_pandas()

    @property
    def force_file(self) -> pd.DataFrame:
        """The table of ``<name>_StaticOptimization_force.sto``, OpenSim's ForceReporter's
        ``ModelForces``: every force of the model in :attr:`force_order` — muscles and
        actuators their force [N or N·m], a passive force its record columns
        (:attr:`model_forces`) — then the other actuators (force-set files, reserves), then the
        external loads' columns."""
        return self.labelled.force_file.to_pandas()

    @property
    def activation_file(self) -> pd.DataFrame:
        """The table of ``<name>_StaticOptimization_activation.sto``: :attr:`activations` with
        the model's muscles and actuators in :attr:`force_order` (OpenSim's: its ForceSet's
        actuators in file order), then the other actuators."""
        return self.labelled.activation_file.to_pandas()

    @property
    def activations(self) -> pd.DataFrame:
        """Muscle activations [1], then actuator controls [1] (OpenSim's activation file)."""
        return self.labelled.activations.to_pandas()

    @property
    def muscle_moments(self) -> np.ndarray:
        """(n_frames, n_dofs) generalized force produced by the muscles [N·m or N]."""
        s = self.solution
        return np.asarray(self.moments) - s.reserve_moments + s.moment_residuals

    @property
    def forces_table(self) -> pd.DataFrame:
        """:attr:`forces` with units in the labels: ``<muscle>_force_N``, then
        ``<actuator>_force_N`` or ``<actuator>_moment_Nm`` (:attr:`forces` keeps OpenSim's
        names, those of the .sto file)."""
        return self.labelled.forces_table.to_pandas()

    @property
    def activations_table(self) -> pd.DataFrame:
        """:attr:`activations` labelled ``<muscle>_activation`` and ``<actuator>_control``
        (both dimensionless [1])."""
        return self.labelled.activations_table.to_pandas()

    @property
    def moments_table(self) -> pd.DataFrame:
        """Per dof: net moment, muscle moment, reserve moment and residual, labelled
        ``<dof>_net_Nm`` … (``_N`` for a translational dof)."""
        return self.labelled.moments_table.to_pandas()

    @property
    def status(self) -> pd.DataFrame:
        """Per frame: status, reason, objective, KKT residual."""
        return self.labelled.status.to_pandas()

    @property
    def muscle_summary(self) -> pd.DataFrame:
        """Per muscle: peak force [N], time of the peak [s], peak and mean activation."""
        return self.labelled.muscle_summary.to_pandas()

    @property
    def info_or_default(self) -> TrialInfo:
        """:attr:`info`, or (None) the defaults: every dof a joint in N·m, every actuator a
        reserve."""
        if self.info is not None:
            return self.info
        n = len(self.solution.dof_names)
        return TrialInfo(
            dof_units=("N·m",) * n,
            dof_kinds=("joint",) * n,
            actuator_kinds=("reserve",) * len(self.solution.actuator_names),
        )

    @property
    def emg_envelopes(self) -> pd.DataFrame | None:
        """EMG envelopes to draw over the activations (time_s index, one column per muscle,
        [0, 1]): :attr:`emg`, else the setup's [emg] excitations (the ``emg_excitations``
        table, :mod:`musclesolve.signal.emg`), else None."""
        t = self.labelled.emg_envelopes
        return None if t is None else t.to_pandas()

    @property
    def dof_summary(self) -> pd.DataFrame:
        """Per dof: its kind and unit, peak net, muscle and reserve generalized force, the
        reserve's share of the peak net moment [%] and the verdict of Hicks et al. (2015)
        (:func:`~musclesolve.trial.checks.reserve_check`), the largest equality residual.

        Value columns carry their unit: ``…_Nm`` for rotational dofs, ``…_N`` for translational
        ones (NaN in the other); the ``_N`` columns exist only when a dof is a translation.
        """
        return self.labelled.dof_summary.to_pandas()

    @property
    def max_reserve_share(self) -> float:
        """Largest reserve share of the joint dofs (residual dofs and dofs actuated by reserves
        alone excluded) [1]; 0 when there are none."""
        d = self.labelled.dof_summary
        joint = d.column("kind") == "joint"
        share = np.asarray(d.column("reserve_share_pct")[joint], dtype=float) / 100
        return float(np.max(share)) if share.size else 0.0

    @property
    def residual_summary(self) -> pd.DataFrame:
        """Per residual actuator (:mod:`musclesolve.trial.checks`): peak |force| [N] or
        |moment| [N·m], its limit from Hicks et al. (2015) and whether it is within it."""
        return self.labelled.residual_summary.to_pandas()

    @property
    def events_table(self) -> pd.DataFrame | None:
        """The gait events (side, event, time_s, percent_cycle), or None."""
        ev = self.labelled.events
        return None if ev is None else ev.to_pandas()

    @property
    def frames_not_optimal(self) -> pd.DataFrame:
        """The frames whose status is not optimal, with the reason."""
        st = self.status  # filtered as a frame: its string columns keep their dtype when empty
        return st[st["status"] != "optimal"]

    def checks_text(self) -> list[str]:
        """The residual and reserve checks as Markdown lines (summary and report)."""
        info = self.info_or_default
        lines: list[str] = []
        rs = self.labelled.residual_summary
        if len(rs):
            f, h = info.peak_external_force_N, info.com_height_m
            lines += ["## Residuals (Hicks et al. 2015)", ""]
            if f is None:
                lines.append("No external loads: no guideline for the residuals.")
            else:
                lines.append(
                    f"Peak external force {f:.1f} N; limits: residual forces ≤ 5 % of it "
                    f"= {0.05 * f:.1f} N"
                    + (
                        f"; residual moments ≤ 1 % × COM height {h:.3f} m × {f:.1f} N "
                        f"= {0.01 * h * f:.2f} N·m."
                        if h is not None
                        else "."
                    )
                )
            lines += [
                "",
                "| actuator | kind | peak [N or N·m] | limit | within |",
                "|---|---|---:|---:|:---:|",
            ]
            for a, row in _rows(rs):
                is_f = row["kind"] == "residual force"
                peak = row["peak_abs_N"] if is_f else row["peak_abs_Nm"]
                lim = row["limit_N"] if is_f else row["limit_Nm"]
                unit = "N" if is_f else "N·m"
                ok = "yes" if row["within_limit"] else ("no" if np.isfinite(lim) else "–")
                lim_s = f"{lim:.2f} {unit}" if np.isfinite(lim) else "–"
                lines.append(f"| {a} | {row['kind']} | {peak:.2f} {unit} | {lim_s} | {ok} |")
            lines.append("")
        lines += [
            "## Joints: reserves against the peak net moment (Hicks et al. 2015: ≤ 5 % good, "
            "≤ 10 % acceptable)",
            "",
            "| dof | kind | peak net | peak muscles | peak reserve | reserve share | check "
            "| max equality residual |",
            "|---|---|---:|---:|---:|---:|:---:|---:|",
        ]
        d = self.labelled.dof_summary
        for dof, row in _rows(d):
            suf = "N" if row["unit"] == "N" else "Nm"
            u = row["unit"]
            lines.append(
                f"| {dof} | {row['kind']} | {row[f'peak_abs_net_{suf}']:.3f} {u} | "
                f"{row[f'peak_abs_muscles_{suf}']:.3f} {u} | "
                f"{row[f'peak_abs_reserve_{suf}']:.3f} {u} | {row['reserve_share_pct']:.2f} % | "
                f"{row['reserve_check']} | {row[f'max_abs_equality_residual_{suf}']:.1e} {u} |"
            )
        alone = [str(x) for x in d.index[d.column("kind") == "reserves alone"]]
        if alone:
            lines += [
                "",
                f"Actuated by reserves alone (no muscle crosses them): {', '.join(alone)}.",
            ]
        return lines

    def summary_text(self) -> str:
        """A short human-readable summary (what the CLI prints and writes as summary.md)."""
        s = self.solution
        info = self.info_or_default
        lines = [f"# {self.name}", ""]
        lines.append(
            f"{s.n_frames} frames, {len(s.muscle_names)} muscles, {len(s.dof_names)} dofs, "
            f"{len(s.actuator_names)} other actuators; criterion {s.criterion}; solver {s.solver}; "
            f"{s.wall_time_s * 1e3:.1f} ms ({s.wall_time_per_frame_s * 1e6:.1f} µs/frame)."
        )
        n_bad = int((~s.ok).sum())
        lines.append(
            f"Frames not optimal: {n_bad}"
            + ("" if not n_bad else f" (first at t = {float(self.time[~s.ok][0]):.4f} s)")
            + "."
        )
        if self.notes:
            lines += ["", "## Notes", ""]
            lines += [f"- {n}" for n in self.notes]
        ev = info.events
        if ev is not None:
            lines += ["", f"## Gait events ({ev.source})", ""]
            c = ev.cycle
            if c is not None:
                lines.append(
                    f"Gait cycle: {c[0]} foot strike {c[1]:.3f} s → {c[2]:.3f} s "
                    f"({c[2] - c[1]:.3f} s)."
                )
            for side, kind, t in ev.events():
                pct = f" ({ev.percent([t])[0]:.1f} % of the cycle)" if c is not None else ""
                lines.append(f"- {side} {kind.replace('_', ' ')}: {t:.3f} s{pct}")
        lines += ["", "## Muscles (peak force)", ""]
        ms = self.labelled.muscle_summary
        ms = ms.rows(descending_order(ms.column("peak_force_N")))
        lines.append("| muscle | peak force [N] | at [s] | peak activation [1] |")
        lines.append("|---|---:|---:|---:|")
        for m, row in _rows(ms):
            lines.append(
                f"| {m} | {row['peak_force_N']:.1f} | {row['time_of_peak_s']:.3f} | "
                f"{row['peak_activation']:.3f} |"
            )
        lines += ["", *self.checks_text()]
        return "\n".join(lines) + "\n"

    def tables(self) -> dict[str, pd.DataFrame]:
        """Every table by name (the names of the CSV/Parquet files): forces, activations,
        moments, status, muscle_summary, dof_summary, residual_summary (when there are
        residual actuators), events (when known), inverse_dynamics, ``contact_<joint>`` and
        the extra tables."""
        return {k: t.to_pandas() for k, t in self.labelled.tables().items()}


def _rows(table: Table) -> Any:
    """(index label, {column: value}) per row of ``table`` (what ``DataFrame.iterrows``
    gives, without pandas)."""
    cols = [c.tolist() for c in table.data]
    for i, label in enumerate(table.index.tolist()):
        yield label, {c: v[i] for c, v in zip(table.columns, cols, strict=True)}
