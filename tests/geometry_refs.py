"""Comparing moment arms with the reference files' layout (shared by the geometry tests)."""

from __future__ import annotations

import numpy as np
import pandas as pd


def moment_arm_errors(model, R, ref: pd.DataFrame) -> dict[str, float]:
    """max |R - ref| per ``muscle@coordinate`` column of ``ref`` (R: frames × coordinates ×
    muscles, as PathGeometry gives it); max |R| where the file has no column."""
    out = {}
    for i, c in enumerate(model.coordinate_names):
        for j, m in enumerate(model.muscle_names):
            col = f"{m}@{c}"
            r = R[:, i, j]
            out[col] = float(
                np.abs(r - ref[col].to_numpy()).max() if col in ref else np.abs(r).max()
            )
    return out
