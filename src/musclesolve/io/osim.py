"""Read OpenSim model files (.osim, 4.x and the older 3.x ``Version="30000"`` format; the
muscle paths of OpenSim 1.x-2.3 files as OpenSim 4.6 updates them, see ``_Reader.path_sets``).

The reader builds a :class:`musclesolve.model.Model`. What it understands:

- bodies (mass, centre of mass, inertia), the ground;
- joints: CustomJoint (SpatialTransform with six TransformAxis), PinJoint, WeldJoint,
  UniversalJoint, BallJoint, FreeJoint, PlanarJoint, SliderJoint; 4.x joint frames are
  PhysicalOffsetFrames (``socket_parent_frame``/``socket_child_frame``), 3.x joints are nested
  in their child body with ``location_in_parent``/``orientation_in_parent``/``location``/
  ``orientation`` (body-fixed X-Y-Z rotations, like 4.x offset frames);
- coordinates (default value and speed, range, clamped, locked, prescribed);
- functions: see :data:`musclesolve.model.functions.SUPPORTED_FUNCTIONS`;
- CoordinateCouplerConstraint;
- muscles (Millard2012EquilibriumMuscle, Thelen2003Muscle, DeGrooteFregly2016Muscle) with their
  GeometryPath (PathPoint, ConditionalPathPoint, MovingPathPoint, PathWrap), wrap objects; in
  1.x-2.3 files (Version ≤ 20301) also a muscle's own MusclePointSet/MuscleWrapSet, and the
  1.x class names MusclePoint, MuscleViaPoint, MovingMusclePoint (XAttachment...), MuscleWrap,
  natCubicSpline;
- passive forces (:mod:`musclesolve.model.forces`, SI units): CoordinateLimitForce (its degrees
  converted), SpringGeneralizedForce, ExpressionBasedCoordinateForce (Lepton expression),
  Ligament (GeometryPath, force-length curve), BushingForce (4.x frames),
  SmoothSphereHalfSpaceForce (its ContactSphere and ContactHalfSpace from the
  ContactGeometrySet), HuntCrossleyForce (ContactSphere and ContactHalfSpace geometries; spheres
  of different bodies in one force, which Simbody would also collide, are refused);
- actuators: CoordinateActuator, PointActuator, TorqueActuator (also from a separate force-set
  file, :func:`read_force_set`) as the typed union of :mod:`musclesolve.model.actuators`;
  properties a file leaves unset take the ``<defaults>`` of the documents read before it in the
  same tool run (:class:`ActuatorDefaults`), else OpenSim 4.6's built-in defaults;
- coordinate motion types as OpenSim's CustomJoint decides them (slope ±1 linear axes are
  rotational/translational, anything else coupled).

Anything else raises :class:`~musclesolve.errors.ModelError` naming the element, its path in the
file and the supported list; unsupported forces are all named in one error, and
``ignore_unsupported_forces=True`` leaves them out with one warning listing them.
"""

from __future__ import annotations

import functools
import hashlib
import io
import logging
import math
import threading
import warnings
import xml.etree.ElementTree as ET
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from musclesolve.errors import InputError, ModelError, MuscleSolveWarning
from musclesolve.model.actuators import (
    Actuator,
    CoordinateActuator,
    PointActuator,
    TorqueActuator,
)
from musclesolve.model.expression import parse_expression
from musclesolve.model.forces import (
    BushingForce,
    ContactSurface,
    CoordinateLimitForce,
    DefaultStateMuscle,
    ExpressionBasedCoordinateForce,
    HuntCrossleyForce,
    IdleActuator,
    Ligament,
    ModelForce,
    SmoothSphereHalfSpaceForce,
    SpringGeneralizedForce,
    default_ligament_curve,
)
from musclesolve.model.functions import (
    SUPPORTED_FUNCTIONS,
    Constant,
    Function,
    GCVSpline,
    LinearFunction,
    MultiplierFunction,
    NaturalCubicSpline,
    PiecewiseLinearFunction,
    PolynomialFunction,
    SimmSpline,
)
from musclesolve.model.model import Model
from musclesolve.model.paths import (
    ConditionalPathPoint,
    GeometryPath,
    MovingPathPoint,
    Muscle,
    PathPoint,
    PathWrap,
)
from musclesolve.model.skeleton import (
    SUPPORTED_JOINTS,
    Body,
    Coordinate,
    CoordinateCoupler,
    Joint,
    Transform,
    TransformAxis,
    joint_axes_for,
)
from musclesolve.model.wrapping.objects import WRAP_TYPES, WrapObject, make_wrap_object

__all__ = [
    "SUPPORTED_ACTUATORS",
    "SUPPORTED_CONSTRAINTS",
    "SUPPORTED_FORCES",
    "SUPPORTED_MUSCLES",
    "SUPPORTED_PATH_POINTS",
    "ActuatorDefaults",
    "force_order",
    "jointset_order",
    "read_force_set",
    "read_osim",
]

log = logging.getLogger("musclesolve")

SUPPORTED_MUSCLES = ("Millard2012EquilibriumMuscle", "Thelen2003Muscle", "DeGrooteFregly2016Muscle")
SUPPORTED_ACTUATORS = ("CoordinateActuator", "PointActuator", "TorqueActuator")
SUPPORTED_CONSTRAINTS = ("CoordinateCouplerConstraint",)
SUPPORTED_FORCES = (
    "CoordinateLimitForce",
    "SpringGeneralizedForce",
    "ExpressionBasedCoordinateForce",
    "Ligament",
    "BushingForce",
    "SmoothSphereHalfSpaceForce",
    "HuntCrossleyForce",
)
#: Read from 4.x files only (3.x contact geometry is not read): unsupported forces in 3.x.
_CONTACT_FORCES = ("SmoothSphereHalfSpaceForce", "HuntCrossleyForce")
SUPPORTED_PATH_POINTS = ("PathPoint", "ConditionalPathPoint", "MovingPathPoint")
#: The OpenSim 1.x-2.3 class names of path elements → the current ones, registered by OpenSim
#: as renamed types for documents of any version (``Object::renameType``,
#: OpenSim/Simulation/RegisterTypes_osimSimulation.cpp:323-328 in opensim-core 0435b08).
_PATH_TYPE_RENAMES = {
    "MusclePoint": "PathPoint",
    "MuscleViaPoint": "ConditionalPathPoint",
    "MovingMusclePoint": "MovingPathPoint",
    "MuscleWrap": "PathWrap",
}
#: A muscle's own path sets (no <GeometryPath>) in OpenSim 1.x-2.3 documents.
_MUSCLE_LEVEL_PATH_SETS = ("MusclePointSet", "MuscleWrapSet")
#: The last document version whose muscles' own <MusclePointSet>/<MuscleWrapSet> OpenSim moves
#: into a GeometryPath (``Muscle::updateFromXMLNode``, OpenSim/Simulation/Model/Muscle.cpp:60).
_MUSCLE_LEVEL_PATH_UNTIL = 20301
#: ConditionalPathPoint's <coordinates> is read as <coordinate> up to this document version
#: (ConditionalPathPoint.cpp:62).
_VIA_COORDINATES_UNTIL = 20001
#: MovingPathPoint's <XAttachment>/<YAttachment>/<ZAttachment> are read as <x_location>... in
#: documents before this version (MovingPathPoint.cpp:151).
_MOVING_ATTACHMENT_BEFORE = 30000


class _Doc:
    """An XML document with parent links, for error messages that say where an element is."""

    def __init__(self, path: Path) -> None:
        self.path = path
        from musclesolve.io.xmlsetup import parse_xml_data, xml_bytes

        #: the file's bytes (as read: before the ``Outer::Inner`` tags are renamed)
        self.data = xml_bytes(path, "model file")
        self.root = parse_xml_data(self.data, path, "model file")

    @functools.cached_property
    def parent(self) -> dict[ET.Element, ET.Element]:
        """Each element's parent (built on the first error message: only they need it)."""
        return {c: p for p in self.root.iter() for c in p}

    def where(self, el: ET.Element) -> str:
        parts = []
        e: ET.Element | None = el
        while e is not None:
            name = e.get("name")
            parts.append(f"{e.tag}[@name='{name}']" if name else e.tag)
            e = self.parent.get(e)
        return f"{self.path}: /" + "/".join(reversed(parts))

    def error(self, el: ET.Element, msg: str) -> ModelError:
        return ModelError(f"{self.where(el)}: {msg}")


