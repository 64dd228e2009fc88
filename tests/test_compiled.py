"""musclesolve.model.compiled: CasADi functions compiled to C, cached, evaluated through buffers.

Compiling needs a C compiler: those tests are skipped without gcc; everything else (the
buffer evaluation, the fallback) runs on CasADi's virtual machine.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import subprocess
import sys
import time

import casadi as ca
import numpy as np
import pytest

from musclesolve.errors import InputError, MuscleSolveWarning
from musclesolve.model import compiled

requires_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


def _fn() -> ca.Function:
    x = ca.SX.sym("x", 3)
    y = ca.SX.sym("y", 2, 2)
    dense = ca.vertcat(ca.sin(x) * x[0], ca.exp(-x[1]) + y[0, 1])
    sparse = ca.SX(3, 2)  # a sparse output: two structural nonzeros
    sparse[0, 1] = x[2] * y[1, 0]
    sparse[2, 0] = ca.sqrt(1 + x[0] ** 2)
    return ca.Function("probe", [x, y], [dense, sparse, ca.mtimes(y, ca.diag(x[0:2]))])


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MUSCLESOLVE_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(compiled, "_warned", False)
    monkeypatch.setattr(compiled, "_loaded", {})
    monkeypatch.setattr(compiled, "_pending", {})
    monkeypatch.setattr(compiled, "_handed", set())
    monkeypatch.setattr(compiled, "_announced", False)
    monkeypatch.setattr(compiled, "_atexit_registered", True)  # no compile at pytest's exit
    return tmp_path / "cache"


def _other_probe_library(cache) -> bytes:
    """The bytes of a library named like :func:`_fn`'s ("probe", the same input shapes) made
    from another function: what a stale fingerprint would find under its key."""
    x = ca.SX.sym("x", 3)
    y = ca.SX.sym("y", 2, 2)
    sparse = ca.SX(3, 2)
    sparse[0, 1] = x[2]
    sparse[2, 0] = x[0]
    other = ca.Function("probe", [x, y], [ca.vertcat(x * 2, y[0, 1]), sparse, y * 3])
    compiled.compile_function(other, directory=cache / "other")
    return next((cache / "other").glob("probe-*.so")).read_bytes()


def _inputs(nf: int = 7):
    rng = np.random.default_rng(3)
    return rng.normal(size=(nf, 3)), rng.normal(size=(nf, 2, 2))


def _reference(f, x, y):
    """Frame by frame through CasADi's own call (DM → numpy)."""
    outs = [f(x[i], y[i].T) for i in range(x.shape[0])]  # y[i].T: column-major frame data
    return [np.stack([np.asarray(o[k]) for o in outs]) for k in range(f.n_out())]


def test_evaluate_matches_casadi_call_dense_and_sparse():
    f = _fn()
    x, y = _inputs()
    got = compiled.evaluate(f, x.shape[0], x, y)
    ref = _reference(f, x, y)
    assert got[0].shape == (7, 4) and got[1].shape == (7, 3, 2) and got[2].shape == (7, 2, 2)
    # The same function, the same operations: identical values (zeros where not structural).
    np.testing.assert_array_equal(got[0], ref[0][:, :, 0])
    np.testing.assert_array_equal(got[1], ref[1])
    np.testing.assert_array_equal(got[2], ref[2])
    cache: dict = {}
    again = compiled.evaluate(f, 7, x, y, cache=cache)
    assert len(cache) == 1 and np.array_equal(again[1], got[1])
    assert compiled.evaluate(f, 0, x[:0], y[:0])[0].shape == (0, 4)
    with pytest.raises(ValueError, match="needs 7 × 4 values"):
        compiled.evaluate(f, 7, x, y[:, :, :1])


def test_evaluate_raw_gives_the_nonzeros_in_the_order_of_sparse_pattern():
    # raw outputs are the nonzeros themselves: scattered at sparse_pattern's rows and columns
    # they are the dense output, bit for bit (a dense output's pattern: column-major)
    f = _fn()
    x, y = _inputs()
    dense = compiled.evaluate(f, 7, x, y)
    raw = compiled.evaluate(f, 7, x, y, raw=(1, 2))
    assert np.array_equal(raw[0], dense[0])  # not asked for: dense as before
    for i in (1, 2):
        rows, cols = compiled.sparse_pattern(f, i)
        assert raw[i].shape == (7, f.nnz_out(i)) and rows.shape == cols.shape == (f.nnz_out(i),)
        back = np.zeros_like(dense[i])
        back[:, rows, cols] = raw[i]
        np.testing.assert_array_equal(back, dense[i])
    assert compiled.sparse_pattern(f, 1)[0].tolist() == [2, 0]  # (row 2, col 0), (row 0, col 1)
    assert compiled.sparse_pattern(f, 2)[0].tolist() == [0, 1, 0, 1]  # dense 2 × 2


