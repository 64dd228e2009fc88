"""The passive forces of a model (:mod:`musclesolve.model.forces`) evaluated on a trial.

What OpenSim's tools do with them (opensim-core 4.6): every enabled Force of the model acts in
the system the tools realize —

- InverseDynamicsTool: ``InverseDynamicsSolver::solve`` subtracts all applied forces of the
  enabled Forces from M·u̇ + C − G (``forces_to_exclude`` disables forces by name or group
  first; muscles are usually excluded), so the generalized forces it reports are what the
  actuators must add to the passive forces: τ = M·u̇ + C − G − Q_ext − Q_passive;
- StaticOptimization: its target's accelerations come from ``realizeAcceleration`` with the
  actuators' forces overridden, so the passive forces are in the dynamics the muscles balance;
- JointReaction: ``realizeAcceleration`` with the forces file's actuator forces, and the
  reactions of those accelerations with every applied force (passive ones included);
- forces in the Model's ``<components>`` act in all three (``forces_to_exclude`` does not reach
  them), a muscle there at its default state, an actuator there with zero control
  (:class:`~musclesolve.model.forces.DefaultStateMuscle`,
  :class:`~musclesolve.model.forces.IdleActuator`).

:class:`ModelForceEvaluator` gives, per frame, the generalized forces Q (n_frames, n_coords) of
all of a model's passive forces and the body loads of those that act on bodies (ligaments: the
path forces of :class:`~musclesolve.model.path_forces.PathForces`; bushings: the loads on its
two frames; SmoothSphereHalfSpaceForce contacts: the contact force at the contact point on the
sphere's body and its opposite on the half-space's body), as ``τ = generalized_forces(…) − Q``
and the joint reactions need them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection
from typing import Any

import numpy as np
import numpy.typing as npt

from musclesolve.errors import ModelError
from musclesolve.model.forces import (
    BushingForce,
    CoordinateLimitForce,
    DefaultStateMuscle,
    ExpressionBasedCoordinateForce,
    HuntCrossleyForce,
    IdleActuator,
    Ligament,
    SmoothSphereHalfSpaceForce,
    SpringGeneralizedForce,
    bushing_deflection,
    bushing_wrenches,
    coordinate_limit_energy,
    coordinate_limit_force,
    expression_force,
    hunt_crossley_contact,
    hunt_crossley_stop,
    ligament_tension,
    smooth_sphere_half_space_force,
    spring_generalized_force,
)

__all__ = ["ModelForceEvaluator", "ModelForceLoads"]

FloatArray = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class ModelForceLoads:
    """The passive forces of a model at every frame.

    Attributes
    ----------
    generalized
        (n_frames, n_coords) the total generalized force of every passive force [N·m, N]
        (``model.coordinate_names`` order): coordinate forces on their coordinate, path and
        bushing forces through their partial velocities.
    mobility
        (n_frames, n_coords) the part of ``generalized`` that the coordinate forces apply
        directly (mobility forces, not body forces).
    body_names
        The bodies of ``force`` and ``moment``.
    force, moment
        (n_frames, n_bodies, 3) the resultant force [N] and moment about the ground origin
        [N·m], in ground, of the ligaments, bushings and contacts on each body.
    values
        Force name → its value per frame: the generalized force of a coordinate force, the
        tension of a ligament [N], the six internal forces of a bushing (n_frames, 6), a
        contact's OpenSim record values (n_frames, 12): the force [N] and torque about the body
        origin [N·m] on the sphere's body, then on the half-space's body, in ground; a
        HuntCrossleyForce's (n_frames, 6·n_geometries): the same on each geometry's body.
    records
        Force name → OpenSim 4.6's record values of it (``Force::getRecordValues``, the
        columns of a ForceReporter, e.g. its static optimisation's force file), (n_frames,
        n_labels) in the order of :func:`~musclesolve.model.forces.opensim_record_labels`:
        a CoordinateLimitForce's force and potential energy [N·m or N, J], a spring's,
        expression's or ligament's value, a bushing's force [N] and torque about the body
        origin [N·m] on frame 1's body then on frame 2's, in ground; contacts as ``values``.
    """

    generalized: FloatArray
    mobility: FloatArray
    body_names: tuple[str, ...]
    force: FloatArray
    moment: FloatArray
    values: dict[str, FloatArray]
    records: dict[str, FloatArray] = dataclasses.field(default_factory=dict)


class ModelForceEvaluator:
    """Evaluates a model's passive forces (``model.forces``) on q and u.

    Parameters
    ----------
    model
        The model.
    dynamics
        Its :class:`~musclesolve.model.dynamics.InverseDynamics` (for the bodies' poses and
        partial velocities).
    exclude
        Names of forces to leave out (an InverseDynamicsTool's ``forces_to_exclude``).
    """

    def __init__(self, model: Any, dynamics: Any, *, exclude: Collection[str] = ()) -> None:
        self.model = model
        self.dynamics = dynamics
        self.forces = tuple(f for f in model.forces if f.name not in set(exclude))
        self.coordinate_names = tuple(model.coordinate_names)
        self.body_names: tuple[str, ...] = tuple(dynamics.body_names)
        for f in self.forces:
            coord = getattr(f, "coordinate", None)
            if coord is not None and coord not in self.coordinate_names:
                raise ModelError(
                    f"{f.opensim_class} {f.name!r}: coordinate {coord!r} is not in model "
                    f"{model.name!r}"
                )
            ends = (
                (f.body1, f.body2)
                if isinstance(f, BushingForce)
                else (f.sphere_body, f.half_space_body)
                if isinstance(f, SmoothSphereHalfSpaceForce)
                else tuple(g.body for g in f.surfaces)
                if isinstance(f, HuntCrossleyForce)
                else ()
            )
            for b in ends:
                if b != model.ground_name and b not in self.body_names:
                    raise ModelError(f"{f.opensim_class} {f.name!r}: unknown body {b!r}")
        #: the forces along a path: ligaments and default-state muscles
        self.ligaments: tuple[Ligament | DefaultStateMuscle, ...] = tuple(
            f for f in self.forces if isinstance(f, (Ligament, DefaultStateMuscle))
        )
        self._geometry: Any = None
        self._path_forces: Any = None

    def _ligament_functions(self) -> tuple[Any, Any]:
        """PathGeometry and PathForces of the ligaments' and default-state muscles' paths (as
        muscles of a shadow model)."""
        if self._geometry is None:
            from musclesolve.model.path_forces import PathForces
            from musclesolve.model.paths import Muscle, PathGeometry

            shadow = dataclasses.replace(
                self.model,
                muscles=tuple(
                    Muscle(f.name, "Ligament", {}, f.path) if isinstance(f, Ligament) else f.muscle
                    for f in self.ligaments
                ),
                forces=(),
            )
            kin = self.dynamics.kin
            self._geometry = PathGeometry(shadow, kin, moment_arm_method="opensim")
            self._path_forces = PathForces(shadow, kin, geometry=self._geometry)
        return self._geometry, self._path_forces

    @staticmethod
    def _default_state_tensions(
        muscles: list[DefaultStateMuscle], L: FloatArray, Ld: FloatArray
    ) -> FloatArray:
        """T = cos α·(a₀·F0·f_L·f_V + passive fibre force) [N] (:class:`DefaultStateMuscle`),
        (n_frames, n_muscles), from the path lengths L [m] and speeds L̇ [m/s]."""
        from musclesolve.muscles.strength import rigid_tendon_state

        params = [f.muscle.parameters for f in muscles]
        st = rigid_tendon_state(params, L, Ld, projection="true")
        a0 = np.array([f.activation for f in muscles], dtype=np.float64)
        f0 = np.array([p.max_isometric_force for p in params])
        fiber = a0 * f0 * st.active_force_length * st.force_velocity + st.passive_fiber_force
        return np.asarray(np.cos(st.pennation_angle) * fiber, dtype=np.float64)

    def evaluate(self, q: npt.ArrayLike, u: npt.ArrayLike) -> ModelForceLoads:
        """The passive forces at (q, u), (n_frames, n_coords) each in ``model.coordinate_names``
        order [rad, m; rad/s, m/s]."""
        qa = np.asarray(q, dtype=np.float64)
        ua = np.asarray(u, dtype=np.float64)
        nf, n = qa.shape
        nb = len(self.body_names)
        mobility = np.zeros((nf, n))
        generalized = np.zeros((nf, n))
        F = np.zeros((nf, nb, 3))
        M = np.zeros((nf, nb, 3))
        values: dict[str, FloatArray] = {}
        records: dict[str, FloatArray] = {}
        bidx = {b: k for k, b in enumerate(self.body_names)}
        for f in self.forces:
            if isinstance(
                f, (CoordinateLimitForce, SpringGeneralizedForce, ExpressionBasedCoordinateForce)
            ):
                i = self.coordinate_names.index(f.coordinate)
                if isinstance(f, CoordinateLimitForce):
                    v = coordinate_limit_force(f, qa[:, i], ua[:, i])
                elif isinstance(f, SpringGeneralizedForce):
                    v = spring_generalized_force(f, qa[:, i], ua[:, i])
                else:
                    v = expression_force(f, qa[:, i], ua[:, i])
                if not np.all(np.isfinite(v)):
                    k = int(np.argwhere(~np.isfinite(v))[0][0])
                    raise ModelError(f"{f.opensim_class} {f.name!r}: not finite at frame {k}")
                mobility[:, i] += v
                values[f.name] = v
                records[f.name] = (
                    np.stack([v, coordinate_limit_energy(f, qa[:, i])], axis=1)
                    if isinstance(f, CoordinateLimitForce)
                    else v[:, None]
                )
        for f in self.forces:
            if isinstance(f, IdleActuator):  # control 0: no force
                values[f.name] = np.zeros(nf)
                records[f.name] = np.zeros((nf, 1))
        generalized += mobility
        if self.ligaments and nf:
            geo, pf = self._ligament_functions()
            L = geo.lengths(qa)
            dL = geo.length_gradient(qa)
            T = np.stack(
                [
                    ligament_tension(f, L[:, k]) if isinstance(f, Ligament) else np.zeros(nf)
                    for k, f in enumerate(self.ligaments)
                ],
                1,
            )
            musc = [k for k, f in enumerate(self.ligaments) if isinstance(f, DefaultStateMuscle)]
            if musc:
                T[:, musc] = self._default_state_tensions(
                    [f for f in self.ligaments if isinstance(f, DefaultStateMuscle)],
                    L[:, musc],
                    np.einsum("fmi,fi->fm", dL[:, musc], ua),
                )
            for k, f in enumerate(self.ligaments):
                values[f.name] = T[:, k]
                records[f.name] = T[:, k, None]
            # −T·∂L/∂q: the path's body forces plus any moving path points' mobility forces
            generalized -= np.einsum("fmi,fm->fi", dL, T)
            w = pf.body_wrenches(qa, T)
            for j, b in enumerate(w.body_names):
                if b in bidx:
                    F[:, bidx[b]] += w.force[:, j]
                    M[:, bidx[b]] += w.moment[:, j]
        bushings = [f for f in self.forces if isinstance(f, BushingForce)]
        contacts = [f for f in self.forces if isinstance(f, SmoothSphereHalfSpaceForce)]
        hunts = [f for f in self.forces if isinstance(f, HuntCrossleyForce)]
        if (bushings or contacts or hunts) and nf:
            ends = {b for f in bushings for b in (f.body1, f.body2)}
            ends |= {b for f in contacts for b in (f.sphere_body, f.half_space_body)}
            ends |= {g.body for f in hunts for g in f.surfaces}
            used = tuple(b for b in self.body_names if b in ends)
            J0, Jw, R, p = self.dynamics.load_jacobians(qa, bodies=used, transforms=True)
            w_all = np.einsum("fbij,fj->fbi", Jw, ua)
            v_all = np.einsum("fbij,fj->fbi", J0, ua) + np.cross(w_all, p)  # origin velocities
            uidx = {b: k for k, b in enumerate(used)}

            def state(b: str) -> tuple[FloatArray, ...]:
                if b not in uidx:  # the ground
                    z = np.zeros((nf, 3))
                    return np.broadcast_to(np.eye(3), (nf, 3, 3)), z, z, z
                k = uidx[b]
                return R[:, k], p[:, k], w_all[:, k], v_all[:, k]

            for f in bushings:
                d = bushing_deflection(f, *state(f.body1), *state(f.body2))
                internal, F2, M2 = bushing_wrenches(f, d)
                values[f.name] = internal
                # record: each frame's body's load (one body: both), torque about its origin
                on = {f.body1: -1.0, f.body2: 1.0} if f.body1 != f.body2 else {f.body1: 0.0}
                records[f.name] = np.concatenate(
                    [
                        x
                        for b in (f.body1, f.body2)
                        for x in (on[b] * F2, on[b] * (M2 - np.cross(state(b)[1], F2)))
                    ],
                    axis=1,
                )
                for b, sign in ((f.body2, 1.0), (f.body1, -1.0)):
                    if b in uidx:
                        k = uidx[b]
                        F[:, bidx[b]] += sign * F2
                        M[:, bidx[b]] += sign * M2
                        generalized += sign * (
                            np.einsum("fik,fi->fk", J0[:, k], F2)
                            + np.einsum("fik,fi->fk", Jw[:, k], M2)
                        )
            for f in contacts:
                sb, hb = state(f.sphere_body), state(f.half_space_body)
                con = smooth_sphere_half_space_force(f, *sb, *hb)
                if not np.all(np.isfinite(con.force)):
                    k = int(np.argwhere(~np.all(np.isfinite(con.force), axis=1))[0][0])
                    raise ModelError(f"{f.opensim_class} {f.name!r}: not finite at frame {k}")
                M_h = np.cross(con.point, con.force)  # about the ground origin
                record = []
                for b, o, sign in ((f.sphere_body, sb[1], -1.0), (f.half_space_body, hb[1], 1.0)):
                    record += [sign * con.force, sign * np.cross(con.point - o, con.force)]
                    if b in uidx:
                        k = uidx[b]
                        F[:, bidx[b]] += sign * con.force
                        M[:, bidx[b]] += sign * M_h
                        generalized += sign * (
                            np.einsum("fik,fi->fk", J0[:, k], con.force)
                            + np.einsum("fik,fi->fk", Jw[:, k], M_h)
                        )
                values[f.name] = np.concatenate(record, axis=1)
                records[f.name] = values[f.name]
            for hc in hunts:
                on_body: dict[str, tuple[FloatArray, FloatArray]] = {}  # force, moment at 0
                found = [
                    (
                        i,
                        j,
                        *hunt_crossley_contact(
                            hc,
                            hc.surfaces[i],
                            hc.surfaces[j],
                            *state(hc.surfaces[i].body),
                            *state(hc.surfaces[j].body),
                        ),
                    )
                    for i, j in hc.pairs()
                ]
                keep = np.ones((nf, len(found)), dtype=bool)
                if found:
                    hs0 = hc.surfaces[found[0][0]]
                    R0, o0 = state(hs0.body)[:2]
                    keep = hunt_crossley_stop(
                        hc,
                        np.stack([x[4] for x in found], axis=1),
                        o0 + np.einsum("fij,j->fi", R0, hs0.p),
                        np.stack([x[3] for x in found], axis=1),
                    )
                for n_pair, (i, j, con, _, _) in enumerate(found):
                    hs, sph = hc.surfaces[i], hc.surfaces[j]
                    if not np.all(np.isfinite(con.force)):
                        k = int(np.argwhere(~np.all(np.isfinite(con.force), axis=1))[0][0])
                        raise ModelError(f"HuntCrossleyForce {hc.name!r}: not finite at frame {k}")
                    Fc = np.where(keep[:, n_pair, None], con.force, 0.0)
                    M_s = np.cross(con.point, Fc)
                    for b, sign in ((sph.body, 1.0), (hs.body, -1.0)):
                        F0, M0 = on_body.get(b, (np.zeros((nf, 3)), np.zeros((nf, 3))))
                        on_body[b] = (F0 + sign * Fc, M0 + sign * M_s)
                for b, (Fb, Mb) in on_body.items():
                    if b in uidx:
                        k = uidx[b]
                        F[:, bidx[b]] += Fb
                        M[:, bidx[b]] += Mb
                        generalized += np.einsum("fik,fi->fk", J0[:, k], Fb) + np.einsum(
                            "fik,fi->fk", Jw[:, k], Mb
                        )
                rec = []
                zero = np.zeros((nf, 3))
                for g in hc.surfaces:
                    Fb, Mb = on_body.get(g.body, (zero, zero))
                    rec += [Fb, Mb - np.cross(state(g.body)[1], Fb)]  # torque about the origin
                values[hc.name] = np.concatenate(rec, axis=1)
                records[hc.name] = values[hc.name]
        if not nf:
            from musclesolve.model.forces import opensim_record_labels

            records = {f.name: np.zeros((0, len(opensim_record_labels(f)))) for f in self.forces}
        return ModelForceLoads(generalized, mobility, self.body_names, F, M, values, records)
