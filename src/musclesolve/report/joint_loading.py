"""Tables and figures of joint loading: knee compartments, solution-space bands, EMG against
activations.

Every function takes the tables a trial writes (:meth:`TrialResults.tables`:
``contact_<knee>_compartments``, ``bounds_forces``, ``bounds_contact``, ``emg_excitations``,
``forces``, ``activations``), so the trial report can call them on a result or on tables read
back from disk:

- :func:`joint_loading_tables` → summary tables (one row per knee / muscle / component);
- :func:`joint_loading_figures` → the matplotlib figures, :func:`joint_loading_pngs` → as PNG
  bytes (the trial's figure files and its report), :func:`plot_joint_loading` → PNG files;
- the single tables and axes: :func:`compartment_summary`, :func:`bounds_summary`,
  :func:`emg_summary`, :func:`plot_compartments`, :func:`plot_bands`, :func:`plot_emg`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from musclesolve.io.figures import png_bytes, write_pngs_staged

if TYPE_CHECKING:  # pandas imported where a table is built: most trials have none of these
    import pandas as pd

__all__ = [
    "CAPTIONS",
    "bounds_summary",
    "caption",
    "compartment_summary",
    "emg_summary",
    "joint_loading_figures",
    "joint_loading_pngs",
    "joint_loading_tables",
    "plot_bands",
    "plot_compartments",
    "plot_emg",
    "plot_joint_loading",
]

_COMP_SUFFIX = "_compartments"


def _table_names(raw: Any) -> list[str]:
    """The names of a trial's tables (a result's, without building its DataFrames)."""
    if hasattr(raw, "labelled"):
        return list(raw.labelled.tables())
    return list(raw.tables() if hasattr(raw, "tables") else raw)


def _has_joint_loading(raw: Any) -> bool:
    """Whether a trial's tables include any a joint-loading table or figure is made from."""
    names = _table_names(raw)
    return any(n in names for n in _FIGURE_TABLES) or any(
        n.startswith("contact_") and n.endswith(_COMP_SUFFIX) for n in names
    )


def _muscle_tables(raw: Any) -> dict[str, pd.DataFrame]:
    """A trial's tables (or a result's), with ``forces`` and ``activations`` columns named by
    muscle: the trial writes ``<muscle>_force_N`` and ``<muscle>_activation`` (actuators
    ``_control``), the bounds and EMG tables name muscles bare."""
    tables = dict(raw.tables() if hasattr(raw, "tables") else raw)
    for key, suffix in (("forces", "_force_N"), ("activations", "_activation")):
        df = tables.get(key)
        if df is not None and any(str(c).endswith(suffix) for c in df.columns):
            keep = [c for c in df.columns if str(c).endswith(suffix)]
            tables[key] = df[keep].set_axis([str(c)[: -len(suffix)] for c in keep], axis=1)
    return tables


def _pairs(df: pd.DataFrame, unit: str = "N") -> list[str]:
    """The names of ``<name>_min_<unit>`` / ``<name>_max_<unit>`` column pairs."""
    tail = f"_min_{unit}"
    return [c[: -len(tail)] for c in df.columns if c.endswith(tail)]