def test_compile_setting_reads_the_environment(monkeypatch):
    monkeypatch.delenv("MUSCLESOLVE_COMPILE", raising=False)
    assert compiled.compile_setting() == "auto" and not compiled.compile_requested()
    monkeypatch.setenv("MUSCLESOLVE_COMPILE", "1")
    assert compiled.compile_requested() and not compiled.compile_requested(False)
    assert compiled.compile_setting("auto") == "auto"
    monkeypatch.setenv("MUSCLESOLVE_COMPILE", "no")
    assert compiled.compile_setting() is False and compiled.compile_requested(True)
    monkeypatch.setenv("MUSCLESOLVE_COMPILE", "Auto")
    assert compiled.compile_setting() == "auto"
    monkeypatch.setenv("MUSCLESOLVE_COMPILE", "sometimes")
    with pytest.raises(InputError, match="MUSCLESOLVE_COMPILE='sometimes'"):
        compiled.compile_setting()
    with pytest.raises(InputError, match="True, False or 'auto'"):
        compiled.compile_setting("yes")


def test_cache_dir_from_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("MUSCLESOLVE_CACHE_DIR", str(tmp_path / "x"))
    assert compiled.cache_dir() == tmp_path / "x"
    monkeypatch.delenv("MUSCLESOLVE_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compiled.cache_dir() == tmp_path / "xdg" / "musclesolve" / "compiled"


def test_missing_compiler_falls_back_with_one_warning(cache):
    f = _fn()
    with pytest.warns(MuscleSolveWarning, match="no C compiler found"):
        g = compiled.compile_function(f, compiler="no-such-compiler-xyz")
    assert g is f
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the second time: silent
        assert compiled.compile_function(f, compiler="no-such-compiler-xyz") is f
    with pytest.raises(compiled.CompiledFunctionError, match="no C compiler"):
        compiled.compile_function(f, compiler="no-such-compiler-xyz", fallback=False)
    assert not cache.exists()


@requires_gcc
def test_compiled_function_is_identical_and_cached(cache):
    f = _fn()
    x, y = _inputs(11)
    g = compiled.compile_function(f)
    assert g is not f and g.name() == f.name()
    libs = list(cache.glob("probe-*.so"))
    assert len(libs) == 1
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]  # no temporaries left
    ref = compiled.evaluate(f, 11, x, y)
    got = compiled.evaluate(g, 11, x, y)
    for a, b in zip(ref, got, strict=True):
        np.testing.assert_array_equal(a, b)  # -ffp-contract=off: bit-identical
    # same process: the loaded library; a new process (simulated): the disk cache, no compile
    assert compiled.compile_function(f) is g
    compiled._loaded.clear()
    mtime = libs[0].stat().st_mtime_ns
    g2 = compiled.compile_function(f)
    assert libs[0].stat().st_mtime_ns == mtime
    np.testing.assert_array_equal(compiled.evaluate(g2, 11, x, y)[0], ref[0])
    # other flags: another key
    compiled.compile_function(f, flags=["-O0"])
    assert len(list(cache.glob("probe-*.so"))) == 2


@requires_gcc
def test_compiler_error_is_reported(cache):
    with pytest.raises(compiled.CompiledFunctionError, match="failed"):
        compiled.compile_function(_fn(), flags=["-fno-such-option-xyz"], fallback=False)
    assert not list(cache.glob("*.so"))  # nothing half-written
    with pytest.warns(MuscleSolveWarning, match="virtual machine"):
        f = _fn()
        assert compiled.compile_function(f, flags=["-fno-such-option-xyz"]) is f


