"""Run every installed backend on the cases of a test set under each accuracy setting.

Each backend solves a case's :class:`~musclesolve.staticopt.FrameProblem` (all its frames in one
``backend.solve`` call, as :func:`musclesolve.staticopt.solve` calls it, without the elastic
re-solve of unsolved frames); the time per frame is that call's wall time over the frames (the
best of ``repeat`` runs), after one warm-up call per backend and case (imports; the batched
solver's compiled engine specialises its kernels on a problem's structure on first use, tens
of ms: its warm-up solves the whole case), whose time is recorded as ``first_call_ms``. The
dense A, which the qpsolvers and CasADi backends read, is built before timing.

Per (case, backend, setting): the success of each frame (:mod:`musclesolve.bench.settings`) and
the largest residuals over the frames the backend reports optimal. Per (backend, setting),
qpbenchmark's summaries: the success rate over all frames it ran, the shifted geometric mean over
cases of the time per frame (shift 1 µs) and of the largest residuals (shift: the setting's
tolerance, so that accuracy beyond what was asked neither counts for nor against), and the
frames failed.

Scaling (:func:`scaling`): time per frame of each backend against the number of frames (the
gait10dof18musc shape, 6 dofs × 18 muscles) and the number of muscles (n_dofs = n_muscles / 4,
fixed frames), Σ a², musclesolve's settings, the best of the timed runs per size: up to ten
while they take less than an eighth of the budget, and as many again after every other
backend's runs at that size unless the first ones took a quarter of it (the batched solver
after an untimed one on the same problem). The same rule for every backend: a run of a few
milliseconds is more often stretched by a slow spell of a shared machine than a run of tens — a
best of three let one decide the batched solver's ratio at 1000 frames (19.6× against 23× in the
next run), and a best of ten in one stretch gave 19.0× against 26× in the run before. A size
whose predicted time exceeds the budget is not run for that backend (the qpsolvers and CasADi
backends loop over frames: their time per frame no longer changes with the frames).
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np
import pandas as pd

from musclesolve.bench.generate import gait_like_problem, with_optimum
from musclesolve.bench.metrics import frame_metrics, shifted_geometric_mean
from musclesolve.bench.settings import LEVELS, TOLERANCES, backend_settings
from musclesolve.bench.testset import BenchCase
from musclesolve.errors import InputError, SolverError
from musclesolve.staticopt import FrameProblem, SumSquares, available_backends
from musclesolve.staticopt.backends import OPTIMAL, QPSOLVERS_NAMES, get_backend

__all__ = [
    "BenchResults",
    "Target",
    "applicable",
    "environment",
    "run_bench",
    "run_case",
    "scaling",
    "targets",
]

TIME_SHIFT_US = 1.0
#: the Python packages behind each backend (their versions are recorded)
PACKAGES: dict[str, tuple[str, ...]] = {
    "batched": ("musclesolve", "numpy", "numba"),
    "casadi": ("casadi",),
    "linprog": ("scipy",),
    "osqp": ("osqp", "qpsolvers"),
    "clarabel": ("clarabel", "qpsolvers"),
    "daqp": ("daqp", "qpsolvers"),
    "proxqp": ("proxsuite", "qpsolvers"),
    "quadprog": ("quadprog", "qpsolvers"),
    "highs": ("highspy", "qpsolvers"),
    "piqp": ("piqp", "qpsolvers"),
}
#: speed targets of issue 3 (benchmarks/solvers.py), checked on the scaling run
TARGET_SPEEDUP = 20.0
TARGET_US_G10 = 20.0
TARGET_FRAMES = 1000


@dataclass(frozen=True)
class Target:
    """A target of the suite: what, whether it was met, and the numbers behind it."""

    name: str
    met: bool
    detail: str


@dataclass
class BenchResults:
    """What :func:`run_bench` measured (tables are pandas DataFrames).

    runs : one row per (case, solver, setting)
    summary : one row per (solver, setting)
    scaling : one row per (scan, solver, size)
    cases : one row per case (sizes, criterion, source, how its optimum was obtained)
    environment : CPU, cores, platform, versions of every solver package
    targets : the targets, met or missed
    """

    runs: pd.DataFrame
    summary: pd.DataFrame
    scaling: pd.DataFrame
    cases: pd.DataFrame
    environment: dict[str, Any]
    targets: list[Target] = field(default_factory=list)
    wall_s: float = 0.0
    title: str = "musclesolve static-optimisation benchmark"


def _version(pkg: str) -> str:
    try:
        return importlib.metadata.version(pkg)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def _cpu() -> str:
    from musclesolve.io.bench import cpu_model_name

    name = cpu_model_name()
    if name is not None:
        return name
    return platform.processor() or platform.machine()


def environment(solvers: Sequence[str]) -> dict[str, Any]:
    """CPU, cores, platform and the versions of the packages behind ``solvers``."""
    from musclesolve._host import usable_cpus

    usable = usable_cpus()
    return {
        "date_utc": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S"),
        "cpu": _cpu(),
        "cores": os.cpu_count(),
        "usable_cores": usable,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "versions": {s: {p: _version(p) for p in PACKAGES.get(s, ())} for s in solvers},
    }


def applicable(name: str, fp: FrameProblem) -> str | None:
    """None when backend ``name`` can solve ``fp``, else why not."""
    backend = get_backend(name)
    if fp.kind not in backend.kinds:
        return f"solves {'/'.join(sorted(backend.kinds))} only (this is a {fp.kind})"
    if name == "quadprog" and not bool(np.all(fp.P > 0)):
        return "needs a positive definite Hessian"
    if name == "linprog" and not fp.is_lp:
        return "linear programs only"
    return None


def run_case(
    case: BenchCase, name: str, level: str, *, repeat: int = 1, fp: FrameProblem | None = None
) -> dict[str, Any]:
    """One row of the runs table: ``name`` on ``case`` under ``level`` (case with an optimum)."""
    if case.optimum is None:
        raise InputError(f"case {case.name!r} has no optimum: use generate.with_optimum first")
    fp = fp if fp is not None else case.frame_problem()
    _ = fp.A  # built before timing (the batched solver reads the factored rows only)
    settings = backend_settings(name, level, fp)
    backend = get_backend(name)
    opt = case.optimum
    nf = case.problem.n_frames
    best, res, error = np.inf, None, ""
    for _ in range(max(repeat, 1)):
        t0 = time.perf_counter()
        try:
            res = backend.solve(fp, settings)
        except SolverError as exc:
            error = str(exc)
            best = min(best, time.perf_counter() - t0)
            break
        best = min(best, time.perf_counter() - t0)
    tol = TOLERANCES[level]
    if res is None:
        status_ok = np.zeros(nf, dtype=bool)
        m = None
    else:
        status_ok = res.status == OPTIMAL
        lam = res.lam
        if lam is None and "y" in res.extras:  # qpsolvers' convention: ∇f + Aᵀy + … = 0
            lam = -np.asarray(res.extras["y"])
        m = frame_metrics(
            fp, res.z, np.where(opt.feasible, opt.objective, np.nan), opt.z, multipliers=lam
        )
    feas = opt.feasible
    if m is None:
        success = ~feas
        maxes = dict.fromkeys(("primal", "dual", "gap", "cost"), np.nan)
    else:
        good = (
            status_ok
            & (m.primal <= tol.primal)
            & (m.dual <= tol.dual)
            & (m.gap <= tol.gap)
            & (m.cost_error <= tol.cost)
        )
        success = np.where(feas, good, ~status_ok)
        sel = feas & status_ok
        maxes = {
            k: float(getattr(m, a)[sel].max()) if sel.any() else np.nan
            for k, a in (
                ("primal", "primal"),
                ("dual", "dual"),
                ("gap", "gap"),
                ("cost", "cost_error"),
            )
        }
    return {
        "case": case.name,
        "criterion": case.criterion,
        "kind": fp.kind,
        "frames": nf,
        "dofs": case.problem.n_dofs,
        "muscles": case.problem.n_muscles,
        "actuators": case.problem.n_actuators,
        "solver": name,
        "settings": level,
        "us_per_frame": best / nf * 1e6,
        "success_rate_pct": 100.0 * float(success.mean()),
        "frames_failed": int((~success).sum()),
        "frames_not_optimal": int((~status_ok).sum()),
        "infeasible_frames": int((~feas).sum()),
        "infeasible_reported_optimal": int((status_ok & ~feas).sum()),
        "max_primal_residual_Nm": maxes["primal"],
        "max_dual_residual": maxes["dual"],
        "max_duality_gap": maxes["gap"],
        "max_cost_error": maxes["cost"],
        "error": error,
    }


def _warm_up(name: str, fp: FrameProblem) -> float:
    """Wall time [s] of an untimed first call: on all of ``fp`` for the batched solver (its
    compiled engine specialises on the problem's structure and lanes on first use: tens of
    ms), on frame 0 for the others (imports)."""
    t0 = time.perf_counter()
    try:
        get_backend(name).solve(fp if name == "batched" else fp.subset(np.array([0])))
    except SolverError:
        pass
    return time.perf_counter() - t0


def summarize(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (solver, setting): qpbenchmark's summaries (see the module docstring)."""
    rows = []
    for (solver, level), g in runs.groupby(["solver", "settings"], sort=False):
        tol = TOLERANCES[str(level)]
        frames = int(g.frames.sum())
        failed = int(g.frames_failed.sum())
        rows.append(
            {
                "solver": solver,
                "settings": level,
                "cases": len(g),
                "frames": frames,
                "success_rate_pct": 100.0 * (frames - failed) / max(frames, 1),
                "shgeom_us_per_frame": shifted_geometric_mean(
                    g.us_per_frame.to_numpy(), TIME_SHIFT_US
                ),
                "shgeom_primal_residual_Nm": shifted_geometric_mean(
                    g.max_primal_residual_Nm.to_numpy(), tol.primal
                ),
                "shgeom_dual_residual": shifted_geometric_mean(
                    g.max_dual_residual.to_numpy(), tol.dual
                ),
                "shgeom_duality_gap": shifted_geometric_mean(g.max_duality_gap.to_numpy(), tol.gap),
                "shgeom_cost_error": shifted_geometric_mean(g.max_cost_error.to_numpy(), tol.cost),
                "frames_failed": failed,
            }
        )
    return pd.DataFrame(rows)


