"""arm26 (wrap cylinders and ellipsoids) against OpenSim 4.6: lengths and moment arms.

The model is read here with a minimal ElementTree parser and forward kinematics for arm26's
weld + two one-axis CustomJoints (checked against OpenSim's body transforms), so the wrapping
geometry is validated against OpenSim independently of the model reader.
"""

from __future__ import annotations

import itertools
import xml.etree.ElementTree as ET
from functools import cache
from pathlib import Path

import casadi as ca
import numpy as np
import pandas as pd
import pytest

from musclesolve.model import wrapping as W
from tests.conftest import shared_path
from tests.geometry_refs import moment_arm_errors

COORDS = ["r_shoulder_elev", "r_elbow_flex"]


def _ref(name: str) -> Path:
    return shared_path("reference", "opensim-4.6", "arm26", name)


def _vec(e: ET.Element, tag: str) -> np.ndarray:
    node = e.find(tag)
    assert node is not None and node.text is not None, tag
    return np.array([float(x) for x in node.text.split()])


def _text(e: ET.Element, tag: str) -> str:
    node = e.find(tag)
    assert node is not None and node.text is not None, tag
    return node.text.strip()


@cache
def _model(path: str):
    """(joints, muscles) of arm26: joints as (parent, offset, child, axis, coordinate)."""
    model = ET.parse(path).getroot().find("Model")
    assert model is not None
    wraps: dict[str, W.WrapObject] = {}
    for body in model.findall("BodySet/objects/*"):
        for wo in body.findall("WrapObjectSet/objects/*"):
            kw = dict(
                name=wo.get("name"),
                body=body.get("name"),
                xyz_body_rotation=tuple(_vec(wo, "xyz_body_rotation")),
                translation=tuple(_vec(wo, "translation")),
                quadrant=_text(wo, "quadrant"),
                active=_text(wo, "active") == "true",
            )
            if wo.tag == "WrapCylinder":
                wraps[kw["name"]] = W.WrapCylinder(
                    **kw, radius=float(_text(wo, "radius")), length=float(_text(wo, "length"))
                )
            elif wo.tag == "WrapEllipsoid":
                wraps[kw["name"]] = W.WrapEllipsoid(**kw, dimensions=tuple(_vec(wo, "dimensions")))
            else:  # pragma: no cover - arm26 has only these two
                raise AssertionError(wo.tag)
    joints = []
    for j in model.findall("JointSet/objects/*"):
        frames = {}
        for f in j.findall("frames/*"):
            assert not np.any(_vec(f, "orientation"))
            frames[f.get("name")] = (
                _text(f, "socket_parent").split("/")[-1],
                _vec(f, "translation"),
            )
        parent, offset = frames[_text(j, "socket_parent_frame")]
        child, child_offset = frames[_text(j, "socket_child_frame")]
        assert not np.any(child_offset)
        axis = coord = None
        if j.tag == "CustomJoint":  # arm26: one rotation axis with f(q) = q, the rest constant 0
            ta = j.find("SpatialTransform/TransformAxis[@name='rotation1']")
            assert ta is not None
            axis, coord = _vec(ta, "axis"), _text(ta, "coordinates")
        joints.append((parent, offset, child, axis, coord))
    muscles = {}
    for m in model.findall("ForceSet/objects/*"):
        gp = m.find("GeometryPath")
        assert gp is not None
        pts = [
            (_text(p, "socket_parent_frame").split("/")[-1], _vec(p, "location"))
            for p in gp.findall("PathPointSet/objects/*")
        ]
        assert all(p.tag == "PathPoint" for p in gp.findall("PathPointSet/objects/*"))
        pws = [
            W.PathWrap(
                _text(pw, "wrap_object"),
                _text(pw, "method"),
                tuple(int(x) for x in _text(pw, "range").split()),  # type: ignore[arg-type]
            )
            for pw in gp.findall("PathWrapSet/objects/*")
        ]
        muscles[m.get("name")] = (pts, pws, [wraps[pw.wrap_object] for pw in pws])
    return joints, muscles


def _axis_rotation(axis: np.ndarray, angle, lib=np):
    """Rodrigues: rotation by angle about the unit axis (numpy arrays (n,) or casadi SX)."""
    a = axis / np.linalg.norm(axis)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    if lib is np:
        ang = np.asarray(angle)[:, None, None]
        return np.eye(3) + np.sin(ang) * k + (1 - np.cos(ang)) * (k @ k)
    return ca.DM.eye(3) + ca.sin(angle) * ca.DM(k) + (1 - ca.cos(angle)) * ca.DM(k @ k)


