"""Benchmark: the cylinder's compiled kernels as C (compiled-function cache, ctypes) against
the same kernels in Numba, side by side in one run.

1. One geometry evaluation (lengths, lengthening speeds, every moment arm, all frames) of
   rlu-run (42 wrapped paths over cylinders) and arm26, alternating the two kernel sets,
   best of ``--repeat``; the outputs must be bit-identical (checked, printed).
2. A fresh process's first multi-object cylinder wrap (values and derivatives: the lane
   kernels and the axial iteration), from its start: with the C library from the cache
   (no Numba import) and with the Numba kernels (loaded from Numba's cache), alternating,
   best of 3.

The library is compiled into the cache first if it is not there (seconds). The model's own
functions are as ``musclesolve run`` has them (``compile="auto"``: from the cache when there).
Run: ``python benchmarks/cylinder_kernels.py [--repeat 10]``.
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

_FIRST_WRAP = """
import sys, time
t0 = time.perf_counter()
import numpy as np
from musclesolve.model import wrapping as W
from musclesolve.model.wrapping import _jet, cylinder
cylinder._NATIVE = sys.argv[1] == "c"
c = W.WrapCylinder(name="c", body="b", radius=0.02, length=0.2, quadrant="-y")
rng = np.random.default_rng(1)
p = _jet.Jet(np.array([[0.01, 0.05, 0.02]]), rng.normal(size=(1, 3, 4)))
s = _jet.Jet(np.array([[0.012, -0.05, -0.03]]), rng.normal(size=(1, 3, 4)))
t1 = time.perf_counter()
r = W.cylinder_wrap(c, p, s, single_wrap=False)
t2 = time.perf_counter()
assert r.active[0]
print(t1 - t0, t2 - t1, "numba" in sys.modules)
"""


def _geometry(case: str, repeat: int) -> None:
    import pandas as pd

    from musclesolve.io.osim import read_osim
    from musclesolve.model import PathGeometry
    from musclesolve.model.wrapping import cylinder

    model = read_osim(REF / case / "model.osim")
    names = list(model.coordinate_names)
    q = pd.read_csv(REF / case / "state_q.csv")[names].to_numpy()
    u = pd.read_csv(REF / case / "state_u.csv")[names].to_numpy()
    geo = PathGeometry(model)
    out, best = {}, {True: np.inf, False: np.inf}
    for native in (False, True):  # warm-up (the Numba kernels' load, CasADi's maps)
        cylinder._NATIVE = native
        out[native] = geo.evaluate(q, u)
    for _ in range(repeat):
        for native in (False, True):
            cylinder._NATIVE = native
            t0 = time.perf_counter()
            geo.evaluate(q, u)
            best[native] = min(best[native], time.perf_counter() - t0)
    cylinder._NATIVE = True
    same = all(np.array_equal(a, b) for a, b in zip(out[False], out[True], strict=True))
    print(
        f"{case:8} {len(q):6d} {best[False] * 1e3:12.2f} {best[True] * 1e3:12.2f} "
        f"{best[False] / best[True]:9.3f}×  {'bit-identical' if same else 'DIFFERENT'}"
    )


def main(repeat: int) -> None:
    from musclesolve.model.wrapping import _native

    if _native.compile_now() is None:
        sys.exit("no C compiler (or the cache is off): the C kernels cannot be compiled")
    print(f"load {os.getloadavg()[0]:.2f} (1 min)")
    print("one geometry evaluation [ms], best of", repeat, "alternating")
    print(f"{'case':8} {'frames':>6} {'Numba':>12} {'C':>12} {'Numba / C':>10}")
    for case in ("rlu-run", "arm26"):
        _geometry(case, repeat)
    print("fresh process: imports + first multi-object cylinder wrap [s], best of 3 alternating")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    best: dict[str, list[float]] = {"numba": [np.inf, np.inf], "c": [np.inf, np.inf]}
    imported = {}
    for _ in range(4):  # the first round warms Numba's cache and the OS file cache
        for kind in ("numba", "c"):
            r = subprocess.run(
                [sys.executable, "-c", _FIRST_WRAP, kind],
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
        print(f"  {kind:6} imports {imp:.3f} s, first wrap {call:.3f} s, numba imported: "
              f"{imported[kind]}")  # fmt: skip
    print(f"  first wrap Numba / C: {best['numba'][1] / best['c'][1]:.0f}×")
    print(f"load {os.getloadavg()[0]:.2f} (1 min)")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=10)
    main(ap.parse_args().repeat)
