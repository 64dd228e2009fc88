"""A sub-model of a model: some of its bodies and muscles, the rest of the skeleton removed.

:func:`extract_submodel` keeps the named bodies, the joints between them and their coordinates,
and the named muscles. The joint that connects the kept part to the rest (a kept body whose parent
is not kept) is replaced by a ``WeldJoint`` to the ground, placed where that body is in the
model's pose ``q`` (default: the coordinates' default values). Nothing else is approximated:
the kept bodies, joints, coordinates, muscle paths (fixed, conditional and moving path points),
wrap objects and muscle parameters are the model's own, so the sub-model's muscle-tendon lengths
and moment arms about the kept coordinates equal the full model's at the same coordinates.

Used for the bundled 2D leg model (``muscle_models/leg2d.json``: the pelvis, thigh, leg and foot
of gait10dof18musc's right side, the pelvis welded to the ground).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError, ModelError
from musclesolve.model import (
    ConditionalPathPoint,
    Joint,
    Model,
    MovingPathPoint,
    Transform,
)

__all__ = ["extract_submodel"]


def _pose_transforms(model: Model, q: npt.NDArray[np.float64]) -> dict[str, Transform]:
    from musclesolve.model.skeleton import Kinematics

    R, p = Kinematics(model).body_transforms(q.reshape(1, -1))
    return {b: Transform(R[0, k].copy(), p[0, k].copy()) for k, b in enumerate(model.body_names)}


def extract_submodel(
    model: Model,
    bodies: Sequence[str],
    muscles: Sequence[str],
    *,
    name: str,
    q: npt.ArrayLike | None = None,
    source: str | None = None,
) -> Model:
    """The part of ``model`` made of ``bodies`` and ``muscles``.

    Parameters
    ----------
    model
        The full model.
    bodies
        Names of the bodies to keep (any order; the model's order is kept).
    muscles
        Names of the muscles to keep; every body and coordinate their paths use must be kept.
    name
        The sub-model's name.
    q
        (n_coords,) pose of the full model [rad, m] that places a kept body whose parent is not
        kept (it is welded to the ground where it is in this pose); default the coordinates'
        default values.
    source
        The sub-model's ``source`` (default: the model's).

    Returns
    -------
    Model
        Joints in the model's (topological) order, the coordinates of the kept joints, the
        couplers among kept coordinates, the kept muscles and the wrap objects on kept bodies;
        no actuators (the model's actuators act on coordinates of the full model).

    Raises
    ------
    InputError
        An unknown body or muscle name.
    ModelError
        A kept muscle whose path uses a removed body or coordinate.
    """
    keep_b = set(bodies)
    unknown = sorted(keep_b - set(model.body_names))
    if unknown:
        raise InputError(f"model {model.name!r} has no bodies {unknown}; it has {model.body_names}")
    unknown = sorted(set(muscles) - set(model.muscle_names))
    if unknown:
        raise InputError(
            f"model {model.name!r} has no muscles {unknown}; it has {model.muscle_names}"
        )
    q0 = model.default_q() if q is None else np.asarray(q, dtype=np.float64).reshape(-1)
    if q0.shape != (len(model.coordinates),):
        raise InputError(f"q must have {len(model.coordinates)} values, got {q0.shape}")
    pose: dict[str, Transform] | None = None
    joints: list[Joint] = []
    moving: set[str] = set()  # kept joints with their coordinates
    for j in model.joints:
        if j.child not in keep_b:
            continue
        if j.parent in keep_b:
            joints.append(j)
            moving.add(j.name)
            continue
        if pose is None:
            pose = _pose_transforms(model, q0)
        joints.append(
            Joint(
                name=f"ground_{j.child}",
                type="WeldJoint",
                parent=model.ground_name,
                child=j.child,
                parent_offset=pose[j.child],
                child_offset=Transform(),
                coordinates=(),
                axes=(),
            )
        )
    coords = tuple(c for c in model.coordinates if c.joint in moving)
    kept_c = {c.name for c in coords}
    couplers = tuple(
        c for c in model.couplers if c.dependent in kept_c and set(c.independent) <= kept_c
    )
    by_name = {m.name: m for m in model.muscles}
    kept_m = []
    for mname in muscles:
        m = by_name[mname]
        for pt in m.path.points:
            if pt.body not in keep_b:
                raise ModelError(
                    f"muscle {mname!r}: path point {pt.name!r} is on body {pt.body!r}, "
                    f"which the sub-model {name!r} does not keep"
                )
            used: list[str] = []
            if isinstance(pt, ConditionalPathPoint):
                used = [pt.coordinate]
            elif isinstance(pt, MovingPathPoint):
                used = [c for c in (pt.coordinates or ()) if c]
            missing = [c for c in used if c not in kept_c]
            if missing:
                raise ModelError(
                    f"muscle {mname!r}: path point {pt.name!r} depends on coordinate(s) "
                    f"{missing}, which the sub-model {name!r} does not keep"
                )
        kept_m.append(m)
    wraps_used = {w.wrap_object for m in kept_m for w in m.path.wraps}
    wrap_objects = tuple(w for w in model.wrap_objects if w.body in keep_b)
    missing_w = sorted(wraps_used - {w.name for w in wrap_objects})
    if missing_w:
        raise ModelError(f"sub-model {name!r}: wrap objects {missing_w} are on removed bodies")
    return dataclasses.replace(
        model,
        name=name,
        source=model.source if source is None else source,
        bodies=tuple(b for b in model.bodies if b.name in keep_b),
        joints=tuple(joints),
        coordinates=coords,
        couplers=couplers,
        muscles=tuple(kept_m),
        wrap_objects=wrap_objects,
        actuators=(),
    )
