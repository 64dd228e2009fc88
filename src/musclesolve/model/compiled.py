"""CasADi functions compiled to C and cached on disk.

CasADi evaluates an SX function in its virtual machine, one instruction at a time (about
10 ns per instruction). The same function written out as C by CasADi's code generator
(``casadi.CodeGenerator``) and compiled with a C compiler runs 5–15× faster, with the same
operations in the same order, hence the same results (no ``-ffast-math``; floating-point
contraction off).

Compiling a model-sized function takes seconds to minutes, so the shared library is cached:

    <cache>/<function name>-<key>.so

with ``<cache>`` = ``$MUSCLESOLVE_CACHE_DIR`` or ``~/.cache/musclesolve/compiled``. The key is
a digest of what the function is made from: the caller's *fingerprint* of it when it gives one
(a digest of the model's content and of every option that shapes the function, see
:func:`model_fingerprint`; computing it costs milliseconds) with the package's sources that
build functions (:data:`FUNCTION_SOURCES`) and the numpy version, or else ``f.serialize()`` (as
long to compute as building the function), plus the CasADi version, the compiler and the flags.
Writes are atomic (a temporary file in the same folder, then a rename) and a compile holds a
lock file (``fcntl.flock``), so two processes do not compile the same function at once and none
ever reads a half-written library. A library that is cut short, fails to load, or whose outputs
differ from the function's at a probe point (:func:`_agrees`) is ignored (said at INFO),
deleted and compiled again. A library found to agree with its function gets a description
beside it (``<function name>-<key>.json``: input/output names and sparsity, the outputs at the
probe point, the library's size), so that a caller with a fingerprint loads it on the next runs
without building the function's symbolic graph at all (:func:`cached_library`; the library is
checked against the description as it would be against the function). The classes that build
the model's functions (:class:`~musclesolve.model.skeleton.Kinematics`,
:class:`~musclesolve.model.paths.PathGeometry`,
:class:`~musclesolve.model.dynamics.InverseDynamics`) build their symbolic graphs only on a
miss or when a caller asks for a symbolic form.

Three settings (``compile=`` where a class offers it, ``[model] compile`` in a setup, or
``MUSCLESOLVE_COMPILE`` in the environment, see :func:`compile_setting`):

- ``"auto"`` (the default): a function whose library is in the cache is loaded from it
  (``casadi.external``, milliseconds); one whose library is not is evaluated by CasADi's
  virtual machine this time, and compiled for the next runs by one detached background
  process started when this process exits (:func:`start_background_compiles`; ``nice`` 19,
  never waited for). Said once per process at INFO. Without a C compiler: the virtual machine,
  silently (said at DEBUG). ``MUSCLESOLVE_BACKGROUND_COMPILE=0`` keeps the cache lookups but
  starts no compile (the test suite sets it).
- ``True``: compile now (waiting for it) when the cache does not have the library. Without a
  working compiler the interpreted function is used, with one
  :class:`~musclesolve.errors.MuscleSolveWarning` per process (or a
  :class:`~musclesolve.errors.MuscleSolveError` with ``fallback=False``).
- ``False``: CasADi's virtual machine, no cache.

Model-sized functions (:data:`musclesolve.model.tape.MIN_INSTRUCTIONS` CasADi instructions or
more: Rajagopal's geometry and joint-loading functions) are not compiled: they run on the tape
interpreter (:mod:`musclesolve.model.tape`; the geometry 4.4× faster than compiled, with the
same results, and no compile of minutes), their tapes kept in the cache
(``<function name>-<key>.tape.npz``) and loaded as libraries are; only the interpreter itself
is compiled (once, by :func:`c_library`).

The same cache holds C kernels written by hand or generated (:func:`c_library`: the
cylinder's wrapping kernels, :mod:`musclesolve.model.wrapping._native`), keyed by their
source text, compiled with the same compiler, flags, lock and background process, and loaded
with ``ctypes``.

``MUSCLESOLVE_CACHE=0`` turns the cache off (``"auto"`` is then ``False``). Environment:
``MUSCLESOLVE_CC`` (compiler, default ``$CC`` or ``gcc``), ``MUSCLESOLVE_CFLAGS``
(optimisation flags, default ``-O1``).

This module writes its own files although it is outside :mod:`musclesolve.io`: the cache is a
cache of compiled code, not a data file (``tests/test_layout.py`` lists it as the exception).
"""

from __future__ import annotations

import atexit
import ctypes
import dataclasses
import hashlib
import io
import json
import logging
import os
import pickle
import shutil
import struct
import subprocess
import sys
import tempfile
import threading
import warnings
import weakref
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

import casadi as ca
import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError, MuscleSolveError, MuscleSolveWarning
from musclesolve.model import tape as _tape

__all__ = [
    "CompileSetting",
    "CompiledFunctionError",
    "c_library",
    "cache_dir",
    "cached_function",
    "cached_library",
    "compile_function",
    "compile_requested",
    "compile_setting",
    "compiler_available",
    "evaluate",
    "mapped",
    "maybe_compile",
    "model_fingerprint",
    "remembered_check",
    "start_background_compiles",
]

log = logging.getLogger("musclesolve")

#: A ``compile`` argument: True (compile now), False (never), "auto" (from the cache, else
#: interpreted and compiled in the background), None (``MUSCLESOLVE_COMPILE``, default "auto");
#: another string is a ValueError.
CompileSetting = bool | str | None

#: Flags every compile uses: position-independent shared object, and no fused multiply-add
#: contraction, so that results equal the interpreted function's bit for bit.
BASE_FLAGS = ("-shared", "-fPIC", "-ffp-contract=off")
DEFAULT_OPT_FLAGS = ("-O1",)  # measured: as fast as -O2 here, compiles 2× faster
#: a library is used only if its outputs at the probe point equal the function's to this
#: (relative to 1 + |value|): compiled C performs the same operations in the same order, so
#: they agree exactly (tests/test_compiled.py); the check catches a library built from another
#: function (a stale key), whose outputs differ by far more
PROBE_RTOL = 1e-9
_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")

_lock = threading.Lock()
_warned = False
_announced = False
_loaded: dict[str, ca.Function] = {}
_loaded_c: dict[str, ctypes.CDLL] = {}


@dataclasses.dataclass(frozen=True)
class CSources:
    """The C files of a :func:`c_library`: their names and texts."""

    names: tuple[str, ...]
    texts: tuple[str, ...]


