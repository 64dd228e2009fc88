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
SPLC, BANDET, BANSOL, TRINV, SPLDER; Woltring 1986, as translated in Simbody's ``gcvspl.cpp``).
BASIS and PREP run for all knots at once (numpy over the knots, each element computed with
GCVSPL's operations in GCVSPL's order, so bitwise what the Fortran loops give), the system is
solved for all columns at once, and the evaluation (:meth:`GCVSpline.__call__`) is vectorised
over evaluation points and columns. The search for p (modes 2, 4, and 3 with val > 0) still
runs BANDET, BANSOL and TRINV as element loops; OpenSim's splines (mode 3, val = 0) skip it.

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


def _basis(m: int, x: npt.ArrayLike) -> tuple[FloatArray, float]:
    """Woltring's BASIS: the band B[l, j + m − 1], j = −(m−1)…(m−1), of the basis at the knots,
    and bl = Σ|B| / n.

    ``x`` is 1-based (x[0] unused), as in GCVSPL; B has rows 0…n + 1, rows 0 and n + 1 zero.
    BASIS runs, for each knot l, recurrences over i = 3…2m on the vector q(1−m…m), each step
    replacing q(ir) by a function of the old q(ir) and q(ir + 1); here every knot takes its
    step at once (numpy over l), each lane with the case (three loops of BASIS) and the knot
    index j that its own loop bounds give at that step. The operations and their order per
    element are BASIS's, so the result is bitwise the loop's; bl is summed in the loop's order
    (``np.cumsum``, sequential).
    """
    xa = np.asarray(x, dtype=np.float64)
    n = xa.size - 1
    off = m - 1
    B = np.zeros((n + 2, 2 * m - 1))
    if m == 1:
        B[1 : n + 1, off] = 1.0
        return B, 1.0
    m2 = 2 * m
    lv = np.arange(1, n + 1)
    arg = xa[1:]

    def knot(j: npt.NDArray[np.int64]) -> FloatArray:
        return xa[np.clip(j, 1, n)]  # lanes whose j is out of range are not selected

    q = np.zeros((n, m2))  # q(1−m…m) at columns 0…2m−1
    q[:, m2 - 2] = 1.0
    q[1 : n - 1, m2 - 2] = 1.0 / (xa[3 : n + 1] - xa[1 : n - 1])
    for i in range(3, m2 + 1):
        a = np.maximum(i - lv, 0)  # 1st loop (l < i): j = l + 1 … i
        j1 = np.maximum(lv - i + 1, 1)
        j2 = np.minimum(lv - 1, n - i)
        b = np.maximum(j2 - j1 + 1, 0)  # 2nd loop: j = j1 … j2
        nmip1 = n - i + 1
        c = np.maximum(lv - nmip1, 0)  # 3rd loop (n − i + 1 < l): j = n − i + 1 … l − 1
        if np.any(a + b + c > i - 1):  # the steps stay inside q(1−m…m)
            raise AssertionError("BASIS: more steps than q holds")
        old = q.copy()
        for s in range(i - 1):  # step s writes q(ir), ir = m + 1 − i + s (column 2m − i + s)
            col = m2 - i + s
            u = old[:, col]
            v = old[:, col + 1]
            in_a = s < a
            in_b = ~in_a & (s < a + b)
            in_c = ~in_a & ~in_b & (s < a + b + c)
            ja = lv + 1 + s
            jb = j1 + s - a
            jc = nmip1 + s - a - b
            new_a = u + (knot(ja) - arg) * v
            if i < m2:
                y = knot(i + jb)
                den = np.where(in_b, y - knot(jb), 1.0)
                new_b = u + (v - u) * (y - arg) / den
            else:
                new_b = (arg - knot(jb)) * u + (knot(i + jb) - arg) * v
            new_c = (arg - knot(jc)) * u + v
            q[:, col] = np.where(in_a, new_a, np.where(in_b, new_b, np.where(in_c, new_c, u)))
    B[1 : n + 1] = q[:, : m2 - 1]
    for i in range(1, m):
        for k in range(i, m):
            B[i, -k + off] = 0.0
            B[n + 1 - i, k + off] = 0.0
    bl = float(np.cumsum(np.abs(B[1 : n + 1]).reshape(-1))[-1]) / n
    return B, bl