def _text(el: ET.Element, tag: str, default: str | None = None) -> str | None:
    c = el.find(tag)
    if c is None or c.text is None:
        return default
    return c.text.strip()


def _floats(doc: _Doc, el: ET.Element, tag: str, n: int | None = None) -> np.ndarray:
    t = _text(el, tag)
    if t is None:
        raise doc.error(el, f"missing <{tag}>")
    try:
        v = np.array([float(s) for s in t.split()], dtype=np.float64)
    except ValueError as exc:
        raise doc.error(el, f"<{tag}> is not a list of numbers: {t!r}") from exc
    if n is not None and v.size != n:
        raise doc.error(el, f"<{tag}> needs {n} numbers, found {v.size}: {t!r}")
    return v


def _float(doc: _Doc, el: ET.Element, tag: str, default: float | None = None) -> float:
    t = _text(el, tag)
    if t is None or t == "":
        if default is None:
            raise doc.error(el, f"missing <{tag}>")
        return default
    try:
        return float(t)
    except ValueError as exc:
        raise doc.error(el, f"<{tag}> is not a number: {t!r}") from exc


def _bool(el: ET.Element, tag: str, default: bool) -> bool:
    t = _text(el, tag)
    if t is None or t == "":
        return default
    return t.lower() in ("true", "1", "yes")


def _scalar_children(el: ET.Element) -> dict[str, str]:
    """tag → text of the children of ``el`` that hold text and no elements."""
    return {
        c.tag: c.text.strip()
        for c in el
        if len(c) == 0 and c.text is not None and c.text.strip() != ""
    }


def _last(path: str) -> str:
    """The component name at the end of a socket path ('/jointset/knee_r/knee_angle_r')."""
    return path.strip().rstrip("/").split("/")[-1]


# ----------------------------------------------------------------------------- functions
#: Function class names of older OpenSim documents → the class OpenSim 4.6 reads them as
#: (``Object::renameType("natCubicSpline", "SimmSpline")``,
#: OpenSim/Common/RegisterTypes_osimCommon.cpp:115 in opensim-core 0435b08; any version).
_FUNCTION_RENAMES = {"natCubicSpline": "SimmSpline"}


def _is_function_tag(tag: str) -> bool:
    return tag in SUPPORTED_FUNCTIONS or tag in _FUNCTION_RENAMES


def _parse_function(doc: _Doc, el: ET.Element) -> Function:
    tag = _FUNCTION_RENAMES.get(el.tag, el.tag)
    if tag == "Constant":
        return Constant(_float(doc, el, "value", 0.0))
    if tag == "LinearFunction":
        c = _floats(doc, el, "coefficients")
        if c.size != 2:
            raise doc.error(el, f"LinearFunction needs 2 coefficients, found {c.size}")
        return LinearFunction(float(c[0]), float(c[1]))
    if tag == "PolynomialFunction":
        return PolynomialFunction(tuple(float(v) for v in _floats(doc, el, "coefficients")))
    if tag in ("SimmSpline", "NaturalCubicSpline", "PiecewiseLinearFunction"):
        x = tuple(float(v) for v in _floats(doc, el, "x"))
        y = tuple(float(v) for v in _floats(doc, el, "y"))
        cls = {
            "SimmSpline": SimmSpline,
            "NaturalCubicSpline": NaturalCubicSpline,
            "PiecewiseLinearFunction": PiecewiseLinearFunction,
        }[tag]
        try:
            return cls(x, y)
        except ModelError as exc:
            raise doc.error(el, str(exc)) from None
    if tag == "GCVSpline":
        x = tuple(float(v) for v in _floats(doc, el, "x"))
        y = tuple(float(v) for v in _floats(doc, el, "y")) if el.find("y") is not None else ()
        try:
            return GCVSpline(
                x, y, int(_float(doc, el, "half_order", 3)), _float(doc, el, "error_variance", 0.0)
            )
        except ModelError as exc:
            raise doc.error(el, str(exc)) from None
    if tag == "MultiplierFunction":
        inner = _function_in(doc, el, wrapper="function")
        return MultiplierFunction(inner, _float(doc, el, "scale", 1.0))
    raise doc.error(
        el, f"function {tag!r} is not supported; supported: " + ", ".join(SUPPORTED_FUNCTIONS)
    )


def _function_in(
    doc: _Doc, container: ET.Element, wrapper: str | None = None, required: bool = True
) -> Function:
    """The function held by ``container``: a child function element, or one inside <wrapper>."""
    for c in container:
        if _is_function_tag(c.tag) or c.get("name") == "function":
            return _parse_function(doc, c)
    if wrapper is not None:
        w = container.find(wrapper)
        if w is not None:
            kids = list(w)
            if len(kids) == 1:
                return _parse_function(doc, kids[0])
            if len(kids) > 1:
                raise doc.error(w, f"<{wrapper}> holds {len(kids)} elements; expected one function")
    if not required:
        return Constant(0.0)
    raise doc.error(container, "no function found; supported: " + ", ".join(SUPPORTED_FUNCTIONS))


