"""Whether the compiled kernels (:mod:`musclesolve.staticopt._kernels`, Numba) can be used, the
one way to get one, whether a solve is worth loading them (:func:`use_compiled`), and the
threads that run them over blocks of frames (the kernels release the GIL). Without Numba every
caller falls back to its numpy code.

Loading the kernels costs a process about a second (importing Numba 0.4–0.5 s, then Numba's
cache loader 0.3–0.8 s: measured on gait10dof18musc, 2 cores), while the numpy engine solves a
whole gait trial of ~100 frames in 0.015–0.12 s. So the batched solver's ``engine="auto"``
runs the numpy engine until the work it has done in this process reaches what loading the
kernels would cost (:data:`NUMPY_WORK_BUDGET`), and the compiled kernels from then on — at once
for a problem larger than that, and always once they are loaded (a batch of trials, the test
suite, a benchmark's repeated solves). A single trial from the command line then never loads
Numba for its solve; a process that solves a lot pays the load once, when it has already spent
as much in numpy (at most twice the better choice in hindsight: the ski-rental rule).
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import itertools
import logging
import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

__all__ = [
    "NUMPY_WORK_BUDGET",
    "compiled_available",
    "cores",
    "kernel",
    "kernel_if_loaded",
    "load_solver_kernels",
    "run_blocks",
    "use_compiled",
]

#: numpy-engine work (frames × equality rows × variables) that costs about as much time as
#: loading the compiled kernels: Numba not yet imported / already imported by another part of
#: the package. Measured on 2 cores (loaded): the numpy engine's solve costs 0.3–0.5 µs per
#: unit (gait10dof18musc 151 × 10 × 28: 0.015 s; gait2392 91 × 23 × 115: 0.03–0.07 s;
#: RajagopalLaiUhlrich2023 running 72 × 29 × 109: 0.12 s); loading the kernels 1.0–1.3 s with
#: Numba's import, 0.3 s without (benchmarks/engine_choice.py).
NUMPY_WORK_BUDGET = {"numba not imported": 2_000_000, "numba imported": 600_000}
_numpy_work_done = 0

_POOL: ThreadPoolExecutor | None = None
_KERNELS: dict[str, Callable[..., Any]] = {}
_LOCK = threading.RLock()
log = logging.getLogger("musclesolve")


def _forget_pool() -> None:
    """In a forked child the pool's threads do not exist: start a new pool there (and a new
    lock: the parent's may have been held by another of its threads)."""
    global _POOL, _LOCK
    _POOL = None
    _LOCK = threading.RLock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


@functools.cache
def _numba_installed() -> bool:
    return importlib.util.find_spec("numba") is not None


def compiled_available() -> bool:
    """True when Numba is installed (the kernels compile on first use and are cached)."""
    return _numba_installed()


def use_compiled(work: int) -> bool:
    """Whether a solve of ``work`` (frames × equality rows × variables) runs the compiled
    kernels (``engine="auto"``, see the module docstring): True when Numba is installed and
    the kernels are loaded in this process already, or when the numpy work of this process,
    this solve's included, would pass :data:`NUMPY_WORK_BUDGET`; else False, and the work is
    counted. Deterministic for a given sequence of solves in a process."""
    global _numpy_work_done
    if not compiled_available():
        return False
    with _LOCK:
        if "solve_frames" in _KERNELS:
            return True
        import sys

        key = "numba imported" if "numba" in sys.modules else "numba not imported"
        if _numpy_work_done + int(work) > NUMPY_WORK_BUDGET[key]:
            return True
        _numpy_work_done += int(work)
        return False


def load_solver_kernels() -> bool:
    """Load the solver's compiled kernels now, so that every later ``engine="auto"`` solve of
    this process runs them (:func:`use_compiled`): the steady state of a batch, which a
    benchmark measures. False without Numba."""
    return kernel("solve_frames") is not None