def _prep(m: int, x: npt.ArrayLike, w: npt.ArrayLike) -> tuple[FloatArray, float]:
    """Woltring's PREP: the band WE[i, k + m], k = −m…m, of the penalty matrix, and el.

    ``x`` and ``w`` are 1-based (element 0 unused); WE has rows 0…n + 1, rows 0 and n + 1
    zero. PREP's column j holds, for the knots l = max(1, j − m) … min(n, j + m) of its
    window, f_j / Π_{i ≠ l} (x_l − x_i) (divided in increasing i, as PREP), stored at
    WE[l, j − l + m]; f_j = f₁·(x_{j+m} − x_{j−m}) inside, f₁ for j ≤ m, ±f₁ alternating
    for j > n − m, f₁ = (−1)^m·(2m − 1)!/… as PREP. All columns at once (numpy over j), the
    same operations in the same order per element: bitwise PREP's loop; el summed in the
    loop's order (``np.cumsum``).
    """
    xa = np.asarray(x, dtype=np.float64)
    wa = np.asarray(w, dtype=np.float64)
    n = xa.size - 1
    m2p1 = 2 * m + 1
    mp1, nm = m + 1, n - m
    f1 = -1.0
    if m != 1:
        for i in range(2, m + 1):
            f1 = -f1 * i
        for i in range(mp1, 2 * m):
            f1 *= i
    jv = np.arange(1, n + 1)
    inner = (jv >= mp1) & (jv <= nm)
    inner_f = f1 * (xa[np.clip(jv + m, 1, n)] - xa[np.clip(jv - m, 1, n)])
    tail_f = np.where((jv - nm) % 2 == 1, -f1, f1)  # f₁ negated at every j > n − m
    f = np.where(jv > nm, tail_f, np.where(inner, inner_f, f1))
    i1 = np.maximum(jv - m, 1)
    i2 = np.minimum(jv + m, n)
    p = np.arange(m2p1)
    lw = i1[:, None] + p  # (n, 2m+1): the window's knots l
    valid = lw <= i2[:, None]
    xl = xa[np.minimum(lw, n)]
    ff = np.repeat(f[:, None], m2p1, axis=1)
    for r in range(m2p1):
        ir = i1 + r
        ok = valid & (ir <= i2)[:, None] & (p != r)
        ff /= np.where(ok, xl - xa[np.minimum(ir, n)][:, None], 1.0)
    WE = np.zeros((n + 2, m2p1))
    WE[lw[valid], (jv[:, None] - lw + m)[valid]] = ff[valid]
    for i in range(1, m + 1):  # entries outside the matrix (never written: already zero)
        WE[i, : m - i + 1] = 0.0
        WE[n + 1 - i, m + i :] = 0.0
    WE[1 : n + 1] /= wa[1 : n + 1, None]
    el = float(np.cumsum(np.abs(WE[1 : n + 1]).reshape(-1))[-1]) / n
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


def _trinv(WE_band: FloatArray, E: list[list[float]], m: int, n: int) -> float:
    """Woltring's TRINV: trace(WE · E⁻¹) from the central 2m+1 bands of E⁻¹ (E factored)."""
    WE: list[list[float]] = WE_band.tolist()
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


def _band(B: FloatArray, WE: FloatArray, m: int, n: int, dp: float) -> FloatArray:
    """B + dp·WE in band storage, (n + 2, 2m + 1): row i, column k + m holds element (i, i + k)
    of the matrix (1-based rows; rows 0 and n + 1 and the entries outside the matrix zero)."""
    E = np.zeros((n + 2, 2 * m + 1))
    E[1 : n + 1] = dp * WE[1 : n + 1]
    E[1 : n + 1, 1:-1] += B[1 : n + 1]
    i = np.arange(1, n + 1)[:, None] + np.arange(-m, m + 1)
    E[1 : n + 1][(i < 1) | (i > n)] = 0.0
    return E


def _system(B: FloatArray, WE: FloatArray, m: int, n: int, dp: float) -> list[list[float]]:
    """:func:`_band` as lists (E[i][k + m]), for the element-wise loops of :func:`_bandet`,
    :func:`_bansol` and :func:`_trinv`."""
    E: list[list[float]] = _band(B, WE, m, n, dp).tolist()
    return E


def _residual_ms(B: FloatArray, c: FloatArray, y: FloatArray, w: FloatArray, m: int) -> float:
    """Mean squared weighted residual Σ w_i (Σ_l B_il c_{i+l} − y_i)² / (n·k)."""
    n = y.shape[0]
    Bm = B[1 : n + 1]  # (n, 2m−1)
    fit = np.zeros_like(y)
    for j, l in enumerate(range(-(m - 1), m)):
        lo, hi = max(0, -l), min(n, n - l)
        fit[lo:hi] += Bm[lo:hi, j : j + 1] * c[lo + l : hi + l]
    r = fit - y
    return float(np.sum(r * r * w[:, None]) / (n * y.shape[1]))