# ----------------------------------------------------------------------------- model
class _Reader:
    def __init__(self, path: Path, ignore_unsupported_forces: bool) -> None:
        self.doc = _Doc(path)
        self.path = path
        self.ignore_unsupported_forces = ignore_unsupported_forces
        root = self.doc.root
        if root.tag != "OpenSimDocument":
            raise InputError(f"{path}: root element is <{root.tag}>, expected <OpenSimDocument>")
        try:
            self.version = int(root.get("Version", "0"))
        except ValueError:
            raise InputError(f"{path}: Version attribute {root.get('Version')!r}") from None
        m = root.find("Model")
        if m is None:
            raise InputError(f"{path}: no <Model> element under <OpenSimDocument>")
        self.m = m
        self.old = self.version < 40000
        self.bodies: list[Body] = []
        self.body_names: set[str] = set()
        self.wraps: list[WrapObject] = []
        self.unsupported_wraps: dict[str, str] = {}  # name → where in the file
        self.joints: list[Joint] = []
        self.coords: list[Coordinate] = []
        self.ground = "ground"
        self.defaults = ActuatorDefaults.of_document(path, self.doc.data, root)
        self.component_force_names: tuple[str, ...] = ()

    def objects(self, set_tag: str, parent: ET.Element | None = None) -> list[ET.Element]:
        s = (self.m if parent is None else parent).find(set_tag)
        if s is None:
            return []
        o = s.find("objects")
        return [] if o is None else list(o)

    # -- bodies -----------------------------------------------------------------------------
    def read_bodies(self) -> list[ET.Element]:
        doc = self.doc
        g = self.m.find("Ground")
        if g is not None:
            self.ground = g.get("name", "ground")
        bodies_el = self.objects("BodySet")
        for b in bodies_el:
            if b.tag != "Body":
                raise doc.error(b, f"<{b.tag}> in BodySet is not supported (only Body)")
            name = b.get("name", "")
            if self.old and name == "ground":
                self.ground = name
                self.read_wraps(b, name)
                continue
            mass = _float(doc, b, "mass", 0.0)
            com = (
                _floats(doc, b, "mass_center", 3)
                if b.find("mass_center") is not None
                else np.zeros(3)
            )
            if b.find("inertia") is not None:
                I6 = _floats(doc, b, "inertia", 6)
            else:
                I6 = np.array(
                    [
                        _float(doc, b, t, 0.0)
                        for t in (
                            "inertia_xx",
                            "inertia_yy",
                            "inertia_zz",
                            "inertia_xy",
                            "inertia_xz",
                            "inertia_yz",
                        )
                    ]
                )
            xx, yy, zz, xy, xz, yz = I6
            inertia = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
            self.bodies.append(Body(name, mass, com, inertia))
            self.body_names.add(name)
            self.read_wraps(b, name)
        return bodies_el

    def read_wraps(self, b: ET.Element, body: str) -> None:
        doc = self.doc
        for w in self.objects("WrapObjectSet", b):
            params: dict[str, Any] = {}
            for c in w:
                if c.tag in ("active", "xyz_body_rotation", "translation", "quadrant"):
                    continue
                if len(c) or c.text is None or not c.text.strip():
                    continue
                try:
                    vals = [float(s) for s in c.text.split()]
                except ValueError:
                    params[c.tag] = c.text.strip()
                    continue
                params[c.tag] = vals[0] if len(vals) == 1 else tuple(vals)
            rot = (
                _floats(doc, w, "xyz_body_rotation", 3)
                if w.find("xyz_body_rotation") is not None
                else np.zeros(3)
            )
            tr = (
                _floats(doc, w, "translation", 3)
                if w.find("translation") is not None
                else np.zeros(3)
            )
            if w.tag not in WRAP_TYPES:
                # raised when a path uses it (read_muscle); unused, it is left out with a warning
                self.unsupported_wraps[w.get("name", "")] = self.doc.where(w)
                warnings.warn(
                    f"{self.doc.where(w)}: wrap object type {w.tag!r} is not supported "
                    f"(supported: {', '.join(WRAP_TYPES)}); left out of the model",
                    MuscleSolveWarning,
                    stacklevel=2,
                )
                continue
            try:
                obj = make_wrap_object(
                    w.tag,
                    w.get("name", ""),
                    body,
                    xyz_body_rotation=rot,
                    translation=tr,
                    quadrant=_text(w, "quadrant", "all") or "all",
                    active=_bool(w, "active", True),
                    parameters=params,
                )
            except ModelError as exc:
                raise doc.error(w, str(exc)) from None
            self.wraps.append(obj)

    # -- frames (4.x) -----------------------------------------------------------------------
    def resolve_frame(
        self, path: str, local: dict[str, ET.Element], where: ET.Element, depth: int = 0
    ) -> tuple[str, Transform]:
        """(body name, X_body_frame) of the frame at socket ``path``."""
        doc = self.doc
        if depth > 10:
            raise doc.error(where, f"frame path {path!r}: offset frames nest too deep")
        p = path.strip()
        name = _last(p)
        if p in ("/ground", "ground", "../ground") or (name == self.ground and "/" in p):
            return self.ground, Transform()
        if p.startswith("/bodyset/") or (
            ("/" not in p or p.startswith("..")) and name in self.body_names and name not in local
        ):
            if name not in self.body_names:
                raise doc.error(where, f"frame {path!r}: no body {name!r}")
            return name, Transform()
        fr = local.get(name)
        if fr is None and p.startswith("/jointset/"):
            fr = self.all_frames.get(p)
        if fr is None:
            raise doc.error(where, f"cannot resolve frame {path!r} (bodies, ground, offset frames)")
        if fr.tag != "PhysicalOffsetFrame":
            raise doc.error(fr, f"<{fr.tag}> frames are not supported (only PhysicalOffsetFrame)")
        parent = _text(fr, "socket_parent", "") or ""
        body, X = self.resolve_frame(parent, local, fr, depth + 1)
        tr = (
            _floats(doc, fr, "translation", 3)
            if fr.find("translation") is not None
            else np.zeros(3)
        )
        ori = (
            _floats(doc, fr, "orientation", 3)
            if fr.find("orientation") is not None
            else np.zeros(3)
        )
        return body, X.compose(Transform.from_xyz(tr, ori))

    # -- joints -----------------------------------------------------------------------------
    def read_coordinates(self, jel: ET.Element, joint_name: str) -> list[ET.Element]:
        if self.old:
            return self.objects("CoordinateSet", jel)
        c = jel.find("coordinates")
        return [] if c is None else [e for e in c if e.tag == "Coordinate"]

    def read_joint(
        self, jel: ET.Element, parent: str, child: str, X_PF: Transform, X_BM: Transform
    ) -> None:
        doc = self.doc
        jtype = jel.tag
        jname = jel.get("name", "")
        if jtype not in SUPPORTED_JOINTS:
            raise doc.error(
                jel,
                f"joint type {jtype!r} is not supported; supported: " + ", ".join(SUPPORTED_JOINTS),
            )
        if _bool(jel, "reverse", False):
            raise doc.error(jel, "reversed joints (<reverse>true</reverse>) are not supported")
        cels = self.read_coordinates(jel, jname)
        cnames = [c.get("name", "") for c in cels]
        if jtype == "CustomJoint":
            st = jel.find("SpatialTransform")
            if st is None:
                raise doc.error(jel, "CustomJoint without <SpatialTransform>")
            axes = []
            tas = {t.get("name"): t for t in st.findall("TransformAxis")}
            for k, nm in enumerate(
                (
                    "rotation1",
                    "rotation2",
                    "rotation3",
                    "translation1",
                    "translation2",
                    "translation3",
                )
            ):
                t = tas.get(nm)
                kind = "rotation" if k < 3 else "translation"
                if t is None:
                    continue
                crd = tuple((_text(t, "coordinates", "") or "").split())
                axis = _floats(doc, t, "axis", 3)
                if np.linalg.norm(axis) == 0:
                    raise doc.error(t, "zero TransformAxis axis")
                if len(crd) > 1:
                    raise doc.error(
                        t, f"TransformAxis with {len(crd)} coordinates {list(crd)} is not supported"
                    )
                has_fn = any(_is_function_tag(c.tag) or c.get("name") == "function" for c in t) or (
                    t.find("function") is not None and len(t.find("function")) > 0  # type: ignore[arg-type]
                )
                if has_fn:
                    fn = _function_in(doc, t, wrapper="function")
                else:  # OpenSim's SpatialTransform::connectToJoint defaults
                    fn = LinearFunction(1.0, 0.0) if crd else Constant(0.0)
                for c in crd:
                    if c not in cnames:
                        raise doc.error(t, f"coordinate {c!r} is not one of the joint's {cnames}")
                if not crd and fn.is_constant and float(fn.f(0.0)) == 0.0:
                    continue
                axes.append(TransformAxis(kind, axis / np.linalg.norm(axis), crd, fn))
            axes_t = tuple(axes)
        else:
            try:
                axes_t = joint_axes_for(jtype, cnames, f" ({doc.where(jel)})")
            except ModelError as exc:
                raise doc.error(jel, str(exc)) from None
        for cel, cname in zip(cels, cnames, strict=True):
            # OpenSim's CustomJoint::constructCoordinates: a coordinate on an axis whose
            # function is linear with slope +1 or -1 is a pure rotation/translation (the last
            # such axis decides); any other function makes it Coupled unless a pure axis
            # already classified it. (Slope -1 is common: the left-side hip axes of
            # Rajagopal-family models; treating them as coupled skipped their degree
            # conversion.)
            motion = "coupled"
            pure = False
            for ax in axes_t:
                if cname not in ax.coordinates:
                    continue
                if isinstance(ax.function, LinearFunction) and abs(ax.function.slope) == 1.0:
                    motion = "rotational" if ax.kind == "rotation" else "translational"
                    pure = True
                elif not pure:
                    motion = "coupled"
            mt = _text(cel, "motion_type")
            if mt:
                motion = mt.lower()
            rng = (
                _floats(doc, cel, "range", 2)
                if cel.find("range") is not None
                else np.array([-np.inf, np.inf])
            )
            self.coords.append(
                Coordinate(
                    name=cname,
                    joint=jname,
                    motion_type=motion,
                    default_value=_float(doc, cel, "default_value", 0.0),
                    default_speed=_float(doc, cel, "default_speed_value", 0.0),
                    range=rng,
                    clamped=_bool(cel, "clamped", False),
                    locked=_bool(cel, "locked", False),
                    prescribed=_bool(cel, "prescribed", False),
                )
            )
        self.joints.append(Joint(jname, jtype, parent, child, X_PF, X_BM, tuple(cnames), axes_t))

    def read_joints(self, bodies_el: list[ET.Element]) -> None:
        doc = self.doc
        if self.old:
            for b in bodies_el:
                child = b.get("name", "")
                je = b.find("Joint")
                if je is None or len(je) == 0:
                    if child != self.ground:
                        raise doc.error(b, f"body {child!r} has no joint")
                    continue
                if len(je) > 1:
                    raise doc.error(je, "more than one joint in <Joint>")
                jel = je[0]
                parent = _text(jel, "parent_body", "") or ""
                if parent not in self.body_names and parent != self.ground:
                    raise doc.error(jel, f"parent body {parent!r} not found")
                X_PF = Transform.from_xyz(
                    _floats(doc, jel, "location_in_parent", 3),
                    _floats(doc, jel, "orientation_in_parent", 3),
                )
                X_BM = Transform.from_xyz(
                    _floats(doc, jel, "location", 3), _floats(doc, jel, "orientation", 3)
                )
                self.read_joint(jel, parent, child, X_PF, X_BM)
            return
        self.all_frames: dict[str, ET.Element] = {}
        jels = self.objects("JointSet")
        for jel in jels:
            fr = jel.find("frames")
            for f in [] if fr is None else list(fr):
                self.all_frames[f"/jointset/{jel.get('name')}/{f.get('name')}"] = f
        for jel in jels:
            fr = jel.find("frames")
            local = {} if fr is None else {f.get("name", ""): f for f in fr}
            pf = _text(jel, "socket_parent_frame")
            cf = _text(jel, "socket_child_frame")
            if pf is None or cf is None:
                raise doc.error(jel, "joint needs <socket_parent_frame> and <socket_child_frame>")
            parent, X_PF = self.resolve_frame(pf, local, jel)
            child, X_BM = self.resolve_frame(cf, local, jel)
            if child == self.ground:
                raise doc.error(jel, "the child frame of a joint is the ground")
            self.read_joint(jel, parent, child, X_PF, X_BM)

    def sort_joints(self) -> tuple[Joint, ...]:
        done = {self.ground}
        out: list[Joint] = []
        pending = list(self.joints)
        children = [j.child for j in self.joints]
        dup = {c for c in children if children.count(c) > 1}
        if dup:
            raise ModelError(
                f"{self.path}: bodies {sorted(dup)} are the child of several joints (loops)"
            )
        while pending:
            ready = [j for j in pending if j.parent in done]
            if not ready:
                raise ModelError(
                    f"{self.path}: joints {[j.name for j in pending]} are not connected "
                    "to the ground"
                )
            for j in ready:
                out.append(j)
                done.add(j.child)
                pending.remove(j)
        missing = self.body_names - done
        if missing:
            raise ModelError(f"{self.path}: bodies {sorted(missing)} have no joint")
        return tuple(out)

    # -- constraints ------------------------------------------------------------------------
    def read_constraints(self) -> tuple[CoordinateCoupler, ...]:
        doc = self.doc
        out = []
        names = {c.name for c in self.coords}
        for c in self.objects("ConstraintSet"):
            if c.tag not in SUPPORTED_CONSTRAINTS:
                raise doc.error(
                    c,
                    f"constraint {c.tag!r} is not supported; supported: "
                    + ", ".join(SUPPORTED_CONSTRAINTS),
                )
            if _bool(c, "isDisabled", False) or not _bool(c, "isEnforced", True):
                continue
            dep = _text(c, "dependent_coordinate_name", "") or ""
            ind = tuple((_text(c, "independent_coordinate_names", "") or "").split())
            for n in (dep, *ind):
                if n not in names:
                    raise doc.error(c, f"coordinate {n!r} not in the model")
            fn = _function_in(doc, c, wrapper="coupled_coordinates_function")
            out.append(
                CoordinateCoupler(
                    c.get("name", ""), dep, ind, fn, _float(doc, c, "scale_factor", 1.0)
                )
            )
        return tuple(out)

    # -- forces -----------------------------------------------------------------------------
    def read_forces(
        self,
    ) -> tuple[tuple[Muscle, ...], tuple[Actuator, ...], tuple[ModelForce, ...]]:
        muscles: list[Muscle] = []
        actuators: list[Actuator] = []
        forces: list[ModelForce] = []
        unsupported: list[ET.Element] = []
        try:
            from musclesolve.muscles.parameters import (  # type: ignore[import-not-found, unused-ignore]
                muscle_parameters_from_element,
            )
        except ImportError:
            muscle_parameters_from_element = None  # type: ignore[assignment]
        for f in self.objects("ForceSet"):
            disabled = not _bool(f, "appliesForce", True) or _bool(f, "isDisabled", False)
            if disabled and f.tag in (*SUPPORTED_MUSCLES, *SUPPORTED_ACTUATORS):
                # OpenSim's tools leave out a muscle or actuator that applies no force (its
                # StaticOptimization optimises, and writes, only the ones that do: opensim-core
                # testStaticOptimization "testArm26DisabledMuscles")
                log.info(
                    "%s: %s %r applies no force (disabled): left out",
                    self.path,
                    f.tag,
                    f.get("name"),
                )
                continue
            if f.tag in SUPPORTED_MUSCLES:
                m = self.read_muscle(f)
                if muscle_parameters_from_element is not None:
                    m = Muscle(
                        m.name,
                        m.class_name,
                        m.properties,
                        m.path,
                        muscle_parameters_from_element(f, document_version=self.version),
                        m.sub_elements,
                    )
                muscles.append(m)
            elif f.tag in SUPPORTED_ACTUATORS:
                actuators.append(_read_actuator(self.doc, f, self.defaults))
            elif not _bool(f, "appliesForce", True) or _bool(f, "isDisabled", False):
                log.info(
                    "%s: force %r (%s) applies no force (disabled)", self.path, f.get("name"), f.tag
                )
            elif f.tag in SUPPORTED_FORCES and not (self.old and f.tag in _CONTACT_FORCES):
                forces.append(self.read_model_force(f))
            else:
                unsupported.append(f)
        comp_forces, refused = self.read_component_forces()
        if refused:
            listed = ", ".join(f"{c.get('name', '')!r} ({c.tag})" for c in refused)
            msg = (
                f"force(s) in the Model's <components> (outside its ForceSet) that musclesolve "
                f"cannot apply there: {listed}. OpenSim applies them in every tool, not solved "
                "for and out of forces_to_exclude's reach, a muscle at its default state; "
                "supported there: "
                + ", ".join(SUPPORTED_FORCES + SUPPORTED_ACTUATORS)
                + " (an actuator with no controller: zero force) and DeGrooteFregly2016Muscle "
                "with ignore_tendon_compliance true and activation dynamics (at its "
                "default_activation). Moved into the ForceSet, muscles are solved for"
            )
            if not self.ignore_unsupported_forces:
                raise self.doc.error(refused[0], msg)
            warnings.warn(f"{self.path}: {msg}; left out", MuscleSolveWarning, stacklevel=3)
        forces[:0] = comp_forces
        self.component_force_names = tuple(f.name for f in comp_forces)
        if unsupported:
            listed = ", ".join(f"{f.get('name', '')!r} ({f.tag})" for f in unsupported)
            if not self.ignore_unsupported_forces:
                raise self.doc.error(
                    unsupported[0],
                    f"force(s) not supported: {listed}; supported: "
                    + ", ".join(SUPPORTED_MUSCLES + SUPPORTED_ACTUATORS + SUPPORTED_FORCES)
                    + ". OpenSim's tools apply them (inverse dynamics, static optimisation, "
                    "joint reactions): leaving them out changes the results. To leave them out "
                    "anyway: read_osim(..., ignore_unsupported_forces=True), "
                    "`musclesolve run --ignore-unsupported-forces`, or "
                    "[model] ignore_unsupported_forces = true",
                )
            warnings.warn(
                f"{self.path}: {len(unsupported)} force(s) not supported and left out (OpenSim "
                f"would apply them; results differ from OpenSim's by their effect): {listed}",
                MuscleSolveWarning,
                stacklevel=3,
            )
        return tuple(muscles), tuple(actuators), tuple(forces)

    def read_component_forces(self) -> tuple[list[ModelForce], list[ET.Element]]:
        """The forces in the Model's ``<components>`` (OpenSim's ForceReporter lists them
        before the ForceSet's) as the tools apply them (:mod:`musclesolve.model.forces`'
        docstring): passive forces as in a ForceSet, actuators as :class:`IdleActuator`,
        rigid-tendon DeGrooteFregly2016Muscles with activation dynamics as
        :class:`DefaultStateMuscle`; and the elements it cannot apply."""
        comps = self.m.find("components")
        out: list[ModelForce] = []
        refused: list[ET.Element] = []
        for c in [] if comps is None else list(comps):
            if not _is_force_tag(c.tag):
                continue
            name = c.get("name", "")
            if not _bool(c, "appliesForce", True) or _bool(c, "isDisabled", False):
                log.info("%s: force %r (%s) applies no force (disabled)", self.path, name, c.tag)
            elif c.tag in SUPPORTED_FORCES and not (self.old and c.tag in _CONTACT_FORCES):
                out.append(self.read_model_force(c))
            elif c.tag in SUPPORTED_ACTUATORS:
                out.append(IdleActuator(name, _read_actuator(self.doc, c, self.defaults)))
            elif (
                c.tag == "DeGrooteFregly2016Muscle"
                and _bool(c, "ignore_tendon_compliance", False)
                and not _bool(c, "ignore_activation_dynamics", False)
            ):
                from musclesolve.muscles.parameters import muscle_parameters_from_element

                m = self.read_muscle(c)
                m = Muscle(
                    m.name,
                    m.class_name,
                    m.properties,
                    m.path,
                    muscle_parameters_from_element(c, document_version=self.version),
                    m.sub_elements,
                )
                out.append(
                    DefaultStateMuscle(name, m, _float(self.doc, c, "default_activation", 0.5))
                )
            else:
                refused.append(c)
        return out, refused

    def read_model_force(self, f: ET.Element) -> ModelForce:
        """A passive force, in SI units (OpenSim's degrees converted)."""
        doc = self.doc
        name = f.get("name", "")
        if f.tag == "Ligament":
            curve_el = f.find("force_length_curve")
            curve = (
                default_ligament_curve()
                if curve_el is None or len(curve_el) == 0
                else _function_in(doc, curve_el)
            )
            rest = _float(doc, f, "resting_length", 0.0)
            if not rest > 0.0:
                raise doc.error(f, f"Ligament {name!r}: resting_length {rest} must be positive")
            return Ligament(name, self.read_path(f), rest, _float(doc, f, "pcsa_force", 0.0), curve)
        if f.tag == "SmoothSphereHalfSpaceForce":
            return self.read_smooth_contact(f)
        if f.tag == "HuntCrossleyForce":
            return self.read_hunt_crossley(f)
        if f.tag == "BushingForce":
            if self.old:
                raise doc.error(f, f"BushingForce {name!r}: OpenSim 3.x bushings are not supported")
            local = {fr.get("name", ""): fr for fr in self.objects_in(f, "frames")}
            ends, frame_names = [], []
            for sock in ("socket_frame1", "socket_frame2"):
                path = _text(f, sock)
                if not path:
                    raise doc.error(f, f"BushingForce {name!r} without <{sock}>")
                ends.append(self.resolve_frame(path, local, f))
                frame_names.append(_last(path))
            (b1, X1), (b2, X2) = ends

            def vec(tag: str) -> np.ndarray:
                return _floats(doc, f, tag, 3) if f.find(tag) is not None else np.zeros(3)

            return BushingForce(
                name,
                b1,
                X1.R,
                X1.p,
                b2,
                X2.R,
                X2.p,
                vec("rotational_stiffness"),
                vec("translational_stiffness"),
                vec("rotational_damping"),
                vec("translational_damping"),
                (frame_names[0], frame_names[1]),
            )
        coord = _last(_text(f, "coordinate", "") or "")
        by_name = {c.name: c for c in self.coords}
        if coord not in by_name:
            raise doc.error(f, f"{f.tag} {name!r}: coordinate {coord!r} not in the model")
        if f.tag == "SpringGeneralizedForce":
            return SpringGeneralizedForce(
                name,
                coord,
                _float(doc, f, "stiffness", 0.0),
                _float(doc, f, "rest_length", 0.0),
                _float(doc, f, "viscosity", 0.0),
            )
        if f.tag == "ExpressionBasedCoordinateForce":
            text = _text(f, "expression", "0.0") or "0.0"
            expr = parse_expression(
                text, variables=("q", "qdot"), where=f"{doc.where(f)}: {f.tag} {name!r}: "
            )
            return ExpressionBasedCoordinateForce(name, coord, expr)
        # CoordinateLimitForce: limits and transition in degrees, stiffness and damping per
        # degree, for a rotational coordinate (CoordinateLimitForce::extendConnectToModel)
        w = math.pi / 180.0 if by_name[coord].motion_type == "rotational" else 1.0
        return CoordinateLimitForce(
            name,
            coord,
            upper_stiffness=_float(doc, f, "upper_stiffness", 1.0) / w,
            upper_limit=_float(doc, f, "upper_limit", 0.0) * w,
            lower_stiffness=_float(doc, f, "lower_stiffness", 1.0) / w,
            lower_limit=_float(doc, f, "lower_limit", 0.0) * w,
            damping=_float(doc, f, "damping", 0.001) / w,
            transition=_float(doc, f, "transition", 0.1) * w,
        )

    def contact_geometry(self, f: ET.Element, socket: str, tag: str) -> tuple[ET.Element, str]:
        """The ContactGeometrySet element a contact force's ``socket`` names (of class ``tag``)
        and the body it is on, with the geometry's frame in that body."""
        doc = self.doc
        name = f.get("name", "")
        path = _text(f, socket, "") or ""
        if not path:
            raise doc.error(f, f"{f.tag} {name!r} without <{socket}>")
        geo = {g.get("name", ""): g for g in self.objects("ContactGeometrySet")}
        g = geo.get(_last(path))
        if g is None:
            raise doc.error(
                f,
                f"{f.tag} {name!r}: {socket} {path!r} is not in the ContactGeometrySet "
                f"(known: {', '.join(sorted(geo)) or 'none'})",
            )
        if g.tag != tag:
            raise doc.error(g, f"{f.tag} {name!r}: {socket} is a {g.tag}, expected {tag}")
        return g, _text(g, "socket_frame", "") or ""

    def read_smooth_contact(self, f: ET.Element) -> SmoothSphereHalfSpaceForce:
        """A SmoothSphereHalfSpaceForce with its sphere and half-space (SI units). As
        OpenSim's ``extendAddToSystem``: the sphere's centre is its ``location`` in its frame
        (its orientation is irrelevant), the half-space's frame is its frame's transform in
        the body times (``orientation`` body-fixed X-Y-Z, ``location``)."""
        doc = self.doc
        name = f.get("name", "")
        if self.old:
            raise doc.error(f, f"{f.tag} {name!r}: OpenSim 3.x contact forces are not supported")
        sph, sph_frame = self.contact_geometry(f, "socket_sphere", "ContactSphere")
        hs, hs_frame = self.contact_geometry(f, "socket_half_space", "ContactHalfSpace")
        local = {fr.get("name", ""): fr for fr in self.objects_in(f, "frames")}

        def vec(el: ET.Element, tag: str) -> np.ndarray:
            return _floats(doc, el, tag, 3) if el.find(tag) is not None else np.zeros(3)

        sb, X_s = self.resolve_frame(sph_frame, local, sph)
        hb, X_h = self.resolve_frame(hs_frame, local, hs)
        X_geo = X_h.compose(Transform.from_xyz(vec(hs, "location"), vec(hs, "orientation")))
        radius = _float(doc, sph, "radius", 0.0)
        if not radius > 0.0:
            raise doc.error(sph, f"ContactSphere {sph.get('name', '')!r}: radius {radius}")
        params = {
            p: _float(doc, f, p, getattr(SmoothSphereHalfSpaceForce, p))
            for p in (
                "stiffness",
                "dissipation",
                "static_friction",
                "dynamic_friction",
                "viscous_friction",
                "transition_velocity",
                "constant_contact_force",
                "hertz_smoothing",
                "hunt_crossley_smoothing",
            )
        }
        if not params["transition_velocity"] > 0.0:
            raise doc.error(f, f"{f.tag} {name!r}: transition_velocity must be positive")
        return SmoothSphereHalfSpaceForce(
            name,
            sb,
            X_s.R @ vec(sph, "location") + X_s.p,
            radius,
            hb,
            X_geo.R,
            X_geo.p,
            **params,
        )

    def read_hunt_crossley(self, f: ET.Element) -> HuntCrossleyForce:
        """A HuntCrossleyForce: each geometry of its ContactParameters with that material, its
        frame = its socket frame's transform in the body times (location, body-fixed X-Y-Z
        orientation), as OpenSim's ``extendAddToSystem``."""
        doc = self.doc
        name = f.get("name", "")
        if self.old:
            raise doc.error(f, f"HuntCrossleyForce {name!r}: OpenSim 3.x contact is not supported")
        geo = {g.get("name", ""): g for g in self.objects("ContactGeometrySet")}
        sets = f.find("HuntCrossleyForce.ContactParametersSet")
        surfaces: list[ContactSurface] = []
        objs = None if sets is None else sets.find("objects")
        params_els = [] if objs is None else list(objs)
        for cp in params_els:
            mat = {
                p: _float(doc, cp, p, 0.0)
                for p in (
                    "stiffness",
                    "dissipation",
                    "static_friction",
                    "dynamic_friction",
                    "viscous_friction",
                )
            }
            for gname in (_text(cp, "geometry", "") or "").split():
                g = geo.get(_last(gname))
                if g is None:
                    raise doc.error(
                        cp,
                        f"HuntCrossleyForce {name!r}: geometry {gname!r} is not in the "
                        f"ContactGeometrySet (known: {', '.join(sorted(geo)) or 'none'})",
                    )
                if g.tag not in ("ContactSphere", "ContactHalfSpace"):
                    raise doc.error(
                        g,
                        f"HuntCrossleyForce {name!r}: {g.tag} {gname!r} is not supported "
                        "(supported: ContactSphere, ContactHalfSpace)",
                    )
                frame = _text(g, "socket_frame", "") or ""
                body, X_BF = self.resolve_frame(frame, {}, g)

                def vec(tag: str, el: ET.Element = g) -> np.ndarray:
                    return _floats(doc, el, tag, 3) if el.find(tag) is not None else np.zeros(3)

                X = X_BF.compose(Transform.from_xyz(vec("location"), vec("orientation")))
                radius = None
                if g.tag == "ContactSphere":
                    radius = _float(doc, g, "radius", 0.0)
                    if not radius > 0.0:
                        raise doc.error(g, f"ContactSphere {gname!r}: radius {radius}")
                surfaces.append(
                    ContactSurface(_last(gname), body, _last(frame), X.R, X.p, radius, **mat)
                )
        planes = [g.name for g in surfaces if g.radius is None]
        if len(planes) > 1:
            raise doc.error(
                f,
                f"HuntCrossleyForce {name!r}: {len(planes)} half-spaces ({', '.join(planes)}); "
                "one per HuntCrossleyForce is supported (Simbody orders the contacts of several "
                "by an unstable sort, and its force stops at the first non-compressive one)",
            )
        spheres = [g for g in surfaces if g.radius is not None]
        crossing = sorted({g.name for g in spheres for h in spheres if g.body != h.body})
        if crossing:
            raise doc.error(
                f,
                f"HuntCrossleyForce {name!r}: spheres on different bodies ({', '.join(crossing)}) "
                "would also collide with each other in OpenSim; sphere-sphere contact is not "
                "supported (one HuntCrossleyForce per body's spheres is)",
            )
        tv = _float(doc, f, "transition_velocity", 0.01)
        if not tv > 0.0:
            raise doc.error(f, f"HuntCrossleyForce {name!r}: transition_velocity must be positive")
        return HuntCrossleyForce(name, tuple(surfaces), tv)

    def objects_in(self, el: ET.Element, tag: str) -> list[ET.Element]:
        """The children of ``<tag>`` of ``el`` (a list property such as a bushing's frames)."""
        c = el.find(tag)
        return [] if c is None else list(c)

    def point_body(self, pel: ET.Element) -> tuple[str, Transform]:
        if self.old:
            b = _text(pel, "body", "") or ""
            if b not in self.body_names and b != self.ground:
                raise self.doc.error(pel, f"body {b!r} not found")
            return b, Transform()
        s = _text(pel, "socket_parent_frame")
        if s is None:
            raise self.doc.error(pel, "path point without <socket_parent_frame>")
        return self.resolve_frame(s, {}, pel)

    def read_muscle(self, f: ET.Element) -> Muscle:
        props = _scalar_children(f)
        # a muscle of an OpenSim 1.x-2.3 document may hold its path sets itself (path_sets)
        path_tags = ("GeometryPath", *_MUSCLE_LEVEL_PATH_SETS, "VisibleObject")
        subs = {
            c.tag: {"@name": c.get("name", ""), **_scalar_children(c)}
            for c in f
            if len(c) > 0 and c.tag not in path_tags
        }
        return Muscle(f.get("name", ""), f.tag, props, self.read_path(f), None, subs)

    def path_sets(self, f: ET.Element) -> tuple[list[ET.Element], list[ET.Element]]:
        """The path point and path wrap elements of the muscle or ligament ``f``, as OpenSim
        4.6 finds them when it loads the document (older layouts updated):

        - ``<GeometryPath>`` holding ``<PathPointSet>`` and ``<PathWrapSet>`` (2.4 onwards), or
          under their 1.x-2.3 names ``<MusclePointSet>`` and ``<MuscleWrapSet>``: those names
          are registered as renamed types (``Object::renameType``,
          OpenSim/Simulation/RegisterTypes_osimSimulation.cpp:324,328 in opensim-core 0435b08)
          and GeometryPath's sets are unnamed object properties, which accept any tag of their
          type or a renamed one (``ObjectProperty::isAcceptableObjectTag``,
          OpenSim/Common/Object.h:1362), so in a document of any version;
        - a muscle of a document of Version ≤ 20301 (OpenSim ≤ 2.3.1) without
          ``<GeometryPath>``: its own ``<MusclePointSet>`` and ``<MuscleWrapSet>`` become
          the path's sets (``Muscle::updateFromXMLNode``,
          OpenSim/Simulation/Model/Muscle.cpp:60-91).

        The elements of the sets may carry the 1.x class names (:data:`_PATH_TYPE_RENAMES`).
        What OpenSim would not read as the path (muscle-level sets in a later document, or
        beside a ``<GeometryPath>``; a set under both names) raises a ModelError.
        """
        doc = self.doc
        gp = f.find("GeometryPath")
        level = [c for c in f if c.tag in _MUSCLE_LEVEL_PATH_SETS]
        is_muscle = f.tag in SUPPORTED_MUSCLES
        if level and (gp is not None or not is_muscle or self.version > _MUSCLE_LEVEL_PATH_UNTIL):
            why = (
                "beside its <GeometryPath>"
                if gp is not None
                else f"in a {f.tag}, not a muscle"
                if not is_muscle
                else f"in a Version {self.version} document (OpenSim moves a muscle's "
                f"<{level[0].tag}> into its GeometryPath in documents of Version ≤ "
                f"{_MUSCLE_LEVEL_PATH_UNTIL} only, Muscle::updateFromXMLNode)"
            )
            raise doc.error(
                level[0], f"<{level[0].tag}> {why}: OpenSim 4.6 would not read it as the path"
            )
        container = gp if gp is not None else f if level else None
        if container is None:
            expected = "<GeometryPath>" + (
                " (or, in this OpenSim 1.x-2.3 document, <MusclePointSet>)"
                if is_muscle and self.version <= _MUSCLE_LEVEL_PATH_UNTIL
                else ""
            )
            raise doc.error(f, f"{f.tag} without {expected}")

        def items(tags: tuple[str, str], item_tags: tuple[str, ...]) -> list[ET.Element]:
            sets = [c for c in container if c.tag in tags]
            if len(sets) > 1:
                raise doc.error(sets[1], f"a second path set (<{sets[0].tag}> and <{sets[1].tag}>)")
            if not sets:
                return []
            o = sets[0].find("objects")
            out = [] if o is None else list(o)
            for el in out:
                if _PATH_TYPE_RENAMES.get(el.tag, el.tag) not in item_tags:
                    raise doc.error(
                        el,
                        f"<{el.tag}> in <{sets[0].tag}> is not supported; supported: "
                        + ", ".join(item_tags)
                        + " (OpenSim 1.x names: "
                        + ", ".join(k for k, v in _PATH_TYPE_RENAMES.items() if v in item_tags)
                        + ")",
                    )
            return out

        points = items(("PathPointSet", "MusclePointSet"), SUPPORTED_PATH_POINTS)
        if container is f and not points:
            raise doc.error(level[0], f"{f.tag}'s <{level[0].tag}> holds no path points")
        return points, items(("PathWrapSet", "MuscleWrapSet"), ("PathWrap",))

    def read_path(self, f: ET.Element) -> GeometryPath:
        """The path of a muscle or ligament (its <GeometryPath>, or the older layouts
        :meth:`path_sets` reads)."""
        doc = self.doc
        point_els, wrap_els = self.path_sets(f)
        points: list[PathPoint | ConditionalPathPoint | MovingPathPoint] = []
        coords = {c.name for c in self.coords}
        for pel in point_els:
            pname = pel.get("name", "")
            tag = _PATH_TYPE_RENAMES.get(pel.tag, pel.tag)
            body, X = self.point_body(pel)
            if tag == "PathPoint":
                points.append(PathPoint(pname, body, X.R @ _floats(doc, pel, "location", 3) + X.p))
            elif tag == "ConditionalPathPoint":
                ctag = "coordinate" if self.old else "socket_coordinate"
                if self.version <= _VIA_COORDINATES_UNTIL and pel.find("coordinates") is not None:
                    # ConditionalPathPoint::updateFromXMLNode renames <coordinates> to
                    # <coordinate> in documents of Version ≤ 20001
                    # (OpenSim/Simulation/Model/ConditionalPathPoint.cpp:62-66)
                    if pel.find("coordinate") is not None:
                        raise doc.error(pel, "both <coordinates> and <coordinate>")
                    ctag = "coordinates"
                c = _last(_text(pel, ctag, "") or "")
                if c not in coords:
                    raise doc.error(pel, f"coordinate {c!r} not in the model")
                points.append(
                    ConditionalPathPoint(
                        pname,
                        body,
                        X.R @ _floats(doc, pel, "location", 3) + X.p,
                        c,
                        _floats(doc, pel, "range", 2),
                    )
                )
            else:
                if not (np.array_equal(X.R, np.eye(3)) and not np.any(X.p)):
                    raise doc.error(pel, "MovingPathPoint on an offset frame is not supported")
                fns = []
                cns: list[str | None] = []
                for ax in "xyz":
                    ctag = f"{ax}_coordinate" if self.old else f"socket_{ax}_coordinate"
                    ct = _text(pel, ctag, "") or ""
                    cn = _last(ct) if ct else None
                    if cn is not None and cn not in coords:
                        raise doc.error(pel, f"coordinate {cn!r} not in the model")
                    loc = pel.find(f"{ax}_location")
                    old_tag = f"{ax.upper()}Attachment"
                    if self.version < _MOVING_ATTACHMENT_BEFORE and pel.find(old_tag) is not None:
                        # MovingPathPoint::updateFromXMLNode renames <XAttachment> etc. to
                        # <x_location> in documents of Version < 30000
                        # (OpenSim/Simulation/Model/MovingPathPoint.cpp:151-157)
                        if loc is not None:
                            raise doc.error(pel, f"both <{old_tag}> and <{ax}_location>")
                        loc = pel.find(old_tag)
                    if loc is None:
                        raise doc.error(pel, f"{pel.tag} without <{ax}_location>")
                    fns.append(_function_in(doc, loc))
                    cns.append(cn)
                points.append(
                    MovingPathPoint(pname, body, (fns[0], fns[1], fns[2]), (cns[0], cns[1], cns[2]))
                )
        wraps = []
        wrap_names = {w.name for w in self.wraps}
        for w in wrap_els:
            wo = _text(w, "wrap_object", "") or ""
            if wo in self.unsupported_wraps:
                raise doc.error(
                    w,
                    f"wrap object {wo!r} ({self.unsupported_wraps[wo]}) is of a type that is "
                    f"not supported; supported: {', '.join(WRAP_TYPES)}",
                )
            if wo not in wrap_names:
                raise doc.error(w, f"wrap object {wo!r} not found on any body")
            rng = _floats(doc, w, "range", 2) if w.find("range") is not None else np.array([-1, -1])
            wraps.append(
                PathWrap(wo, _text(w, "method", "hybrid") or "hybrid", (int(rng[0]), int(rng[1])))
            )
        return GeometryPath(tuple(points), tuple(wraps))

    def read(self) -> Model:
        for tag in ("DynamicsEngine", "ActuatorSet"):
            el = self.m.find(tag)
            if el is not None:  # moved/renamed by Model::updateFromXMLNode (Model.cpp:266-288)
                raise self.doc.error(
                    el,
                    f"<{tag}> (the OpenSim 1.6 layout of Version 10600 documents) is not "
                    "supported; open and save the model in OpenSim 4.x first",
                )
        bodies_el = self.read_bodies()
        self.read_joints(bodies_el)
        joints = self.sort_joints()
        couplers = self.read_constraints()
        muscles, actuators, forces = self.read_forces()
        grav = (
            _floats(self.doc, self.m, "gravity", 3)
            if self.m.find("gravity") is not None
            else np.array([0, -9.80665, 0])
        )
        return Model(
            name=self.m.get("name", self.path.stem),
            source=str(self.path),
            ground_name=self.ground,
            gravity=grav,
            bodies=tuple(self.bodies),
            joints=joints,
            coordinates=tuple(self.coords),
            couplers=couplers,
            muscles=muscles,
            wrap_objects=tuple(self.wraps),
            actuators=actuators,
            forces=forces,
            component_forces=self.component_force_names,
            credits=_text(self.m, "credits", "") or "",
            publications=_text(self.m, "publications", "") or "",
            extra={"osim_version": str(self.version)},
        )


