"""Generalized cross-validatory smoothing splines (Woltring's GCVSPL), as OpenSim uses them.

Woltring (1986) fits the natural spline s of order 2m (degree 2m − 1, knots at the data abscissae)
that minimises

    Σ_i w_i (y_i − s(x_i))²  +  p ∫ (s^(m)(t))² dt

with the smoothing parameter p chosen by one of four criteria (``mode``): 1 = p given,
2 = generalized cross-validation, 3 = known error variance ``val``, 4 = known residual degrees of
freedom ``val``. Outside [x_1, x_n] the spline is the polynomial of degree m − 1 that continues it
(natural boundary conditions s^(j) = 0 for j = m … 2m − 2 at both ends).

OpenSim calls it through Simbody's ``SplineFitter``: ``GCVSpline(degree, n, x, y)`` and
``GCVSplineSet(5, storage)`` use the default error variance 0, i.e. ``fitFromErrorVariance(degree,
x, y, 0.0)`` → GCVSPL mode 3 with val = 0. With val = 0 the mode-3 criterion is the mean squared
residual, which decreases with p, so Woltring's search halves p from 1/el until p·el < 1e-15 and
ends at p = 1e-15/el (``el`` is Woltring's matrix-norm scale): effectively the interpolating natural
spline. :func:`gcvspl` takes that end point directly for mode 3 with val = 0 (the search reaches it
unless round-off in a residual that is already ~1e-16 of the data stops it one halving early; the
fitted values then differ by ~1e-15 relative).

This is an independent numpy implementation written from the algorithm of GCVSPL (BASIS, PREP,
SPLC, BANDET, BANSOL, TRINV, SPLDER; Woltring 1986, as translated in Simbody's ``gcvspl.cpp``);
the evaluation (:meth:`GCVSpline.__call__`) is vectorised over evaluation points and columns.

Reference: H. J. Woltring (1986), "A FORTRAN package for generalized, cross-validatory spline
smoothing and differentiation", Advances in Engineering Software 8(2):104–113.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError

__all__ = ["GCVSpline", "gcvspl"]

FloatArray = npt.NDArray[np.float64]

_EPS = 1e-15  # GCVSPL's relative bound on p·el (c_b6 in gcvspl.f)


@dataclasses.dataclass(frozen=True)
class GCVSpline:
    """A fitted GCVSPL spline (one or several columns sharing the abscissae).

    Attributes
    ----------
    x
        (n,) knots = data abscissae, strictly increasing.
    coefficients
        (n, k) Woltring's spline coefficients, one column per fitted data column.
    half_order
        m: the spline has degree 2m − 1 (3 → quintic, 2 → cubic).
    p
        (k,) smoothing parameter used for each column (as GCVSPL reports it in WK(4)).
    """

    x: FloatArray
    coefficients: FloatArray
    half_order: int
    p: FloatArray

    @property
    def degree(self) -> int:
        """Degree 2m − 1 of the spline."""
        return 2 * self.half_order - 1

    def __call__(self, t: npt.ArrayLike, derivative: int = 0) -> FloatArray:
        """Evaluate the spline or one of its derivatives.

        Parameters
        ----------
        t
            (n_t,) evaluation points [units of x]; points outside [x_1, x_n] get the natural
            polynomial extrapolation (as GCVSPL's SPLDER).
        derivative
            Order of the derivative (0 = value). Orders ≥ 2m are identically zero.

        Returns
        -------
        (n_t, k) values [units of y / units of x^derivative].
        """
        return _splder(derivative, self.half_order, self.x, self.coefficients, t)


def _basis(m: int, x: list[float]) -> tuple[list[list[float]], float]:
    """Woltring's BASIS: the band B[l][j], j = −(m−1)…(m−1), of the basis at the knots, and bl."""
    n = len(x) - 1  # x is 1-based: x[0] unused
    off = m - 1
    B = [[0.0] * (2 * m - 1) for _ in range(n + 2)]
    if m == 1:
        for i in range(1, n + 1):
            B[i][off] = 1.0
        return B, 1.0
    mm1, mp1, m2 = m - 1, m + 1, 2 * m
    qoff = m - 1  # q(1−m : m) stored at q[j + qoff]
    for l in range(1, n + 1):
        q = [0.0] * (2 * m)
        q[mm1 + qoff] = 1.0
        if l != 1 and l != n:
            q[mm1 + qoff] = 1.0 / (x[l + 1] - x[l - 1])
        arg = x[l]
        for i in range(3, m2 + 1):
            ir = mp1 - i
            v = q[ir + qoff]
            if l < i:
                for j in range(l + 1, i + 1):
                    u = v
                    v = q[ir + 1 + qoff]
                    q[ir + qoff] = u + (x[j] - arg) * v
                    ir += 1
            j1 = max(l - i + 1, 1)
            j2 = min(l - 1, n - i)
            if j1 <= j2:
                if i < m2:
                    for j in range(j1, j2 + 1):
                        y = x[i + j]
                        u = v
                        v = q[ir + 1 + qoff]
                        q[ir + qoff] = u + (v - u) * (y - arg) / (y - x[j])
                        ir += 1
                else:
                    for j in range(j1, j2 + 1):
                        u = v
                        v = q[ir + 1 + qoff]
                        q[ir + qoff] = (arg - x[j]) * u + (x[i + j] - arg) * v
                        ir += 1
            nmip1 = n - i + 1
            if nmip1 < l:
                for j in range(nmip1, l):
                    u = v
                    v = q[ir + 1 + qoff]
                    q[ir + qoff] = (arg - x[j]) * u + v
                    ir += 1
        for j in range(-mm1, mm1 + 1):
            B[l][j + off] = q[j + qoff]
    for i in range(1, mm1 + 1):
        for k in range(i, mm1 + 1):
            B[i][-k + off] = 0.0
            B[n + 1 - i][k + off] = 0.0
    bl = sum(abs(B[i][k]) for i in range(1, n + 1) for k in range(2 * m - 1)) / n
    return B, bl


def _prep(m: int, x: list[float], w: list[float]) -> tuple[list[list[float]], float]:
    """Woltring's PREP: the band WE[i][k], k = −m…m, of the penalty matrix, and el."""
    n = len(x) - 1
    m2, mp1, m2m1, m2p1 = 2 * m, m + 1, 2 * m - 1, 2 * m + 1
    nm = n - m
    we = [0.0] * (m2p1 * n + 1)  # 1-based flat storage of WE(−m:m, n)
    f1 = -1.0
    if m != 1:
        for i in range(2, m + 1):
            f1 = -f1 * i
        for i in range(mp1, m2m1 + 1):
            f1 *= i
    i1, i2, jm = 1, m, mp1
    for j in range(1, n + 1):
        inc = m2p1
        if j > nm:
            f1 = -f1
            f = f1
        elif j < mp1:
            inc = 1
            f = f1
        else:
            f = f1 * (x[j + m] - x[j - m])
        if j > mp1:
            i1 += 1
        if i2 < n:
            i2 += 1
        jj = jm
        ff = f
        y = x[i1]
        i1p1 = i1 + 1
        for i in range(i1p1, i2 + 1):
            ff /= y - x[i]
        we[jj] = ff
        jj += m2
        i2m1 = i2 - 1
        if i1p1 <= i2m1:
            for l in range(i1p1, i2m1 + 1):
                ff = f
                y = x[l]
                for i in range(i1, l):
                    ff /= y - x[i]
                for i in range(l + 1, i2 + 1):
                    ff /= y - x[i]
                we[jj] = ff
                jj += m2
        ff = f
        y = x[i2]
        for i in range(i1, i2m1 + 1):
            ff /= y - x[i]
        we[jj] = ff
        jj += m2
        jm += inc
    kl = 1
    n2m = m2p1 * n + 1
    for i in range(1, m + 1):
        ku = kl + m - i
        for k in range(kl, ku + 1):
            we[k] = 0.0
            we[n2m - k] = 0.0
        kl += m2p1
    jj = 0
    el = 0.0
    for i in range(1, n + 1):
        wi = w[i]
        for _ in range(m2p1):
            jj += 1
            we[jj] /= wi
            el += abs(we[jj])
    el /= n
    WE = [[0.0] * m2p1 for _ in range(n + 2)]
    for i in range(1, n + 1):
        for k in range(m2p1):
            WE[i][k] = we[(i - 1) * m2p1 + k + 1]
    return WE, el


def _bandet(E: list[list[float]], m: int, n: int) -> None:
    """Woltring's BANDET: LU decomposition (no pivoting) of a band matrix, in place.

    E[i][k + m] holds element (i, i + k), k = −m…m.
    """
    for i in range(1, n + 1):
        Ei = E[i]
        di = Ei[m]
        mi = min(m, i - 1)
        if mi >= 1:
            for k in range(1, mi + 1):
                di -= Ei[-k + m] * E[i - k][k + m]
            Ei[m] = di
        lm = min(m, n - i)
        for l in range(1, lm + 1):
            El = E[i + l]
            dl = El[-l + m]
            km = min(m - l, i - 1)
            if km >= 1:
                du = Ei[l + m]
                for k in range(1, km + 1):
                    du -= Ei[-k + m] * E[i - k][l + k + m]
                    dl -= El[-l - k + m] * E[i - k][k + m]
                Ei[l + m] = du
            El[-l + m] = dl / di


def _bansol(E: list[list[float]], y: FloatArray, m: int, n: int) -> FloatArray:
    """Woltring's BANSOL: solve with the factors of :func:`_bandet`; y (n, k) → c (n, k)."""
    c = np.array(y, dtype=np.float64, copy=True)
    for i in range(1, n):  # rows 2..n (1-based) → index i
        Ei = E[i + 1]
        for l in range(1, min(m, i) + 1):
            c[i] -= Ei[-l + m] * c[i - l]
    c[n - 1] /= E[n][m]
    for i in range(n - 2, -1, -1):
        Ei = E[i + 1]
        for l in range(1, min(m, n - 1 - i) + 1):
            c[i] -= Ei[l + m] * c[i + l]
        c[i] /= Ei[m]
    return c


def _trinv(WE: list[list[float]], E: list[list[float]], m: int, n: int) -> float:
    """Woltring's TRINV: trace(WE · E⁻¹) from the central 2m+1 bands of E⁻¹ (E factored)."""
    E[n][m] = 1.0 / E[n][m]
    for i in range(n - 1, 0, -1):
        mi = min(m, n - i)
        dd = 1.0 / E[i][m]
        for k in range(1, mi + 1):
            E[n][k + m] = E[i][k + m] * dd
            E[1][-k + m] = E[k + i][-k + m]
        dd += dd
        for j in range(mi, 0, -1):
            du = 0.0
            dl = 0.0
            for k in range(1, mi + 1):
                du -= E[n][k + m] * E[i + k][j - k + m]
                dl -= E[1][-k + m] * E[i + j][k - j + m]
            E[i][j + m] = du
            E[j + i][-j + m] = dl
            dd -= E[n][j + m] * dl + E[1][-j + m] * du
        E[i][m] = 0.5 * dd
    dd = 0.0
    for i in range(1, n + 1):
        for k in range(-min(m, i - 1), min(m, n - i) + 1):
            dd += WE[i][k + m] * E[k + i][-k + m]
    for k in range(1, m + 1):
        E[n][k + m] = 0.0
        E[1][-k + m] = 0.0
    return dd


def _system(
    B: list[list[float]], WE: list[list[float]], m: int, n: int, dp: float
) -> list[list[float]]:
    """B + dp·WE in band storage (E[i][k + m])."""
    E = [[0.0] * (2 * m + 1) for _ in range(n + 2)]
    for i in range(1, n + 1):
        for l in range(-min(m, i - 1), min(m, n - i) + 1):
            if abs(l) == m:
                E[i][l + m] = dp * WE[i][l + m]
            else:
                E[i][l + m] = B[i][l + m - 1] + dp * WE[i][l + m]
    return E


def _residual_ms(
    B: list[list[float]], c: FloatArray, y: FloatArray, w: FloatArray, m: int
) -> float:
    """Mean squared weighted residual Σ w_i (Σ_l B_il c_{i+l} − y_i)² / (n·k)."""
    n = y.shape[0]
    Bm = np.asarray(B[1 : n + 1], dtype=np.float64)  # (n, 2m−1)
    fit = np.zeros_like(y)
    for j, l in enumerate(range(-(m - 1), m)):
        lo, hi = max(0, -l), min(n, n - l)
        fit[lo:hi] += Bm[lo:hi, j : j + 1] * c[lo + l : hi + l]
    r = fit - y
    return float(np.sum(r * r * w[:, None]) / (n * y.shape[1]))


def _splc(
    B: list[list[float]],
    WE: list[list[float]],
    el: float,
    y: FloatArray,
    w: FloatArray,
    m: int,
    mode: int,
    val: float,
    p: float,
) -> tuple[float, FloatArray, float]:
    """Woltring's SPLC for one p: returns (criterion, coefficients, p as reported in WK(4))."""
    n = y.shape[0]
    dp = p
    p_rep = p
    if p * el < _EPS:
        dp = _EPS / el
        p_rep = 0.0
    if p * el * _EPS > 1.0:
        dp = 1.0 / (el * _EPS)
        p_rep = dp
    E = _system(B, WE, m, n, dp)
    _bandet(E, m, n)
    c = _bansol(E, y, m, n)
    trace = _trinv(WE, E, m, n) * dp
    trn = trace / n
    esn = _residual_ms(B, c, y, w, m)
    if mode == 3:
        crit = esn - val * (trn * 2.0 - 1.0)
    elif mode == 2:
        crit = (esn / trn) / trn
    elif mode == 4:
        crit = abs(trace - val)
    else:
        crit = 0.0
    return crit, c, p_rep


def _search(
    B: list[list[float]],
    WE: list[list[float]],
    el: float,
    y: FloatArray,
    w: FloatArray,
    m: int,
    mode: int,
    val: float,
) -> tuple[FloatArray, float]:
    """GCVSPL's search for p (labels L20–L100 of gcvspl.f): bracketing, then golden section."""

    def f(r: float) -> tuple[float, float]:
        crit, _, prep = _splc(B, WE, el, y, w, m, mode, val, r)
        return crit, prep

    r1 = 1.0 / el
    r2 = 2.0 * r1
    gf2, _ = f(r2)
    done = False
    while True:  # L40: decrease p while the criterion decreases
        gf1, prep = f(r1)
        if gf1 > gf2:
            break
        if prep <= 0.0:
            done = True
            break
        r2, gf2 = r1, gf1
        r1 /= 2.0
    if not done:
        r3 = 2.0 * r2  # L50/L60: increase p until the criterion rises
        while True:
            gf3, prep = f(r3)
            if gf3 > gf2:
                break
            if prep >= 999999999999999.88:
                r1 = r3
                done = True
                break
            r2, gf2 = r3, gf3
            r3 *= 2.0
    if not done:
        r2, gf2 = r3, gf3  # L70: golden section between r1 and r2
        alpha = (r2 - r1) / 1.618033983
        r4 = r1 + alpha
        r3 = r2 - alpha
        gf3, _ = f(r3)
        gf4, _ = f(r4)
        while True:
            if gf3 <= gf4:
                r2, gf2 = r4, gf4
                err = (r2 - r1) / (r1 + r2)
                if err * err + 1.0 == 1.0 or err <= 1e-6:
                    break
                r4, gf4 = r3, gf3
                alpha /= 1.618033983
                r3 = r2 - alpha
                gf3, _ = f(r3)
            else:
                r1, gf1 = r3, gf3
                err = (r2 - r1) / (r1 + r2)
                if err * err + 1.0 == 1.0 or err <= 1e-6:
                    break
                r3, gf3 = r4, gf4
                alpha /= 1.618033983
                r4 = r1 + alpha
                gf4, _ = f(r4)
        r1 = 0.5 * (r1 + r2)
    _, c, prep = _splc(B, WE, el, y, w, m, mode, val, r1)
    return c, prep


def gcvspl(
    x: npt.ArrayLike,
    y: npt.ArrayLike,
    *,
    half_order: int = 3,
    mode: int = 3,
    val: float = 0.0,
    weights: npt.ArrayLike | None = None,
) -> GCVSpline:
    """Fit Woltring's GCVSPL natural smoothing spline to each column of ``y``.

    Parameters
    ----------
    x
        (n,) strictly increasing abscissae (times [s]).
    y
        (n,) or (n, k) data; each column is fitted on its own (as OpenSim's GCVSplineSet does).
    half_order
        m: degree 2m − 1 (3 = quintic, OpenSim's ``GCVSplineSet(5, ·)``; 2 = cubic, OpenSim's
        ExternalForce splines).
    mode, val
        GCVSPL's smoothing criterion: 1 = p = ``val``; 2 = generalized cross-validation
        (``val`` unused); 3 = known error variance ``val`` (OpenSim's default: 0 → the
        interpolating natural spline); 4 = known residual degrees of freedom ``val``.
    weights
        (n,) positive data weights w_i (default 1, as OpenSim).

    Returns
    -------
    GCVSpline
        The fitted spline; evaluate it and its derivatives by calling it.

    Raises
    ------
    InputError
        Fewer than 2m points, abscissae not strictly increasing, non-finite data, bad mode/val.
    """
    xa = np.asarray(x, dtype=np.float64).reshape(-1)
    ya = np.asarray(y, dtype=np.float64)
    if ya.ndim == 1:
        ya = ya.reshape(-1, 1)
    if ya.ndim != 2 or ya.shape[0] != xa.size:
        raise InputError(f"gcvspl: y has shape {ya.shape}, expected ({xa.size},) or ({xa.size}, k)")
    m = int(half_order)
    n = xa.size
    if m < 1:
        raise InputError(f"gcvspl: half_order must be ≥ 1, got {half_order}")
    if n < 2 * m:
        raise InputError(f"gcvspl: a spline of degree {2 * m - 1} needs ≥ {2 * m} points, got {n}")
    if np.any(np.diff(xa) <= 0):
        bad = int(np.argmax(np.diff(xa) <= 0))
        raise InputError(f"gcvspl: abscissae must increase strictly; x[{bad + 1}] ≤ x[{bad}]")
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ya))):
        raise InputError("gcvspl: x and y must be finite (no NaN or inf)")
    if mode not in (1, 2, 3, 4):
        raise InputError(f"gcvspl: mode must be 1, 2, 3 or 4, got {mode}")
    if (mode in (1, 3) and val < 0) or (mode == 4 and not 0 <= val <= n - m):
        raise InputError(f"gcvspl: val = {val} is out of range for mode {mode}")
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.size != n or np.any(w <= 0):
        raise InputError("gcvspl: weights must be n positive numbers")
    xl = [0.0, *xa.tolist()]
    B, bl = _basis(m, xl)
    WE, el = _prep(m, xl, [0.0, *w.tolist()])
    el /= bl
    k = ya.shape[1]
    if (mode == 3 and val == 0.0) or mode == 1:
        # One p for all columns: mode 1 uses val; mode 3 with val = 0 ends at p·el = 1e-15.
        p = val if mode == 1 else 0.5 * _EPS / el
        dp = p
        p_rep = p
        if p * el < _EPS:
            dp, p_rep = _EPS / el, 0.0
        if p * el * _EPS > 1.0:
            dp = p_rep = 1.0 / (el * _EPS)
        coef = _solve(B, WE, m, n, dp, ya)
        return GCVSpline(xa, coef, m, np.full(k, p_rep))
    cols = []
    ps = []
    for j in range(k):
        c, prep = _search(B, WE, el, ya[:, j : j + 1], w, m, mode, val)
        cols.append(c[:, 0])
        ps.append(prep)
    return GCVSpline(xa, np.stack(cols, axis=1), m, np.asarray(ps))


