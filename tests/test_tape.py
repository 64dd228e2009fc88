"""The tape interpreter (musclesolve.model.tape): CasADi SX functions run over frames, W at a
time, by a small C interpreter, and its place in the compiled-function cache.

Every operation is the one CasADi's virtual machine performs, in the same order, on doubles, so
the interpreter's outputs must equal CasADi's bit for bit (``np.array_equal``, NaN where CasADi
gives NaN): no tolerance. The model-sized functions of the reference models run on the tape in
the rest of the suite (tests/conftest.py compiles the interpreter), where their results are
compared with OpenSim's.
"""

from __future__ import annotations

import logging

import casadi as ca
import numpy as np
import pytest

from musclesolve.model import compiled
from musclesolve.model import tape as T


@pytest.fixture(scope="module")
def lib():
    lib = T.vm_library(True)
    if lib is None:
        pytest.skip("no C compiler: the tape interpreter cannot be built")
    return lib


def _every_operation() -> ca.Function:
    """An SX function using every operation the interpreter has, on guarded arguments."""
    x, y = ca.SX.sym("x", 3), ca.SX.sym("y", 2)
    a, b, c = x[0], x[1], x[2]
    p, q = y[0], y[1]
    s = ca.tanh(a)  # in (-1, 1)
    pos = 1.5 + ca.sin(b) ** 2  # > 0
    outs = [
        a + b, a - b, a * b, a / pos, -a, a * a, 2 * a, 1 / pos, ca.sqrt(pos), ca.fabs(a),
        ca.sin(a), ca.cos(a), ca.tan(s), ca.asin(s), ca.acos(s), ca.atan(a), ca.atan2(a, b),
        ca.exp(s), ca.log(pos), pos**a, pos**2.5, a < b, a <= b, a == b, ca.ne(a, b),
        ca.logic_and(a > 0, b > 0), ca.logic_or(a > 0, b > 0), ca.logic_not(a > 0),
        ca.if_else(c > 0, a * b, 0), ca.fmin(a, b), ca.fmax(a, b), ca.floor(a), ca.ceil(a),
        ca.sign(a), ca.tanh(b), ca.sinh(s), ca.cosh(s), ca.fmod(a, pos), ca.copysign(a, b),
        ca.hypot(a, b), ca.erf(a), ca.log1p(pos), ca.expm1(s), p * q + c,
    ]  # fmt: skip
    return ca.Function("every_op", [x, y], [ca.vertcat(*outs[:20]), ca.vertcat(*outs[20:])])


def _casadi(f: ca.Function, inputs: list[np.ndarray]) -> list[np.ndarray]:
    n = inputs[0].shape[0]
    res = f.map(n)(*[x.T for x in inputs])
    res = res if isinstance(res, tuple | list) else [res]
    return [np.asarray(r).T.reshape(n, -1) for r in res]


def test_the_table_of_operations_is_the_interpreters(lib):
    assert lib.tape_n_ops() == len(T.OPS)


def test_every_operation_equals_casadis_bit_for_bit_over_every_lane_count(lib):
    f = _every_operation()
    t = T.tape_of(f)
    used = {T.OPS[k] for k in np.unique(t.op)}
    # everything but ASSIGN (CasADi emits it only for outputs that repeat an input)
    assert used >= set(T.OPS) - {"ASSIGN"}, set(T.OPS) - used
    rng = np.random.default_rng(7)
    # every interpreter (8, 12, ..., 40 lanes: T.lanes_for), with partial last blocks (5, 9,
    # 33, 41, 70, 83) and several blocks (41 and more)
    counts = (1, 5, 8, 9, 12, 13, 17, 21, 25, 29, 33, 37, 40, 41, 70, 72, 83)
    assert {T.lanes_for(n) for n in counts} == set(T.LANES)
    for n in counts:
        x = rng.normal(size=(n, 3)) * 2.0
        x[::4, 1] = x[::4, 0]  # equal arguments for the comparisons
        x[1::5, 2] = 0.0  # if_else's condition false
        y = rng.normal(size=(n, 2))
        ours = T.run(lib, t, n, [np.ascontiguousarray(x), np.ascontiguousarray(y)])
        for mine, ref in zip(ours, _casadi(f, [x, y]), strict=True):
            assert np.array_equal(mine, ref, equal_nan=True), n