#: "auto" misses of this process: library path → (its job: the function (serialized in the
#: job) or the C sources, compiler, flags), written and handed to the background compile at
#: exit
_pending: dict[str, tuple[ca.Function | CSources, str, tuple[str, ...]]] = {}
#: libraries this process has handed to a background compile (not handed again while it runs:
#: a long-lived process, such as a Dask worker running many trials of one model, would
#: otherwise serialize the same functions for every trial)
_handed: set[str] = set()
_atexit_registered = False
_model_digests: weakref.WeakKeyDictionary[Any, str | None] = weakref.WeakKeyDictionary()
_source_digest: str | None = None


class CompiledFunctionError(MuscleSolveError):
    """A function could not be compiled (no compiler, or the compiler failed)."""


def compile_setting(compile: CompileSetting = None) -> bool | Literal["auto"]:
    """The compile setting: ``compile`` if given, else ``MUSCLESOLVE_COMPILE``
    (1/true/yes/on: True; 0/false/no/off: False; unset or "auto": "auto")."""
    if compile is None:
        env = os.environ.get("MUSCLESOLVE_COMPILE", "").strip().lower()
        if env in _TRUE:
            return True
        if env in _FALSE:
            return False
        if env not in ("", "auto"):
            raise InputError(f"MUSCLESOLVE_COMPILE={env!r}: expected 1/true, 0/false or auto")
        return "auto"
    if isinstance(compile, bool):
        return compile
    if compile == "auto":
        return "auto"
    raise InputError(f"compile must be True, False or 'auto', got {compile!r}")


def compile_requested(compile: CompileSetting = None) -> bool:
    """Whether to compile now, waiting for it: :func:`compile_setting` is True."""
    return compile_setting(compile) is True