def compartment_summary(tables: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """One row per knee: peak medial, lateral and total force [N] (and [BW] when known), the
    medial share of the total at the total's peak, the peak knee adduction moment [N·m]."""
    import pandas as pd

    rows = {}
    for name, df in tables.items():
        if not (name.startswith("contact_") and name.endswith(_COMP_SUFFIX)):
            continue
        knee = name[len("contact_") : -len(_COMP_SUFFIX)]
        k = int(np.argmax(df["total_N"].to_numpy()))
        row = {
            "peak_medial_N": float(df["medial_N"].max()),
            "peak_lateral_N": float(df["lateral_N"].max()),
            "peak_total_N": float(df["total_N"].max()),
            "medial_share_at_peak": float(df["medial_N"].iloc[k] / df["total_N"].iloc[k]),
            "peak_adduction_moment_Nm": float(df["adduction_moment_Nm"].max()),
        }
        for c in ("medial", "lateral", "total"):
            if f"{c}_BW" in df:
                row[f"peak_{c}_BW"] = float(df[f"{c}_BW"].max())
        rows[knee] = row
    return pd.DataFrame.from_dict(rows, orient="index").rename_axis("knee")


def bounds_summary(
    bounds: pd.DataFrame, values: pd.DataFrame | None = None, *, unit: str = "N"
) -> pd.DataFrame:
    """One row per bounded quantity: median and peak band width [N], the widest frame's time,
    and, with ``values`` (the solution's forces, or components, same names as the bounds), the
    largest excursion of the solution outside its band (≈ 0: a check) and where the solution
    sits in the band on average (0 = at the minimum, 1 = at the maximum)."""
    import pandas as pd

    rows = {}
    t = bounds.index.to_numpy()
    for n in _pairs(bounds, unit):
        lo = bounds[f"{n}_min_{unit}"].to_numpy()
        hi = bounds[f"{n}_max_{unit}"].to_numpy()
        w = hi - lo
        row: dict[str, float] = {
            f"median_width_{unit}": float(np.nanmedian(w)),
            f"peak_width_{unit}": float(np.nanmax(w)),
            "time_of_peak_width_s": float(t[int(np.nanargmax(w))]) if t.size else np.nan,
        }
        if values is not None and n in values:
            v = values[n].to_numpy()
            row[f"max_outside_{unit}"] = float(np.nanmax(np.maximum(lo - v, v - hi)))
            with np.errstate(invalid="ignore", divide="ignore"):
                pos = np.where(w > 1e-9, (v - lo) / w, np.nan)
            row["mean_position_in_band"] = float(np.nanmean(pos)) if np.any(w > 1e-9) else np.nan
        rows[n] = row
    return pd.DataFrame.from_dict(rows, orient="index").rename_axis("quantity")


def emg_summary(excitations: pd.DataFrame, activations: pd.DataFrame) -> pd.DataFrame:
    """One row per EMG muscle: RMS and largest |a − e|, and the correlation of a and e."""
    import pandas as pd

    rows = {}
    for c in excitations.columns:
        m = c[: -len("_excitation")] if c.endswith("_excitation") else c
        if m not in activations:
            continue
        e = excitations[c].to_numpy()
        a = activations[m].to_numpy()
        d = a - e
        r = float(np.corrcoef(a, e)[0, 1]) if np.std(a) > 0 and np.std(e) > 0 else np.nan
        rows[m] = {
            "rms_difference": float(np.sqrt(np.mean(d * d))),
            "max_abs_difference": float(np.max(np.abs(d))),
            "correlation": r,
        }
    return pd.DataFrame.from_dict(rows, orient="index").rename_axis("muscle")


def joint_loading_tables(results_or_tables: Any) -> dict[str, pd.DataFrame]:
    """The summary tables of a :class:`~musclesolve.trial.results.TrialResults` (or of its
    ``tables()`` dict): ``compartments``, ``bounds_forces``, ``bounds_contact``, ``emg`` — each
    present when the trial computed it."""
    out: dict[str, pd.DataFrame] = {}
    if not _has_joint_loading(results_or_tables):
        return out
    tables = _muscle_tables(results_or_tables)
    comp = compartment_summary(tables)
    if len(comp):
        out["compartments"] = comp
    if "bounds_forces" in tables:
        out["bounds_forces"] = bounds_summary(tables["bounds_forces"], tables.get("forces"))
    if "bounds_contact" in tables:
        out["bounds_contact"] = bounds_summary(tables["bounds_contact"])
    if "emg_excitations" in tables and "activations" in tables:
        out["emg"] = emg_summary(tables["emg_excitations"], tables["activations"])
    return out


# ----------------------------------------------------------------------------- axes
def plot_compartments(df: pd.DataFrame, ax: Any, *, title: str = "") -> Any:
    """Medial, lateral and total compressive force [N] over time on ``ax``."""
    t = df.index.to_numpy()
    ax.plot(t, df["total_N"], "k", lw=2, label="total")
    ax.plot(t, df["medial_N"], label="medial")
    ax.plot(t, df["lateral_N"], label="lateral")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("compressive force [N]")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return ax


def plot_bands(
    bounds: pd.DataFrame, name: str, ax: Any, *, values: Any = None, unit: str = "N"
) -> Any:
    """The band [min, max] of ``name`` over time (shaded), and the solution's values."""
    t = bounds.index.to_numpy()
    ax.fill_between(
        t, bounds[f"{name}_min_{unit}"], bounds[f"{name}_max_{unit}"], alpha=0.3, label="range"
    )
    if values is not None:
        ax.plot(t, np.asarray(values), "k", lw=1.5, label="static optimisation")
    ax.set_title(name, fontsize=9)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"[{unit}]")
    return ax


def plot_emg(excitations: pd.DataFrame, activations: pd.DataFrame, muscle: str, ax: Any) -> Any:
    """Excitation e (EMG) and activation a of one muscle over time."""
    t = excitations.index.to_numpy()
    ax.plot(t, excitations[f"{muscle}_excitation"], label="EMG excitation")
    ax.plot(activations.index.to_numpy(), activations[muscle], "k", label="activation")
    ax.set_ylim(0, 1.05)
    ax.set_title(muscle, fontsize=9)
    ax.set_xlabel("time [s]")
    return ax


