"""Passive model forces (musclesolve.model.forces, .expression, .model_forces): each formula on
closed forms, the Lepton grammar, and the generalized forces against virtual work."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from musclesolve.errors import ModelError
from musclesolve.model.expression import parse_expression
from musclesolve.model.forces import (
    BushingForce,
    ContactSurface,
    CoordinateLimitForce,
    HuntCrossleyForce,
    Ligament,
    SmoothSphereHalfSpaceForce,
    SpringGeneralizedForce,
    bushing_deflection,
    bushing_wrenches,
    coordinate_limit_energy,
    coordinate_limit_force,
    hunt_crossley_contact,
    hunt_crossley_stop,
    ligament_tension,
    n_matrix_body_xyz,
    opensim_record_labels,
    smooth_sphere_half_space_force,
    smooth_step,
    spring_generalized_force,
)
from musclesolve.model.paths import GeometryPath, PathPoint
from musclesolve.model.skeleton import body_fixed_xyz


# ----------------------------------------------------------------------------- step and CLF
def test_smooth_step_ends_middle_and_flat_ends():
    """Simbody's Step: y0 and y1 outside, the mean at the middle, zero slope at both ends
    (t³(10 − 15t + 6t²) has s′(0) = s′(1) = 0)."""
    x = np.array([-1.0, 0.0, 0.5, 1.0, 2.0])
    np.testing.assert_array_equal(smooth_step(x, 2.0, 6.0, 0.0, 1.0), [2, 2, 4, 6, 6])
    h = 1e-6
    for x0 in (0.0, 1.0):
        d = (smooth_step(x0 + h, 2.0, 6.0, 0.0, 1.0) - smooth_step(x0 - h, 2.0, 6.0, 0.0, 1.0)) / 2
        assert abs(d) <= 1e-12  # O(h²)·slope, slope 0 at the ends
    # the quintic itself at t = 0.25: 0.25³·(10 − 3.75 + 0.375)
    assert smooth_step(0.25, 0.0, 1.0, 0.0, 1.0) == pytest.approx(0.25**3 * 6.625, rel=1e-15)


CLF = CoordinateLimitForce(
    "lim",
    "knee",
    upper_stiffness=100.0,
    upper_limit=1.5,
    lower_stiffness=50.0,
    lower_limit=0.2,
    damping=2.0,
    transition=0.1,
)


def test_coordinate_limit_force_closed_forms():
    """CoordinateLimitForce::calcLimitForce: past the transition the full stiffness and
    damping, inside the range nothing, in the transition the quintic-weighted stiffness."""
    q = np.array([2.0, 0.1 - 0.05, 1.0, 1.55])
    u = np.array([3.0, -1.0, 5.0, 0.0])
    f = coordinate_limit_force(CLF, q, u)
    assert f[0] == pytest.approx(-100.0 * (2.0 - 1.5) - 2.0 * 3.0, rel=1e-15)
    assert f[1] == pytest.approx(50.0 * (0.2 - 0.05) - 2.0 * (-1.0), rel=1e-15)
    assert f[2] == 0.0
    k = 100.0 * 0.5**3 * (10 - 7.5 + 1.5)  # the middle of the upper transition
    assert f[3] == pytest.approx(-k * 0.05, rel=1e-14)


def test_spring_generalized_force():
    f = SpringGeneralizedForce("s", "hip", stiffness=30.0, rest_length=0.3, viscosity=0.8)
    np.testing.assert_allclose(
        spring_generalized_force(f, [0.3, 1.0], [0.0, -2.0]), [0.0, -21.0 + 1.6], rtol=1e-15
    )


def test_ligament_tension_on_the_default_curve():
    """Ligament::getTension: zero while slack, pcsa_force·f(L/L0) when taut; the default curve
    passes through its knots (1.1 → 0.035, 1.6 → 2)."""
    lig = Ligament("l", GeometryPath((PathPoint("a", "x", np.zeros(3)),)), 0.2, 1000.0)
    T = ligament_tension(lig, [0.1, 0.2, 0.22, 0.32, 0.3202])  # knots 1.1, 1.6, 1.601
    np.testing.assert_allclose(T, [0.0, 0.0, 35.0, 2000.0, 2000.0], rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------- expressions
@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("-q^2", lambda q, u: -(q**2)),  # Lepton: negation binds looser than ^
        ("2^3^2", lambda q, u: 512.0 + 0 * q),  # ^ is right-associative
        ("q^-2*3", lambda q, u: q**-2 * 3),
        ("-12*(q-0.05) - 0.4*qdot", lambda q, u: -12 * (q - 0.05) - 0.4 * u),
        ("2e-1*abs(qdot)*qdot/10", lambda q, u: 0.2 * abs(u) * u / 10),
        ("max(0, q-0.2)^2*50 + min(q, qdot)", lambda q, u: max(0, q - 0.2) ** 2 * 50 + min(q, u)),
        ("3*sin(2*q)*exp(-q^2)", lambda q, u: 3 * math.sin(2 * q) * math.exp(-(q**2))),
        (
            "atan2(q, qdot) + sqrt(square(q)) + cube(q) + recip(qdot)",
            lambda q, u: math.atan2(q, u) + abs(q) + q**3 + 1 / u,
        ),
        (
            "step(q-0.3)*10 + delta(qdot-2) + select(q-0.3, 1, 2)",
            lambda q, u: (10 if q >= 0.3 else 0) + (1 if u == 2 else 0) + (1 if q != 0.3 else 2),
        ),
        (
            "erf(q) + erfc(qdot) + tanh(q) + cosh(q) + sinh(q) + log(qdot) + floor(qdot) + ceil(q)",
            lambda q, u: (
                math.erf(q)
                + math.erfc(u)
                + math.tanh(q)
                + math.cosh(q)
                + math.sinh(q)
                + math.log(u)
                + math.floor(u)
                + math.ceil(q)
            ),
        ),
        (
            "sec(q)+csc(q)+cot(q)+tan(q)+asin(q)+acos(q)+atan(q)",
            lambda q, u: (
                1 / math.cos(q)
                + 1 / math.sin(q)
                + 1 / math.tan(q)
                + math.tan(q)
                + math.asin(q)
                + math.acos(q)
                + math.atan(q)
            ),
        ),
    ],
)
def test_expression_grammar(text, expect):
    """Lepton's grammar and functions, against Python's math on several (q, q̇) pairs."""
    e = parse_expression(text, variables=("q", "qdot"))
    q = np.array([0.3, 0.7, 0.45])
    u = np.array([2.0, 1.5, 3.25])
    np.testing.assert_allclose(
        e(q=q, qdot=u), [expect(a, b) for a, b in zip(q, u, strict=True)], rtol=1e-14
    )


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("q +* 2", r"unexpected '\*'"),
        ("foo(q)", "unknown function 'foo'"),
        ("max(q)", r"max\(\) takes 2 argument"),
        ("q + x", r"unknown variable\(s\) x"),
        ("(q + 1", r"expected '\)'"),
        ("q $ 2", r"unexpected character '\$'"),
        ("__import__('os')", "unexpected character"),
        ("__import__(q)", "unknown function '__import__'"),
        ("   ", "empty"),
    ],
)
def test_expression_errors_are_model_errors(text, match):
    with pytest.raises(ModelError, match=match):
        parse_expression(text, variables=("q", "qdot"))


# ----------------------------------------------------------------------------- bushing
def test_n_matrix_maps_angular_velocity_to_angle_rates():
    """θ̇ = N(θ)·ω_M with ω_M from Ṙ (finite differences of R(θ(t)), central, h = 1e-6)."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        th = rng.uniform(-1.0, 1.0, 3)
        thd = rng.uniform(-2.0, 2.0, 3)
        h = 1e-6
        Rd = (body_fixed_xyz(th + h * thd) - body_fixed_xyz(th - h * thd)) / (2 * h)
        W = body_fixed_xyz(th).T @ Rd  # [ω_M]×
        w = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(n_matrix_body_xyz(th) @ w, thd, rtol=1e-8, atol=1e-8)


