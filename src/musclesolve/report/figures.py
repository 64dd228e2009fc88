"""Figures of a trial's results, as a gait lab publishes them (matplotlib, Agg, PNG).

- ``muscle_forces`` and ``activations``: small multiples, one row per functional group
  (:mod:`musclesolve.report.groups`: hip extensors, hip flexors, …, from the moment-arm signs),
  right and left side by side, one colour per muscle within a group (the same muscle has the
  same colour on both sides); activations on [0, 1] with the bounds drawn, and EMG envelopes over
  them when the results carry some (``TrialResults.emg_envelopes``: a given table, or the
  setup's [emg] excitations);
- ``moments``: per joint and side, the net generalized force of inverse dynamics beside the one
  the muscles produce and the reserve's, each panel labelled with its quantity, unit and sign
  convention;
- ``checks``: the reserves' share of the peak net joint moment against 5 % and 10 %, and the
  residuals' peaks against their limits (Hicks et al. 2015; :mod:`musclesolve.trial.checks`).

The x axis is the % of the gait cycle when the results have gait events with a complete cycle
(:mod:`musclesolve.signal.events`), with each side's foot strikes (solid) and toe offs (dashed)
marked in its panels; else time [s].

Each row shares its y range (left and right on one scale), with the tick values on its first
panel; x tick values on the bottom panel of each column; one legend per row of the muscle
figures, right of it.

Speed (issue #16: ≤ 1 s for all figures of a trial): each figure is a grid of
:class:`~musclesolve.report.panels.Panel` objects drawn by :func:`musclesolve.report.panels.render`
on one :class:`matplotlib.figure.Figure` (Agg canvas, no pyplot, no ``Axes``; the PNG files are
rasterised the same way without the Figure, :func:`musclesolve.report.panels.rasterize`, whose
import is a fifth of a first trial's figure time): the curves of a
line style are one ``LineCollection``, the text is drawn from cached bitmaps
(:mod:`musclesolve.report._text`). The panels are on the figure (``fig.ms_panels``), which is
what the tests read. ``benchmarks/figures.py`` times it.
"""

from __future__ import annotations

import contextvars
import functools
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from musclesolve.io.figures import PngEncoder, rgba_png_bytes, write_pngs
from musclesolve.report.groups import muscle_groups, sign_convention, stem
from musclesolve.report.panels import Drawing, Grid, Panel, Series, nice_ticks
from musclesolve.signal.events import side_of
from musclesolve.trial.checks import RESERVE_ACCEPTABLE, RESERVE_GOOD
from musclesolve.trial.results import TrialResults

__all__ = [
    "DRAWINGS",
    "FIGURES",
    "X_AXES",
    "XAxis",
    "figure_names",
    "figure_png",
    "figure_pngs",
    "figure_rgba",
    "make_figures",
    "png_encoder",
    "write_figures",
    "x_axis",
]

DPI = 90
#: muscles drawn in colour per row of the muscle figures (the strongest); the others grey
MAX_LINES = 8
#: light defaults, applied while a figure is built and drawn (few ticks, small fonts)
_RC: dict[Any, Any] = {
    "font.size": 8,
    "axes.titlesize": 9,
    "axes.labelsize": 8,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "legend.fontsize": 6.5,
    "axes.linewidth": 0.6,
    "lines.solid_capstyle": "butt",
    "path.simplify": True,
    "agg.path.chunksize": 0,
}
_SIDES = ("right", "left", "")
_SIDE_TITLE = {"right": "right", "left": "left", "": ""}


#: the x axis of the figures being drawn: "auto" (% of gait cycle when there is one), "cycle"
#: or "time" (set by :func:`make_figures` and :func:`figure_pngs`)
_X_MODE: contextvars.ContextVar[str] = contextvars.ContextVar("x_axis", default="auto")
X_AXES = ("auto", "cycle", "time")


