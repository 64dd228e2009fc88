"""Write a trial's results: OpenSim-compatible .sto, CSV, Parquet, a summary and figures.

Everything is written into a staging folder inside the destination and moved into place only
when all of it succeeded, so a failure never leaves a half-written set of outputs behind. The
staging folder is named after the process that made it (``.musclesolve-stage-<host>-<pid>-…``);
a later run into the same folder removes the staging folders of runs that were killed (their
process is gone). Every name that becomes a file name is checked to be a plain file-name stem,
and every path is resolved inside the output folder: no name from a setup leaves it.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from musclesolve.errors import InputError
from musclesolve.io.atomic import default_file_mode

if TYPE_CHECKING:
    import pandas as pd

    from musclesolve.report.figure_process import FigureProcess
    from musclesolve.table import Table
    from musclesolve.trial.results import TrialResults

__all__ = [
    "FORMATS",
    "StagedOutput",
    "check_formats",
    "check_output_folder",
    "check_safe_name",
    "output_path",
    "remove_stale_stages",
    "staged_output",
    "write_results",
    "write_storage_table",
    "write_summary",
    "write_summary_table",
    "write_tables",
]

log = logging.getLogger("musclesolve")

FORMATS = ("sto", "csv", "parquet", "summary", "figures", "report")

#: a file-name stem: letters, digits, ``_ . - +`` and spaces, not starting with a dot or a space
_SAFE_NAME = re.compile(r"[A-Za-z0-9_+\-][A-Za-z0-9_+\-. ]{0,199}")
_STAGE_PREFIX = ".musclesolve-stage-"


def check_safe_name(name: str, where: str = "trial name") -> str:
    """``name`` if it is a safe file-name stem (no separator, no ``..``, no leading dot), else
    an :class:`InputError` naming ``where``."""
    if not isinstance(name, str) or not _SAFE_NAME.fullmatch(name) or ".." in name:
        raise InputError(
            f"{where} {name!r} is not a plain file name: use letters, digits, '_', '-', '.', "
            "'+' and spaces (no '/', '\\', '..' or leading dot); outputs are named after it"
        )
    return name


def output_path(folder: str | os.PathLike[str], filename: str) -> Path:
    """``folder / filename``, checked to stay inside ``folder`` (resolved)."""
    base = Path(folder).resolve()
    dest = (base / filename).resolve()
    if dest.parent != base:
        raise InputError(f"output file name {filename!r} would leave the output folder {base}")
    return dest


def check_output_folder(folder: str | os.PathLike[str]) -> Path:
    """Check, before any computation, that ``folder`` is (or can be made) a writable folder.

    Raises
    ------
    InputError
        ``folder`` (or one of its parents) is an existing file, or the nearest existing parent
        is not writable.
    """
    p = Path(folder).absolute()
    q = p
    while not q.exists():
        if q.parent == q:
            break
        q = q.parent
    if q.exists() and not q.is_dir():
        what = "the output folder" if q == p else f"a parent of the output folder {p}"
        raise InputError(f"{what} {q} is an existing file, not a folder")
    if q.exists() and not os.access(q, os.W_OK | os.X_OK):
        raise InputError(f"output folder {p}: {q} is not writable")
    return p


def check_formats(formats: Iterable[str], supported: Iterable[str], task: str) -> tuple[str, ...]:
    """The asked-for formats, checked: known, and at least one that ``task`` writes."""
    fmts = tuple(formats)
    unknown = sorted(set(fmts) - set(FORMATS))
    if unknown:
        raise InputError(f"unknown output format(s) {unknown}; known: {', '.join(FORMATS)}")
    sup = tuple(supported)
    if not set(fmts) & set(sup):
        raise InputError(
            f"output formats {list(fmts)} ask for nothing a {task} task writes "
            f"(it writes: {', '.join(sup)})"
        )
    return fmts


def _host_name() -> str:
    """This machine's host name: ``uname``'s node name, which is what ``gethostname`` returns
    on POSIX (:mod:`socket`, 6–8 ms to import, is not needed for it)."""
    if hasattr(os, "uname"):
        return os.uname().nodename
    import socket

    return socket.gethostname()


def _stage_tag() -> str:
    host = re.sub(r"[^A-Za-z0-9]", "_", _host_name())[:40] or "host"
    return f"{_STAGE_PREFIX}{host}-{os.getpid()}-"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_stages(folder: str | os.PathLike[str]) -> list[Path]:
    """Remove the staging folders left in ``folder`` by interrupted runs on this host (their
    process no longer exists); returns those removed. Other hosts' are left alone."""
    p = Path(folder)
    if not p.is_dir():
        return []
    host = _stage_tag()[len(_STAGE_PREFIX) :].rsplit("-", 2)[0]
    removed = []
    for entry in p.iterdir():
        if not entry.name.startswith(_STAGE_PREFIX) or not entry.is_dir():
            continue
        rest = entry.name[len(_STAGE_PREFIX) :]
        parts = rest.rsplit("-", 2)
        if len(parts) != 3 or parts[0] != host or not parts[1].isdigit():
            continue
        pid = int(parts[1])
        if pid != os.getpid() and not _pid_alive(pid):
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


