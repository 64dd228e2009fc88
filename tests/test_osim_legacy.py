"""OpenSim 1.x-2.3 muscle paths, read as OpenSim 4.6 reads them when it loads such a document.

opensim-core's own inverse-dynamics test (Applications/ID/tests/testID.cpp, ``testArm26``) runs
``arm26_Setup_InverseDynamics.xml`` on an ``arm26.osim`` of Version 10901, whose muscles hold
``<MusclePointSet>`` and ``<MuscleWrapSet>`` of ``<MusclePoint>`` and ``<MuscleWrap>`` elements
directly (no GeometryPath). References: OpenSim 4.6 run on that very file
(``tests/data/opensim-4.6-legacy-arm26``, ``tools/make_legacy_arm26_reference.py``), the test's
standard ``std_arm26_InverseDynamics.sto``, and the OpenSim 4.6 arm26 case of ../shared.
"""

from __future__ import annotations

import math
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from musclesolve.cli import EXIT_OK, main
from musclesolve.errors import ModelError
from musclesolve.io.osim import read_osim
from musclesolve.io.storage import read_storage
from musclesolve.model import ConditionalPathPoint, MovingPathPoint, PathGeometry
from musclesolve.trial.inverse_dynamics import run_id_setup
from tests.conftest import shared_path
from tests.geometry_refs import moment_arm_errors

pytestmark = pytest.mark.shared

TESTS = ("data", "opensim-core-tests", "Applications", "ID", "tests", "resources")
REF = ("reference", "opensim-4.6", "arm26")
RES = ("data", "opensim-core-tests", "Applications", "Analyze", "tests", "resources")
LEGACY = Path(__file__).parent / "data" / "opensim-4.6-legacy-arm26"
TRI = "/OpenSimDocument/Model[@name='arm26']/ForceSet/objects/Thelen2003Muscle[@name='TRIlong']"


def _column_errors(res, ref_path: Path) -> dict[str, tuple[float, float]]:
    """(max |difference|, RMS difference) per column of the reference file, on the same rows."""
    ref = read_storage(ref_path)
    np.testing.assert_allclose(res.time, ref.time, rtol=0, atol=1e-12)
    out = {}
    for lab in ref.labels:
        d = res.column(lab) - ref.column(lab)
        out[lab] = (float(np.abs(d).max()), float(np.sqrt(np.mean(d**2))))
    return out


# --- 1. testID.cpp's testArm26 -------------------------------------------------------------


def test_testid_arm26_setup_matches_the_standard_and_opensim_46():
    """The test's own setup (Version 20303) and model (Version 10901), read in place."""
    res = run_id_setup(shared_path(*TESTS, "arm26_Setup_InverseDynamics.xml"), write=False)
    assert res.time.size == 121 and res.labels == ("r_shoulder_elev_moment", "r_elbow_flex_moment")
    std = _column_errors(res, shared_path(*TESTS, "std_arm26_InverseDynamics.sto"))
    # testID.cpp: CHECK_STORAGE_AGAINST_STANDARD(..., std::vector<double>(23, 1e-2)), the RMS
    # error of each column below 0.01 N·m; measured RMS 1.4e-4, max 1.4e-3 N·m (the standard
    # was written by an older OpenSim with 8 decimals); the max is held to the same 0.01
    assert max(rms for _, rms in std.values()) < 1e-2, std
    assert max(mx for mx, _ in std.values()) < 1e-2, std
    own = _column_errors(res, LEGACY / "inverse_dynamics.sto")
    # OpenSim 4.6 running the same setup on the same file: the same algorithm (as
    # test_inverse_dynamics.py::test_arm26 with the 4.6 model, bar 1e-8); measured 2.5e-12 N·m
    assert max(mx for mx, _ in own.values()) < 1e-8, own


