"""Figures (asserted on the figure objects: panels, labels, units) and the HTML trial report."""

from __future__ import annotations

import dataclasses
import io
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from musclesolve.demo.trial import demo_setup_path
from musclesolve.report import html as rh
from musclesolve.report.figures import make_figures
from musclesolve.report.groups import muscle_groups, sign_convention
from musclesolve.trial.run import run


@pytest.fixture(scope="module")
def demo_results():
    return run(demo_setup_path(), write=False)


def _group(groups, action, side):
    (g,) = [g for g in groups if g.action == action and g.side == side]
    return g


def test_functional_groups_of_gait10dof18musc(demo_results):
    r = demo_results
    s = r.solution
    groups = muscle_groups(
        r.info.mean_moment_arms,
        s.dof_names,
        translational=np.array(r.info.dof_units) == "N",
        coordinate_ranges=r.info.coordinate_ranges,
    )
    names = {(g.action, g.side): {s.muscle_names[i] for i in g.muscles} for g in groups}
    # the model's muscles and their textbook actions (Delp et al. 1990)
    assert names[("hip extensors", "right")] == {"glut_max_r", "hamstrings_r"}
    assert names[("hip flexors", "left")] == {"iliopsoas_l", "rect_fem_l"}
    assert names[("knee extensors", "right")] == {"vasti_r", "rect_fem_r"}
    assert names[("knee flexors", "right")] == {"hamstrings_r", "bifemsh_r", "gastroc_r"}
    assert names[("plantarflexors", "left")] == {"gastroc_l", "soleus_l"}
    assert names[("dorsiflexors", "right")] == {"tib_ant_r"}
    assert [g.action for g in groups[::2]] == [
        "hip extensors", "hip flexors", "knee extensors", "knee flexors", "plantarflexors",
        "dorsiflexors",
    ]  # fmt: skip
    assert sign_convention("knee_angle_r", (-2.09, 0.17)) == "+ extension"
    # Rajagopal 2016's knee: range 0…120°, positive = flexion: the groups swap
    flipped = muscle_groups([[0.03, -0.02]], ["knee_angle_r"], coordinate_ranges={
        "knee_angle_r": (0.0, 2.09)})  # fmt: skip
    assert [(g.action, g.muscles) for g in flipped] == [
        ("knee extensors", (1,)), ("knee flexors", (0,))
    ]  # fmt: skip


def _panels(fig):
    """The panels of a figure (:mod:`musclesolve.report.panels`), after checking that the
    figure draws what they hold: no Axes, every label and legend name is a text drawn."""
    assert fig.axes == []  # panels are figure-level artists (one LineCollection per style)
    drawn = set(fig.ms_texts.strings())
    for p in fig.ms_panels:
        for text in (
            *p.title.split("\n"),
            *p.ylabel.split("\n"),
            p.xlabel,
            *(e[0] for e in p.legend),
            *p.xtick_names,
            *(n[2] for n in p.notes),
        ):
            assert not text or text in drawn, text
    return fig.ms_panels