class StagedOutput:
    """A staging folder inside the output folder: files are written to :meth:`path` and moved
    into the output folder together by :meth:`commit`."""

    def __init__(self, folder: Path, stage: Path) -> None:
        self.folder = folder
        self.stage = stage

    def path(self, filename: str) -> Path:
        """Where to write ``filename`` (checked to stay in the folder)."""
        output_path(self.folder, filename)
        return self.stage / filename

    def commit(self) -> list[Path]:
        """Move every staged file into the output folder (mode as the umask gives)."""
        mode = default_file_mode()
        written = []
        for f in sorted(self.stage.iterdir()):
            dest = output_path(self.folder, f.name)
            os.chmod(f, mode)
            os.replace(f, dest)
            written.append(dest)
        return written


@contextlib.contextmanager
def staged_output(folder: str | os.PathLike[str]) -> Iterator[StagedOutput]:
    """A :class:`StagedOutput` in ``folder`` (created if needed); the staging folder is removed
    on exit whatever happens, after stale ones of interrupted runs."""
    out = check_output_folder(folder)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output folder {out}: {exc.strerror or exc}") from exc
    remove_stale_stages(out)
    stage = Path(tempfile.mkdtemp(prefix=_stage_tag(), dir=out))
    try:
        yield StagedOutput(out.resolve(), stage)
    finally:
        with contextlib.suppress(FileNotFoundError):
            shutil.rmtree(stage)


def write_storage_table(path: Path, table: Table | pd.DataFrame, name: str) -> None:
    """A time-indexed table (a :class:`~musclesolve.table.Table` or a DataFrame) as an OpenSim
    storage file (the columns' labels as they are)."""
    import numpy as np

    from musclesolve.io.storage import write_storage
    from musclesolve.table import as_table

    t = as_table(table)
    write_storage(
        path, np.asarray(t.index, dtype=float), [str(c) for c in t.columns], t.matrix(), name=name
    )


def write_tables(
    stage: StagedOutput, name: str, tables: Mapping[str, Table | pd.DataFrame], fmts
) -> None:
    """``<name>_<table>.csv`` / ``.parquet`` for every table, as ``fmts`` asks (the files
    pandas' ``to_csv`` / ``to_parquet`` write, :mod:`musclesolve.io.table_files`; an
    :class:`InputError` for Parquet without pyarrow)."""
    from musclesolve.io.table_files import require_pyarrow, write_csv, write_parquet
    from musclesolve.table import as_table

    if "parquet" in fmts:
        require_pyarrow()
    if "csv" in fmts:
        for key, t in tables.items():
            write_csv(as_table(t), stage.path(f"{name}_{key}.csv"))
    if "parquet" in fmts:
        for key, t in tables.items():
            write_parquet(as_table(t), stage.path(f"{name}_{key}.parquet"))


