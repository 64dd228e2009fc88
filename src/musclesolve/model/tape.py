"""Model-sized CasADi functions evaluated over frames by a small C interpreter (a *tape*).

A compiled function (:mod:`musclesolve.model.compiled`) is the function's straight-line code
run once per frame. For a model-sized function that code is megabytes of machine code
(Rajagopal's ``mtu_geometry``: 145 000 CasADi instructions, a 3.4 MB library), fetched from
memory again at every frame, with a data-dependent branch for each of its 21 000 ``if_else``,
so that the compiled function runs far below the processor's speed; and compiling it takes gcc
minutes and gigabytes of memory. A :class:`Tape` is the same
function as data: one record per CasADi instruction (operation, argument registers, result
register, constant), read by one small C interpreter (``_tape_vm.c``, compiled once per machine
into the compiled-function cache) that applies each instruction to up to 40 frames before
reading the next, so that the dispatch is paid once per block of frames and each operation is a
loop over lanes that the compiler vectorises (and CasADi's ``if_else`` is a blend, not a
branch). Measured on rlu-run's ``mtu_geometry`` over its 72 frames (2-core Xeon,
``benchmarks/tape.py``): 3.0–4.2 ms in blocks of 32 (2.2–2.8 ms in two of 36: :func:`lanes_for`)
against 14.5–18.5 ms compiled and 32–34 ms in CasADi's virtual machine, with the outputs equal
bit for bit (each operation is the one CasADi performs, in the same order, on doubles). On
smaller functions compiled code is as fast or faster (its code fits the processor's caches).

Functions of :data:`MIN_INSTRUCTIONS` instructions or more take this path instead of a compile
(:func:`musclesolve.model.compiled.cached_function`); their tape is extracted from the
function once (about 2.5 µs per instruction) and kept in the cache beside the libraries, so
that the next runs load it without building the function (:func:`musclesolve.model.compiled.
cached_library`). ``MUSCLESOLVE_TAPE=0`` turns it off (the functions are then compiled as the
smaller ones are).
"""

from __future__ import annotations

import ctypes
import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import numpy.typing as npt

from musclesolve._host import KERNEL_CFLAGS
from musclesolve.errors import MuscleSolveError

__all__ = [
    "MIN_INSTRUCTIONS",
    "Tape",
    "TapeError",
    "TapeFunction",
    "lanes_for",
    "tape_enabled",
    "tape_of",
    "vm_library",
]

#: SX functions with at least this many instructions run on the tape instead of compiled code
#: (benchmarks/tape.py, over each trial's frames, 2-core Xeon): rlu-run's mtu_geometry (145 k,
#: 21 k of them if_else, a data-dependent branch each in compiled code) 3.0–4.2 vs 14.5–18.5 ms
#: compiled, whose compile takes 104 s and up to 8.7 GB; its mass_and_bias (127 k) 2.8–3.1 vs
#: 3.9 ms (compile 21 s); its body_kinematics (131 k) 3.7–4.9 vs 2.5 ms (compile 13 s: the one
#: loss, a millisecond per trial). Below: compiled code is as fast or up to 2× faster
#: (gait2392's mtu_geometry, 73 k: 1.5–2.1 vs 2.0 ms; g10's functions 0.4–0.9× on the tape) and
#: compiles in seconds.
MIN_INSTRUCTIONS = 100_000
#: frames per instruction of the interpreters (``tape_run_<W>``, W a constant in each); a call
#: runs :func:`lanes_for` of them
LANES = (8, 12, 16, 20, 24, 28, 32, 36, 40)
VM_SOURCE = Path(__file__).with_name("_tape_vm.c")
VM_LIBRARY = "tape_vm"
_SYMBOLS = ("tape_n_ops", *(f"tape_run_{w}" for w in LANES))
#: the interpreter's flags (those of the wrapping kernels, :data:`musclesolve._host.
#: KERNEL_CFLAGS`): its lane loops vectorised for the host's CPU on x86-64
FLAGS = KERNEL_CFLAGS

