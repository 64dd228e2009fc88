"""A trial's tables as :class:`~musclesolve.table.Table` objects (numpy, no pandas).

:class:`TrialTables` builds every table of a :class:`~musclesolve.trial.results.TrialResults`
— what its DataFrame properties hand out (``results.forces`` is
``results.labelled.forces.to_pandas()``) and what the writers, the summary, the report and the
figures read — so that a command-line run never imports pandas (about 0.3 s).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from musclesolve.table import Table, hstack
from musclesolve.trial.checks import reserve_check

if TYPE_CHECKING:
    from musclesolve.trial.results import TrialResults

__all__ = ["TrialTables", "descending_order"]


def descending_order(values: np.ndarray) -> np.ndarray:
    """The row order of pandas' ``sort_values(ascending=False)`` (its ``nargsort``: a
    quicksort of the reversed values, reversed; NaN last), so that tables sorted here list
    tied rows as pandas did."""
    v = np.asarray(values, dtype=np.float64)
    mask = np.isnan(v)
    idx = np.arange(v.size)
    non_nans = v[~mask][::-1]
    non_nan_idx = idx[~mask][::-1]
    indexer = non_nan_idx[non_nans.argsort(kind="quicksort")][::-1]
    return np.concatenate([indexer, np.nonzero(mask)[0]])


class TrialTables:
    """Every table of one trial, built on demand (each property builds its table anew)."""

    def __init__(self, results: TrialResults) -> None:
        self.results = results

    def _time(self) -> np.ndarray:
        return np.asarray(self.results.time, dtype=np.float64)

    def _with_actuators(self, muscles: np.ndarray, actuators: np.ndarray) -> Table:
        s = self.results.solution
        names = (*s.muscle_names, *s.actuator_names)
        m = np.asarray(muscles, dtype=np.float64)
        a = np.asarray(actuators, dtype=np.float64).reshape(m.shape[0], -1)
        cols = tuple(m[:, j] for j in range(m.shape[1])) + tuple(
            a[:, k] for k in range(len(s.actuator_names))
        )
        return Table(self._time(), "time_s", names, cols)

    @property
    def forces(self) -> Table:
        """Muscle forces [N] (columns: muscle names), then actuator forces [N·m or N]."""
        s = self.results.solution
        return self._with_actuators(s.forces, s.actuator_forces)

    @property
    def activations(self) -> Table:
        """Muscle activations [1], then actuator controls [1]."""
        s = self.results.solution
        return self._with_actuators(s.activations, s.actuator_controls)

    @property
    def force_file(self) -> Table:
        """The table of ``<name>_StaticOptimization_force.sto`` (see
        :attr:`TrialResults.force_file`)."""
        r = self.results
        forces = self.forces
        t = forces.index
        blocks: dict[str, Table] = {c: forces.select([c]) for c in forces.columns}
        for name, tab in r.model_forces.items():  # labels may repeat (PotentialEnergy)
            blocks[name] = tab.with_index(t, "time_s")
        listed = [n for n in r.force_order if n in blocks]
        rest = [n for n in blocks if n not in set(listed)]
        parts = [blocks[n] for n in (*listed, *rest)]
        if r.external_loads is not None:
            parts.append(r.external_loads.with_index(t, "time_s"))
        return hstack(parts)

    @property
    def activation_file(self) -> Table:
        """The table of ``<name>_StaticOptimization_activation.sto`` (see
        :attr:`TrialResults.activation_file`)."""
        act = self.activations
        listed = [n for n in self.results.force_order if n in act.columns]
        return act.select([*listed, *(c for c in act.columns if c not in set(listed))])

    @property
    def forces_table(self) -> Table:
        """:attr:`forces` with units in the labels (:attr:`TrialResults.forces_table`)."""
        r = self.results
        muscles = set(r.solution.muscle_names)

        def label(c: str) -> str:
            if c in muscles:
                return f"{c}_force_N"
            return f"{c}_moment_Nm" if r.actuator_unit(c) == "Nm" else f"{c}_force_N"

        return self.forces.rename(label)

    @property
    def activations_table(self) -> Table:
        """:attr:`activations` labelled ``<muscle>_activation`` and ``<actuator>_control``."""
        muscles = set(self.results.solution.muscle_names)
        return self.activations.rename(
            lambda c: f"{c}_activation" if c in muscles else f"{c}_control"
        )

    @property
    def moments_table(self) -> Table:
        """Per dof: net, muscle and reserve moment and residual (``<dof>_net_Nm`` …)."""
        r = self.results
        s = r.solution
        cols: dict[str, np.ndarray] = {}
        net = np.asarray(r.moments)
        mm = r.muscle_moments
        for j, d in enumerate(s.dof_names):
            u = r.dof_unit(j)
            cols[f"{d}_net_{u}"] = net[:, j]
            cols[f"{d}_muscles_{u}"] = mm[:, j]
            cols[f"{d}_reserve_{u}"] = s.reserve_moments[:, j]
            cols[f"{d}_residual_{u}"] = s.moment_residuals[:, j]
        return Table.from_columns(self._time(), "time_s", cols)

    @property
    def status(self) -> Table:
        """Per frame: status, reason, objective, KKT residual, largest moment residual."""
        s = self.results.solution
        res = (
            np.max(np.abs(s.moment_residuals), axis=1)
            if s.moment_residuals.size
            else np.zeros(s.n_frames)
        )
        reasons = np.empty(len(s.reasons), dtype=object)
        reasons[:] = list(s.reasons)
        return Table.from_columns(
            self._time(),
            "time_s",
            {
                "status": np.asarray(s.status, dtype=object),
                "reason": reasons,
                "objective": np.asarray(s.objective, dtype=np.float64),
                "kkt_residual": np.asarray(s.kkt_residuals, dtype=np.float64),
                "max_abs_moment_residual": np.asarray(res, dtype=np.float64),
            },
        )

    @property
    def muscle_summary(self) -> Table:
        """Per muscle: peak force [N], time of the peak [s], peak and mean activation."""
        s = self.results.solution
        t = self._time()
        k = np.argmax(s.forces, axis=0) if s.n_frames else np.zeros(len(s.muscle_names), int)
        return Table.from_columns(
            np.array(list(s.muscle_names), dtype=object),
            "muscle",
            {
                "peak_force_N": s.forces.max(axis=0),
                "time_of_peak_s": t[k],
                "peak_activation": s.activations.max(axis=0),
                "mean_activation": s.activations.mean(axis=0),
            },
        )

    @property
    def dof_summary(self) -> Table:
        """Per dof: kind, unit, peaks, reserve share, check (:attr:`TrialResults.dof_summary`)."""
        from musclesolve.trial.results import reserve_share

        r = self.results
        s = r.solution
        info = r.info_or_default
        net = np.asarray(r.moments)
        share = reserve_share(s.reserve_moments, net)
        kinds = list(info.dof_kinds)
        units = np.array(info.dof_units)
        cols: dict[str, Any] = {
            "kind": np.array(kinds, dtype=object),
            "unit": np.array(list(units), dtype=object),
        }
        values = {
            "peak_abs_net": np.max(np.abs(net), axis=0),
            "peak_abs_muscles": np.max(np.abs(r.muscle_moments), axis=0),
            "peak_abs_reserve": np.max(np.abs(s.reserve_moments), axis=0),
        }
        suffixes = [("Nm", "N·m")] + ([("N", "N")] if (units == "N").any() else [])
        for key, v in values.items():
            for suf, unit in suffixes:
                cols[f"{key}_{suf}"] = np.where(units == unit, v, np.nan)
        cols["reserve_share_pct"] = 100 * share
        cols["reserve_check"] = np.array(
            [reserve_check(float(x), k) for x, k in zip(share, kinds, strict=True)], dtype=object
        )
        res = np.max(np.abs(s.moment_residuals), axis=0)
        for suf, unit in suffixes:
            cols[f"max_abs_equality_residual_{suf}"] = np.where(units == unit, res, np.nan)
        return Table.from_columns(np.array(list(s.dof_names), dtype=object), "dof", cols)

    @property
    def residual_summary(self) -> Table:
        """Per residual actuator: peak, limit, within (:attr:`TrialResults.residual_summary`)."""
        r = self.results
        s = r.solution
        info = r.info_or_default
        rows = [k for k, kind in enumerate(info.actuator_kinds) if kind.startswith("residual")]
        peak = np.max(np.abs(s.actuator_forces[:, rows]), axis=0) if rows else np.zeros(0)
        f_lim, m_lim = info.residual_force_limit_N, info.residual_moment_limit_Nm
        kinds = [info.actuator_kinds[k] for k in rows]
        is_f = np.array([k == "residual force" for k in kinds], dtype=bool)
        lim = np.array([(f_lim if f else m_lim) for f in is_f] if rows else [], dtype=float)
        lim = np.where(np.isnan(lim), np.nan, lim)
        with np.errstate(divide="ignore", invalid="ignore"):
            pct = 100 * peak / lim
        return Table.from_columns(
            np.array([s.actuator_names[k] for k in rows], dtype=object),
            "actuator",
            {
                "kind": np.array(kinds, dtype=object),
                "peak_abs_N": np.where(is_f, peak, np.nan),
                "limit_N": np.where(is_f, lim, np.nan),
                "peak_abs_Nm": np.where(~is_f, peak, np.nan),
                "limit_Nm": np.where(~is_f, lim, np.nan),
                "peak_of_limit_pct": pct,
                "within_limit": peak <= lim,
            },
        )

    @property
    def events(self) -> Table | None:
        """The gait events (side, event, time_s, percent_cycle; index 0 … n-1), or None."""
        ev = self.results.info_or_default.events
        return None if ev is None else ev.to_table()

    @property
    def emg_envelopes(self) -> Table | None:
        """EMG envelopes to draw over the activations (:attr:`TrialResults.emg_envelopes`)."""
        r = self.results
        if r.emg is not None:
            return r.emg
        ex = r.extra_tables.get("emg_excitations")
        if ex is None:
            return None
        return ex.rename(lambda c: str(c).removesuffix("_excitation"))

    def tables(self) -> dict[str, Table]:
        """Every table by name (the names of the CSV/Parquet files): see
        :meth:`TrialResults.tables`."""
        r = self.results
        out: dict[str, Table] = {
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
        ev = self.events
        if ev is not None:
            out["events"] = ev
        if r.inverse_dynamics is not None:
            out["inverse_dynamics"] = r.inverse_dynamics
        for joint, tab in r.contact.items():
            out[f"contact_{joint}"] = tab
        out.update(r.extra_tables)
        return out