def cache_dir() -> Path:
    """Folder of the compiled libraries: ``$MUSCLESOLVE_CACHE_DIR`` or
    ``~/.cache/musclesolve/compiled`` (``$XDG_CACHE_HOME`` respected)."""
    env = os.environ.get("MUSCLESOLVE_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "musclesolve" / "compiled"


def _cache_enabled() -> bool:
    return os.environ.get("MUSCLESOLVE_CACHE", "").strip().lower() not in _FALSE


def _background_enabled() -> bool:
    value = os.environ.get("MUSCLESOLVE_BACKGROUND_COMPILE", "").strip().lower()
    return value not in _FALSE and os.name == "posix"


def _compiler(compiler: str | None) -> str | None:
    name = compiler or os.environ.get("MUSCLESOLVE_CC") or os.environ.get("CC") or "gcc"
    return shutil.which(name)


def compiler_available(compiler: str | None = None) -> bool:
    """Whether the C compiler (``compiler``, ``$MUSCLESOLVE_CC``, ``$CC`` or gcc) is on PATH."""
    return _compiler(compiler) is not None


def _opt_flags(flags: Sequence[str] | None) -> tuple[str, ...]:
    if flags is not None:
        return tuple(flags)
    env = os.environ.get("MUSCLESOLVE_CFLAGS")
    return tuple(env.split()) if env else DEFAULT_OPT_FLAGS


#: the package's sources that build a model's functions (folders and files, relative to the
#: package): the model, its muscles and contact models, the GCV spline fit of spline functions,
#: the errors they raise. Only these enter the cache key, so that an edit elsewhere (the trial
#: layer, the solvers, the command line) does not recompile every model's functions.
FUNCTION_SOURCES = ("model", "muscles", "contact", "signal/gcvspline.py", "errors.py")


def _package_source_digest() -> str:
    """sha256 of the package's sources that build the functions (:data:`FUNCTION_SOURCES`),
    once per process."""
    global _source_digest
    if _source_digest is None:
        root = Path(__file__).resolve().parents[1]
        files: set[Path] = set()
        for rel in FUNCTION_SOURCES:
            p = root / rel
            files.update(p.rglob("*.py") if p.is_dir() else [p])
        h = hashlib.sha256()
        for p in sorted(files):
            h.update(str(p.relative_to(root)).encode() + b"\0")
            h.update(p.read_bytes())
        _source_digest = h.hexdigest()
    return _source_digest


#: fields of a Model that shape none of its functions (left out of its fingerprint, so that a
#: copy of a model file elsewhere, e.g. one per subject folder of a batch, finds the cache)
_NOT_SHAPING = ("source", "credits", "publications")


def model_fingerprint(model: Any, *options: Any) -> str | None:
    """A digest of ``model``'s content (its pickle without :data:`_NOT_SHAPING` fields,
    memoized per model object) and of ``options`` (their ``repr``): what a function built from
    the model with those options is made of, for :func:`maybe_compile`'s ``fingerprint``.
    None when the model cannot be pickled (the key is then ``f.serialize()``)."""
    try:
        digest = _model_digests.get(model)
    except TypeError:  # not weak-referenceable
        digest = None
    if digest is None:
        try:
            content = model
            if dataclasses.is_dataclass(model) and not isinstance(model, type):
                names = {f.name for f in dataclasses.fields(model)}
                blank = {k: "" for k in _NOT_SHAPING if k in names}
                content = dataclasses.replace(model, **blank) if blank else model
            digest = hashlib.sha256(pickle.dumps(content, protocol=4)).hexdigest()
        except Exception as exc:  # any object pickle refuses
            log.debug("model fingerprint unavailable (%s: %s)", type(exc).__name__, exc)
            return None
        try:
            _model_digests[model] = digest
        except TypeError:
            pass
    return hashlib.sha256((digest + "\0" + repr(options)).encode()).hexdigest()


def _key(f: ca.Function, cc: str, flags: tuple[str, ...], fingerprint: str | None = None) -> str:
    if fingerprint is not None:
        return _fingerprint_key(f.name(), cc, flags, fingerprint)
    h = hashlib.sha256()
    h.update(f.serialize().encode())
    h.update(b"\0" + cc.encode() + b"\0" + " ".join(flags).encode())
    h.update(b"\0" + str(getattr(ca, "__version__", "")).encode())
    return h.hexdigest()[:24]


def _fingerprint_key(name: str, cc: str, flags: tuple[str, ...], fingerprint: str) -> str:
    """The key of the function ``name`` made from ``fingerprint``: computed without the
    function (so that a hit needs no symbolic graph, see :func:`cached_library`)."""
    h = hashlib.sha256()
    h.update(b"fingerprint\0" + fingerprint.encode() + b"\0" + name.encode())
    h.update(b"\0" + _package_source_digest().encode() + b"\0" + np.__version__.encode())
    h.update(b"\0" + cc.encode() + b"\0" + " ".join(flags).encode())
    h.update(b"\0" + str(getattr(ca, "__version__", "")).encode())
    return h.hexdigest()[:24]


def _warn_once(msg: str) -> None:
    global _warned
    if not _warned:
        _warned = True
        warnings.warn(msg, MuscleSolveWarning, stacklevel=3)


@contextmanager
def _build_lock(target: Path, blocking: bool) -> Iterator[bool]:
    """Hold ``<cache>/.<library>.lock`` (``fcntl.flock``) while compiling ``target``; yields
    False when ``blocking`` is False and another process holds it."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock (atomic renames still keep the cache whole)
        yield True
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    lock = target.parent / f".{target.name}.lock"
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            # removed while held: a process that opened it before waits for this one, then
            # finds the library; one that comes later creates a new lock file
            with _suppress_oserror():
                lock.unlink()
    finally:
        os.close(fd)


@contextmanager
def _suppress_oserror() -> Iterator[None]:
    try:
        yield
    except OSError:
        pass


def _write_atomically(path: Path, data: bytes) -> None:
    """``data`` written to ``path`` through a temporary file in the same folder and a rename,
    so that no reader ever sees it half-written (OSError on failure; nothing left behind)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _build(f: ca.Function, target: Path, cc: str, flags: tuple[str, ...]) -> None:
    """Generate C for ``f``, compile it into ``target`` atomically."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="musclesolve-cc-") as td:
        src = f"{f.name()}.c"
        cg = ca.CodeGenerator(src, {"with_header": False})
        cg.add(f)
        cg.generate(td + os.sep)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}-", suffix=".so", dir=target.parent)
        os.close(fd)
        try:
            cmd = [cc, *flags, *BASE_FLAGS, str(Path(td) / src), "-o", tmp, "-lm"]
            res = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if res.returncode != 0:
                raise CompiledFunctionError(
                    f"compiling CasADi function {f.name()!r} failed ({' '.join(cmd)}): "
                    f"{res.stderr.strip()[-2000:]}"
                )
            os.replace(tmp, target)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)


def _probe_inputs(f: ca.Function) -> list[npt.NDArray[np.float64]]:
    """A fixed, generic point for every input of ``f`` (no symmetric or zero values)."""
    return [0.3 * np.sin(1.0 + 0.7 * np.arange(f.nnz_in(i)))[None, :] for i in range(f.n_in())]


def _agrees(f: ca.Function, ext: ca.Function) -> str | None:
    """None when ``ext`` has ``f``'s inputs and outputs and equal outputs at the probe point
    (to :data:`PROBE_RTOL`), else what differs."""
    if (ext.n_in(), ext.n_out()) != (f.n_in(), f.n_out()):
        return f"{ext.n_in()} inputs, {ext.n_out()} outputs instead of {f.n_in()}, {f.n_out()}"
    for i in range(f.n_in()):
        if ext.sparsity_in(i) != f.sparsity_in(i):
            return f"input {i} has another shape or sparsity"
    for i in range(f.n_out()):
        if ext.sparsity_out(i) != f.sparsity_out(i):
            return f"output {i} has another shape or sparsity"
    if not all(f.sparsity_in(i).is_dense() for i in range(f.n_in())):
        return None  # (sparse inputs: only the structure is checked)
    args = _probe_inputs(f)
    for i, (a, b) in enumerate(zip(evaluate(ext, 1, *args), evaluate(f, 1, *args), strict=True)):
        bad = ~(np.abs(a - b) <= PROBE_RTOL * (1.0 + np.abs(b))) & ~(np.isnan(a) & np.isnan(b))
        if bad.any():
            return f"output {i} differs at the probe point by {float(np.nanmax(np.abs(a - b))):.3g}"
    return None


def _truncated(path: Path) -> str | None:
    """What is missing from an ELF file cut short (its segments or section headers reach past
    its end), else None. ``dlopen`` maps such a file and the process dies of SIGBUS when it
    touches the missing pages, so this is checked first. Other formats: None (not checked)."""
    with open(path, "rb") as fh:
        head = fh.read(64)
        size = os.fstat(fh.fileno()).st_size
        if (
            len(head) < 52
            or head[:4] != b"\x7fELF"
            or head[4] not in (1, 2)
            or head[5] not in (1, 2)
        ):
            return None if head[:4] != b"\x7fELF" else "an incomplete ELF header"
        e = "<" if head[5] == 1 else ">"
        if head[4] == 2:  # 64-bit
            if len(head) < 64:
                return "an incomplete ELF header"
            phoff, shoff = struct.unpack_from(e + "QQ", head, 0x20)
            phentsize, phnum, shentsize, shnum = struct.unpack_from(e + "HHHH", head, 0x36)
        else:
            phoff, shoff = struct.unpack_from(e + "II", head, 0x1C)
            phentsize, phnum, shentsize, shnum = struct.unpack_from(e + "HHHH", head, 0x2A)
        if shoff + shentsize * shnum > size or phoff + phentsize * phnum > size:
            return f"its headers reach past its end ({size} bytes)"
        fh.seek(phoff)
        table = fh.read(phentsize * phnum)
    for k in range(phnum):
        if head[4] == 2:
            kind, _, off, _, _, filesz = struct.unpack_from(e + "IIQQQQ", table, k * phentsize)
        else:
            kind, off, _, _, filesz = struct.unpack_from(e + "IIIII", table, k * phentsize)
        if kind == 1 and off + filesz > size:  # PT_LOAD
            return f"a segment reaches past its end ({size} bytes)"
    return None


def _load(f: ca.Function, target: Path) -> ca.Function | None:
    """The library ``target`` loaded as ``f``, or None (cut short, unreadable, or not ``f``:
    said at INFO, and the file deleted so that it is compiled again). A library that agrees
    with ``f`` gets its description (:func:`_describe`) written beside it, so that the next
    runs can load it without building ``f`` (:func:`cached_library`)."""
    try:
        why = _truncated(target)
        if why is None:
            ext = ca.external(f.name(), str(target))
            why = _agrees(f, ext)
    except (OSError, RuntimeError, struct.error) as exc:
        why = f"{type(exc).__name__}: {str(exc).strip()[:300]}"
    if why is None:
        _write_description(f, target)
        _used(target)
        return ext
    _discard(target, why)
    return None


def _discard(target: Path, why: str) -> None:
    log.info("compiled library %s ignored (%s); it will be compiled again", target, why)
    for p in (target, _description_path(target)):
        with _suppress_oserror():
            p.unlink()


# ------------------------------------------------------------------ loading without building
#
# A library's description ``<cache>/<function name>-<key>.json``, written when the library was
# found to agree with its function (:func:`_load`): the function's input and output names and
# sparsity patterns, its outputs at the probe point (:func:`_probe_inputs`; dense inputs only)
# and the library's size. With it a caller that can compute the key without the function (a
# fingerprint, :func:`_fingerprint_key`) loads the library without building the function's
# symbolic graph, and the library is checked as :func:`_load` checks it against the function:
# cut short, unloadable, other inputs/outputs or other outputs at the probe point → ignored,
# deleted (with its description), compiled again.


def _description_path(target: Path) -> Path:
    return target.with_suffix(".json")


def _sparsity(sp: ca.Sparsity) -> list[Any]:
    return [sp.size1(), sp.size2(), [int(i) for i in sp.colind()], [int(i) for i in sp.row()]]


def _describe(f: ca.Function) -> dict[str, Any]:
    """What a library of ``f`` must match: names, sparsity, outputs at the probe point."""
    probe = None
    if all(f.sparsity_in(i).is_dense() for i in range(f.n_in())):
        probe = [o.ravel().tolist() for o in evaluate(f, 1, *_probe_inputs(f))]
    return {
        "function": f.name(),
        "names_in": [f.name_in(i) for i in range(f.n_in())],
        "names_out": [f.name_out(i) for i in range(f.n_out())],
        "sparsity_in": [_sparsity(f.sparsity_in(i)) for i in range(f.n_in())],
        "sparsity_out": [_sparsity(f.sparsity_out(i)) for i in range(f.n_out())],
        "probe": probe,
    }


def _write_description(f: ca.Function, target: Path) -> None:
    """:func:`_describe` of ``f`` and the size of ``target``, written atomically beside it
    (errors said at DEBUG: without it the next run builds ``f`` and writes it then)."""
    try:
        meta = _describe(f)
        meta["library_bytes"] = target.stat().st_size
        _write_atomically(_description_path(target), json.dumps(meta).encode())
    except (OSError, RuntimeError, ValueError) as exc:
        log.debug("description of %s not written (%s)", target, exc)


def _matches(ext: ca.Function, meta: dict[str, Any]) -> str | None:
    """None when the loaded library ``ext`` fits its description (as :func:`_agrees`)."""
    if [ext.name_in(i) for i in range(ext.n_in())] != meta["names_in"] or [
        ext.name_out(i) for i in range(ext.n_out())
    ] != meta["names_out"]:
        return "other inputs or outputs than its description's"
    for kind, sps in (("input", meta["sparsity_in"]), ("output", meta["sparsity_out"])):
        for i, sp in enumerate(sps):
            mine = ext.sparsity_in(i) if kind == "input" else ext.sparsity_out(i)
            if _sparsity(mine) != sp:
                return f"{kind} {i} has another shape or sparsity"
    if meta["probe"] is None:
        return None
    args = _probe_inputs(ext)
    for i, (a, ref) in enumerate(zip(evaluate(ext, 1, *args), meta["probe"], strict=True)):
        a, b = a.ravel(), np.asarray(ref, dtype=np.float64)
        if a.shape != b.shape:
            return f"output {i} has {a.size} values at the probe point, not {b.size}"
        bad = ~(np.abs(a - b) <= PROBE_RTOL * (1.0 + np.abs(b))) & ~(np.isnan(a) & np.isnan(b))
        if bad.any():
            return f"output {i} differs at the probe point by {float(np.nanmax(np.abs(a - b))):.3g}"
    return None


def cached_library(
    name: str,
    compile: CompileSetting,
    fingerprint: str | None,
    *,
    flags: Sequence[str] | None = None,
    compiler: str | None = None,
    directory: str | os.PathLike[str] | None = None,
) -> ca.Function | None:
    """The compiled library of the function ``name`` made from ``fingerprint``, loaded without
    the function: None unless ``compile`` is True or "auto", the cache is on, a compiler is
    there, the library and its description are in the cache (written when the library was
    checked against its function) and the library fits it (as :func:`_load` checks; a library
    that does not is said at INFO and deleted). On None the caller builds the function and
    passes it to :func:`maybe_compile` as before, which finds, checks and describes a library
    that has no description yet, or schedules its compile."""
    if fingerprint is None or compile_setting(compile) is False or not _cache_enabled():
        return None
    cc = _compiler(compiler)
    if cc is None:
        return None
    folder = Path(directory).expanduser() if directory is not None else cache_dir()
    target = folder / f"{name}-{_fingerprint_key(name, cc, _opt_flags(flags), fingerprint)}.so"
    tape_file = _tape_path(target)
    if _tape.tape_enabled() and tape_file.exists():
        lib = _tape.vm_library(compile)
        return None if lib is None else _cached_tape(tape_file, lib)
    key = str(target)
    with _lock:
        if key in _loaded:
            return _loaded[key]
        if key in _pending:
            return None
        try:
            meta = json.loads(_description_path(target).read_text())
            size = target.stat().st_size
        except (OSError, ValueError):
            return None  # no library or no description (yet): built by the caller
        if not isinstance(meta, dict) or meta.get("function") != name:
            return None
        if meta.get("library_bytes") != size:
            return None  # a library replaced since: checked against its function by the caller
        try:
            why = _truncated(target)
            if why is None:
                ext = ca.external(name, str(target))
                why = _matches(ext, meta)
        except (OSError, RuntimeError, struct.error, KeyError, TypeError, ValueError) as exc:
            why = f"{type(exc).__name__}: {str(exc).strip()[:300]}"
        if why is not None:
            _discard(target, why)
            _handed.discard(key)  # (its compile finished with a library that cannot be used)
            return None
        _used(target, _description_path(target))
        _loaded[key] = ext
        return ext


def _target(
    f: ca.Function,
    cc: str,
    opt: tuple[str, ...],
    directory: str | os.PathLike[str] | None,
    fingerprint: str | None,
) -> Path:
    folder = Path(directory).expanduser() if directory is not None else cache_dir()
    return folder / f"{f.name()}-{_key(f, cc, opt, fingerprint)}.so"


def compile_function(
    f: ca.Function,
    *,
    flags: Sequence[str] | None = None,
    compiler: str | None = None,
    directory: str | os.PathLike[str] | None = None,
    fallback: bool = True,
    fingerprint: str | None = None,
) -> ca.Function:
    """``f`` compiled to C and loaded from the on-disk cache (compiled on first use).

    Parameters
    ----------
    f
        A CasADi function (SX or MX) that CasADi's code generator supports.
    flags
        Optimisation flags (default ``$MUSCLESOLVE_CFLAGS`` or ``-O1``); the compile always
        adds ``-shared -fPIC -ffp-contract=off``.
    compiler
        C compiler (default ``$MUSCLESOLVE_CC``, ``$CC`` or ``gcc``).
    directory
        Cache folder (default :func:`cache_dir`).
    fallback
        With no compiler, or a failed compile: return ``f`` itself and warn once per process
        (True), or raise :class:`CompiledFunctionError` (False).
    fingerprint
        What ``f`` is made from (:func:`model_fingerprint`), the cache key instead of
        ``f.serialize()``; None: ``f.serialize()``.

    Returns
    -------
    casadi.Function with the same inputs, outputs and names as ``f``.
    """
    cc = _compiler(compiler)
    opt = _opt_flags(flags)
    if cc is None:
        msg = (
            f"no C compiler found ({compiler or os.environ.get('MUSCLESOLVE_CC') or 'gcc'}): "
            "CasADi functions are evaluated by CasADi's virtual machine (slower, same results); "
            "install gcc or set MUSCLESOLVE_CC to compile them"
        )
        if not fallback:
            raise CompiledFunctionError(msg)
        _warn_once(msg)
        return f
    target = _target(f, cc, opt, directory, fingerprint)
    if _tape_wanted(f):
        lib = _tape.vm_library(True)
        fn = None if lib is None else _tape_function(f, target, lib)
        if fn is not None:
            return fn
    key = str(target)
    with _lock:
        if key in _loaded:
            return _loaded[key]
        try:
            ext = _load(f, target) if target.exists() else None
            if ext is None:
                with _build_lock(target, blocking=True):
                    if not target.exists():  # (or another process has just compiled it)
                        _build(f, target, cc, opt)
                ext = _load(f, target)
                if ext is None:
                    raise CompiledFunctionError(
                        f"the library compiled from {f.name()!r} is unusable"
                    )
        except (CompiledFunctionError, OSError, RuntimeError) as exc:
            if not fallback:
                if isinstance(exc, CompiledFunctionError):
                    raise
                raise CompiledFunctionError(
                    f"could not compile or load CasADi function {f.name()!r} ({target}): {exc}"
                ) from exc
            _warn_once(f"{exc}; using CasADi's virtual machine instead (slower, same results)")
            return f
        _loaded[key] = ext
        return ext


def cached_function(
    f: ca.Function,
    *,
    flags: Sequence[str] | None = None,
    compiler: str | None = None,
    directory: str | os.PathLike[str] | None = None,
    fingerprint: str | None = None,
) -> ca.Function:
    """``compile="auto"``: ``f``'s compiled library when the cache has it, else ``f`` itself,
    its compile handed to the background process started at exit
    (:func:`start_background_compiles`). Never raises for want of a compiler or cache.

    Parameters are those of :func:`compile_function`.
    """
    if not _cache_enabled():
        return f
    cc = _compiler(compiler)
    if cc is None:
        log.debug("no C compiler: CasADi function %r runs in CasADi's virtual machine", f.name())
        return f
    opt = _opt_flags(flags)
    target = _target(f, cc, opt, directory, fingerprint)
    if _tape_wanted(f):
        lib = _tape.vm_library("auto")
        if lib is None:
            return f  # (the interpreter is compiled in the background: the tape next time)
        fn = _tape_function(f, target, lib)
        if fn is not None:
            return fn
    key = str(target)
    with _lock:
        if key in _loaded:
            return _loaded[key]
        if key in _pending:
            return f
        if target.exists():
            ext = _load(f, target)
            if ext is not None:
                _loaded[key] = ext
                return ext
            _handed.discard(key)  # its compile finished with a library that cannot be used
        if _background_enabled() and key not in _handed:
            _schedule(f, target, cc, opt)
    return f


def _schedule(f: ca.Function, target: Path, cc: str, opt: tuple[str, ...]) -> None:
    global _announced, _atexit_registered
    _pending[str(target)] = (f, cc, opt)
    if not _atexit_registered:
        _atexit_registered = True
        atexit.register(start_background_compiles)
    if not _announced:
        _announced = True
        log.info(
            "the model's functions run in CasADi's virtual machine this time; they are "
            "compiled to C in the background when this run ends, for the next runs "
            "(cache: %s; MUSCLESOLVE_COMPILE=0 turns this off)",
            target.parent,
        )


def start_background_compiles(*, start: bool = True) -> list[Path]:
    """Hand this process's pending compiles (``"auto"`` misses) to one detached background
    process, and return their job files. Called at exit; callable earlier (a long-running
    process). The process runs at ``nice`` 19, in its own session, and is never waited for;
    each job is a file ``<cache>/.<library>.job`` (the function serialized, compiler, flags)
    that the process deletes when done. ``start=False``: only write the job files (for a
    caller that runs them itself). Errors are said at DEBUG, never raised."""
    with _lock:
        # C kernels first: they take seconds, a model's functions up to minutes
        jobs = sorted(_pending.items(), key=lambda job: not isinstance(job[1][0], CSources))
        _pending.clear()
    paths: list[Path] = []
    for key, (f, cc, opt) in jobs:
        target = Path(key)
        if target.exists():
            continue
        job = target.parent / f".{target.name}.job"
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            spec: dict[str, Any] = {"target": key, "cc": cc, "flags": list(opt)}
            if isinstance(f, CSources):
                spec["c_names"], spec["c_texts"] = list(f.names), list(f.texts)
            else:
                spec["function"] = f.serialize()
            _write_atomically(job, json.dumps(spec).encode())
            _handed.add(key)
        except (OSError, RuntimeError) as exc:
            log.debug("background compile of %s not started (%s)", target, exc)
            continue
        paths.append(job)
    if not paths or not start:
        return paths
    _remove_stale(paths[0].parent)
    code = "import sys; from musclesolve.model.compiled import _run_jobs; _run_jobs(sys.argv[1:])"
    log_file = paths[0].parent / "background-compile.log"
    with _suppress_oserror():  # the log is for the last compiles, not a history
        if log_file.stat().st_size > LOG_MAX_BYTES:
            log_file.unlink()
    try:
        with open(log_file, "a") as err:
            subprocess.Popen(
                [sys.executable, "-c", code, *map(str, paths)],
                stdin=subprocess.DEVNULL,
                stdout=err,
                stderr=err,
                start_new_session=True,
                close_fds=True,
            )
    except OSError as exc:
        log.debug("background compile not started (%s)", exc)
    return paths


#: the background compiles' log is started afresh when it has grown past this [bytes]
LOG_MAX_BYTES = 1_000_000

#: a hidden file of the cache (job, lock, temporary library) older than this [s] is left over
#: by a process that was killed; removed before a background compile starts
STALE_AFTER_S = 86400.0


#: a library, description, tape or remembered check of the cache not used for this long [s]
#: is removed before a background compile starts (a use refreshes its time, :func:`_used`):
#: each version of the package, and each edit of a model, makes new keys, and the old ones
#: would otherwise stay forever
UNUSED_AFTER_S = 90 * 86400.0
#: the cache's own files, by the end of their names (what :func:`_remove_stale` may remove)
_CACHE_SUFFIXES = (".so", ".json", ".tape.npz", ".check")


def _used(*paths: Path) -> None:
    """Mark cache files as used now (their modification time), at most once a day each
    (errors ignored: a read-only cache is used as it is)."""
    import time

    now = time.time()
    for p in paths:
        with _suppress_oserror():
            if now - p.stat().st_mtime > 86400.0:
                os.utime(p)


def _remove_stale(folder: Path) -> None:
    """Remove what killed processes left behind (hidden jobs, locks, temporary files older than
    :data:`STALE_AFTER_S`) and the cache files not used for :data:`UNUSED_AFTER_S`."""
    import time

    now = time.time()
    for p in folder.iterdir():
        with _suppress_oserror():
            age = now - p.stat().st_mtime
            if p.name.startswith("."):
                if p.suffix in (".job", ".so", ".lock", ".tmp") and age > STALE_AFTER_S:
                    p.unlink()
            elif p.is_file() and p.name.endswith(_CACHE_SUFFIXES) and age > UNUSED_AFTER_S:
                p.unlink()


def _run_jobs(jobs: Sequence[str]) -> int:
    """The background process: compile each job's function into its library (skipping a
    library that exists or that another process is compiling), then delete the job file.
    Returns the number of libraries compiled."""
    with _suppress_oserror():
        os.nice(19)
    done = 0
    for job in map(Path, jobs):
        try:
            spec = json.loads(job.read_text())
            target = Path(spec["target"])
            with _build_lock(target, blocking=False) as mine:
                if mine and not target.exists() and "c_texts" in spec:
                    src = CSources(tuple(spec["c_names"]), tuple(spec["c_texts"]))
                    _build_c(src, target, spec["cc"], tuple(spec["flags"]))
                    why = _truncated(target)
                    if why is None:
                        ctypes.CDLL(str(target))  # (loads: else OSError, reported below)
                    else:
                        raise CompiledFunctionError(f"the library {target} is unusable ({why})")
                    done += 1
                    print(f"compiled {target}", file=sys.stderr, flush=True)
                elif mine and not target.exists():
                    f = ca.Function.deserialize(spec["function"])
                    _build(f, target, spec["cc"], tuple(spec["flags"]))
                    if _load(f, target) is None:  # (checked, and described for the next runs)
                        raise CompiledFunctionError(f"the library of {f.name()!r} is unusable")
                    done += 1
                    print(f"compiled {target}", file=sys.stderr, flush=True)
        except Exception as exc:  # one job's failure does not stop the others
            print(f"{job}: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        finally:
            with _suppress_oserror():
                job.unlink()
    return done


# ------------------------------------------------------------------ tapes
#
# Functions of model size run on the tape interpreter (model/tape.py) instead of compiled code.
# Their tape is kept as ``<cache>/<function name>-<key>.tape.npz`` (the key of the library the
# function would otherwise have, so that :func:`cached_library` finds it without the function):
# the instruction arrays and the function's description (:func:`_describe`), checked as a
# library is (:func:`_matches`: names, sparsity, outputs at the probe point) when loaded.


def _tape_path(target: Path) -> Path:
    return target.with_name(target.stem + ".tape.npz")


def _tape_wanted(f: ca.Function) -> bool:
    return (
        _tape.tape_enabled()
        and f.class_name() == "SXFunction"
        and f.n_instructions() >= _tape.MIN_INSTRUCTIONS
    )


def _cached_tape(path: Path, lib: ctypes.CDLL) -> ca.Function | None:
    """The tape file ``path`` as a function (loaded once per process), or None: missing, or
    unreadable or not fitting its description (said at INFO, deleted)."""
    key = str(path)
    with _lock:
        if key in _loaded:
            return _loaded[key]
        try:
            with np.load(path, allow_pickle=False) as d:
                t = _tape.Tape.from_arrays(d)
                meta = json.loads(bytes(d["description"]).decode())
            fn = _tape.TapeFunction(t, lib)
            why = _matches(fn, meta)
        except FileNotFoundError:
            return None
        except Exception as exc:  # a damaged file: zip, JSON, array or tape errors
            why = f"{type(exc).__name__}: {str(exc).strip()[:300]}"
        if why is not None:
            log.info("tape %s ignored (%s); it will be made again", path, why)
            with _suppress_oserror():
                path.unlink()
            return None
        _used(path)
        _loaded[key] = fn
        return fn


def _tape_function(f: ca.Function, target: Path, lib: ctypes.CDLL) -> ca.Function | None:
    """``f`` on the tape: from the cache, else extracted now, checked against ``f`` at the
    probe point and saved. None when ``f`` has an operation the interpreter lacks, or its tape
    disagrees with it (said at INFO): the caller compiles it as before."""
    path = _tape_path(target)
    fn = _cached_tape(path, lib)
    if fn is not None:
        return fn
    try:
        t = _tape.tape_of(f)
    except _tape.TapeError as exc:
        log.debug("%s is compiled, not run on the tape (%s)", f.name(), exc)
        return None
    fn = _tape.TapeFunction(t, lib)
    why = _agrees(f, fn)
    if why is not None:
        log.info("the tape of %s is not used (%s)", f.name(), why)
        return None
    try:
        arrays = t.to_arrays()
        arrays["description"] = np.frombuffer(json.dumps(_describe(f)).encode(), np.uint8)
        buf = io.BytesIO()
        np.savez(buf, **arrays)  # type: ignore[arg-type]
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_atomically(path, buf.getvalue())
    except (OSError, ValueError) as exc:
        log.debug("tape %s not saved (%s)", path, exc)
    with _lock:
        _loaded[str(path)] = fn
    return fn


# ------------------------------------------------------------------ C kernels


def _build_c(src: CSources, target: Path, cc: str, flags: tuple[str, ...]) -> None:
    """Compile the C files ``src`` into the shared library ``target`` atomically."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="musclesolve-cc-") as td:
        files = []
        for name, text in zip(src.names, src.texts, strict=True):
            (Path(td) / name).write_text(text)
            files.append(str(Path(td) / name))
        fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}-", suffix=".so", dir=target.parent)
        os.close(fd)
        try:
            cmd = [cc, *flags, *BASE_FLAGS, *files, "-o", tmp, "-lm"]
            res = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if res.returncode != 0:
                raise CompiledFunctionError(
                    f"compiling {', '.join(src.names)} failed ({' '.join(cmd)}): "
                    f"{res.stderr.strip()[-2000:]}"
                )
            os.replace(tmp, target)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)


