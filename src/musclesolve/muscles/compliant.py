"""Static optimisation with compliant tendons: activations and fibre lengths in one NLP per frame.

OpenSim's static optimisation treats the tendon as rigid. Here, at every frame, the activations
a, normalised fibre lengths l̃ and reserve actuations r are solved jointly (CasADi + IPOPT):

    minimise    Σ_i a_i² + Σ_j (r_j / r_opt,j)²
    subject to  F0_i · f_T(l̃_T,i) = F0_i · (a_i·f_L(l̃_i)·f_V(ṽ_i) + f_PE(l̃_i) + β_i·ṽ_i)·cos α_i
                                                                   (fibre–tendon equilibrium)
                Σ_i R_ji · F0_i·f_T(l̃_T,i) + r_j = τ_j                  (joint moments)
                a_min ≤ a_i ≤ 1,   0 ≤ ε_i ≤ ε_max,i

The unknown of each muscle's equilibrium is its tendon strain, scaled by the strain at one
normalised force (s = ε/ε0, well conditioned however stiff the tendon): l̃_T = 1 + ε, the fibre
along the tendon L − l_ts·l̃_T, the fibre length l = sqrt(h² + (L − l_ts·l̃_T)²) and
cos α = (L − l_ts·l̃_T)/l (constant-thickness pennation), with the muscle's own curves (Millard2012,
Thelen2003 or DeGroote2016). The tendon is never compressed (ε ≥ 0) and the fibre never shorter
than its minimum length (ε ≤ ε_max). The fibre velocity is taken from the rigid-tendon
kinematics, v = L̇·cos α_rigid (the tendon's stretch rate is neglected, a common quasi-static
choice; it vanishes for stiff tendons).
Frames are solved in order, each warm-started from the previous solution; every frame's IPOPT
status is returned.

For CasADi, the Millard Bézier curves are represented by cubic B-spline interpolants through
4001 points of the exact curve (:mod:`musclesolve.muscles.bezier`); the analytic Thelen and
DeGroote curves are used as they are (Thelen's f_V in the closed form of
:class:`~musclesolve.muscles.curves.ThelenCurves`, which depends on the activation).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from musclesolve.errors import FrameWarning, InputError
from musclesolve.muscles.bezier import BezierCurveSet, BezierSegments
from musclesolve.muscles.curves import (
    _B,
    _C1,
    _C2,
    _C3,
    _D1,
    _D2,
    _D3,
    _D4,
    _KPE,
    _MIN_NORM_FIBER_LENGTH,
    MillardCurves,
    ThelenCurves,
)
from musclesolve.muscles.parameters import MuscleParameters, stack_parameters
from musclesolve.muscles.strength import check_muscle_inputs, rigid_tendon_state

__all__ = ["CompliantSolution", "solve_compliant_tendon"]

Array = NDArray[np.float64]
_N_SAMPLES = 4001


@dataclass(frozen=True)
class CompliantSolution:
    """Result of :func:`solve_compliant_tendon`; arrays have frames on the first axis.

    Attributes
    ----------
    muscle_names
        Column names.
    activations
        a (n_frames, n_muscles).
    forces
        Tendon (= musculotendon) forces F0·f_T [N].
    fiber_lengths
        l [m].
    norm_fiber_lengths
        l / l_opt.
    tendon_strains
        l_T / l_ts − 1.
    reserves
        Reserve actuations r (n_frames, n_dofs) [N·m or N], zeros without reserves.
    status
        IPOPT's return status per frame.
    success
        Per frame: whether IPOPT reported success.
    """

    muscle_names: tuple[str, ...]
    activations: Array
    forces: Array
    fiber_lengths: Array
    norm_fiber_lengths: Array
    tendon_strains: Array
    reserves: Array
    status: tuple[str, ...]
    success: NDArray[np.bool_]


def _bspline(curve: BezierSegments, lo: float, hi: float, name: str) -> Any:
    """A CasADi cubic B-spline through the exact curve on [lo, hi] (linear beyond its domain)."""
    import casadi as ca

    x = np.linspace(lo, hi, _N_SAMPLES)
    y = BezierCurveSet([curve]).value(x)
    return ca.interpolant(name, "bspline", [x.tolist()], y.tolist())


class _SymbolicCurves:
    """CasADi expressions of each muscle's curves (column j = muscle j)."""

    def __init__(self, params: Sequence[MuscleParameters]) -> None:
        self.params = list(params)
        self._cache: dict[bytes, Any] = {}
        self._millard: dict[int, MillardCurves] = {}
        self._thelen: dict[int, ThelenCurves] = {}
        for j, p in enumerate(self.params):
            if p.class_name == "Millard2012EquilibriumMuscle":
                self._millard[j] = MillardCurves([p])
            elif p.class_name == "Thelen2003Muscle":
                self._thelen[j] = ThelenCurves([p])

    def _interp(self, curve_set: BezierCurveSet, lo: float, hi: float, tag: str) -> Any:
        c = curve_set.curves[0]
        key = tag.encode() + c.x_points.tobytes() + c.y_points.tobytes()
        if key not in self._cache:
            self._cache[key] = _bspline(c, lo, hi, f"{tag}_{len(self._cache)}")
        return self._cache[key]

    def fal(self, j: int, l: Any) -> Any:
        import casadi as ca

        p = self.params[j]
        if j in self._millard:
            return self._interp(self._millard[j].fal, 0.0, 2.5, "fal")(l)
        if j in self._thelen:
            t = self._thelen[j]
            return ca.exp(-((l - 1.0) ** 2) / float(t.k_active[0]))
        assert p.degroote is not None
        x = (l - 1.0) / p.degroote.active_force_width_scale + 1.0
        out = 0
        for b1, b2, b3, b4 in _B:
            out = out + b1 * ca.exp(-0.5 * (x - b2) ** 2 / (b3 + b4 * x) ** 2)
        return out

    def fpe(self, j: int, l: Any) -> Any:
        import casadi as ca

        p = self.params[j]
        if j in self._millard:
            return self._interp(self._millard[j].fpe, 0.0, 2.5, "fpe")(l)
        if j in self._thelen:
            t = self._thelen[j]
            kp, e0 = float(t.k_passive[0]), float(t.e0_muscle[0])
            return ca.if_else(l > 1.0, (ca.exp(kp * (l - 1.0) / e0) - 1.0) / math.expm1(kp), 0.0)
        assert p.degroote is not None
        if p.degroote.ignore_passive_fiber_force:
            return 0.0 * l
        e0 = p.degroote.passive_fiber_strain_at_one_norm_force
        off = math.exp(_KPE * (_MIN_NORM_FIBER_LENGTH - 1.0) / e0)
        return (ca.exp(_KPE * (l - 1.0) / e0) - off) / (math.exp(_KPE) - off)

    def fse(self, j: int, lt: Any) -> Any:
        import casadi as ca

        p = self.params[j]
        if j in self._millard:
            e = self._eiso(p)
            return self._interp(self._millard[j].fse, 1.0 - e, 1.0 + 8.0 * e, "fse")(lt)
        if j in self._thelen:
            t = self._thelen[j]
            e_toe, k_lin = float(t.e_toe[0]), float(t.k_lin[0])
            x = lt - 1.0
            toe = t.f_toe / math.expm1(t.k_toe) * (ca.exp(t.k_toe * x / e_toe) - 1.0)
            lin = k_lin * (x - e_toe) + t.f_toe
            return ca.if_else(x > e_toe, lin, ca.if_else(x > 0.0, toe, 0.0))
        assert p.degroote is not None
        et = p.degroote.tendon_strain_at_one_norm_force
        k_t = math.log((1.0 + _C3) / _C1) / (1.0 + et - _C2)
        return _C1 * ca.exp(k_t * (lt - _C2)) - _C3

    @staticmethod
    def _eiso(p: MuscleParameters) -> float:
        assert p.millard is not None
        return p.millard.tendon_force_length.strain_at_one_norm_force

    def fv(self, j: int, v: Any, a: Any) -> Any:
        import casadi as ca

        if j in self._millard:
            return self._interp(self._millard[j].fv, -2.0, 2.0, "fv")(v)
        if j in self._thelen:
            t = self._thelen[j]
            af, flen, thr = float(t.af[0]), float(t.flen[0]), float(t.fv_threshold[0])
            k = 0.25 + 0.75 * a
            c = (2.0 + 2.0 / af) / (flen - 1.0)
            f_t = thr * flen
            b_t = c * (flen - f_t)
            v_t = k * (f_t - 1.0) / b_t
            dvdf_c = k * (1.0 + 1.0 / af)
            dvdf_e = k / b_t + k * (f_t - 1.0) / (b_t * b_t) * c
            conc = (k + v) / (k - v / af)
            ecc = (k + v * c * flen) / (k + v * c)
            return ca.if_else(
                v <= -k,
                (v + k) / dvdf_c,
                ca.if_else(v <= 0, conc, ca.if_else(v < v_t, ecc, f_t + (v - v_t) / dvdf_e)),
            )
        t2 = _D2 * v + _D3
        return _D1 * ca.log(t2 + ca.sqrt(t2 * t2 + 1.0)) + _D4


