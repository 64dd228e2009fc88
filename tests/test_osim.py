"""Tests of musclesolve.io.osim: reading .osim models (4.x and 3.x) and force sets."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from musclesolve.errors import InputError, ModelError, MuscleSolveWarning
from musclesolve.io.osim import ActuatorDefaults, read_force_set, read_osim
from musclesolve.model import (
    CoordinateActuator,
    MovingPathPoint,
    PathGeometry,
    PointActuator,
    TorqueActuator,
)
from musclesolve.model.forces import CoordinateLimitForce
from tests.conftest import shared_path

RES = ("data", "opensim-core-tests", "Applications", "Analyze", "tests", "resources")


@pytest.mark.shared
def test_g10_contents():
    m = read_osim(shared_path("reference", "opensim-4.6", "g10", "model.osim"))
    assert m.ground_name == "ground"
    assert m.body_names[0] == "pelvis" and len(m.bodies) == 12
    assert len(m.muscles) == 18 and {x.class_name for x in m.muscles} == {
        "Millard2012EquilibriumMuscle"
    }
    pelvis = m.bodies[0]
    assert pelvis.mass == 11.3751712907406  # <mass> of Body pelvis in the file
    assert m.coordinates[2].name == "pelvis_ty" and m.coordinates[2].motion_type == "translational"
    assert m.coordinates[2].default_value == pytest.approx(1.015)
    knee = next(j for j in m.joints if j.name == "knee_r")
    assert knee.type == "CustomJoint"
    rf = m.muscles[m.muscle_names.index("rect_fem_r")]
    assert isinstance(rf.path.points[2], MovingPathPoint)
    assert rf.properties["max_isometric_force"] == "1169"
    assert "ActiveForceLengthCurve" in rf.sub_elements
    assert rf.parameters is not None  # musclesolve.muscles.parameters is present
    assert "Delp" in m.publications


@pytest.mark.shared
def test_old_format_g10_equals_new_format_to_the_files_rounding():
    # subject01_adjusted_spring.osim (Version 30000) is the g10 model written by OpenSim 3 with
    # fewer digits (e.g. location_in_parent -0.072437806 vs -0.0724377999999): agreement to
    # about 3e-7 m is what the files allow; plus a CoordinateLimitForce (read, in SI).
    old = read_osim(shared_path(*RES, "subject01_adjusted_spring.osim"))
    (clf,) = old.forces
    assert isinstance(clf, CoordinateLimitForce) and clf.coordinate == "ankle_angle_r"
    # the file's degrees: upper limit 5°, 30 N·m/°, damping 0.01 N·m·s/°, transition 2°
    assert clf.upper_limit == pytest.approx(np.radians(5.0), rel=1e-15)
    assert clf.upper_stiffness == pytest.approx(30.0 * 180.0 / np.pi, rel=1e-15)
    assert clf.damping == pytest.approx(0.01 * 180.0 / np.pi, rel=1e-15)
    assert clf.transition == pytest.approx(np.radians(2.0), rel=1e-15)
    new = read_osim(shared_path("reference", "opensim-4.6", "g10", "model.osim"))
    assert old.extra["osim_version"] == "30000"
    assert old.coordinate_names == new.coordinate_names
    assert old.body_names == new.body_names
    assert old.muscle_names == new.muscle_names
    assert {type(a) for a in old.actuators} == {
        CoordinateActuator,
        PointActuator,
        TorqueActuator,
    }
    q = pd.read_csv(shared_path("reference", "opensim-4.6", "g10", "state_q.csv"))[
        list(new.coordinate_names)
    ].to_numpy()
    L_old = PathGeometry(old).lengths(q)
    L_new = PathGeometry(new).lengths(q)
    assert np.abs(L_old - L_new).max() < 3e-7


@pytest.mark.shared
def test_old_format_unsupported_force_raises_with_path(tmp_path):
    src = shared_path(*RES, "subject01_adjusted_spring.osim").read_text()
    f = tmp_path / "contact.osim"
    f.write_text(
        src.replace(
            '<CoordinateLimitForce name="AnkleLimitSpringDamper">',
            '<HuntCrossleyForce name="foot_contact"/>'
            '<CoordinateLimitForce name="AnkleLimitSpringDamper">',
            1,
        )
    )
    with pytest.raises(ModelError) as exc:
        read_osim(f)
    msg = str(exc.value)
    assert "HuntCrossleyForce" in msg and "ForceSet" in msg and "Thelen2003Muscle" in msg
    assert "CoordinateLimitForce" in msg  # in the supported list


def test_hunt_crossley_force_as_opensim_writes_it_is_named(tmp_path):
    """OpenSim writes a HuntCrossleyForce's parameters as <HuntCrossleyForce::
    ContactParametersSet> (a nested class's name), which XML parsers reject: the model is read
    (the tag as HuntCrossleyForce.ContactParametersSet) with the force's materials, and an
    unsupported geometry (ContactMesh) is named in a ModelError rather than the file called
    malformed XML."""
    src = (Path(__file__).parent / "data" / "opensim-4.6-contact" / "model.osim").read_text()
    hc = (
        '<HuntCrossleyForce name="foot_r"><HuntCrossleyForce::ContactParametersSet '
        'name="contact_parameters"><objects><HuntCrossleyForce::ContactParameters>'
        "<geometry>heel_r floor</geometry><stiffness>1e6</stiffness>"
        "</HuntCrossleyForce::ContactParameters></objects><groups />"
        "</HuntCrossleyForce::ContactParametersSet></HuntCrossleyForce>"
    )
    head, tail = src.split("<ForceSet", 1)
    f = tmp_path / "hc.osim"
    f.write_text(head + "<ForceSet" + tail.replace("<objects>", "<objects>" + hc, 1))
    hcf = read_osim(f).forces[0]
    assert hcf.name == "foot_r" and [g.name for g in hcf.surfaces] == ["heel_r", "floor"]
    assert [g.stiffness for g in hcf.surfaces] == [1e6, 1e6]
    f.write_text(
        f.read_text()
        .replace('<ContactSphere name="heel_r">', '<ContactMesh name="heel_r">', 1)
        .replace("</ContactSphere>", "</ContactMesh>", 1)
    )
    with pytest.raises(ModelError, match=r"HuntCrossleyForce 'foot_r': ContactMesh 'heel_r'"):
        read_osim(f)


@pytest.mark.shared
def test_unsupported_joint_and_function_are_named(tmp_path):
    src = shared_path("reference", "opensim-4.6", "g10", "model.osim").read_text()
    bad = tmp_path / "bad_joint.osim"
    bad.write_text(
        src.replace('<PinJoint name="hip_r">', '<EllipsoidJoint name="hip_r">', 1).replace(
            "</PinJoint>", "</EllipsoidJoint>", 1
        )
    )
    with pytest.raises(
        ModelError, match=r"EllipsoidJoint\[@name='hip_r'\].*supported: CustomJoint"
    ):
        read_osim(bad)
    bad2 = tmp_path / "bad_fn.osim"
    bad2.write_text(
        src.replace("<SimmSpline>", "<StepFunction>", 1).replace(
            "</SimmSpline>", "</StepFunction>", 1
        )
    )
    with pytest.raises(ModelError, match=r"StepFunction.*supported: Constant"):
        read_osim(bad2)
    with pytest.raises(InputError, match="does not exist"):
        read_osim(tmp_path / "nope.osim")


@pytest.mark.shared
def test_read_force_set_reserve_actuators():
    acts = read_force_set(shared_path("reference", "opensim-4.6", "g10", "reserve_actuators.xml"))
    by = {a.name: a for a in acts}
    assert len(acts) == 10
    fy = by["FY"]
    assert isinstance(fy, PointActuator) and fy.body == "pelvis" and fy.optimal_force == 2
    np.testing.assert_array_equal(fy.point, [-0.034, 0, 0])
    np.testing.assert_array_equal(fy.direction, [0, 1, 0])
    assert fy.force_is_global is True and fy.point_is_global is False
    mz = by["MZ"]
    assert (mz.body_a, mz.body_b, mz.torque_is_global) == ("pelvis", "ground", True)
    assert by["knee_angle_r_reserve"].coordinate == "knee_angle_r"
    assert by["knee_angle_r_reserve"].min_control == -np.inf


def test_force_set_unknown_element(tmp_path):
    f = tmp_path / "fs.xml"
    f.write_text(
        '<OpenSimDocument Version="30000"><ForceSet name="x"><objects>'
        '<ExpressionBasedCoordinateForce name="e"/></objects></ForceSet>'
        "</OpenSimDocument>"
    )
    with pytest.raises(ModelError, match=r"ExpressionBasedCoordinateForce.*CoordinateActuator"):
        read_force_set(f)


def test_slope_minus_one_axes_are_rotational_as_in_opensim():
    """Guards against reading the left hip of RajagopalLaiUhlrich2023 (LinearFunction
    coefficients ``-1 0``) as 'coupled': OpenSim's CustomJoint::constructCoordinates calls a
    coordinate on a slope ±1 linear axis Rotational, and its tools convert only Rotational
    coordinates from degrees — the coupled reading left hip_adduction_l in degrees (issue #15)."""
    m = read_osim(shared_path("reference", "opensim-4.6", "rlu-run", "model.osim"))
    motion = {c.name: c.motion_type for c in m.coordinates}
    assert motion["hip_adduction_l"] == "rotational" and motion["hip_rotation_l"] == "rotational"
    # the patella's knee_angle_*_beta sits on spline-function axes only: Coupled in OpenSim
    assert motion["knee_angle_r_beta"] == "coupled" and motion["knee_angle_l_beta"] == "coupled"
    assert motion["pelvis_tx"] == "translational"


@pytest.mark.shared
def test_rlu_reserves_take_opensims_defaults_for_unset_frames():
    """Guards the residual frames of issue #15: reserve_actuators.xml of rlu-run leaves
    force_is_global / point_is_global / torque_is_global unset and no document has a
    <defaults> entry for them, so OpenSim 4.6's built-in defaults apply: PointActuator
    directions and points in the pelvis frame, TorqueActuator axes in ground."""
    acts = read_force_set(
        shared_path("reference", "opensim-4.6", "rlu-run", "reserve_actuators.xml")
    )
    by = {a.name: a for a in acts}
    fx, mx = by["FX"], by["MX"]
    assert isinstance(fx, PointActuator) and isinstance(mx, TorqueActuator)
    assert (fx.force_is_global, fx.point_is_global) == (False, False)
    assert fx.point == (-0.073, -0.02525, 0.0) and fx.direction == (1.0, 0.0, 0.0)
    assert mx.torque_is_global is True and (mx.body_a, mx.body_b) == ("pelvis", "ground")
    kr = by["knee_angle_r_reserve"]
    assert isinstance(kr, CoordinateActuator) and kr.optimal_force == 1.0


def test_defaults_blocks_fill_unset_properties_in_reading_order(tmp_path):
    """OpenSim registers each document's <defaults> before reading its objects, process-wide
    (Object::updateDefaultObjectsFromXMLNode): a model's PointActuator default reaches a
    force-set file that leaves force_is_global unset; the file's own defaults come later."""
    model = tmp_path / "m.osim"
    model.write_text(
        '<OpenSimDocument Version="40000"><Model name="m"><defaults>'
        '<PointActuator name="default"><force_is_global>true</force_is_global>'
        "<optimal_force>7</optimal_force></PointActuator>"
        '<TorqueActuator name="default"><torque_is_global>false</torque_is_global>'
        "</TorqueActuator></defaults></Model></OpenSimDocument>"
    )
    fs = tmp_path / "fs.xml"
    fs.write_text(
        '<OpenSimDocument Version="30000"><ForceSet name="x"><defaults>'
        '<PointActuator name="default"><optimal_force>3</optimal_force></PointActuator>'
        "</defaults><objects>"
        '<PointActuator name="FX"><body>pelvis</body></PointActuator>'
        '<PointActuator name="FY"><body>pelvis</body><force_is_global>false</force_is_global>'
        "<optimal_force>2</optimal_force></PointActuator>"
        '<TorqueActuator name="MZ"><bodyA>pelvis</bodyA><bodyB>ground</bodyB></TorqueActuator>'
        "</objects></ForceSet></OpenSimDocument>"
    )
    alone = {a.name: a for a in read_force_set(fs)}
    assert alone["FX"] == PointActuator("FX", "pelvis", optimal_force=3.0)  # built-in frames
    assert alone["MZ"] == TorqueActuator("MZ", "pelvis", "ground")  # torque_is_global true
    chained = {a.name: a for a in read_force_set(fs, defaults=ActuatorDefaults.of(model))}
    assert chained["FX"] == PointActuator("FX", "pelvis", force_is_global=True, optimal_force=3.0)
    assert chained["FY"] == PointActuator("FY", "pelvis", optimal_force=2.0)  # set: kept
    assert chained["MZ"].torque_is_global is False  # type: ignore[union-attr]


def test_actuators_round_trip_through_the_model_file(tmp_path):
    from musclesolve.io.model_file import read_model_file, write_model_file

    m = read_osim(shared_path("reference", "opensim-4.6", "g10", "model.osim"))
    acts = read_force_set(
        shared_path("reference", "opensim-4.6", "rlu-run", "reserve_actuators.xml")
    )
    m2 = dataclasses.replace(m, actuators=acts)
    write_model_file(tmp_path / "m.json", m2)
    assert read_model_file(tmp_path / "m.json").actuators == acts


def test_unsupported_forces_all_named_with_the_way_to_ignore_them(tmp_path):
    """Issue #15 'other model forces': never a silent drop. Every unsupported force is named
    in one ModelError with the options that leave them out; with the option, one warning lists
    what was left out; a disabled force (applies no force in OpenSim either) is no error."""
    src = shared_path("reference", "opensim-4.6", "g10", "model.osim").read_text()
    extra = (
        '<ElasticFoundationForce name="acl_r"><appliesForce>true</appliesForce>'
        "</ElasticFoundationForce>"
        '<PathSpring name="spring"><stiffness>1</stiffness></PathSpring>'
        '<Bushing name="off"><appliesForce>false</appliesForce></Bushing>'
    )
    f = tmp_path / "m.osim"
    f.write_text(
        src.replace(
            '<ForceSet name="forceset">\n\t\t\t<objects>',
            '<ForceSet name="forceset">\n\t\t\t<objects>' + extra,
            1,
        )
    )
    with pytest.raises(ModelError) as exc:
        read_osim(f)
    msg = str(exc.value)
    assert "'acl_r' (ElasticFoundationForce), 'spring' (PathSpring)" in msg
    assert "'off'" not in msg and "--ignore-unsupported-forces" in msg
    with pytest.warns(MuscleSolveWarning, match=r"2 force\(s\) not supported and left out.*acl_r"):
        m = read_osim(f, ignore_unsupported_forces=True)
    assert len(m.muscles) == 18


def test_defaults_are_those_of_the_file_parsed_once(tmp_path):
    """read_osim takes the model's <defaults> from the tree it parsed (not a second parse of
    the file) and ActuatorDefaults.of remembers a document's by the digest of its bytes: the
    same elements as ET.parse of the file; a file with OpenSim's Outer::Inner tags (which
    ET.parse rejects: no defaults, as before) is parsed again as it is; new bytes at the same
    path are read anew."""
    import xml.etree.ElementTree as ET

    body = (
        '<OpenSimDocument Version="40000"><Model name="m"><defaults>'
        '<PointActuator name="default"><force_is_global>true</force_is_global>'
        "</PointActuator></defaults>{extra}</Model></OpenSimDocument>"
    )
    model = tmp_path / "m.osim"
    model.write_text(body.format(extra=""))
    (d,) = ActuatorDefaults.of(model).documents
    want = ET.parse(model).getroot().find("Model/defaults")
    assert d[0] == model and ET.tostring(d[1]) == ET.tostring(want)
    scoped = tmp_path / "s.osim"
    scoped.write_text(body.format(extra="<HuntCrossleyForce::X />"))
    with pytest.raises(ET.ParseError):
        ET.parse(scoped)
    assert ActuatorDefaults.of(scoped).documents == ()
    model.write_text(body.format(extra="").replace("true", "false"))
    (d,) = ActuatorDefaults.of(model).documents
    assert d[1].find("PointActuator/force_is_global").text == "false"  # type: ignore[union-attr]
