"""Compliant-tendon static optimisation (CasADi/IPOPT), synthetic and on gait10dof18musc."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from musclesolve.errors import InputError
from musclesolve.muscles.compliant import solve_compliant_tendon
from musclesolve.muscles.curves import curves_for
from musclesolve.muscles.parameters import (
    DeGrooteParameters,
    MillardCurveParameters,
    MuscleParameters,
    ThelenParameters,
    muscle_parameters_from_element,
)
from musclesolve.muscles.strength import muscle_strength, rigid_tendon_state
from tests.conftest import shared_path

pytest.importorskip("casadi")


def _synthetic():
    ps = [
        MuscleParameters(
            "thelen", "Thelen2003Muscle", 800.0, 0.1, 0.25, 0.2, thelen=ThelenParameters()
        ),
        MuscleParameters(
            "millard",
            "Millard2012EquilibriumMuscle",
            1200.0,
            0.08,
            0.3,
            0.1,
            fiber_damping=0.1,
            millard=MillardCurveParameters(),
        ),
        MuscleParameters(
            "degroote",
            "DeGrooteFregly2016Muscle",
            600.0,
            0.12,
            0.2,
            0.0,
            minimum_activation=0.0,
            degroote=DeGrooteParameters(),
        ),
    ]
    n = 6
    t = np.linspace(0, 1, n)
    L = np.column_stack([0.355 + 0.01 * t, 0.385 - 0.005 * t, 0.325 + 0.004 * t])
    Ld = np.column_stack([0.01 + 0 * t, -0.005 + 0 * t, 0.004 + 0 * t])
    R = np.zeros((n, 2, 3))
    R[:, 0] = [0.04, 0.03, -0.02]
    R[:, 1] = [0.0, 0.02, 0.03]
    tau = np.column_stack([20 + 5 * t, 8 + 2 * t])
    return ps, L, Ld, R, tau


def test_synthetic_equilibrium_and_moments():
    ps, L, Ld, R, tau = _synthetic()
    sol = solve_compliant_tendon(R, tau, L, Ld, ps, reserves=[1.0, 1.0])
    assert sol.success.all(), sol.status
    # Moments balanced (IPOPT tol 1e-10 on the scaled problem): residual ≪ 1e-6 N·m.
    np.testing.assert_allclose(
        np.einsum("fdm,fm->fd", R, sol.forces) + sol.reserves, tau, rtol=0, atol=1e-6
    )
    # Equilibrium checked with the NumPy curves (an independent evaluation of the CasADi ones):
    c = curves_for(ps)
    lopt = np.array([p.optimal_fiber_length for p in ps])
    f0 = np.array([p.max_isometric_force for p in ps])
    h = lopt * np.sin([p.pennation_angle_at_optimal for p in ps])
    cos_a = np.sqrt(1 - (h / sol.fiber_lengths) ** 2)
    # The solver uses the rigid-tendon fibre velocity (quasi-static, see compliant.py).
    vn = rigid_tendon_state(ps, L, Ld).norm_fiber_velocity
    fm = (
        sol.activations
        * c.active_force_length(sol.norm_fiber_lengths)
        * c.force_velocity(vn, sol.activations)
        + c.passive_force_length(sol.norm_fiber_lengths)
        + np.array([p.fiber_damping for p in ps]) * vn
    )
    ft = c.tendon_force_length(1 + sol.tendon_strains)
    # Thelen and DeGroote use the same formulas in CasADi (agreement to round-off, 4e-12 F0
    # measured); Millard's Bézier curves are cubic B-splines through 4001 samples of the exact
    # curve there (1.3e-8 F0 measured). Hence 1e-6 of F0.
    np.testing.assert_allclose(ft, sol.forces / f0, rtol=0, atol=1e-6)
    np.testing.assert_allclose(ft, fm * cos_a, rtol=0, atol=1e-6)
    assert np.all(sol.tendon_strains >= -1e-12)


def test_bad_shapes():
    ps, L, Ld, R, tau = _synthetic()
    with pytest.raises(InputError, match="moment_arms"):
        solve_compliant_tendon(R[:, :, :2], tau, L, Ld, ps)
    with pytest.raises(InputError, match="moments"):
        solve_compliant_tendon(R, tau[:, :1], L, Ld, ps)


DOFS = [
    "hip_flexion_r",
    "knee_angle_r",
    "ankle_angle_r",
    "hip_flexion_l",
    "knee_angle_l",
    "ankle_angle_l",
]
FRAMES = slice(40, 52)  # twelve frames of stance/swing keep the test fast


def _g10():
    ref = lambda f: shared_path("reference", "opensim-4.6", "g10", f)  # noqa: E731
    root = ET.parse(ref("model.osim")).getroot()
    els = {e.get("name"): e for e in root.iter("Millard2012EquilibriumMuscle")}
    Ldf = pd.read_csv(ref("mtu_length_m.csv"))
    names = list(Ldf.columns[1:])
    L = Ldf[names].to_numpy()[FRAMES]
    Ld = pd.read_csv(ref("mtu_lengthening_speed_mps.csv"))[names].to_numpy()[FRAMES]
    ma = pd.read_csv(ref("moment_arms_m.csv"))
    R = np.zeros((L.shape[0], len(DOFS), len(names)))
    for i, dof in enumerate(DOFS):
        for j, mus in enumerate(names):
            col = f"{mus}@{dof}"
            if col in ma:
                R[:, i, j] = ma[col].to_numpy()[FRAMES]
    from musclesolve.io.storage import read_storage

    tau = read_storage(ref("inverse_dynamics.sto")).columns([f"{d}_moment" for d in DOFS])[FRAMES]
    return [muscle_parameters_from_element(els[n]) for n in names], L, Ld, R, tau


def _rigid_so(R, tau, F, P, ropt):
    """Rigid-tendon SO with passive force: min Σa² + Σ(r/ropt)², R(aF + P) + r = τ (IPOPT)."""
    import casadi as ca

    n, d, m = R.shape
    out = np.zeros((n, m))
    for k in range(n):
        x = ca.MX.sym("x", m + d)
        g = ca.mtimes(ca.DM(R[k]), x[:m] * ca.DM(F[k]) + ca.DM(P[k])) + x[m:] - ca.DM(tau[k])
        s = ca.nlpsol(
            "r",
            "ipopt",
            {"x": x, "f": ca.sumsqr(x[:m]) + ca.sumsqr(x[m:] / ropt), "g": g},
            {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12},
        )
        r = s(x0=0.1, lbx=[0.01] * m + [-np.inf] * d, ubx=[1.0] * m + [np.inf] * d, lbg=0, ubg=0)
        out[k] = np.asarray(r["x"]).ravel()[:m]
    return out


def test_g10_stiff_tendons_converge_to_rigid_tendon_answer():
    ps, L, Ld, R, tau = _g10()
    # Without damping: rigid_tendon_passive clamps the passive term at zero (it is a known force
    # that must not push), whereas the equilibrium model lets the damping force β·ṽ be negative
    # during shortening; with β = 0.1 that alone makes the answers differ by up to 0.09 in
    # activation at every stiffness (measured). With β = 0 the stiff limit is the same model.
    ps = [replace(p, fiber_damping=0.0) for p in ps]
    F, P = muscle_strength("rigid_tendon_passive", ps, L, Ld)
    a_rigid = _rigid_so(R, tau, F, P, 1.0)
    errs = []
    for strain in (1e-2, 1e-3, 1e-4):
        stiff = [
            replace(
                p,
                millard=replace(
                    p.millard,
                    tendon_force_length=replace(
                        p.millard.tendon_force_length, strain_at_one_norm_force=strain
                    ),
                ),
            )
            for p in ps
        ]
        sol = solve_compliant_tendon(R, tau, L, Ld, stiff, reserves=np.ones(len(DOFS)))
        assert sol.success.all(), sol.status
        errs.append(np.max(np.abs(sol.activations - a_rigid)))
    # The compliant answer approaches the rigid one as the tendon stiffens: the fibre-length
    # change is ∝ the tendon strain, so the error falls roughly tenfold per tenfold stiffening.
    assert errs[1] < errs[0] / 4 and errs[2] < errs[1] / 4, errs
    assert errs[2] < 2e-3, errs