class XAxis:
    """The figures' x axis: % of gait cycle (events with a complete cycle; the default) or
    time [s] (no cycle, or ``x_axis="time"``)."""

    def __init__(self, results: TrialResults) -> None:
        t = np.asarray(results.time, dtype=np.float64)
        info = results.info
        mode = _X_MODE.get()
        self.events = info.events if info is not None else None
        self.cycle = self.events.cycle if self.events is not None else None
        if mode == "cycle" and self.cycle is None:
            from musclesolve.errors import InputError

            raise InputError(
                f"trial {results.name}: x_axis 'cycle' needs gait events with a complete cycle "
                "(no foot has two foot strikes)"
            )
        if mode == "time":
            self.cycle = None
        if self.cycle is not None and self.events is not None:
            self.x = self.events.percent(t)
            self.label = f"% of gait cycle ({self.cycle[0]} foot strike = 0 %)"
        else:
            self.x = t
            self.label = "time [s]"

    def of(self, t: Any) -> np.ndarray:
        """x of times ``t`` [s]."""
        t = np.asarray(t, dtype=np.float64)
        if self.cycle is None or self.events is None:
            return t
        return self.events.percent(t)

    def marks(self, side: str) -> list[tuple[str, np.ndarray, str]]:
        """The events of ``side`` ("" : every side) as a panel's vertical marks
        (:class:`musclesolve.report.panels.Panel`): foot strikes solid, toe offs dashed."""
        out = []
        for kind, ls in (("foot_strike", "-"), ("toe_off", "--")):
            x = self.event_xy(kind, side)[0]
            if x.size:
                out.append((f"_{kind}", x[::3].copy(), ls))
        return out

    @functools.cached_property
    def xlim(self) -> tuple[float, float]:
        """The x range of every panel: the data's, padded by 2 %."""
        if not self.x.size:
            return (0.0, 1.0)
        lo, hi = float(np.min(self.x)), float(np.max(self.x))
        pad = 0.02 * (hi - lo) if hi > lo else 0.5
        return (lo - pad, hi + pad)

    @functools.cached_property
    def ticks(self) -> list[float]:
        """x ticks: 0, 25 … 100 % of the cycle, else round times."""
        lo, hi = self.xlim
        if self.cycle is not None:
            return [v for v in (0.0, 25.0, 50.0, 75.0, 100.0) if lo <= v <= hi]
        return nice_ticks(lo, hi, 5)

    def event_xy(self, kind: str, side: str) -> tuple[np.ndarray, np.ndarray]:
        """NaN-separated vertical segments (x data, y axes fraction) at the events of ``kind``
        of ``side`` ("": every side)."""
        if self.events is None:
            return np.zeros(0), np.zeros(0)
        ts = [t for s, k, t in self.events.events() if k == kind and (not side or s == side)]
        x = np.repeat(self.of(ts), 3)
        x[2::3] = np.nan
        return x, np.tile([0.0, 1.0, np.nan], len(ts))


def x_axis(results: TrialResults) -> XAxis:
    """The x axis of ``results``' figures."""
    return XAxis(results)


def _groups(results: TrialResults):
    s = results.solution
    info = results.info
    if info is None or info.mean_moment_arms is None:
        return []
    units = np.array(info.dof_units) if info.dof_units else np.full(len(s.dof_names), "N·m")
    return muscle_groups(
        info.mean_moment_arms,
        s.dof_names,
        translational=units == "N",
        coordinate_ranges=info.coordinate_ranges,
        muscle_names=s.muscle_names,
    )


def _layout(keys: list[tuple[str, str]]) -> tuple[list[str], list[str], dict]:
    """Rows (in order of appearance), side columns (right, left), and the cell of each key;
    a key without a side goes in the first column."""
    rows: list[str] = []
    cols: list[str] = []
    for r, c in keys:
        if r not in rows:
            rows.append(r)
        if c and c not in cols:
            cols.append(c)
    cols.sort(key=_SIDES.index)
    if not cols:
        cols = [""]
    cell = {k: (rows.index(k[0]), cols.index(k[1]) if k[1] in cols else 0) for k in keys}
    return rows, cols, cell


