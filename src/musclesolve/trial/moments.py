"""Static optimisation "after net-moment analysis": net moments + moment arms + strengths (tables
from another tool) → muscle forces."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from musclesolve.errors import InputError
from musclesolve.io.tables import read_strengths, read_table
from musclesolve.table import Table
from musclesolve.trial.results import TrialResults
from musclesolve.trial.setup import Setup, make_criterion

__all__ = ["solve_moments_trial"]


def _window(df: pd.DataFrame, time_range: tuple[float, float] | None, what: str) -> pd.DataFrame:
    if time_range is None or "time" not in df.columns:
        return df
    t = df["time"].to_numpy(float)
    lo, hi = time_range
    tol = 1e-6  # OpenSim's padding shifts time stamps by up to ~1e-6 s
    if lo < t[0] - tol or hi > t[-1] + tol:
        raise InputError(
            f"time range [{lo}, {hi}] s is outside the {what} data ({t[0]} … {t[-1]} s)"
        )
    keep = (t >= lo - tol) & (t <= hi + tol)
    return df.loc[keep].reset_index(drop=True)


# ---------------------------------------------------------------------------- trials
def solve_moments_trial(setup: Setup) -> TrialResults:
    """The "after net-moment analysis" trial: moments + moment arms + strengths → forces."""
    from musclesolve.staticopt import StaticOptimizationProblem, solve
    from musclesolve.trial.checks import problem_info, setup_settings

    if setup.moments is None or setup.moment_arms is None or setup.strengths is None:
        raise InputError("a net-moment trial needs [inputs] moments, moment_arms and strengths")
    moments = _window(read_table(setup.moments, "moments"), setup.time_range, "moments")
    arms = _window(read_table(setup.moment_arms, "moment arms"), setup.time_range, "moment arms")
    strengths = read_strengths(setup.strengths)
    if isinstance(strengths, pd.DataFrame):
        strengths = _window(strengths, setup.time_range, "strengths")
    passive = None
    if setup.passive_force is not None:
        passive = _window(
            read_table(setup.passive_force, "passive force"), setup.time_range, "passive force"
        )
    if len(arms) != len(moments):
        raise InputError(
            f"moment arms ({setup.moment_arms}) have {len(arms)} rows in the time range, "
            f"moments ({setup.moments}) {len(moments)}: give both at the same frames"
        )
    if "time" in moments.columns and "time" in arms.columns:
        dt = np.max(np.abs(moments["time"].to_numpy(float) - arms["time"].to_numpy(float)))
        if dt > 1e-6:
            raise InputError(
                f"moment arms and moments are not at the same times (differ by up to {dt:.3g} s)"
            )
    time = moments["time"].to_numpy(float) if "time" in moments.columns else np.arange(len(moments))
    kwargs: dict[str, Any] = {"activation_bounds": setup.activation_bounds or (0.0, 1.0)}
    if setup.reserves is not None:
        kwargs["reserves"] = setup.reserves
    problem = StaticOptimizationProblem.from_tables(
        moments, arms, strengths, passive_force=passive, **kwargs
    )
    crit = make_criterion(setup.criterion)
    extra: dict[str, Table] = {}
    if setup.emg:  # EMG-informed: the [emg] criterion at the moments' frames
        from musclesolve.trial.static_optimization import emg_criterion, trial_excitations

        t_emg = np.asarray(time, dtype=np.float64)
        crit = emg_criterion(setup, problem, t_emg, crit)
        extra["emg_excitations"] = trial_excitations(setup, t_emg).to_table()
    sol = solve(
        problem,
        crit,
        setup.solver,
        settings=setup.solver_settings or None,
        strict=setup.strict,
    )
    from musclesolve.trial.static_optimization import emg_band_notes

    notes = emg_band_notes(setup, crit, problem, sol) if setup.emg else []
    # a column <dof>_force is a translational dof's generalized force [N] (OpenSim's label)
    force_dofs = {str(c)[: -len("_force")] for c in moments.columns if str(c).endswith("_force")}
    return TrialResults(
        name=setup.name,
        time=time,
        solution=sol,
        dof_units=tuple("N" if d in force_dofs else "Nm" for d in problem.dof_names),
        moments=np.asarray(problem.moments),
        extra_tables=extra,
        settings=setup_settings(setup),
        info=problem_info(problem),
        notes=tuple(notes),
    )