def test_a_call_takes_the_fewest_blocks_of_the_fewest_lanes():
    # each block reads the whole tape (its dispatch is most of the time): as few blocks of at
    # most 40 lanes as cover the frames, each as narrow as covers them in that many
    assert [T.lanes_for(n) for n in (0, 1, 8, 9, 36, 40, 41, 72, 80, 81, 151)] == [
        8, 8, 8, 12, 36, 40, 24, 36, 40, 28, 40,
    ]  # fmt: skip
    for n in range(1, 400):
        w = T.lanes_for(n)
        blocks = -(-n // w)
        assert blocks == -(-n // T.LANES[-1]), n  # the fewest blocks
        assert w == T.LANES[0] or (w - 4) * blocks < n, n  # no narrower one covers them


def test_nan_and_infinity_propagate_as_in_casadi(lib):
    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [ca.vertcat(x[0] * x[1], ca.if_else(x[0], x[1], 0), x[0] < x[1])])
    t = T.tape_of(f)
    v = np.array([[np.nan, 1.0], [np.inf, 0.0], [0.0, np.inf], [-np.inf, np.nan]])
    (mine,) = T.run(lib, t, 4, [v])
    (ref,) = _casadi(f, [v])
    assert np.array_equal(mine, ref, equal_nan=True)


def test_a_function_with_an_operation_the_interpreter_lacks_is_refused():
    x = ca.SX.sym("x")
    with pytest.raises(T.TapeError, match="ERFINV"):
        T.tape_of(ca.Function("f", [x], [ca.erfinv(x)]))
    with pytest.raises(T.TapeError, match="not an SX function"):
        T.tape_of(ca.Function("g", [ca.MX.sym("y")], [ca.MX.sym("y") * 0 + 1]))


def test_tape_arrays_round_trip_and_bad_records_are_refused():
    t = T.tape_of(_every_operation())
    back = T.Tape.from_arrays(t.to_arrays())
    for k in ("op", "a", "b", "o", "constant"):
        assert np.array_equal(getattr(back, k), getattr(t, k))
    assert (back.names_in, back.sparsity_out, back.work_size) == (
        t.names_in,
        t.sparsity_out,
        t.work_size,
    )
    arrays = t.to_arrays()
    arrays["o"] = arrays["o"].copy()
    arrays["o"][3] = t.work_size  # a register past the work vector
    with pytest.raises(T.TapeError, match="out of range"):
        T.Tape.from_arrays(arrays)
    with pytest.raises(T.TapeError, match="not a tape"):
        T.Tape.from_arrays({"op": arrays["op"]})


def test_the_tape_function_is_a_casadi_function(lib):
    f = _every_operation()
    g = T.TapeFunction(T.tape_of(f), lib)
    x, y = [0.3, -1.2, 0.7], [0.5, 2.0]
    for mine, ref in zip(g(x, y), f(x, y), strict=True):
        assert np.array_equal(np.asarray(mine), np.asarray(ref))
    assert [g.name_in(i) for i in range(2)] == [f.name_in(i) for i in range(2)]
    assert g.sparsity_out(1) == f.sparsity_out(1)


@pytest.fixture(scope="module")
def vm_folder(tmp_path_factory):
    """A compiled-function cache holding only the interpreter (compiled once for the module)."""
    folder = tmp_path_factory.mktemp("tape-cache")
    mp = pytest.MonkeyPatch()
    mp.setenv("MUSCLESOLVE_CACHE_DIR", str(folder))
    if T.vm_library(True) is None:
        pytest.skip("no C compiler: the tape interpreter cannot be built")
    mp.undo()
    return folder


@pytest.fixture
def cache(vm_folder, monkeypatch):
    """That cache without tapes or libraries of functions, and the tape for every SX function
    (any size)."""
    for p in vm_folder.iterdir():
        if not p.name.startswith(T.VM_LIBRARY):
            p.unlink()
    monkeypatch.setenv("MUSCLESOLVE_CACHE_DIR", str(vm_folder))
    monkeypatch.delenv("MUSCLESOLVE_TAPE", raising=False)
    monkeypatch.setattr(T, "MIN_INSTRUCTIONS", 0)
    monkeypatch.setattr(compiled, "_loaded", {})
    monkeypatch.setattr(compiled, "_pending", {})
    return vm_folder


def _sample_function() -> ca.Function:
    q = ca.SX.sym("q", 4)
    return ca.Function(
        "sample",
        [q],
        [ca.vertcat(ca.sin(q[0]) * q[1], ca.sqrt(q[2] ** 2 + q[3] ** 2))],
        ["q"],
        ["y"],
    )


def test_auto_puts_a_large_function_on_the_tape_and_the_next_run_loads_it_without_it(cache):
    f = _sample_function()
    fp = "fingerprint-of-sample"
    assert compiled.cached_library("sample", "auto", fp) is None  # nothing cached yet
    g = compiled.cached_function(f, fingerprint=fp)
    assert isinstance(g, T.TapeFunction)
    assert not compiled._pending  # no compile handed to the background
    (saved,) = cache.glob("sample-*.tape.npz")
    q = np.random.default_rng(3).normal(size=(50, 4))
    (ref,) = compiled.evaluate(f, 50, q)
    (mine,) = compiled.evaluate(g, 50, q)
    assert np.array_equal(mine, ref)
    compiled._loaded.clear()  # a new process: loaded from the file, without building f
    h = compiled.cached_library("sample", "auto", fp)
    assert isinstance(h, T.TapeFunction) and h is not g
    assert np.array_equal(compiled.evaluate(h, 50, q)[0], ref)
    assert compiled.cached_library("sample", "auto", "another-fingerprint") is None
    assert saved.exists()


def test_a_damaged_tape_file_is_said_deleted_and_made_again(cache, caplog):
    f = _sample_function()
    fp = "fingerprint-of-sample"
    compiled.cached_function(f, fingerprint=fp)
    (saved,) = cache.glob("sample-*.tape.npz")
    saved.write_bytes(saved.read_bytes()[:200])  # cut short
    compiled._loaded.clear()
    with caplog.at_level(logging.INFO, logger="musclesolve"):
        assert compiled.cached_library("sample", "auto", fp) is None
    assert "ignored" in caplog.text and not saved.exists()
    g = compiled.cached_function(f, fingerprint=fp)
    assert isinstance(g, T.TapeFunction) and saved.exists()


def test_a_tape_file_of_another_function_fails_its_probe(cache, caplog):
    f = _sample_function()
    q = ca.SX.sym("q", 4)
    other = ca.Function("sample", [q], [ca.vertcat(ca.cos(q[0]) * q[1], q[2] + q[3])], ["q"], ["y"])
    compiled.cached_function(other, fingerprint="fp")
    (saved,) = cache.glob("sample-*.tape.npz")
    # the other function's tape with the description of f (a stale key): the probe disagrees
    with np.load(saved) as d:
        arrays = {k: d[k] for k in d.files}
    import json

    arrays["description"] = np.frombuffer(json.dumps(compiled._describe(f)).encode(), np.uint8)
    with open(saved, "wb") as fh:
        np.savez(fh, **arrays)
    compiled._loaded.clear()
    with caplog.at_level(logging.INFO, logger="musclesolve"):
        assert compiled.cached_library("sample", "auto", "fp") is None
    assert "differs at the probe point" in caplog.text


def test_small_functions_are_still_compiled_and_tape_off_compiles_large_ones(cache, monkeypatch):
    f = _sample_function()
    monkeypatch.setenv("MUSCLESOLVE_BACKGROUND_COMPILE", "1")
    monkeypatch.setattr(compiled, "_handed", set())
    monkeypatch.setattr(compiled, "_atexit_registered", True)  # (no compile at pytest's exit)
    monkeypatch.setattr(T, "MIN_INSTRUCTIONS", 10_000)
    assert compiled.cached_function(f, fingerprint="a") is f  # a miss: compiled in the background
    assert len(compiled._pending) == 1
    monkeypatch.setattr(T, "MIN_INSTRUCTIONS", 0)
    monkeypatch.setenv("MUSCLESOLVE_TAPE", "0")
    assert compiled.cached_function(f, fingerprint="b") is f
    assert len(compiled._pending) == 2 and not list(cache.glob("*.tape.npz"))


def test_compile_true_takes_the_tape_for_a_large_function_and_false_never(cache):
    f = _sample_function()
    g = compiled.compile_function(f, fingerprint="now")
    assert isinstance(g, T.TapeFunction)
    assert not list(cache.glob("sample-*.so"))  # nothing compiled but the interpreter
    assert compiled.maybe_compile(f, False, fingerprint="now") is f
    assert compiled.cached_library("sample", False, "now") is None  # (the tape is there)
