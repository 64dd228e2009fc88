"""The trial report: one self-contained HTML file per trial, and a batch's index page.

The report holds everything a reader needs to judge one trial without any other file: the
settings (the setup file's text), the model, the solver and its per-frame status, the gait
events, the residual and reserve checks of Hicks et al. (2015), the timings, and the figures
embedded as ``data:image/png;base64,…`` URIs. It names no external file or URL (no stylesheet,
no script, no font).

**Adding sections.** Anything that knows how to describe a part of a trial registers a function
``TrialResults → Section | None`` with :func:`register_section` (or passes ``sections=`` to
:func:`report_html`); a :class:`Section` has a title, HTML (built with :func:`table_html`,
:func:`escape` …) and PNG figures, which the report embeds. For example::

    from musclesolve.report.html import Section, register_section, table_html

    def knee_compartments(results):
        t = results.extra_tables.get("knee_compartments")  # a musclesolve.table.Table
        if t is None:
            return None
        return Section("Knee compartments", table_html(t.to_pandas().describe()))

    register_section(knee_compartments)
"""

from __future__ import annotations

import base64
import dataclasses
import datetime
import html
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from musclesolve.table import Table, as_table

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "SECTION_BUILDERS",
    "Section",
    "escape",
    "index_html",
    "register_section",
    "report_html",
    "table_html",
]

escape = html.escape


@dataclasses.dataclass(frozen=True)
class Section:
    """One section of a trial report.

    Attributes
    ----------
    title
        The heading.
    body_html
        HTML inside the section (escape any text with :func:`escape`).
    figures
        (caption, PNG bytes) pairs embedded after the body.
    """

    title: str
    body_html: str = ""
    figures: Sequence[tuple[str, bytes]] = ()


#: Functions adding sections to every report, in order (see the module docstring).
SECTION_BUILDERS: list[Callable[[Any], Section | None]] = []


def register_section(builder: Callable[[Any], Section | None]) -> Callable[[Any], Section | None]:
    """Add ``builder`` to :data:`SECTION_BUILDERS` (usable as a decorator); returns it."""
    if builder not in SECTION_BUILDERS:
        SECTION_BUILDERS.append(builder)
    return builder


def _joint_loading_section(results: Any, pngs: Mapping[str, bytes] | None = None) -> Section | None:
    """Knee compartments, solution-space bands and EMG against activations, when the trial
    computed them (:mod:`musclesolve.report.joint_loading`), as tables and figures: ``pngs``
    (:func:`~musclesolve.report.joint_loading.joint_loading_pngs`, as a run has drawn them for
    its figure files), else drawn here. The first section of every report."""
    from musclesolve.report.joint_loading import caption, joint_loading_pngs, joint_loading_tables

    tables = joint_loading_tables(results)
    if not tables:
        return None
    titles = {
        "compartments": "Knee compartments",
        "bounds_forces": "Solution space: muscle forces",
        "bounds_contact": "Solution space: contact forces",
        "emg": "EMG against activations",
    }
    body = "".join(
        f"<h3>{escape(titles.get(k, k))}</h3>" + table_html(df) for k, df in tables.items()
    )
    pngs = joint_loading_pngs(results) if pngs is None else pngs
    figs = tuple((caption(k), png) for k, png in pngs.items())
    return Section("Joint loading", body, figs)