#: the interpreter's operations, in the order of its ``enum`` (``_tape_vm.c``): CasADi's
#: ``OP_<name>`` for each
OPS = (
    "CONST", "INPUT", "OUTPUT", "ASSIGN",
    "ADD", "SUB", "MUL", "DIV", "NEG", "SQ", "TWICE", "INV", "SQRT", "FABS",
    "SIN", "COS", "TAN", "ASIN", "ACOS", "ATAN", "ATAN2", "EXP", "LOG", "POW", "CONSTPOW",
    "LT", "LE", "EQ", "NE", "AND", "OR", "NOT", "IF_ELSE_ZERO", "FMIN", "FMAX",
    "FLOOR", "CEIL", "SIGN", "TANH", "SINH", "COSH", "FMOD", "COPYSIGN", "HYPOT", "ERF",
    "LOG1P", "EXPM1",
)  # fmt: skip
_CODE = {getattr(ca, "OP_" + name): i for i, name in enumerate(OPS)}
_C_CONST, _C_INPUT, _C_OUTPUT = 0, 1, 2


class TapeError(MuscleSolveError):
    """A function that cannot be put on the tape (not an SX function, or an operation the
    interpreter does not have), or a tape file that does not fit its function."""


def tape_enabled() -> bool:
    """False when ``MUSCLESOLVE_TAPE`` is 0/false/no/off."""
    return os.environ.get("MUSCLESOLVE_TAPE", "").strip().lower() not in ("0", "false", "no", "off")


Sparsity = tuple[int, int, tuple[int, ...], tuple[int, ...]]  # rows, columns, colind, row


def _sparsity(sp: ca.Sparsity) -> Sparsity:
    return (
        sp.size1(),
        sp.size2(),
        tuple(int(i) for i in sp.colind()),
        tuple(int(i) for i in sp.row()),
    )