def _load_c(target: Path, symbols: Sequence[str]) -> ctypes.CDLL | None:
    """The library ``target`` loaded with ctypes, or None (cut short, unloadable or without
    one of ``symbols``: said at INFO, and the file deleted so that it is compiled again)."""
    try:
        why = _truncated(target)
        if why is None:
            lib = ctypes.CDLL(str(target))
            missing = [s for s in symbols if not hasattr(lib, s)]
            why = f"no symbol {missing[0]!r}" if missing else None
    except (OSError, struct.error) as exc:
        why = f"{type(exc).__name__}: {str(exc).strip()[:300]}"
    if why is None:
        _used(target)
        return lib
    _discard(target, why)
    return None


def c_library(
    name: str,
    sources: Sequence[str | os.PathLike[str]],
    symbols: Sequence[str],
    compile: CompileSetting = None,
    *,
    flags: Sequence[str] | None = None,
    compiler: str | None = None,
    directory: str | os.PathLike[str] | None = None,
) -> ctypes.CDLL | None:
    """The C files ``sources`` compiled into one shared library in the cache and loaded with
    ``ctypes``, or None (the caller then uses its fallback).

    The library is ``<cache>/<name>-<key>.so``, the key a digest of the sources' names and
    texts, the compiler, the flags (``flags``, default those of the CasADi functions;
    ``-ffp-contract=off`` always) and the CasADi version (no other source enters it: the C is
    all there is), and the CPU (:func:`_cpu_identity`) when a flag targets the host's (such as
    ``-march=native``; a cache shared by other machines then keeps one library per CPU). As
    :func:`maybe_compile` for ``compile`` (:func:`compile_setting`): True compiles now when
    the cache does not have it (waiting for it; None if that fails); "auto" loads it from the
    cache, else returns None and hands its compile to the background process started at exit
    (:func:`start_background_compiles`); False: None. A library cut short, that does not
    load or lacks one of ``symbols`` is said at INFO, deleted and compiled again. No compiler
    or the cache off (``MUSCLESOLVE_CACHE=0``): None. Never raises for want of them.
    """
    setting = compile_setting(compile)
    if setting is False or not _cache_enabled():
        return None
    cc = _compiler(compiler)
    if cc is None:
        log.debug("no C compiler: %s not compiled", name)
        return None
    opt = _opt_flags(flags)
    paths = [Path(s) for s in sources]
    src = CSources(tuple(p.name for p in paths), tuple(p.read_text() for p in paths))
    h = hashlib.sha256(b"c-library\0" + name.encode())
    for n_, text in zip(src.names, src.texts, strict=True):
        h.update(b"\0" + n_.encode() + b"\0" + text.encode())
    h.update(b"\0" + cc.encode() + b"\0" + " ".join((*opt, *BASE_FLAGS)).encode())
    h.update(b"\0" + str(getattr(ca, "__version__", "")).encode())
    if any(f.endswith("=native") for f in opt):
        h.update(b"\0" + _cpu_identity().encode())
    folder = Path(directory).expanduser() if directory is not None else cache_dir()
    target = folder / f"{name}-{h.hexdigest()[:24]}.so"
    key = str(target)
    with _lock:
        if key in _loaded_c:
            return _loaded_c[key]
        if key in _pending:
            return None
        if target.exists():
            lib = _load_c(target, symbols)
            if lib is not None:
                _loaded_c[key] = lib
                return lib
            _handed.discard(key)
        if setting is True:
            try:
                with _build_lock(target, blocking=True):
                    if not target.exists():
                        _build_c(src, target, cc, opt)
                lib = _load_c(target, symbols)
            except (CompiledFunctionError, OSError) as exc:
                log.info("%s not compiled (%s)", name, exc)
                return None
            if lib is not None:
                _loaded_c[key] = lib
            return lib
        if _background_enabled() and key not in _handed:
            _schedule_c(src, target, cc, opt)
    return None