def test_muscle_figures_are_small_multiples_by_group_and_side(demo_results):
    figs = make_figures(demo_results)
    for name in ("muscle_forces", "activations"):
        panels = _panels(figs[name])
        assert len(panels) == 12  # 6 groups × right, left
        assert {(p.row, p.col) for p in panels} == {(r, c) for r in range(6) for c in range(2)}
        titles = [p.title for p in panels if p.title]
        assert titles == ["right", "left"]
        ylabels = [p.ylabel for p in panels if p.ylabel]
        assert len(ylabels) == 6
        unit = "force [N]" if name == "muscle_forces" else "activation [1]"
        assert all(y.endswith(unit) for y in ylabels), ylabels
        xlabels = [p.xlabel for p in panels if p.xlabel]
        assert len(xlabels) == 2 and all("% of gait cycle" in x for x in xlabels)
        for p in panels:  # one colour per muscle within a panel
            cols = [str(ln.color) for ln in p.lines if ln.label[0] != "_"]
            assert len(cols) == len(set(cols))
        # left and right of a row on one scale; tick values written on the left panel only
        for r in range(6):
            right, left = sorted((p for p in panels if p.row == r), key=lambda p: p.col)
            assert right.ylim == left.ylim and right.tick_labels and not left.tick_labels
        # one legend per row, right of the left panel: every muscle of the row, both sides
        legends = [[e[0] for e in p.legend] for p in sorted(panels, key=lambda p: p.row)
                   if p.legend]  # fmt: skip
        assert legends[3] == ["bifemsh", "gastroc", "hamstrings"]  # knee flexors
        assert all(p.col == 1 for p in panels if p.legend)
    forces = _panels(figs["muscle_forces"])
    assert all(p.ylim[0] == 0.0 for p in forces)  # forces ≥ 0: the axis starts at 0
    act = _panels(figs["activations"])[0]
    assert act.ylim == pytest.approx((-0.03, 1.03))
    (bounds,) = [ys for label, ys, _, _ in act.hlines if label == "_bounds"]
    # the bounds drawn: 0, 1 and the model's lower bound (minimum_activation 0.01)
    assert set(np.round(bounds, 6)) == {0.0, 1.0, 0.01}
    # the events of the right column: two right foot strikes (solid), one toe off (dashed)
    marks = {label: (x, ls) for label, x, ls in act.vlines}
    assert marks["_foot_strike"][1] == "-" and marks["_toe_off"][1] == "--"
    np.testing.assert_allclose(marks["_foot_strike"][0], [0, 100], atol=1e-9)
    assert len(marks["_toe_off"][0]) == 1


def test_moment_figure_labels_quantity_unit_and_sign(demo_results):
    panels = _panels(make_figures(demo_results)["moments"])
    assert len(panels) == 7  # hip, knee, ankle × right, left + the lumbar joint
    labels = [p.ylabel for p in panels]
    assert "hip_flexion_r\n[N·m], + flexion" in labels
    assert "knee_angle_l\n[N·m], + extension" in labels
    assert "ankle_angle_r\n[N·m], + dorsiflexion" in labels
    assert any(lab.startswith("lumbar_extension (reserves alone)") for lab in labels)
    legend = [e[0] for p in panels for e in p.legend]
    assert legend == ["net (inverse dynamics)", "muscles", "reserve"]
    for p in panels:  # inverse dynamics beside the muscles' and the reserve's, in every panel
        assert [ln.label for ln in p.lines] == legend


def test_checks_figure_reserves_and_residuals(demo_results):
    """Reserves against 5 % and 10 % of the peak net moment, one bar per joint dof (the dofs
    no muscle crosses written "reserves alone", not drawn as a share); residuals against
    their limits."""
    reserves, residuals = _panels(make_figures(demo_results)["checks"])
    joints = demo_results.dof_summary
    joints = joints[joints["kind"] != "residual"]
    assert list(reserves.xtick_names) == list(joints.index)
    assert {label: tuple(ys) for label, ys, _, _ in reserves.hlines} == {
        "5 %": (5.0,), "10 %": (10.0,)}  # fmt: skip
    ((_, shown, _),) = reserves.bars
    alone = (joints["kind"] == "reserves alone").to_numpy()
    assert alone.any() and np.all(shown[alone] == 0.0)
    notes = [n[2] for n in reserves.notes]
    assert notes.count("reserves alone") == alone.sum()
    rs = demo_results.residual_summary
    assert len(residuals.xtick_names) == len(rs) > 0
    assert residuals.hlines[0][1].tolist() == [100.0] and "[%]" in residuals.ylabel


def test_emg_envelopes_are_drawn_over_the_activations(demo_results):
    t = np.linspace(demo_results.time[0], demo_results.time[-1], 50)
    emg = pd.DataFrame({"soleus_r": np.linspace(0, 1, 50)}, index=pd.Index(t, name="time_s"))
    fig = make_figures(dataclasses.replace(demo_results, emg=emg))["activations"]
    labels = [ln.label for p in _panels(fig) for ln in p.lines]
    assert labels.count("soleus EMG") == 1
    # the setup's [emg] excitations (the emg_excitations table) are drawn the same way
    ex = emg.rename(columns=lambda c: f"{c}_excitation")
    fig = make_figures(dataclasses.replace(demo_results, extra_tables={"emg_excitations": ex}))
    labels = [ln.label for p in _panels(fig["activations"]) for ln in p.lines]
    assert labels.count("soleus EMG") == 1


