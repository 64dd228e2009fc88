"""Compiled (Numba) kernel: points with derivatives moved between a body's frame and ground.

:func:`rotate_lanes` is what :func:`musclesolve.model.wrapping.path._to_ground` and
``_to_local`` compute on jets (value and k directional derivatives) with the body's rotation,
``sum_of(R * x[:, None, :], axis=2) + p`` and ``sum_of(R * (x - p)[:, :, None], axis=1)``: the
same products and sums in the same order (the rotation's rows or columns summed first to
last), in one pass instead of a dozen numpy operations on (n, 3, 3, k) arrays. Numba compiles
it on first use and caches it on disk (the package's build compiles it in advance,
``setup.py``). The same statements in C (``_frames_kernel.c``) run instead
when the compiled-function cache has them (``_native``): edit the two together.
"""

from __future__ import annotations

import numba

#: the kernels, compiled into the package by its build (setup.py)
KERNELS = ("rotate_lanes",)


def signature(name: str) -> object:
    """The one signature compiled for each kernel (C-contiguous float64 arrays)."""
    from numba import types

    a2, a3, a4 = (types.Array(types.float64, d, "C") for d in (2, 3, 4))
    return types.void(a3, a4, a2, a3, a2, a3, types.boolean, a2, a3)


@numba.njit(cache=True, nogil=True)
def rotate_lanes(rv, rd, xv, xd, pv, pd, to_local, out_v, out_d):  # pragma: no cover
    """Per lane n, with R = (rv, rd) (n, 3, 3) and its derivatives (n, 3, 3, k), x and p
    (n, 3) with (n, 3, k):

    - ``to_local`` False: out = R x + p (``Σ_j R[i, j] x[j]``, then + p);
    - ``to_local`` True: out = Rᵀ (x − p) (``y = x − p``, then ``Σ_j R[j, i] y[j]``).

    Derivatives by the product rule as the jets form them, ``dR·x + R·dx`` per term, summed
    in the same order as the values."""
    n = rv.shape[0]
    k = rd.shape[3]
    for ln in range(n):
        y0, y1, y2 = xv[ln, 0], xv[ln, 1], xv[ln, 2]
        if to_local:
            y0, y1, y2 = y0 - pv[ln, 0], y1 - pv[ln, 1], y2 - pv[ln, 2]
        for i in range(3):
            if to_local:
                r0, r1, r2 = rv[ln, 0, i], rv[ln, 1, i], rv[ln, 2, i]
            else:
                r0, r1, r2 = rv[ln, i, 0], rv[ln, i, 1], rv[ln, i, 2]
            s = r0 * y0
            s = s + r1 * y1
            s = s + r2 * y2
            if not to_local:
                s = s + pv[ln, i]
            out_v[ln, i] = s
            for c in range(k):
                if to_local:
                    dy0, dy1, dy2 = (
                        xd[ln, 0, c] - pd[ln, 0, c],
                        xd[ln, 1, c] - pd[ln, 1, c],
                        xd[ln, 2, c] - pd[ln, 2, c],
                    )
                    dr0, dr1, dr2 = rd[ln, 0, i, c], rd[ln, 1, i, c], rd[ln, 2, i, c]
                else:
                    dy0, dy1, dy2 = xd[ln, 0, c], xd[ln, 1, c], xd[ln, 2, c]
                    dr0, dr1, dr2 = rd[ln, i, 0, c], rd[ln, i, 1, c], rd[ln, i, 2, c]
                t = dr0 * y0 + r0 * dy0
                t = t + (dr1 * y1 + r1 * dy1)
                t = t + (dr2 * y2 + r2 * dy2)
                if not to_local:
                    t = t + pd[ln, i, c]
                out_d[ln, i, c] = t