class ActuatorDefaults:
    """The ``<defaults>`` blocks of OpenSim documents, for the actuator classes.

    OpenSim registers the objects in a document's ``<defaults>`` as the default instance of
    their class before it reads the document's objects (``Object::updateFromXMLNode`` →
    ``updateDefaultObjectsFromXMLNode``, OpenSim/Common/Object.cpp), and the registration is
    process-wide: a property an actuator leaves unset takes the value of the most recently
    read document's default object of its class, or the built-in default. In a tool run (one
    process per run, as ``opensim-cmd run-tool``) the documents are read in this order: the
    setup file, the model file, the force-set files — so a model's ``<defaults>`` (e.g.
    Rajagopal2016.osim's PointActuator with ``force_is_global`` true) reach the reserve
    actuators of a force-set file that leaves them unset.

    ``documents``: the (path, ``<defaults>`` element) pairs in reading order.
    """

    def __init__(self, documents: tuple[tuple[Path, ET.Element], ...] = ()) -> None:
        self.documents = documents

    @classmethod
    def of(cls, *paths: str | Path | None) -> ActuatorDefaults:
        """The ``<defaults>`` of each existing document in ``paths`` (in reading order)."""
        docs: list[tuple[Path, ET.Element]] = []
        for p in paths:
            if p is None or not Path(p).exists():
                continue
            try:
                data = Path(p).read_bytes()
            except OSError:
                continue  # the document's own reader names the problem
            d = _defaults_element(data)
            if d is not None:
                docs.append((Path(p), d))
        return cls(tuple(docs))

    @classmethod
    def of_document(cls, path: Path, data: bytes, root: ET.Element) -> ActuatorDefaults:
        """:meth:`of` ``path``, whose bytes ``data`` the caller has parsed into ``root``
        (:func:`~musclesolve.io.xmlsetup.parse_xml_data`): its ``<defaults>`` taken from
        ``root`` instead of parsing the file again, when that is the same tree."""
        d = _defaults_element(data, root)
        return cls(() if d is None else ((Path(path), d),))

    def then(self, other: ActuatorDefaults) -> ActuatorDefaults:
        """These defaults followed by ``other``'s (which win where both set a property)."""
        return ActuatorDefaults(self.documents + other.documents)

    def lookup(self, cls_tag: str, prop: str) -> ET.Element | None:
        """The default object of class ``cls_tag`` that last set ``prop``, or None."""
        for _path, d in reversed(self.documents):
            for el in d.findall(cls_tag):
                if el.find(prop) is not None:
                    return el
        return None