def test_report_is_self_contained(demo_results):
    from musclesolve.report.figures import figure_pngs

    pngs = figure_pngs(demo_results)
    text = rh.report_html(demo_results, figures=pngs, setup_text=demo_setup_path().read_text())
    assert text.count('src="data:image/png;base64,') == 4
    # nothing outside the file: no URL, stylesheet, script or other image source
    assert not re.search(r"https?://", text)
    assert "<link" not in text and "<script" not in text
    assert len(re.findall(r'src="(?!data:)', text)) == 0
    for heading in ("Settings", "Model", "Solver", "Gait events", "Residuals and reserves",
                    "Figures", "Timings"):  # fmt: skip
        assert f"<h2>{heading}" in text, heading
    assert "per-frame status (77 frames)" in text
    assert "reserves alone" in text and "residual moment" in text


def test_sections_can_be_added(demo_results):
    def extra(results):
        return rh.Section("Knee compartments", "<p>medial 60 %</p>", [("a plot", b"\x89PNG")])

    rh.register_section(extra)
    try:
        text = rh.report_html(demo_results)
    finally:
        rh.SECTION_BUILDERS.remove(extra)
    assert "<h2>Knee compartments</h2><p>medial 60 %</p>" in text
    assert text.count("data:image/png;base64,") == 1


def test_batch_index_links_each_report(tmp_path):
    from musclesolve.batch.run import TrialOutcome

    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "a_report.html").write_text("<html></html>")
    outcomes = [
        TrialOutcome("a", "ok", tmp_path / "a", frames=77, frames_not_optimal=0,
                     peak_force_N={"m0": 10.0, "m1": 30.0}, max_reserve_share=0.001),
        TrialOutcome("b", "failed", tmp_path / "b", error_type="InputError", error="bad"),
    ]  # fmt: skip
    page = rh.batch_index_html(outcomes, tmp_path)
    assert '<a href="a/a_report.html">a</a>' in page
    assert "<td>b</td><td>failed: InputError</td>" in page
    assert "30 (m1)" in page and "0.10" in page
    assert Path(tmp_path / "a" / "a_report.html").is_file()


def _decoded(png: bytes) -> tuple[np.ndarray, dict]:
    """The pixels (RGBA) and the metadata (text chunks, dpi) of a PNG file, read by PIL."""
    from PIL import Image

    with Image.open(io.BytesIO(png)) as im:
        return np.asarray(im.convert("RGBA")), dict(im.info)


def test_the_pngs_are_the_figures_drawn(demo_results):
    """figure_pngs renders the figure objects that make_figures returns (the ones the tests
    read): pixel for pixel, with the same metadata, as their ``savefig``; another trial's
    data give other PNGs."""
    import matplotlib

    from musclesolve.io.figures import png_bytes
    from musclesolve.report import figures as F

    s = demo_results.solution
    other = dataclasses.replace(
        demo_results,
        name="other",
        solution=dataclasses.replace(s, forces=0.5 * s.forces, activations=0.5 * s.activations),
        moments=0.8 * np.asarray(demo_results.moments),
    )
    pngs = F.figure_pngs(other)
    with matplotlib.rc_context(F._RC):
        figs = make_figures(other)
        for name in F.FIGURES:
            ours, ours_info = _decoded(pngs[name])
            theirs, their_info = _decoded(png_bytes(figs[name], dpi=F.DPI))
            assert ours.shape == theirs.shape and np.array_equal(ours, theirs), name
            assert ours_info == their_info, name
    assert pngs["muscle_forces"] != F.figure_pngs(demo_results)["muscle_forces"]


def test_time_axis_on_request_and_without_a_cycle(demo_results):
    from musclesolve.errors import InputError

    fig = make_figures(demo_results, x_axis="time")["moments"]
    assert {p.xlabel for p in _panels(fig)} - {""} == {"time [s]"}
    no_events = dataclasses.replace(
        demo_results, info=dataclasses.replace(demo_results.info, events=None)
    )
    fig = make_figures(no_events)["activations"]
    assert {p.xlabel for p in _panels(fig)} - {""} == {"time [s]"}
    assert all(not p.vlines for p in _panels(fig))  # no events, no marks
    with pytest.raises(InputError, match="needs gait events with a complete cycle"):
        make_figures(no_events, x_axis="cycle")


