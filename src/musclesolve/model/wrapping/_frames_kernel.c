/* Points with derivatives moved between a body's frame and ground, as C: rotate_lanes of
   _frames_kernel.py statement for statement (the same floating-point operations in the same
   order), for the compiled-function cache (model/wrapping/_native.py). Compiled with
   -ffp-contract=off, so that the results equal the Numba kernel's bit for bit
   (tests/test_wrapping_native_ellipsoid.py). Edit the two together.
   Ported from _frames_kernel.py of sha256 280773354e6e61c8 (its first 16 hex digits; a test
   compares them: update it with the port). */

/* rv (n, 3, 3), rd (n, 3, 3, k), xv, pv, out_v (n, 3), xd, pd, out_d (n, 3, k):
   to_local 0: out = R x + p; to_local 1: out = R^T (x - p); derivatives by the product rule.
   Inlined with a constant to_local (rotate_lanes), so that each direction's loops are
   compiled without its tests (measured: 150 -> 121 us for 2000 lanes, k = 13; Numba 152) */
static inline __attribute__((always_inline)) void rotate_impl(
    long n, long k, const double *rv, const double *rd, const double *xv, const double *xd,
    const double *pv, const double *pd, const int to_local, double *out_v, double *out_d) {
    for (long ln = 0; ln < n; ln++) {
        const double *R = rv + 9 * ln, *dR = rd + 9 * k * ln;
        const double *x = xv + 3 * ln, *dx = xd + 3 * k * ln;
        const double *p = pv + 3 * ln, *dp = pd + 3 * k * ln;
        double y0 = x[0], y1 = x[1], y2 = x[2];
        if (to_local) {
            y0 = y0 - p[0];
            y1 = y1 - p[1];
            y2 = y2 - p[2];
        }
        for (int i = 0; i < 3; i++) {
            /* element (row, column) of R: to_local takes column i, else row i */
            int e0 = to_local ? i : 3 * i, st = to_local ? 3 : 1;
            int e1 = e0 + st, e2 = e0 + 2 * st;
            double r0 = R[e0], r1 = R[e1], r2 = R[e2];
            double s = r0 * y0;
            s = s + r1 * y1;
            s = s + r2 * y2;
            if (!to_local) s = s + p[i];
            out_v[3 * ln + i] = s;
            for (long c = 0; c < k; c++) {
                double dy0, dy1, dy2;
                if (to_local) {
                    dy0 = dx[c] - dp[c];
                    dy1 = dx[k + c] - dp[k + c];
                    dy2 = dx[2 * k + c] - dp[2 * k + c];
                } else {
                    dy0 = dx[c];
                    dy1 = dx[k + c];
                    dy2 = dx[2 * k + c];
                }
                double dr0 = dR[e0 * k + c], dr1 = dR[e1 * k + c], dr2 = dR[e2 * k + c];
                double t = dr0 * y0 + r0 * dy0;
                t = t + (dr1 * y1 + r1 * dy1);
                t = t + (dr2 * y2 + r2 * dy2);
                if (!to_local) t = t + pd[3 * k * ln + i * k + c];
                out_d[3 * k * ln + i * k + c] = t;
            }
        }
    }
}

void rotate_lanes(long n, long k, const double *rv, const double *rd, const double *xv,
                  const double *xd, const double *pv, const double *pd, int to_local,
                  double *out_v, double *out_d) {
    if (to_local)
        rotate_impl(n, k, rv, rd, xv, xd, pv, pd, 1, out_v, out_d);
    else
        rotate_impl(n, k, rv, rd, xv, xd, pv, pd, 0, out_v, out_d);
}