def _tendon_reference_strain(p: MuscleParameters) -> float:
    """Tendon strain at one normalised force, used to scale the strain variable."""
    if p.millard is not None:
        return p.millard.tendon_force_length.strain_at_one_norm_force
    if p.thelen is not None:
        return p.thelen.FmaxTendonStrain
    assert p.degroote is not None
    return p.degroote.tendon_strain_at_one_norm_force


def solve_compliant_tendon(
    moment_arms: ArrayLike,
    moments: ArrayLike,
    mtu_length: ArrayLike,
    mtu_speed: ArrayLike,
    params: Sequence[MuscleParameters],
    reserves: ArrayLike | None = None,
    *,
    min_activation: float | None = None,
    tol: float = 1e-10,
    max_iter: int = 500,
    strict: bool = False,
) -> CompliantSolution:
    """Static optimisation with compliant tendons, one CasADi/IPOPT NLP per frame.

    Parameters
    ----------
    moment_arms
        R (n_frames, n_dofs, n_muscles) [m], OpenSim's sign (r = −∂L/∂q).
    moments
        Net joint moments τ (n_frames, n_dofs) [N·m or N] to be produced.
    mtu_length, mtu_speed
        L [m], L̇ [m/s], (n_frames, n_muscles).
    params
        One :class:`MuscleParameters` per muscle.
    reserves
        Optimal force r_opt of one reserve actuator per dof (n_dofs,), cost Σ (r/r_opt)²; None
        for no reserves.
    min_activation
        Lower activation bound (default: each muscle's ``minimum_activation``).
    tol, max_iter
        IPOPT tolerance and iteration limit (set explicitly; IPOPT's default tol is 1e-8).
    strict
        Raise instead of warning when a frame does not converge.

    Returns
    -------
    CompliantSolution
    """
    import casadi as ca

    ps = list(params)
    m = len(ps)
    L, Ld = check_muscle_inputs(ps, mtu_length, mtu_speed)
    R = np.asarray(moment_arms, dtype=float)
    tau = np.asarray(moments, dtype=float)
    n_frames = L.shape[0]
    if R.ndim != 3 or R.shape[0] != n_frames or R.shape[2] != m:
        raise InputError(
            f"moment_arms must have shape (n_frames={n_frames}, n_dofs, n_muscles={m}), "
            f"got {R.shape}"
        )
    d = R.shape[1]
    if tau.shape != (n_frames, d):
        raise InputError(f"moments must have shape ({n_frames}, {d}), got {tau.shape}")
    for name, arr in (("moment_arms", R), ("moments", tau)):
        if not np.all(np.isfinite(arr)):
            k = int(np.argwhere(~np.isfinite(arr))[0][0])
            raise InputError(f"{name} is not finite at frame {k}")
    ropt = None if reserves is None else np.broadcast_to(np.asarray(reserves, float), (d,))
    if ropt is not None and np.any(ropt <= 0):
        raise InputError("reserve optimal forces must be positive")
    nr = 0 if ropt is None else d

    P = stack_parameters(ps)
    rigid = rigid_tendon_state(ps, L, Ld)
    vn = rigid.norm_fiber_velocity  # quasi-static fibre velocity (see module docstring)
    lopt = P.optimal_fiber_length
    h = P.parallelogram_height
    f0 = P.max_isometric_force
    lts = P.tendon_slack_length
    amin = (
        np.array([p.minimum_activation for p in ps])
        if min_activation is None
        else np.full(m, float(min_activation))
    )

    sym = _SymbolicCurves(ps)
    e_ref = np.array([_tendon_reference_strain(p) for p in ps])
    a = ca.MX.sym("a", m)
    s = ca.MX.sym("s", m)  # tendon strain / strain at one normalised force
    r = ca.MX.sym("r", nr)
    pL = ca.MX.sym("L", m)
    pv = ca.MX.sym("v", m)
    ptau = ca.MX.sym("tau", d)
    pR = ca.MX.sym("R", d * m)
    eq = []
    ft = []
    for j in range(m):
        lt_n = 1.0 + e_ref[j] * s[j]
        l_at = pL[j] - lts[j] * lt_n
        lj = ca.sqrt(h[j] ** 2 + l_at**2)
        cos_a = l_at / lj
        ln_j = lj / lopt[j]
        fse = sym.fse(j, lt_n)
        fm = (
            a[j] * sym.fal(j, ln_j) * sym.fv(j, pv[j], a[j])
            + sym.fpe(j, ln_j)
            + P.fiber_damping[j] * pv[j]
        )
        eq.append(fse - fm * cos_a)
        ft.append(f0[j] * fse)
    ftv = ca.vertcat(*ft)
    Rm = ca.reshape(pR, d, m)
    mom = ca.mtimes(Rm, ftv) - ptau
    if nr:
        mom = mom + r
    x = ca.vertcat(a, s, r)
    obj = ca.sumsqr(a)
    if nr and ropt is not None:
        obj = obj + ca.sumsqr(r / ca.DM(ropt.tolist()))
    g = ca.vertcat(*eq, mom)
    nlp: dict[str, Any] = {"x": x, "p": ca.vertcat(pL, pv, ptau, pR), "f": obj, "g": g}
    opts: dict[str, Any] = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.tol": tol,
        "ipopt.max_iter": max_iter,
        "ipopt.sb": "yes",
        "ipopt.warm_start_init_point": "yes",
    }
    solver = ca.nlpsol("compliant_so", "ipopt", nlp, opts)
    ftfun = ca.Function("ft", [x, pL], [ftv])

    # Largest tendon strain: the fibre at its minimum length along the tendon.
    lmin = P.minimum_fiber_length
    lmin_at = np.sqrt(np.maximum(lmin**2 - h**2, 0.0))
    s_max = np.maximum((L - lts - lmin_at) / (lts * e_ref), 0.0)
    acts = np.zeros((n_frames, m))
    ss = np.zeros((n_frames, m))
    res = np.zeros((n_frames, d))
    forces = np.zeros((n_frames, m))
    status: list[str] = []
    ok = np.zeros(n_frames, dtype=bool)
    x0 = np.concatenate([np.full(m, 0.1), np.full(m, 0.1), np.zeros(nr)])
    lam_x = lam_g = None
    for k in range(n_frames):
        lbx = np.concatenate([amin, np.zeros(m), np.full(nr, -np.inf)])
        ubx = np.concatenate([np.ones(m), s_max[k], np.full(nr, np.inf)])
        x0 = np.clip(x0, lbx, ubx)
        pk = np.concatenate([L[k], vn[k], tau[k], R[k].reshape(-1, order="F")])
        kw: dict[str, Any] = {"x0": x0, "p": pk, "lbx": lbx, "ubx": ubx, "lbg": 0.0, "ubg": 0.0}
        if lam_x is not None:
            kw["lam_x0"] = lam_x
            kw["lam_g0"] = lam_g
        sol = solver(**kw)
        st = solver.stats()
        status.append(str(st.get("return_status", "unknown")))
        ok[k] = bool(st.get("success", False))
        xk = np.asarray(sol["x"]).ravel()
        acts[k], ss[k] = xk[:m], xk[m : 2 * m]
        if nr:
            res[k] = xk[2 * m :]
        forces[k] = np.asarray(ftfun(xk, L[k])).ravel()
        x0 = xk
        lam_x, lam_g = np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel()
    # IPOPT may relax bounds by ~1e-8 (bound_relax_factor); report values inside the bounds.
    acts = np.clip(acts, amin, 1.0)
    strain = ss * e_ref
    l_at = L - lts * (1.0 + strain)
    lf = np.sqrt(h**2 + l_at**2)
    lns = lf / lopt
    if not ok.all():
        bad = np.flatnonzero(~ok)
        msg = (
            f"compliant-tendon static optimisation did not converge at {bad.size} frame(s), "
            f"first {int(bad[0])} ({status[int(bad[0])]})"
        )
        if strict:
            from musclesolve.errors import InfeasibleFrameError

            raise InfeasibleFrameError(msg)
        warnings.warn(msg, FrameWarning, stacklevel=2)
    return CompliantSolution(
        muscle_names=P.names,
        activations=acts,
        forces=forces,
        fiber_lengths=lf,
        norm_fiber_lengths=lns,
        tendon_strains=strain,
        reserves=res,
        status=tuple(status),
        success=ok,
    )
