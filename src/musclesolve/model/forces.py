"""Passive model forces (non-actuators) and the formulas OpenSim 4.6 uses for them.

``ModelForce = CoordinateLimitForce | SpringGeneralizedForce | ExpressionBasedCoordinateForce |
Ligament | BushingForce | SmoothSphereHalfSpaceForce | HuntCrossleyForce | DefaultStateMuscle |
IdleActuator``: frozen dataclasses in SI units (the reader converts OpenSim's degrees), told
apart with ``isinstance``. Each formula is a pure NumPy function over frames (time first);
:mod:`musclesolve.model.model_forces` evaluates them on a model and trial.

The last two are what muscles and actuators in a Model's ``<components>`` (outside its
ForceSet) are to OpenSim's tools: ``Model::getActuators()`` is the ForceSet's, so static
optimisation does not solve for them and JointReaction does not take their forces from its
forces file, and ``forces_to_exclude`` (``DynamicsTool::disableModelForces``) does not reach
them; they act at the state the tools realize — a muscle at its default state (its
``default_activation``; measured on Moco's 2D_gait: OpenSim's ID with its 18 muscles there
differs from the ForceSet copy's by their rigid-tendon force at activation 0.01, to 9e-9 N·m),
an actuator with its default control 0 (no controller: zero force).

Sources (opensim-core, OpenSim 4.6):

- ``Simulation/Model/CoordinateLimitForce.cpp`` (``calcLimitForce``): with K_up(q) =
  Step(0 → K_u over [q_u, q_u + Δ]) and K_lo(q) = Step(K_l → 0 over [q_l − Δ, q_l])
  (Simbody's ``Function::Step``: y₀ + (y₁ − y₀)·s(t), s(t) = t³(10 − 15t + 6t²)),

      f = −K_up·(q − q_u) + K_lo·(q_l − q) − c·(K_up/K_u + K_lo/K_l)·q̇ ;

  the file's limits and transition are in degrees and the stiffness and damping per degree for a
  rotational coordinate (``_w = SimTK_DEGREE_TO_RADIAN``);
- ``Actuators/SpringGeneralizedForce.cpp``: f = −k·(q − q₀) − c·q̇;
- ``Simulation/Model/ExpressionBasedCoordinateForce.cpp``: f = expression(q, q̇) (Lepton,
  :mod:`musclesolve.model.expression`);
- ``Simulation/Model/Ligament.cpp`` (``getTension``): T = F_pcsa·f_L(L/L₀) for L > L₀, else 0,
  applied along its GeometryPath as a muscle's tension (``GeometryPath::produceForces``);
- ``Simulation/Model/BushingForce.cpp``: Simbody's ``Force::LinearBushing`` between frame F (on
  body 1) and frame M (on body 2): the deflection dq = (θ, p) with θ the body-fixed X-Y-Z angles
  of R_FM and p = p_FM in F, its rate (θ̇ = N(θ)·ω_FM in M, ṗ = the derivative of p in F), the
  internal force f = −K∘dq − D∘dq̇, and on M the moment Nᵀ·f_θ (in M) and the force f_p (in F)
  at M's origin, their opposite on body 1
  (``TwoFrameLinker::convertInternalForceToForcesOnFrames``);
- ``Simulation/Model/SmoothSphereHalfSpaceForce.cpp`` and Simbody's
  ``SmoothSphereHalfSpaceForce.cpp`` (``calcForce``; Falisse et al. 2019, PLoS ONE
  14(10):e0224042): a ContactSphere (centre c, radius r, on one body) against a ContactHalfSpace
  (a frame H on another body; the solid is its +x side, its surface the y-z plane), see
  :func:`smooth_sphere_half_space_force`;
- ``Simulation/Model/HuntCrossleyForce.cpp`` and Simbody's ``HuntCrossleyForce.cpp``,
  ``CollisionDetectionAlgorithm.cpp`` (HalfSpaceSphere): see :func:`hunt_crossley_contact`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar, TypeAlias

import numpy as np
import numpy.typing as npt

from musclesolve.model.actuators import Actuator
from musclesolve.model.expression import Expression
from musclesolve.model.functions import Function, SimmSpline
from musclesolve.model.paths import GeometryPath, Muscle

__all__ = [
    "MODEL_FORCE_TYPES",
    "BushingForce",
    "ContactSurface",
    "CoordinateLimitForce",
    "DefaultStateMuscle",
    "ExpressionBasedCoordinateForce",
    "HuntCrossleyForce",
    "IdleActuator",
    "Ligament",
    "ModelForce",
    "SmoothSphereHalfSpaceForce",
    "SpringGeneralizedForce",
    "bushing_deflection",
    "bushing_wrenches",
    "coordinate_limit_energy",
    "coordinate_limit_force",
    "default_ligament_curve",
    "expression_force",
    "hunt_crossley_contact",
    "hunt_crossley_stop",
    "ligament_tension",
    "n_matrix_body_xyz",
    "opensim_record_labels",
    "smooth_sphere_half_space_force",
    "smooth_step",
    "spring_generalized_force",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class CoordinateLimitForce:
    """OpenSim's CoordinateLimitForce in SI: limits and ``transition`` [rad or m], stiffnesses
    [N·m/rad or N/m], ``damping`` [N·m·s/rad or N·s/m]."""

    name: str
    coordinate: str
    upper_stiffness: float
    upper_limit: float
    lower_stiffness: float
    lower_limit: float
    damping: float
    transition: float
    opensim_class: ClassVar[str] = "CoordinateLimitForce"


@dataclass(frozen=True)
class SpringGeneralizedForce:
    """f = −``stiffness``·(q − ``rest_length``) − ``viscosity``·q̇ on one coordinate (SI)."""

    name: str
    coordinate: str
    stiffness: float = 0.0
    rest_length: float = 0.0
    viscosity: float = 0.0
    opensim_class: ClassVar[str] = "SpringGeneralizedForce"


@dataclass(frozen=True)
class ExpressionBasedCoordinateForce:
    """A generalized force ``expression(q, qdot)`` [N·m or N] on one coordinate."""

    name: str
    coordinate: str
    expression: Expression
    opensim_class: ClassVar[str] = "ExpressionBasedCoordinateForce"


def default_ligament_curve() -> SimmSpline:
    """OpenSim 4.6's default ``force_length_curve`` of a Ligament (``Ligament::
    constructProperties``)."""
    return SimmSpline(
        (-5.0, 0.998, 0.999, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.601, 1.602, 5.0),
        (0.0, 0.0, 0.0, 0.0, 0.035, 0.12, 0.26, 0.55, 1.17, 2.0, 2.0, 2.0, 2.0),
    )


@dataclass(frozen=True, eq=False)
class Ligament:
    """A ligament: tension ``pcsa_force``·f_L(L/``resting_length``) [N] along its path."""

    name: str
    path: GeometryPath
    resting_length: float  # [m]
    pcsa_force: float  # [N]
    force_length_curve: Function = field(default_factory=default_ligament_curve)
    opensim_class: ClassVar[str] = "Ligament"


@dataclass(frozen=True, eq=False)
class BushingForce:
    """A linear bushing between frame 1 (``R1``, ``p1`` in ``body1``) and frame 2 (in
    ``body2``): stiffness and damping per axis, rotational [N·m/rad, N·m·s/rad] and
    translational [N/m, N·s/m]."""

    name: str
    body1: str
    R1: FloatArray
    p1: FloatArray
    body2: str
    R2: FloatArray
    p2: FloatArray
    rotational_stiffness: FloatArray
    translational_stiffness: FloatArray
    rotational_damping: FloatArray
    translational_damping: FloatArray
    #: The names of the two frames (OpenSim's record labels use them).
    frame_names: tuple[str, str] = ("frame1", "frame2")
    opensim_class: ClassVar[str] = "BushingForce"


@dataclass(frozen=True, eq=False)
class SmoothSphereHalfSpaceForce:
    """OpenSim's SmoothSphereHalfSpaceForce: a sphere (``radius`` [m], centre ``center`` [m] in
    ``sphere_body``) against a half-space (frame ``R_half_space``, ``p_half_space`` in
    ``half_space_body``; the solid is on the frame's +x side). ``stiffness`` [N/m²],
    ``dissipation`` [s/m], friction coefficients (``viscous_friction`` [s/m]),
    ``transition_velocity`` [m/s], ``constant_contact_force`` (the smoothing constant cf under
    the square roots [m², m²/s²]), ``hertz_smoothing`` [1/m] and ``hunt_crossley_smoothing``
    [s/m]; the defaults are OpenSim 4.6's (``constructProperties``)."""

    name: str
    sphere_body: str
    center: FloatArray
    radius: float
    half_space_body: str
    R_half_space: FloatArray
    p_half_space: FloatArray
    stiffness: float = 1.0
    dissipation: float = 0.0
    static_friction: float = 0.0
    dynamic_friction: float = 0.0
    viscous_friction: float = 0.0
    transition_velocity: float = 0.01
    constant_contact_force: float = 1e-5
    hertz_smoothing: float = 300.0
    hunt_crossley_smoothing: float = 50.0
    opensim_class: ClassVar[str] = "SmoothSphereHalfSpaceForce"


@dataclass(frozen=True, eq=False)
class ContactSurface:
    """One contact geometry of a HuntCrossleyForce with its material: a sphere (``radius``
    [m]) or, with ``radius`` None, a half-space (the solid on its frame's +x side); its frame
    (``R``, ``p``) in ``body``; ``stiffness`` [N/m²], ``dissipation`` [s/m], friction
    coefficients (``viscous_friction`` [s/m]) — OpenSim's ContactParameters of the geometry;
    ``frame_name``: the name of its socket frame (OpenSim's record labels use it)."""

    name: str
    body: str
    frame_name: str
    R: FloatArray
    p: FloatArray
    radius: float | None
    stiffness: float = 0.0
    dissipation: float = 0.0
    static_friction: float = 0.0
    dynamic_friction: float = 0.0
    viscous_friction: float = 0.0


@dataclass(frozen=True, eq=False)
class HuntCrossleyForce:
    """OpenSim's HuntCrossleyForce: every sphere-half-space pair of its ``surfaces`` on
    different bodies is a Hunt-Crossley contact (Simbody's ``HuntCrossleyForce`` in a
    ``GeneralContactSubsystem`` contact set); ``transition_velocity`` [m/s]."""

    name: str
    surfaces: tuple[ContactSurface, ...]
    transition_velocity: float = 0.01
    opensim_class: ClassVar[str] = "HuntCrossleyForce"

    def pairs(self) -> tuple[tuple[int, int], ...]:
        """(half-space, sphere) index pairs in contact detection order (Simbody's
        ``GeneralContactSubsystem``: i = 1…n−1, j = 0…i−1)."""
        out = []
        for i in range(1, len(self.surfaces)):
            for j in range(i):
                a, b = self.surfaces[i], self.surfaces[j]
                if a.body == b.body:
                    continue  # equal and opposite on one body: no load
                if a.radius is None and b.radius is not None:
                    out.append((i, j))
                elif b.radius is None and a.radius is not None:
                    out.append((j, i))
        return tuple(out)


@dataclass(frozen=True, eq=False)
class DefaultStateMuscle:
    """A muscle outside the ForceSet (a Model's ``<components>``): it acts in every tool at its
    default state, here a DeGrooteFregly2016Muscle with a rigid tendon
    (``ignore_tendon_compliance``) at its ``default_activation`` a₀ (its activation state's
    default value): tension along its path T = cos α·F0·(a₀·f_L·f_V + f_PE + β·ṽ) [N], α, f_L,
    f_V, f_PE and the damping β·ṽ as :func:`musclesolve.muscles.strength.rigid_tendon_state`
    computes them (``projection="true"``: the force along the tendon)."""

    name: str
    muscle: Muscle
    activation: float
    opensim_class: ClassVar[str] = "DeGrooteFregly2016Muscle"


@dataclass(frozen=True, eq=False)
class IdleActuator:
    """An actuator outside the ForceSet (a Model's ``<components>``): no tool controls it, its
    control is the default 0, its force zero; kept for OpenSim's force file column."""

    name: str
    actuator: Actuator

    @property
    def opensim_class(self) -> str:
        return type(self.actuator).__name__


ModelForce: TypeAlias = (
    CoordinateLimitForce
    | SpringGeneralizedForce
    | ExpressionBasedCoordinateForce
    | Ligament
    | BushingForce
    | SmoothSphereHalfSpaceForce
    | HuntCrossleyForce
    | DefaultStateMuscle
    | IdleActuator
)

#: The passive force types, for ``isinstance`` checks and messages.
MODEL_FORCE_TYPES = (
    CoordinateLimitForce,
    SpringGeneralizedForce,
    ExpressionBasedCoordinateForce,
    Ligament,
    BushingForce,
    SmoothSphereHalfSpaceForce,
    HuntCrossleyForce,
    DefaultStateMuscle,
    IdleActuator,
)


# ----------------------------------------------------------------------------- coordinate forces
def smooth_step(x: npt.ArrayLike, y0: float, y1: float, x0: float, x1: float) -> FloatArray:
    """Simbody's ``Function::Step``: y₀ for x ≤ x₀, y₁ for x ≥ x₁, between them
    y₀ + (y₁ − y₀)·t³(10 − 15t + 6t²) with t = (x − x₀)/(x₁ − x₀) (C² at both ends)."""
    xa = np.asarray(x, dtype=np.float64)
    if x1 == x0:
        return np.where(xa < x0, y0, y1).astype(np.float64)
    t = np.clip((xa - x0) / (x1 - x0), 0.0, 1.0)
    return np.asarray(y0 + (y1 - y0) * t**3 * (10.0 + t * (6.0 * t - 15.0)), dtype=np.float64)


def coordinate_limit_force(
    f: CoordinateLimitForce, q: npt.ArrayLike, qdot: npt.ArrayLike
) -> FloatArray:
    """The generalized force [N·m or N] of a CoordinateLimitForce (module docstring).

    A zero stiffness contributes no damping (OpenSim would divide 0 by 0 there).
    """
    qa = np.asarray(q, dtype=np.float64)
    ua = np.asarray(qdot, dtype=np.float64)
    k_up = smooth_step(qa, 0.0, f.upper_stiffness, f.upper_limit, f.upper_limit + f.transition)
    k_lo = smooth_step(qa, f.lower_stiffness, 0.0, f.lower_limit - f.transition, f.lower_limit)
    ratio = (k_up / f.upper_stiffness if f.upper_stiffness else 0.0) + (
        k_lo / f.lower_stiffness if f.lower_stiffness else 0.0
    )
    return np.asarray(
        -k_up * (qa - f.upper_limit) + k_lo * (f.lower_limit - qa) - f.damping * ratio * ua,
        dtype=np.float64,
    )


def coordinate_limit_energy(f: CoordinateLimitForce, q: npt.ArrayLike) -> FloatArray:
    """The potential energy [J] of a CoordinateLimitForce's stiffness
    (``CoordinateLimitForce::computePotentialEnergy``, its ``PotentialEnergy`` record value):
    with the penetration δ beyond the limit hit (q − q_u above the upper one, q_l − q below
    the lower one), its stiffness K and the transition Δ,

        E = K·x³·(2 − 2.5·x + (6/7)·x²)·δ²  with x = δ/Δ, for δ < Δ (∫ K·s(δ/Δ)·δ dδ),
        E = K·(−(2/14)·Δ² + ½·δ²)            for δ ≥ Δ,

    and 0 between the limits.
    """
    qa = np.asarray(q, dtype=np.float64)
    up = qa > f.upper_limit
    lo = ~up & (qa < f.lower_limit)
    K = np.where(up, f.upper_stiffness, np.where(lo, f.lower_stiffness, 0.0))
    delta = np.where(up, qa - f.upper_limit, np.where(lo, f.lower_limit - qa, 0.0))
    tr = f.transition
    x = delta / tr if tr > 0 else np.ones_like(delta)
    inside = K * x**3 * (2.0 - 2.5 * x + (6.0 / 7.0) * x * x) * delta * delta
    beyond = K * ((-2.0 / 14.0) * tr * tr + 0.5 * delta * delta)
    return np.asarray(np.where(delta >= tr, beyond, inside), dtype=np.float64)


def spring_generalized_force(
    f: SpringGeneralizedForce, q: npt.ArrayLike, qdot: npt.ArrayLike
) -> FloatArray:
    """f = −k·(q − q₀) − c·q̇ [N·m or N]."""
    qa = np.asarray(q, dtype=np.float64)
    return np.asarray(
        -f.stiffness * (qa - f.rest_length) - f.viscosity * np.asarray(qdot, dtype=np.float64),
        dtype=np.float64,
    )


def expression_force(
    f: ExpressionBasedCoordinateForce, q: npt.ArrayLike, qdot: npt.ArrayLike
) -> FloatArray:
    """The expression's value at (q, q̇) [N·m or N]."""
    return f.expression(q=q, qdot=qdot)


def ligament_tension(f: Ligament, length: npt.ArrayLike) -> FloatArray:
    """T = F_pcsa·f_L(L/L₀) where L > L₀, else 0 [N] (``Ligament::getTension``)."""
    L = np.asarray(length, dtype=np.float64)
    T = f.pcsa_force * np.asarray(f.force_length_curve.f(L / f.resting_length), dtype=np.float64)
    return np.where(L > f.resting_length, T, 0.0)


# ----------------------------------------------------------------------------- bushing
def n_matrix_body_xyz(theta: npt.ArrayLike) -> FloatArray:
    """N(θ) (…, 3, 3) with θ̇ = N·ω_M for body-fixed X-Y-Z angles θ and the angular velocity ω_M
    expressed in the rotated frame (Simbody's ``Rotation::calcNForBodyXYZInBodyFrame``)::

        N = [[ c₂/c₁, −s₂/c₁, 0],
             [ s₂,     c₂,    0],
             [−s₁c₂/c₁, s₁s₂/c₁, 1]]
    """
    th = np.asarray(theta, dtype=np.float64)
    c1, s1 = np.cos(th[..., 1]), np.sin(th[..., 1])
    c2, s2 = np.cos(th[..., 2]), np.sin(th[..., 2])
    N = np.zeros((*th.shape[:-1], 3, 3))
    N[..., 0, 0] = c2 / c1
    N[..., 0, 1] = -s2 / c1
    N[..., 1, 0] = s2
    N[..., 1, 1] = c2
    N[..., 2, 0] = -s1 * c2 / c1
    N[..., 2, 1] = s1 * s2 / c1
    N[..., 2, 2] = 1.0
    return N


def _body_xyz_angles(R: FloatArray) -> FloatArray:
    """Body-fixed X-Y-Z angles of R = Rx(a)·Ry(b)·Rz(c), (…, 3)."""
    a = np.arctan2(-R[..., 1, 2], R[..., 2, 2])
    b = np.arctan2(R[..., 0, 2], np.hypot(R[..., 0, 0], R[..., 0, 1]))
    c = np.arctan2(-R[..., 0, 1], R[..., 0, 0])
    return np.stack([a, b, c], axis=-1)


@dataclass(frozen=True)
class BushingDeflection:
    """A bushing's deflection per frame: θ (n_frames, 3) [rad], p (n_frames, 3) [m], their rates
    θ̇ [rad/s] and ṗ [m/s], and the frames' poses in ground (R_GF, p_GF, R_GM, p_GM)."""

    theta: FloatArray
    p: FloatArray
    theta_dot: FloatArray
    p_dot: FloatArray
    R_GF: FloatArray
    p_GF: FloatArray
    R_GM: FloatArray
    p_GM: FloatArray


def bushing_deflection(
    f: BushingForce,
    R_b1: FloatArray,
    o_b1: FloatArray,
    w_b1: FloatArray,
    v_b1: FloatArray,
    R_b2: FloatArray,
    o_b2: FloatArray,
    w_b2: FloatArray,
    v_b2: FloatArray,
) -> BushingDeflection:
    """The deflection of frame M (on body 2) from frame F (on body 1) and its rate.

    Parameters
    ----------
    R_b1, o_b1, w_b1, v_b1
        Body 1's rotation (n_frames, 3, 3), origin (n_frames, 3) [m], angular velocity [rad/s]
        and origin velocity [m/s], in ground; the same for body 2.
    """
    R_GF = R_b1 @ f.R1
    p_GF = o_b1 + np.einsum("fij,j->fi", R_b1, f.p1)
    R_GM = R_b2 @ f.R2
    p_GM = o_b2 + np.einsum("fij,j->fi", R_b2, f.p2)
    R_FM = np.einsum("fji,fjk->fik", R_GF, R_GM)
    p_FM_G = p_GM - p_GF
    theta = _body_xyz_angles(R_FM)
    p = np.einsum("fji,fj->fi", R_GF, p_FM_G)
    v_F = v_b1 + np.cross(w_b1, p_GF - o_b1)
    v_M = v_b2 + np.cross(w_b2, p_GM - o_b2)
    w_FM_M = np.einsum("fji,fj->fi", R_GM, w_b2 - w_b1)
    theta_dot = np.einsum("fij,fj->fi", n_matrix_body_xyz(theta), w_FM_M)
    p_dot = np.einsum("fji,fj->fi", R_GF, v_M - v_F - np.cross(w_b1, p_FM_G))
    return BushingDeflection(theta, p, theta_dot, p_dot, R_GF, p_GF, R_GM, p_GM)


def bushing_wrenches(
    f: BushingForce, d: BushingDeflection
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The bushing's internal force and its loads on the two bodies.

    Returns
    -------
    internal
        (n_frames, 6): f = −K∘dq − D∘dq̇ (θ part [N·m], p part [N]; OpenSim's record values).
    force_on_2, moment_on_2
        (n_frames, 3) the force on body 2 [N] and its moment about the ground origin [N·m], in
        ground; body 1 gets the opposite of both.
    """
    f_rot = -f.rotational_stiffness * d.theta - f.rotational_damping * d.theta_dot
    f_tr = -f.translational_stiffness * d.p - f.translational_damping * d.p_dot
    N = n_matrix_body_xyz(d.theta)
    m_M = np.einsum("fji,fj->fi", N, f_rot)  # Nᵀ·f_θ, in M
    m_G = np.einsum("fij,fj->fi", d.R_GM, m_M)
    F_G = np.einsum("fij,fj->fi", d.R_GF, f_tr)
    return np.concatenate([f_rot, f_tr], axis=1), F_G, np.cross(d.p_GM, F_G) + m_G


# ----------------------------------------------------------------------------- contact
@dataclass(frozen=True)
class SphereContact:
    """A SmoothSphereHalfSpaceForce per frame: ``indentation`` δ (n_frames,) [m], the
    ``normal`` n (n_frames, 3) (the half-space's x axis, from the sphere into the solid), the
    contact ``point`` P (n_frames, 3) [m] and the ``force`` on the half-space's body at P
    (n_frames, 3) [N], all in ground; the sphere's body gets −force at P."""

    indentation: FloatArray
    normal: FloatArray
    point: FloatArray
    force: FloatArray


def smooth_sphere_half_space_force(
    f: SmoothSphereHalfSpaceForce,
    R_s: FloatArray,
    o_s: FloatArray,
    w_s: FloatArray,
    v_s: FloatArray,
    R_h: FloatArray,
    o_h: FloatArray,
    w_h: FloatArray,
    v_h: FloatArray,
) -> SphereContact:
    """Simbody's ``SmoothSphereHalfSpaceForceImpl::calcForce``, over frames.

    With the sphere's centre c and the half-space's frame H (origin p_H, axes x_H) in ground:

    - indentation δ = (c − p_H)·x_H + r, normal n = x_H;
    - contact point P = c + r·n − δ/2·n (midway between the surfaces), slip velocity
      v = v_sphere(P) − v_half_space(P), v_n = v·n, v_t = v − v_n·n;
    - Hertz: k = ½·E^(2/3), f_H = (4/3)·k·√(r·k)·(√(δ² + cf))^(3/2)·(½ + ½·tanh(b_d·δ));
    - Hunt-Crossley: f = f_H·(1 + (3/2)·c_d·v_n)·(½ + ½·tanh(b_v·(v_n + 2/(3·c_d))));
    - friction: v_s = √(|v_t|² + cf), v_r = v_s/v_trans,
      f_f = f·(min(v_r, 1)·(μ_d + 2(μ_s − μ_d)/(1 + v_r²)) + μ_v·v_s);
    - the force on the half-space F = f·n + f_f·v_t/v_s at P, on the sphere −F at P.

    Parameters
    ----------
    R_s, o_s, w_s, v_s
        The sphere's body: rotation (n_frames, 3, 3), origin [m], angular velocity [rad/s] and
        origin velocity [m/s], in ground; ``R_h`` … ``v_h`` the same for the half-space's body.
    """
    c = o_s + np.einsum("fij,j->fi", R_s, f.center)
    x_H = np.einsum("fij,j->fi", R_h, f.R_half_space[:, 0])
    p_H = o_h + np.einsum("fij,j->fi", R_h, f.p_half_space)
    r = f.radius
    delta = np.einsum("fi,fi->f", c - p_H, x_H) + r
    P = c + (r - 0.5 * delta)[:, None] * x_H
    v = v_s + np.cross(w_s, P - o_s) - v_h - np.cross(w_h, P - o_h)
    vn = np.einsum("fi,fi->f", v, x_H)
    vt = v - vn[:, None] * x_H
    cf = f.constant_contact_force
    k = 0.5 * f.stiffness ** (2.0 / 3.0)
    fh_pos = (4.0 / 3.0) * k * np.sqrt(r * k) * np.sqrt(delta * delta + cf) ** 1.5
    fh = fh_pos * (0.5 + 0.5 * np.tanh(f.hertz_smoothing * delta))
    cd = f.dissipation
    # Simbody divides by c_d: tanh(b_v·∞) = 1 when c_d = 0
    shift = 2.0 / (3.0 * cd) if cd != 0.0 else np.inf
    fhc = (
        fh * (1.0 + 1.5 * cd * vn) * (0.5 + 0.5 * np.tanh(f.hunt_crossley_smoothing * (vn + shift)))
    )
    vslip = np.sqrt(np.einsum("fi,fi->f", vt, vt) + cf)
    vrel = vslip / f.transition_velocity
    mu_s, mu_d = f.static_friction, f.dynamic_friction
    ff = fhc * (
        np.minimum(vrel, 1.0) * (mu_d + 2.0 * (mu_s - mu_d) / (1.0 + vrel * vrel))
        + f.viscous_friction * vslip
    )
    F = fhc[:, None] * x_H + (ff / vslip)[:, None] * vt
    return SphereContact(delta, x_H, P, F)


def hunt_crossley_contact(
    f: HuntCrossleyForce,
    hs: ContactSurface,
    sph: ContactSurface,
    R_h: FloatArray,
    o_h: FloatArray,
    w_h: FloatArray,
    v_h: FloatArray,
    R_s: FloatArray,
    o_s: FloatArray,
    w_s: FloatArray,
    v_s: FloatArray,
) -> tuple[SphereContact, FloatArray, FloatArray]:
    """One sphere-half-space contact of a HuntCrossleyForce, over frames (Simbody's
    ``CollisionDetectionAlgorithm::HalfSpaceSphere`` and ``HuntCrossleyForceImpl::calcForce``).

    With the half-space's frame H (origin p_H, x axis x_H; the solid is x > 0) and the
    sphere's centre c in ground, and each surface's k_i = E_i^(2/3):

    - depth δ = r + (c − p_H)·x_H (contact where δ > 0), normal n = −x_H (out of the solid),
      point P = the point δ/2 inside the solid below c, moved by δ·(½ − s₁)·n with
      s₁ = k_sphere/(k_hs + k_sphere);
    - f_H = (4/3)·k·δ·√(r·k·δ) with k = k_hs·s₁; v = v_hs(P) − v_sphere(P), v_n = v·n,
      v_t = v − v_n·n; f = f_H·(1 + (3/2)·c·v_n) with c = c_hs·s₁ + c_sphere·(1 − s₁);
      the normal force f·n where f > 0;
    - friction (|v_t| > 0): μ of the two surfaces combined as 2μ₁μ₂/(μ₁ + μ₂) (0 when both are
      0), v_r = |v_t|/v_trans, f_f = f·(min(v_r, 1)·(μ_d + 2(μ_s − μ_d)/(1 + v_r²)) + μ_v·|v_t|)
      along v_t/|v_t|;
    - the sphere's body gets F = f·n + friction at P, the half-space's body −F.

    Returns the :class:`SphereContact` with ``force`` = F on the *sphere's* body (zero where
    δ ≤ 0 or f ≤ 0) and ``normal`` = n; f per frame (+∞ where δ ≤ 0: no contact); the
    sphere's centre c (for the contact order, :func:`hunt_crossley_stop`).
    """
    assert sph.radius is not None
    r = sph.radius
    R1 = R_h @ hs.R
    p1 = o_h + np.einsum("fij,j->fi", R_h, hs.p)
    c = o_s + np.einsum("fij,j->fi", R_s, sph.p)
    loc = np.einsum("fji,fj->fi", R1, c - p1)
    depth = r + loc[:, 0]
    n = -R1[:, :, 0]
    local = np.stack([depth / 2, loc[:, 1], loc[:, 2]], axis=1)
    k1, k2 = hs.stiffness ** (2.0 / 3.0), sph.stiffness ** (2.0 / 3.0)
    s1 = k2 / (k1 + k2)
    P = p1 + np.einsum("fij,fj->fi", R1, local) + (depth * (0.5 - s1))[:, None] * n
    k = k1 * s1
    cd = hs.dissipation * s1 + sph.dissipation * (1.0 - s1)
    on = depth > 0
    d = np.where(on, depth, 0.0)
    fH = (4.0 / 3.0) * k * d * np.sqrt(r * k * d)
    v = v_h + np.cross(w_h, P - o_h) - v_s - np.cross(w_s, P - o_s)
    vn = np.einsum("fi,fi->f", v, n)
    vt = v - vn[:, None] * n
    fn = fH * (1.0 + 1.5 * cd * vn)
    force = np.where(fn > 0, fn, 0.0)[:, None] * n

    def mix(a: float, b: float) -> float:
        return 2.0 * a * b / (a + b) if (a != 0.0 or b != 0.0) else 0.0

    us = mix(hs.static_friction, sph.static_friction)
    ud = mix(hs.dynamic_friction, sph.dynamic_friction)
    uv = mix(hs.viscous_friction, sph.viscous_friction)
    vslip = np.sqrt(np.einsum("fi,fi->f", vt, vt))
    slip = on & (vslip != 0.0)
    vs = np.where(slip, vslip, 1.0)
    vrel = vs / f.transition_velocity
    ff = fn * (np.minimum(vrel, 1.0) * (ud + 2.0 * (us - ud) / (1.0 + vrel * vrel)) + uv * vs)
    force = force + np.where(slip, ff / vs, 0.0)[:, None] * vt
    # Simbody 3.9 (HuntCrossleyForceImpl::calcForce) stops at a contact whose f <= 0:
    # no force from it (nor from the force's later contacts, see hunt_crossley_loads)
    force = np.where((on & (fn > 0))[:, None], force, 0.0)
    return SphereContact(depth, n, P, force), np.where(on, fn, np.inf), c


def hunt_crossley_stop(
    f: HuntCrossleyForce, centers: FloatArray, hs_center: FloatArray, normal_forces: FloatArray
) -> npt.NDArray[np.bool_]:
    """Which of a HuntCrossleyForce's contacts (n_frames, n_pairs) Simbody 3.9 applies.

    ``HuntCrossleyForceImpl::calcForce`` *returns* at the first contact whose normal force
    f ≤ 0 (``if (f <= 0) return;``), so that contact and every later one of the force give
    nothing. The order is ``GeneralContactSubsystem``'s sweep and prune: the half-space first
    (its bounding sphere is infinite), then the spheres by c[axis] − r, with the axis along
    which the bounding-sphere centres (the half-space's frame origin among them) vary most
    (Σ|c − mean|; x unless y is larger, z if larger still).

    Parameters
    ----------
    centers
        (n_frames, n_pairs, 3) the spheres' centres in ground [m], in ``f.pairs()`` order.
    hs_center
        (n_frames, 3) the half-space's frame origin in ground [m].
    normal_forces
        (n_frames, n_pairs) f of each contact (+∞ where there is none).
    """
    radii = np.array([f.surfaces[j].radius for _, j in f.pairs()], dtype=np.float64)
    allc = np.concatenate([hs_center[:, None], centers], axis=1)
    var = np.abs(allc - allc.mean(axis=1, keepdims=True)).sum(axis=1)  # (n_frames, 3)
    axis = np.where(var[:, 0] > var[:, 1], 0, 1)
    axis = np.where(var[:, 2] > var[np.arange(len(var)), axis], 2, axis)
    start = np.take_along_axis(centers, axis[:, None, None], axis=2)[:, :, 0] - radii
    order = np.argsort(start, axis=1, kind="stable")
    stopped = np.cumsum(np.take_along_axis(normal_forces, order, axis=1) <= 0, axis=1) > 0
    keep = np.empty_like(stopped)
    np.put_along_axis(keep, order, ~stopped, axis=1)
    return keep


def opensim_record_labels(f: ModelForce) -> tuple[str, ...]:
    """The columns OpenSim 4.6 writes for a force in a force report (``getRecordLabels``; e.g.
    the forces file of its static optimisation): CoordinateLimitForce ``<name>`` and
    ``PotentialEnergy``, SpringGeneralizedForce ``<name>_Force``, ExpressionBasedCoordinateForce,
    Ligament, a muscle and an actuator ``<name>`` (its force), BushingForce
    ``<name>.<frame>.force.X`` … ``.torque.Z`` for each of its two frames
    (``TwoFrameLinker::getRecordLabels``), SmoothSphereHalfSpaceForce
    ``<name>.Sphere.force.X`` … ``<name>.HalfSpace.torque.Z``, HuntCrossleyForce
    ``<name>.<frame>.force.X`` … ``.torque.Z`` for the frame of each of its geometries."""
    if isinstance(f, CoordinateLimitForce):
        return (f.name, "PotentialEnergy")
    if isinstance(f, SpringGeneralizedForce):
        return (f"{f.name}_Force",)
    if isinstance(f, SmoothSphereHalfSpaceForce):
        return _wrench_labels(f.name, ("Sphere", "HalfSpace"))
    if isinstance(f, HuntCrossleyForce):
        return _wrench_labels(f.name, [g.frame_name for g in f.surfaces])
    if isinstance(f, BushingForce):
        return _wrench_labels(f.name, f.frame_names)
    return (f.name,)


def _wrench_labels(name: str, parts: Sequence[str]) -> tuple[str, ...]:
    """``<name>.<part>.force.X`` … ``<name>.<part>.torque.Z`` for each part, in order."""
    return tuple(
        f"{name}.{part}.{kind}.{ax}"
        for part in parts
        for kind in ("force", "torque")
        for ax in "XYZ"
    )