@requires_gcc
def test_compiled_inverse_dynamics_equals_interpreted(cache):
    # arm26 (1418 instructions) compiles in about a second; compiled C performs the same
    # operations in the same order (no fast-math, no FMA contraction): identical results.
    from musclesolve.io.osim import read_osim
    from musclesolve.model.dynamics import BodyLoad, InverseDynamics
    from tests.conftest import shared_path

    model = read_osim(shared_path("reference", "opensim-4.6", "arm26", "model.osim"))
    vm = InverseDynamics(model, compile=False)
    cc = InverseDynamics(model, compile=True)
    rng = np.random.default_rng(1)
    n = len(model.coordinates)
    q, u, a = (rng.normal(size=(9, n)) for _ in range(3))
    ld = [BodyLoad("r_ulna_radius_hand", rng.normal(size=(9, 3)), rng.normal(size=(9, 3)))]
    np.testing.assert_array_equal(
        cc.generalized_forces(q, u, a, ld), vm.generalized_forces(q, u, a, ld)
    )
    assert list(cache.glob("inverse_dynamics-*.so"))


# ---------------------------------------------------------------------------- compile="auto"
def _background(monkeypatch):
    monkeypatch.setenv("MUSCLESOLVE_BACKGROUND_COMPILE", "1")


def _run_background_jobs(jobs) -> None:
    """The background process exactly as start_background_compiles starts it, waited for."""
    code = "import sys; from musclesolve.model.compiled import _run_jobs; _run_jobs(sys.argv[1:])"
    res = subprocess.run(
        [sys.executable, "-c", code, *map(str, jobs)], capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr


@requires_gcc
def test_auto_miss_runs_interpreted_then_background_compile_gives_an_identical_library(
    cache, monkeypatch, caplog
):
    _background(monkeypatch)
    f = _fn()
    x, y = _inputs(11)
    with caplog.at_level(logging.INFO, logger="musclesolve"):
        g = compiled.maybe_compile(f, "auto")
        assert compiled.maybe_compile(_fn(), "auto") is not None  # the same key: scheduled once
    assert g is f  # a miss: the interpreted function, nothing compiled in this process
    assert len(compiled._pending) == 1
    assert [r.message for r in caplog.records].count(caplog.records[0].message) == 1
    assert "compiled to C in the background" in caplog.records[0].message
    assert not list(cache.glob("*.so"))
    jobs = compiled.start_background_compiles(start=False)
    assert len(jobs) == 1 and jobs[0].exists() and not compiled._pending
    assert not list(cache.glob("*.so"))  # (started at exit; here the test runs it)
    _run_background_jobs(jobs)
    libs = list(cache.glob("probe-*.so"))
    assert len(libs) == 1 and not jobs[0].exists()
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]  # no job, lock, temp
    # the next run (a new process, simulated): loaded from the cache, bit for bit the same
    # (compiled C performs the interpreted function's operations in the same order)
    compiled._loaded.clear()
    h = compiled.maybe_compile(_fn(), "auto")
    assert h is not f and h.name() == "probe" and not compiled._pending
    for a, b in zip(compiled.evaluate(h, 11, x, y), compiled.evaluate(f, 11, x, y), strict=True):
        np.testing.assert_array_equal(a, b)
    # compile=True finds the same library (one cache for both settings): no compile
    mtime = libs[0].stat().st_mtime_ns
    compiled._loaded.clear()
    compiled.compile_function(_fn())
    assert libs[0].stat().st_mtime_ns == mtime


@requires_gcc
@pytest.mark.parametrize("damage", ["truncated", "garbage", "another function"])
def test_auto_ignores_a_corrupt_or_stale_library_and_compiles_it_again(
    cache, monkeypatch, caplog, damage
):
    _background(monkeypatch)
    # the library compiled by the background job, never loaded by this process (a library
    # loaded here is mapped: it must not be rewritten under the process, nor reloaded)
    compiled.maybe_compile(_fn(), "auto")
    _run_background_jobs(compiled.start_background_compiles(start=False))
    lib = next(cache.glob("probe-*.so"))
    good = lib.read_bytes()
    if damage == "truncated":  # what a process killed while writing would leave, were it not
        bad = good[:2000]  # for the atomic rename
    elif damage == "garbage":
        bad = b"\x7fELF not a library"
    else:  # a library under this key made from another function (a stale fingerprint)
        bad = _other_probe_library(cache)
    lib.with_suffix(".tmp").write_bytes(bad)
    lib.with_suffix(".tmp").replace(lib)
    compiled._loaded.clear()
    with caplog.at_level(logging.INFO, logger="musclesolve"):
        f = _fn()
        assert compiled.maybe_compile(f, "auto") is f  # interpreted, not the damaged library
    assert any("ignored" in r.message and str(lib) in r.message for r in caplog.records)
    assert not lib.exists() and str(lib) in compiled._pending  # deleted, compiled again
    _run_background_jobs(compiled.start_background_compiles(start=False))
    compiled._loaded.clear()
    assert compiled.maybe_compile(_fn(), "auto") is not f and lib.exists()