def test_testid_arm26_through_the_command_line(tmp_path, capsys):
    """``musclesolve run arm26_Setup_InverseDynamics.xml -o DIR`` in a copy of the folder (the
    setup's paths are relative to it) writes what the in-place run computes."""
    work = tmp_path / "resources"
    work.mkdir()
    for name in ("arm26_Setup_InverseDynamics.xml", "arm26.osim", "arm26_InverseKinematics.mot"):
        shutil.copy(shared_path(*TESTS, name), work / name)
    out = tmp_path / "out"
    assert main(["run", str(work / "arm26_Setup_InverseDynamics.xml"), "-o", str(out)]) == EXIT_OK
    assert "2 generalized forces" in capsys.readouterr().out
    written = read_storage(out / "arm26_InverseDynamics.sto")
    errs = _column_errors(written, LEGACY / "inverse_dynamics.sto")
    # the in-place run's bar; what the .sto's 16 significant digits keep of it
    assert max(mx for mx, _ in errs.values()) < 1e-8, errs


# --- 2. the converted muscles ----------------------------------------------------------------


@pytest.fixture(scope="module")
def legacy():
    model = read_osim(shared_path(*TESTS, "arm26.osim"))
    names = list(model.coordinate_names)
    q = pd.read_csv(shared_path(*REF, "state_q.csv"))[names].to_numpy()
    u = pd.read_csv(shared_path(*REF, "state_u.csv"))[names].to_numpy()
    exact = PathGeometry(model)
    opensim = PathGeometry(model, kinematics=exact.kinematics, moment_arm_method="opensim")
    return model, exact.evaluate(q, u), opensim.evaluate(q, u)


def test_legacy_paths_match_opensim_46_loading_the_same_file(legacy):
    """Lengths, speeds and computeMomentArm of OpenSim 4.6 on the Version 10901 file itself."""
    model, (L, _, _), (Lo, Vo, Ro) = legacy
    mus = list(model.muscle_names)
    assert mus == ["TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA"]
    ref_L = pd.read_csv(LEGACY / "mtu_length_m.csv")[mus].to_numpy()
    ref_V = pd.read_csv(LEGACY / "mtu_lengthening_speed_mps.csv")[mus].to_numpy()
    ref_R = pd.read_csv(LEGACY / "moment_arms_m.csv")
    assert len(ref_R.columns) == 1 + 12  # every pair, zeros included
    # the bars of test_wrapping_arm26.py's pipeline tests (OpenSim's wrapping reproduced step by
    # step: round-off only): measured 2.5e-16 m, 1.0e-15 m/s, 9.2e-16 m
    assert np.abs(L - ref_L).max() < 1e-12
    np.testing.assert_allclose(Lo, L, rtol=0, atol=1e-15)
    assert np.abs(Vo - ref_V).max() < 1e-12
    err = moment_arm_errors(model, Ro, ref_R)
    assert max(err.values()) < 1e-12, err


def test_legacy_paths_match_the_46_model_to_its_rounding(legacy):
    """The shared OpenSim 4.6 arm26 case (opensim-models' 4.x arm26.osim) has the same paths;
    its wrap-object rotations carry 6 significant digits where the 1.x file has 8."""
    model, (L, _, _), (_, _, Ro) = legacy
    mus = list(model.muscle_names)
    ref_L = pd.read_csv(shared_path(*REF, "mtu_length_m.csv"))[mus].to_numpy()
    # test_paths.py's bars (issue 4): 1e-7 m lengths, 1e-6 m moment arms; measured 7.4e-9 m and
    # 2.8e-9 m, the effect of the rotations' rounding (<= 5.5e-7 rad)
    assert np.abs(L - ref_L).max() < 1e-7
    err = moment_arm_errors(model, Ro, pd.read_csv(shared_path(*REF, "moment_arms_m.csv")))
    assert max(err.values()) < 1e-6, err


