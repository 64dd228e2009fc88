"""What pandas would cost a run, and what writing a trial's tables costs without it.

A ``musclesolve run`` builds its tables as numpy :class:`musclesolve.table.Table` objects and
writes them with :mod:`musclesolve.io.table_files` (the CSV bytes and the Parquet frames pandas
writes), so it never imports pandas. Measured side by side in one run:

1. importing ``numpy`` against ``numpy, pandas`` in fresh processes (best of ``--repeat``,
   alternating): what the run saves;
2. a fresh ``musclesolve run`` of each case's ``setup_so_physiology_true.xml``: its wall time and
   whether pandas ended up in ``sys.modules`` (it must not);
3. writing one trial's tables (every ``TrialResults.tables()`` entry, CSV then Parquet) with
   ``table_files`` against pandas' ``to_csv`` / ``to_parquet`` of the same frames, in this
   process (pandas imported beforehand, its import not counted): best of ``--repeat``.

Run: ``python benchmarks/tables.py [--cases g10,g2392,rlu-run] [--repeat 5]`` (needs
../shared); writes ``benchmarks/results/tables.md``. Say the machine's load with the numbers.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REF = (ROOT / ".." / "shared" / "reference" / "opensim-4.6").resolve()


def _fresh(code: str) -> float:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
    return time.perf_counter() - t0


def import_cost(repeat: int) -> tuple[float, float]:
    """Best wall time [s] of ``import numpy`` and of ``import numpy, pandas``."""
    a, b = [], []
    for k in range(repeat):
        for code, out in (("import numpy", a), ("import numpy, pandas", b))[:: 1 if k % 2 else -1]:
            out.append(_fresh(code))
    return min(a), min(b)


def cli_run(setup: Path, out: Path) -> tuple[float, bool]:
    """Wall time [s] of a fresh CLI run of ``setup`` and whether it imported pandas."""
    code = (
        "import sys\nfrom musclesolve.cli import main\n"
        f"rc = main(['-q', 'run', {str(setup)!r}, '-o', {str(out)!r}])\n"
        "assert rc == 0, rc\nprint('pandas' in sys.modules)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    t0 = time.perf_counter()
    p = subprocess.run(
        [sys.executable, "-c", code], check=True, env=env, capture_output=True, text=True
    )
    return time.perf_counter() - t0, p.stdout.strip().splitlines()[-1] == "True"


def write_times(setup: Path, repeat: int) -> tuple[dict[str, tuple[float, float]], int]:
    """Best [s] of writing every table as CSV and as Parquet, ours and pandas'; the number of
    tables."""
    import pandas as pd  # noqa: F401  (the pandas variant: imported before timing)

    from musclesolve.io.table_files import write_csv, write_parquet
    from musclesolve.trial.run import run

    tables = run(setup, write=False).labelled.tables()
    frames = {k: t.to_pandas() for k, t in tables.items()}
    best = {"musclesolve": [float("inf")] * 2, "pandas": [float("inf")] * 2}
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for _ in range(repeat):
            t0 = time.perf_counter()
            for k, t in tables.items():
                write_csv(t, d / f"{k}.csv")
            t1 = time.perf_counter()
            for k, t in tables.items():
                write_parquet(t, d / f"{k}.parquet")
            t2 = time.perf_counter()
            for k, f in frames.items():
                f.to_csv(d / f"{k}.csv")
            t3 = time.perf_counter()
            for k, f in frames.items():
                f.to_parquet(d / f"{k}.parquet")
            t4 = time.perf_counter()
            for name, c, p in (
                ("musclesolve", t1 - t0, t2 - t1),
                ("pandas", t3 - t2, t4 - t3),
            ):
                best[name] = [min(best[name][0], c), min(best[name][1], p)]
    return {k: (v[0], v[1]) for k, v in best.items()}, len(tables)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="g10,g2392,rlu-run")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    load = os.getloadavg()[0]
    lines = [f"# tables without pandas (load {load:.1f} at the start, {os.cpu_count()} cores)", ""]
    np_s, pd_s = import_cost(args.repeat)
    lines += [
        f"import numpy {np_s:.3f} s, import numpy, pandas {pd_s:.3f} s: pandas costs "
        f"{pd_s - np_s:.3f} s (fresh processes, best of {args.repeat}, alternating)",
        "",
        "| case | fresh `musclesolve run` (best) | pandas imported | tables | CSV ours / pandas "
        "| Parquet ours / pandas |",
        "|---|---:|:---:|---:|---:|---:|",
    ]
    for case in args.cases.split(","):
        setup = REF / case / "setup_so_physiology_true.xml"
        with tempfile.TemporaryDirectory() as tmp:
            runs = [cli_run(setup, Path(tmp) / f"out{k}") for k in range(args.repeat)]
        wall = min(t for t, _ in runs)
        imported = any(p for _, p in runs)
        w, n = write_times(setup, args.repeat)
        (oc, op), (pc, pp) = w["musclesolve"], w["pandas"]
        lines.append(
            f"| {case} | {wall:.3f} s | {'yes' if imported else 'no'} | {n} | "
            f"{1e3 * oc:.1f} / {1e3 * pc:.1f} ms ({pc / oc:.2f}×) | "
            f"{1e3 * op:.1f} / {1e3 * pp:.1f} ms ({pp / op:.2f}×) |"
        )
    lines += ["", f"load at the end {os.getloadavg()[0]:.1f}"]
    text = "\n".join(lines) + "\n"
    print(text)
    res = ROOT / "benchmarks" / "results"
    res.mkdir(parents=True, exist_ok=True)
    (res / "tables.md").write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
