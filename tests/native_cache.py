"""Shared by the tests of the wrapping kernels' C libraries (tests/test_wrapping_native*.py)."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from musclesolve.model import compiled


def library_cache(
    tmp_path_factory: pytest.TempPathFactory, loader: Callable[[], Any], name: str
) -> Iterator[dict[str, Any]]:
    """A compiled-function cache holding the library ``loader`` (a cached ``_native`` loader
    such as ``_native.kernels``) loads, reached the way a user's first run reaches it: a miss
    (None, its compile handed to the background), then the background job, run here as the
    background process runs it. Yields what the miss returned and the jobs' kinds, the cache
    folder and the kernels; for a module-scoped fixture (``yield from``)."""
    folder = tmp_path_factory.mktemp(name)
    mp = pytest.MonkeyPatch()
    mp.setenv("MUSCLESOLVE_CACHE_DIR", str(folder))
    mp.setenv("MUSCLESOLVE_BACKGROUND_COMPILE", "1")
    mp.delenv("MUSCLESOLVE_CACHE", raising=False)
    mp.delenv("MUSCLESOLVE_COMPILE", raising=False)
    mp.setattr(compiled, "_pending", {})
    mp.setattr(compiled, "_handed", set())
    mp.setattr(compiled, "_atexit_registered", True)  # no compile at pytest's exit
    loader.cache_clear()  # type: ignore[attr-defined]
    miss = loader()
    pending = [type(job[0]).__name__ for job in compiled._pending.values()]
    jobs = compiled.start_background_compiles(start=False)
    code = "import sys; from musclesolve.model.compiled import _run_jobs; _run_jobs(sys.argv[1:])"
    res = subprocess.run(
        [sys.executable, "-c", code, *map(str, jobs)], capture_output=True, text=True, timeout=600
    )
    assert res.returncode == 0, res.stderr
    loader.cache_clear()  # type: ignore[attr-defined]
    kernels = loader()
    assert kernels is not None, res.stderr
    yield {"miss": miss, "pending": pending, "folder": folder, "kernels": kernels}
    loader.cache_clear()  # type: ignore[attr-defined]
    mp.undo()


def equal_bits(a: Any, b: Any, what: str) -> None:
    """Equal bits (NaN where the other has NaN)."""
    assert (a is None) == (b is None), what
    if a is not None:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=what)