def remembered_check(name: str, key: Sequence[str], check: Callable[[], bool]) -> bool:
    """``check()``'s answer, remembered in the cache folder across processes: a check that a
    compiled library gives the numpy code's bits on this machine, say, whose answer depends
    only on ``key`` (the library's path, which holds its sources' digest, compiler, flags and
    CPU; numpy's version and location, for its BLAS). ``<cache>/<name>-<digest of key>.check``
    holds "1" or "0"; without the cache (or when the folder cannot be written) the check runs
    in every process."""
    if not _cache_enabled():
        return check()
    h = hashlib.sha256(name.encode())
    for part in key:
        h.update(b"\0" + part.encode())
    path = cache_dir() / f"{name}-{h.hexdigest()[:24]}.check"
    with _suppress_oserror():
        text = path.read_text()
        if text in ("0", "1"):
            _used(path)
            return text == "1"
    answer = check()
    with _suppress_oserror():
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_atomically(path, b"1" if answer else b"0")
    return answer


def _cpu_identity() -> str:
    """The CPU's model and instruction-set features (``/proc/cpuinfo``; elsewhere
    ``platform``), what code compiled for the host's CPU depends on."""
    import platform

    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    keep = ("model name", "flags", "cpu model", "features", "cpu part", "cpu implementer")
    first: dict[str, str] = {}
    for line in lines:
        k, _, v = line.partition(":")
        k = k.strip().lower()
        if k in keep and k not in first:
            first[k] = " ".join(sorted(v.split())) if k in ("flags", "features") else v.strip()
    if not first:
        return f"{platform.machine()} {platform.processor()}"
    return f"{platform.machine()} " + "; ".join(f"{k}={first[k]}" for k in sorted(first))