def _fk(joints, q: pd.DataFrame):
    n = len(q)
    rot = {"ground": np.broadcast_to(np.eye(3), (n, 3, 3))}
    pos = {"ground": np.zeros((n, 3))}
    for parent, offset, child, axis, coord in joints:
        rj = np.eye(3)[None] if axis is None else _axis_rotation(axis, q[coord].to_numpy())
        pos[child] = pos[parent] + np.einsum("nij,j->ni", rot[parent], offset)
        rot[child] = rot[parent] @ rj
    return rot, pos


def _lengths(q: pd.DataFrame) -> dict[str, W.WrappedPath]:
    joints, muscles = _model(str(_ref("model.osim")))
    rot, pos = _fk(joints, q)
    out = {}
    for name, (pts, pws, objs) in muscles.items():
        p = np.stack([pos[b] + np.einsum("nij,j->ni", rot[b], loc) for b, loc in pts], axis=1)
        out[name] = W.wrapped_path_length(
            p,
            pws,
            objs,
            [rot[o.body] for o in objs],
            [pos[o.body] for o in objs],
        )
    return out


@pytest.fixture(scope="module")
def q() -> pd.DataFrame:
    return pd.read_csv(_ref("state_q.csv"))


@pytest.fixture(scope="module")
def lengths(q) -> dict[str, W.WrappedPath]:
    return _lengths(q)


def test_forward_kinematics_matches_opensim(q):
    joints, _ = _model(str(_ref("model.osim")))
    rot, pos = _fk(joints, q)
    bt = pd.read_csv(_ref("body_transforms.csv"))
    for b in ("r_humerus", "r_ulna_radius_hand"):
        p_ref = bt[[f"{b}.p{c}" for c in "xyz"]].to_numpy()
        r_ref = bt[[f"{b}.R{i}{j}" for i in range(3) for j in range(3)]].to_numpy()
        # 1e-14: the same rotations, round-off only (this FK is only a test helper)
        assert np.abs(pos[b] - p_ref).max() < 1e-14
        assert np.abs(rot[b].reshape(-1, 9) - r_ref).max() < 1e-14


def test_mtu_lengths_match_opensim(lengths):
    ref = pd.read_csv(_ref("mtu_length_m.csv"))
    errs = {m: float(np.abs(res.length - ref[m].to_numpy()).max()) for m, res in lengths.items()}
    # The target is 1e-6 m. OpenSim's wrapping (tangent points, helix, the ellipsoid's
    # fan / Gauss-Newton / polyline, the multi-object passes and the cylinder's axial tangency
    # iteration) is reproduced step by step, so the lengths agree to round-off (measured
    # <= 3.4e-16 m); 1e-12 m still fails on any change of method while allowing libm /
    # summation-order differences.
    assert max(errs.values()) < 1e-12, errs


def test_wraps_are_exercised(lengths):
    """Guard against a vacuous comparison: the wraps really are active on many frames."""
    act = {m: res.wrap_active.sum(axis=0).tolist() for m, res in lengths.items()}
    assert act["BIClong"] == [121]  # ellipsoid BIClonghh on every frame
    assert act["TRIlat"][0] > 20 and act["TRImed"][0] > 20 and act["BRA"][0] > 20  # cylinder
    assert act["TRIlong"][0] > 20  # cylinder TRI inside a 3-object path (multi-wrap passes)
    assert act["TRIlong"][0] < 121  # and both wrapped and unwrapped frames occur


def test_moment_arms_central_differences_match_opensim(q):
    """-dL/dq by central differences (h = 1e-6, as OpenSim's moment_arms_fd_m.csv)."""
    ref = pd.read_csv(_ref("moment_arms_fd_m.csv"))
    h = 1e-6
    worst = {}
    for c in COORDS:
        qp, qm = q.copy(), q.copy()
        qp[c] += h
        qm[c] -= h
        lp, lm = _lengths(qp), _lengths(qm)
        for m in lp:
            col = f"{m}@{c}"
            r = -(lp[m].length - lm[m].length) / (2 * h)
            if col in ref:
                worst[col] = float(np.abs(r - ref[col].to_numpy()).max())
            else:  # OpenSim lists only pairs with max |r| > 1e-9
                worst[col] = float(np.abs(r).max()) if np.abs(r).max() > 1e-9 else 0.0
    # target 1e-5 m; lengths agree to ~3e-16 so the same differences agree to ~3e-16/1e-6
    # ~ 3e-10 m (measured <= 2e-10); 1e-8 m
    assert max(worst.values()) < 1e-8, worst


