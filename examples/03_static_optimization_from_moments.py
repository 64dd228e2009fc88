"""Static optimisation after someone else's net-moment analysis: moments and moment arms in,
muscle forces out — the library call, on a small made-up problem (two joints, four muscles).

Run: ``python examples/03_static_optimization_from_moments.py``
"""

from __future__ import annotations

import numpy as np

import musclesolve as ms
from musclesolve.staticopt import MinMax, Power

# One second at 100 Hz: a knee and an ankle moment [N·m] (time first).
t = np.linspace(0.0, 1.0, 101)
moments = np.column_stack([30 * np.sin(2 * np.pi * t), -60 * np.sin(np.pi * t) ** 2])

# Moment arms [m] of four muscles about the two joints (constant here; (n_frames, 2, 4) in general).
#                   vasti   hamstrings  gastroc  tib_ant
moment_arms = np.array(
    [
        [0.045, -0.030, -0.020, 0.000],  # knee (extension positive)
        [0.000, 0.000, -0.050, 0.040],  # ankle (dorsiflexion positive)
    ]
)
strength = np.array([5000.0, 2700.0, 2500.0, 1500.0])  # maximum isometric force [N]

problem = ms.StaticOptimizationProblem.create(
    np.broadcast_to(moment_arms, (t.size, 2, 4)),
    moments,
    strength,
    reserves=1.0,  # a 1 N·m reserve actuator on each joint, for frames the muscles cannot do
    dof_names=["knee", "ankle"],
    muscle_names=["vasti", "hamstrings", "gastroc", "tib_ant"],
)

for name, criterion in [("Σ a²", None), ("Σ a³", Power(3.0)), ("min/max", MinMax())]:
    sol = ms.solve(problem, criterion)
    peak = sol.forces.max(axis=0)
    print(
        f"{name:8s} solver {sol.solver:16s} all optimal: {sol.all_optimal}  peak forces [N]: "
        + ", ".join(f"{m} {f:7.1f}" for m, f in zip(sol.muscle_names, peak, strict=True))
    )

table = ms.solve(problem).to_dataframe(time=t)  # a pandas table with units in the column names
print(table.filter(like="_force_N").describe().loc[["mean", "max"]].round(1))