@requires_gcc
def test_a_library_handed_to_the_background_is_not_handed_again_while_it_compiles(
    cache, monkeypatch
):
    """A long-lived process (a Dask worker running many trials of one model) hands each
    library once: the next trials run interpreted without serializing it again; once the
    library is there, it is loaded."""
    _background(monkeypatch)
    f = _fn()
    compiled.maybe_compile(f, "auto")
    (job,) = compiled.start_background_compiles(start=False)
    h = _fn()
    assert compiled.maybe_compile(h, "auto") is h and not compiled._pending  # interpreted
    assert compiled.start_background_compiles(start=False) == []  # nothing handed twice
    _run_background_jobs([job])
    g = compiled.maybe_compile(_fn(), "auto")
    assert g is not f and g.name() == "probe" and next(cache.glob("probe-*.so"))


def test_auto_without_a_compiler_is_interpreted_silently(cache, monkeypatch):
    _background(monkeypatch)
    monkeypatch.setenv("MUSCLESOLVE_CC", "no-such-compiler-xyz")
    f = _fn()
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert compiled.maybe_compile(f) is f  # default: "auto"
    assert not compiled._pending and compiled.start_background_compiles() == []
    assert not cache.exists()


@requires_gcc
def test_auto_with_background_off_or_cache_off_schedules_nothing(cache, monkeypatch):
    f = _fn()
    monkeypatch.setenv("MUSCLESOLVE_BACKGROUND_COMPILE", "0")  # (as the suite sets it)
    assert compiled.maybe_compile(f, "auto") is f and not compiled._pending
    _background(monkeypatch)
    monkeypatch.setenv("MUSCLESOLVE_CACHE", "0")
    assert compiled.maybe_compile(f, "auto") is f and not compiled._pending
    compiled.compile_function(f)  # a library in the cache, but the cache is off
    assert compiled.maybe_compile(f, "auto") is f
    assert compiled.maybe_compile(f, False) is f


@requires_gcc
def test_background_job_skips_a_library_another_process_is_compiling(cache, monkeypatch):
    _background(monkeypatch)
    compiled.maybe_compile(_fn(), "auto")
    (job,) = compiled.start_background_compiles(start=False)
    target = cache / job.name[1:].removesuffix(".job")
    with compiled._build_lock(target, blocking=False) as mine:
        assert mine
        with compiled._build_lock(target, blocking=False) as theirs:
            assert not theirs  # the lock is held: a second compile of it would wait/skip
        _run_background_jobs([job])
        assert not target.exists()  # skipped: the lock's holder compiles it
    assert not job.exists()


def test_model_fingerprint_is_the_model_content_and_the_options(shared):
    from musclesolve.io.osim import read_osim

    path = shared("reference", "opensim-4.6", "arm26", "model.osim")
    a, b = read_osim(path), read_osim(path)
    fa = compiled.model_fingerprint(a, "InverseDynamics", "simbody")
    assert fa is not None and len(fa) == 64
    assert compiled.model_fingerprint(b, "InverseDynamics", "simbody") == fa  # re-read
    moved = dataclasses.replace(a, source="/elsewhere/model.osim")  # a copy of the file
    assert compiled.model_fingerprint(moved, "InverseDynamics", "simbody") == fa
    assert compiled.model_fingerprint(a, "InverseDynamics", "exact") != fa
    c = dataclasses.replace(a, gravity=np.array([0.0, -9.81, 0.01]))
    assert compiled.model_fingerprint(c, "InverseDynamics", "simbody") != fa
    assert compiled.model_fingerprint(lambda: 0) is None  # not picklable: no fingerprint