def test_legacy_muscles_are_the_46_models_muscles():
    """Point by point, wrap by wrap and parameter by parameter, the 1.x model's muscles are the
    4.x model's, where the 4.x model's ``base`` body (welded to the ground with a pure
    translation, so lengths and moment arms are the same) is the 1.x model's ground."""
    old = read_osim(shared_path(*TESTS, "arm26.osim"))
    new = read_osim(shared_path(*REF, "model.osim"))
    assert old.extra["osim_version"] == "10901"
    (weld,) = [j for j in new.joints if j.child == "base"]
    assert weld.type == "WeldJoint" and weld.parent == "ground"
    np.testing.assert_array_equal(weld.parent_offset.R, np.eye(3))
    np.testing.assert_array_equal(weld.child_offset.R, np.eye(3))
    body = {"ground": "base"}
    assert old.muscle_names == new.muscle_names
    for mo, mn in zip(old.muscles, new.muscles, strict=True):
        assert mo.class_name == mn.class_name == "Thelen2003Muscle"
        # pennation_angle (the 1.x name) read as pennation_angle_at_optimal (Muscle.cpp:94);
        # Vmax/Vmax0/damping/muscle_model are no 4.6 properties: max_contraction_velocity 10
        assert mo.parameters == mn.parameters, mo.name
        assert mo.path.wraps == mn.path.wraps, mo.name
        assert len(mo.path.points) == len(mn.path.points), mo.name
        for po, pn in zip(mo.path.points, mn.path.points, strict=True):
            assert type(po) is type(pn) and po.name == pn.name
            assert body.get(po.body, po.body) == pn.body, po.name
            np.testing.assert_array_equal(po.location, pn.location)  # type: ignore[union-attr]
    assert sum(len(m.path.wraps) for m in old.muscles) == 7
    assert [w.name for w in old.wrap_objects] == [w.name for w in new.wrap_objects]
    for wo, wn in zip(old.wrap_objects, new.wrap_objects, strict=True):
        assert type(wo) is type(wn) and body.get(wo.body, wo.body) == wn.body
        assert (wo.translation, wo.quadrant, wo.active) == (wn.translation, wn.quadrant, wn.active)
        for a, b in zip(wo.xyz_body_rotation, wn.xyz_body_rotation, strict=True):
            # the 4.x file's value is the 1.x file's rounded to 6 significant digits
            assert abs(a - b) <= 0.5 * 10 ** (math.floor(math.log10(abs(a))) - 5), wo.name


def test_legacy_muscles_are_those_of_the_23_file_with_geometry_paths():
    """opensim-core's arm26_bounds.osim (Analyze tests, Version 20300: the same model written by
    OpenSim 2.3 with <GeometryPath>s, same digits) reads as the same muscles and wrap objects."""
    old = read_osim(shared_path(*TESTS, "arm26.osim"))
    gp = read_osim(shared_path(*RES, "arm26_bounds.osim"))
    assert gp.extra["osim_version"] == "20300"
    assert old.muscle_names == gp.muscle_names
    for mo, mg in zip(old.muscles, gp.muscles, strict=True):
        assert mo.path == mg.path and mo.parameters == mg.parameters, mo.name
    assert old.wrap_objects == gp.wrap_objects


# --- 1.x names of conditional and moving points ----------------------------------------------

_1X_POINTS = {
    "PathPoint": "MusclePoint",
    "ConditionalPathPoint": "MuscleViaPoint",
    "MovingPathPoint": "MovingMusclePoint",
}


def _in_1x_layout(text: str, version: str, via_coordinates: bool) -> str:
    """An OpenSim 3.x model rewritten in the OpenSim 1.x muscle layout, as OpenSim 1.x-2.3
    wrote it (cf. the mirror's Applications/Analyze/tests/resources/subject01_simbody.osim,
    Version 10900): each muscle's PathPointSet/PathWrapSet moved out of its GeometryPath as
    MusclePointSet/MuscleWrapSet; points renamed MusclePoint, MuscleViaPoint,
    MovingMusclePoint; a moving point's x_location... as XAttachment... with natCubicSpline
    for SimmSpline; with ``via_coordinates`` a via point's <coordinate> as <coordinates>."""
    root = ET.fromstring(text)
    root.set("Version", version)
    for mus in root.iterfind("Model/ForceSet/objects/*"):
        gp = mus.find("GeometryPath")
        if gp is None:
            continue
        for new, old in (("PathPointSet", "MusclePointSet"), ("PathWrapSet", "MuscleWrapSet")):
            s = gp.find(new)
            if s is not None:
                s.tag = old
                mus.append(s)
        mus.remove(gp)
        for p in mus.iterfind("MusclePointSet/objects/*"):
            p.tag = _1X_POINTS[p.tag]
            if p.tag == "MovingMusclePoint":
                for ax in "xyz":
                    loc = p.find(f"{ax}_location")
                    assert loc is not None
                    loc.tag = f"{ax.upper()}Attachment"
                for sp in p.iter("SimmSpline"):
                    sp.tag = "natCubicSpline"
            if via_coordinates and p.tag == "MuscleViaPoint":
                c = p.find("coordinate")
                assert c is not None
                c.tag = "coordinates"
    return ET.tostring(root, encoding="unicode")