def test_a_muscle_in_no_group_is_still_drawn(demo_results):
    """A muscle whose moment arms are all below 2 mm is in no functional group: it gets an
    'other muscles' panel of its side, labelled like every other row."""
    R = np.array(demo_results.info.mean_moment_arms)
    k = demo_results.solution.muscle_names.index("tib_ant_l")
    R[:, k] = 0.0
    r = dataclasses.replace(
        demo_results, info=dataclasses.replace(demo_results.info, mean_moment_arms=R)
    )
    panels = _panels(make_figures(r)["muscle_forces"])
    drawn = [ln.label for p in panels for ln in p.lines if ln.label == "tib_ant"]
    assert len(drawn) == 2  # right (dorsiflexors) and left (other muscles)
    labels = [p.ylabel for p in panels if p.ylabel]
    assert "other muscles\nforce [N]" in labels


def test_crowded_rows_name_their_strongest_muscles(demo_results, monkeypatch):
    """Beyond MAX_LINES muscles a row's others are drawn thin and grey as "n more" (gait2392's
    hip extensors are 20); a dof without a side (the lumbar joint) gets right and left panels
    by the muscles' sides."""
    from musclesolve.report import figures as F

    monkeypatch.setattr(F, "MAX_LINES", 1)
    panels = _panels(make_figures(demo_results)["muscle_forces"])
    legends = [[e[0] for e in p.legend] for p in panels if p.legend]
    assert ["gastroc", "2 more"] in legends  # knee flexors: gastroc peaks highest (2032 N)
    groups = muscle_groups([[0.05, 0.04, -0.03]], ["lumbar_extension"],
                           muscle_names=["ercspn_r", "ercspn_l", "extobl_r"])  # fmt: skip
    assert [(g.action, g.side, g.muscles) for g in groups] == [
        ("trunk extensors", "right", (0,)), ("trunk extensors", "left", (1,)),
        ("trunk flexors", "right", (2,)),
    ]  # fmt: skip


def test_figures_encoded_beside_the_drawing_are_the_figure_pngs(demo_results):
    """figure_pngs encodes each figure in a thread while the next is drawn (PngEncoder): the
    same bytes as figure_png, which encodes in the caller's thread, for every figure and in
    the same order; an image the encoder cannot take raises its error from get()."""
    from musclesolve.io.figures import PngEncoder
    from musclesolve.report import figures as F

    pngs = F.figure_pngs(demo_results)
    assert list(pngs) == F.figure_names(demo_results)
    for name, data in pngs.items():
        assert data == F.figure_png(demo_results, name), name
    enc = PngEncoder(dpi=F.DPI)
    enc.add("bad", np.zeros((2, 3, 3), dtype=np.uint8))  # RGB, not RGBA
    with pytest.raises(ValueError, match="RGBA"):
        enc.get("bad")
    with pytest.raises(ValueError, match="already"):
        enc.add("bad", np.zeros((2, 3, 4), dtype=np.uint8))


def test_a_report_prepared_while_the_figures_are_drawn_is_the_report(demo_results):
    """With a figure process, write_results renders the report while the child draws, with
    placeholders for the figures (io.results._PreparedReport): the same HTML as rendering it
    with the figures (the minute of its date line aside); None (rendered anew) when the
    figures are not the expected ones or joint-loading figures came too."""
    from musclesolve.io import results as R
    from musclesolve.report import figures as F

    def undated(text):
        return re.sub(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC", "(date)", text)

    pngs = F.figure_pngs(demo_results)
    names = F.figure_names(demo_results)
    prepared = R._PreparedReport(demo_results, names)
    text = prepared.text(pngs, {})
    assert text is not None and undated(text) == undated(R._report_text(demo_results, pngs, {}))
    assert prepared.text(dict(reversed(pngs.items())), {}) is None
    assert prepared.text(pngs, {"emg": pngs[names[0]]}) is None