def test_the_source_digest_covers_every_module_that_builds_a_cached_function():
    # The key hashes only FUNCTION_SOURCES (an edit of the trial layer must not recompile every
    # model): every entry must exist, and every module that hands a function to the cache with
    # a fingerprint (maybe_compile(..., fingerprint=...)) or builds CasADi graphs must be in it
    # — else an edit of how a function is built would load a stale library.
    import re
    from pathlib import Path

    root = Path(compiled.__file__).resolve().parents[1]
    covered: set[Path] = set()
    for rel in compiled.FUNCTION_SOURCES:
        p = root / rel
        assert p.exists(), rel
        covered.update(p.rglob("*.py") if p.is_dir() else [p])
    builders = [
        p
        for p in root.rglob("*.py")
        if re.search(r"fingerprint=|^\s*import casadi", p.read_text(), flags=re.M)
    ]
    assert builders, "found no module that builds functions: the scan is wrong"
    # the CasADi NLP backend of the solvers builds its problems per solve, never cached
    uncovered = {str(p.relative_to(root)) for p in builders if p not in covered}
    assert uncovered == {"staticopt/backends/casadi_.py"}
    d = compiled._package_source_digest()
    assert len(d) == 64 and d == compiled._package_source_digest()


@requires_gcc
def test_auto_inverse_dynamics_hit_equals_interpreted(cache, monkeypatch):
    # arm26 (1418 instructions): the first InverseDynamics is interpreted and schedules its
    # compile; after the background job, a new one loads it, keyed by the model's content
    # (no serialize of the graph), with results identical to the interpreted ones.
    from musclesolve.io.osim import read_osim
    from musclesolve.model.dynamics import BodyLoad, InverseDynamics
    from tests.conftest import shared_path

    _background(monkeypatch)
    path = shared_path("reference", "opensim-4.6", "arm26", "model.osim")
    vm = InverseDynamics(read_osim(path), compile=False)
    rng = np.random.default_rng(1)
    n = vm.n
    q, u, a = (rng.normal(size=(9, n)) for _ in range(3))
    ld = [BodyLoad("r_ulna_radius_hand", rng.normal(size=(9, 3)), rng.normal(size=(9, 3)))]
    first = InverseDynamics(read_osim(path), compile="auto")
    first.generalized_forces(q, u, a, ld)  # interpreted; the compile of what it used scheduled
    assert first.function is first._sx_function
    _run_background_jobs(compiled.start_background_compiles(start=False))
    compiled._loaded.clear()
    hit = InverseDynamics(read_osim(path))  # default: "auto"
    got = hit.generalized_forces(q, u, a, ld)
    # every function from the cache: no symbolic graph built (not even the body transforms)
    assert hit._sx is None and hit.kin._shared is None and not compiled._pending
    assert hit.function.class_name() != "SXFunction"
    np.testing.assert_array_equal(got, vm.generalized_forces(q, u, a, ld))


@requires_gcc
def test_start_background_compiles_detaches_a_process_that_leaves_a_library(cache, monkeypatch):
    # The real start (a detached process, not waited for); the test waits for its job file to
    # go (the process's last act) so that nothing it started outlives it.
    _background(monkeypatch)
    compiled.maybe_compile(_fn(), "auto")
    (job,) = compiled.start_background_compiles()
    deadline = time.monotonic() + 120.0  # a compile of this 3-input function takes < 1 s
    while job.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not job.exists(), (cache / "background-compile.log").read_text()
    (lib,) = cache.glob("probe-*.so")
    assert "compiled " + str(lib) in (cache / "background-compile.log").read_text()
    compiled._loaded.clear()
    assert compiled.maybe_compile(_fn(), "auto").name() == "probe" and not compiled._pending


@requires_gcc
def test_background_compile_log_is_started_afresh_when_large(cache, monkeypatch):
    """The log of the background compiles is appended to by every one of them; past
    LOG_MAX_BYTES it is started afresh, so the cache does not grow without bound."""
    _background(monkeypatch)
    started = []
    monkeypatch.setattr(compiled.subprocess, "Popen", lambda *a, **k: started.append(a))
    cache.mkdir(parents=True, exist_ok=True)
    log = cache / "background-compile.log"
    for size, kept in ((10, True), (compiled.LOG_MAX_BYTES + 1, False)):
        log.write_bytes(b"x" * size)
        compiled._handed.clear()  # each round a new process (one hands a library once)
        compiled.maybe_compile(_fn(), "auto")
        (job,) = compiled.start_background_compiles()
        job.unlink()
        assert log.exists() and (log.stat().st_size == size) is kept
    assert len(started) == 2


