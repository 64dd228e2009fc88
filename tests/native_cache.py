"""Shared by the wrapping kernels' tests (test_wrapping_kernels.py, test_wrapping_native*.py)."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from musclesolve.model import compiled
from musclesolve.model import wrapping as W
from musclesolve.model.wrapping import _jet


def check_first_miss(cache: dict[str, Any], library: str) -> None:
    """What :func:`library_cache`'s first run found and left: no library (None: the callers'
    Numba kernels), one job, of C sources, for the background process, and after it the
    library ``library`` and nothing else."""
    assert cache["miss"] is None
    assert cache["pending"] == ["CSources"]
    names = sorted(p.name for p in cache["folder"].iterdir())
    assert len(names) == 1 and names[0].startswith(library + "-"), names
    assert names[0].endswith(".so")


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


def frames_case() -> tuple[Any, Any, Any, Any]:
    """A wrap body's frame change to test the frames kernel on: (rotation, origin, points) as
    jets (50 lanes, 3 directions, seeded) and an ellipsoid with an offset, rotated frame."""
    rng = np.random.default_rng(4)
    n, k = 50, 3
    q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    rot = _jet.Jet(q, rng.normal(size=(n, 3, 3, k)))
    pos = _jet.Jet(rng.normal(size=(n, 3)), rng.normal(size=(n, 3, k)))
    x = _jet.Jet(rng.normal(size=(n, 3)), rng.normal(size=(n, 3, k)))
    obj = W.WrapEllipsoid(
        name="e",
        body="b",
        dimensions=(0.03, 0.02, 0.025),
        xyz_body_rotation=(0.3, -0.2, 1.1),
        translation=(0.01, -0.02, 0.005),
    )
    return rot, pos, x, obj
