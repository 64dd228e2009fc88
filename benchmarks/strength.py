"""Benchmark: rigid-tendon muscle strength over each OpenSim reference trial (µs per frame).

Times :func:`musclesolve.muscles.strength.muscle_strength` (``rigid_tendon`` and
``rigid_tendon_passive``, ``projection="opensim46"``) on the g10 (Millard2012) and g2392
(Thelen2003) reference trials, best of N repeats (the machine may be shared), for

* ``fast``: the tabulated Bézier evaluation (:mod:`musclesolve.muscles.bezier`), parameters
  and curves cached per muscle list — the default;
* ``before``: every Bézier curve evaluated by the safeguarded Newton iteration
  (``BezierCurveSet.reference_value``, the evaluation used before the tables) and the
  parameters, curves and checks rebuilt on every call, as before;

and the largest difference between the two strengths relative to F0. Also prints the
one-off cost of the first call (curve tables built). Writes benchmarks/results/strength.{csv,md}.
Run: ``python benchmarks/strength.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from musclesolve.muscles import bezier, strength
from musclesolve.muscles.parameters import MuscleParameters, muscle_parameters_from_element

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / ".." / "shared" / "reference" / "opensim-4.6"
RESULTS = ROOT / "benchmarks" / "results"
TAGS = ("Millard2012EquilibriumMuscle", "Thelen2003Muscle", "DeGrooteFregly2016Muscle")


def _case(case: str) -> tuple[list[MuscleParameters], np.ndarray, np.ndarray]:
    root = ET.parse(REF / case / "model.osim").getroot()
    els = {e.get("name"): e for e in root.iter() if e.tag in TAGS}
    L = pd.read_csv(REF / case / "mtu_length_m.csv")
    names = list(L.columns[1:])
    Ld = pd.read_csv(REF / case / "mtu_lengthening_speed_mps.csv")[names].to_numpy()
    return [muscle_parameters_from_element(els[n]) for n in names], L[names].to_numpy(), Ld


def _best(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def _clear_caches() -> None:
    strength._BY_ID.clear()
    strength._BY_VALUE.clear()


class _Before:
    """Context: the Bézier reference path and no caching (rebuilt per call), as before."""

    def __enter__(self) -> None:
        self._evaluate = bezier.BezierCurveSet._evaluate
        self._prepared = strength._prepared
        setattr(  # noqa: B010
            bezier.BezierCurveSet, "_evaluate", lambda s, x, order: s.reference_value(x, order)
        )

        def rebuilt(params: list[MuscleParameters]) -> strength._Prepared:
            _clear_caches()
            return self._prepared(params)

        setattr(strength, "_prepared", rebuilt)  # noqa: B010

    def __exit__(self, *exc: object) -> None:
        setattr(bezier.BezierCurveSet, "_evaluate", self._evaluate)  # noqa: B010
        setattr(strength, "_prepared", self._prepared)  # noqa: B010
        _clear_caches()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=30, help="repeats per timing (best is kept)")
    args = ap.parse_args()
    rows = []
    print(
        f"{'trial':6} {'mode':21} {'frames':>6} {'muscles':>7} {'first call ms':>13} "
        f"{'before µs/frame':>15} {'fast µs/frame':>13} {'speed-up':>8} {'max |Δ|/F0':>10}"
    )
    for case in ("g10", "g2392"):
        params, L, Ld = _case(case)
        f0 = np.array([p.max_isometric_force for p in params])
        n = L.shape[0]
        for mode in ("rigid_tendon", "rigid_tendon_passive"):

            def run(
                mode: str = mode, p: list = params, L: np.ndarray = L, Ld: np.ndarray = Ld
            ) -> strength.MuscleStrength:
                return strength.muscle_strength(mode, p, L, Ld, projection="opensim46")

            _clear_caches()
            bezier._TABLE_CACHE.clear()
            t0 = time.perf_counter()
            fast = run()
            first = time.perf_counter() - t0
            fast_s = _best(run, args.repeat)
            with _Before():
                before = run()
                before_s = _best(run, max(3, args.repeat // 10))
            diff = max(
                float(np.max(np.abs(fast.strength - before.strength) / f0)),
                float(np.max(np.abs(fast.passive_force - before.passive_force) / f0)),
            )
            row = {
                "trial": case,
                "mode": mode,
                "frames": n,
                "muscles": len(params),
                "first_call_ms": first * 1e3,
                "before_us_per_frame": before_s / n * 1e6,
                "fast_us_per_frame": fast_s / n * 1e6,
                "speed_up": before_s / fast_s,
                "max_abs_diff_over_F0": diff,
            }
            rows.append(row)
            print(
                f"{case:6} {mode:21} {n:6d} {len(params):7d} {first * 1e3:13.1f} "
                f"{row['before_us_per_frame']:15.1f} {row['fast_us_per_frame']:13.2f} "
                f"{row['speed_up']:7.0f}× {diff:10.1e}"
            )
    RESULTS.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame(rows)
    df.to_csv(RESULTS / "strength.csv", index=False)
    lines = ["| " + " | ".join(df.columns) + " |", "|" + "---|" * len(df.columns)]
    for r in df.itertuples(index=False):
        lines.append(
            "| " + " | ".join(f"{v:.3g}" if isinstance(v, float) else str(v) for v in r) + " |"
        )
    (RESULTS / "strength.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