@requires_gcc
def test_auto_path_geometry_hit_equals_interpreted(cache, monkeypatch):
    # arm26's paths wrap over ellipsoids and cylinders: the CasADi parts (straight segments,
    # wrap-object inputs and their Jacobian) come from the cache, the wrapping stays numeric;
    # lengths, speeds and moment arms identical to the interpreted functions'.
    from musclesolve.io.osim import read_osim
    from musclesolve.model.paths import PathGeometry
    from tests.conftest import shared_path

    _background(monkeypatch)
    # -O0: the same operations in the same order (bit-identical too), compiled several times
    # faster than -O1 (20 s instead of 166 s for this test, measured at load 4)
    monkeypatch.setenv("MUSCLESOLVE_CFLAGS", "-O0")
    path = shared_path("reference", "opensim-4.6", "arm26", "model.osim")
    model = read_osim(path)
    rng = np.random.default_rng(2)
    n = len(model.coordinates)
    q = model.default_q() + 0.3 * rng.normal(size=(13, n))
    u = rng.normal(size=(13, n))
    first = PathGeometry(read_osim(path), compile="auto")
    first.evaluate(q, u)  # built on first use, interpreted, their compiles scheduled
    names = sorted(k.rsplit("-", 1)[0].rsplit("/", 1)[-1] for k in compiled._pending)
    assert "mtu_geometry" in names and "wrap_inputs" in names
    _run_background_jobs(compiled.start_background_compiles(start=False))
    compiled._loaded.clear()
    hit = PathGeometry(model)  # default: "auto"
    vm = PathGeometry(model, compile=False)
    got = hit.evaluate(q, u)
    # from the cache without the symbolic graph (the paths' nor the body transforms')
    assert hit._expr_cache is None and hit.kinematics._shared is None
    assert hit.geometry_function.class_name() != "SXFunction" and not compiled._pending
    for a, b in zip(got, vm.evaluate(q, u), strict=True):
        np.testing.assert_array_equal(a, b)


@requires_gcc
def test_a_described_library_is_loaded_without_its_function(cache, monkeypatch):
    # The background job checks the library against its function and writes its description;
    # the next run loads it from the function's name and fingerprint alone (no function
    # built), and its outputs are bit for bit the function's.
    _background(monkeypatch)
    f = _fn()
    assert compiled.cached_library("probe", "auto", "fp") is None  # empty cache
    assert compiled.maybe_compile(f, "auto", fingerprint="fp") is f
    assert compiled.cached_library("probe", "auto", "fp") is None  # scheduled, not compiled
    _run_background_jobs(compiled.start_background_compiles(start=False))
    (lib,) = cache.glob("probe-*.so")
    desc = lib.with_suffix(".json")
    meta = json.loads(desc.read_text())
    assert meta["function"] == "probe" and meta["library_bytes"] == lib.stat().st_size
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]  # no temporaries left
    compiled._loaded.clear()
    g = compiled.cached_library("probe", "auto", "fp")
    assert g is not None and g.class_name() != "SXFunction"
    x, y = _inputs(11)
    for a, b in zip(compiled.evaluate(g, 11, x, y), compiled.evaluate(f, 11, x, y), strict=True):
        np.testing.assert_array_equal(a, b)
    assert compiled.maybe_compile(_fn(), "auto", fingerprint="fp") is g  # one library
    assert compiled.cached_library("probe", True, "fp") is g
    assert compiled.cached_library("probe", "auto", "another") is None  # another fingerprint
    assert compiled.cached_library("probe", False, "fp") is None
    assert compiled.cached_library("probe", "auto", None) is None
    # a description cut short or unreadable: not used (the library is kept), and the
    # caller's function checks the library and describes it again
    desc.write_text('{"function": "pro')
    compiled._loaded.clear()
    assert compiled.cached_library("probe", "auto", "fp") is None and lib.exists()
    assert compiled.maybe_compile(_fn(), "auto", fingerprint="fp").class_name() != "SXFunction"
    assert json.loads(desc.read_text()) == meta
    monkeypatch.setenv("MUSCLESOLVE_CACHE", "0")
    compiled._loaded.clear()
    assert compiled.cached_library("probe", "auto", "fp") is None


