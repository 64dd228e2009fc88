"""Figures and report of one trial: time per trial against the 1 s budget (issues #16, #18).

Times exactly what a default ``musclesolve run`` draws: every PNG figure of
:func:`musclesolve.report.figures.figure_pngs` (``muscle_forces``, ``activations``,
``moments``, ``checks``) and the HTML report, which embeds those same PNG bytes (checked
here: it re-renders nothing). Cases: the OpenSim 4.6 reference trials gait10dof18musc (g10),
gait2392 (g2392) and RajagopalLaiUhlrich2023 (rlu-run) from ``../shared``, each solved once in
this process (``run(setup, write=False)``).

Per case and figure: build (the figure objects) and render (PNG bytes), best of
``--repeats`` wall times, after one warm-up (fonts loaded). ``--against REV`` also times the
figures module of the git revision ``REV`` (``git show REV:src/musclesolve/report/figures.py``,
run against this tree's other modules), alternating with this tree's in every repeat, so that
both see the same machine load; the ratio is printed.

``--cli``: what the figures and the report add to a whole ``musclesolve run`` of each case's
SO setup (default outputs, into a temporary folder), as fresh processes side by side in one
run, ``--repeats`` times in turn: the command line as it is (``figure_process="auto"``: the
figures drawn by a child process started with the run,
:mod:`musclesolve.report.figure_process`, on two or more CPUs), the same with the child always
(``True``) and never (``False``, as before), and the same run without the formats "figures"
and "report". Each process is the command, ``musclesolve.cli.main()`` of ``musclesolve -q
run …`` (its process ends without the interpreter's teardown, as the command's); the formats
are set by wrapping the setup reader (an OpenSim setup XML has no formats of its own) and the
drawing by wrapping ``run``, identically for every variant. Prints per case the median and
best wall times, the medians' differences to the run without figures (the budget of issue
#18: ≤ 1 s), and the CPU time of the run's process and of it and its children (the figure
process). No background compile is started (``MUSCLESOLVE_BACKGROUND_COMPILE=0`` unless set).

Run: ``python benchmarks/figures.py [--cases g10 g2392 rlu-run] [--repeats 3] [--against main]``
or ``python benchmarks/figures.py --cli [--cases …] [--repeats 5] [--busy N]`` (``--busy``: N
processes spinning beside the timed runs, a loaded machine).
"""

from __future__ import annotations

import argparse
import base64
import os
import subprocess
import sys
import time
import types
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = (ROOT / ".." / "shared" / "reference" / "opensim-4.6").resolve()
CASES = ("g10", "g2392", "rlu-run")


def module_at(rev: str) -> Any:
    """The figures module of git revision ``rev``, loaded under its own name."""
    code = subprocess.run(
        ["git", "show", f"{rev}:src/musclesolve/report/figures.py"],
        cwd=ROOT,
        capture_output=True,
        check=True,
        text=True,
    ).stdout
    name = f"musclesolve.report._figures_{rev.replace('/', '_')}"
    mod = types.ModuleType(name)
    mod.__file__ = f"{rev}:src/musclesolve/report/figures.py"
    sys.modules[name] = mod
    exec(compile(code, mod.__file__, "exec"), mod.__dict__)
    if "pil_kwargs={" in code and "rgba_png_bytes(rgba" in code:
        # a revision from before the numpy/zlib PNG writer: it encoded with PIL, as it did
        mod.rgba_png_bytes = pil_rgba_png_bytes
    return mod


def pil_rgba_png_bytes(rgba: Any, *, dpi: float, pil_kwargs: Any = None) -> bytes:
    """The PNG writer of the revisions before the numpy/zlib one (``io/figures.py`` up to
    df856db): PIL, with matplotlib's "Software" text chunk and the dpi."""
    import io

    import matplotlib
    import numpy as np
    from PIL import Image, PngImagePlugin

    rgba = np.require(rgba, dtype=np.uint8, requirements="C")
    image = Image.frombuffer("RGBA", (rgba.shape[1], rgba.shape[0]), rgba, "raw", "RGBA", 0, 1)
    kw = dict(pil_kwargs or {})
    kw["pnginfo"] = info = PngImagePlugin.PngInfo()
    info.add_text(
        "Software", f"Matplotlib version{matplotlib.__version__}, https://matplotlib.org/"
    )
    buf = io.BytesIO()
    image.save(buf, format="png", dpi=(dpi, dpi), **kw)
    return buf.getvalue()


