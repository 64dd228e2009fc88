"""The canonical per-frame optimisation problem that every backend solves.

Variables z = [a (muscle activations), x (actuator controls), e (auxiliary, e.g. the bound t of
min/max)], for every frame f::

    minimise   ½ Σ_v P_fv z_v² + Σ_v q_fv z_v + Σ_v C_fv |z_v|^p          (p ≠ 2, optional)
    subject to A_f z = b_f,   G_f z ≤ h_f (optional),   lb_f ≤ z ≤ ub_f

A criterion (:mod:`musclesolve.staticopt.criteria`) turns a :class:`StaticOptimizationProblem` into
one of these; a backend solves it. Maths names (P, q, A, b, G, h, lb, ub) are used on purpose, as in
qpsolvers.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from musclesolve.staticopt import _accel

__all__ = ["FrameProblem"]


@dataclass(frozen=True, eq=False)
class FrameProblem:
    """A batch of per-frame convex problems (see the module docstring).

    Shapes: ``P, q, lb, ub, C`` (n_frames, n_vars); ``A`` (n_frames, n_eq, n_vars); ``b``
    (n_frames, n_eq); ``G`` (n_frames, n_ineq, n_vars) and ``h`` (n_frames, n_ineq) or None;
    ``p`` the exponent of the ``C`` terms (None: no such term); ``const`` (n_frames,) a constant
    added to the objective; ``A_abs_max`` (n_eq, n_vars) max over the frames of |A| if known.
    """

    P: np.ndarray
    q: np.ndarray
    A: np.ndarray
    b: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    G: np.ndarray | None = None
    h: np.ndarray | None = None
    p: float | None = None
    C: np.ndarray | None = None
    const: np.ndarray | None = None
    n_muscles: int = 0
    n_actuators: int = 0
    #: (n_eq, n_vars) max over the frames of |A|, when the builder computed it on the way
    #: (the batched solver's sparsity pattern); None otherwise
    A_abs_max: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(self.A.shape[0])

    @property
    def n_eq(self) -> int:
        return int(self.A.shape[1])

    @property
    def n_vars(self) -> int:
        return int(self.A.shape[2])

    @property
    def n_ineq(self) -> int:
        return 0 if self.G is None else int(self.G.shape[1])

    @property
    def kind(self) -> str:
        """``"separable_qp"`` (P > 0 everywhere, no inequality rows, no power terms), ``"qp"``
        (convex quadratic, possibly an LP), or ``"nlp"`` (power terms)."""
        if self.p is not None and self.C is not None and np.any(self.C != 0):
            return "nlp"
        if self.G is None and bool(np.all(self.P > 0)):
            return "separable_qp"
        return "qp"

    @property
    def is_lp(self) -> bool:
        return self.kind != "nlp" and bool(np.all(self.P == 0))

    def subset(self, mask: np.ndarray) -> FrameProblem:
        """The frames selected by a boolean mask or index array."""

        def s(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[mask]

        return replace(
            self,
            P=self.P[mask],
            q=self.q[mask],
            A=self.A[mask],
            b=self.b[mask],
            lb=self.lb[mask],
            ub=self.ub[mask],
            G=s(self.G),
            h=s(self.h),
            C=s(self.C),
            const=s(self.const),
            A_abs_max=None,
        )

    def objective(self, z: np.ndarray) -> np.ndarray:
        """Objective value per frame at z (n_frames, n_vars)."""
        val = np.sum(0.5 * self.P * z * z + self.q * z, axis=1)
        if self.p is not None and self.C is not None:
            val = val + np.sum(self.C * np.abs(z) ** self.p, axis=1)
        if self.const is not None:
            val = val + self.const
        return val

    def gradient(self, z: np.ndarray) -> np.ndarray:
        """Gradient of the objective at z (n_frames, n_vars)."""
        g = self.P * z + self.q
        if self.p is not None and self.C is not None:
            g = g + self.C * self.p * np.abs(z) ** (self.p - 1.0) * np.sign(z)
        return g

    def elastic(self, weight: float) -> FrameProblem:
        """The same frames with a free slack s_j on every equality row and cost weight·s_j².

        ``A z + s = b`` can always be met, and for a large ``weight`` the solution is the
        least-violation solution (min ‖A z − b‖² over the bounds) with the criterion as a
        tie-break. The slacks are appended after the other variables.
        """
        nf, ne, _ = self.A.shape
        eye = np.broadcast_to(np.eye(ne), (nf, ne, ne))

        def pad(a: np.ndarray, v: float) -> np.ndarray:
            return np.concatenate([a, np.full((nf, ne), v)], axis=1)

        G = None
        if self.G is not None:
            G = np.concatenate([self.G, np.zeros((nf, self.G.shape[1], ne))], axis=2)
        return replace(
            self,
            P=pad(self.P, 2.0 * weight),
            q=pad(self.q, 0.0),
            A=np.concatenate([self.A, eye], axis=2),
            lb=pad(self.lb, -np.inf),
            ub=pad(self.ub, np.inf),
            G=G,
            C=None if self.C is None else pad(self.C, 0.0),
            A_abs_max=None,
        )

    def kkt_residual(self, z: np.ndarray, lam: np.ndarray | None = None) -> np.ndarray:
        """KKT residual per frame: max of the equality residual ‖Az − b‖∞, the bound violation
        and the stationarity/dual-sign residual of ∇f − Aᵀλ (λ estimated by least squares on the
        variables off their bounds when not given). NaN (not defined) when there are inequality
        rows G z ≤ h."""
        nf = self.n_frames
        if self.G is not None:
            return np.full(nf, np.nan)
        kernel = (
            _accel.kernel("kkt_residuals")
            if lam is not None and (self.p is None or self.C is None)
            else None
        )
        if kernel is not None and lam is not None:
            out = np.empty(nf)
            f64 = np.float64
            kernel(
                *(np.ascontiguousarray(x, dtype=f64) for x in (self.A, self.b, self.P, self.q)),
                *(np.ascontiguousarray(x, dtype=f64) for x in (self.lb, self.ub, z, lam)),
                out,
            )
            return out
        primal = _row_max(np.abs(np.einsum("fev,fv->fe", self.A, z) - self.b))
        grad = self.gradient(z)
        span = self.ub - self.lb
        tolb = 1e-7 * np.maximum(np.where(np.isfinite(span), span, 1.0), 1.0)
        at_lo = z <= self.lb + tolb
        at_hi = z >= self.ub - tolb
        free = ~(at_lo | at_hi)
        if lam is None:
            Af = self.A * free[:, None, :]
            lam = np.einsum(
                "fev,fv->fe", np.linalg.pinv(np.transpose(Af, (0, 2, 1)), rcond=1e-12), grad * free
            )
        r = grad - np.einsum("fev,fe->fv", self.A, lam)
        # per variable, the stationarity/dual-sign violation (|r| when free, −r at the lower bound
        # only, r at the upper bound only, none when fixed at both) and the bound violations
        # lb − z, z − ub; negative values are cut by the reduction's initial 0
        viol = np.where(free, np.abs(r), np.where(at_lo, -r, r))
        viol[at_lo & at_hi] = 0.0
        np.maximum(viol, self.lb - z, out=viol)
        np.maximum(viol, z - self.ub, out=viol)
        return np.maximum(primal, _row_max(viol))


def _row_max(x: np.ndarray) -> np.ndarray:
    """max(0, max_j x[f, j]) per row f of a (n_frames, k) array (a reduction over the frames axis
    of its transposed copy: several times faster than ``x.max(axis=1)`` for small k)."""
    return np.ascontiguousarray(x.T).max(axis=0, initial=0.0)