@requires_gcc
@pytest.mark.parametrize("damage", ["truncated", "garbage", "another function", "other values"])
def test_a_damaged_described_library_is_ignored_and_compiled_again(
    cache, monkeypatch, caplog, damage
):
    # The checks of a library loaded without its function are those made against it: a
    # library cut short, not loadable, made from another function (a stale key: other
    # outputs at the probe point), or one whose description says other outputs.
    _background(monkeypatch)
    compiled.maybe_compile(_fn(), "auto", fingerprint="fp")
    _run_background_jobs(compiled.start_background_compiles(start=False))
    lib = next(cache.glob("probe-*.so"))
    desc = lib.with_suffix(".json")
    meta = json.loads(desc.read_text())
    good = lib.read_bytes()
    if damage == "other values":
        meta["probe"][0][0] += 1e-6
        bad = good
    elif damage == "truncated":
        bad = good[:2000]
    elif damage == "garbage":
        bad = b"\x7fELF not a library"
    else:
        bad = _other_probe_library(cache)
    lib.with_suffix(".tmp").write_bytes(bad)
    lib.with_suffix(".tmp").replace(lib)
    meta["library_bytes"] = len(bad)  # (a damage of the same size: the checks are reached)
    desc.write_text(json.dumps(meta))
    compiled._loaded.clear()
    with caplog.at_level(logging.INFO, logger="musclesolve"):
        assert compiled.cached_library("probe", "auto", "fp") is None
    assert any("ignored" in r.message and str(lib) in r.message for r in caplog.records)
    assert not lib.exists() and not desc.exists()  # deleted, with its description
    f = _fn()  # the caller builds the function: interpreted, compiled again
    assert compiled.maybe_compile(f, "auto", fingerprint="fp") is f
    assert str(lib) in compiled._pending
    _run_background_jobs(compiled.start_background_compiles(start=False))
    compiled._loaded.clear()
    g = compiled.cached_library("probe", "auto", "fp")
    assert g is not None and g.class_name() != "SXFunction"


def test_leftovers_of_a_killed_compile_are_removed_when_stale(cache):
    cache.mkdir(parents=True)
    old = [cache / ".probe-abc.so.job", cache / ".probe-abc-x1y2.so", cache / ".probe-abc.so.lock"]
    fresh = cache / ".probe-def.so.job"  # another run's job, just written: kept
    lib = cache / "probe-abc.so"  # a library is never stale
    for p in (*old, fresh, lib):
        p.write_bytes(b"x")
    past = time.time() - compiled.STALE_AFTER_S - 60
    for p in (*old, lib):
        os.utime(p, (past, past))
    compiled._remove_stale(cache)
    assert not any(p.exists() for p in old) and fresh.exists() and lib.exists()


def test_cache_files_unused_for_months_are_removed_and_a_use_keeps_them(cache):
    """Libraries, descriptions, tapes and remembered checks not used for UNUSED_AFTER_S (new
    package versions and model edits make new keys) go when a background compile starts;
    loading one marks it used; other files of the folder are never touched."""
    cache.mkdir(parents=True)
    names = ("probe-a.so", "probe-a.json", "geo-b.tape.npz", "check-c.check", "notes.txt")
    files = {n: cache / n for n in names}
    for p in files.values():
        p.write_bytes(b"x")
    long_ago = time.time() - compiled.UNUSED_AFTER_S - 60
    for p in files.values():
        os.utime(p, (long_ago, long_ago))
    compiled._used(files["probe-a.so"])  # loaded today
    compiled._remove_stale(cache)
    assert {n for n, p in files.items() if p.exists()} == {"probe-a.so", "notes.txt"}
    # a use less than a day after the last one is not written again
    before = files["probe-a.so"].stat().st_mtime
    compiled._used(files["probe-a.so"])
    assert files["probe-a.so"].stat().st_mtime == before


def test_a_library_loaded_from_the_cache_is_marked_used(cache):
    g = compiled.compile_function(_fn(), fingerprint="used")
    assert g.class_name() != "SXFunction"
    (lib,) = cache.glob("probe-*.so")
    desc = compiled._description_path(lib)
    long_ago = time.time() - compiled.UNUSED_AFTER_S - 60
    for p in (lib, desc):
        os.utime(p, (long_ago, long_ago))
    compiled._loaded.clear()
    assert compiled.cached_library("probe", "auto", "used") is not None
    assert all(time.time() - p.stat().st_mtime < 60 for p in (lib, desc))


# ---------------------------------------------------------------------------- C libraries
_C_SOURCE = "double twice(double x) { return 2.0 * x; }\n"


def _c_file(tmp_path):
    src = tmp_path / "twice.c"
    src.write_text(_C_SOURCE)
    return src


