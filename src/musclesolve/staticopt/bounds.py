"""Solution-space bounds: how far each muscle force (and each joint-contact component) can range
over all force patterns that produce the same joint moments.

For every frame f, with the feasible set of static optimisation

    S_f = { z = [a, x] :  A_f z = b_f,  lb_f ≤ z ≤ ub_f }

(the moment rows and bounds of :func:`musclesolve.staticopt.criteria.base_frame_problem`), the
bounds of a linear quantity c·z + c₀ are the two linear programs

    min_{z ∈ S_f} c·z + c₀    and    max_{z ∈ S_f} c·z + c₀,

for c = e_i F_i^max (muscle force F_i = a_i F_i^max + F_i^passive) and for each row of a
:class:`~musclesolve.contact.criteria.ReactionMap` (a joint-reaction component, affine in z).
This is the solution space of Bennett KJ, Pizzolato C, Martelli S, Bahl JS, Sivakumar A,
Atkins GJ, Solomon LB, Thewlis D (2022). EMG-informed neuromusculoskeletal models accurately
predict knee loading measured using instrumented implants. IEEE Trans Biomed Eng
69(7):2268–2275 (their "solution space" of knee loads, sampled there, bounded here exactly);
the feasible ranges of muscle activity by linear programs as in Sohn MH, McKay JL, Ting LH
(2013). Defining feasible bounds on muscle activation in a redundant biomechanical task:
practical implications of redundancy. J Biomech 46(7):1363–1368.

Non-muscle actuators. Unbounded reserves make every muscle force range over its whole bounds
(a reserve can take any moment), so by default (``actuators="fixed"``) they are held at the
static-optimisation solution's controls; ``actuators="free"`` lets them range within their
control bounds.

Near-optimal patterns. ``near_optimal=ε`` adds the cost constraint J_f(z) ≤ (1 + ε)·J*_f (J* the
criterion's optimum), so the bounds are over the patterns within ε of the optimal cost — ε of
the free variables' part of it: fixed actuators add a constant (their Σ c x², large for weak
reserves) that would otherwise dilute ε. For a
*linear* criterion (:class:`~musclesolve.staticopt.criteria.LinearForce`) it is one more linear
row (HiGHS); for a separable quadratic one (Σ w a², the default) it is a second-order cone, and
each bound a small cone program (Clarabel, one per quantity and frame: tens of ms per frame).

Method (``engine="auto"``): the fixed variables move to the right-hand side, the free ones split
into independent blocks (a leg, the trunk), and every program of every frame of a block runs at
once through a bounded-variable primal simplex in numpy (:mod:`musclesolve.staticopt._simplex`:
phase 1 once per frame, phase 2 per program from that basis). Frames it cannot finish
(unconverged or infeasible programs), cost constraints and unbounded free variables go to
HiGHS (``highspy``), one model per frame: The model's objective is changed
between the 2·(n_muscles + n_components) programs and each is re-solved from the previous
optimal basis (a few pivots); each frame starts from the previous frame's final basis (a
trial is smooth in time). A bound that some feasible point already attains — the solution's
point, or any vertex found on the way (most of a vertex's variables sit at a bound) — needs no
program: typically most of them. Variables in no equality row are bounded by their own bounds.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError, SolverError
from musclesolve.staticopt.criteria import Criterion, SumSquares, base_frame_problem
from musclesolve.staticopt.problem import StaticOptimizationProblem

__all__ = ["SolutionBounds", "solution_bounds"]

FloatArray = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True, eq=False)
class SolutionBounds:
    """Per-frame minimum and maximum of each muscle force and joint-contact component.

    Attributes
    ----------
    muscle_names
        The muscles bounded.
    force_min, force_max
        (n_frames, n_muscles) [N].
    component_labels
        The joint-reaction components bounded.
    component_min, component_max
        (n_frames, n_components) [N] (or [N·m]).
    status
        (n_frames,) "optimal", or why the frame has no bounds ("infeasible", …; NaN rows).
    near_optimal
        ε of the cost constraint, or None.
    """

    muscle_names: tuple[str, ...]
    force_min: FloatArray
    force_max: FloatArray
    component_labels: tuple[str, ...]
    component_min: FloatArray
    component_max: FloatArray
    status: tuple[str, ...]
    near_optimal: float | None = None

    def muscle_table(self, time: npt.ArrayLike | None = None) -> Any:
        """``<muscle>_min_N``, ``<muscle>_max_N`` columns, index ``time_s``."""
        return self._table(self.muscle_names, self.force_min, self.force_max, "N", time)

    def component_table(self, time: npt.ArrayLike | None = None) -> Any:
        """``<component>_min_N``, ``<component>_max_N`` columns, index ``time_s``."""
        return self._table(self.component_labels, self.component_min, self.component_max, "N", time)

    @staticmethod
    def _table(names: Sequence[str], lo: FloatArray, hi: FloatArray, unit: str, time: Any) -> Any:
        import pandas as pd

        cols: dict[str, FloatArray] = {}
        for j, n in enumerate(names):
            cols[f"{n}_min_{unit}"] = lo[:, j]
            cols[f"{n}_max_{unit}"] = hi[:, j]
        idx = None if time is None else pd.Index(np.asarray(time, np.float64), name="time_s")
        return pd.DataFrame(cols, index=idx)


def solution_bounds(
    problem: StaticOptimizationProblem,
    *,
    solution: Any = None,
    reactions: Any = None,
    muscles: str | Sequence[str] = "all",
    actuators: str = "fixed",
    near_optimal: float | None = None,
    criterion: Criterion | None = None,
    tol: float = 1e-9,
    engine: str = "auto",
) -> SolutionBounds:
    """Bounds of the muscle forces and joint-contact components over the feasible set.

    Parameters
    ----------
    problem
        The static-optimisation problem.
    solution
        Its :class:`~musclesolve.staticopt.solution.Solution` (for ``actuators="fixed"`` and
        ``near_optimal``); solved with ``criterion`` when omitted.
    reactions
        A :class:`~musclesolve.contact.criteria.ReactionMap` of the problem: its components are
        bounded too.
    muscles
        "all" or the names of the muscles to bound (the others are still free variables).
    actuators
        "fixed" (at the solution's controls) or "free" (within their control bounds).
    near_optimal
        ε ≥ 0: only patterns with cost ≤ (1 + ε)·J* (a linear criterion only).
    criterion
        The criterion of ``solution`` / ``near_optimal`` (default Σ a²).
    tol
        HiGHS primal and dual feasibility tolerance [1] (activations are O(1)).
    engine
        "simplex" (the batched simplex of :mod:`musclesolve.staticopt._simplex`, all frames
        and programs at once, block by block), "highs" (HiGHS frame by frame), or "auto":
        the batched simplex where it applies (every free variable bounded, no cost
        constraint), HiGHS for the rest and for any program it leaves unconverged.

    Raises
    ------
    InputError
        Unknown muscles or ``actuators`` mode; ``near_optimal`` with a non-linear criterion; a
        reaction map of another problem.
    """
    if engine not in ("auto", "simplex", "highs"):
        raise InputError(f"engine must be 'auto', 'simplex' or 'highs', not {engine!r}")
    crit = criterion if criterion is not None else SumSquares()
    if actuators not in ("fixed", "free"):
        raise InputError(f"actuators must be 'fixed' or 'free', not {actuators!r}")
    names = problem.muscle_names
    if isinstance(muscles, str):
        if muscles != "all":
            raise InputError(f"muscles must be 'all' or a list of names, not {muscles!r}")
        mi = list(range(len(names)))
    else:
        unknown = [m for m in muscles if m not in names]
        if unknown:
            raise InputError(
                f"muscles {', '.join(map(repr, unknown))} are not in the problem; muscles are "
                + ", ".join(names)
            )
        mi = [names.index(m) for m in muscles]
    fp = base_frame_problem(problem)
    cost_q: FloatArray | None = None
    cost_const: FloatArray | None = None
    if near_optimal is not None:
        if not (np.isfinite(near_optimal) and near_optimal >= 0):
            raise InputError(f"near_optimal must be a fraction ≥ 0, got {near_optimal!r}")
        cfp = crit.build(problem)
        quadratic = cfp.kind == "separable_qp" and cfp.n_vars == fp.n_vars
        if not quadratic and (not cfp.is_lp or cfp.n_vars != fp.n_vars or cfp.G is not None):
            raise InputError(
                f"near_optimal bounds need a linear criterion (e.g. LinearForce) or a separable "
                f"quadratic one (e.g. SumSquares); {crit.describe()} is neither"
            )
        if quadratic:
            return _near_optimal_quadratic(
                problem, cfp, solution, reactions, mi, actuators, float(near_optimal), crit
            )
        cost_q = cfp.q
        cost_const = np.zeros(problem.n_frames) if cfp.const is None else cfp.const
    if solution is None and (actuators == "fixed" or near_optimal is not None):
        from musclesolve.staticopt.solve import solve

        solution = solve(problem, crit)
    nm, na = problem.n_muscles, problem.n_actuators
    nf = problem.n_frames
    lb, ub = fp.lb.copy(), fp.ub.copy()
    if actuators == "fixed" and na:
        x = np.asarray(solution.actuator_controls, dtype=np.float64)
        lb[:, nm:] = x
        ub[:, nm:] = x
    if reactions is not None:
        if reactions.K.shape[:1] != (nf,) or reactions.K.shape[2] != nm + na:
            raise InputError("the reaction map was built for another problem")
        labels = tuple(reactions.labels)
    else:
        labels = ()
    nc = len(labels)
    A = fp.A
    b = fp.b
    fmin = np.full((nf, len(mi)), np.nan)
    fmax = np.full((nf, len(mi)), np.nan)
    cmin = np.full((nf, nc), np.nan)
    cmax = np.full((nf, nc), np.nan)
    status = ["optimal"] * nf
    todo = list(range(nf))
    free = ~np.all(lb == ub, axis=0)
    if engine != "highs" and cost_q is None and np.all(np.isfinite(lb[:, free] + ub[:, free])):
        z0 = None
        if solution is not None:
            z0 = np.concatenate(
                [np.asarray(solution.activations), np.asarray(solution.actuator_controls)], 1
            )
        redo = _simplex_bounds(
            A, b, lb, ub, mi, reactions, problem, fmin, fmax, cmin, cmax, free, z0
        )
        todo = [int(f) for f in np.flatnonzero(redo)]
    elif engine == "simplex":
        raise InputError(
            "engine 'simplex' needs bounded free variables and no cost constraint "
            "(use actuators='fixed', or engine='highs')"
        )

    def result() -> SolutionBounds:
        return SolutionBounds(
            muscle_names=tuple(names[i] for i in mi),
            force_min=fmin,
            force_max=fmax,
            component_labels=labels,
            component_min=cmin,
            component_max=cmax,
            status=tuple(status),
            near_optimal=near_optimal,
        )

    if not todo:
        return result()
    try:
        import highspy
    except ImportError as exc:
        raise SolverError(
            f"frames {todo[:10]} need HiGHS (a cost constraint, unbounded free variables, or "
            "programs the batched simplex did not finish): pip install highspy "
            "(or musclesolve[solvers])"
        ) from exc
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("presolve", "off")  # re-solves start from the previous basis
    # a new objective leaves the basis primal feasible: primal simplex continues from it
    h.setOptionValue("simplex_strategy", 4)
    h.setOptionValue("primal_feasibility_tolerance", tol)
    h.setOptionValue("dual_feasibility_tolerance", tol)
    nv = nm + na
    basis = None
    optimal = highspy.HighsModelStatus.kOptimal
    mi_arr = np.asarray(mi, dtype=np.int64)
    for f in todo:
        Af = A[f]
        rows_used = np.flatnonzero(np.abs(Af).max(axis=1) > 0)
        Ar = Af[rows_used]
        extra = cost_q is not None
        lp = highspy.HighsLp()
        lp.num_col_ = nv
        lp.num_row_ = rows_used.size + int(extra)
        lp.col_cost_ = np.zeros(nv)
        lp.col_lower_ = np.where(np.isfinite(lb[f]), lb[f], -highspy.kHighsInf)
        lp.col_upper_ = np.where(np.isfinite(ub[f]), ub[f], highspy.kHighsInf)
        rl = b[f, rows_used]
        ru = b[f, rows_used]
        M = Ar
        if extra:
            assert cost_q is not None and cost_const is not None and solution is not None
            zs = np.concatenate([solution.activations[f], solution.actuator_controls[f]])
            jstar = float(cost_q[f, :nv] @ zs)
            # ε of the free variables' part of the cost (fixed actuators add a constant)
            vf = lb[f] < ub[f]
            jfree = float(cost_q[f, :nv][vf] @ zs[vf]) + float(cost_const[f])
            M = np.vstack([Ar, cost_q[f, :nv]])
            cap = jstar + float(near_optimal) * abs(jfree)  # type: ignore[arg-type]
            rl = np.append(rl, -highspy.kHighsInf)
            ru = np.append(ru, cap + 1e-12 * (1 + abs(cap)))
        lp.row_lower_ = rl
        lp.row_upper_ = ru
        colsp = _csc(M)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = colsp[0]
        lp.a_matrix_.index_ = colsp[1]
        lp.a_matrix_.value_ = colsp[2]
        h.passModel(lp)
        if basis is not None:
            h.setBasis(basis)
        h.run()
        if h.getModelStatus() != optimal:
            status[f] = h.modelStatusToString(h.getModelStatus()).lower()
            fmin[f] = fmax[f] = np.nan
            cmin[f] = cmax[f] = np.nan
            basis = None
            continue
        z0 = None
        if solution is not None:
            z0 = np.concatenate([solution.activations[f], solution.actuator_controls[f]])
            if np.abs(Af @ z0 - b[f]).max(initial=0.0) > 1e-9 * (1 + np.abs(b[f]).max()):
                z0 = None
        K = None if reactions is None else np.asarray(reactions.K[f], dtype=np.float64)
        amin, amax, cmin[f], cmax[f] = _bound_frame(
            h, f, lb[f], ub[f], np.abs(M).max(axis=0) > 0, mi, K, z0
        )
        if reactions is not None:
            cmin[f] += reactions.k[f]
            cmax[f] += reactions.k[f]
        fmin[f] = amin * problem.strength[f, mi_arr] + problem.passive_force[f, mi_arr]
        fmax[f] = amax * problem.strength[f, mi_arr] + problem.passive_force[f, mi_arr]
        basis = h.getBasis()
    return result()


def _near_optimal_quadratic(
    problem: StaticOptimizationProblem,
    cfp: Any,
    solution: Any,
    reactions: Any,
    mi: Sequence[int],
    actuators: str,
    eps: float,
    crit: Criterion,
) -> SolutionBounds:
    """Bounds within (1 + ε)·J* of a separable quadratic criterion: second-order cone programs
    (Clarabel), one per quantity and frame.

    The cost ½ Σ P_v z_v² + q_v z_v + c ≤ (1 + ε) J* is, completing the square,
    ‖diag(√(P/2)) (z + q/P)‖₂ ≤ √((1 + ε) J* − c + Σ q_v²/(2 P_v)) — a cone constraint beside
    the moment rows and the bounds."""
    import clarabel
    import scipy.sparse as sp

    from musclesolve.staticopt.solve import solve

    if solution is None:
        solution = solve(problem, crit)
    nm, na = problem.n_muscles, problem.n_actuators
    nf = problem.n_frames
    lb, ub = cfp.lb.copy(), cfp.ub.copy()
    if actuators == "fixed" and na:
        lb[:, nm:] = ub[:, nm:] = solution.actuator_controls
    A = cfp.A
    nc = 0 if reactions is None else reactions.K.shape[1]
    out = [np.full((nf, len(mi)), np.nan) for _ in range(2)]
    cout = [np.full((nf, nc), np.nan) for _ in range(2)]
    status = ["optimal"] * nf
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-9
    z_star = np.concatenate([solution.activations, solution.actuator_controls], axis=1)
    jstar = cfp.objective(z_star)
    so_ok = solution.ok
    for f in range(nf):
        if eps == 0.0 and so_ok[f]:
            # J ≤ J* of a strictly convex cost (P > 0) leaves only the optimum: its bounds are
            # the solution itself. (The cone program of radius 0 is degenerate: an interior-point
            # method ends √tol from it, or, by the rounding of J*, "almost solved" just past
            # the 1e-8 acceptance of _cone_min.)
            out[0][f] = out[1][f] = z_star[f, list(mi)]
            if nc:
                cout[0][f] = cout[1][f] = reactions.k[f] + reactions.K[f] @ z_star[f]
            continue
        P, q = cfp.P[f], cfp.q[f]
        const = 0.0 if cfp.const is None else float(cfp.const[f])
        fixed = lb[f] == ub[f]
        free = ~fixed
        zf = lb[f].copy()
        fixed_cost = float(np.sum(0.5 * P[fixed] * zf[fixed] ** 2 + q[fixed] * zf[fixed]))
        shift = q[free] / P[free]
        # ε of the free variables' part of the cost (the fixed actuators add a constant)
        jfree = float(jstar[f]) - fixed_cost
        rad2 = (1 + eps) * jfree - const + float(np.sum(q[free] ** 2 / (2 * P[free])))
        Af = A[f][:, free]
        bf = A[f] @ np.where(fixed, zf, 0.0)
        beq = cfp.b[f] - bf
        nfree = int(free.sum())
        W = np.sqrt(P[free] / 2)
        I = sp.identity(nfree, format="csc")
        Acon = sp.vstack(
            [
                sp.csc_matrix(Af),
                I,
                -I,
                sp.csc_matrix((1, nfree)),
                -sp.diags(W, format="csc"),
            ],
            format="csc",
        )
        bcon = np.concatenate(
            [beq, ub[f, free], -lb[f, free], [np.sqrt(max(rad2, 0.0))], W * shift]
        )
        cones = [
            clarabel.ZeroConeT(Af.shape[0]),
            clarabel.NonnegativeConeT(2 * nfree),
            clarabel.SecondOrderConeT(nfree + 1),
        ]
        idx = np.flatnonzero(free)
        Pz = sp.csc_matrix((nfree, nfree))
        prog = (Pz, Acon, bcon, cones, settings)

        def run(c: FloatArray, prog: tuple[Any, ...] = prog) -> float | None:
            return _cone_min(c, *prog)

        bad = False
        for j, i in enumerate(mi):
            if fixed[i]:
                out[0][f, j] = out[1][f, j] = lb[f, i]
                continue
            c = np.zeros(nfree)
            c[int(np.flatnonzero(idx == i)[0])] = 1.0
            lo_, hi_ = run(c), run(-c)
            if lo_ is None or hi_ is None:
                bad = True
                break
            out[0][f, j], out[1][f, j] = lo_, -hi_
        for j in range(nc):
            if bad:
                break
            K = reactions.K[f, j]
            c = np.ascontiguousarray(K[free])
            k0 = float(reactions.k[f, j] + K[fixed] @ zf[fixed])
            lo_, hi_ = run(c), run(-c)
            if lo_ is None or hi_ is None:
                bad = True
                break
            cout[0][f, j], cout[1][f, j] = lo_ + k0, -hi_ + k0
        if bad:
            status[f] = "cone program not solved"
    S = problem.strength[:, list(mi)]
    Fp = problem.passive_force[:, list(mi)]
    return SolutionBounds(
        muscle_names=tuple(problem.muscle_names[i] for i in mi),
        force_min=out[0] * S + Fp,
        force_max=out[1] * S + Fp,
        component_labels=() if reactions is None else tuple(reactions.labels),
        component_min=cout[0],
        component_max=cout[1],
        status=tuple(status),
        near_optimal=eps,
    )


def _cone_min(
    c: FloatArray, Pz: Any, Acon: Any, bcon: FloatArray, cones: Any, settings: Any
) -> float | None:
    """min c·z of one cone program (Clarabel); None unless solved — or "almost solved" at a
    point that meets the constraints to 1e-8 (equalities relative to ‖b‖, bounds and cone
    absolute): Clarabel reports that at some frames with very weak actuators fixed."""
    import clarabel

    r = clarabel.DefaultSolver(Pz, c, Acon, bcon, cones, settings).solve()
    x = np.asarray(r.x)
    if r.status == clarabel.SolverStatus.AlmostSolved:
        sl = bcon - Acon @ x
        ne = cones[0].dim if hasattr(cones[0], "dim") else None
        n_eq = int(ne) if ne is not None else Acon.shape[0] - 3 * x.size - 1
        nb = 2 * x.size
        eq = np.abs(sl[:n_eq]).max(initial=0.0) <= 1e-8 * (1 + np.abs(bcon[:n_eq]).max(initial=0))
        box = sl[n_eq : n_eq + nb].min(initial=0.0) >= -1e-8
        cone = sl[n_eq + nb] >= np.linalg.norm(sl[n_eq + nb + 1 :]) - 1e-8
        if eq and box and cone:
            return float(c @ x)
    if r.status != clarabel.SolverStatus.Solved:
        return None
    return float(c @ x)


def _simplex_bounds(
    A: FloatArray,
    b: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    mi: Sequence[int],
    reactions: Any,
    problem: StaticOptimizationProblem,
    fmin: FloatArray,
    fmax: FloatArray,
    cmin: FloatArray,
    cmax: FloatArray,
    free: npt.NDArray[np.bool_],
    z0: FloatArray | None = None,
) -> npt.NDArray[np.bool_]:
    """The bounds by the batched simplex, block by block (results written in place); returns
    the frames left to HiGHS (infeasible or unconverged programs).

    The fixed variables (lb = ub: the actuators at the solution's controls) move to the
    right-hand side; the free ones split into independent blocks (the connected components of
    the rows and columns linked by a nonzero of A in any frame; entries below 1e-12 of their
    row's largest, rounding-level moment arms of muscles on dofs they do not cross, are set to
    zero — a change of ≤ 1e-12 relative in the moments). A linear objective splits over the
    blocks: its optimum is the sum of the blocks' optima.
    """
    from musclesolve.staticopt._graph import connected_components
    from musclesolve.staticopt._simplex import phase_one, phase_two

    nf, ne, _nv = A.shape
    strength = problem.strength
    passive = problem.passive_force
    fx = np.flatnonzero(~free)
    fr = np.flatnonzero(free)
    bb = b - np.einsum("fev,fv->fe", A[:, :, fx], lb[:, fx])
    Af = A[:, :, fr].copy()
    Af[np.abs(Af) <= 1e-10 * np.abs(Af).max(initial=0.0)] = 0.0
    pat = np.abs(Af).max(axis=0) > 0  # (ne, n_free)
    rows = np.flatnonzero(pat.any(axis=1))
    redo = np.zeros(nf, dtype=bool)
    empty = np.setdiff1d(np.arange(ne), rows)
    if empty.size:  # rows no free variable enters must hold already
        scale = 1.0 + np.abs(b).max(axis=1)
        redo |= np.abs(bb[:, empty]).max(axis=1) > 1e-9 * scale
    nr, nc_free = rows.size, fr.size
    adj = np.zeros((nr + nc_free, nr + nc_free), dtype=bool)
    adj[:nr, nr:] = pat[rows]
    adj[nr:, :nr] = pat[rows].T
    ncomp, label = connected_components(adj)
    lo_all, hi_all = lb[:, fr], ub[:, fr]
    pos = {int(v): j for j, v in enumerate(fr)}
    comps = reactions is not None
    ncp = 0 if not comps else reactions.K.shape[1]
    # constant parts of the components: the map's constant and the fixed variables
    if comps:
        const = reactions.k + np.einsum("fcv,fv->fc", reactions.K[:, :, fx], lb[:, fx])
        Kfree = reactions.K[:, :, fr]
        cmin[:] = const
        cmax[:] = const
    amin = np.full((nf, len(mi)), np.nan)
    amax = np.full((nf, len(mi)), np.nan)
    for g in range(ncomp):
        rsel = rows[label[:nr] == g]
        csel = np.flatnonzero(label[nr:] == g)
        if csel.size == 0:
            continue
        lo_b, hi_b = lo_all[:, csel], hi_all[:, csel]
        if rsel.size == 0:  # variables in no row: their own bounds
            for j, i in enumerate(mi):
                hit = np.flatnonzero(csel == pos.get(i, -1))
                if hit.size:
                    amin[:, j], amax[:, j] = lo_b[:, hit[0]], hi_b[:, hit[0]]
            if comps:
                c = Kfree[:, :, csel]
                cmin[:] += np.minimum(c * lo_b[:, None], c * hi_b[:, None]).sum(axis=2)
                cmax[:] += np.maximum(c * lo_b[:, None], c * hi_b[:, None]).sum(axis=2)
            continue
        Ab = np.ascontiguousarray(Af[:, rsel][:, :, csel])
        objs: list[tuple[str, int, FloatArray]] = []  # (kind, index, cost over csel)
        for j, i in enumerate(mi):
            hit = np.flatnonzero(csel == pos.get(i, -1))
            if hit.size:
                e = np.zeros(csel.size)
                e[hit[0]] = 1.0
                objs.append(("m", j, e))
        nob = len(objs)
        cobj = []
        if comps:
            cb = Kfree[:, :, csel]  # (nf, ncp, n_b)
            cobj = [j for j in range(ncp) if np.any(cb[:, j] != 0)]
        n_o = nob + len(cobj)
        if n_o == 0:
            continue
        nb_ = csel.size
        C = np.zeros((nf, 2 * n_o, nb_))
        for o, (_, _, e) in enumerate(objs):
            C[:, 2 * o] = e
            C[:, 2 * o + 1] = -e
        for o, j in enumerate(cobj):
            C[:, 2 * (nob + o)] = cb[:, j]
            C[:, 2 * (nob + o) + 1] = -cb[:, j]
        start = phase_one(Ab, bb[:, rsel], lo_b, hi_b)
        feas = start[5]
        # a bound that a known feasible point attains needs no program: the phase-1 vertex
        # (most of its variables sit at a bound) and the static-optimisation solution
        x1 = start[2][:, :nb_]
        at_lo, at_hi = x1 <= lo_b, x1 >= hi_b
        if z0 is not None:
            zb = z0[:, fr[csel]]
            ok0 = np.abs(np.einsum("fmn,fn->fm", Ab, zb) - bb[:, rsel]).max(axis=1) <= 1e-9 * (
                1.0 + np.abs(bb[:, rsel]).max(axis=1)
            )
            at_lo |= ok0[:, None] & (zb <= lo_b)
            at_hi |= ok0[:, None] & (zb >= hi_b)
        need = np.ones((nf, 2 * n_o), dtype=bool)
        val = np.zeros((nf, 2 * n_o))
        for o, (_, _, e) in enumerate(objs):
            i = int(np.argmax(e))
            need[:, 2 * o] = ~at_lo[:, i]
            need[:, 2 * o + 1] = ~at_hi[:, i]
            val[:, 2 * o] = lo_b[:, i]
            val[:, 2 * o + 1] = -hi_b[:, i]
        fk, ok = np.nonzero(need)
        Ck = C[fk, ok]
        x, conv_k = phase_two(start, bb[:, rsel], lo_b, Ck, fk)
        val[fk, ok] = np.einsum("kn,kn->k", Ck, x)
        conv = np.ones((nf, 2 * n_o), dtype=bool)
        conv[fk, ok] = conv_k
        redo |= ~feas | ~conv.all(axis=1)
        for o, (_, j, _) in enumerate(objs):
            amin[:, j] = val[:, 2 * o]
            amax[:, j] = -val[:, 2 * o + 1]
        for o, j in enumerate(cobj):
            cmin[:, j] += val[:, 2 * (nob + o)]
            cmax[:, j] -= val[:, 2 * (nob + o) + 1]
    for j, i in enumerate(mi):
        if i not in pos:  # a fixed muscle (lb = ub)
            amin[:, j] = amax[:, j] = lb[:, i]
        fmin[:, j] = amin[:, j] * strength[:, i] + passive[:, i]
        fmax[:, j] = amax[:, j] * strength[:, i] + passive[:, i]
    return redo


def _bound_frame(
    h: Any,
    f: int,
    lo: FloatArray,
    hi: FloatArray,
    used: npt.NDArray[np.bool_],
    mi: Sequence[int],
    K: FloatArray | None,
    z0: FloatArray | None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The bound programs of one frame, on the HiGHS model ``h`` (solved once, feasible):
    (min, max) of the activations ``mi`` and of K·z (n_components)."""
    import highspy

    nv = lo.size
    optimal = highspy.HighsModelStatus.kOptimal
    # bounds attained by a feasible point seen so far (each program's vertex, the solution's
    # point): their programs need no solve — most variables of a vertex sit at a bound
    at_lo = ~used.copy()  # in no row: its own bounds
    at_hi = ~used.copy()
    idx = np.arange(nv, dtype=np.int32)

    def seen(z: FloatArray) -> None:
        at_lo[:] |= z <= lo
        at_hi[:] |= z >= hi

    def run(c: FloatArray, sense: Any) -> float:
        h.changeObjectiveSense(sense)
        h.changeColsCost(nv, idx, c)
        h.run()
        if h.getModelStatus() != optimal:
            raise SolverError(
                f"HiGHS: {h.modelStatusToString(h.getModelStatus())} at frame {f} of a "
                "feasible bound program"
            )
        seen(np.asarray(h.getSolution().col_value))
        return float(h.getInfo().objective_function_value)

    seen(np.asarray(h.getSolution().col_value))
    if z0 is not None:
        seen(z0)
    mn, mx = highspy.ObjSense.kMinimize, highspy.ObjSense.kMaximize
    amin = np.empty(len(mi))
    amax = np.empty(len(mi))
    for j, i in enumerate(mi):
        c = np.zeros(nv)
        c[i] = 1.0
        amin[j] = lo[i] if at_lo[i] else run(c, mn)
        amax[j] = hi[i] if at_hi[i] else run(c, mx)
    nc = 0 if K is None else K.shape[0]
    cmin = np.empty(nc)
    cmax = np.empty(nc)
    for j in range(nc):
        assert K is not None
        c = np.ascontiguousarray(K[j])
        cmin[j] = run(c, mn)
        cmax[j] = run(c, mx)
    return amin, amax, cmin, cmax


def _csc(M: FloatArray) -> tuple[npt.NDArray[np.int32], npt.NDArray[np.int32], FloatArray]:
    """Column-wise sparse form of a dense matrix (start, index, value)."""
    nz = M != 0
    counts = nz.sum(axis=0)
    start = np.zeros(M.shape[1] + 1, dtype=np.int32)
    np.cumsum(counts, out=start[1:])
    _, row = np.nonzero(nz.T)  # column by column, rows ascending
    return start, row.astype(np.int32), np.ascontiguousarray(M.T[nz.T])
