"""The command line: ``musclesolve demo | run SETUP | batch MANIFEST | bench``.

Exit codes: 0 success; 1 solver failure or frames not solved under ``--strict``; 2 bad input
(a file, a setup, a model element: one line ``musclesolve: error: …`` naming it); 3 an
unexpected internal error (one line and where to report it; the traceback with ``-v``).
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn, TextIO

from musclesolve.errors import InputError, ModelError, MuscleSolveError, SolverError

__all__ = ["EXIT_BAD_INPUT", "EXIT_INTERNAL", "EXIT_OK", "EXIT_SOLVER", "main"]

EXIT_OK = 0
EXIT_SOLVER = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3

#: where an internal error is to be reported
REPORT_TO = "the musclesolve issue tracker, with the output of the same command run with -v"

log = logging.getLogger("musclesolve")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="musclesolve",
        description=(
            "Individual muscle forces from human motion: inverse dynamics, muscle geometry, "
            "static optimisation and joint contact forces."
        ),
    )
    p.add_argument("-q", "--quiet", action="store_true", help="print only errors and warnings")
    p.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="-v: musclesolve's progress messages with each stage's time; -vv: its debug "
        "messages too (other libraries' logging stays at warnings; MUSCLESOLVE_LOG_ALL=1 "
        "lets theirs through at the same level)",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    d = sub.add_parser(
        "demo",
        help="the bundled demonstration (worked examples, muscle forces, a measured gait cycle)",
        description=(
            "The bundled demonstration, on bundled data only: the three worked examples of the "
            "link-segment method; the swing-phase ankle and knee moments distributed over the "
            "muscles of the bundled 2D leg model; a whole gait cycle of a measured walk shipped "
            "with the package, writing tables, figures and the HTML report, compared with "
            "OpenSim 4.6's static optimisation of the same trial."
        ),
    )
    d.add_argument(
        "--output",
        "-o",
        type=Path,
        default=Path("musclesolve-demo"),
        help="folder for the demo's tables and figures (default ./musclesolve-demo)",
    )

    r = sub.add_parser(
        "run",
        help="run one trial from a setup file (musclesolve TOML or an OpenSim setup XML)",
        description=(
            "Run one trial. SETUP is a musclesolve setup (TOML, see the README) or an OpenSim "
            "setup XML (AnalyzeTool with StaticOptimization, InverseDynamicsTool, JointReaction); "
            "paths are relative to the setup file."
        ),
    )
    r.add_argument("setup", type=Path, help="the setup file")
    r.add_argument(
        "--output",
        "-o",
        type=Path,
        default=None,
        help="output folder (default: the setup's [output] folder)",
    )
    r.add_argument(
        "--strict",
        action="store_true",
        help="fail (exit 1) when a frame cannot be solved instead of warning",
    )
    r.add_argument(
        "--ignore-unsupported-forces",
        action="store_true",
        help="leave out model forces musclesolve cannot compute (classes it does not read, "
        "e.g. HuntCrossleyForce, ElasticFoundationForce; forces in the model's <components> "
        "rather than its ForceSet) with a warning listing them, instead of an error; OpenSim "
        "applies them, so the results then differ from OpenSim's",
    )

    b = sub.add_parser(
        "batch",
        help="run many trials (a manifest or a folder of setups) on Dask",
        description=(
            "Run many trials on a Dask cluster (a LocalCluster by default). MANIFEST is a CSV or "
            "TOML manifest, or a folder of setup files. Needs the 'batch' extra."
        ),
    )
    b.add_argument("manifest", type=Path)
    b.add_argument("--output", "-o", type=Path, default=None, help="output root folder")
    b.add_argument("--scheduler", default=None, help="address of a running Dask scheduler")
    b.add_argument(
        "--workers", type=int, default=None, help="LocalCluster workers (default: cores)"
    )
    b.add_argument("--force", action="store_true", help="rerun trials whose results are current")

    from musclesolve.bench.cli import add_bench_parser

    add_bench_parser(sub)
    return p


def _configure_logging(quiet: bool, verbose: int) -> None:
    """musclesolve's logger at WARNING (default), INFO (``-v``: stages and their times) or DEBUG
    (``-vv``), ERROR with ``-q``; every other library's at WARNING (no matplotlib ``findfont``
    lines), unless ``MUSCLESOLVE_LOG_ALL=1``. One handler on the root logger (stderr)."""
    import os

    verbose = int(verbose or 0)
    if quiet:
        level = logging.ERROR
    else:
        level = {0: logging.WARNING, 1: logging.INFO}.get(verbose, logging.DEBUG)
    others = level if os.environ.get("MUSCLESOLVE_LOG_ALL") == "1" else max(level, logging.WARNING)
    fmt = "%(message)s" if verbose < 2 else "%(levelname)s %(name)s: %(message)s"
    logging.basicConfig(level=others, format=fmt, stream=sys.stderr)
    logging.getLogger().setLevel(others)
    log.setLevel(level)


def _cmd_run(args: argparse.Namespace) -> int:
    import dataclasses

    from musclesolve.trial.run import read_any_setup, run

    setup = read_any_setup(args.setup)
    if args.strict:
        setup = dataclasses.replace(setup, strict=True)
    if args.ignore_unsupported_forces:
        setup = dataclasses.replace(setup, ignore_unsupported_forces=True)
    # a single trial in a new process: on two or more CPUs the figures are drawn by a child
    # process that starts matplotlib while the trial is computed
    # (musclesolve.report.figure_process)
    result = run(setup, output_dir=args.output, figure_process="auto")
    if not args.quiet:
        print(result.summary_text())
    return EXIT_SOLVER if result.n_frames_not_optimal and args.strict else EXIT_OK


def _cmd_demo(args: argparse.Namespace) -> int:
    from musclesolve.demo.run import run_demo

    return run_demo(args.output, quiet=args.quiet)


def _cmd_batch(args: argparse.Namespace) -> int:
    try:
        from musclesolve.batch import run_many_cli
    except ImportError as exc:
        raise InputError(
            f"musclesolve batch needs Dask: pip install 'musclesolve[batch]' ({exc})"
        ) from exc
    return run_many_cli(args)


def _one_line(exc: BaseException | str) -> str:
    """The message on one line (a multi-line message's lines joined by "; ")."""
    return "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())


def _cmd_bench(args: argparse.Namespace) -> int:
    from musclesolve.bench.cli import run_bench_cli

    return run_bench_cli(args)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``musclesolve`` command; returns the exit code.

    Called as the command (``argv`` ``None``: the console script, ``python -m musclesolve``),
    ``run`` ends the process once its outputs are written and said, without the interpreter's
    teardown (:func:`_end_process`; not under a profiler or tracer, :func:`_observed`)."""
    parser = _parser()
    args = parser.parse_args(argv)
    _configure_logging(args.quiet, args.verbose)
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    if argv is None and args.command == "run":
        _one_blas_thread()
    if argv is None:
        _say_warnings_on_one_line()
    code = _dispatch(args)
    if argv is None and args.command == "run" and not _observed():
        _end_process(code)
    return code


def _say_warnings_on_one_line() -> None:
    """musclesolve's own warnings (:class:`~musclesolve.errors.MuscleSolveWarning` and its
    kinds) said as its errors are: ``musclesolve: warning: …`` on one line of stderr, without
    Python's file, line number and source line (which name our code, not the user's input);
    other libraries' warnings as Python shows them."""
    import warnings

    from musclesolve.errors import MuscleSolveWarning

    shown = warnings.showwarning

    def show(
        message: Warning | str,
        category: type[Warning],
        filename: str,
        lineno: int,
        file: TextIO | None = None,
        line: str | None = None,
    ) -> None:
        if isinstance(category, type) and issubclass(category, MuscleSolveWarning):
            out = sys.stderr if file is None else file
            try:
                print(f"musclesolve: warning: {_one_line(message)}", file=out)
            except (OSError, ValueError):  # a closed stream, as Python's own display
                pass
            return
        shown(message, category, filename, lineno, file, line)

    warnings.showwarning = show