@pytest.fixture
def c_cache(cache, monkeypatch):
    monkeypatch.setattr(compiled, "_loaded_c", {})
    return cache


@requires_gcc
def test_c_library_compiles_loads_and_is_keyed_by_its_source(c_cache, tmp_path, monkeypatch):
    """compile=True compiles the C file into the cache and loads it with ctypes; "auto" finds
    it; another text is another library; False is None (the caller's fallback)."""
    import ctypes

    src = _c_file(tmp_path)
    lib = compiled.c_library("twice", [src], ["twice"], True)
    assert lib is not None
    lib.twice.restype, lib.twice.argtypes = ctypes.c_double, (ctypes.c_double,)
    assert lib.twice(1.25) == 2.5
    (so,) = c_cache.glob("twice-*.so")
    monkeypatch.setattr(compiled, "_loaded_c", {})
    assert compiled.c_library("twice", [src], ["twice"], "auto") is not None  # a hit
    assert compiled.c_library("twice", [src], ["twice"], False) is None
    src.write_text(_C_SOURCE.replace("2.0", "3.0"))
    assert compiled.c_library("twice", [src], ["twice"], "auto") is None  # a miss
    assert not compiled._pending  # (the background is off in the tests)
    assert list(c_cache.glob("twice-*.so")) == [so]
    # a host-specific flag puts the CPU into the key: another library
    src.write_text(_C_SOURCE)
    assert compiled.c_library("twice", [src], ["twice"], True, flags=["-O1", "-march=native"])
    assert len(list(c_cache.glob("twice-*.so"))) == 2


@requires_gcc
@pytest.mark.parametrize("damage", ["truncated", "missing symbol"])
def test_c_library_ignores_a_damaged_library_and_compiles_it_again(
    c_cache, tmp_path, monkeypatch, caplog, damage
):
    """A library cut short, or without a symbol the caller needs, is said at INFO, deleted,
    and handed to the background compile again; the caller gets None (its fallback)."""
    _background(monkeypatch)
    src = _c_file(tmp_path)
    # compiled by the background job, never loaded by this process (a library loaded here is
    # mapped: rewriting it under the process would kill it)
    assert compiled.c_library("twice", [src], ["twice"], "auto") is None
    _run_background_jobs(compiled.start_background_compiles(start=False))
    monkeypatch.setattr(compiled, "_handed", set())
    (so,) = c_cache.glob("twice-*.so")
    symbols = ["twice"]
    if damage == "truncated":
        so.write_bytes(so.read_bytes()[:2000])
    else:
        symbols = ["twice", "thrice"]
    with caplog.at_level(logging.INFO, logger="musclesolve"):
        assert compiled.c_library("twice", [src], symbols, "auto") is None
    assert "ignored" in caplog.text and not so.exists()
    assert [type(job[0]) for job in compiled._pending.values()] == [compiled.CSources]
    if damage == "truncated":  # the background job compiles it again
        _run_background_jobs(compiled.start_background_compiles(start=False))
        assert so.exists()
        assert compiled.c_library("twice", [src], symbols, "auto") is not None


def test_remembered_check_runs_once_per_key_across_processes(tmp_path, monkeypatch):
    monkeypatch.setenv("MUSCLESOLVE_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("MUSCLESOLVE_CACHE", raising=False)
    calls: list[str] = []

    def check(answer: bool, tag: str):
        return lambda: calls.append(tag) or answer

    assert compiled.remembered_check("c", ("lib-a", "numpy-1"), check(True, "a")) is True
    # another process (the file is all there is between them): not run again
    assert compiled.remembered_check("c", ("lib-a", "numpy-1"), check(False, "a2")) is True
    assert compiled.remembered_check("c", ("lib-a", "numpy-2"), check(False, "b")) is False
    assert compiled.remembered_check("c", ("lib-a", "numpy-2"), check(True, "b2")) is False
    assert calls == ["a", "b"]
    (f,) = [p for p in tmp_path.glob("c-*.check") if p.read_text() == "1"]
    f.write_text("garbage")  # not an answer: checked again
    assert compiled.remembered_check("c", ("lib-a", "numpy-1"), check(True, "a3")) is True
    monkeypatch.setenv("MUSCLESOLVE_CACHE", "0")  # no cache: every time
    compiled.remembered_check("c", ("lib-a", "numpy-1"), check(True, "a4"))
    assert calls == ["a", "b", "a3", "a4"]