def _bushing() -> BushingForce:
    return BushingForce(
        "b",
        "one",
        body_fixed_xyz([0.1, -0.2, 0.3]),
        np.array([0.01, -0.02, 0.03]),
        "two",
        body_fixed_xyz([-0.3, 0.1, 0.2]),
        np.array([-0.02, 0.01, 0.04]),
        rotational_stiffness=np.array([15.0, 10.0, 20.0]),
        translational_stiffness=np.array([3000.0, 2000.0, 4000.0]),
        rotational_damping=np.array([0.3, 0.2, 0.5]),
        translational_damping=np.array([30.0, 20.0, 40.0]),
        frame_names=("f1", "f2"),
    )


def _pose(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A body pose from six numbers: body-fixed XYZ angles and an origin."""
    return body_fixed_xyz(x[:3]), x[3:]


def test_bushing_loads_do_the_virtual_work_of_its_potential_and_damping():
    """With the stiffness part conservative (V = ½ Σ k∘dq²), the loads on the two bodies do
    virtual power −dV/dt − Σ d∘dq̇² for any motion of the two bodies: checked against central
    differences of V along a random motion (h = 1e-6; relative 1e-7 is the difference's
    truncation). The internal force is −K∘dq − D∘dq̇."""
    b = _bushing()
    rng = np.random.default_rng(7)
    x1, x2 = rng.uniform(-0.3, 0.3, 6), rng.uniform(-0.3, 0.3, 6)
    v1, v2 = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6)

    def state(t: float):
        R1, o1 = _pose(x1 + t * v1)
        R2, o2 = _pose(x2 + t * v2)
        return R1[None], o1[None], R2[None], o2[None]

    def twist(t: float, x: np.ndarray, v: np.ndarray, h: float = 1e-6):
        Ra, oa = _pose(x + (t + h) * v)
        Rb, ob = _pose(x + (t - h) * v)
        R, _ = _pose(x + t * v)
        W = (Ra - Rb) / (2 * h) @ R.T
        return np.array([W[2, 1], W[0, 2], W[1, 0]])[None], ((oa - ob) / (2 * h))[None]

    def deflection(t: float):
        R1, o1, R2, o2 = state(t)
        w1, vo1 = twist(t, x1, v1)
        w2, vo2 = twist(t, x2, v2)
        return bushing_deflection(b, R1, o1, w1, vo1, R2, o2, w2, vo2), (w1, vo1, w2, vo2)

    d, (w1, vo1, w2, vo2) = deflection(0.0)
    internal, F2, M2 = bushing_wrenches(b, d)
    k = np.concatenate([b.rotational_stiffness, b.translational_stiffness])
    c = np.concatenate([b.rotational_damping, b.translational_damping])
    dq = np.concatenate([d.theta, d.p], axis=1)[0]
    dqd = np.concatenate([d.theta_dot, d.p_dot], axis=1)[0]
    np.testing.assert_allclose(internal[0], -k * dq - c * dqd, rtol=1e-15)

    def V(t: float) -> float:
        dd, _ = deflection(t)
        e = np.concatenate([dd.theta, dd.p], axis=1)[0]
        return 0.5 * float(np.sum(k * e * e))

    h = 1e-6
    dVdt = (V(h) - V(-h)) / (2 * h)
    # power of (F, M about the ground origin) on a body: F·v₀ + M·ω, v₀ = v_o − ω × o
    _, o1, _, o2 = state(0.0)
    v0_1 = vo1 - np.cross(w1, o1)
    v0_2 = vo2 - np.cross(w2, o2)
    power = float(np.sum(F2 * v0_2 + M2 * w2) - np.sum(F2 * v0_1 + M2 * w1))
    assert power == pytest.approx(-dVdt - float(np.sum(c * dqd * dqd)), rel=1e-7)
    # and the deflection rate is the time derivative of the deflection
    d_p, _ = deflection(h)
    d_m, _ = deflection(-h)
    rate = (np.concatenate([d_p.theta, d_p.p], 1) - np.concatenate([d_m.theta, d_m.p], 1)) / (2 * h)
    np.testing.assert_allclose(rate[0], dqd, rtol=1e-7, atol=1e-9)


# ----------------------------------------------------------------------------- contact
def _contact(**kw: float) -> SmoothSphereHalfSpaceForce:
    """A 2D_gait-like heel sphere (r = 35 mm) on a floor whose half-space frame is turned by
    −90° about z (its x axis points down, the solid is y < 0), as in OpenSim's Moco example."""
    params = {
        "stiffness": 3067776.0,
        "dissipation": 2.0,
        "static_friction": 0.8,
        "dynamic_friction": 0.8,
        "transition_velocity": 0.2,
        **kw,
    }
    return SmoothSphereHalfSpaceForce(
        "heel",
        "calcn",
        np.array([0.03, 0.01, 0.0]),
        0.035,
        "ground",
        body_fixed_xyz([0.0, 0.0, -math.pi / 2]),
        np.zeros(3),
        **params,
    )


def _on_floor(f, height, v_origin, w=(0.0, 0.0, 0.0)):
    """The force on a sphere whose body is unrotated with its origin placed so that the
    sphere's centre is ``height`` above the floor, moving at ``v_origin`` [m/s]."""
    o = np.array([[0.2, height, 0.05]]) - f.center
    eye, z = np.eye(3)[None], np.zeros((1, 3))
    return smooth_sphere_half_space_force(
        f, eye, o, np.asarray(w, float)[None], np.asarray(v_origin, float)[None], eye, z, z, z
    )


def test_contact_is_hertz_hunt_crossley_coulomb_without_smoothing():
    """With the smoothing off (cf = 1e-30: round-off beside δ² and |v_t|², but no 0/0 in
    v_t/|v_t| at zero slip, which is what cf is for; tanh(10⁶·x) = 1), the force on the
    sphere is the classic one: normal k'·√(r·k')·(4/3)·δ^(3/2)·(1 + (3/2)·c·δ̇) with
    k' = E^(2/3)/2 (Hertz with Hunt-Crossley damping, δ̇ the penetration rate), up the floor's
    outward normal, and Coulomb friction μ·f_n against the slip (|v_t| = 100·v_trans, so the
    Stribeck term 2(μs−μd)/(1+vr²) is nil with μs = μd), at the point midway through the
    overlap. Round-off only: 1e-12."""
    f = _contact(constant_contact_force=1e-30, hertz_smoothing=1e6, hunt_crossley_smoothing=1e6)
    r, delta = f.radius, 0.004
    k = 0.5 * f.stiffness ** (2.0 / 3.0)
    hertz = (4.0 / 3.0) * k * math.sqrt(r * k) * delta**1.5
    at_rest = _on_floor(f, r - delta, [0.0, 0.0, 0.0])
    assert at_rest.indentation[0] == pytest.approx(delta, rel=1e-12)
    np.testing.assert_allclose(-at_rest.force[0], [0.0, hertz, 0.0], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(at_rest.point[0], [0.2, -delta / 2, 0.05], rtol=0, atol=1e-15)
    # sinking at 0.1 m/s and sliding forward at 20 m/s·(transition 0.2 → vr = 100)
    moving = _on_floor(f, r - delta, [20.0, -0.1, 0.0])
    fn = hertz * (1.0 + 1.5 * f.dissipation * 0.1)
    np.testing.assert_allclose(-moving.force[0], [-0.8 * fn, fn, 0.0], rtol=1e-12)
    # apart (0.5 mm above the floor) the smooth force is 0; sliding slower than the transition
    # velocity the friction is ∝ slip: μ·(v/v_t)·(1 + 2·0) here
    assert np.all(_on_floor(f, r + 5e-4, [1.0, 0.0, 0.0]).force == 0.0)
    slow = _on_floor(f, r - delta, [0.05, 0.0, 0.0])
    assert -slow.force[0, 0] == pytest.approx(-0.8 * 0.25 * hertz, rel=1e-12)


def test_contact_smoothing_is_opensims_formula():
    """With OpenSim's default smoothing (cf = 1e-5, b_d = 300, b_v = 50) the normal force at a
    resting contact is (4/3)·k'·√(r·k')·(δ² + cf)^(3/4)·(½ + ½·tanh(b_d·δ))·(½ + ½·tanh(b_v·2/(3c)))
    (SmoothSphereHalfSpaceForceImpl::calcForce), nonzero (tiny) even out of contact, and the
    body's spin moves the contact point's velocity (ω × r) into the friction."""
    f = _contact()
    r, cf = f.radius, 1e-5
    k = 0.5 * f.stiffness ** (2.0 / 3.0)

    def expect(delta: float) -> float:
        return (
            (4 / 3)
            * k
            * math.sqrt(r * k)
            * (delta**2 + cf) ** 0.75
            * (0.5 + 0.5 * math.tanh(300 * delta))
            * (0.5 + 0.5 * math.tanh(50 * 2 / (3 * f.dissipation)))
        )

    delta = 0.002
    rest = _on_floor(f, r - delta, [0.0, 0.0, 0.0])
    assert -rest.force[0, 1] == pytest.approx(expect(delta), rel=1e-12)
    # no slip, no friction (round-off of cos(−π/2) in the floor's frame)
    assert np.abs(rest.force[0, [0, 2]]).max() <= 1e-12 * expect(delta)
    # 20 mm apart: a small positive force (4.8 mN), still the same formula
    apart = -_on_floor(f, r + 0.02, [0.0, 0.0, 0.0]).force[0, 1]
    assert apart == pytest.approx(expect(-0.02), rel=1e-12)
    assert 0.0 < apart < 1e-3 * expect(delta)
    # spinning about z at 2 rad/s: the contact point (below the centre) moves at −ω × ...
    spin = _on_floor(f, r - delta, [0.0, 0.0, 0.0], w=[0.0, 0.0, 2.0])
    arm = spin.point[0] - (np.array([0.2, r - delta, 0.05]) - f.center)
    slip = np.cross([0.0, 0.0, 2.0], arm)
    assert np.sign(-spin.force[0, 0]) == -np.sign(slip[0]) != 0


def _hunt_crossley() -> HuntCrossleyForce:
    floor = ContactSurface(
        "floor",
        "ground",
        "ground",
        body_fixed_xyz([0.0, 0.0, -math.pi / 2]),
        np.zeros(3),
        None,
        2e7,
        1.0,
        0.9,
        0.7,
        0.3,
    )
    heel = ContactSurface(
        "heel",
        "calcn",
        "calcn",
        np.eye(3),
        np.array([0.03, 0.01, 0.0]),
        0.035,
        3e6,
        2.0,
        0.8,
        0.6,
        0.5,
    )
    return HuntCrossleyForce("hc", (floor, heel), transition_velocity=0.1)


def test_hunt_crossley_is_hertz_with_the_materials_combined():
    """Sphere resting δ = 4 mm into the floor: the normal force on the sphere is
    (4/3)·k·δ·√(r·k·δ) up, k = k₁k₂/(k₁ + k₂) with k_i = E_i^(2/3) (Simbody stores E^(2/3));
    sinking at 0.1 m/s multiplies it by 1 + (3/2)·c·0.1 with c = (c₁k₂ + c₂k₁)/(k₁ + k₂);
    sliding at 1 m/s (10 × v_trans) adds μ_d + 2(μ_s − μ_d)/(1 + 100) + μ_v·1 times it, μ
    combined as 2μ₁μ₂/(μ₁ + μ₂), against the slip. Round-off only: 1e-12."""
    hc = _hunt_crossley()
    floor, heel = hc.surfaces
    assert hc.pairs() == ((0, 1),)
    delta, r = 0.004, heel.radius
    k1, k2 = floor.stiffness ** (2 / 3), heel.stiffness ** (2 / 3)
    k = k1 * k2 / (k1 + k2)
    fh = (4 / 3) * k * delta * math.sqrt(r * k * delta)
    c = (floor.dissipation * k2 + heel.dissipation * k1) / (k1 + k2)

    def mix(a, b):
        return 2 * a * b / (a + b)

    o = np.array([[0.2, r - delta, 0.05]]) - heel.p
    eye, z = np.eye(3)[None], np.zeros((1, 3))
    rest, fn, centre = hunt_crossley_contact(hc, floor, heel, eye, z, z, z, eye, o, z, z)
    np.testing.assert_allclose(rest.force[0], [0.0, fh, 0.0], rtol=1e-12, atol=1e-9)
    assert fn[0] == pytest.approx(fh, rel=1e-12)
    np.testing.assert_allclose(centre[0], [0.2, r - delta, 0.05], atol=1e-15)
    moving, _, _ = hunt_crossley_contact(
        hc, floor, heel, eye, z, z, z, eye, o, z, np.array([[1.0, -0.1, 0.0]])
    )
    f = fh * (1 + 1.5 * c * 0.1)
    mu = mix(0.7, 0.6) + 2 * (mix(0.9, 0.8) - mix(0.7, 0.6)) / (1 + 100.0) + mix(0.3, 0.5) * 1.0
    np.testing.assert_allclose(moving.force[0], [-mu * f, f, 0.0], rtol=1e-12)
    # lifted 1 mm off the floor: no contact, no force, f reported as +inf
    lifted = o + np.array([[0.0, delta + 1e-3, 0.0]])
    off, fn_off, _ = hunt_crossley_contact(hc, floor, heel, eye, z, z, z, eye, lifted, z, z)
    assert np.all(off.force == 0.0) and fn_off[0] == np.inf


def test_hunt_crossley_stops_at_the_first_non_compressive_contact():
    """Simbody 3.9 returns from HuntCrossleyForceImpl::calcForce at the first contact with
    f ≤ 0: with the spheres ordered by c[axis] − r along the axis of most spread (here x),
    a separating contact first drops the other one too; second, only itself."""
    hc = _hunt_crossley()
    centres = np.array([[[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]]] * 2)
    centres[1] = centres[1, ::-1]  # frame 1: the two spheres swapped along x
    f = np.array([[-1.0, 10.0], [-1.0, 10.0]])  # pair 0 separating, pair 1 pressing
    hc2 = HuntCrossleyForce("hc", (*hc.surfaces, dataclasses.replace(hc.surfaces[1], name="b")))
    keep = hunt_crossley_stop(hc2, centres, np.zeros((2, 3)), f)
    np.testing.assert_array_equal(keep, [[False, False], [False, True]])
    # no contact (f = +inf) never stops anything
    keep = hunt_crossley_stop(hc2, centres, np.zeros((2, 3)), np.array([[np.inf, 10.0]] * 2))
    assert keep.all()


def test_coordinate_limit_energy_is_the_stiffness_forces_integral():
    """PotentialEnergy (CoordinateLimitForce::computePotentialEnergy) is the integral of the
    stiffness part of the force: dE/dq = -f(q, q̇ = 0) on both sides, through the transition
    and beyond it (central differences, h = 1e-6: error of order h² times the third
    derivative, about 1e-9; bar 1e-6 N·m), zero between the limits, continuous where the
    transition ends."""
    lo, up, tr = CLF.lower_limit, CLF.upper_limit, CLF.transition
    q = np.concatenate(
        [np.linspace(lo - 3 * tr, lo - 1e-3, 40), np.linspace(up + 1e-3, up + 3 * tr, 40)]
    )
    h = 1e-6
    dE = (coordinate_limit_energy(CLF, q + h) - coordinate_limit_energy(CLF, q - h)) / (2 * h)
    f = coordinate_limit_force(CLF, q, np.zeros_like(q))
    assert np.max(np.abs(dE + f)) <= 1e-6
    assert np.all(coordinate_limit_energy(CLF, np.linspace(lo, up, 9)) == 0.0)
    for end in (up + tr, lo - tr):
        a, b = coordinate_limit_energy(CLF, np.array([end - 1e-12, end + 1e-12]))
        assert abs(a - b) <= 1e-9
    assert coordinate_limit_energy(CLF, np.array([up + 2 * tr]))[0] > 0.0


def test_record_labels_are_opensims():
    """The columns OpenSim's static optimisation writes for these forces (as in
    tests/data/opensim-4.6-forces/so_force.sto)."""
    assert opensim_record_labels(CLF) == ("lim", "PotentialEnergy")
    s = SpringGeneralizedForce("hip_l_spring", "hip")
    assert opensim_record_labels(s) == ("hip_l_spring_Force",)
    labels = opensim_record_labels(_bushing())
    assert labels[0] == "b.f1.force.X" and labels[5] == "b.f1.torque.Z"
    assert labels[-1] == "b.f2.torque.Z" and len(labels) == 12
    labels = opensim_record_labels(_contact())
    assert labels[0] == "heel.Sphere.force.X" and labels[5] == "heel.Sphere.torque.Z"
    assert labels[6] == "heel.HalfSpace.force.X" and len(labels) == 12
    labels = opensim_record_labels(_hunt_crossley())
    assert labels[0] == "hc.ground.force.X" and labels[6] == "hc.calcn.force.X"
    assert len(labels) == 12


def test_model_format_refuses_passive_forces_rather_than_dropping_them():
    """The project's JSON model format has no passive forces yet: writing a model that has
    them is a ModelError naming them, never a silent drop."""
    import dataclasses

    from musclesolve.io.osim import read_osim
    from musclesolve.model.format import model_to_dict
    from tests.test_forces_opensim import DATA

    model = read_osim(DATA / "model.osim")
    with pytest.raises(
        ModelError, match=r"'knee_r_limit' \(CoordinateLimitForce\).*knee_l_bushing"
    ):
        model_to_dict(model, {"f": {}}, "f")
    assert "bodies" in model_to_dict(dataclasses.replace(model, forces=()), {"f": {}}, "f")