def time_figures(mod: Any, r: Any) -> dict[str, tuple[float, float, int]]:
    """Per figure: (build [s], render [s], PNG bytes), as ``mod.figure_pngs`` draws it; CPU
    time of this process (on a loaded machine the wall time includes waiting for a core)."""
    import matplotlib

    from musclesolve.io.figures import png_bytes, rgba_png_bytes

    out = {}
    kw: dict[str, Any] = {"dpi": mod.DPI}
    drawings = getattr(mod, "DRAWINGS", None)  # since the Figure-less PNGs: what is drawn
    for name, build in (drawings or mod.FIGURES).items():
        with matplotlib.rc_context(mod._RC):
            t0 = time.process_time()
            fig = build(r)
            t1 = time.process_time()
            if drawings and mod.rgba_png_bytes is pil_rgba_png_bytes:  # an older revision's
                png = pil_rgba_png_bytes(fig.rgba(), **kw, pil_kwargs={"compress_level": 1})
            elif drawings:
                png = rgba_png_bytes(fig.rgba(), **kw, compress_level=1)
            else:
                png = png_bytes(fig, **kw, pil_kwargs={"compress_level": 1})
            t2 = time.process_time()
        out[name] = (t1 - t0, t2 - t1, len(png))
    return out


def fresh_process(r: Any, rev: str | None) -> tuple[float, float]:
    """(wall, CPU) [s] of the first ``figure_pngs`` of ``r`` in a new process (of this tree's
    module, or of git revision ``rev``'s), matplotlib's import (lazy in both) and the fonts
    included; the results are unpickled (their modules imported) before the clock starts."""
    import pickle

    load = (
        "from musclesolve.report import figures as mod"
        if rev is None
        else f"sys.path.insert(0, {str(ROOT / 'benchmarks')!r}); import figures as B; "
        f"mod = B.module_at({rev!r})"
    )
    code = (
        "import os, pickle, sys, time; os.environ.setdefault('MPLBACKEND', 'Agg');"
        "r = pickle.loads(sys.stdin.buffer.read());"
        f"{load}; w, c = time.perf_counter(), time.process_time(); mod.figure_pngs(r);"
        "print(time.perf_counter() - w, time.process_time() - c)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], input=pickle.dumps(r), capture_output=True, check=True
    ).stdout.split()
    return float(out[0]), float(out[1])


#: --cli variants: (label, formats or None for the default, draw in a child process)
CLI_VARIANTS = (
    ("figures (as the CLI)", None, "auto"),
    ("figures (child)", None, True),
    ("figures (in process)", None, False),
    ("no figures/report", ("sto", "csv", "parquet", "summary"), "auto"),
)

_CLI_DRIVER = """
import atexit, dataclasses, json, sys, time
atexit.register(lambda: print("cpu", time.process_time(), file=sys.stderr))
import musclesolve.trial.run as R
from musclesolve import cli
formats, child = json.loads(sys.argv[1]), json.loads(sys.argv[2])
read, run = R.read_any_setup, R.run
if formats is not None:
    R.read_any_setup = lambda p: dataclasses.replace(
        read(p), output_formats=tuple(formats), output_formats_given=True)
R.run = lambda *a, **k: run(*a, **{**k, "figure_process": child})
sys.argv = ["musclesolve", "-q", "run", sys.argv[3], "-o", sys.argv[4]]
sys.exit(cli.main())  # as the command: the run ends without the interpreter's teardown
"""


