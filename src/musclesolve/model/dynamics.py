"""Generalized inverse dynamics of a model: τ = M(q)·q̈ + C(q, q̇) − G(q) − Σ Jᵀ·F_ext.

Kane's method (the principle of virtual power), exactly equivalent to recursive Newton–Euler: with
each body's centre of mass c_b(q), angular velocity ω_b = J_ω,b(q)·u and the partial velocities
J_c,b = ∂c_b/∂q, J_ω,b = ∂ω_b/∂u,

    τ = Σ_b J_c,bᵀ · m_b (a_c,b − g) + J_ω,bᵀ · (I_b·α_b + ω_b × I_b·ω_b)
        − Σ_loads (J_P,kᵀ · F_k + J_ω,bkᵀ · T_k)

where a_c = J_c·u̇ + (∂(J_c·u)/∂q)·u, α = J_ω·u̇ + (∂(J_ω·u)/∂q)·u, I_b the inertia about the
COM rotated to ground, g the model's gravity, F_k a force applied at the point P_k fixed in its
body (J_P its Jacobian) and T_k a free torque. The result is the set of generalized forces that
the coordinates' actuators must supply — OpenSim's
``SimbodyMatterSubsystem::calcResidualForceIgnoringConstraints`` as its InverseDynamicsSolver
uses it: constraints (couplers, locks) are ignored, every coordinate (dependent ones included)
has its own q, u = q̇ and u̇ and gets its own generalized force. u = q̇ holds for the joints the
model reader supports (CustomJoint and the joints it maps to a SpatialTransform).

The whole computation is one CasADi function built once per model (and per set of load
frames), evaluated for all frames with ``Function.map``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError, ModelError

__all__ = ["BodyLoad", "InverseDynamics", "generalized_force_labels", "tree_order"]

FloatArray = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class BodyLoad:
    """An external load on one body, sampled at every frame.

    Attributes
    ----------
    body
        Body the load acts on.
    force
        (n_frames, 3) force [N] expressed in ``force_frame`` (None: no force).
    point
        (n_frames, 3) application point [m] expressed in ``point_frame`` (None: the body origin).
    torque
        (n_frames, 3) free torque [N·m] expressed in ``force_frame`` (None: no torque).
    force_frame, point_frame
        "ground" (the model's ground name) or a body name.
    name
        For messages.
    """

    body: str
    force: FloatArray | None = None
    point: FloatArray | None = None
    torque: FloatArray | None = None
    force_frame: str = "ground"
    point_frame: str = "ground"
    name: str = ""


def tree_order(model: Any) -> tuple[str, ...]:
    """Coordinate names in multibody-tree order (joints parent-first, each joint's coordinates).

    This is the order of OpenSim's ``getCoordinatesInMultibodyTreeOrder`` and of the columns of
    its inverse dynamics output for the models the reader produces (joints sorted level by
    level, as OpenSim 4's multibody graph).
    """
    out: list[str] = []
    for j in model.joints:
        for c in j.coordinates:
            if c not in out:
                out.append(c)
    for c in model.coordinate_names:  # coordinates of no joint (should not happen)
        if c not in out:
            out.append(c)
    return tuple(out)


def generalized_force_labels(model: Any) -> tuple[str, ...]:
    """OpenSim's column names: ``<coord>_moment`` for Rotational coordinates, else ``_force``."""
    types = {c.name: c.motion_type for c in model.coordinates}
    return tuple(
        f"{c}_moment" if types[c] == "rotational" else f"{c}_force" for c in tree_order(model)
    )


def _skew_vee(W: Any) -> Any:
    """ω from [ω]× (antisymmetric part, exact for a true skew matrix)."""
    return ca.vertcat(
        0.5 * (W[2, 1] - W[1, 2]), 0.5 * (W[0, 2] - W[2, 0]), 0.5 * (W[1, 0] - W[0, 1])
    )


class InverseDynamics:
    """Generalized inverse dynamics of a model, vectorized over frames.

    Parameters
    ----------
    model
        A :class:`musclesolve.model.Model` (from :func:`musclesolve.io.osim.read_osim`).
    kinematics
        Its :class:`musclesolve.model.skeleton.Kinematics` (built if not given).

    Notes
    -----
    ``q``, ``u``, ``udot`` are (n_frames, n_coords) in ``model.coordinate_names`` order; the
    result is in the same order (see :func:`tree_order` for OpenSim's column order).
    """

    _UNSUPPORTED = (
        "BallJoint",
        "FreeJoint",
        "EllipsoidJoint",
        "GimbalJoint",
        "ScapulothoracicJoint",
    )

    def __init__(self, model: Any, kinematics: Any | None = None) -> None:
        from musclesolve.model.skeleton import Kinematics

        for j in model.joints:
            if j.type in self._UNSUPPORTED:
                raise ModelError(
                    f"joint {j.name!r} ({j.type}): its generalized speeds are not the coordinate "
                    "derivatives in Simbody; supported: CustomJoint, PinJoint, SliderJoint, "
                    "UniversalJoint, PlanarJoint, WeldJoint"
                )
        self.model = model
        self.kin = kinematics if kinematics is not None else Kinematics(model)
        self.n = len(model.coordinates)
        self.coordinate_names: tuple[str, ...] = tuple(model.coordinate_names)
        self.ground = model.ground_name
        self.body_names = tuple(model.body_names)
        self._q = ca.SX.sym("q", self.n)
        self._u = ca.SX.sym("u", self.n)
        self._a = ca.SX.sym("udot", self.n)
        self._tr = self.kin.symbolic(self._q)
        self._omega: dict[str, tuple[Any, Any, Any]] = {}
        self._tau_inertial = self._build_inertial()
        self._cache: dict[tuple[Any, ...], ca.Function] = {}

    # -------------------------------------------------------------------- building
    def _angular(self, body: str) -> tuple[Any, Any, Any]:
        """(ω, J_ω, α) of a body in ground as SX."""
        if body not in self._omega:
            q, u, a = self._q, self._u, self._a
            R = self._tr[body][0]
            Rdot = ca.reshape(ca.jtimes(ca.reshape(R, 9, 1), q, u), 3, 3)
            w = _skew_vee(ca.mtimes(Rdot, R.T))
            Jw = ca.jacobian(w, u)
            alpha = ca.mtimes(Jw, a) + ca.jtimes(w, q, u)
            self._omega[body] = (w, Jw, alpha)
        return self._omega[body]

    def _build_inertial(self) -> Any:
        q, u, a = self._q, self._u, self._a
        g = ca.DM(np.asarray(self.model.gravity, dtype=np.float64).reshape(3, 1))
        tau = ca.SX.zeros(self.n, 1)
        for b in self.model.bodies:
            if b.name == self.ground or b.name not in self._tr:
                continue
            m = float(b.mass)
            I_loc = np.asarray(b.inertia, dtype=np.float64)
            if m == 0.0 and not np.any(I_loc):
                continue
            R, p = self._tr[b.name]
            c = p + ca.mtimes(R, ca.DM(np.asarray(b.mass_center, dtype=np.float64)))
            Jc = ca.jacobian(c, q)
            vc = ca.mtimes(Jc, u)
            ac = ca.mtimes(Jc, a) + ca.jtimes(vc, q, u)
            F = m * (ac - g)
            w, Jw, alpha = self._angular(b.name)
            Ig = ca.mtimes(ca.mtimes(R, ca.DM(I_loc)), R.T)
            M = ca.mtimes(Ig, alpha) + ca.cross(w, ca.mtimes(Ig, w))
            tau = tau + ca.mtimes(Jc.T, F) + ca.mtimes(Jw.T, M)
        return tau

    def _frame(self, name: str, what: str) -> tuple[Any, Any]:
        if name == self.ground:
            return ca.DM.eye(3), ca.DM.zeros(3, 1)
        if name not in self._tr:
            raise InputError(
                f"{what}: {name!r} is not a body of model {self.model.name!r}; bodies are: "
                f"{', '.join(self.body_names)} (or {self.ground!r})"
            )
        return self._tr[name]

    def _function(self, key: tuple[tuple[str, str, str, bool, bool, bool], ...]) -> ca.Function:
        if key in self._cache:
            return self._cache[key]
        q = self._q
        tau = self._tau_inertial
        extra = []
        for k, (body, fframe, pframe, has_f, has_p, has_t) in enumerate(key):
            what = f"external load {k} on {body!r}"
            if body == self.ground:
                extra += [ca.SX.sym(f"F{k}", 3), ca.SX.sym(f"P{k}", 3), ca.SX.sym(f"T{k}", 3)]
                continue  # a load on the ground does nothing
            Rb, pb = self._frame(body, what)
            Rf, _ = self._frame(fframe, what)
            Fin, Pin, Tin = ca.SX.sym(f"F{k}", 3), ca.SX.sym(f"P{k}", 3), ca.SX.sym(f"T{k}", 3)
            extra += [Fin, Pin, Tin]
            if has_f:
                F = ca.mtimes(Rf, Fin)
                if has_p:
                    Rp, pp = self._frame(pframe, what)
                    r_val = ca.mtimes(Rb.T, pp + ca.mtimes(Rp, Pin) - pb)  # in the body frame
                else:
                    r_val = ca.SX.zeros(3, 1)
                r = ca.SX.sym(f"r{k}", 3)
                JP = ca.jacobian(pb + ca.mtimes(Rb, r), q)  # point fixed in the body
                tau = tau - ca.substitute(ca.mtimes(JP.T, F), r, r_val)
            if has_t:
                _, Jw, _ = self._angular(body)
                tau = tau - ca.mtimes(Jw.T, ca.mtimes(Rf, Tin))
        fn = ca.Function("inverse_dynamics", [self._q, self._u, self._a, *extra], [tau])
        self._cache[key] = fn
        return fn

    # -------------------------------------------------------------------- evaluation
    def _check(self, x: npt.ArrayLike, name: str) -> FloatArray:
        a = np.asarray(x, dtype=np.float64)
        if a.ndim == 1:
            a = a[None, :]
        if a.ndim != 2 or a.shape[1] != self.n:
            raise InputError(
                f"{name} must have shape (n_frames, {self.n}) with columns "
                f"{list(self.coordinate_names)}; got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            i, j = np.argwhere(~np.isfinite(a))[0]
            raise InputError(
                f"{name}: non-finite value at frame {i}, coordinate {self.coordinate_names[j]!r}"
            )
        return a

    def generalized_forces(
        self,
        q: npt.ArrayLike,
        u: npt.ArrayLike,
        udot: npt.ArrayLike,
        loads: Sequence[BodyLoad] = (),
    ) -> FloatArray:
        """Generalized forces τ for every frame.

        Parameters
        ----------
        q, u, udot
            (n_frames, n_coords) coordinates [rad, m], speeds [/s] and accelerations [/s²].
        loads
            External loads (:class:`BodyLoad`), each with (n_frames, 3) arrays.

        Returns
        -------
        (n_frames, n_coords) generalized forces [N·m for rotations, N for translations], in
        ``model.coordinate_names`` order.
        """
        qa, ua, aa = self._check(q, "q"), self._check(u, "u"), self._check(udot, "udot")
        nf = qa.shape[0]
        if ua.shape[0] != nf or aa.shape[0] != nf:
            raise InputError(f"q, u, udot have {nf}, {ua.shape[0]}, {aa.shape[0]} frames")
        key = []
        args: list[FloatArray] = [qa.T, ua.T, aa.T]
        zeros = np.zeros((3, nf))
        for ld in loads:
            arrs = []
            for nm, v in (("force", ld.force), ("point", ld.point), ("torque", ld.torque)):
                if v is None:
                    arrs.append(zeros)
                    continue
                va = np.asarray(v, dtype=np.float64)
                if va.shape != (nf, 3):
                    raise InputError(
                        f"external load {ld.name or ld.body!r}: {nm} has shape {va.shape}, "
                        f"expected ({nf}, 3)"
                    )
                if not np.all(np.isfinite(va)):
                    i = int(np.argwhere(~np.isfinite(va))[0][0])
                    raise InputError(
                        f"external load {ld.name or ld.body!r}: non-finite {nm} at frame {i}"
                    )
                arrs.append(va.T)
            key.append(
                (
                    ld.body,
                    ld.force_frame,
                    ld.point_frame,
                    ld.force is not None,
                    ld.point is not None,
                    ld.torque is not None,
                )
            )
            args += arrs
        fn = self._function(tuple(key))
        out = fn.map(nf)(*args) if nf else ca.DM.zeros(self.n, 0)
        return np.ascontiguousarray(np.asarray(out, dtype=np.float64).T)