@pytest.mark.parametrize(("version", "via_coordinates"), [("20301", False), ("20001", True)])
def test_1x_via_and_moving_points_read_as_the_3x_model(tmp_path, version, via_coordinates):
    """OpenSim's own 3.x g10 (subject01_adjusted_spring.osim: ConditionalPathPoints,
    MovingPathPoints with MultiplierFunction(SimmSpline)) in the 1.x layout reads as the same
    muscles (ConditionalPathPoint.cpp:62 renames <coordinates> up to Version 20001 only).
    OpenSim 4.6 itself loads both variants to the original's lengths (checked once, 20 random
    poses, 18 muscles: max |ΔL| = 0)."""
    src = shared_path(*RES, "subject01_adjusted_spring.osim")
    text = _in_1x_layout(src.read_text(), version, via_coordinates)
    assert "<GeometryPath" not in text and "<MuscleViaPoint" in text
    assert "<XAttachment" in text and "<natCubicSpline" in text
    assert ("<coordinates>hip_flexion_r" in text) == via_coordinates
    f = tmp_path / "g10_1x.osim"
    f.write_text(text)
    old, new = read_osim(f), read_osim(src)
    assert old.muscle_names == new.muscle_names
    kinds = {type(p) for m in old.muscles for p in m.path.points}
    assert {ConditionalPathPoint, MovingPathPoint} <= kinds
    for mo, mn in zip(old.muscles, new.muscles, strict=True):
        assert mo == mn, mo.name  # name, class, properties, sub-elements, path point by point


def test_1x_names_inside_a_geometry_path_of_a_4x_file(tmp_path):
    """Inside a GeometryPath the 1.x names are read in any version (renamed types): OpenSim 4.6
    loads this variant of the 4.6 case's arm26 model (Version 40000; every muscle's
    <MusclePointSet>, TRIlong's first point a <MusclePoint>) with the same points and lengths
    (checked once: TRIlong 5 points, 0.27760917727192447 m at the default pose in both)."""
    root = ET.parse(shared_path(*REF, "model.osim")).getroot()
    assert root.get("Version") == "40000"
    for s in root.iterfind(".//GeometryPath/PathPointSet"):
        s.tag = "MusclePointSet"
    p1 = root.find(".//MusclePointSet/objects/PathPoint[@name='TRIlong-P1']")
    assert p1 is not None
    p1.tag = "MusclePoint"
    f = tmp_path / "arm26_4x_1x_names.osim"
    f.write_text(ET.tostring(root, encoding="unicode"))
    old, new = read_osim(f), read_osim(shared_path(*REF, "model.osim"))
    assert len(old.muscles) == 6
    for mo, mn in zip(old.muscles, new.muscles, strict=True):
        assert mo == mn, mo.name


# --- 3. what cannot be read: a ModelError naming the element and where it is -----------------


def _variant(tmp_path: Path, change) -> Path:
    """The 1.x arm26 file with ``change(root, trilong)`` applied to its XML tree."""
    root = ET.parse(shared_path(*TESTS, "arm26.osim")).getroot()
    mus = root.find("Model/ForceSet/objects/Thelen2003Muscle[@name='TRIlong']")
    assert mus is not None
    change(root, mus)
    f = tmp_path / "arm26_variant.osim"
    f.write_text(ET.tostring(root, encoding="unicode"))
    return f


def _retag(mus: ET.Element, path: str, tag: str) -> None:
    el = mus.find(path)
    assert el is not None, path
    el.tag = tag


def _set_text(mus: ET.Element, path: str, text: str) -> None:
    el = mus.find(path)
    assert el is not None, path
    el.text = text


