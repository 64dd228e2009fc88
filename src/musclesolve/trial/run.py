"""One trial, end to end: the function the command line and the Python API both call.

``run(setup)`` reads the inputs named by a :class:`~musclesolve.trial.setup.Setup` (or a setup file:
the project's TOML or an OpenSim setup XML), checks it and its files, runs the task it names —
static optimisation (:mod:`~musclesolve.trial.moments` from net moments,
:mod:`~musclesolve.trial.static_optimization` from a model), inverse dynamics, joint reactions —
and returns its :class:`~musclesolve.trial.results.TaskResult`; with an output folder it also
writes the task's files (atomically). Only what the task needs is imported.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from musclesolve.errors import InputError
from musclesolve.trial.setup import Setup, read_setup

if TYPE_CHECKING:  # imported by the tasks when they run: the command line starts quickly
    from musclesolve.trial.results import TaskResult

__all__ = [
    "TASK_FORMATS",
    "check_input_files",
    "compute",
    "output_folder",
    "read_any_setup",
    "run",
    "writable_formats",
]

log = logging.getLogger("musclesolve")


def read_any_setup(path: str | os.PathLike[str]) -> Setup:
    """A setup from a file: the project's TOML, or an OpenSim setup XML (AnalyzeTool with
    StaticOptimization, InverseDynamicsTool, or JointReaction)."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"setup file {p} does not exist")
    if not p.is_file():
        raise InputError(f"setup file {p} is not a file")
    if p.suffix.lower() == ".xml":
        from musclesolve.io.opensim_setup import read_opensim_setup

        return read_opensim_setup(p)
    return read_setup(p)


#: the output formats each task writes (their results' ``supported_formats``), known before
#: the task runs so that an impossible request is refused before any work
TASK_FORMATS: dict[str, tuple[str, ...]] = {
    "static_optimization": ("sto", "csv", "parquet", "summary", "figures", "report"),
    "inverse_dynamics": ("sto", "csv", "parquet", "summary"),
    "joint_reaction": ("sto", "csv", "parquet", "summary"),
}


def check_input_files(s: Setup) -> None:
    """Every input file the setup names exists and is a file (before any model is built).

    Raises
    ------
    InputError
        Naming the setup key and the file.
    """
    where = f"{s.source}: " if s.source is not None else ""
    for field, path in s.input_files().items():
        if not path.exists():
            raise InputError(f"{where}{field} file {path} does not exist")
        if not path.is_file():
            raise InputError(f"{where}{field} file {path} is not a file")


def _run_inverse_dynamics(s: Setup) -> TaskResult:
    """An inverse-dynamics task: the generalized forces (OpenSim's .sto).

    An OpenSim InverseDynamicsTool setup runs through
    :func:`musclesolve.trial.inverse_dynamics.run_id_setup` (which knows all of the tool's options);
    a musclesolve setup through :func:`musclesolve.trial.inverse_dynamics.inverse_dynamics`.
    """
    from musclesolve.trial.inverse_dynamics import (
        InverseDynamicsTaskResult,
        inverse_dynamics,
        run_id_setup,
    )
    from musclesolve.trial.static_optimization import _read_model

    if s.source is not None and s.source.suffix.lower() == ".xml":
        result = run_id_setup(
            s.source, write=False, ignore_unsupported_forces=s.ignore_unsupported_forces
        )
    else:
        result = inverse_dynamics(
            _read_model(s.model, ignore_unsupported_forces=s.ignore_unsupported_forces),
            s.coordinates,
            s.external_loads,
            lowpass_hz=s.lowpass_hz,
            time_range=s.time_range,
            method=s.processing_method,
        )
    return InverseDynamicsTaskResult(name=s.name, result=result, output_file=s.id_output_file or "")


def _run_joint_reaction(s: Setup) -> TaskResult:
    from musclesolve.contact import run_joint_reaction_analyses
    from musclesolve.trial.joint_reaction import JointReactionTaskResult

    if s.source is None or s.source.suffix.lower() != ".xml":
        raise InputError("a joint-reaction task is run from its OpenSim setup file")
    model = None
    if s.ignore_unsupported_forces:
        from musclesolve.io.joint_reaction import read_joint_reaction_setup
        from musclesolve.io.osim import read_osim

        model = read_osim(
            read_joint_reaction_setup(s.source).model_file, ignore_unsupported_forces=True
        )
    return JointReactionTaskResult(
        name=s.name, run=run_joint_reaction_analyses(s.source, model=model)
    )