def _schedule_c(src: CSources, target: Path, cc: str, opt: tuple[str, ...]) -> None:
    global _atexit_registered
    _pending[str(target)] = (src, cc, opt)
    if not _atexit_registered:
        _atexit_registered = True
        atexit.register(start_background_compiles)
    log.debug("%s is compiled in the background when this run ends", target)


def mapped(
    f: ca.Function, n: int, cache: dict[tuple[int, int], tuple[ca.Function, ca.Function]]
) -> ca.Function:
    """``f.map(n)`` (serial), built once per (function, n) in ``cache``.

    For a compiled ``f`` the loop over frames runs inside CasADi's C++ ``Map`` calling the
    compiled body, so the Python→C overhead is paid once per trial, not per frame. The cache
    holds ``f`` itself beside its map (the key is ``id(f)``).
    """
    key = (id(f), int(n))
    hit = cache.get(key)
    if hit is None:
        hit = (f, f.map(int(n)))
        cache[key] = hit
    return hit[1]


def maybe_compile(
    f: ca.Function,
    compile: CompileSetting = None,
    *,
    fingerprint: str | None = None,
    **kwargs: Any,
) -> ca.Function:
    """``f`` as :func:`compile_setting` says: True :func:`compile_function`, "auto"
    :func:`cached_function`, False ``f`` unchanged. ``fingerprint``: see
    :func:`compile_function`."""
    setting = compile_setting(compile)
    if setting is True:
        return compile_function(f, fingerprint=fingerprint, **kwargs)
    if setting == "auto":
        return cached_function(f, fingerprint=fingerprint, **kwargs)
    return f