def test_exact_derivative_single_cylinder_muscles(q):
    """TRIlat, TRImed, BRA wrap one cylinder: CasADi AD of the same length vs OpenSim's -dL/dq."""
    joints, muscles = _model(str(_ref("model.osim")))
    qs = ca.SX.sym("q", 2)
    rot: dict[str, ca.SX] = {"ground": ca.DM.eye(3)}
    pos: dict[str, ca.SX] = {"ground": ca.DM.zeros(3)}
    for parent, offset, child, axis, coord in joints:
        rj = ca.DM.eye(3) if axis is None else _axis_rotation(axis, qs[COORDS.index(coord)], ca)
        pos[child] = pos[parent] + rot[parent] @ ca.DM(offset)
        rot[child] = rot[parent] @ rj
    ref = pd.read_csv(_ref("moment_arms_fd_m.csv"))
    ref_l = pd.read_csv(_ref("mtu_length_m.csv"))
    qv = q[COORDS].to_numpy().T
    for m in ("TRIlat", "TRImed", "BRA"):
        pts, pws, objs = muscles[m]
        (pw,) = pws
        (cyl,) = objs
        assert isinstance(cyl, W.WrapCylinder) and pw.range == (-1, -1)
        rb, pb = rot[cyl.body], pos[cyl.body]
        rw, tw = ca.DM(cyl.rotation), ca.DM(np.asarray(cyl.translation))
        g = [pos[b] + rot[b] @ ca.DM(loc) for b, loc in pts]
        # a single unconstrained cylinder: only a segment that crosses it wraps (mandatory), so
        # the path length is the sum of the per-segment lengths (the same in every frame here)
        length = 0
        for a, b in itertools.pairwise(g):
            seg, _ = W.cylinder_wrap_casadi(
                cyl, rw.T @ (rb.T @ (a - pb) - tw), rw.T @ (rb.T @ (b - pb) - tw)
            )
            length = length + seg
        f = ca.Function("f", [qs], [length, -ca.jacobian(length, qs).T]).map(len(q))
        lv, r = (np.asarray(x) for x in f(qv))
        assert np.abs(lv.ravel() - ref_l[m].to_numpy()).max() < 1e-12
        col = f"{m}@r_elbow_flex"
        # exact derivative vs OpenSim's central differences (h = 1e-6): their truncation error
        # h^2/6 L''' ~ 1e-13 plus round-off ~ 1e-16/1e-6; measured <= 1.3e-10 m; 1e-8 m
        assert np.abs(r[1] - ref[col].to_numpy()).max() < 1e-8
        assert np.abs(r[0]).max() < 1e-12  # one-joint muscles: no shoulder moment arm


# ---------------------------------------------------------------------------------------------
# The real pipeline: read_osim + Kinematics + PathGeometry (issue 10)
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pipeline():
    from musclesolve.io.osim import read_osim
    from musclesolve.model import PathGeometry

    model = read_osim(_ref("model.osim"))
    names = list(model.coordinate_names)
    assert names == COORDS
    q = pd.read_csv(_ref("state_q.csv"))[names].to_numpy()
    u = pd.read_csv(_ref("state_u.csv"))[names].to_numpy()
    exact = PathGeometry(model)
    opensim = PathGeometry(model, kinematics=exact.kinematics, moment_arm_method="opensim")
    return model, q, u, exact, exact.evaluate(q, u), opensim.evaluate(q, u)


@pytest.mark.shared
def test_pipeline_lengths_match_opensim(pipeline):
    model, q, _, exact, (L, _, _), (Lo, _, _) = pipeline
    ref = pd.read_csv(_ref("mtu_length_m.csv"))[list(model.muscle_names)].to_numpy()
    # issue target 1e-6 m; OpenSim's algorithms reproduced step by step: measured 3.1e-16 m
    assert np.abs(L - ref).max() < 1e-12
    # lengths() runs the same algorithms without derivatives (einsum instead of sums for the
    # frame changes): round-off only
    np.testing.assert_allclose(Lo, L, rtol=0, atol=1e-15)
    np.testing.assert_allclose(exact.lengths(q), L, rtol=0, atol=1e-15)
    act = exact.wrapping_active(q)
    assert act[:, list(model.muscle_names).index("BIClong")].all()
    assert 20 < act[:, list(model.muscle_names).index("BRA")].sum() < 121  # both states occur


