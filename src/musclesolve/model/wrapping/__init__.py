"""Muscle wrapping surfaces, computed as OpenSim 4.6 computes them.

OpenSim's wrapping (``OpenSim/Simulation/Wrap/*.cpp``, originally SIMM code by Peter Loan) is not
an exact shortest-path (geodesic) solver; it is a set of geometric constructions with heuristics,
and its muscle-tendon lengths are what this module reproduces:

* :class:`WrapCylinder` (``WrapCylinder::wrapLine``): tangent points in the cross-section planes of
  the two path points, slid along the axis onto the plane through the two points and an "apex" on
  the surface; the surface part is the helix ``sqrt((r*theta)**2 + dz**2)``. When the path has a
  single wrap object (OpenSim's ``singleWrap``, visualisation off) that is the whole algorithm and
  it is closed form, so it is written once over a small backend (numpy arrays vectorised over
  frames, or CasADi ``SX`` scalars with ``if_else``): see :func:`cylinder_wrap` and
  :func:`cylinder_wrap_casadi`. With several wrap objects OpenSim also iterates the tangent points
  axially until the straight parts are tangent to the helix within 0.1 degree
  (``_make_spiral_path`` / ``_adjust_tangent_point``); that iteration is reproduced for every
  frame, all frames iterating at once, each with its own iteration count and stopping test.
* :class:`WrapSphere` (``WrapSphere::wrapLine``): exact tangent points in the plane through the two
  points and the centre, great-circle arc, closed form (numpy and CasADi).
* :class:`WrapEllipsoid` (``WrapEllipsoid::wrapLine``): wraps only when the straight line crosses
  the ellipsoid; the wrapping plane is found by the "hybrid" blend of the Frans axis technique and
  a 300-sample "fan" of closest surface points (Graphics Gems IV point-to-ellipsoid Newton
  iteration), the tangent points by OpenSim's damped Gauss-Newton iteration
  (``calcTangentPoint``: ``ssq < 1e-8``, step ``/16`` and doubling line search), and the surface
  length is the length of a polyline of ``int(chord / 1 mm)`` segments on the plane section. All
  of that is reproduced step by step (numpy; the wrapping plane frame by frame, its
  closest-point requests, the tangent-point iterations and the polylines batched over
  frames, each frame computing what it would alone), so lengths agree with OpenSim to
  round-off, not only to the accuracy of the method.
* :class:`WrapTorus` (``WrapTorus::wrapLine``): the point of the ring (centre circle, radius
  ``outer_radius``) "closest" to the line -- OpenSim finds a root of its residual with MINPACK
  ``lmdif``; here a Newton iteration converged to round-off, vectorised over frames, with the
  implicit-function derivative -- then a cylinder of radius ``inner_radius`` tangent to the
  ring there, quadrant ``"+x"`` (the hole side), wrapped as above. See :func:`torus_wrap` for
  OpenSim's quirks that are reproduced. No reference model in ``../shared`` uses a torus; the
  tests check closed forms (meridian planes), a brute-force shortest path on the torus,
  derivatives, rigid motions and no-wrap cases.

The path-level logic (``GeometryPath::applyWrapObjects``) -- the range of path points, the first
``mandatoryWrap`` segment or else the ``wrapped`` segment with the smallest length change, up to 8
passes over several wrap objects until the length changes by less than 0.5 mm, and the swap of
the first two objects when the second starts ``insideRadius`` -- is :func:`wrapped_path_length`.
With several wrap objects it also reproduces a caching quirk of OpenSim 4.6 that moves the
RajagopalLaiUhlrich2023 gastrocnemius lengths by up to 6.3 mm: ``Point::getLocationInGround``
caches a point's ground location (Stage::Position) the first time it is asked for, and
``PathWrapPoint::setLocation`` does not invalidate it. ``calcPathLengthChange`` and
``calcLengthAfterPathComputation`` read that cache while ``wrapPathSegment`` reads the current
``getLocation``, so a tangent point moved by a later pass keeps its first ground location in the
length, in ``getLengtheningSpeed`` (``calcSpeedBetween``) and in the directions of
``computeMomentArm`` / ``produceForces`` (forces applied at the current location). See
:class:`WrappedPath` (``cached_r1``/``cached_r2``). :func:`wrapped_path_lengths` computes
several paths at once (what :class:`musclesolve.model.PathGeometry` does with a model's wrapped
paths): those over several wrap objects with the same numbers of points and of wraps run
OpenSim's passes together, each frame of each path a lane, with the results of one call per path.

Modules: :mod:`.objects` (the model's wrap objects and ``PathWrap``), one module per surface
(:mod:`.cylinder`, :mod:`.sphere`, :mod:`.ellipsoid`, :mod:`.torus`), :mod:`.segment` (one
segment's result), :mod:`.path` (the path level), and private helpers: ``_ops`` (numpy /
CasADi backend of the closed forms), ``_jet`` (forward-mode derivatives), and the compiled
(Numba) kernels of the hot steps, each with its derivatives: ``_cylinder_lanes_kernel`` (the
cylinder's closed form and its Jacobian, generated from CasADi's instructions by
``tools/make_wrap_kernels.py``), ``_cylinder_kernel`` (the axial tangency iteration) and
``_ellipsoid_kernel`` (the tangent-point iteration, findClosestPoint's Newton iteration and the
hybrid method's whole fan: samples, closest points, blades, their sum and its derivative sums)
and ``_frames_kernel`` (jets moved between a wrap body's frame and ground); the package's
build compiles them into
the package (``setup.py``, :mod:`musclesolve.staticopt._precompiled`). They all also exist
as C (``_cylinder_lanes_kernel.c``, generated beside the Numba code; ``_cylinder_kernel.c``,
``_ellipsoid_kernel.c``, ``_frames_kernel.c``, the Numba kernels' statements), compiled into
the compiled-function cache (two libraries: the cylinder's, the ellipsoid's and frames') and
called through ctypes when it has them (``_native``): the same bits, and no Numba import in a
warm run.

Derivatives: the single-wrap cylinder and the sphere are smooth closed-form functions of the two
points where the wrap is active and are available as CasADi expressions, so moment arms can be
exact derivatives of the length OpenSim computes (not of a geodesic, and not OpenSim's
``computeMomentArm``, which treats the tangent points as fixed on the body; see
``reference/opensim-4.6/arm26/README.md``). The ellipsoid and the multi-object iteration are
iterative with discrete steps; differentiate them numerically (e.g. central differences with
``h = 1e-6``, as OpenSim's reference ``moment_arms_fd_m.csv``).

Frames and units: every function here takes points in metres; per-object functions take them in
the wrap object's own frame (the cylinder axis is local z, centred at the origin), and
:func:`wrapped_path_length` takes them in ground, with the pose of each wrap object's body.
"""