def scaling(
    solvers: Sequence[str],
    *,
    frames: Sequence[int] = (1, 10, 100, 1000, 10_000, 100_000),
    muscles: Sequence[int] = (6, 18, 50, 92, 150, 300),
    frames_for_muscles: int = 100,
    budget_s: float = 3.0,
    seed: int = 20240601,
    progress: Callable[[str], None] | None = None,
) -> pd.DataFrame:
    """Time per frame against frames and muscles (see the module docstring)."""
    rows: list[dict[str, Any]] = []
    scans: list[tuple[str, list[tuple[int, int, int]]]] = [
        ("frames", [(6, 18, n) for n in frames]),
        ("muscles", [(max(2, m // 4), m, frames_for_muscles) for m in muscles]),
    ]
    for scan, sizes in scans:
        last: dict[str, tuple[float, int]] = {}
        for nd, nm, nf in sizes:
            p = gait_like_problem(nd, nm, nf, seed)
            fp = SumSquares().build(p)
            built = False
            timed: dict[str, tuple[float, float, Any]] = {}  # solver → (best wall, spent, result)
            for s in solvers:
                if applicable(s, fp) is not None:
                    continue
                if s in last:
                    wall, prev = last[s]
                    grow = nf / prev if scan == "frames" else (nm / prev) ** 2
                    if wall * grow > budget_s:
                        continue
                if s != "batched" and not built:
                    _ = fp.A
                    built = True
                if s == "batched":  # its kernels specialise on the structure: an untimed run
                    get_backend(s).solve(fp)
                timed[s] = _best_wall(s, fp, budget_s / 8)
            # the second half of each solver's time, after every other solver's runs at this
            # size: its best then comes from two stretches of time, not one (a run of a few ms,
            # ten of which fit in one slow spell of a shared machine, is otherwise more exposed
            # to it than one of tens of ms); not for a solver whose first runs took the quarter
            for s, (wall, spent, _res) in list(timed.items()):
                if spent < budget_s / 4:
                    w2, _, res2 = _best_wall(s, fp, budget_s / 8)
                    if w2 < wall:
                        timed[s] = (w2, spent, res2)
            for s, (wall, _, res) in timed.items():
                last[s] = (wall, nf if scan == "frames" else nm)
                rows.append(
                    {
                        "scan": scan,
                        "solver": s,
                        "frames": nf,
                        "dofs": nd,
                        "muscles": nm,
                        "size": nf if scan == "frames" else nm,
                        "us_per_frame": wall / nf * 1e6,
                        "frames_not_optimal": int((res.status != OPTIMAL).sum()),
                    }
                )
            if progress is not None:
                progress(f"scaling {scan}: {nd} dofs × {nm} muscles × {nf} frames")
    return pd.DataFrame(rows)


def _best_wall(name: str, fp: FrameProblem, within_s: float) -> tuple[float, float, Any]:
    """(best wall time [s], time spent [s], last result) of up to 10 timed solves of ``fp`` by
    backend ``name``, while they take less than ``within_s`` (at least one)."""
    wall, spent, runs, res = np.inf, 0.0, 0, None
    while runs < 10 and (runs == 0 or spent < within_s):
        t0 = time.perf_counter()
        res = get_backend(name).solve(fp)
        w = time.perf_counter() - t0
        wall, spent, runs = min(wall, w), spent + w, runs + 1
    return wall, spent, res


def targets(runs: pd.DataFrame, scal: pd.DataFrame) -> list[Target]:
    """The suite's targets (met or missed) from the runs and the scaling table."""
    out: list[Target] = []
    hi = runs[(runs.solver == "batched") & (runs.settings == "high_accuracy")]
    ss = hi[hi.criterion == "sum_squares"]
    if len(ss):
        bad = ss[ss.frames_failed > 0]
        out.append(
            Target(
                "batched solves every frame of every Σ a² case at high accuracy",
                bad.empty,
                f"{int(ss.frames.sum()) - int(ss.frames_failed.sum())}/{int(ss.frames.sum())} "
                "frames" + ("" if bad.empty else "; failed in " + ", ".join(bad.case.astype(str))),
            )
        )
        worst = float(np.nanmax(ss.max_cost_error)) if ss.max_cost_error.notna().any() else 0.0
        out.append(
            Target(
                "batched cost error ≤ 1e-9 on every feasible frame (high accuracy)",
                worst <= 1e-9,
                f"largest {worst:.2g}",
            )
        )
    inf = runs[runs.infeasible_frames > 0]
    for s, g in inf.groupby("solver", sort=False):
        n = int(g.infeasible_reported_optimal.sum())
        out.append(
            Target(
                f"{s} reports no infeasible frame as optimal",
                n == 0,
                f"{n} of {int(g.infeasible_frames.sum())} infeasible frame-runs reported optimal",
            )
        )
    fr = scal[(scal.scan == "frames") & (scal.dofs == 6) & (scal.muscles == 18)]
    b = fr[fr.solver == "batched"]
    if len(b):
        at = b.iloc[(b.frames - TARGET_FRAMES).abs().argsort()[:1]]
        n_at = int(at.frames.iloc[0])
        us = float(at.us_per_frame.iloc[0])
        out.append(
            Target(
                f"batched < {TARGET_US_G10:g} µs/frame on the gait10dof18musc shape "
                f"({n_at} frames)",
                us < TARGET_US_G10,
                f"{us:.3g} µs/frame",
            )
        )
        qp = fr[fr.solver.isin(QPSOLVERS_NAMES)]
        if len(qp[qp.frames <= n_at]):
            # each qpsolvers backend at the batched solver's size, else at its largest measured
            # size below (it loops over frames: its time per frame no longer changes)
            last = qp[qp.frames <= n_at].sort_values("frames").groupby("solver").tail(1)
            k = int(np.argmin(last.us_per_frame.to_numpy()))
            fastest = str(last.solver.iloc[k])
            ratio = float(last.us_per_frame.iloc[k]) / us
            out.append(
                Target(
                    f"batched ≥ {TARGET_SPEEDUP:g}× faster than the fastest qpsolvers backend "
                    "(gait10dof18musc shape)",
                    ratio >= TARGET_SPEEDUP,
                    f"{ratio:.1f}× {fastest} ({float(last.us_per_frame.iloc[k]):.3g} µs/frame at "
                    f"{int(last.frames.iloc[k])} frames vs {us:.3g} at {n_at})",
                )
            )
    return out


def run_bench(
    cases: Sequence[BenchCase],
    *,
    solvers: Sequence[str] | None = None,
    levels: Sequence[str] = LEVELS,
    repeat: int = 1,
    scaling_options: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> BenchResults:
    """Run ``solvers`` (default: every installed backend) on ``cases`` under ``levels``.

    Cases without an optimum get one (:func:`musclesolve.bench.generate.with_optimum`, said in
    the cases table). ``scaling_options`` are passed to :func:`scaling` (None: no scaling run).
    """
    t0 = time.perf_counter()
    # A benchmark measures the solvers in their steady state, as a batch of trials runs them:
    # the batched solver's engine="auto" runs numpy until loading its compiled kernels pays
    # for the process (staticopt._accel.use_compiled), so they are loaded first.
    from musclesolve.staticopt import _accel

    _accel.load_solver_kernels()
    names = list(solvers) if solvers is not None else available_backends()
    unknown = [s for s in names if s not in available_backends()]
    if unknown:
        raise InputError(
            f"solver(s) {', '.join(unknown)} not installed; available: "
            + ", ".join(available_backends())
        )
    bad = [lv for lv in levels if lv not in TOLERANCES]
    if bad:
        raise InputError(f"unknown settings {', '.join(bad)}; known: {', '.join(LEVELS)}")
    say = progress or (lambda _m: None)
    ready, case_rows = [], []
    for c in cases:
        computed = c.optimum is None
        c = with_optimum(c)
        assert c.optimum is not None
        ready.append(c)
        case_rows.append(
            {
                "case": c.name,
                "criterion": c.criterion,
                "frames": c.problem.n_frames,
                "dofs": c.problem.n_dofs,
                "muscles": c.problem.n_muscles,
                "actuators": c.problem.n_actuators,
                "infeasible_frames": int((~c.optimum.feasible).sum()),
                "tags": " ".join(c.tags),
                "source": c.source,
                "optimum": ("computed in this run: " if computed else "") + c.optimum.method,
            }
        )
    fps = {c.name: c.frame_problem() for c in ready}
    rows = []
    for c in ready:
        fp = fps[c.name]
        for s in names:
            why = applicable(s, fp)
            if why is not None:
                continue
            first = _warm_up(s, fp)
            for lv in levels:
                row = run_case(c, s, lv, repeat=repeat, fp=fp)
                row["first_call_ms"] = first * 1e3
                rows.append(row)
        say(f"{c.name}: {c.problem.n_frames} frames, {len(names)} solvers")
    runs = pd.DataFrame(rows)
    scal = (
        scaling(names, progress=say, **scaling_options)
        if scaling_options is not None
        else pd.DataFrame(columns=["scan", "solver", "frames", "dofs", "muscles", "size"])
    )
    return BenchResults(
        runs=runs,
        summary=summarize(runs) if len(runs) else pd.DataFrame(),
        scaling=scal,
        cases=pd.DataFrame(case_rows),
        environment=environment(names),
        targets=targets(runs, scal) if len(runs) else [],
        wall_s=time.perf_counter() - t0,
    )