def kernel_if_loaded(name: str) -> Callable[..., Any] | None:
    """The compiled kernel ``name`` when the solver's kernels are in use in this process (the
    compiled engine has run), else None: the helpers of the solve (building A, its largest
    entries, the residuals) then run in numpy instead of loading Numba for a one-pass loop."""
    if not _KERNELS:
        return None
    return kernel(name)


def kernel(name: str) -> Callable[..., Any] | None:
    """The compiled kernel ``name`` of :mod:`musclesolve.staticopt._kernels`, or None without
    Numba.

    The first call in a process loads its machine code for its one signature
    (:func:`musclesolve.staticopt._precompiled.signature`) from the package's shipped cache
    or Numba's, or compiles it (announced in the log for the solver: tens of seconds); the
    kernel then runs that specialization for every call whose arrays convert to it."""
    if not compiled_available():
        return None
    with _LOCK:
        fn = _KERNELS.get(name)
        if fn is None:
            fn = _KERNELS[name] = _load(name)
    return fn


def _load(name: str) -> Callable[..., Any]:
    from musclesolve.staticopt import _precompiled

    module = importlib.import_module("musclesolve.staticopt._kernels")
    disp: Any = getattr(module, name)
    _precompiled.use_shipped(disp)
    sig = _precompiled.signature(name)
    if name == "solve_frames" and not _cached_on_disk(disp, sig):
        # a warning: shown without -v (the command line's default level), since it explains
        # a long pause
        log.warning(
            "compiling the static-optimisation solver (first use after installation, about "
            "20 s; cached on disk for later runs)"
        )
    disp.disable_compile(False)  # (a dispatcher loaded before, in this process)
    try:
        disp.compile(sig.args)
    finally:
        disp.disable_compile()
    return _OneSpecialization(disp)


class _OneSpecialization:
    """A kernel that runs its compiled signature for every call whose arguments convert to it
    (a writable array to a read-only one); other arguments (strided arrays, another dtype)
    compile their own specialization, as Numba would."""

    def __init__(self, disp: Any) -> None:
        self.dispatcher = disp
        self.__name__ = disp.__name__
        self.__doc__ = disp.__doc__

    def __call__(self, *args: Any) -> Any:
        try:
            return self.dispatcher(*args)
        except TypeError as exc:
            if "No matching definition" not in str(exc):
                raise
        with _LOCK:
            self.dispatcher.disable_compile(False)
            try:
                return self.dispatcher(*args)
            finally:
                self.dispatcher.disable_compile()


def _cached_on_disk(fn: Any, sig: Any) -> bool:
    """Whether the kernel's machine code for ``sig`` can be loaded instead of compiled."""
    from musclesolve.staticopt import _precompiled

    return _precompiled.is_cached(fn, sig)


def cores() -> int:
    """The cores this process may use (:func:`musclesolve._host.usable_cpus`)."""
    from musclesolve._host import usable_cpus

    return usable_cpus()


def run_blocks(fn: Callable[[int, int], Any], n_frames: int, n_threads: int) -> list[Any]:
    """fn(f0, f1) on ``n_threads`` contiguous blocks of the frames: the last in this thread,
    the others on the pool (all in this thread when 1); the blocks' results in order. An
    exception in a block is raised here once every block has ended (when several fail, the
    first failing pool block's)."""
    global _POOL
    if n_threads <= 1 or n_frames <= 1:
        return [fn(0, n_frames)]
    if _POOL is None or _POOL._max_workers < n_threads:
        _POOL = ThreadPoolExecutor(max_workers=max(n_threads, cores()))
    edges = [int(e) for e in np.linspace(0, n_frames, n_threads + 1).astype(int)]
    blocks = list(itertools.pairwise(edges))
    # the last block in this thread, which would otherwise only wait: one hand-off fewer
    futures = [_POOL.submit(fn, a, b) for a, b in blocks[:-1]]
    try:
        last = fn(*blocks[-1])
    finally:
        done = [f.result() for f in futures]  # (an error in a pool block raised here first)
    return [*done, last]
