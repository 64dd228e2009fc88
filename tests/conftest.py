"""Test configuration: where the shared reference data live, and how their absence is handled.

The reference datasets are read in place from ``../shared`` (relative to the project root). On a
user's machine without them the tests that need them are skipped with a reason; with
``MUSCLESOLVE_REQUIRE_SHARED=1`` (set by ``.ci/run``) their absence is a failure instead.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[1]
SHARED = (PROJECT_ROOT / ".." / "shared").resolve()
DATA = SHARED / "data"
REFERENCE = SHARED / "reference" / "opensim-4.6"
REQUIRE_SHARED = os.environ.get("MUSCLESOLVE_REQUIRE_SHARED", "") not in ("", "0", "false", "no")


# The model's CasADi functions are compiled to C in a background process by default
# (musclesolve.model.compiled, compile="auto"): the suite never starts one (it would outlive
# pytest; tests/test_compiled.py runs the background job itself and waits for it), and its
# caches live in a folder of the session (set below), not in ~/.cache.
os.environ["MUSCLESOLVE_BACKGROUND_COMPILE"] = "0"


@pytest.fixture(scope="session", autouse=True)
def _session_cache_dir(tmp_path_factory: pytest.TempPathFactory) -> None:
    """``MUSCLESOLVE_CACHE_DIR``: a folder of this session unless the environment names one."""
    if not os.environ.get("MUSCLESOLVE_CACHE_DIR"):
        os.environ["MUSCLESOLVE_CACHE_DIR"] = str(tmp_path_factory.mktemp("musclesolve-cache"))
    # the tape interpreter (model/tape.py), compiled as a user's first run compiles it: the
    # model-sized functions (Rajagopal's geometry and joint loading) then run on the tape in
    # every test, as they do from a user's second run on, and are compared to OpenSim's
    # references that way (no compiler: CasADi's virtual machine, as for a user)
    from musclesolve.model import tape

    tape.vm_library(True)


def shared_path(*parts: str) -> Path:
    """A path inside ../shared; skips the test (or fails it, when required) if it is missing."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        msg = (
            f"reference data {p} not found: these tests read the public datasets in ../shared "
            "(see ../shared/data/README.md)"
        )
        if REQUIRE_SHARED:
            pytest.fail(msg + " and MUSCLESOLVE_REQUIRE_SHARED=1 makes them required")
        pytest.skip(msg)
    return p


@pytest.fixture
def shared():
    """The function :func:`shared_path`, as a fixture."""
    return shared_path


# Property tests are derandomized (a fixed sequence of examples, no example database), so that a
# run is reproducible on any machine and CI judges the same examples every time. Set
# HYPOTHESIS_PROFILE=explore locally to search with fresh random examples.
from hypothesis import settings as _hypothesis_settings  # noqa: E402

_hypothesis_settings.register_profile("deterministic", derandomize=True, database=None)
_hypothesis_settings.register_profile("explore", derandomize=False)
_hypothesis_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))


@pytest.fixture(scope="session", autouse=True)
def _compiled_solver_kernels() -> None:
    """Compile the static-optimisation kernels once, in this process, before any test: on a
    fresh install Numba compiles them on first use (tens of seconds on 2 cores) and caches
    them on disk; without this, the first tests to solve — several Dask or multiprocessing
    workers at once — would each compile them within their own time limits."""
    import numpy as np

    from musclesolve.staticopt import StaticOptimizationProblem, SumSquares, _accel, solve

    if not _accel.compiled_available():
        return
    p = StaticOptimizationProblem.create(
        np.full((3, 1, 2), 0.05), np.array([[10.0], [20.0], [30.0]]), np.array([1000.0, 500.0])
    )
    solve(p, settings={"engine": "compiled"})  # solve_frames, rows_abs_max
    fp = SumSquares().build(p)
    fp.kkt_residual(np.zeros((3, 2)), np.zeros((3, 1)))  # build_rows (A), kkt_residuals
    from musclesolve.staticopt._simplex import solve_lps  # the bounds' simplex kernel

    solve_lps(
        np.ones((1, 1, 2)),
        np.ones((1, 1)),
        np.zeros((1, 2)),
        np.ones((1, 2)),
        np.eye(2),
        np.zeros(2, dtype=np.int64),
    )