#: content digest of a document → its ``<defaults>`` element (None: none, or not XML), for
#: the documents of the process's last few runs (a trial reads its model file's defaults
#: twice: for the model's actuators and for the force-set file's)
_DEFAULTS_OF: OrderedDict[bytes, ET.Element | None] = OrderedDict()
_DEFAULTS_OF_SIZE = 8
_DEFAULTS_LOCK = threading.Lock()  # trials may run on threads (batch on Dask)


def _defaults_element(data: bytes, parsed: ET.Element | None = None) -> ET.Element | None:
    """The ``<defaults>`` element of the document ``data`` as ``ET.parse`` of its file reads
    it (none when it is not well-formed XML: its own reader says so), remembered by the
    bytes' digest (the elements are only read).

    ``parsed``: the root :func:`~musclesolve.io.xmlsetup.parse_xml_data` made of ``data``,
    the same tree unless it renamed ``Outer::Inner`` tags (then ``data`` is parsed here)."""
    from musclesolve.io.xmlsetup import has_scoped_tags

    key = hashlib.blake2b(data, digest_size=16).digest()
    with _DEFAULTS_LOCK:
        if key in _DEFAULTS_OF:
            _DEFAULTS_OF.move_to_end(key)
            return _DEFAULTS_OF[key]
    root = parsed if parsed is not None and not has_scoped_tags(data) else None
    if root is None:
        try:
            root = ET.parse(io.BytesIO(data)).getroot()
        except ET.ParseError:
            root = None
    d = None
    if root is not None:
        top = root[0] if root.tag == "OpenSimDocument" and len(root) else root
        d = top.find("defaults")
    with _DEFAULTS_LOCK:
        _DEFAULTS_OF[key] = d
        while len(_DEFAULTS_OF) > _DEFAULTS_OF_SIZE:
            _DEFAULTS_OF.popitem(last=False)
    return d