#: The stylesheet of every musclesolve HTML page (trial reports, batch index, bench report)
REPORT_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:1.5em auto;max-width:1100px;
color:#222;padding:0 1em}
h1{font-size:1.5em;margin-bottom:.2em}h2{font-size:1.2em;border-bottom:1px solid #ccc;
padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0}
th,td{border:1px solid #ddd;padding:.2em .5em;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}
.bad{color:#b00;font-weight:600}.good{color:#070}.muted{color:#777}
.kv td{text-align:left}figure{margin:1em 0}figcaption{font-size:.85em;color:#555}
img{max-width:100%}pre{background:#f7f7f7;padding:.6em;overflow-x:auto;font-size:.8em}
.cards{display:flex;flex-wrap:wrap;gap:.6em}.card{border:1px solid #ddd;border-radius:4px;
padding:.4em .7em;min-width:9em}.card b{display:block;font-size:1.15em}
"""


def table_html(
    df: Table | pd.DataFrame, *, float_format: str = "{:.4g}", index: bool = True
) -> str:
    """A table (:class:`~musclesolve.table.Table` or DataFrame) as an HTML table (numbers with
    ``float_format``; NaN shown as –)."""

    def fmt(v: Any) -> str:
        if isinstance(v, bool | np.bool_):
            return "yes" if v else "no"
        if isinstance(v, float | np.floating):
            return "–" if not np.isfinite(v) else float_format.format(v)
        return escape(str(v))

    t = as_table(df)
    head = ([escape(str(t.index_name or ""))] if index else []) + [
        escape(str(c)) for c in t.columns
    ]
    rows = []
    cols = [c.tolist() for c in t.data]
    for i, idx in enumerate(t.index.tolist()):
        values = [c[i] for c in cols]
        first = f"{idx:.4f}" if isinstance(idx, float | np.floating) else str(idx)
        cells = ([f"<td>{escape(first)}</td>"] if index else []) + [
            f"<td>{fmt(v)}</td>" for v in values
        ]
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return (
        "<table><thead><tr>"
        + "".join(f"<th>{h}</th>" for h in head)
        + "</tr></thead><tbody>"
        + "".join(rows)
        + "</tbody></table>"
    )


def _kv(pairs: Sequence[tuple[str, Any]]) -> str:
    return (
        '<table class="kv">'
        + "".join(f"<tr><th>{escape(k)}</th><td>{escape(str(v))}</td></tr>" for k, v in pairs)
        + "</table>"
    )


def _img(png: bytes, caption: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return (
        f'<figure><img alt="{escape(caption)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{escape(caption)}</figcaption></figure>"
    )


def key_figures(results: Any) -> dict[str, str]:
    """The few numbers of a trial a reader looks at first (report header, batch index)."""
    s = results.solution
    info = results.info_or_default
    out = {
        "frames": str(s.n_frames),
        "frames not optimal": str(int((~s.ok).sum())),
        "max joint reserve share": f"{100 * results.max_reserve_share:.2f} %",
    }
    rs = results.labelled.residual_summary
    if len(rs):
        n_ok = int(np.sum(rs.column("within_limit")))
        out["residuals within Hicks limits"] = f"{n_ok} of {len(rs)}"
    ms = results.labelled.muscle_summary
    peak = np.asarray(ms.column("peak_force_N"), dtype=float)
    if len(ms) and not np.isnan(peak).all():
        k = int(np.nanargmax(peak))  # Series.idxmax: the first largest, NaN skipped
        out["peak muscle force"] = f"{peak[k]:.0f} N ({ms.index[k]})"
    ev = info.events
    if ev is not None and ev.cycle is not None:
        c = ev.cycle
        out["gait cycle"] = f"{c[0]} {c[1]:.3f}–{c[2]:.3f} s"
    out["solve"] = f"{s.wall_time_s * 1e3:.0f} ms ({s.solver})"
    return out


FIGURE_CAPTIONS = {
    "muscle_forces": "Muscle forces by functional group, right and left.",
    "activations": "Muscle activations by functional group (bounds dotted).",
    "moments": "Net joint moments from inverse dynamics beside those the muscles and reserves "
    "produce.",
    "checks": "Reserves against 5 % and 10 % of the peak net joint moment; residuals against "
    "their limits (Hicks et al. 2015).",
}


def report_html(
    results: Any,
    *,
    figures: Mapping[str, bytes] | None = None,
    setup_text: str | None = None,
    sections: Sequence[Section] = (),
    version: str = "",
    joint_loading_figures: Mapping[str, bytes] | None = None,
) -> str:
    """The self-contained HTML report of one trial (module docstring).

    Parameters
    ----------
    results
        A :class:`~musclesolve.trial.results.TrialResults`.
    figures
        Figure name → PNG bytes (:func:`musclesolve.report.figures.figure_pngs`).
    setup_text
        The setup file's text, shown verbatim.
    sections
        Extra sections, after those of :data:`SECTION_BUILDERS`.
    joint_loading_figures
        The joint-loading figures (name → PNG bytes,
        :func:`~musclesolve.report.joint_loading.joint_loading_pngs`) when already drawn;
        ``None``: drawn here when the trial has joint-loading tables.
    """
    s = results.solution
    info = results.info_or_default
    parts: list[str] = []
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    parts.append(f"<h1>{escape(results.name)}</h1>")
    parts.append(
        f'<p class="muted">musclesolve {escape(version)} · static optimisation · {now}</p>'
    )
    cards = "".join(
        f'<div class="card">{escape(k)}<b>{escape(v)}</b></div>'
        for k, v in key_figures(results).items()
    )
    parts.append(f'<div class="cards">{cards}</div>')
    notes = getattr(results, "notes", ())
    if notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{escape(n)}</li>" for n in notes))
        parts.append("</ul>")

    parts.append("<h2>Settings</h2>")
    parts.append(_kv([(str(k), v) for k, v in results.settings.items()]))
    if setup_text:
        parts.append(f"<pre>{escape(setup_text)}</pre>")

    parts.append("<h2>Model</h2>")
    model = dict(info.model)
    act = [f"{a} ({k})" for a, k in zip(s.actuator_names, info.actuator_kinds, strict=False)]
    parts.append(
        _kv(
            [
                ("model", model.get("name", "–")),
                ("file", model.get("file", "–")),
                ("muscles", f"{len(s.muscle_names)}: {', '.join(s.muscle_names)}"),
                ("dofs", f"{len(s.dof_names)}: {', '.join(s.dof_names)}"),
                ("other actuators", ", ".join(act) or "none"),
            ]
        )
    )

    parts.append("<h2>Solver</h2>")
    n_bad = int((~s.ok).sum())
    parts.append(
        _kv(
            [
                ("criterion", s.criterion),
                ("solver", s.solver),
                ("solver settings", dict(s.settings) or "defaults"),
                (
                    "wall time",
                    f"{s.wall_time_s * 1e3:.1f} ms ({s.wall_time_per_frame_s * 1e6:.1f} µs/frame)",
                ),
                ("frames not optimal", f"{n_bad} of {s.n_frames}"),
            ]
        )
    )
    st = results.labelled.status
    bad = "" if not n_bad else " open"
    parts.append(
        f"<details{bad}><summary>per-frame status ({s.n_frames} frames)</summary>"
        + table_html(st)
        + "</details>"
    )

    ev = results.labelled.events
    if ev is not None:
        parts.append(f"<h2>Gait events</h2><p>{escape(info.events.source)}</p>")
        parts.append(table_html(ev, index=False))

    parts.append("<h2>Residuals and reserves (Hicks et al. 2015)</h2>")
    f, h = info.peak_external_force_N, info.com_height_m
    if f is not None:
        lim = f"peak external force {f:.1f} N: residual forces ≤ 5 % = {0.05 * f:.1f} N"
        if h is not None:
            lim += (
                f"; residual moments ≤ 1 % × COM height {h:.3f} m × {f:.1f} N "
                f"= {0.01 * h * f:.2f} N·m"
            )
        parts.append(f"<p>{escape(lim)}.</p>")
    rs = results.labelled.residual_summary
    if len(rs):
        parts.append(table_html(rs))
    parts.append(
        "<p>Reserves against the peak net joint moment: ≤ 5 % good, ≤ 10 % acceptable; dofs that "
        "no muscle crosses are actuated by reserves alone (reported, not flagged).</p>"
    )
    parts.append(table_html(results.labelled.dof_summary))
    parts.append("<h2>Muscles</h2>")
    parts.append(table_html(results.labelled.muscle_summary))

    figs = dict(figures or {})
    if figs:
        parts.append("<h2>Figures</h2>")
        for name, png in figs.items():
            parts.append(_img(png, FIGURE_CAPTIONS.get(name, name)))

    extra = [_joint_loading_section(results, joint_loading_figures)]
    extra += [b(results) for b in SECTION_BUILDERS]
    for sec in [x for x in extra if x is not None] + list(sections):
        parts.append(f"<h2>{escape(sec.title)}</h2>{sec.body_html}")
        for caption, png in sec.figures:
            parts.append(_img(png, caption))

    if info.timings_s:
        parts.append("<h2>Timings</h2>")
        parts.append(_kv([(k, f"{v:.3f} s") for k, v in info.timings_s.items()]))
    return (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        f"<title>{escape(results.name)} — musclesolve report</title><style>{REPORT_CSS}</style>"
        "</head><body>" + "\n".join(parts) + "</body></html>\n"
    )


def index_html(rows: Sequence[Mapping[str, Any]], *, title: str = "musclesolve batch") -> str:
    """A batch's index page: one row per trial with a link to its report (relative path,
    ``"report"`` key) and its key figures (every other key, in the order of the first row)."""
    cols: list[str] = []
    for r in rows:
        for k in r:
            if k not in ("name", "report") and k not in cols:
                cols.append(k)
    head = "".join(f"<th>{escape(c)}</th>" for c in ["trial", *cols])
    body = []
    for r in rows:
        name = escape(str(r.get("name", "")))
        link = r.get("report")
        first = f'<a href="{escape(str(link))}">{name}</a>' if link else name
        cells = "".join(f"<td>{escape(str(r.get(c, '')))}</td>" for c in cols)
        body.append(f"<tr><td>{first}</td>{cells}</tr>")
    return (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        f"<title>{escape(title)}</title><style>{REPORT_CSS}</style></head><body>"
        f"<h1>{escape(title)}</h1><p>{len(rows)} trials</p>"
        f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"
        "</body></html>\n"
    )


def relative_link(target: Path, start: Path) -> str:
    """``target`` relative to the folder ``start``, with forward slashes."""
    return Path(os.path.relpath(target, start)).as_posix()


def batch_index_html(outcomes: Sequence[Any], root: Path) -> str:
    """The index page of a batch (:func:`index_html`) from its
    :class:`~musclesolve.batch.run.TrialOutcome` objects: per trial a link to
    ``<output_dir>/<name>_report.html`` (when written) and its key figures."""
    rows = []
    for o in outcomes:
        report = Path(o.output_dir) / f"{o.name}_report.html"
        peak = max(o.peak_force_N.items(), key=lambda kv: kv[1]) if o.peak_force_N else None
        share = o.max_reserve_share
        rows.append(
            {
                "name": o.name,
                "report": relative_link(report, root) if report.is_file() else None,
                "status": o.status if not o.error else f"{o.status}: {o.error_type}",
                "frames": "" if o.frames is None else o.frames,
                "frames not optimal": "" if o.frames_not_optimal is None else o.frames_not_optimal,
                "max joint reserve share [%]": "" if share is None else f"{100 * share:.2f}",
                "peak muscle force [N]": "" if peak is None else f"{peak[1]:.0f} ({peak[0]})",
                "wall time [s]": f"{o.wall_time_s:.2f}",
            }
        )
    return index_html(rows, title=f"musclesolve batch: {root.name}")