def _colour_map(names: list[str]) -> dict[str, Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10" if len(names) <= 10 else "tab20"]
    return {n: cmap(i % cmap.N) for i, n in enumerate(names)}


def _row_limits(panels: list[Panel], floor: float | None = None) -> None:
    """Give the panels of a row one y range (left and right on one scale): the data's,
    padded by 5 % (from ``floor`` when given), with round ticks."""
    rows: dict[int, list[Panel]] = {}
    for p in panels:
        rows.setdefault(p.row, []).append(p)
    for row in rows.values():
        ys = [np.asarray(s.y, dtype=np.float64) for p in row for s in p.lines]
        ys = [y[np.isfinite(y)] for y in ys]
        ys = [y for y in ys if y.size]
        lo = min((float(y.min()) for y in ys), default=0.0)
        hi = max((float(y.max()) for y in ys), default=1.0)
        if floor is not None:
            lo = min(floor, lo)
        if hi - lo < 1e-9 * max(1.0, abs(hi)):
            lo, hi = lo - 1.0, hi + 1.0
        pad = 0.05 * (hi - lo)
        ylim = (lo if floor is not None and lo >= floor else lo - pad, hi + pad)
        ticks = nice_ticks(*ylim, n=3)
        for p in row:
            p.ylim, p.yticks = ylim, ticks


def _first_and_last(panels: list[Panel], *, row_labels: bool) -> None:
    """Tick values (and with ``row_labels`` the y label) on a row's first panel only, x tick
    values and the x label on a column's bottom panel, the side as the title of a column's
    top panel."""
    first_col = {p.row: min(q.col for q in panels if q.row == p.row) for p in panels}
    last_row = {p.col: max(q.row for q in panels if q.col == p.col) for p in panels}
    first_row = {p.col: min(q.row for q in panels if q.col == p.col) for p in panels}
    for p in panels:
        p.tick_labels = p.col == first_col[p.row]
        p.x_tick_labels = p.row == last_row[p.col]
        if p.row != first_row[p.col]:
            p.title = ""
        if row_labels and not p.tick_labels:
            p.ylabel = ""
        if not p.x_tick_labels:
            p.xlabel = ""


def _muscle_panels(results: TrialResults, what: str) -> Drawing:
    s = results.solution
    xa = XAxis(results)
    groups = _groups(results)
    # muscles in no group (no model information, or moment arms below 2 mm everywhere): one
    # more row, per side, so that every muscle is drawn
    from musclesolve.report.groups import MuscleGroup

    grouped = {i for g in groups for i in g.muscles}
    by_side: dict[str, list[int]] = {}
    for i, m in enumerate(s.muscle_names):
        if i not in grouped:
            by_side.setdefault(side_of(m) or "", []).append(i)
    other = "muscles" if not groups else "other muscles"
    groups = groups + [MuscleGroup(other, sd, "", tuple(ix)) for sd, ix in by_side.items()]
    by_key = {(g.action, g.side): g for g in groups}
    rows, cols, cell = _layout(list(by_key))
    emg = results.labelled.emg_envelopes
    info = results.info
    lo = None if info is None or info.activation_min is None else np.asarray(info.activation_min)
    data = s.forces if what == "force" else s.activations
    # one colour per muscle of a row (the same on both sides), for the MAX_LINES muscles of
    # the row with the largest peak force; the others thin and grey ("n more")
    peak = s.forces.max(axis=0) if s.forces.size else np.zeros(len(s.muscle_names))
    row_colours: dict[str, dict[str, Any]] = {}
    for action in rows:
        best: dict[str, float] = {}
        for k, gg in by_key.items():
            if k[0] == action:
                for i in gg.muscles:
                    st = stem(s.muscle_names[i])
                    best[st] = max(best.get(st, 0.0), float(peak[i]))
        top = sorted(best, key=lambda m: -best[m])[:MAX_LINES]
        row_colours[action] = _colour_map(sorted(top))
    unit = "force [N]" if what == "force" else "activation [1]"
    panels: list[Panel] = []
    for key, g in by_key.items():
        r, c = cell[key]
        colours = row_colours[key[0]]
        p = Panel(r, c, xa.xlim, xticks=xa.ticks, title=_SIDE_TITLE[g.side], xlabel=xa.label,
                  ylabel=f"{g.action}\n{unit}", vlines=xa.marks(g.side))  # fmt: skip
        n_more = 0
        for i in g.muscles:
            name = s.muscle_names[i]
            col = colours.get(stem(name))
            if col is None:  # beyond the MAX_LINES strongest of the row: thin, grey, unnamed
                n_more += 1
                p.lines.append(Series("_other", xa.x, data[:, i], "0.7", lw=0.7, zorder=1))
                continue
            p.lines.append(Series(stem(name), xa.x, data[:, i], col, lw=1.3))
            p.legend.append((stem(name), col, "-"))
            if what == "activation" and emg is not None and name in emg.columns:
                e = np.asarray(emg.column(name), dtype=float)
                p.lines.append(Series(f"{stem(name)} EMG", xa.of(emg.index.astype(float)),
                                      e, col, lw=0.8, alpha=0.45))  # fmt: skip
        if n_more:
            p.legend.append((f"{n_more} more", "0.7", "-"))
        if what == "activation":
            bounds = [0.0, 1.0]
            if lo is not None and g.muscles and float(np.max(lo[list(g.muscles)])) > 0:
                bounds.append(float(np.max(lo[list(g.muscles)])))
            p.hlines.append(("_bounds", np.array(bounds), "k", ":"))
            p.ylim, p.yticks = (-0.03, 1.03), [0.0, 0.5, 1.0]
        panels.append(p)
    if what == "force":  # forces ≥ 0: the axis starts at 0
        _row_limits(panels, floor=0.0)
    _first_and_last(panels, row_labels=True)
    # one legend per row, right of its last panel: the names of both sides (one colour per
    # name), and how many others are drawn grey
    for rr in {p.row for p in panels}:
        row = sorted((p for p in panels if p.row == rr), key=lambda p: p.col)
        named = {e[0]: e for p in row for e in p.legend if not e[0].endswith(" more")}
        more = max((int(e[0].split()[0]) for p in row for e in p.legend if e[0].endswith(" more")),
                   default=0)  # fmt: skip
        for p in row:
            p.legend = []
        row[-1].legend = sorted(named.values(), key=lambda e: e[0])
        if more:
            row[-1].legend.append((f"{more} more", "0.7", "-"))
    w, h = 3.3 * len(cols) + 1.7, 1.6 * len(rows) + 0.9
    grid = Grid(w, h, len(rows), len(cols), left=0.85, right=1.05, top=0.6, bottom=0.55,
                hgap=0.3, wgap=0.2)  # fmt: skip
    title = (
        "muscle forces [N] (tendon force)"
        if what == "force"
        else (
            "muscle activations [1] (bounds dotted"
            + ("; EMG envelopes faint)" if emg is not None else ")")
        )
    )
    return Drawing(panels, grid, title=f"{results.name}: {title}", dpi=DPI)


def _moments(results: TrialResults) -> Drawing:
    s = results.solution
    info = results.info
    xa = XAxis(results)
    n = len(s.dof_names)
    kinds = list(info.dof_kinds) if info is not None and info.dof_kinds else ["joint"] * n
    units = list(info.dof_units) if info is not None and info.dof_units else ["N·m"] * n
    ranges = info.coordinate_ranges if info is not None else {}
    by_key = {
        (stem(d), side_of(d) or ""): j for j, d in enumerate(s.dof_names) if kinds[j] != "residual"
    }
    rows, cols, cell = _layout(list(by_key))
    net, mus, res = np.asarray(results.moments), results.muscle_moments, s.reserve_moments
    panels: list[Panel] = []
    for key, j in by_key.items():
        r, c = cell[key]
        d = s.dof_names[j]
        note = " (reserves alone)" if kinds[j] == "reserves alone" else ""
        p = Panel(r, c, xa.xlim, xticks=xa.ticks, title=_SIDE_TITLE[key[1]], xlabel=xa.label,
                  ylabel=f"{d}{note}\n[{units[j]}], {sign_convention(d, ranges.get(d))}",
                  vlines=xa.marks(key[1]), ylabel_pt=7.5)  # fmt: skip
        p.hlines.append(("_zero", np.array([0.0]), "0.8", "-"))
        p.lines += [
            Series("net (inverse dynamics)", xa.x, net[:, j], "k", lw=1.6),
            Series("muscles", xa.x, mus[:, j], "C1", lw=1.2, ls="--", zorder=3),
            Series("reserve", xa.x, res[:, j], "C3", lw=1.0, ls=":", zorder=3),
        ]
        panels.append(p)
    _row_limits(panels)
    _first_and_last(panels, row_labels=False)
    if panels:  # the legend right of the top right panel
        top_right = min(panels, key=lambda p: (p.row, -p.col))
        top_right.legend = [(x.label, x.color, x.ls) for x in top_right.lines]
    w, h = 3.3 * len(cols) + 2.55, 1.75 * len(rows) + 1.1
    grid = Grid(w, h, len(rows), len(cols), left=1.0, right=1.6, top=0.95, bottom=0.55,
                hgap=0.3, wgap=0.75)  # fmt: skip
    return Drawing(
        panels,
        grid,
        title=f"{results.name}: net joint moments (inverse dynamics) beside the muscles' and the "
        "reserves'\n(generalized forces in the model's coordinate signs)",
        dpi=DPI,
    )


def _checks(results: TrialResults) -> Drawing:
    d = results.labelled.dof_summary
    rs = results.labelled.residual_summary
    joints = d.rows(d.column("kind") != "residual")
    share = np.asarray(joints.column("reserve_share_pct"), dtype=float)
    alone = np.asarray(joints.column("kind") == "reserves alone")
    shown = np.where(alone, 0.0, np.minimum(np.nan_to_num(share, nan=100.0, posinf=100.0), 20.0))
    colours = [
        "C2" if v <= 100 * RESERVE_GOOD else ("C1" if v <= 100 * RESERVE_ACCEPTABLE else "C3")
        for v in shown
    ]
    nj, nr = max(len(joints), 1), max(len(rs), 1)
    x = np.arange(len(joints), dtype=float)
    reserves = Panel(
        0, 0, (-0.7, nj - 0.3), (0.0, 27.0), yticks=[0.0, 5.0, 10.0, 15.0, 20.0],
        xticks=list(x), xtick_names=joints.index.tolist(),
        ylabel="peak reserve /\npeak net moment [%]",
        title="joint reserves (Hicks et al. 2015: ≤ 5 % good, ≤ 10 % acceptable; bars end "
        "at 20 %)",
        title_style=(8.0, "normal"),
        bars=[(x, shown, colours)],
        notes=[(x[k], shown[k], "reserves alone" if alone[k] else f"{share[k]:.2g} %",
                "0.4" if alone[k] else "k") for k in range(len(joints))],
        hlines=[("5 %", np.array([100 * RESERVE_GOOD]), "k", "--"),
                ("10 %", np.array([100 * RESERVE_ACCEPTABLE]), "k", ":")],
        legend=[("5 %", "k", "--"), ("10 %", "k", ":")],
    )  # fmt: skip
    pct = np.asarray(rs.column("peak_of_limit_pct"), dtype=float) if len(rs) else np.zeros(0)
    xr = np.arange(len(rs), dtype=float)
    top = max(120.0, float(np.nanmax(pct)) * 1.1) if np.isfinite(pct).any() else 120.0
    info = results.info
    lim = ""
    if info is not None and info.residual_force_limit_N is not None:
        lim = f"\nlimits: forces {info.residual_force_limit_N:.1f} N"
        if info.residual_moment_limit_Nm is not None:
            lim += f", moments {info.residual_moment_limit_Nm:.2f} N·m"
    residuals = Panel(
        0, 1, (-0.7, nr - 0.3), (0.0, top), yticks=nice_ticks(0.0, top, 4), xticks=list(xr),
        xtick_names=[f"{a} ({'force' if k == 'residual force' else 'moment'})"
                     for a, k in zip(rs.index, rs.column("kind"), strict=True)],
        ylabel="peak residual / limit [%]", title=f"residuals (Hicks et al. 2015){lim}",
        title_style=(8.0, "normal"),
        bars=[(xr, pct, ["C2" if v <= 100 else "C3" for v in pct])],
        notes=[] if len(rs) else [(0.0, 50.0, "no residual actuators", "0.4")],
        hlines=[("limit", np.array([100.0]), "k", "--")],
    )  # fmt: skip
    names = [*joints.index.tolist(), *residuals.xtick_names]
    below = 0.25 + 0.055 * max((len(str(n)) for n in names), default=4)
    wj, wr = 0.3 * nj + 0.4, 0.4 * nr + 0.4
    width = wj + wr + 2.9
    # the two panels' widths in proportion to their bars
    grid = Grid(width, 2.6 + below, 1, 2, left=0.95, right=0.55, top=0.95, bottom=below,
                hgap=0.0, wgap=1.4, widths=(wj, wr))  # fmt: skip
    return Drawing([reserves, residuals], grid, title=f"{results.name}: reserves and residuals",
                   dpi=DPI)  # fmt: skip


#: figure name → what it draws
DRAWINGS: Mapping[str, Callable[[TrialResults], Drawing]] = {
    "muscle_forces": lambda r: _muscle_panels(r, "force"),
    "activations": lambda r: _muscle_panels(r, "activation"),
    "moments": _moments,
    "checks": _checks,
}


def _figure_of(drawing: Callable[[TrialResults], Drawing]) -> Callable[[TrialResults], Any]:
    return lambda results: drawing(results).figure()


#: figure name → builder of the :class:`matplotlib.figure.Figure`
FIGURES: Mapping[str, Callable[[TrialResults], Any]] = {
    name: _figure_of(d) for name, d in DRAWINGS.items()
}


def _figures_of(results: TrialResults) -> list[tuple[str, Callable[[TrialResults], Any]]]:
    """The figures that apply: no muscle panels for a trial without muscles (an OpenSim setup
    with ``replace_force_set`` true has the force set's actuators only)."""
    muscles = bool(results.solution.muscle_names)
    return [(n, b) for n, b in FIGURES.items() if muscles or n not in _MUSCLE_FIGURES]


_MUSCLE_FIGURES = ("muscle_forces", "activations")


def _x_mode(x_axis: str) -> contextvars.Token[str]:
    if x_axis not in X_AXES:
        from musclesolve.errors import InputError

        raise InputError(f"x_axis must be one of {', '.join(X_AXES)}, not {x_axis!r}")
    return _X_MODE.set(x_axis)


def make_figures(results: TrialResults, *, x_axis: str = "auto") -> dict[str, Any]:
    """The figures of ``results`` as :class:`matplotlib.figure.Figure` objects, by name.

    ``x_axis``: "auto" (% of gait cycle when the events give a complete cycle, else time),
    "cycle" or "time".
    """
    import matplotlib

    token = _x_mode(x_axis)
    try:
        with matplotlib.rc_context(_RC):
            return {name: build(results) for name, build in _figures_of(results)}
    finally:
        _X_MODE.reset(token)


def figure_names(results: TrialResults) -> list[str]:
    """The names of the figures that apply to ``results`` (in :data:`FIGURES` order)."""
    return [name for name, _ in _figures_of(results)]


def figure_rgba(results: TrialResults, name: str, *, x_axis: str = "auto") -> np.ndarray:
    """The pixels (rows top to bottom, RGBA, uint8) of the figure ``name`` of :data:`FIGURES`
    of ``results`` (``x_axis`` as :func:`make_figures`): those of ``savefig`` of its
    :class:`matplotlib.figure.Figure`, rasterised without one
    (:func:`musclesolve.report.panels.rasterize`)."""
    import matplotlib

    token = _x_mode(x_axis)
    try:
        with matplotlib.rc_context(_RC):
            return DRAWINGS[name](results).rgba()
    finally:
        _X_MODE.reset(token)


def figure_png(results: TrialResults, name: str, *, x_axis: str = "auto") -> bytes:
    """The figure ``name`` of :data:`FIGURES` of ``results`` rendered as PNG (``x_axis`` as
    :func:`make_figures`): :func:`figure_rgba` encoded by
    :func:`musclesolve.io.figures.rgba_png_bytes`."""
    return rgba_png_bytes(figure_rgba(results, name, x_axis=x_axis), dpi=DPI, compress_level=1)


def png_encoder() -> PngEncoder:
    """A :class:`~musclesolve.io.figures.PngEncoder` writing the PNG files of
    :func:`figure_png` from :func:`figure_rgba`'s pixels (each figure encoded in a thread
    while the next is drawn)."""
    return PngEncoder(dpi=DPI, compress_level=1)


def figure_pngs(results: TrialResults, *, x_axis: str = "auto") -> dict[str, bytes]:
    """The figures of ``results`` rendered as PNG, by name (``x_axis`` as :func:`make_figures`;
    the bytes of :func:`figure_png`, each figure encoded while the next is drawn)."""
    encoder = png_encoder()
    for name in figure_names(results):
        encoder.add(name, figure_rgba(results, name, x_axis=x_axis))
    return {name: encoder.get(name) for name in encoder.names}


def write_figures(
    results: TrialResults,
    folder: str | Path,
    *,
    pngs: Mapping[str, bytes] | None = None,
    x_axis: str = "auto",
) -> list[Path]:
    """Write the PNG figures of ``results`` into ``folder`` (``<name>_<figure>.png``), through
    :func:`musclesolve.io.figures.write_pngs`."""
    pngs = figure_pngs(results, x_axis=x_axis) if pngs is None else pngs
    return write_pngs(folder, {f"{results.name}_{name}.png": data for name, data in pngs.items()})