def _read_actuator(doc: _Doc, f: ET.Element, defaults: ActuatorDefaults) -> Actuator:
    """One actuator element; unset properties from ``defaults``, else OpenSim's built-in
    defaults (see :mod:`musclesolve.model.actuators`)."""

    def src(tag: str) -> ET.Element | None:
        return f if f.find(tag) is not None else defaults.lookup(f.tag, tag)

    def num(tag: str, default: float) -> float:
        el = src(tag)
        return default if el is None else _float(doc, el, tag, default)

    def flag(tag: str, default: bool) -> bool:
        el = src(tag)
        return default if el is None else _bool(el, tag, default)

    def vec(tag: str, default: tuple[float, float, float]) -> tuple[float, float, float]:
        el = src(tag)
        if el is None:
            return default
        v = _floats(doc, el, tag, 3)
        return (float(v[0]), float(v[1]), float(v[2]))

    def name_of(*tags: str) -> str:
        for t in tags:
            el = src(t)
            txt = None if el is None else _text(el, t)
            if txt:
                return _last(txt)
        raise doc.error(f, f"{f.tag} without <{tags[0]}>")

    name = f.get("name", "")
    common = dict(
        name=name,
        optimal_force=num("optimal_force", 1.0),
        min_control=num("min_control", -np.inf),
        max_control=num("max_control", np.inf),
    )
    if f.tag == "CoordinateActuator":
        return CoordinateActuator(coordinate=name_of("coordinate", "socket_coordinate"), **common)  # type: ignore[arg-type]
    if f.tag == "PointActuator":
        return PointActuator(
            body=name_of("body", "socket_body"),
            point=vec("point", (0.0, 0.0, 0.0)),
            direction=vec("direction", (1.0, 0.0, 0.0)),
            point_is_global=flag("point_is_global", False),
            force_is_global=flag("force_is_global", False),
            **common,  # type: ignore[arg-type]
        )
    if f.tag == "TorqueActuator":
        return TorqueActuator(
            body_a=name_of("bodyA", "socket_bodyA"),
            body_b=name_of("bodyB", "socket_bodyB"),
            axis=vec("axis", (0.0, 0.0, 1.0)),
            torque_is_global=flag("torque_is_global", True),
            **common,  # type: ignore[arg-type]
        )
    raise doc.error(  # pragma: no cover - callers check SUPPORTED_ACTUATORS first
        f, f"actuator {f.tag!r} is not supported; supported: " + ", ".join(SUPPORTED_ACTUATORS)
    )