def _grid(n: int) -> tuple[int, int]:
    cols = min(n, 4)
    return (n + cols - 1) // cols, cols


#: the tables (besides ``contact_<knee>_compartments``) a joint-loading figure is drawn from
_FIGURE_TABLES = ("bounds_forces", "bounds_contact", "emg_excitations")

#: caption of each joint-loading figure (by name, ``<knee>`` filled in)
CAPTIONS = {
    "compartments": "{knee}: medial, lateral and total compressive force",
    "bounds_forces": "Solution space: range of each muscle force (shaded) and the solution",
    "bounds_contact": "Solution space: range of each contact-force component (shaded)",
    "emg": "EMG excitation against the solution's activation, per muscle",
}


def joint_loading_figures(results_or_tables: Any) -> dict[str, Any]:
    """The joint-loading figures present in a trial's tables, as matplotlib Figures by name:
    ``compartments_<knee>`` (medial, lateral, total), ``bounds_forces`` and ``bounds_contact``
    (one axes per name: the band as a filled area, the solution as a line), ``emg`` (one axes
    per muscle: excitation and activation). The caller closes them. A trial without these
    tables costs no pyplot import, nor pandas' (most trials have none)."""
    figs: dict[str, Any] = {}
    if not _has_joint_loading(results_or_tables):
        return figs
    tables = _muscle_tables(results_or_tables)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for name, df in tables.items():
        if name.startswith("contact_") and name.endswith(_COMP_SUFFIX):
            knee = name[len("contact_") : -len(_COMP_SUFFIX)]
            fig, ax = plt.subplots(figsize=(7, 4))
            plot_compartments(df, ax, title=f"{knee}: medial and lateral compartments")
            figs[f"compartments_{knee}"] = fig
    for key, vals in (("bounds_forces", tables.get("forces")), ("bounds_contact", None)):
        if key not in tables:
            continue
        names = _pairs(tables[key])
        if not names:
            continue
        r, c = _grid(len(names))
        fig, axes = plt.subplots(r, c, figsize=(3.2 * c, 2.6 * r), squeeze=False)
        for ax, n in zip(axes.flat, names, strict=False):
            v = None if vals is None or n not in vals else vals[n]
            plot_bands(tables[key], n, ax, values=v)
        for ax in list(axes.flat)[len(names) :]:
            ax.axis("off")
        figs[key] = fig
    if "emg_excitations" in tables and "activations" in tables:
        ex = tables["emg_excitations"]
        mus = [c[: -len("_excitation")] for c in ex.columns if c.endswith("_excitation")]
        mus = [m for m in mus if m in tables["activations"]]
        if mus:
            r, c = _grid(len(mus))
            fig, axes = plt.subplots(r, c, figsize=(3.2 * c, 2.6 * r), squeeze=False)
            for ax, m in zip(axes.flat, mus, strict=False):
                plot_emg(ex, tables["activations"], m, ax)
            for ax in list(axes.flat)[len(mus) :]:
                ax.axis("off")
            axes.flat[0].legend(fontsize=7)
            figs["emg"] = fig
    return figs


def joint_loading_pngs(results_or_tables: Any, *, dpi: float = 100) -> dict[str, bytes]:
    """:func:`joint_loading_figures` rendered to PNG bytes (figures closed), by name."""
    out: dict[str, bytes] = {}
    for name, fig in joint_loading_figures(results_or_tables).items():
        import matplotlib.pyplot as plt

        fig.tight_layout()
        out[name] = png_bytes(fig, dpi=dpi)
        plt.close(fig)
    return out


def caption(name: str) -> str:
    """The caption of a joint-loading figure name."""
    if name.startswith("compartments_"):
        return CAPTIONS["compartments"].format(knee=name[len("compartments_") :])
    return CAPTIONS.get(name, name)


def plot_joint_loading(
    results_or_tables: Any, directory: str | os.PathLike[str], *, prefix: str = ""
) -> list[Path]:
    """Write the joint-loading figures present in a trial's tables; returns their paths:
    ``<prefix>compartments_<knee>.png``, ``<prefix>bounds_forces.png``,
    ``<prefix>bounds_contact.png``, ``<prefix>emg.png`` (rendered to PNG bytes, written all
    together through :func:`musclesolve.io.figures.write_pngs_staged`)."""
    pngs = joint_loading_pngs(results_or_tables)
    return write_pngs_staged(directory, {f"{prefix}{k}.png": v for k, v in pngs.items()})