def _solve(
    B: list[list[float]], WE: list[list[float]], m: int, n: int, dp: float, y: FloatArray
) -> FloatArray:
    """Solve (B + dp·WE) c = y for all columns at once (:func:`_band_solve`)."""
    E = dp * np.asarray(WE[1 : n + 1], dtype=np.float64)  # (n, 2m+1): element (i, i + l)
    E[:, 1:-1] += np.asarray(B[1 : n + 1], dtype=np.float64)  # as _system: B + dp·WE
    return _band_solve(E, m, y)


#: rows per diagonal block of :func:`_band_solve` (measured on the trials' fits, n = 421–5091,
#: k = 18–39 columns: 24–64 within 15 %, 64 the fastest; 8 is 1.7× slower at n = 5091)
_BLOCK = 64


def _band_solve(E: FloatArray, m: int, y: FloatArray) -> FloatArray:
    """Solve the band system M c = y, M (n, n) with m bands each side, for the k columns of y.

    ``E`` (n, 2m + 1): E[i, l + m] = M[i, i + l] (entries outside M ignored). Numpy only (no
    SciPy import on the path of a trial): M is cut into diagonal blocks of ``_BLOCK`` rows,
    block-tridiagonal since m ≤ ``_BLOCK``, and solved by block LU without pivoting between
    blocks (the block Thomas algorithm: one LAPACK solve with partial pivoting per diagonal
    block, n/``_BLOCK`` of them, then the back substitution). GCVSPL's own BANDET/BANSOL
    decompose M without any pivoting (all its leading principal minors are nonzero), so its
    block LU exists as well. O(n·(_BLOCK² + _BLOCK·k)) operations.
    """
    n = E.shape[0]
    k = y.shape[1]
    s = max(_BLOCK, m)
    nb = -(-n // s)
    N = nb * s
    i = np.repeat(np.arange(n), 2 * m + 1)
    j = i + np.tile(np.arange(-m, m + 1), n)
    inside = (j >= 0) & (j < n)
    i, j, v = i[inside], j[inside], E.reshape(-1)[inside]
    bi, bj, ri, rj = i // s, j // s, i % s, j % s
    D = np.zeros((nb, s, s))  # diagonal blocks (rows past n: identity)
    C = np.zeros((nb, m, m))  # block b's first m rows × block b − 1's last m columns
    F = np.zeros((nb, s, m))  # block b's rows × block b + 1's first m columns (last m rows)
    same, low, up = bi == bj, bj < bi, bj > bi
    D[bi[same], ri[same], rj[same]] = v[same]
    C[bi[low], ri[low], rj[low] - (s - m)] = v[low]
    F[bi[up], ri[up], rj[up]] = v[up]
    pad = np.arange(n, N)
    D[pad // s, pad % s, pad % s] = 1.0
    R = np.zeros((nb, s, m + k))  # right-hand sides of the block solves: [F_b, y_b]
    R[:, :, :m] = F
    Y = np.zeros((N, k))
    Y[:n] = y
    R[:, :, m:] = Y.reshape(nb, s, k)
    X = np.empty((nb, s, m + k))  # D'_b⁻¹ [F_b, y'_b] (D'_b: the Schur complement)
    top = slice(s - m, s)
    for b in range(nb):
        if b:
            Wt = X[b - 1, top]  # last m rows of D'_{b−1}⁻¹ [F_{b−1}, y'_{b−1}]
            upd = C[b] @ Wt
            D[b, :m, :m] -= upd[:, :m]
            R[b, :m, m:] -= upd[:, m:]
        X[b] = np.linalg.solve(D[b], R[b])
    c = X[:, :, m:]
    for b in range(nb - 2, -1, -1):
        c[b] -= X[b, :, :m] @ c[b + 1, :m]
    return np.ascontiguousarray(c.reshape(N, k)[:n])


def _splder(ider: int, m: int, x: FloatArray, c: FloatArray, t_in: npt.ArrayLike) -> FloatArray:
    """GCVSPL's SPLDER, vectorised over evaluation points (rows) and columns.

    Divided differences of the coefficients for the derivative, then de Boor's recurrence on the
    knots x, where knots beyond either end are at ±infinity (the natural-spline limit).
    """
    t = np.asarray(t_in, dtype=np.float64).reshape(-1)
    n = x.size
    kcols = c.shape[1]
    m2 = 2 * m
    k = m2 - ider
    if ider < 0:
        raise InputError(f"spline derivative order must be ≥ 0, got {ider}")
    if k < 1:
        return np.zeros((t.size, kcols))
    # l: number of knots ≤ t (GCVSPL's SEARCH: x[l] ≤ t < x[l+1], 0 before x_1, n from x_n on).
    lv = np.searchsorted(x, t, side="right")
    T = t.size
    x1 = np.concatenate([[np.nan], x])  # 1-based
    cpad = np.concatenate([np.zeros((m2 + 1, kcols)), c, np.zeros((m2 + 1, kcols))])
    # q[.., j] for j = 1..2m holds coefficient c[l + j − m] (1-based), zero outside 1..n.
    q = np.zeros((T, m2 + 1, kcols))
    for j in range(1, m2 + 1):
        idx = lv + j - m  # 1-based coefficient index
        q[:, j] = cpad[idx + m2]  # cpad row r ↔ coefficient r − m2 (1-based)

    def knot(ix: npt.NDArray[np.int64]) -> FloatArray:
        return x1[np.clip(ix, 1, n)]

    if ider > 0:
        ml0 = m2 - lv  # ml after "ml += m2" (ml = −l + 2m)
        jl = lv + 1 - m2
        ii = np.full(T, n - m2)
        for i in range(1, ider + 1):
            jl = jl + 1
            ii = ii + 1
            j1 = np.maximum(1, jl)
            j2 = np.minimum(lv, ii)
            mi = m2 - i
            qn = q.copy()
            # q[jm] = (q[jm] − q[jm−1]) / (x[j+mi] − x[j]) for j in j1..j2, jm = ml + j
            for jm in range(1, m2 + 1):
                jv = jm - ml0
                ok = (jv >= j1) & (jv <= j2) & (jm >= 2)
                if not np.any(ok):
                    continue
                den = knot(jv + mi) - knot(jv)
                den = np.where(ok, den, 1.0)
                upd = (q[:, jm] - q[:, jm - 1]) / den[:, None]
                qn[:, jm] = np.where(ok[:, None], upd, q[:, jm])
            # if jl < 1: q[j] = −q[j−1] for j in i+1..ml
            neg = jl < 1
            qd = qn.copy()  # the negation runs downwards in SPLDER: it reads unshifted values
            for j in range(i + 1, m2 + 1):
                ok = neg & (j <= ml0)
                if np.any(ok):
                    qn[:, j] = np.where(ok[:, None], -qd[:, j - 1], qn[:, j])
            q = qn
        q[:, 1 : k + 1] = q[:, 1 + ider : k + 1 + ider].copy()
    nk = n - k
    for i in range(1, k):
        nki = nk + i
        ki = k - i
        # positions ir = k, k−1, …, i+1 paired with virtual knot index jv = l, l−1, …
        for r in range(k - i):
            ir = k - r
            jv = lv - r
            hi_inf = jv > nki  # upper knot x[jv + ki] beyond x_n
            lo_inf = jv <= 0  # lower knot x[jv] before x_1
            lo = knot(jv)
            hi = knot(jv + ki)
            a = q[:, ir]
            b = q[:, ir - 1]
            tt = t[:, None]
            interior = ~(hi_inf | lo_inf)
            den = np.where(interior, hi - lo, 1.0)[:, None]
            v_int = a + (hi[:, None] - tt) * (b - a) / den
            v_right = b + (tt - lo[:, None]) * a
            v_left = a + (hi[:, None] - tt) * b
            q[:, ir] = np.where(hi_inf[:, None], v_right, np.where(lo_inf[:, None], v_left, v_int))
    z = q[:, k]
    if ider > 0:
        z = z * float(math.prod(range(k, m2)))
    return np.asarray(z, dtype=np.float64)
