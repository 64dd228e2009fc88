"""Benchmark: the ellipsoid's and the frames' compiled kernels as C (compiled-function cache,
ctypes) against the same kernels in Numba, side by side in one run.

1. One geometry evaluation (lengths, lengthening speeds, every moment arm, all frames) of
   arm26 (an ellipsoid and cylinders) and rlu-run (cylinders: only the frames' kernel
   changes) with each moment-arm method, alternating the two kernel
   sets, best of ``--repeat``; the outputs must be bit-identical (checked, printed). The
   cylinder's kernels are C in both (``cylinder._NATIVE``), only the ellipsoid's and the
   frames' change.
2. A fresh process's first ellipsoid wrap of arm26's geometry (imports, model read, one
   evaluation), from its start: with the C library from the cache (no Numba import) and with
   the Numba kernels (loaded from Numba's cache), alternating, best of 3.

The libraries are compiled into the cache first if they are not there (seconds). The model's
own functions are as ``musclesolve run`` has them (``compile="auto"``: from the cache when
there). Run: ``python benchmarks/ellipsoid_kernels.py [--repeat 10]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REF = Path(__file__).resolve().parents[1] / ".." / "shared" / "reference" / "opensim-4.6"

_FIRST = """
import sys, time
t0 = time.perf_counter()
import numpy as np
from musclesolve.io.osim import read_osim
from musclesolve.model import PathGeometry
from musclesolve.model.wrapping import ellipsoid, path
native = sys.argv[1] == "c"
ellipsoid._NATIVE = path._NATIVE_FRAMES = native
model = read_osim(sys.argv[2])
geo = PathGeometry(model)
q = np.zeros((5, len(model.coordinate_names))) + np.linspace(0.2, 1.2, 5)[:, None]
t1 = time.perf_counter()
geo.evaluate(q, q * 0.5)
t2 = time.perf_counter()
print(t1 - t0, t2 - t1, "numba" in sys.modules)
"""


def _switch(native: bool) -> None:
    from musclesolve.model.wrapping import ellipsoid, path

    ellipsoid._NATIVE = native
    path._NATIVE_FRAMES = native


def _geometry(case: str, method: str, repeat: int) -> None:
    import pandas as pd

    from musclesolve.io.osim import read_osim
    from musclesolve.model import PathGeometry

    model = read_osim(REF / case / "model.osim")
    names = list(model.coordinate_names)
    q = pd.read_csv(REF / case / "state_q.csv")[names].to_numpy()
    u = pd.read_csv(REF / case / "state_u.csv")[names].to_numpy()
    geo = PathGeometry(model, moment_arm_method=method)
    out, best = {}, {True: np.inf, False: np.inf}
    for native in (False, True):  # warm-up (the Numba kernels' load, CasADi's maps)
        _switch(native)
        out[native] = geo.evaluate(q, u)
    for _ in range(repeat):
        for native in (False, True):
            _switch(native)
            t0 = time.perf_counter()
            geo.evaluate(q, u)
            best[native] = min(best[native], time.perf_counter() - t0)
    _switch(True)
    diff = max(
        float(np.max(np.abs(a - b), initial=0.0))
        for a, b in zip(out[False], out[True], strict=True)
    )
    same = all(np.array_equal(a, b) for a, b in zip(out[False], out[True], strict=True))
    print(
        f"{case:8} {method:7} {len(q):6d} {best[False] * 1e3:10.2f} {best[True] * 1e3:10.2f} "
        f"{best[False] / best[True]:9.3f}×  "
        f"{'bit-identical' if same else f'DIFFERENT (max |Δ| {diff:.3g})'}"
    )


def main(repeat: int) -> None:
    from musclesolve.model.wrapping import _native

    if _native.compile_now() is None or _native.compile_ellipsoid_now() is None:
        sys.exit("no C compiler, SciPy's LAPACK not found, or the cache off: no C kernels")
    print(f"load {os.getloadavg()[0]:.2f} (1 min)")
    print("one geometry evaluation [ms], best of", repeat, "alternating")
    print(f"{'case':8} {'method':7} {'frames':>6} {'Numba':>10} {'C':>10} {'Numba / C':>10}")
    for case in ("arm26", "rlu-run"):  # rlu-run: cylinders only, the frames' kernel
        for method in ("exact", "opensim"):
            _geometry(case, method, repeat)
    print("fresh process: imports and model read + first arm26 evaluation [s], best of 3")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    best: dict[str, list[float]] = {"numba": [np.inf, np.inf], "c": [np.inf, np.inf]}
    imported = {}
    for _ in range(4):  # the first round warms Numba's cache and the OS file cache
        for kind in ("numba", "c"):
            r = subprocess.run(
                [sys.executable, "-c", _FIRST, kind, str(REF / "arm26" / "model.osim")],
                capture_output=True,
                text=True,
                check=True,
                env=env,
            )
            a, b, numba = r.stdout.split()
            best[kind] = [min(best[kind][0], float(a)), min(best[kind][1], float(b))]
            imported[kind] = numba
    for kind in ("numba", "c"):
        imp, call = best[kind]
        print(f"  {kind:6} imports + read {imp:.3f} s, first evaluation {call:.3f} s, "
              f"numba imported: {imported[kind]}")  # fmt: skip
    print(f"load {os.getloadavg()[0]:.2f} (1 min)")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=10)
    main(ap.parse_args().repeat)
