"""Benchmark: OpenSim's passes over paths with several cylinders in C (``_multi_wrap_kernel.c``)
against the same passes in numpy (``path._NATIVE_MULTI = False``), side by side in one run.

rlu-run's static-optimisation setup (moment_arm_method "opensim": the 4 gastrocnemii over two
cylinders each, 72 frames, values only) and arm26's (one path over three objects, an ellipsoid
among them: the numpy passes either way): ``PathGeometry._wrapped_derivatives`` (the wrapped
paths' lengths and the two gradients of OpenSim's moment arms and speeds), the two variants
alternating, best of ``--repeat``; the outputs must be bit-identical (checked, printed).

The cylinder library is compiled into the cache first if it is not there (seconds). The
model's own functions are as ``musclesolve run`` has them (``compile="auto"``): the CasADi
function of the points and wrap-body poses (``wrap_inputs``), part of both timings, is CasADi's
virtual machine where the cache does not have it compiled.
Run: ``python benchmarks/multi_wrap.py [--repeat 20]``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def _case(case: str, repeat: int) -> None:
    from _trial import so_trial

    from musclesolve.model.dynamics import InverseDynamics
    from musclesolve.model.paths import PathGeometry
    from musclesolve.model.wrapping import path

    setup, model, kin = so_trial(case)
    geo = PathGeometry(model, InverseDynamics(model).kin, moment_arm_method=setup.moment_arm_method)
    qa = geo._q(kin.q)
    best = {True: np.inf, False: np.inf}
    out = {}
    for native in (True, False):  # warm up both
        path._NATIVE_MULTI = native
        geo._wrapped_derivatives(qa)
    for _ in range(repeat):
        for native in (True, False):
            path._NATIVE_MULTI = native
            t0 = time.perf_counter()
            res = geo._wrapped_derivatives(qa)
            best[native] = min(best[native], time.perf_counter() - t0)
            out[native] = res
    path._NATIVE_MULTI = True
    same = all(np.array_equal(a, b) for a, b in zip(out[True], out[False], strict=True))
    print(
        f"{case}: {len(geo._wrapped)} paths with several wrap objects, {qa.shape[0]} frames, "
        f"moment_arm_method {setup.moment_arm_method!r}: _wrapped_derivatives best of {repeat} "
        f"C passes {best[True] * 1e3:.2f} ms, numpy passes {best[False] * 1e3:.2f} ms "
        f"({best[False] / best[True]:.2f}x); outputs bit-identical: {same}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()
    from musclesolve.model.wrapping import _native

    if _native.compile_now() is None:
        raise SystemExit("the cylinder's C library could not be compiled (no C compiler?)")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    for case in ("rlu-run", "arm26"):
        _case(case, args.repeat)


if __name__ == "__main__":
    main()
