"""A trial's figures drawn in a child process started before the trial is computed.

A single ``musclesolve run`` is always the first trial of its process, and there the figures
cost more than their drawing: importing matplotlib (its figure, Agg and collection modules,
PIL), loading the fonts and the first rasterisation take 0.5–1 s on the benchmarks' 2-core
machine before the 0.2–0.8 s of drawing proper (``benchmarks/figures.py``). That start-up does
not depend on the trial, so :class:`FigureProcess` does it in a child Python process started
when the run starts (``python -m musclesolve.report.figure_process``: a new interpreter, no
fork of a process running CasADi or Numba threads), in parallel with the parent's imports, model
build and solve. The parent then sends the results (pickled through a pipe, by a thread, so
that it never waits for the child), writes its tables while the child draws, and receives the
PNG bytes: the same bytes as drawing in the process (the same functions, :func:`run_pngs`).
The drawing is then the end of the run's critical path, so the child shares it with a fork of
itself, on two cores at once (:func:`_shared`; Linux, two or more CPUs).

Failures are never silent: a figure that raises in the child raises
:class:`FigureProcessError` in the parent, naming the figure and the child's error (its
traceback chained), or the same :class:`~musclesolve.errors.MuscleSolveError` class with the
figure's name in front; a child that cannot start, dies or answers nonsense gives a
:class:`~musclesolve.errors.MuscleSolveWarning` saying so, and the figures are drawn in the
parent instead. Warnings raised while drawing in the child are raised again in the parent.

Used by :func:`musclesolve.trial.run.run` with ``figure_process=True``, or ``"auto"`` (the
command line: when the process may use two or more CPUs, :func:`child_can_help`), when the
formats include figures or the report; a run without them starts no child.

Measured (``benchmarks/figures.py --cli [--busy N]``, README): with the child a fresh run is
faster at every load tried on the 2-core machine, idle to four busy loops (see
:func:`child_can_help`).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import pickle
import subprocess
import sys
import threading
import traceback
import warnings
from collections.abc import Iterable, Iterator
from typing import Any, BinaryIO, NoReturn

from musclesolve.errors import MuscleSolveError, MuscleSolveWarning

__all__ = [
    "FigureProcess",
    "FigureProcessError",
    "PendingFigures",
    "RunPngs",
    "child_can_help",
    "figure_jobs",
    "run_pngs",
]

log = logging.getLogger("musclesolve")

#: the name under which the joint-loading figures (drawn together) are reported
JOINT_LOADING = "joint_loading"


class FigureProcessError(RuntimeError):
    """A figure raised an error in the figure process (an internal error: the message names
    the figure and the error, ``__cause__`` holds the child's traceback)."""


class _ChildTraceback(Exception):
    """The traceback of an error in the figure process, as text."""


@dataclasses.dataclass(frozen=True)
class RunPngs:
    """What a run draws: the trial's figures (:func:`musclesolve.report.figures.figure_pngs`)
    and its joint-loading figures (:func:`musclesolve.report.joint_loading.joint_loading_pngs`;
    none for most trials), as PNG bytes by name."""

    figures: dict[str, bytes]
    joint_loading: dict[str, bytes]


def figure_jobs(results: Any) -> list[str]:
    """The drawing of a run of ``results`` as jobs, in order: each figure that applies
    (:func:`musclesolve.report.figures.figure_names`), then :data:`JOINT_LOADING` (the
    joint-loading figures, drawn together)."""
    from musclesolve.report.figures import figure_names

    return [*figure_names(results), JOINT_LOADING]


def _drawing(
    results: Any, out: dict[str, dict[str, bytes]], jobs: Iterable[str] | None = None
) -> Iterator[str]:
    """Draw the ``jobs`` (default all of :func:`figure_jobs`, in order) of a run of
    ``results`` into ``out`` (``"figures"`` and :data:`JOINT_LOADING`: name → PNG bytes),
    yielding each job's name before it is drawn and each figure's name before its PNG is
    awaited (what an error raised at the next step is about).

    The trial's figures are rasterised one after the other and each is encoded as PNG in a
    thread while the next is drawn (:func:`musclesolve.report.figures.png_encoder`: the same
    bytes as :func:`~musclesolve.report.figures.figure_png`)."""
    from musclesolve.report.figures import figure_rgba, png_encoder
    from musclesolve.report.joint_loading import joint_loading_pngs

    encoder = png_encoder()
    for name in figure_jobs(results) if jobs is None else jobs:
        yield name
        if name == JOINT_LOADING:
            out[JOINT_LOADING].update(joint_loading_pngs(results))
        else:
            encoder.add(name, figure_rgba(results, name))
    for name in encoder.names:
        yield name
        out["figures"][name] = encoder.get(name)


def run_pngs(results: Any) -> RunPngs:
    """Every figure of a run of ``results``, drawn in this process."""
    out: dict[str, dict[str, bytes]] = {"figures": {}, JOINT_LOADING: {}}
    for _ in _drawing(results, out):
        pass
    return RunPngs(out["figures"], out[JOINT_LOADING])


class PendingFigures:
    """The figures of one trial being drawn by a :class:`FigureProcess`."""

    def __init__(self, owner: FigureProcess, results: Any, sender: threading.Thread | None):
        self._owner = owner
        self._results = results
        self._sender = sender

    def result(self) -> RunPngs:
        """The PNG bytes (waits for the child); drawn here, with a warning, when the child
        failed.

        Raises
        ------
        FigureProcessError
            A figure raised an error in the child (or the error's own
            :class:`~musclesolve.errors.MuscleSolveError` class).
        """
        reply = self._owner._receive(self._sender)
        if reply is None:  # the child failed and it was said: draw here
            return run_pngs(self._results)
        kind = reply[0]
        if kind == "ok":
            _, pngs, caught = reply
            for category, message in caught:
                warnings.warn(message, category, stacklevel=2)
            return pngs
        _, figure, exc, tb = reply
        if isinstance(exc, MuscleSolveError):
            raise type(exc)(f"figure {figure}: {exc}") from _ChildTraceback(tb)
        what = f"{type(exc).__name__}: {exc}" if exc is not None else tb.strip().splitlines()[-1]
        raise FigureProcessError(
            f"figure {figure} could not be drawn (in the figure process): {what}"
        ) from _ChildTraceback(tb)


class FigureProcess:
    """A child process that imports matplotlib and warms it up, then draws one trial's figures
    (module docstring). Start it with :meth:`start`, give it the results with
    :meth:`submit`; :meth:`close` ends it (also as a context manager)."""

    def __init__(self, proc: subprocess.Popen[bytes]) -> None:
        self._proc = proc
        self._submitted = False
        self._answered = False

    @classmethod
    def start(cls) -> FigureProcess | None:
        """The child, started (it prepares while the caller works); ``None``, with a warning,
        when it cannot be started (the figures are then drawn in this process)."""
        env = dict(os.environ)
        # the child imports what this process can (a test's or a script's path included)
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        # no BLAS threads: the child multiplies no matrices, and forks (_shared) single-threaded
        env["OPENBLAS_NUM_THREADS"] = "1"
        try:
            proc = subprocess.Popen(
                [sys.executable, "-m", "musclesolve.report.figure_process"],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                env=env,
            )
        except OSError as exc:
            _warn(f"the figure process could not be started ({exc})")
            return None
        return cls(proc)

    def submit(self, results: Any) -> PendingFigures:
        """Send ``results`` to the child (in a thread: this returns at once) to draw
        :func:`run_pngs` of them; once per process."""
        if self._submitted:
            raise RuntimeError("a FigureProcess draws one trial")
        self._submitted = True
        try:
            data = pickle.dumps(results, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:  # e.g. a table holding an object that cannot be pickled
            _warn(f"the results cannot be sent to the figure process ({exc})")
            self.close()
            return PendingFigures(self, results, None)
        sender = threading.Thread(target=self._send, args=(data,), daemon=True)
        sender.start()
        return PendingFigures(self, results, sender)

    def _send(self, data: bytes) -> None:
        stdin = self._proc.stdin
        assert stdin is not None
        try:
            stdin.write(data)
            stdin.close()
        except (OSError, ValueError):  # the child is gone: its reply says so
            pass

    def _receive(self, sender: threading.Thread | None) -> tuple[Any, ...] | None:
        """The child's reply, or ``None`` (warned) when it gave none."""
        if sender is None:
            return None
        stdout = self._proc.stdout
        assert stdout is not None
        try:
            reply = pickle.load(stdout)
        except Exception as exc:  # EOF: the child died; anything else: a broken reply
            sender.join(timeout=1.0)
            self.close()
            code = self._proc.returncode
            why = f"exit code {code}" if isinstance(exc, EOFError) else f"{exc!r}"
            _warn(f"the figure process gave no figures ({why})")
            return None
        sender.join()
        self._reap()
        if reply[0] == "failed":  # it could not prepare (import error …)
            _warn(f"the figure process could not prepare: {reply[1].strip().splitlines()[-1]}")
            return None
        return reply

    def _reap(self) -> None:
        """Let the child (which has answered) exit on its own, reaped by a thread: its exit
        is not waited for."""
        threading.Thread(target=self._proc.wait, daemon=True).start()
        self._answered = True

    def close(self) -> None:
        """End the child: at once if it has not answered (its figures are not wanted: the
        run failed before it asked for them)."""
        proc = self._proc
        if proc.poll() is None and not self._answered:
            proc.kill()
            proc.wait()
        for pipe in (proc.stdin, proc.stdout):
            if pipe is not None and not pipe.closed:
                try:
                    pipe.close()
                except OSError:
                    pass

    def __enter__(self) -> FigureProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def child_can_help() -> bool:
    """Whether the figure process can take the figures off the run: this process may run on
    two or more CPUs (``os.sched_getaffinity``, else ``os.cpu_count``).

    Measured (``benchmarks/figures.py --cli [--busy N]``: fresh runs with the child, in the
    process and without figures, alternating, 2 cores): faster with the child at every load
    tried — what the figures and report add, medians: idle +0.19 / +0.62 / +0.58 s (g10 / g2392
    / rlu-run) against +0.58 / +0.76 / +0.80 s in the process; two busy loops +0.37 / +0.53 s
    against +0.87 / +0.91 s (g10 / g2392); four busy loops, g2392 +0.84 against +1.73 s. Since
    the trial no longer imports pandas, the child's own imports (matplotlib's, ~0.2 s) overlap
    the trial even on a busy machine, where its two processes also get a larger share of the
    cores. (Before, with pandas in both processes, the child was slower on a busy machine, and
    the rule was "the load average below the cores less one".) On one CPU it cannot overlap
    anything: the figures are drawn in this process."""
    n = _cpus()
    log.debug("figures: %d CPUs: %s", n, "a child process draws them" if n >= 2 else "drawn here")
    return n >= 2


def _cpus() -> int:
    """The CPUs this process may run on (:func:`musclesolve._host.usable_cpus`)."""
    from musclesolve._host import usable_cpus

    return usable_cpus()


def _warn(message: str) -> None:
    warnings.warn(
        f"{message}: drawing the figures in this process", MuscleSolveWarning, stacklevel=3
    )


# ------------------------------------------------------------------------------ the child
def _warm_up() -> None:
    """Import what drawing needs and draw one small figure with every text size and weight
    the figures use, as :func:`musclesolve.report.figures.figure_png` draws (fonts loaded,
    FreeType, Agg and the PNG writer run once; no ``matplotlib.figure``)."""
    import numpy as np

    import musclesolve.report.joint_loading  # (what drawing imports)
    import musclesolve.trial.results  # noqa: F401  (what unpickling the results imports)
    from musclesolve.io.figures import rgba_png_bytes
    from musclesolve.report import figures as F
    from musclesolve.report.panels import Drawing, Grid, Panel, Series

    x = np.linspace(0.0, 1.0, 5)
    p = Panel(0, 0, (0.0, 1.0), (0.0, 1.0), yticks=[0.0, 1.0], xticks=[0.0, 1.0], title="a",
              ylabel="b", xlabel="c", x_tick_labels=True, legend=[("d", "C0", "-")],
              lines=[Series("e", x, x, "C0")], bars=[(x[:1], x[1:2], ["C1"])],
              notes=[(0.5, 0.5, "f", "k")])  # fmt: skip
    import matplotlib

    with matplotlib.rc_context(F._RC):
        F._colour_map(["g"])
        for pt, weight in ((9.0, "bold"), (8.0, "normal")):
            p.title_style = (pt, weight)
            grid = Grid(1.5, 1.0, 1, 1, 0.3, 0.3, 0.3, 0.3, 0.0, 0.0)
            rgba = Drawing([p], grid, title="h", dpi=F.DPI).rgba()  # as figure_png draws
            rgba_png_bytes(rgba, dpi=F.DPI)


@dataclasses.dataclass
class _Part:
    """What one process drew of a trial's jobs (:func:`figure_jobs`): the jobs done, their
    PNG bytes, the warnings raised (job, category, message), or the error that stopped it
    (figure, exception or ``None`` when it cannot be pickled, traceback text)."""

    done: list[str]
    pngs: RunPngs
    said: list[tuple[str, type[Warning], str]]
    error: tuple[str, BaseException | None, str] | None = None


def _draw_jobs(results: Any, jobs: Iterable[str]) -> _Part:
    """Draw ``jobs`` of ``results`` (:func:`_drawing`), catching the warnings and the error
    (which ends the drawing), each attributed to the step it was raised in."""
    out: dict[str, dict[str, bytes]] = {"figures": {}, JOINT_LOADING: {}}
    steps: list[tuple[int, str]] = []  # (index of the step's first warning, its job)
    done: list[str] = []
    error = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            for name in _drawing(results, out, jobs):
                steps.append((len(caught), name))  # what an error raised now is about
                if name not in done:
                    done.append(name)
        except Exception as exc:
            error = (steps[-1][1] if steps else "(setting up)", _picklable(exc),
                     traceback.format_exc())  # fmt: skip
    said = []
    for k, w in enumerate(caught):
        job = next((name for first, name in reversed(steps) if first <= k), "(setting up)")
        category = w.category if _picklable(w.category) is not None else UserWarning
        said.append((job, category, str(w.message)))
    return _Part(done, RunPngs(out["figures"], out[JOINT_LOADING]), said, error)


def _picklable(obj: Any) -> Any:
    """``obj`` if it can be sent to the parent, else ``None``."""
    try:
        pickle.dumps(obj)
    except Exception:
        return None
    return obj


def _draw(results: Any) -> tuple[Any, ...]:
    """The reply to one request: ("ok", RunPngs, warnings) or ("error", figure, exception,
    traceback text); the figures drawn by this process and a fork of it together when they
    can be (:func:`_shared`), else by this process alone."""
    try:
        jobs = figure_jobs(results)
    except Exception as exc:
        return ("error", "(setting up)", _picklable(exc), traceback.format_exc())
    part = _shared(results, jobs) if _can_share(jobs) else _draw_jobs(results, jobs)
    if part.error is not None:
        return ("error", *part.error)
    order = {name: k for k, name in enumerate(["(setting up)", *jobs])}
    said = sorted(part.said, key=lambda w: order.get(w[0], 0))  # in the order of the jobs
    return ("ok", part.pngs, [(category, message) for _, category, message in said])


def _can_share(jobs: list[str]) -> bool:
    """Whether a fork of this process can draw some of ``jobs``: Linux (``os.fork`` without
    ``exec`` is unsafe on macOS once system frameworks are loaded — numpy may use
    Accelerate — and absent on Windows) and two or more CPUs for this process
    (:func:`_cpus`)."""
    return sys.platform.startswith("linux") and 1 < len(jobs) < 256 and _cpus() >= 2


def _shared(results: Any, jobs: list[str]) -> _Part:
    """Draw ``jobs`` in this process and in a fork of it together (a "helper"), each taking
    the next job when it is done with its last, and join what they drew.

    Why: in a single run the figure process is the end of the run's critical path (the
    parent writes its tables, then waits for the PNG files): drawn alone, gait2392's four
    figures take 0.25–0.3 s of CPU, of which the muscle figures 0.19–0.22 s. Shared, the
    parent waits 0.03–0.1 s instead of 0.13–0.17 s; the run is 0.01–0.04 s shorter (best of
    7–12 fresh runs, 2 cores, load 1–1.5), not more: the parent's tables (0.1–0.13 s) run
    beside the two drawing processes, the end of the run is CPU-bound on the two cores, and
    each process renders the text it draws (+0.045 s of CPU in all). The fork shares the
    warm-up (matplotlib imported, fonts loaded: :func:`_warm_up`) and the results, so the
    helper starts at once; it is made before this process starts a thread (the PNG
    encoders), and this process runs no other (``OPENBLAS_NUM_THREADS=1``,
    :meth:`FigureProcess.start`). The jobs are the bytes 0 … n−1 in a pipe read one at a
    time by either process (a read of one byte takes one job); the helper sends back its
    :class:`_Part` pickled through a second pipe. The bytes are those of one process drawing
    every job (each figure is drawn by the same functions from the same results).

    A helper that cannot be made or that gives no reply is said (a warning sent to the
    parent) and the jobs it took are drawn here."""
    taken_r, taken_w = os.pipe()
    os.write(taken_w, bytes(range(len(jobs))))
    os.close(taken_w)  # every job is in the pipe: a read past the last one is the end
    reply_r, reply_w = os.pipe()
    try:
        pid = os.fork()
    except OSError as exc:
        for fd in (taken_r, reply_r, reply_w):
            os.close(fd)
        part = _draw_jobs(results, jobs)
        part.said.append(("(setting up)", MuscleSolveWarning,
                          f"the figure process could not fork a helper ({exc}): all figures "
                          "drawn by the figure process"))  # fmt: skip
        return part
    if pid == 0:  # the helper
        os.close(reply_r)
        _helper(results, jobs, taken_r, reply_w)
    os.close(reply_w)
    mine = _draw_jobs(results, _taken(taken_r, jobs))
    with os.fdopen(reply_r, "rb") as f:
        try:
            theirs: _Part | None = pickle.load(f)
        except Exception:  # EOF: the helper died
            theirs = None
    _, status = os.waitpid(pid, 0)
    os.close(taken_r)
    if theirs is None:  # draw what it took here (what this process did not draw)
        missing = [name for name in jobs if name not in mine.done]
        theirs = _draw_jobs(results, missing) if mine.error is None else _Part([], _NONE, [])
        code = os.waitstatus_to_exitcode(status)
        theirs.said.append(("(setting up)", MuscleSolveWarning,
                            f"the figure process's helper gave no figures (exit code {code}): "
                            "its figures drawn by the figure process"))  # fmt: skip
    return _joined(jobs, mine, theirs)


_NONE = RunPngs({}, {})


def _taken(fd: int, jobs: list[str]) -> Iterator[str]:
    """The jobs taken from the pipe ``fd``, one at a time, until it is empty."""
    while index := os.read(fd, 1):
        yield jobs[index[0]]


def _helper(results: Any, jobs: list[str], taken: int, reply: int) -> NoReturn:
    """The forked helper: draw the jobs it takes, send its :class:`_Part`, end (no
    teardown: the process is a copy of the figure process, whose pipes it must not flush)."""
    code = 1
    try:
        part = _draw_jobs(results, _taken(taken, jobs))
        with os.fdopen(reply, "wb") as f:
            pickle.dump(part, f, protocol=pickle.HIGHEST_PROTOCOL)
        code = 0
    finally:
        os._exit(code)


def _joined(jobs: list[str], a: _Part, b: _Part) -> _Part:
    """The parts drawn by two processes as one: figures and joint-loading figures in the
    order of ``jobs``, the warnings of both, and the error of the earlier job if any (the
    one a single process drawing the jobs in order stops at)."""
    order = {name: k for k, name in enumerate(jobs)}
    errors = [p.error for p in (a, b) if p.error is not None]
    error = min(errors, key=lambda e: order.get(e[0], -1)) if errors else None
    figures = {**a.pngs.figures, **b.pngs.figures}
    figures = {name: figures[name] for name in jobs if name in figures}
    joint = a.pngs.joint_loading if JOINT_LOADING in a.done else b.pngs.joint_loading
    return _Part([*a.done, *b.done], RunPngs(figures, dict(joint)), [*a.said, *b.said], error)


def _child_main(inp: BinaryIO, out: BinaryIO) -> int:
    """Prepare, then answer the one request on ``inp`` (a pickled results object) on ``out``."""
    failed = None
    try:
        _warm_up()
    except Exception:
        failed = traceback.format_exc()
    try:
        results = pickle.load(inp)
    except EOFError:  # the parent needs no figures after all (or is gone)
        return 0
    except Exception:  # e.g. a module of the results' classes that cannot be imported here
        failed = traceback.format_exc()
    if failed is not None:
        reply: tuple[Any, ...] = ("failed", failed)
    else:
        try:
            reply = _draw(results)
        except BaseException:  # pragma: no cover - _draw catches what drawing raises
            reply = ("failed", traceback.format_exc())
    pickle.dump(reply, out, protocol=pickle.HIGHEST_PROTOCOL)
    out.flush()
    return 0


def _child() -> None:
    """``python -m musclesolve.report.figure_process``: the protocol owns the real stdout
    (anything printed goes to stderr); the process ends without the interpreter's teardown
    once it has answered (nothing is left to clean up, and the core is free at once)."""
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    os.environ.setdefault("MPLBACKEND", "Agg")
    code = _child_main(sys.stdin.buffer, out)
    out.close()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    # the classes of the reply (RunPngs) are the package module's, not this __main__'s
    from musclesolve.report.figure_process import _child

    _child()
