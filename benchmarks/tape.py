"""Benchmark: a model's CasADi functions on the tape interpreter vs compiled C vs CasADi's VM.

For each case (``../shared/reference/opensim-4.6/<case>``: g10, g2392, rlu-run) the functions a
static-optimisation trial evaluates (inverse dynamics, muscle–tendon geometry; with ``--jr`` the
joint-reaction functions too), built symbolically, then evaluated over the trial's frames in
one process, side by side (best of ``--repeat``):

- **vm**: CasADi's virtual machine (``Function.map``; what ``compile=False`` does);
- **compiled**: CasADi's C compiled by gcc (``-O1``, the compiled-function cache's default
  flags), loaded from the cache or compiled now (the compile time is printed: for
  RajagopalLaiUhlrich2023's geometry about 2 min and up to 8.7 GB of memory);
- **tape**: the tape interpreter (``musclesolve.model.tape``), with the time to extract the tape.

Each row says whether the tape's outputs equal the other two bit for bit. Functions of
``tape.MIN_INSTRUCTIONS`` instructions or more run on the tape by default (``*`` in the table).

Run: ``python benchmarks/tape.py [--cases g10 g2392 rlu-run] [--jr] [--repeat 7]``.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import numpy as np


def _best(fn: Any, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def _functions(case: str, jr: bool) -> tuple[list[Any], int, Any]:
    """The trial's symbolic functions, its frame count and kinematics."""
    from _trial import so_trial

    from musclesolve.model.dynamics import InverseDynamics
    from musclesolve.model.paths import PathGeometry

    setup, model, kin = so_trial(case)
    idyn = InverseDynamics(model, compile=False)
    geo = PathGeometry(model, idyn.kin, moment_arm_method=setup.moment_arm_method, compile=False)
    fns = [idyn.function, geo.geometry_function]
    if jr:
        from musclesolve.contact.joint_reaction import JointReactionAnalysis

        jra = JointReactionAnalysis(model, compile=False)
        fns += [jra._body_fn, idyn._mass_function()]
    return fns, kin.time.size, kin


def _inputs(f: Any, nf: int, kin: Any) -> list[np.ndarray]:
    """The trial's q and u where the function takes them, else smooth generic values."""
    out = []
    for i in range(f.n_in()):
        n = f.nnz_in(i)
        name = f.name_in(i)
        if name == "q" and n == kin.q.shape[1]:
            out.append(np.ascontiguousarray(kin.q))
        elif name == "u" and n == kin.u.shape[1]:
            out.append(np.ascontiguousarray(kin.u))
        else:
            k = np.arange(n)[None, :]
            fr = np.arange(nf)[:, None]
            out.append(np.ascontiguousarray(0.3 * np.sin(1.0 + 0.7 * k + 0.01 * fr)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=["g10", "g2392", "rlu-run"])
    ap.add_argument("--jr", action="store_true", help="also the joint-reaction functions")
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()

    from musclesolve.model import compiled
    from musclesolve.model import tape as T

    lib = T.vm_library(True)
    if lib is None:
        raise SystemExit("no C compiler: the tape interpreter cannot be built")
    rows = []
    for case in args.cases:
        fns, nf, kin = _functions(case, args.jr)
        for f in fns:
            if f.class_name() != "SXFunction":
                continue
            ins = _inputs(f, nf, kin)
            t0 = time.perf_counter()
            tp = T.TapeFunction(T.tape_of(f), lib)
            extract_s = time.perf_counter() - t0
            os.environ["MUSCLESOLVE_TAPE"] = "0"  # the compiled library, not the tape
            try:
                t0 = time.perf_counter()
                c = compiled.compile_function(f, fallback=False)
                compile_s = time.perf_counter() - t0
            finally:
                del os.environ["MUSCLESOLVE_TAPE"]
            res = {}
            times = {}
            for label, g in (("vm", f), ("compiled", c), ("tape", tp)):
                cache: dict[Any, Any] = {}
                res[label] = compiled.evaluate(g, nf, *ins, cache=cache)
                times[label] = _best(
                    lambda g=g, cache=cache, nf=nf, ins=ins: compiled.evaluate(
                        g, nf, *ins, cache=cache
                    ),
                    args.repeat,
                )
            same = {
                k: all(
                    np.array_equal(a, b, equal_nan=True)
                    for a, b in zip(res["tape"], res[k], strict=True)
                )
                for k in ("vm", "compiled")
            }
            rows.append(
                (
                    case,
                    f.name(),
                    f.n_instructions(),
                    nf,
                    times,
                    extract_s,
                    compile_s,
                    same,
                    f.n_instructions() >= T.MIN_INSTRUCTIONS,
                )
            )
            print(
                f"{case:8s} {f.name():18s} {f.n_instructions():>7d} instr {nf:>4d} frames | "
                f"vm {times['vm'] * 1e3:8.3f} ms | compiled {times['compiled'] * 1e3:8.3f} ms "
                f"(compile {compile_s:6.1f} s) | tape {times['tape'] * 1e3:8.3f} ms "
                f"(extract {extract_s:5.2f} s) | compiled/tape "
                f"{times['compiled'] / times['tape']:5.2f}x | equal vm {same['vm']}, "
                f"compiled {same['compiled']}",
                flush=True,
            )
    print()
    print(
        "| case | function | instructions | frames | VM ms | compiled ms | tape ms | "
        "compiled / tape | tape bit-equal to VM, compiled |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for case, name, n, nf, t, _ex, _cs, same, default in rows:
        star = "*" if default else ""
        print(
            f"| {case} | {name}{star} | {n} | {nf} | {t['vm'] * 1e3:.3f} | "
            f"{t['compiled'] * 1e3:.3f} | {t['tape'] * 1e3:.3f} | "
            f"{t['compiled'] / t['tape']:.2f}× | {same['vm']}, {same['compiled']} |"
        )
    print(f"\n* ≥ {T.MIN_INSTRUCTIONS} instructions: on the tape by default")


if __name__ == "__main__":
    main()