def cli_times(cases: list[str], repeats: int, busy: int = 0) -> int:
    """The ``--cli`` mode (module docstring); ``busy`` processes spin on the cores while the
    timed runs go (a loaded machine, the same for every variant)."""
    import shutil
    import statistics
    import tempfile

    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.setdefault("MPLBACKEND", "Agg")
    # no compile of the model's functions in the background while timing (the same in every
    # variant: the cache is looked up, a missing library means the interpreted function)
    env.setdefault("MUSCLESOLVE_BACKGROUND_COMPILE", "0")
    walls: dict[tuple[str, str], list[float]] = {}
    cpus: dict[tuple[str, str], list[tuple[float, float]]] = {}
    files: dict[tuple[str, str], int] = {}
    print(f"load average at start {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    tmp = Path(tempfile.mkdtemp(prefix="ms_figs_cli_"))
    spinners: list[subprocess.Popen[bytes]] = []
    try:
        for case in cases:  # one untimed run per case: Numba's and CasADi's caches filled
            setup = REFERENCE / case / "setup_so_physiology_true.xml"
            _cli_run(env, setup, tmp / "warm", None, False)
        spinners += [
            subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy)
        ]
        if busy:
            print(f"{busy} busy loop(s) started beside the timed runs")
        for _ in range(repeats):
            for case in cases:
                setup = REFERENCE / case / "setup_so_physiology_true.xml"
                for k, (label, fmts, child) in enumerate(CLI_VARIANTS):
                    out = tmp / f"{case}-{k}"
                    w, cpu, cpu_all = _cli_run(env, setup, out, fmts, child)
                    walls.setdefault((case, label), []).append(w)
                    cpus.setdefault((case, label), []).append((cpu, cpu_all))
                    files[(case, label)] = len(list(out.iterdir()))
                    shutil.rmtree(out)
        print(f"load average at end {os.getloadavg()[0]:.1f}")
        base = CLI_VARIANTS[-1][0]
        for case in cases:
            med_base = statistics.median(walls[(case, base)])
            print(f"\n{case}: `musclesolve run` wall time, {repeats} fresh processes each")
            print(f"  {'formats':<22} {'wall: median':>12} {'best':>5} {'added':>6}   "
                  f"{'CPU: process':>12} {'added':>6} {'+ children':>10} {'files':>5}")  # fmt: skip
            cpu_base = statistics.median(c for c, _ in cpus[(case, base)])
            for label, _, _ in CLI_VARIANTS:
                ws = walls[(case, label)]
                med = statistics.median(ws)
                cpu = statistics.median(c for c, _ in cpus[(case, label)])
                cpu_all = statistics.median(c for _, c in cpus[(case, label)])
                diff = "" if label == base else f"{med - med_base:+.2f}"
                cdiff = "" if label == base else f"{cpu - cpu_base:+.2f}"
                print(f"  {label:<22} {med:>12.2f} {min(ws):>5.2f} {diff:>6}   {cpu:>12.2f} "
                      f"{cdiff:>6} {cpu_all:>10.2f} {files[(case, label)]:>5}")  # fmt: skip
            print("  (added: the median's difference to the run without figures and report [s]; "
                  "the budget of issue #18 is 1 s)")  # fmt: skip
    finally:
        for sp in spinners:
            sp.kill()
            sp.wait()
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


