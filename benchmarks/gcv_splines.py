"""OpenSim's coordinate processing and GCV splines: the vectorised routines against the loops
they replaced, side by side in one process, on the three SO trials' own inputs.

For each case (its ``motion.mot`` with the setup's cut-off, and its ``grf.mot``), best of
``--repeat`` each, alternating:

- BASIS and PREP of GCVSPL (:mod:`musclesolve.signal.gcvspline`) against the element loops
  kept in ``tests/test_gcvspline.py``: the quintic fit of the filtered coordinates (as
  OpenSim's GCVSplineSet) and the cubic fit of the ground reactions (ExternalForce);
- SPLDER (first derivative at every row of the filtered table, as the AnalyzeTool's speeds)
  against the general recurrence (``_splder_general``: the evaluation before the interior
  path);
- ``lowpass_iir`` against the per-sample loop kept in ``tests/test_opensim_signal.py``.

Every pair must give the same bits (checked, printed). Run from the repository root:
``python benchmarks/gcv_splines.py [--repeat 7]`` (needs ../shared); writes
``benchmarks/results/gcv_splines.md``. Say the machine's load with the numbers.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import timeit
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REF = (ROOT / ".." / "shared" / "reference" / "opensim-4.6").resolve()
sys.path.insert(0, str(ROOT))

from tests.test_gcvspline import _basis_loop, _prep_loop  # noqa: E402
from tests.test_opensim_signal import _lowpass_iir_loop  # noqa: E402

from musclesolve.io.storage import read_storage  # noqa: E402
from musclesolve.signal import gcvspline as g  # noqa: E402
from musclesolve.signal.opensim import lowpass_iir, pad, resample  # noqa: E402


def _best(f: Callable[[], object], repeat: int) -> float:
    f()
    return min(timeit.repeat(f, number=1, repeat=repeat)) * 1e3


def _pair(
    label: str, new: Callable[[], object], old: Callable[[], object], repeat: int, same: bool
) -> list[str]:
    t_old, t_new = [], []
    for _ in range(repeat):  # alternate the two, one call each, best of all
        t_old.append(_best(old, 1))
        t_new.append(_best(new, 1))
    a, b = min(t_old), min(t_new)
    return [label, f"{a:.2f}", f"{b:.2f}", f"{a / b:.1f}×", "yes" if same else "NO"]


def _filtered(case: str) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The coordinates as OpenSim's AnalyzeTool filters them (pad, resample if needed)."""
    xml = (REF / case / "setup_so_physiology_true.xml").read_text()
    fc = float(re.search(r"<lowpass_cutoff_frequency_for_coordinates>(.*?)<", xml).group(1))  # type: ignore[union-attr]
    st = read_storage(REF / case / "motion.mot")
    t, x = pad(st.time, st.columns(st.labels), st.time.size // 2)
    dt = float(np.min(np.diff(t)))
    if (t[-1] - t[0]) / (t.size - 1) - dt > np.finfo(float).eps:
        t, x = resample(t, x, dt)
    return t, x, dt, fc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="g10,g2392,rlu-run")
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    rows = []
    for case in args.cases.split(","):
        t, x, dt, fc = _filtered(case)
        y = lowpass_iir(x, dt, fc)
        rows.append(
            _pair(
                f"{case} lowpass_iir, {x.shape[0]} rows × {x.shape[1]} columns",
                partial(lowpass_iir, x, dt, fc),
                partial(_lowpass_iir_loop, x, dt, fc),
                args.repeat,
                np.array_equal(y, _lowpass_iir_loop(x, dt, fc)),
            )
        )
        grf = read_storage(REF / case / "grf.mot")
        for label, tt, m in (
            ("coordinates, m = 3", t, 3),
            ("ground reactions, m = 2", grf.time, 2),
        ):
            xl = np.concatenate([[0.0], tt])
            wl = np.ones(tt.size + 1)
            lx, lw = xl.tolist(), wl.tolist()
            B, bl = g._basis(m, xl)
            Bo, blo = _basis_loop(m, lx)
            WE, el = g._prep(m, xl, wl)
            WEo, elo = _prep_loop(m, lx, lw)
            rows.append(
                _pair(
                    f"{case} BASIS, {label}, n = {tt.size}",
                    partial(g._basis, m, xl),
                    partial(_basis_loop, m, lx),
                    args.repeat,
                    np.array_equal(B, np.asarray(Bo)) and bl == blo,
                )
            )
            rows.append(
                _pair(
                    f"{case} PREP, {label}, n = {tt.size}",
                    partial(g._prep, m, xl, wl),
                    partial(_prep_loop, m, lx, lw),
                    args.repeat,
                    np.array_equal(WE, np.asarray(WEo)) and el == elo,
                )
            )
        s = g.gcvspl(t, y, half_order=3)
        lv = np.searchsorted(s.x, t, side="right")
        z = g._splder(1, 3, s.x, s.coefficients, t)
        z_old = g._splder_general(1, 3, s.x, s.coefficients, t, lv)
        rows.append(
            _pair(
                f"{case} SPLDER 1st derivative, {t.size} points × {y.shape[1]} columns",
                partial(g._splder, 1, 3, s.x, s.coefficients, t),
                partial(g._splder_general, 1, 3, s.x, s.coefficients, t, lv),
                args.repeat,
                np.array_equal(z, z_old),
            )
        )
    load = os.getloadavg()[0]
    head = f"load {load:.1f}; best of {args.repeat}, alternating; times in ms"
    table = [
        "| routine | before (loop) | after | ratio | same bits |",
        "|---|---:|---:|---:|---|",
        *("| " + " | ".join(r) + " |" for r in rows),
    ]
    text = "\n".join([head, "", *table]) + "\n"
    print(text)
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "gcv_splines.md").write_text(text)


if __name__ == "__main__":
    main()