def read_osim(path: str | Path, *, ignore_unsupported_forces: bool = False) -> Model:
    """Read an OpenSim model file (4.x or 3.x format) into a :class:`~musclesolve.model.Model`.

    Parameters
    ----------
    path
        The ``.osim`` file.
    ignore_unsupported_forces
        Skip force elements other than the supported muscles and actuators (with a
        :class:`~musclesolve.errors.MuscleSolveWarning`) instead of raising.

    Raises
    ------
    InputError
        The file is missing or not an OpenSim document.
    ModelError
        An element is not supported (the message names it, its path in the file, and the
        supported list) or the model is inconsistent.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"model file {p} does not exist")
    return _Reader(p, ignore_unsupported_forces).read()


def _model_root(path: str | Path) -> ET.Element:
    """The model file's XML root element (for the readers of one list of names)."""
    p = Path(path)
    try:
        return ET.parse(p).getroot()
    except (OSError, ET.ParseError) as exc:
        raise InputError(f"cannot read model file {p}: {exc}") from exc


def jointset_order(path: str | Path) -> tuple[str, ...]:
    """The joints' names in the order of the model file: OpenSim's JointSet order (OpenSim 3.x
    files: each body's joint in BodySet order), the order of JointReaction's ``All``.

    :func:`read_osim` lists ``Model.joints`` parent-first instead (the multibody tree order).

    Raises
    ------
    InputError
        The file is missing or not XML.
    """
    root = _model_root(path)
    js = root.find(".//Model/JointSet/objects")
    if js is not None:
        return tuple(j.get("name", "") for j in js)
    return tuple(
        j.get("name", "")
        for b in root.findall(".//Model/BodySet/objects/Body")
        for j in b.findall("Joint/*")
    )