def _cli_run(
    env: dict[str, str], setup: Path, out: Path, fmts: Any, child: bool | str
) -> tuple[float, float, float]:
    """Of one fresh ``musclesolve run`` process (start-up included): wall time, the process's
    CPU time and the CPU time of it and its children (the figure process) [s]."""
    import json

    t0, c0 = time.perf_counter(), os.times()
    done = subprocess.run(
        [sys.executable, "-c", _CLI_DRIVER, json.dumps(fmts), json.dumps(child),
         str(setup), str(out)],
        env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    wall, c1 = time.perf_counter() - t0, os.times()
    cpu = float(done.stderr.split("cpu ")[-1].split()[0])
    return (
        wall,
        cpu,
        (c1.children_user + c1.children_system) - (c0.children_user + c0.children_system),
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--against", default=None, help="a git revision to time side by side")
    ap.add_argument("--cli", action="store_true", help="time whole `musclesolve run` processes")
    ap.add_argument(
        "--busy", type=int, default=0, help="with --cli: processes spinning beside the runs"
    )
    args = ap.parse_args()
    if args.cli:
        return cli_times(args.cases, args.repeats, args.busy)
    os.environ.setdefault("MPLBACKEND", "Agg")
    import logging

    logging.getLogger("musclesolve").setLevel(logging.WARNING)
    from musclesolve.report import figures as F
    from musclesolve.report.html import report_html
    from musclesolve.trial.run import run

    mods = {"this tree": F}
    if args.against:
        mods[args.against] = module_at(args.against)
    print(f"load average at start {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for case in args.cases:
        r = run(REFERENCE / case / "setup_so_physiology_true.xml", write=False)
        best: dict[str, dict[str, list[float]]] = {m: {} for m in mods}
        sizes: dict[str, dict[str, int]] = {m: {} for m in mods}
        whole = {m: (float("inf"), float("inf")) for m in mods}
        for mod in mods.values():  # warm-up: fonts, caches
            mod.figure_pngs(r, **({"reuse": False} if "reuse" in _params(mod) else {}))
        for _ in range(args.repeats):
            for label, mod in mods.items():
                for name, (b, d, n) in time_figures(mod, r).items():
                    cur = best[label].setdefault(name, [float("inf")] * 2)
                    best[label][name] = [min(cur[0], b), min(cur[1], d)]
                    sizes[label][name] = n
                w0, c0 = time.perf_counter(), time.process_time()
                pngs = mod.figure_pngs(r, **({"reuse": False} if "reuse" in _params(mod) else {}))
                w, c = time.perf_counter() - w0, time.process_time() - c0
                whole[label] = (min(whole[label][0], w), min(whole[label][1], c))
        cold = {label: (float("inf"), float("inf")) for label in mods}
        for _ in range(args.repeats):  # fresh processes, alternating: the best of each
            for label in mods:
                w, c = fresh_process(r, None if label == "this tree" else label)
                cold[label] = (min(cold[label][0], w), min(cold[label][1], c))
        t0 = time.perf_counter()
        text = report_html(r, figures=pngs)
        rep = time.perf_counter() - t0
        embedded = all(base64.b64encode(p).decode("ascii") in text for p in pngs.values())
        s = r.solution
        print(
            f"\n{case}: {len(s.muscle_names)} muscles, {len(s.dof_names)} dofs, {s.n_frames} "
            f"frames (load {os.getloadavg()[0]:.1f})"
        )
        print(
            f"  {'CPU time':<14} {'code':<10} {'build [s]':>9} {'render [s]':>10} {'PNG [kB]':>9}"
        )
        for name in F.FIGURES:
            for label in mods:
                b, d = best[label].get(name, (float("nan"), float("nan")))
                kb = sizes[label].get(name, 0) / 1e3
                print(f"  {name:<14} {label[:10]:<10} {b:>9.3f} {d:>10.3f} {kb:>9.0f}")
        for label in mods:
            w, c = whole[label]
            print(
                f"  {'figure_pngs':<14} {label[:10]:<10} wall {w:.3f} s, CPU {c:.3f} s (all "
                "figures as a run draws them; the budget is 1 s)"
            )
        for label, (w, c) in cold.items():
            print(
                f"  {'fresh process':<14} {label[:10]:<10} wall {w:.3f} s, CPU {c:.3f} s (the "
                "first figures after start-up, matplotlib's import and the fonts included; "
                "best of --repeats)"
            )
        if args.against:
            (wa, ca), (wt, ct) = whole[args.against], whole["this tree"]
            print(f"  {args.against} / this tree: {wa / wt:.1f}× (wall), {ca / ct:.1f}× (CPU)")
        print(
            f"  report (html) {rep:.3f} s; embeds the PNG bytes as they are (no re-render): "
            f"{embedded}"
        )
    return 0


def _params(mod: Any) -> tuple[str, ...]:
    import inspect

    return tuple(inspect.signature(mod.figure_pngs).parameters)


if __name__ == "__main__":
    sys.exit(main())
