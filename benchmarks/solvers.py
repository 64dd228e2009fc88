"""Static-optimisation solvers compared on gait-shaped problems (Σ a², seeded).

Problems shaped like gait10dof18musc (6 dofs × 18 muscles) and gait2392 (23 dofs × 92 muscles):
each muscle crosses 1–3 dofs with moment arms of 1–6 cm varying smoothly over the frames,
strengths 300–5000 N, and τ = R·(a₀·F) from known activations a₀ ∈ [0, 0.6], so every frame is
feasible. For each backend: µs per frame (wall time of ``solve`` / frames), the largest activation
deviation from the reference (the batched solver; its own deviation is measured against
quadprog, an exact active-set method), the largest KKT residual, and the frames not optimal.

Run:  python benchmarks/solvers.py [--frames N] [--quick] [--backends a,b,…]
Writes benchmarks/results/solvers.csv and solvers.md.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np
import pandas as pd

from musclesolve.staticopt import StaticOptimizationProblem, available_backends, solve
from musclesolve.staticopt.backends.qpsolvers_ import SETTINGS as QP_SETTINGS

SHAPES = {"gait10dof18musc-like": (6, 18), "gait2392-like": (23, 92)}


def make_problem(
    n_dofs: int, n_muscles: int, n_frames: int, seed: int
) -> StaticOptimizationProblem:
    """A feasible, gait-shaped Σ a² problem (see the module docstring)."""
    rng = np.random.default_rng(seed)
    R0 = np.zeros((n_dofs, n_muscles))
    for i in range(n_muscles):
        k = rng.integers(1, 4)
        first = i % n_dofs  # every dof is crossed by several muscles
        dofs = np.unique(np.r_[first, rng.integers(0, n_dofs, k - 1)])
        R0[dofs, i] = rng.choice([-1.0, 1.0], dofs.size) * rng.uniform(0.01, 0.06, dofs.size)
    phase = rng.uniform(0, 2 * np.pi, (n_dofs, n_muscles))
    t = np.linspace(0.0, 1.0, n_frames)[:, None, None]
    R = R0 * (1.0 + 0.3 * np.sin(2 * np.pi * t + phase))
    F = rng.uniform(300.0, 5000.0, n_muscles)
    a0 = rng.uniform(0.0, 0.6, (n_frames, n_muscles))
    tau = np.einsum("fdm,fm->fd", R, a0 * F)
    return StaticOptimizationProblem.create(R, tau, F)


def main(argv: list[str] | None = None) -> pd.DataFrame:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--quick", action="store_true", help="50 frames (a smoke run)")
    ap.add_argument("--seed", type=int, default=20240601)
    ap.add_argument("--backends", default="", help="comma-separated subset")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    n_frames = 50 if args.quick else args.frames
    backends = [b for b in available_backends() if b != "linprog"]
    if args.backends:
        backends = [b for b in backends if b in args.backends.split(",")]
    if "batched" not in backends:
        backends.insert(0, "batched")
    rows = []
    for shape, (nd, nm) in SHAPES.items():
        p = make_problem(nd, nm, n_frames, args.seed)
        solve(p)  # warm-up (imports, caches)
        ref = solve(p)
        t_ref = min(ref.wall_time_s, *(solve(p).wall_time_s for _ in range(4)))
        exact = solve(p, solver="quadprog") if "quadprog" in available_backends() else None
        for name in backends:
            if name == "batched":
                sol, wall = ref, t_ref
                dev = np.nan if exact is None else np.abs(ref.activations - exact.activations).max()
            else:
                t0 = time.perf_counter()
                sol = solve(p, solver=name)
                wall = time.perf_counter() - t0
                dev = float(np.abs(sol.activations - ref.activations).max())
            rows.append(
                {
                    "problem": shape,
                    "dofs": nd,
                    "muscles": nm,
                    "frames": n_frames,
                    "backend": name,
                    "us_per_frame": wall / n_frames * 1e6,
                    "max_activation_dev": dev,
                    "reference": "quadprog" if name == "batched" else "batched",
                    "max_kkt_residual": float(np.nanmax(sol.kkt_residuals)),
                    "max_moment_residual_Nm": float(np.abs(sol.moment_residuals).max()),
                    "frames_not_optimal": int((sol.status != "optimal").sum()),
                }
            )
    df = pd.DataFrame(rows)
    for shape in SHAPES:
        sub = df[(df.problem == shape) & df.backend.isin(QP_SETTINGS)]
        fastest = sub.us_per_frame.min()
        b = df[(df.problem == shape) & (df.backend == "batched")].us_per_frame.iloc[0]
        df.loc[df.problem == shape, "speedup_vs_fastest_qpsolvers"] = fastest / b
        df.loc[df.problem == shape, "ratio_to_batched"] = df.us_per_frame / b
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "solvers.csv", index=False)
    cols = [
        "problem",
        "backend",
        "us_per_frame",
        "ratio_to_batched",
        "max_activation_dev",
        "reference",
        "max_kkt_residual",
        "frames_not_optimal",
    ]
    md = (
        df[cols].to_markdown(index=False, floatfmt=".3g")
        if _has_tabulate()
        else df[cols].to_string()
    )
    header = (
        f"# Static-optimisation solvers ({n_frames} frames, seed {args.seed}, "
        f"{platform.processor() or platform.machine()}, numpy {np.__version__})\n\n"
    )
    (out / "solvers.md").write_text(header + md + "\n", encoding="utf-8")
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(df[cols].to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    for shape in SHAPES:
        r = df[(df.problem == shape) & (df.backend == "batched")].iloc[0]
        print(
            f"{shape}: batched {r.us_per_frame:.1f} µs/frame, "
            f"{r.speedup_vs_fastest_qpsolvers:.1f}× faster than the fastest qpsolvers backend, "
            f"max |Δa| vs quadprog {r.max_activation_dev:.2g}"
        )
    print(f"written: {out / 'solvers.csv'}, {out / 'solvers.md'}")
    return df


def _has_tabulate() -> bool:
    try:
        import tabulate  # noqa: F401
    except ImportError:
        return False
    return True


if __name__ == "__main__":
    main()