def compute(s: Setup) -> TaskResult:
    """The task a setup names, computed (nothing written)."""
    if s.task == "inverse_dynamics":
        return _run_inverse_dynamics(s)
    if s.task == "joint_reaction":
        return _run_joint_reaction(s)
    if s.kind == "moments":
        from musclesolve.trial.moments import solve_moments_trial

        return solve_moments_trial(s)
    from musclesolve.trial.static_optimization import solve_model_trial

    return solve_model_trial(s)


def output_folder(s: Setup, output_dir: str | os.PathLike[str] | None) -> Path:
    """Where a run writes: ``output_dir``, else the setup's folder; checked to be (or to be
    able to become) a writable folder, and the setup's formats checked against the task."""
    from musclesolve.io.results import check_formats, check_output_folder

    folder = Path(output_dir) if output_dir is not None else s.output_folder
    if folder is None:
        raise InputError("no output folder: give output_dir or [output] folder")
    check_formats(writable_formats(s), TASK_FORMATS[s.task], s.task.replace("_", " "))
    return check_output_folder(folder)


_SKIPPED_SAID: set[str] = set()


def writable_formats(s: Setup) -> tuple[str, ...]:
    """The setup's output formats; a default one whose optional dependency is missing is
    dropped, said once per process with the install command (a requested one stays, and its
    writer raises)."""
    fmts = tuple(s.output_formats)
    if s.output_formats_given or "parquet" not in fmts:
        return fmts
    import importlib.util

    if importlib.util.find_spec("pyarrow") is not None:
        return fmts
    if "parquet" not in _SKIPPED_SAID:
        _SKIPPED_SAID.add("parquet")
        log.warning(
            "Parquet tables not written: pyarrow is not installed "
            "(pip install 'musclesolve[parquet]'); the CSV tables have the same content"
        )
    return tuple(f for f in fmts if f != "parquet")


def run(
    setup: Setup | str | os.PathLike[str],
    *,
    output_dir: str | os.PathLike[str] | None = None,
    write: bool = True,
    figure_process: bool | Literal["auto"] = False,
) -> TaskResult:
    """Run one trial (static optimisation, or the inverse-dynamics or joint-reaction task).

    Before any work: the setup is read and checked, every input file it names must exist, and
    (with ``write``) the output folder must be writable and the formats ones the task writes.

    Parameters
    ----------
    setup
        A :class:`Setup` or the path of a setup file (TOML, or an OpenSim setup XML).
    output_dir
        Where to write the outputs; default the setup's ``[output] folder``.
    write
        ``False``: only compute and return the results.
    figure_process
        ``True``: draw the figures (when the formats include figures or the report) in a
        child process started now, which imports matplotlib and warms it up while the trial
        is computed (:mod:`musclesolve.report.figure_process`; the same PNG bytes); ``"auto"``
        (the command line): so when the process may use two or more CPUs
        (:func:`~musclesolve.report.figure_process.child_can_help`), else in this process;
        ``False``: in this process.

    Returns
    -------
    TaskResult
        Static optimisation: :class:`~musclesolve.trial.results.TrialResults`; inverse dynamics:
        :class:`~musclesolve.trial.inverse_dynamics.InverseDynamicsTaskResult`; joint reactions:
        :class:`~musclesolve.trial.joint_reaction.JointReactionTaskResult`.

    Raises
    ------
    InputError
        Bad setup, missing input, an output that cannot be written; also when the run wrote
        nothing it was asked for.
    """
    s = setup if isinstance(setup, Setup) else read_any_setup(setup)
    check_input_files(s)
    folder = output_folder(s, output_dir) if write else None
    what = s.task.replace("_", " ") + (" from net moments" if s.kind == "moments" else "")
    log.info(
        "trial %s: %s, inputs checked%s",
        s.name,
        what,
        f"; writing to {folder}" if folder is not None else "",
    )
    child = None
    if folder is not None and figure_process and s.task == "static_optimization":
        if {"figures", "report"} & set(writable_formats(s)):
            from musclesolve.report.figure_process import FigureProcess, child_can_help

            if figure_process is True or child_can_help():
                child = FigureProcess.start()  # before the trial's heavy imports
    try:
        result = compute(s)
        if folder is None:
            return result
        if child is not None:
            from musclesolve.trial.results import TrialResults

            assert isinstance(result, TrialResults)  # a static optimisation's
            files = result.write(folder, formats=writable_formats(s), figure_process=child)
        else:
            files = result.write(folder, formats=writable_formats(s))
    finally:
        if child is not None:
            child.close()
    if not files:
        raise InputError(
            f"trial {s.name}: nothing was written to {folder} (formats "
            f"{', '.join(s.output_formats)})"
        )
    log.info("wrote %d files to %s", len(files), folder)
    return result