@pytest.mark.shared
def test_pipeline_exact_moment_arms_match_central_differences(pipeline):
    """−∂L/∂q by forward-mode AD through the wrapping vs OpenSim's −dL/dq (h = 1e-6)."""
    model, _, _, _, (_, _, R), _ = pipeline
    err = moment_arm_errors(model, R, pd.read_csv(_ref("moment_arms_fd_m.csv")))
    # issue bar 1e-5 m. Measured: <= 1.4e-10 m for every pair, the central differences' own
    # noise (lengths agree to 3e-16 m, / 1e-6 rad, times a few): the derivative runs through
    # every step of OpenSim's iterations (ellipsoid Gauss-Newton included). 1e-9 m fails on
    # any missing term (tangent points held fixed: 2.6e-4 m; the implicit-function derivative
    # of the exact ellipsoid tangency instead of OpenSim's truncated iteration: 1.4e-8 m).
    assert max(err.values()) < 1e-9, err
    assert err["BIClong@r_shoulder_elev"] > 1e-12  # guard: the column is compared


@pytest.mark.shared
def test_pipeline_opensim_method_reproduces_compute_moment_arm(pipeline):
    """moment_arm_method="opensim" (tangent points fixed on the wrap body) is OpenSim's
    computeMomentArm and getLengtheningSpeed; the exact method differs by up to 2.6e-4 m."""
    model, _, u, _, (_, V, R), (_, Vo, Ro) = pipeline
    ref = pd.read_csv(_ref("moment_arms_m.csv"))
    err = moment_arm_errors(model, Ro, ref)
    # the same geometry and the same chain rule: round-off, measured 1.4e-15 m
    assert max(err.values()) < 1e-12, err
    diff = moment_arm_errors(model, R, ref)
    assert 2e-4 < diff["BIClong@r_shoulder_elev"] < 3e-4  # README: 0.000263 m
    mus = list(model.muscle_names)
    vref = pd.read_csv(_ref("mtu_lengthening_speed_mps.csv"))[mus].to_numpy()
    # OpenSim's speeds = velocities of the current path points: round-off, measured 1.5e-15
    assert np.abs(Vo - vref).max() < 1e-12
    # the exact speed dL/dt = ∂L/∂q·u differs from OpenSim's by (r_opensim − r_exact)·u: the
    # README's check of −r_fd·u against OpenSim's speeds gives 1.54e-4 m/s; unwrapped BICshort
    # agrees to round-off
    dv = np.abs(V - vref).max(axis=0)
    assert 1e-4 < dv.max() < 2e-4 and dv[mus.index("BICshort")] < 1e-12
    np.testing.assert_allclose(V, -np.einsum("fim,fi->fm", R, u), rtol=0, atol=1e-15)


@pytest.mark.shared
def test_pipeline_moment_arm_across_wrap_activation(pipeline):
    """BRA's cylinder (TRI) activates between frames 59 and 60: find the activation point on
    the line between them and check the moment arm on both sides, close to it."""
    model, q, _, exact, _, _ = pipeline
    j = list(model.muscle_names).index("BRA")
    act = exact.wrapping_active(q)[:, j]
    k = int(np.flatnonzero(act[1:] != act[:-1])[0])
    q0, q1 = q[k], q[k + 1]

    def active(s: float) -> bool:
        return bool(exact.wrapping_active(q0 + s * (q1 - q0))[0, j])

    lo, hi = 0.0, 1.0
    a_lo = active(lo)
    for _ in range(40):  # bisection to 1e-12 in s
        mid = 0.5 * (lo + hi)
        if active(mid) == a_lo:
            lo = mid
        else:
            hi = mid
    # 1e-9 in s is ~1e-11 rad from the boundary; central differences with h = 1e-12 rad
    # stay on one side
    step = np.linalg.norm(q1 - q0)
    rs = []
    for s in (lo - 1e-5 / step, hi + 1e-5 / step):
        qs = (q0 + s * (q1 - q0))[None]
        r = exact.moment_arms(qs)[0, 1, j]
        h = 1e-7
        qp, qm = qs.copy(), qs.copy()
        qp[0, 1] += h
        qm[0, 1] -= h
        fd = -(exact.lengths(qp)[0, j] - exact.lengths(qm)[0, j]) / (2 * h)
        # truncation h^2 L'''/6 with L''' ~ 1e2 m near the activation, round-off 1e-16/h: 1e-8
        assert abs(r - fd) < 1e-8, (s, r, fd)
        rs.append(r)
    assert active(hi) != active(lo)
    # the wrapped path leaves the straight one tangentially (C1 length): the moment arm is
    # continuous, |Δr| <= |∂r/∂q| * 2e-5 rad with |∂r/∂q| < 0.1 m (measured 2e-7 m)
    assert abs(rs[1] - rs[0]) < 2e-6