def write_summary_table(df: Table | pd.DataFrame, root: Path, stem: str) -> tuple[Path, ...]:
    """``<stem>.csv`` (and ``.parquet`` with pyarrow) in ``root``, each written atomically."""
    from musclesolve.io.atomic import atomic_write
    from musclesolve.io.table_files import write_csv, write_parquet
    from musclesolve.table import as_table

    t = as_table(df)
    root.mkdir(parents=True, exist_ok=True)
    csv = root / f"{stem}.csv"
    with atomic_write(csv) as fh:
        write_csv(t, fh)
    files = [csv]
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return tuple(files)
    pq = root / f"{stem}.parquet"
    with atomic_write(pq, "wb") as fh:
        write_parquet(t, fh)
    files.append(pq)
    return tuple(files)


def write_summary(stage: StagedOutput, name: str, text: str) -> None:
    """``<name>_summary.md``."""
    stage.path(f"{name}_summary.md").write_text(text, encoding="utf-8")


def write_task_outputs(
    folder: str | os.PathLike[str],
    name: str,
    *,
    task: str,
    formats: Iterable[str] | None,
    supported: Sequence[str],
    sto_files: Mapping[str, Callable[[Path], object]],
    tables: Callable[[], Mapping[str, Table | pd.DataFrame]],
    summary: Callable[[], str],
) -> list[Path]:
    """The outputs of a task without figures (inverse dynamics, joint reactions), atomically:
    its OpenSim files (``sto_files``: file name → writer of that file), the tables as CSV /
    Parquet and the summary, as ``formats`` asks (default all that ``task`` writes).

    Returns the files written."""
    fmts = set(check_formats(supported if formats is None else formats, supported, task))
    stem = check_safe_name(name)
    with staged_output(folder) as stage:
        if "sto" in fmts:
            for file_name, write in sto_files.items():
                write(stage.path(file_name))
        write_tables(stage, stem, tables(), fmts)
        if "summary" in fmts:
            write_summary(stage, stem, summary())
        return stage.commit()


def _report_text(
    results: TrialResults, pngs: Mapping[str, bytes], joint_loading: Mapping[str, bytes]
) -> str:
    """The trial report's HTML (:func:`musclesolve.report.html.report_html`) with these
    figures, the setup file's text and the package's version."""
    from musclesolve.io._metadata import distribution_version
    from musclesolve.report.html import report_html

    setup_text = None
    src = results.settings.get("setup") if results.settings else None
    if src and src != "none" and Path(src).is_file():
        with contextlib.suppress(OSError, UnicodeDecodeError):
            setup_text = Path(src).read_text(encoding="utf-8")
    try:
        ver = distribution_version("musclesolve") or ""  # "": not installed as a distribution
    except Exception:  # unreadable metadata: the report says no version
        ver = ""
    return report_html(
        results,
        figures=pngs,
        setup_text=setup_text,
        version=ver,
        joint_loading_figures=joint_loading,
    )


class _PreparedReport:
    """The report rendered while the figure process draws (it is on the run's critical path
    once the figures arrive: 17–30 ms for gait2392 and rlu-run), with a placeholder for each
    figure whose base64 text :meth:`text` replaces by the figure's.

    ``report_html`` uses a figure's bytes only there (``data:image/png;base64,…``), so the
    text is the one rendered with the figures, provided they are the ones expected: the
    trial's figures in order (``names``) and no joint-loading figure (else :meth:`text`
    returns None and the report is rendered as before; so too when rendering here raised:
    the error is raised by that rendering, after the figures' own)."""

    def __init__(self, results: TrialResults, names: Sequence[str]) -> None:
        import base64

        token = os.urandom(12)
        holders = {n: b"\x89musclesolve figure " + token + b"%04d" % i for i, n in enumerate(names)}
        self._names = list(names)
        self._b64 = base64.b64encode
        self._holders = {n: base64.b64encode(h).decode("ascii") for n, h in holders.items()}
        self._text: str | None
        try:
            self._text = _report_text(results, holders, {})
        except Exception:
            self._text = None

    def text(self, pngs: Mapping[str, bytes], joint_loading: Mapping[str, bytes]) -> str | None:
        """The report's HTML with ``pngs``, or None when it cannot be made from the prepared
        text."""
        text = self._text
        if text is None or joint_loading or list(pngs) != self._names:
            return None
        for name, holder in self._holders.items():
            if text.count(holder) != 1:
                return None
            text = text.replace(holder, self._b64(pngs[name]).decode("ascii"))
        return text