def _splc(
    B: FloatArray,
    WE: FloatArray,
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
    B: FloatArray,
    WE: FloatArray,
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
    xl = np.concatenate([[0.0], xa])  # 1-based, as GCVSPL
    B, bl = _basis(m, xl)
    WE, el = _prep(m, xl, np.concatenate([[0.0], w]))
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


def _solve(B: FloatArray, WE: FloatArray, m: int, n: int, dp: float, y: FloatArray) -> FloatArray:
    """Solve (B + dp·WE) c = y for all columns at once (:func:`_band_solve`)."""
    return _band_solve(_band(B, WE, m, n, dp)[1 : n + 1], m, y)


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
    knots x, where knots beyond either end are at ±infinity (the natural-spline limit). Points
    whose recurrence reaches no knot beyond the ends (2m − 1 ≤ l ≤ n − 2m + 1, l the number of
    knots ≤ t) take :func:`_splder_interior`, the others :func:`_splder_general`; both do
    SPLDER's operations in its order, so every point gets the same bits either way.
    """
    t = np.asarray(t_in, dtype=np.float64).reshape(-1)
    kcols = c.shape[1]
    if ider < 0:
        raise InputError(f"spline derivative order must be ≥ 0, got {ider}")
    if 2 * m - ider < 1:
        return np.zeros((t.size, kcols))
    # l: number of knots ≤ t (GCVSPL's SEARCH: x[l] ≤ t < x[l+1], 0 before x_1, n from x_n on).
    lv = np.searchsorted(x, t, side="right")
    inner = (lv >= 2 * m - 1) & (lv <= x.size - 2 * m + 1)
    if not np.any(inner):
        return _splder_general(ider, m, x, c, t, lv)
    if np.all(inner):
        return _splder_interior(ider, m, x, c, t, lv)
    z = np.empty((t.size, kcols))
    z[inner] = _splder_interior(ider, m, x, c, t[inner], lv[inner])
    z[~inner] = _splder_general(ider, m, x, c, t[~inner], lv[~inner])
    return z


def _splder_interior(
    ider: int, m: int, x: FloatArray, c: FloatArray, t: FloatArray, lv: npt.NDArray[np.intp]
) -> FloatArray:
    """SPLDER at points with 2m − 1 ≤ l ≤ n − 2m + 1 (``lv``: knots ≤ t): every knot its
    recurrences use is a data abscissa, so no lane needs the cases at the ends; (2m + 1, T, k)
    layout, updated in place in the order that reads each value before it is overwritten."""
    m2 = 2 * m
    k = m2 - ider
    q = np.empty((m2 + 1, t.size, c.shape[1]))
    # q[j] for j = 1..2m holds coefficient c[l + j − m] (1-based) = c[lv + j − m − 1].
    q[1:] = c[lv[None, :] + np.arange(1 - m - 1, m2 - m)[:, None]]
    buf = np.empty(q.shape[1:])
    for i in range(1, ider + 1):
        mi = m2 - i
        for jm in range(m2, i, -1):  # downwards: q[jm − 1] still holds the previous order
            jv = lv + jm - m2  # knot index j (1-based): x[j + mi] − x[j]
            den = x[jv + mi - 1] - x[jv - 1]
            np.subtract(q[jm], q[jm - 1], out=q[jm])
            np.divide(q[jm], den[:, None], out=q[jm])
    if ider > 0:
        q[1 : k + 1] = q[1 + ider : k + 1 + ider].copy()
    for i in range(1, k):
        ki = k - i
        for r in range(k - i):  # ir = k, k−1, …, i+1 reads q[ir − 1] before it is updated
            ir = k - r
            jv = lv - r
            lo = x[jv - 1]
            hi = x[jv + ki - 1]
            # q[ir] ← a + (hi − t)·(b − a)/(hi − lo), a = q[ir], b = q[ir − 1]
            np.subtract(q[ir - 1], q[ir], out=buf)
            np.multiply((hi - t)[:, None], buf, out=buf)
            np.divide(buf, (hi - lo)[:, None], out=buf)
            np.add(q[ir], buf, out=q[ir])
    z = q[k]
    if ider > 0:
        z = z * float(math.prod(range(k, m2)))
    return np.asarray(z, dtype=np.float64)


def _splder_general(
    ider: int, m: int, x: FloatArray, c: FloatArray, t: FloatArray, lv: npt.NDArray[np.intp]
) -> FloatArray:
    """SPLDER at any points (``lv``: knots ≤ t), knots beyond either end at ±infinity."""
    n = x.size
    kcols = c.shape[1]
    m2 = 2 * m
    k = m2 - ider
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