def force_order(path: str | Path) -> tuple[str, ...]:
    """The names of the model file's forces (muscles, actuators, passive forces) in the order
    OpenSim 4.6's ForceReporter lists them — ``Model::getComponentList<Force>()``, the Model's
    ``<components>`` before its ForceSet (measured: 2D_gait.osim's contacts, actuator and
    muscles in ``<components>`` come before the reserves appended to its ForceSet), each in
    file order; the force-set files' actuators OpenSim appends to the ForceSet follow.

    Raises
    ------
    InputError
        The file is missing or not XML.
    """
    m = _model_root(path).find("Model")
    if m is None:
        return ()
    comps = m.find("components")
    loose = [] if comps is None else [c for c in comps if _is_force_tag(c.tag)]
    fs = m.find("ForceSet/objects")
    return tuple(f.get("name", "") for f in [*loose, *([] if fs is None else list(fs))])


def _is_force_tag(tag: str) -> bool:
    """Whether an element of the Model's ``<components>`` is (by its class name) a Force."""
    known = SUPPORTED_MUSCLES + SUPPORTED_ACTUATORS + SUPPORTED_FORCES
    return tag in known or tag.endswith(("Force", "Muscle", "Actuator", "Ligament"))


def read_force_set(
    path: str | Path, *, defaults: ActuatorDefaults | None = None
) -> tuple[Actuator, ...]:
    """Read the actuators of an OpenSim force-set file (e.g. reserve actuators for SO).

    Supported: CoordinateActuator, PointActuator, TorqueActuator; anything else raises
    :class:`~musclesolve.errors.ModelError` naming it.

    Parameters
    ----------
    path
        The force-set file.
    defaults
        The ``<defaults>`` of the documents OpenSim reads before this file in the same run
        (``ActuatorDefaults.of(setup_file, model_file)``); the file's own ``<defaults>``
        follow them. Properties left unset take the most recent default, else OpenSim's
        built-in one (see :class:`ActuatorDefaults`).
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"force set file {p} does not exist")
    doc = _Doc(p)
    fs = doc.root.find("ForceSet") if doc.root.tag == "OpenSimDocument" else doc.root
    if fs is None or fs.tag != "ForceSet":
        raise InputError(f"{p}: no <ForceSet> element")
    chain = (defaults or ActuatorDefaults()).then(ActuatorDefaults.of(p))
    objs = fs.find("objects")
    out = []
    for f in [] if objs is None else list(objs):
        if f.tag not in SUPPORTED_ACTUATORS:
            raise doc.error(
                f,
                f"force {f.tag!r} is not supported in a force set; supported: "
                + ", ".join(SUPPORTED_ACTUATORS),
            )
        if not _bool(f, "appliesForce", True) or _bool(f, "isDisabled", False):
            log.info("%s: %s %r applies no force (disabled): left out", p, f.tag, f.get("name"))
            continue
        out.append(_read_actuator(doc, f, chain))
    return tuple(out)