def _write_report(
    results: TrialResults,
    path: Path,
    pngs: dict[str, bytes],
    joint_loading: dict[str, bytes],
    prepared: _PreparedReport | None = None,
) -> None:
    text = prepared.text(pngs, joint_loading) if prepared is not None else None
    if text is None:
        text = _report_text(results, pngs, joint_loading)
    path.write_text(text, encoding="utf-8")


def write_results(
    results: TrialResults,
    output_dir: str | os.PathLike[str],
    *,
    formats: Iterable[str] = FORMATS,
    figure_process: FigureProcess | None = None,
) -> list[Path]:
    """Write ``results`` into ``output_dir`` (created if needed) and return the files written.

    The figures (for the PNG files and the report, drawn once for both) are drawn in this
    process, or by ``figure_process``
    (:class:`~musclesolve.report.figure_process.FigureProcess`, started before the trial was
    computed) while the tables are written.

    Files (``<name>`` is ``results.name``):

    - ``<name>_StaticOptimization_force.sto`` and ``<name>_StaticOptimization_activation.sto``
      (OpenSim's layout and names: muscles, then the other actuators; the force file is
      OpenSim's ``ModelForces``, :attr:`TrialResults.force_file`: the model's forces in its
      file's order, passive ones as their record columns, the other actuators, the external
      loads' columns), ``<name>_InverseDynamics.sto``
      when inverse dynamics were computed, ``<name>_JointReaction_<joint>.sto`` for contact
      tables;
    - ``<name>_<table>.csv`` and ``.parquet`` for every table of :meth:`TrialResults.tables`;
    - ``<name>_summary.md``;
    - PNG figures (``<name>_muscle_forces.png``, ``_activation_heatmap.png``, ``_moments.png``,
      ``_reserve_share.png``).

    Raises
    ------
    InputError
        An unknown format, an unsafe trial name, an output folder that is a file.
    """
    fmts = set(check_formats(formats, results.supported_formats, "static optimisation"))
    name = check_safe_name(results.name)
    drawing = "figures" in fmts or "report" in fmts
    pending = figure_process.submit(results) if drawing and figure_process is not None else None
    with staged_output(output_dir) as stage:
        if "sto" in fmts:
            write_storage_table(
                stage.path(f"{name}_StaticOptimization_force.sto"),
                results.labelled.force_file,
                "ModelForces",
            )
            write_storage_table(
                stage.path(f"{name}_StaticOptimization_activation.sto"),
                results.labelled.activation_file,
                "Static Optimization",
            )
            if results.inverse_dynamics is not None:
                write_storage_table(
                    stage.path(f"{name}_InverseDynamics.sto"),
                    results.inverse_dynamics,
                    "Inverse Dynamics Generalized Forces",
                )
            for joint, df in results.contact.items():
                write_storage_table(
                    stage.path(f"{name}_JointReaction_{check_safe_name(joint, 'joint')}.sto"),
                    df,
                    "Joint Reaction",
                )
        write_tables(stage, name, results.labelled.tables(), fmts)
        if "summary" in fmts:
            write_summary(stage, name, results.summary_text())
        if drawing:
            from musclesolve.report.figure_process import run_pngs
            from musclesolve.report.figures import figure_names, write_figures

            prepared = None
            if pending is not None and "report" in fmts:  # while the child draws
                prepared = _PreparedReport(results, figure_names(results))
            t0 = time.perf_counter()
            drawn = pending.result() if pending is not None else run_pngs(results)
            if "figures" in fmts:
                jl = {f"joint_loading_{k}": v for k, v in drawn.joint_loading.items()}
                write_figures(results, stage.stage, pngs={**drawn.figures, **jl})
            log.info(
                "trial %s: figures %.2f s%s",
                name,
                time.perf_counter() - t0,
                " (waiting for the figure process)" if pending is not None else "",
            )
            if "report" in fmts:
                t0 = time.perf_counter()
                _write_report(
                    results,
                    stage.path(f"{name}_report.html"),
                    drawn.figures,
                    drawn.joint_loading,
                    prepared,
                )
                log.info("trial %s: report %.2f s", name, time.perf_counter() - t0)
        return stage.commit()
