"""What one trial produces, as tables: muscle forces, activations, actuators, moments, summary.

The core hands over arrays (a :class:`~musclesolve.staticopt.Solution` and the net moments it was
asked to produce); this module turns them into pandas tables with units in the column names, and
a summary a researcher reads first: peak force per muscle, the share of each joint moment carried
by reserve actuators against the 10 % rule of thumb, residuals and the frames not solved optimally.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import numpy as np
import pandas as pd

from musclesolve.staticopt.solution import Solution
from musclesolve.trial.checks import TrialInfo, reserve_check

if TYPE_CHECKING:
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
    inverse_dynamics: pd.DataFrame | None = None
    contact: Mapping[str, pd.DataFrame] = dataclasses.field(default_factory=dict)
    extra_tables: Mapping[str, pd.DataFrame] = dataclasses.field(default_factory=dict)
    external_loads: pd.DataFrame | None = None
    model_forces: Mapping[str, pd.DataFrame] = dataclasses.field(default_factory=dict)
    force_order: tuple[str, ...] = ()
    settings: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    info: TrialInfo | None = None
    emg: pd.DataFrame | None = None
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

    def _index(self) -> pd.Index:
        return pd.Index(np.asarray(self.time, dtype=np.float64), name="time_s")

    @property
    def forces(self) -> pd.DataFrame:
        """Muscle forces [N] (columns: muscle names), then actuator forces [N·m or N]."""
        s = self.solution
        df = pd.DataFrame(s.forces, columns=list(s.muscle_names), index=self._index())
        for k, a in enumerate(s.actuator_names):
            df[a] = s.actuator_forces[:, k]
        return df

    @property
    def force_file(self) -> pd.DataFrame:
        """The table of ``<name>_StaticOptimization_force.sto``, OpenSim's ForceReporter's
        ``ModelForces``: every force of the model in :attr:`force_order` — muscles and
        actuators their force [N or N·m], a passive force its record columns
        (:attr:`model_forces`) — then the other actuators (force-set files, reserves), then the
        external loads' columns."""
        forces = self.forces
        blocks: dict[str, pd.DataFrame] = {c: forces[[c]] for c in forces.columns}
        for name, df in self.model_forces.items():  # labels may repeat (PotentialEnergy)
            blocks[name] = df.set_axis(forces.index, axis=0)
        listed = [n for n in self.force_order if n in blocks]
        rest = [n for n in blocks if n not in set(listed)]
        parts = [blocks[n] for n in (*listed, *rest)]
        if self.external_loads is not None:
            parts.append(self.external_loads.set_axis(forces.index, axis=0))
        return pd.concat(parts, axis=1)

    @property
    def activation_file(self) -> pd.DataFrame:
        """The table of ``<name>_StaticOptimization_activation.sto``: :attr:`activations` with
        the model's muscles and actuators in :attr:`force_order` (OpenSim's: its ForceSet's
        actuators in file order), then the other actuators."""
        act = self.activations
        listed = [n for n in self.force_order if n in act.columns]
        return act[[*listed, *(c for c in act.columns if c not in set(listed))]]

    @property
    def activations(self) -> pd.DataFrame:
        """Muscle activations [1], then actuator controls [1] (OpenSim's activation file)."""
        s = self.solution
        df = pd.DataFrame(s.activations, columns=list(s.muscle_names), index=self._index())
        for k, a in enumerate(s.actuator_names):
            df[a] = s.actuator_controls[:, k]
        return df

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
        s = self.solution
        muscles = set(s.muscle_names)

        def label(c: str) -> str:
            if c in muscles:
                return f"{c}_force_N"
            return f"{c}_moment_Nm" if self.actuator_unit(c) == "Nm" else f"{c}_force_N"

        return self.forces.rename(columns=label)

    @property
    def activations_table(self) -> pd.DataFrame:
        """:attr:`activations` labelled ``<muscle>_activation`` and ``<actuator>_control``
        (both dimensionless [1])."""
        muscles = set(self.solution.muscle_names)
        return self.activations.rename(
            columns=lambda c: f"{c}_activation" if c in muscles else f"{c}_control"
        )

    @property
    def moments_table(self) -> pd.DataFrame:
        """Per dof: net moment, muscle moment, reserve moment and residual, labelled
        ``<dof>_net_Nm`` … (``_N`` for a translational dof)."""
        s = self.solution
        cols: dict[str, np.ndarray] = {}
        mm = self.muscle_moments
        for j, d in enumerate(s.dof_names):
            u = self.dof_unit(j)
            cols[f"{d}_net_{u}"] = np.asarray(self.moments)[:, j]
            cols[f"{d}_muscles_{u}"] = mm[:, j]
            cols[f"{d}_reserve_{u}"] = s.reserve_moments[:, j]
            cols[f"{d}_residual_{u}"] = s.moment_residuals[:, j]
        return pd.DataFrame(cols, index=self._index())

    @property
    def status(self) -> pd.DataFrame:
        """Per frame: status, reason, objective, KKT residual."""
        s = self.solution
        return pd.DataFrame(
            {
                "status": s.status,
                "reason": list(s.reasons),
                "objective": s.objective,
                "kkt_residual": s.kkt_residuals,
                "max_abs_moment_residual": np.max(np.abs(s.moment_residuals), axis=1)
                if s.moment_residuals.size
                else np.zeros(s.n_frames),
            },
            index=self._index(),
        )

    @property
    def muscle_summary(self) -> pd.DataFrame:
        """Per muscle: peak force [N], time of the peak [s], peak and mean activation."""
        s = self.solution
        t = np.asarray(self.time)
        k = np.argmax(s.forces, axis=0) if s.n_frames else np.zeros(len(s.muscle_names), int)
        return pd.DataFrame(
            {
                "peak_force_N": s.forces.max(axis=0),
                "time_of_peak_s": t[k],
                "peak_activation": s.activations.max(axis=0),
                "mean_activation": s.activations.mean(axis=0),
            },
            index=pd.Index(list(s.muscle_names), name="muscle"),
        )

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
        if self.emg is not None:
            return self.emg
        ex = self.extra_tables.get("emg_excitations")
        if ex is None:
            return None
        return ex.rename(columns=lambda c: str(c).removesuffix("_excitation"))

    @property
    def dof_summary(self) -> pd.DataFrame:
        """Per dof: its kind and unit, peak net, muscle and reserve generalized force, the
        reserve's share of the peak net moment [%] and the verdict of Hicks et al. (2015)
        (:func:`~musclesolve.trial.checks.reserve_check`), the largest equality residual.

        Value columns carry their unit: ``…_Nm`` for rotational dofs, ``…_N`` for translational
        ones (NaN in the other); the ``_N`` columns exist only when a dof is a translation.
        """
        s = self.solution
        info = self.info_or_default
        net = np.asarray(self.moments)
        share = reserve_share(s.reserve_moments, net)
        kinds = list(info.dof_kinds)
        units = np.array(info.dof_units)
        cols: dict[str, Any] = {"kind": kinds, "unit": list(units)}
        values = {
            "peak_abs_net": np.max(np.abs(net), axis=0),
            "peak_abs_muscles": np.max(np.abs(self.muscle_moments), axis=0),
            "peak_abs_reserve": np.max(np.abs(s.reserve_moments), axis=0),
        }
        suffixes = [("Nm", "N·m")] + ([("N", "N")] if (units == "N").any() else [])
        for key, v in values.items():
            for suf, unit in suffixes:
                cols[f"{key}_{suf}"] = np.where(units == unit, v, np.nan)
        cols["reserve_share_pct"] = 100 * share
        cols["reserve_check"] = [
            reserve_check(float(x), k) for x, k in zip(share, kinds, strict=True)
        ]
        res = np.max(np.abs(s.moment_residuals), axis=0)
        for suf, unit in suffixes:
            cols[f"max_abs_equality_residual_{suf}"] = np.where(units == unit, res, np.nan)
        return pd.DataFrame(cols, index=pd.Index(list(s.dof_names), name="dof"))

    @property
    def max_reserve_share(self) -> float:
        """Largest reserve share of the joint dofs (residual dofs and dofs actuated by reserves
        alone excluded) [1]; 0 when there are none."""
        d = self.dof_summary
        share = d.loc[d["kind"] == "joint", "reserve_share_pct"].to_numpy(float) / 100
        return float(np.max(share)) if share.size else 0.0

    @property
    def residual_summary(self) -> pd.DataFrame:
        """Per residual actuator (:mod:`musclesolve.trial.checks`): peak |force| [N] or
        |moment| [N·m], its limit from Hicks et al. (2015) and whether it is within it."""
        s = self.solution
        info = self.info_or_default
        rows = [k for k, kind in enumerate(info.actuator_kinds) if kind.startswith("residual")]
        peak = np.max(np.abs(s.actuator_forces[:, rows]), axis=0) if rows else np.zeros(0)
        f_lim, m_lim = info.residual_force_limit_N, info.residual_moment_limit_Nm
        kinds = [info.actuator_kinds[k] for k in rows]
        is_f = np.array([k == "residual force" for k in kinds], dtype=bool)
        lim = np.array([(f_lim if f else m_lim) for f in is_f] if rows else [], dtype=float)
        lim = np.where(np.isnan(lim), np.nan, lim)
        return pd.DataFrame(
            {
                "kind": kinds,
                "peak_abs_N": np.where(is_f, peak, np.nan),
                "limit_N": np.where(is_f, lim, np.nan),
                "peak_abs_Nm": np.where(~is_f, peak, np.nan),
                "limit_Nm": np.where(~is_f, lim, np.nan),
                "peak_of_limit_pct": 100 * peak / lim,
                "within_limit": peak <= lim,
            },
            index=pd.Index([s.actuator_names[k] for k in rows], name="actuator"),
        )

    @property
    def events_table(self) -> pd.DataFrame | None:
        """The gait events (side, event, time_s, percent_cycle), or None."""
        ev = self.info_or_default.events
        return None if ev is None else ev.to_dataframe()

    @property
    def frames_not_optimal(self) -> pd.DataFrame:
        """The frames whose status is not optimal, with the reason."""
        st = self.status
        return st[st["status"] != "optimal"]

    def checks_text(self) -> list[str]:
        """The residual and reserve checks as Markdown lines (summary and report)."""
        info = self.info_or_default
        lines: list[str] = []
        rs = self.residual_summary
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
            for a, row in rs.iterrows():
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
        d = self.dof_summary
        for dof, row in d.iterrows():
            suf = "N" if row["unit"] == "N" else "Nm"
            u = row["unit"]
            lines.append(
                f"| {dof} | {row['kind']} | {row[f'peak_abs_net_{suf}']:.3f} {u} | "
                f"{row[f'peak_abs_muscles_{suf}']:.3f} {u} | "
                f"{row[f'peak_abs_reserve_{suf}']:.3f} {u} | {row['reserve_share_pct']:.2f} % | "
                f"{row['reserve_check']} | {row[f'max_abs_equality_residual_{suf}']:.1e} {u} |"
            )
        alone = [str(x) for x in d.index[d["kind"] == "reserves alone"]]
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
        ms = self.muscle_summary.sort_values("peak_force_N", ascending=False)
        lines.append("| muscle | peak force [N] | at [s] | peak activation [1] |")
        lines.append("|---|---:|---:|---:|")
        for m, row in ms.iterrows():
            lines.append(
                f"| {m} | {row.peak_force_N:.1f} | {row.time_of_peak_s:.3f} | "
                f"{row.peak_activation:.3f} |"
            )
        lines += ["", *self.checks_text()]
        return "\n".join(lines) + "\n"

    def tables(self) -> dict[str, pd.DataFrame]:
        """Every table by name (the names of the CSV/Parquet files)."""
        out: dict[str, pd.DataFrame] = {
            "forces": self.forces_table,
            "activations": self.activations_table,
            "moments": self.moments_table,
            "status": self.status,
            "muscle_summary": self.muscle_summary,
            "dof_summary": self.dof_summary,
        }
        rs = self.residual_summary
        if len(rs):
            out["residual_summary"] = rs
        ev = self.events_table
        if ev is not None:
            out["events"] = ev
        if self.inverse_dynamics is not None:
            out["inverse_dynamics"] = self.inverse_dynamics
        for joint, df in self.contact.items():
            out[f"contact_{joint}"] = df
        out.update(self.extra_tables)
        return out