from __future__ import annotations

from musclesolve.model.wrapping.cylinder import (
    cylinder_segment_casadi,
    cylinder_wrap,
    cylinder_wrap_casadi,
    cylinder_wrap_runs,
)
from musclesolve.model.wrapping.ellipsoid import ellipsoid_wrap
from musclesolve.model.wrapping.objects import (
    INSIDE_RADIUS,
    MANDATORY_WRAP,
    NO_WRAP,
    WRAP_TYPES,
    WRAPPED,
    PathWrap,
    WrapCylinder,
    WrapEllipsoid,
    WrapObject,
    WrapSphere,
    WrapTorus,
    body_fixed_xyz,
    make_wrap_object,
    parse_quadrant,
    wrap_parameters,
)
from musclesolve.model.wrapping.path import (
    WrappedPath,
    casadi_wrap_segment,
    wrap_segment,
    wrapped_path_length,
    wrapped_path_lengths,
)
from musclesolve.model.wrapping.segment import SegmentWrap
from musclesolve.model.wrapping.sphere import (
    sphere_segment_casadi,
    sphere_wrap,
    sphere_wrap_casadi,
)
from musclesolve.model.wrapping.torus import torus_wrap

__all__ = [
    "INSIDE_RADIUS",
    "MANDATORY_WRAP",
    "NO_WRAP",
    "WRAPPED",
    "WRAP_TYPES",
    "PathWrap",
    "SegmentWrap",
    "WrapCylinder",
    "WrapEllipsoid",
    "WrapObject",
    "WrapSphere",
    "WrapTorus",
    "WrappedPath",
    "body_fixed_xyz",
    "casadi_wrap_segment",
    "cylinder_segment_casadi",
    "cylinder_wrap",
    "cylinder_wrap_casadi",
    "cylinder_wrap_runs",
    "ellipsoid_wrap",
    "make_wrap_object",
    "parse_quadrant",
    "sphere_segment_casadi",
    "sphere_wrap",
    "sphere_wrap_casadi",
    "torus_wrap",
    "wrap_parameters",
    "wrap_segment",
    "wrapped_path_length",
    "wrapped_path_lengths",
]