@dataclasses.dataclass(frozen=True)
class _Signature:
    """What :func:`evaluate` reads of a function's inputs and outputs, asked of CasADi once
    (each question is a call through its bindings: some 0.2 ms per evaluation of rlu-run's
    geometry)."""

    name: str
    names_in: tuple[str, ...]
    dense_in: tuple[bool, ...]
    nnz_in: tuple[int, ...]
    nnz_out: tuple[int, ...]
    #: per output: rows, columns, and for a sparse one the columns and rows of its nonzeros
    shape_out: tuple[tuple[int, int], ...]
    triplet_out: tuple[tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]] | None, ...]


#: the functions whose :class:`_Signature` is known, by ``id``, with a weak reference to the
#: function (its entry goes when the function does)
_SIGNATURES: dict[int, tuple[weakref.ref[ca.Function], _Signature]] = {}


def _signature(f: ca.Function) -> _Signature:
    key = id(f)
    hit = _SIGNATURES.get(key)
    if hit is not None and hit[0]() is f:
        return hit[1]
    triplets: list[tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]] | None] = []
    for i in range(f.n_out()):
        sp = f.sparsity_out(i)
        if sp.is_dense():
            triplets.append(None)
        else:
            ri, ci = sp.get_triplet()
            triplets.append((np.asarray(ci, dtype=np.intp), np.asarray(ri, dtype=np.intp)))
    sig = _Signature(
        f.name(),
        tuple(f.name_in(i) for i in range(f.n_in())),
        tuple(f.sparsity_in(i).is_dense() for i in range(f.n_in())),
        tuple(int(f.nnz_in(i)) for i in range(f.n_in())),
        tuple(int(f.nnz_out(i)) for i in range(f.n_out())),
        tuple((f.sparsity_out(i).size1(), f.sparsity_out(i).size2()) for i in range(f.n_out())),
        tuple(triplets),
    )

    def forget(_: object, key: int = key) -> None:
        _SIGNATURES.pop(key, None)

    try:
        ref = weakref.ref(f, forget)
    except TypeError:  # (not weakly referable: asked again next time)
        return sig
    _SIGNATURES[key] = (ref, sig)
    return sig


