"""Many trials at once, on Dask: ``musclesolve batch MANIFEST`` and :func:`run_many`.

A batch is a list of trials, each a setup (see :mod:`musclesolve.trial.setup`) and an output folder.
Every trial runs :func:`musclesolve.trial.run.run` as one task on a ``distributed.Client`` — a
``LocalCluster`` of worker processes (one thread each; as many as cores) by default, or an
existing cluster given by its scheduler address (``--scheduler tcp://HOST:PORT``); the code path
is the same. The workers must see the same files (same machine or a shared file system) and have
musclesolve installed; give them one thread each (``dask worker --nthreads 1``): a trial is
single-threaded numerical work, and its warnings are recorded per process.

Manifests: :mod:`musclesolve.batch.manifest`; resuming: :mod:`musclesolve.batch.markers`;
the cluster: :mod:`musclesolve.batch.cluster`.

The combined summary (one row per trial: status, error, frames, frames not optimal, peak force
per muscle, the largest reserve share, wall time) is written as ``batch_summary.csv`` (and
``.parquet`` with pyarrow) in the output root and printed.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import logging
import os
import sys
import time
import traceback
import uuid
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from musclesolve.batch.cluster import dask_client, import_distributed
from musclesolve.batch.manifest import BatchTrial, TrialLike, trials_from
from musclesolve.batch.markers import (
    MARKER_NAME,
    current_marker,
    jsonable,
    trial_hash,
    write_marker,
)
from musclesolve.errors import InputError
from musclesolve.io.atomic import atomic_write
from musclesolve.io.json_files import remove_file
from musclesolve.trial.setup import Setup

__all__ = [
    "SUMMARY_NAME",
    "BatchReport",
    "TrialOutcome",
    "run_many",
    "run_many_cli",
    "run_trial",
    "summary_table",
]

log = logging.getLogger("musclesolve")


#: Stem of the combined summary files in the output root.
SUMMARY_NAME = "batch_summary"


@dataclasses.dataclass(frozen=True)
class TrialOutcome:
    """What became of one trial.

    Attributes
    ----------
    name, output_dir, origin
        As in :class:`BatchTrial`.
    status
        ``"ok"`` (ran now), ``"skipped"`` (results current; the figures are those recorded in its
        marker) or ``"failed"``.
    error_type, error
        The exception's class name and message (failed trials).
    frames, frames_not_optimal
        Number of frames, and of frames whose status is not optimal.
    peak_force_N
        Per muscle, the peak force [N].
    max_reserve_share
        The largest share of a dof's net moment carried by its reserve [1] (0 without reserves).
    wall_time_s
        Wall time of this trial in this batch [s] (for a skipped trial: the check).
    content_hash
        The trial's content hash (see :func:`trial_hash`).
    warnings
        The warnings the trial raised (``Category: message``), at most 20.
    traceback
        The formatted traceback of a failure.
    """

    name: str
    status: str
    output_dir: Path
    origin: str = ""
    error_type: str | None = None
    error: str | None = None
    frames: int | None = None
    frames_not_optimal: int | None = None
    peak_force_N: Mapping[str, float] = dataclasses.field(default_factory=dict)
    max_reserve_share: float | None = None
    wall_time_s: float = 0.0
    content_hash: str | None = None
    warnings: tuple[str, ...] = ()
    traceback: str | None = None

    @property
    def ok(self) -> bool:
        """Whether the trial has current results (ran now or skipped)."""
        return self.status != "failed"


@dataclasses.dataclass(frozen=True)
class BatchReport:
    """The outcome of a batch: one :class:`TrialOutcome` per trial, in manifest order.

    Attributes
    ----------
    trials
        The outcomes.
    output_root
        Where the summary files were written.
    summary_files
        The summary files written (CSV, and Parquet when pyarrow is installed).
    wall_time_s
        Wall time of the whole batch [s], cluster start included.
    """

    trials: tuple[TrialOutcome, ...]
    output_root: Path
    summary_files: tuple[Path, ...] = ()
    wall_time_s: float = 0.0

    @property
    def failed(self) -> tuple[TrialOutcome, ...]:
        """The trials that failed."""
        return tuple(t for t in self.trials if t.status == "failed")

    @property
    def n_ok(self) -> int:
        """Trials that ran now and succeeded."""
        return sum(t.status == "ok" for t in self.trials)

    @property
    def n_skipped(self) -> int:
        """Trials skipped because their results were current."""
        return sum(t.status == "skipped" for t in self.trials)

    @property
    def n_failed(self) -> int:
        """Trials that failed."""
        return len(self.failed)

    @property
    def exit_code(self) -> int:
        """0 when every trial has current results, 1 when any failed."""
        return 1 if self.failed else 0

    def __getitem__(self, name: str) -> TrialOutcome:
        for t in self.trials:
            if t.name == name:
                return t
        raise KeyError(name)

    @property
    def summary(self) -> pd.DataFrame:
        """The combined table: one row per trial (index ``trial``)."""
        return summary_table(self.trials)

    def summary_text(self) -> str:
        """A fixed-width table of the trials and a count line (what the CLI prints)."""
        header = ("trial", "status", "frames", "not opt.", "max reserve", "time [s]", "error")
        rows = []
        for t in self.trials:
            share = "" if t.max_reserve_share is None else f"{100 * t.max_reserve_share:.1f} %"
            err = "" if t.error is None else f"{t.error_type}: {t.error}"
            err = err.replace("\n", " ")
            if len(err) > 100:
                err = err[:97] + "..."
            rows.append(
                (
                    t.name,
                    t.status,
                    "" if t.frames is None else str(t.frames),
                    "" if t.frames_not_optimal is None else str(t.frames_not_optimal),
                    share,
                    f"{t.wall_time_s:.2f}",
                    err,
                )
            )
        widths = [max(len(r[k]) for r in [header, *rows]) for k in range(len(header))]
        lines = [
            "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
            for r in [header, *rows]
        ]
        lines.insert(1, "  ".join("-" * w for w in widths))
        lines.append("")
        lines.append(
            f"{len(self.trials)} trials: {self.n_ok} ran, {self.n_skipped} skipped (current), "
            f"{self.n_failed} failed; {self.wall_time_s:.1f} s."
        )
        return "\n".join(lines) + "\n"


def summary_table(outcomes: Iterable[TrialOutcome]) -> pd.DataFrame:
    """The combined summary: one row per trial, with a ``peak_force_N_<muscle>`` column per muscle
    (the union over the trials, first-seen order; empty where a trial lacks the muscle)."""
    outcomes = list(outcomes)
    muscles: dict[str, None] = {}
    for o in outcomes:
        for m in o.peak_force_N:
            muscles.setdefault(m, None)
    rows = []
    for o in outcomes:
        row: dict[str, Any] = {
            "trial": o.name,
            "status": o.status,
            "error_type": o.error_type,
            "error": o.error,
            "frames": o.frames,
            "frames_not_optimal": o.frames_not_optimal,
            "max_reserve_share": o.max_reserve_share,
            "wall_time_s": o.wall_time_s,
            "n_warnings": len(o.warnings),
            "output_dir": str(o.output_dir),
            "origin": o.origin,
        }
        for m in muscles:
            row[f"peak_force_N_{m}"] = o.peak_force_N.get(m, np.nan)
        rows.append(row)
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    for col in ("frames", "frames_not_optimal"):
        df[col] = df[col].astype("Int64")
    for col in ("max_reserve_share", "wall_time_s"):
        df[col] = df[col].astype(float)
    for col in ("error_type", "error"):
        df[col] = df[col].astype("string")
    return df.set_index("trial")


def _failed(
    name: str,
    output_dir: Path,
    origin: str,
    exc: BaseException,
    t0: float,
    content_hash: str | None = None,
    caught: Sequence[str] = (),
) -> TrialOutcome:
    return TrialOutcome(
        name=name,
        status="failed",
        output_dir=output_dir,
        origin=origin,
        error_type=type(exc).__name__,
        error=str(exc),
        wall_time_s=time.perf_counter() - t0,
        content_hash=content_hash,
        warnings=tuple(caught),
        traceback="".join(traceback.format_exception(exc)),
    )


def run_trial(
    setup: Setup, output_dir: str | os.PathLike[str], *, force: bool = False, origin: str = ""
) -> TrialOutcome:
    """Run one trial of a batch (the task each Dask worker runs); never raises for the trial.

    Skips the trial when its output folder holds a marker with the same content hash (unless
    ``force``); otherwise removes any marker, runs :func:`musclesolve.trial.run.run` writing into
    ``output_dir``, then writes the marker. Any exception becomes a ``"failed"`` outcome.
    """
    from musclesolve.trial.run import (
        check_input_files,
        compute,
        output_folder,
        writable_formats,
    )

    t0 = time.perf_counter()
    out = Path(output_dir)
    name = setup.name
    content_hash: str | None = None
    caught: list[str] = []
    try:
        content_hash = trial_hash(setup)
        if not force:
            m = current_marker(out, content_hash)
            if m is not None:
                rec = m.get("outcome", {})
                return TrialOutcome(
                    name=name,
                    status="skipped",
                    output_dir=out,
                    origin=origin,
                    frames=rec.get("frames"),
                    frames_not_optimal=rec.get("frames_not_optimal"),
                    peak_force_N={str(k): float(v) for k, v in rec.get("peak_force_N", {}).items()},
                    max_reserve_share=rec.get("max_reserve_share"),
                    wall_time_s=time.perf_counter() - t0,
                    content_hash=content_hash,
                    warnings=tuple(rec.get("warnings", ())),
                )
        remove_file(out / MARKER_NAME)
        check_input_files(setup)
        folder = output_folder(setup, out)
        with warnings.catch_warnings(record=True) as records:
            warnings.simplefilter("always")
            result = compute(setup)
            written = result.write(folder, formats=writable_formats(setup))
        if not written:
            raise InputError(f"trial {name}: nothing was written to {folder}")
        caught = [f"{w.category.__name__}: {w.message}" for w in records[:20]]
        tables = result.tables()
        max_share: float | None = None
        peak: dict[str, float] = {}
        if "dof_summary" in tables:  # a static-optimisation trial: its joint dofs (not
            d = tables["dof_summary"]  # residuals, not dofs actuated by reserves alone)
            share = d.loc[d["kind"] == "joint", "reserve_share_pct"].to_numpy(float) / 100
            max_share = float(np.max(share)) if share.size else 0.0
        if "muscle_summary" in tables:
            ms = tables["muscle_summary"]
            peak = {str(k): float(v) for k, v in ms["peak_force_N"].items()}
        outcome = TrialOutcome(
            name=name,
            status="ok",
            output_dir=out,
            origin=origin,
            frames=result.n_frames,
            frames_not_optimal=result.n_frames_not_optimal,
            peak_force_N=peak,
            max_reserve_share=max_share,
            wall_time_s=time.perf_counter() - t0,
            content_hash=content_hash,
            warnings=tuple(caught),
        )
        files = sorted(p.name for p in written)
        marker = {
            "name": name,
            "content_hash": content_hash,
            "musclesolve_version": _version(),
            "setup": str(setup.source) if setup.source else None,
            "finished_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "files": files,
            "outcome": {
                "frames": outcome.frames,
                "frames_not_optimal": outcome.frames_not_optimal,
                "peak_force_N": peak,
                "max_reserve_share": jsonable(max_share),
                "wall_time_s": outcome.wall_time_s,
                "warnings": list(caught),
            },
        }
        write_marker(out, marker)
        return outcome
    except Exception as exc:
        return _failed(name, out, origin, exc, t0, content_hash, caught)
    finally:
        _hand_over_compiles()


def _hand_over_compiles() -> None:
    """Start the background compile of the model functions this trial ran interpreted
    (``compile = "auto"`` misses) now, not at the process's exit: a Dask worker process may
    be ended without running its exit handlers, and the worker's later trials of the same model
    then find the compiled functions sooner. A no-op when nothing is pending."""
    from musclesolve.model.compiled import start_background_compiles

    start_background_compiles()


def _version() -> str:
    from musclesolve import __version__

    return __version__


def run_many(
    setups_or_manifest: str | os.PathLike[str] | Iterable[TrialLike],
    *,
    output_root: str | os.PathLike[str] | None = None,
    scheduler: str | None = None,
    n_workers: int | None = None,
    force: bool = False,
    progress: bool = True,
) -> BatchReport:
    """Run many trials on Dask and write a combined summary.

    Parameters
    ----------
    setups_or_manifest
        A manifest (CSV, TOML, or a folder of setup files; see the module docstring), or
        setups: :class:`~musclesolve.trial.setup.Setup` objects, setup paths or :class:`BatchTrial`.
    output_root
        Where the trials' folders (``<output_root>/<name>``) and the summary go. Default for a
        manifest: ``batch_results`` beside it; required for setups.
    scheduler
        Address of a running Dask scheduler (``tcp://host:port``); default: a new LocalCluster.
    n_workers
        LocalCluster worker processes (one thread each); default: the number of cores (at most
        the number of trials).
    force
        Rerun trials whose results are current.
    progress
        Show a progress bar (tqdm, on stderr).

    Returns
    -------
    BatchReport
        One outcome per trial, in order; ``report.exit_code`` is 1 when any trial failed.

    Raises
    ------
    ManifestError
        The manifest is unusable.
    InputError
        Dask is not installed, or the scheduler cannot be reached.
    """
    t0 = time.perf_counter()
    if n_workers is not None and n_workers < 1:
        raise InputError(f"workers must be at least 1, not {n_workers}")
    if scheduler is not None and n_workers is not None:
        log.warning("the number of workers (%d) is ignored with a scheduler address", n_workers)
    trials, root = trials_from(setups_or_manifest, output_root)
    from musclesolve.io.lock import folder_lock

    with folder_lock(root):
        return _run_locked(trials, root, scheduler, n_workers, force, progress, t0)


def _run_locked(
    trials: list[BatchTrial],
    root: Path,
    scheduler: str | None,
    n_workers: int | None,
    force: bool,
    progress: bool,
    t0: float,
) -> BatchReport:
    outcomes: dict[str, TrialOutcome] = {}
    for t in trials:
        if t.setup is None:
            etype, msg = t.error or ("InputError", "the setup could not be read")
            outcomes[t.name] = TrialOutcome(t.name, "failed", t.output_dir, t.origin, etype, msg)
    todo = [t for t in trials if t.setup is not None]
    from tqdm.auto import tqdm

    bar = tqdm(
        total=len(trials),
        disable=not progress,
        unit="trial",
        desc="musclesolve batch",
        file=sys.stderr,
    )
    bar.update(len(outcomes))
    try:
        if todo:
            distributed = import_distributed()
            with dask_client(scheduler, n_workers, len(todo)) as client:
                token = uuid.uuid4().hex[:8]
                futures = {
                    client.submit(
                        run_trial,
                        t.setup,
                        t.output_dir,
                        force=force,
                        origin=t.origin,
                        key=f"musclesolve-trial-{t.name}-{token}",
                        pure=False,
                        retries=0,
                    ): t
                    for t in todo
                }
                for fut in distributed.as_completed(futures):
                    t = futures[fut]
                    try:
                        outcome = fut.result()
                    except Exception as exc:  # the task itself died (worker lost, unpickling)
                        outcome = _failed(t.name, t.output_dir, t.origin, exc, time.perf_counter())
                        outcome = dataclasses.replace(outcome, wall_time_s=float("nan"))
                    outcomes[t.name] = dataclasses.replace(outcome, name=t.name)
                    bar.update(1)
                    bar.set_postfix(
                        failed=sum(o.status == "failed" for o in outcomes.values()), refresh=False
                    )
    finally:
        bar.close()
    ordered = tuple(outcomes[t.name] for t in trials)
    files = _write_summary(ordered, root)
    return BatchReport(ordered, root, files, time.perf_counter() - t0)


def _write_summary(outcomes: Sequence[TrialOutcome], root: Path) -> tuple[Path, ...]:
    from musclesolve.io.results import write_summary_table
    from musclesolve.report.html import batch_index_html

    files = write_summary_table(summary_table(outcomes), root, SUMMARY_NAME)
    index = root / "index.html"
    with atomic_write(index) as fh:
        fh.write(batch_index_html(outcomes, root))
    return (*files, index)


def run_many_cli(args: argparse.Namespace) -> int:
    """``musclesolve batch``: run the manifest, print the summary; the exit code.

    0 every trial has current results, 1 any trial failed, (2: a bad manifest — raised as
    :class:`ManifestError`, which the command line maps to 2).
    """
    quiet = bool(getattr(args, "quiet", False))
    report = run_many(
        args.manifest,
        output_root=args.output,
        scheduler=args.scheduler,
        n_workers=args.workers,
        force=bool(args.force),
        progress=not quiet,
    )
    if not quiet:
        print(report.summary_text(), end="")
        print(f"summary: {', '.join(str(f) for f in report.summary_files)}")
    for t in report.failed:
        print(
            f"musclesolve: trial {t.name!r} failed ({t.origin}): {t.error_type}: {t.error}",
            file=sys.stderr,
        )
    return report.exit_code