@dataclasses.dataclass(frozen=True, eq=False)
class Tape:
    """One SX function's instructions as arrays (``op`` the interpreter's codes, ``a``/``b``
    argument registers, or input index and nonzero for an input, ``o`` result register, or
    output index for an output, whose nonzero is ``b``; ``constant`` for constants), with the
    function's signature."""

    name: str
    op: npt.NDArray[np.int32]
    a: npt.NDArray[np.int32]
    b: npt.NDArray[np.int32]
    o: npt.NDArray[np.int32]
    constant: npt.NDArray[np.float64]
    work_size: int
    names_in: tuple[str, ...]
    names_out: tuple[str, ...]
    sparsity_in: tuple[Sparsity, ...]
    sparsity_out: tuple[Sparsity, ...]

    @property
    def nnz_in(self) -> tuple[int, ...]:
        return tuple(len(s[3]) for s in self.sparsity_in)

    @property
    def nnz_out(self) -> tuple[int, ...]:
        return tuple(len(s[3]) for s in self.sparsity_out)

    def to_arrays(self) -> dict[str, npt.NDArray[Any]]:
        """The tape as named arrays (for ``numpy.savez``; no pickles)."""
        meta = {
            "name": self.name,
            "work_size": self.work_size,
            "names_in": self.names_in,
            "names_out": self.names_out,
            "sparsity_in": self.sparsity_in,
            "sparsity_out": self.sparsity_out,
        }
        return {
            "op": self.op,
            "a": self.a,
            "b": self.b,
            "o": self.o,
            "constant": self.constant,
            "meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
        }

    @classmethod
    def from_arrays(cls, d: Any) -> Tape:
        """The inverse of :meth:`to_arrays` (``d``: a mapping, e.g. ``numpy.load``'s);
        :class:`TapeError` when the arrays do not make a tape."""
        try:
            meta = json.loads(bytes(np.asarray(d["meta"], dtype=np.uint8)).decode())
            op, a, b, o = (
                np.ascontiguousarray(d[k], dtype=np.int32) for k in ("op", "a", "b", "o")
            )
            constant = np.ascontiguousarray(d["constant"], dtype=np.float64)

            def sps(key: str) -> tuple[Sparsity, ...]:
                return tuple((int(r), int(c), tuple(ci), tuple(ri)) for r, c, ci, ri in meta[key])

            t = cls(
                str(meta["name"]),
                op,
                a,
                b,
                o,
                constant,
                int(meta["work_size"]),
                tuple(meta["names_in"]),
                tuple(meta["names_out"]),
                sps("sparsity_in"),
                sps("sparsity_out"),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise TapeError(f"not a tape ({type(exc).__name__}: {exc})") from exc
        t.check()
        return t

    def check(self) -> None:
        """:class:`TapeError` unless every register, input and output the records name exists
        (the interpreter does not check: a bad record would read or write out of bounds)."""
        n = self.op.size
        if not all(x.shape == (n,) for x in (self.a, self.b, self.o, self.constant)):
            raise TapeError(f"{self.name}: records of unequal lengths")
        if n and (self.op.min() < 0 or self.op.max() >= len(OPS)):
            raise TapeError(f"{self.name}: an unknown operation code")
        inp, out = self.op == _C_INPUT, self.op == _C_OUTPUT
        other = ~(inp | out)
        w = self.work_size

        def within(x: npt.NDArray[np.int32], hi: int | npt.NDArray[np.int64]) -> bool:
            return bool(np.all((x >= 0) & (x < hi)))

        ok = within(self.o[~out], w) and within(self.a[other | out], w) and within(self.b[other], w)
        nin, nout = np.asarray(self.nnz_in, np.int64), np.asarray(self.nnz_out, np.int64)
        ok = ok and within(self.a[inp], len(nin)) and within(self.o[out], len(nout))
        if ok and inp.any():
            ok = within(self.b[inp], nin[self.a[inp]])
        if ok and out.any():
            ok = within(self.b[out], nout[self.o[out]])
        if not ok:
            raise TapeError(f"{self.name}: a record names a register, input or output out of range")


def tape_of(f: ca.Function) -> Tape:
    """The tape of the SX function ``f`` (:class:`TapeError` if it is not one, or uses an
    operation the interpreter does not have)."""
    if f.class_name() != "SXFunction":
        raise TapeError(f"{f.name()}: a {f.class_name()}, not an SX function")
    n = f.n_instructions()
    op = np.empty(n, np.int32)
    a = np.zeros(n, np.int32)
    b = np.zeros(n, np.int32)
    o = np.zeros(n, np.int32)
    constant = np.zeros(n)
    iid, iin, iout, icst = (
        f.instruction_id,
        f.instruction_input,
        f.instruction_output,
        f.instruction_constant,
    )
    for k in range(n):
        code = _CODE.get(iid(k))
        if code is None:
            names = {getattr(ca, x): x for x in dir(ca) if x.startswith("OP_")}
            raise TapeError(f"{f.name()}: operation {names.get(iid(k), iid(k))} has no tape code")
        op[k] = code
        if code == _C_CONST:
            constant[k] = icst(k)
            o[k] = iout(k)[0]
        elif code == _C_OUTPUT:
            a[k] = iin(k)[0]
            o[k], b[k] = iout(k)
        else:
            i_ = iin(k)
            a[k] = i_[0]
            if len(i_) > 1 and i_[1] >= 0:
                b[k] = i_[1]
            o[k] = iout(k)[0]
    t = Tape(
        f.name(),
        op,
        a,
        b,
        o,
        constant,
        int(f.sz_w()),
        tuple(f.name_in(i) for i in range(f.n_in())),
        tuple(f.name_out(i) for i in range(f.n_out())),
        tuple(_sparsity(f.sparsity_in(i)) for i in range(f.n_in())),
        tuple(_sparsity(f.sparsity_out(i)) for i in range(f.n_out())),
    )
    t.check()
    return t


_P = ctypes.c_void_p
_N = ctypes.c_long


def vm_library(compile: Any = None) -> ctypes.CDLL | None:
    """The interpreter from the compiled-function cache (:func:`~musclesolve.model.compiled.
    c_library`, with ``compile`` as there: "auto" returns None on a miss and compiles it in the
    background; True compiles now), its argument types set."""
    from musclesolve.model.compiled import c_library

    lib = c_library(VM_LIBRARY, (VM_SOURCE,), _SYMBOLS, compile, flags=FLAGS)
    if lib is None:
        return None
    if lib.tape_n_ops() != len(OPS):
        return None  # (a library of another interpreter: its key would differ)
    for lanes in LANES:
        fn = getattr(lib, f"tape_run_{lanes}")
        fn.restype = None
        fn.argtypes = [_N, _N, _P, _P, _P, _P, _P, _P, _P, _P, _P, _P]
    return lib


def run(
    lib: ctypes.CDLL,
    tape: Tape,
    n_frames: int,
    inputs: list[npt.NDArray[np.float64]],
) -> list[npt.NDArray[np.float64]]:
    """The tape over ``n_frames`` frames: ``inputs`` one C-contiguous float64 array per input,
    n_frames × its nonzeros; returns one n_frames × nonzeros array per output."""
    nf = int(n_frames)
    nin, nout = tape.nnz_in, tape.nnz_out
    if len(inputs) != len(nin):
        raise TapeError(f"{tape.name}: {len(nin)} inputs expected, got {len(inputs)}")
    for i, x in enumerate(inputs):
        if x.dtype != np.float64 or not x.flags.c_contiguous or x.size != nf * nin[i]:
            raise TapeError(f"{tape.name}: input {i} is not a C-contiguous {nf} × {nin[i]} array")
    outputs = [np.empty((nf, k)) for k in nout]
    if nf == 0:
        return outputs
    lanes = lanes_for(nf)
    work = np.empty(tape.work_size * lanes)
    in_ptr = (_P * max(1, len(inputs)))(*[x.ctypes.data for x in inputs])
    out_ptr = (_P * max(1, len(outputs)))(*[x.ctypes.data for x in outputs])
    in_nnz = (_N * max(1, len(nin)))(*nin)
    out_nnz = (_N * max(1, len(nout)))(*nout)
    getattr(lib, f"tape_run_{lanes}")(
        nf,
        tape.op.size,
        tape.op.ctypes.data,
        tape.a.ctypes.data,
        tape.b.ctypes.data,
        tape.o.ctypes.data,
        tape.constant.ctypes.data,
        ctypes.cast(in_ptr, _P),
        ctypes.cast(in_nnz, _P),
        ctypes.cast(out_ptr, _P),
        ctypes.cast(out_nnz, _P),
        work.ctypes.data,
    )
    return outputs


def lanes_for(n_frames: int) -> int:
    """The interpreter (its lanes, one of :data:`LANES`) that runs ``n_frames`` frames: the
    fewest blocks of at most ``LANES[-1]`` frames, each of the fewest lanes that cover the
    frames in that many blocks. Every block reads the whole tape, and that dispatch, not the
    lanes' arithmetic, is most of its time, so blocks are few; and the lanes past the last
    frame are computed for nothing, so they are few too. Measured on rlu-run's mtu_geometry
    (145 k instructions, 72 frames): three blocks of 32 lanes 3.0–3.6 ms, two of 36 2.2–2.8 ms,
    one of 72 (registers past the cache) 2.6–3.0 ms, 72 frames in blocks of 16 6.1 ms."""
    nf = max(int(n_frames), 1)
    blocks = -(-nf // LANES[-1])
    per_block = -(-nf // blocks)
    return next(w for w in LANES if w >= per_block)


class TapeFunction(ca.Callback):
    """A :class:`Tape` as a CasADi function (numeric calls, ``map``, MX graphs), evaluated
    by the interpreter; :func:`musclesolve.model.compiled.evaluate` runs it over all frames
    at once (:meth:`run_frames`)."""

    def __init__(self, tape: Tape, lib: ctypes.CDLL) -> None:
        ca.Callback.__init__(self)
        self.tape = tape
        self._lib = lib
        self._sp_in = [ca.Sparsity(r, c, list(ci), list(ri)) for r, c, ci, ri in tape.sparsity_in]
        self._sp_out = [ca.Sparsity(r, c, list(ci), list(ri)) for r, c, ci, ri in tape.sparsity_out]
        self.construct(tape.name, {})

    def get_n_in(self) -> int:
        return len(self.tape.names_in)

    def get_n_out(self) -> int:
        return len(self.tape.names_out)

    def get_name_in(self, i: int) -> str:
        return self.tape.names_in[i]

    def get_name_out(self, i: int) -> str:
        return self.tape.names_out[i]

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return self._sp_in[i]

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return self._sp_out[i]

    def run_frames(
        self, n_frames: int, inputs: list[npt.NDArray[np.float64]]
    ) -> list[npt.NDArray[np.float64]]:
        """Every frame at once: ``inputs`` n_frames × nonzeros per input (see :func:`run`)."""
        return run(self._lib, self.tape, n_frames, inputs)

    def eval(self, args: Any) -> list[Any]:
        xs = []
        for sp, x in zip(self._sp_in, args, strict=True):
            d = ca.DM(x)
            if d.sparsity() != sp:
                d = ca.project(d, sp)
            xs.append(np.asarray(d.nonzeros(), dtype=np.float64).reshape(1, -1))
        outs = self.run_frames(1, xs)
        return [ca.DM(sp, o.ravel().tolist()) for sp, o in zip(self._sp_out, outs, strict=True)]