def sparse_pattern(f: ca.Function, i: int) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """The rows and columns of output ``i``'s nonzeros, in the order of its nonzeros (those
    :func:`evaluate` gives with ``raw``)."""
    sig = _signature(f)
    t = sig.triplet_out[i]
    if t is None:
        rows, cols = sig.shape_out[i]
        c, r = np.divmod(np.arange(rows * cols, dtype=np.intp), rows)
        return r, c
    return t[1], t[0]


def evaluate(
    f: ca.Function,
    n_frames: int,
    *inputs: npt.ArrayLike,
    cache: dict[tuple[int, int], tuple[ca.Function, ca.Function]] | None = None,
    raw: Sequence[int] = (),
) -> tuple[npt.NDArray[np.float64], ...]:
    """Evaluate ``f`` at every frame with numpy in and numpy out, without copies through Python.

    The mapped function (:func:`mapped`) is called through CasADi's buffer interface
    (``Function.buffer``): inputs and outputs are numpy arrays that CasADi reads and writes in
    place. Converting a CasADi ``DM`` result with ``numpy.asarray`` walks a Python list of its
    elements and costs more than evaluating a compiled function; this does not.

    Parameters
    ----------
    f
        A single-frame function with dense inputs.
    n_frames
        Number of frames.
    inputs
        One array per input of ``f``, frames first: n_frames × (the frame's matrix in
        column-major order), e.g. (n_frames, n) for a column vector, (n_frames, cols, rows)
        for a matrix. Converted to C-contiguous float64 (no copy when already).
    cache
        Where the mapped functions are kept (see :func:`mapped`); None: built for this call
        (cheap, tens of microseconds).
    raw
        Outputs returned as their nonzeros, (n_frames, nnz) in the order of
        :func:`sparse_pattern`, instead of dense arrays (no scatter into zeros).

    Returns
    -------
    One array per output of ``f``: (n_frames, rows) for a column vector, else
    (n_frames, rows, cols); sparse outputs are scattered into dense arrays (zeros elsewhere).
    """
    nf = int(n_frames)
    sig = _signature(f)
    if len(inputs) != len(sig.nnz_in):
        raise ValueError(f"{sig.name}: {len(sig.nnz_in)} inputs expected, got {len(inputs)}")
    buf: Any = None
    call: Any = None
    if nf and not isinstance(f, _tape.TapeFunction):
        m = f.map(nf) if cache is None else mapped(f, nf, cache)
        buf, call = m.buffer()
    args = []
    for i, x in enumerate(inputs):
        if not sig.dense_in[i]:
            raise ValueError(f"{sig.name}: input {sig.names_in[i]!r} must be dense")
        a = np.ascontiguousarray(x, dtype=np.float64)
        if a.size != nf * sig.nnz_in[i]:
            raise ValueError(
                f"{sig.name}: input {sig.names_in[i]!r} needs {nf} × {sig.nnz_in[i]} values, "
                f"got an array of shape {a.shape}"
            )
        args.append(a)  # kept alive until the call returns
        if buf is not None:
            buf.set_arg(i, a.reshape(-1).data)
    if isinstance(f, _tape.TapeFunction):
        raw_out = f.run_frames(nf, [a.reshape(nf, sig.nnz_in[i]) for i, a in enumerate(args)])
    else:
        raw_out = []
        for i, k in enumerate(sig.nnz_out):
            r = np.empty((nf, k))
            raw_out.append(r)
            if buf is not None:
                buf.set_res(i, r.reshape(-1).data)
        if call is not None:
            call()
    out: list[npt.NDArray[np.float64]] = []
    for i, r in enumerate(raw_out):
        if i in raw:
            out.append(r)
            continue
        rows, cols = sig.shape_out[i]
        t = sig.triplet_out[i]
        if t is None:
            d = r.reshape(nf, cols, rows)
        else:
            d = np.zeros((nf, cols, rows))
            d[:, t[0], t[1]] = r
        out.append(d[:, 0, :] if cols == 1 else d.transpose(0, 2, 1))
    return tuple(out)