def _empty_points(root: ET.Element, mus: ET.Element) -> None:
    objs = mus.find("MusclePointSet/objects")
    assert objs is not None
    objs.clear()


def _add_geometry_path(root: ET.Element, mus: ET.Element) -> None:
    gp = ET.SubElement(mus, "GeometryPath")
    ET.SubElement(ET.SubElement(gp, "PathPointSet"), "objects")


CASES = {
    "point-class": (  # a point class that is neither a current nor a 1.x name
        lambda r, m: _retag(
            m, "MusclePointSet/objects/MusclePoint[@name='TRIlong-P2']", "MuscleFixedPoint"
        ),
        f"{TRI}/MusclePointSet/objects/MuscleFixedPoint[@name='TRIlong-P2']",
        "<MuscleFixedPoint> in <MusclePointSet> is not supported; supported: PathPoint, "
        "ConditionalPathPoint, MovingPathPoint (OpenSim 1.x names: MusclePoint, "
        "MuscleViaPoint, MovingMusclePoint)",
    ),
    "wrap-class": (  # an element of the wrap set that is no path wrap
        lambda r, m: _retag(m, "MuscleWrapSet/objects/MuscleWrap", "MuscleObstacle"),
        f"{TRI}/MuscleWrapSet/objects/MuscleObstacle",
        "<MuscleObstacle> in <MuscleWrapSet> is not supported; supported: PathWrap "
        "(OpenSim 1.x names: MuscleWrap)",
    ),
    "wrap-object": (
        lambda r, m: _set_text(m, "MuscleWrapSet/objects/MuscleWrap/wrap_object", " nowhere "),
        f"{TRI}/MuscleWrapSet/objects/MuscleWrap",
        "wrap object 'nowhere' not found on any body",
    ),
    "point-body": (
        lambda r, m: _set_text(
            m, "MusclePointSet/objects/MusclePoint[@name='TRIlong-P2']/body", "r_femur"
        ),
        f"{TRI}/MusclePointSet/objects/MusclePoint[@name='TRIlong-P2']",
        "body 'r_femur' not found",
    ),
    "version": (  # muscle-level sets are moved into a GeometryPath only up to Version 20301
        lambda r, m: r.set("Version", "30000"),
        f"{TRI}/MusclePointSet",
        "<MusclePointSet> in a Version 30000 document (OpenSim moves a muscle's "
        "<MusclePointSet> into its GeometryPath in documents of Version ≤ 20301 only",
    ),
    "beside-geometrypath": (  # OpenSim would read the GeometryPath, not the muscle's sets
        _add_geometry_path,
        f"{TRI}/MusclePointSet",
        "<MusclePointSet> beside its <GeometryPath>: OpenSim 4.6 would not read it",
    ),
    "empty": (
        _empty_points,
        f"{TRI}/MusclePointSet",
        "Thelen2003Muscle's <MusclePointSet> holds no path points",
    ),
    "no-path": (
        lambda r, m: (_retag(m, "MusclePointSet", "Unused"), _retag(m, "MuscleWrapSet", "Unused2")),
        TRI,
        "Thelen2003Muscle without <GeometryPath> (or, in this OpenSim 1.x-2.3 document, "
        "<MusclePointSet>)",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_unreadable_1x_path_names_element_and_xpath(tmp_path, case):
    change, where, message = CASES[case]
    f = _variant(tmp_path, change)
    with pytest.raises(ModelError) as e:
        read_osim(f)
    assert str(e.value).startswith(f"{f}: {where}: "), str(e.value)
    assert message in str(e.value)


def test_opensim_16_layout_is_refused(tmp_path):
    """Version 10600 documents keep the muscles in an <ActuatorSet> (renamed ForceSet by
    Model::updateFromXMLNode): refused by name, not read as a model without muscles."""
    f = _variant(tmp_path, lambda r, m: _retag(r, "Model/ForceSet", "ActuatorSet"))
    with pytest.raises(ModelError) as e:
        read_osim(f)
    assert str(e.value).startswith(f"{f}: /OpenSimDocument/Model[@name='arm26']/ActuatorSet: ")
    assert "<ActuatorSet> (the OpenSim 1.6 layout of Version 10600 documents)" in str(e.value)