#: the BLAS thread-pool variables :func:`_one_blas_thread` leaves alone when one is set
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _one_blas_thread() -> None:
    """Before numpy is imported, when no BLAS thread count is set: ``OPENBLAS_NUM_THREADS=1``
    for this process and the ones it starts (the figure process). A trial's matrices are
    small (frames × muscles at most), so no call gains from BLAS threads, while OpenBLAS's
    idle workers spin after each call on the cores the figure process and the geometry
    thread use: gait10dof18musc's ``musclesolve run`` 0.51 → 0.48 s best and 0.58 → 0.52 s
    median wall of 8 alternating runs, 0.93 → 0.90 s of CPU (2 cores, load ≈ 1). The batched
    solver's threads (Numba's) are not BLAS's and stay. (No effect once numpy is imported.)"""
    import os

    if "numpy" in sys.modules or any(v in os.environ for v in BLAS_THREAD_VARIABLES):
        return
    os.environ["OPENBLAS_NUM_THREADS"] = "1"


def _observed() -> bool:
    """Whether a profiler or tracer watches this process (``python -m cProfile``, coverage,
    a debugger): it writes its results at the interpreter's exit, so the process ends as
    Python ends."""
    return sys.getprofile() is not None or sys.gettrace() is not None


def _end_process(code: int) -> NoReturn:
    """End this process with exit code ``code`` as ``sys.exit`` would, less the teardown:
    the exit functions run (``atexit``: logging's flush, the start of a background compile,
    :mod:`musclesolve.model.compiled`), the standard streams are flushed, and the process
    ends (``os._exit``) without freeing its modules and objects one by one or joining idle
    worker threads — some 0.08 s of a gait2392 ``musclesolve run`` of 0.8 s on the 2-core
    machine of the benchmarks, spent after the last file was written. (The figure process
    ends so too.)"""
    import atexit
    import os

    try:
        atexit._run_exitfuncs()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # closed, or a broken pipe: nothing more to say
                pass
        os._exit(code)


def _dispatch(args: argparse.Namespace) -> int:
    """Run the command of ``args``; its exit code, errors said on one line."""
    handlers = {"run": _cmd_run, "demo": _cmd_demo, "batch": _cmd_batch, "bench": _cmd_bench}
    try:
        return handlers[args.command](args)
    except (InputError, ModelError) as exc:
        print(f"musclesolve: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except SolverError as exc:
        print(f"musclesolve: solver error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_SOLVER
    except MuscleSolveError as exc:
        print(f"musclesolve: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("musclesolve: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # an internal error: one line, the traceback only with -v
        verbose = bool(getattr(args, "verbose", False))
        if verbose:
            import traceback

            traceback.print_exc()
        print(
            f"musclesolve: internal error: {type(exc).__name__}: {_one_line(exc)}; please "
            f"report it to {REPORT_TO}",
            file=sys.stderr,
        )
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
