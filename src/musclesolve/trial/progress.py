"""A progress bar over the steps of a trial (tqdm), shown on standard error when musclesolve's
logging shows warnings (the command line's default; ``--quiet`` hides it) and standard error is
a terminal; each step's wall time is logged at INFO (``-v``) and kept in ``timings_s``."""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["steps"]

log = logging.getLogger("musclesolve")


class _Steps:
    def __init__(self, bar: Any, desc: str = "") -> None:
        self._bar = bar
        self._started = 0
        self._desc = desc
        self._current: tuple[str, float] | None = None
        #: step name → wall time [s], filled as the steps finish
        self.timings_s: dict[str, float] = {}

    def finish(self) -> None:
        """End the current step (log its time)."""
        if self._current is not None:
            name, t0 = self._current
            dt = time.perf_counter() - t0
            self.timings_s[name] = self.timings_s.get(name, 0.0) + dt
            log.info("%s: %s %.2f s", self._desc, name, dt)
            self._current = None

    def __call__(self, name: str) -> None:
        """Mark the start of step ``name`` (the previous step is done)."""
        self.finish()
        log.debug("step: %s", name)
        self._current = (name, time.perf_counter())
        if self._bar is not None:
            if self._started:
                self._bar.update(1)
            self._started += 1
            self._bar.set_postfix_str(name, refresh=True)


@contextmanager
def steps(total: int, desc: str) -> Iterator[_Steps]:
    """``with steps(5, "trial walk1") as step: step("kinematics"); …``"""
    bar = None
    # tqdm's own test for disable=None (no bar unless standard error is a terminal), made
    # before importing it: a run whose standard error is a file or a pipe skips its import
    # (with the multiprocessing lock it creates: some 0.03–0.05 s)
    err = sys.stderr
    if log.isEnabledFor(logging.WARNING) and not (hasattr(err, "isatty") and not err.isatty()):
        from tqdm import tqdm

        bar = tqdm(total=total, desc=desc, unit="step", leave=False, disable=None)
    st = _Steps(bar, desc)
    try:
        yield st
        st.finish()
        if bar is not None:
            bar.update(bar.total - bar.n)
    finally:
        if bar is not None:
            bar.close()
