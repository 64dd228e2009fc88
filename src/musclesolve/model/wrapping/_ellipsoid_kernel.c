/* The ellipsoid's kernels as C: the functions of _ellipsoid_kernel.py statement for statement
   (the same floating-point operations in the same order, the same libm functions), for the
   compiled-function cache (model/wrapping/_native.py). Compiled with -ffp-contract=off (no
   fused multiply-add), so that the results equal the Numba kernels' bit for bit
   (tests/test_wrapping_native_ellipsoid.py). Edit the two together.

   np.linalg.inv of the tangent-point iteration is what Numba's np.linalg.inv is: LAPACK's
   dgetrf then dgetri (the workspace queried first) on the matrix in column order, the
   library's functions passed in by the caller (the LAPACK Numba calls, that of SciPy), with
   Numba's checks: a matrix with a NaN or an infinity, or singular, stops the kernel with a
   status (Numba raises LinAlgError there).
   Ported from _ellipsoid_kernel.py of sha256 9c7c07ff73e06821 (its first 16 hex digits; a test
   compares them: update it with the port). */

#include <math.h>
#include <stdlib.h>

#define ELLIPSOID_TINY_ 1e-8 /* WrapEllipsoid.cpp: ssq threshold of calcTangentPoint */

typedef void (*getrf_t)(int *, int *, double *, int *, int *, int *);
typedef void (*getri_t)(int *, double *, int *, int *, double *, int *, int *);

/* Python's max(x, y): y when y > x, else x */
static double max2(double x, double y) { return (y > x) ? y : x; }

/* Numba's x ** n for a constant integer n >= 0 (binary exponentiation, numbers.py) */
static double powi(double x, int n) {
    double r = 1.0;
    while (n != 0) {
        if (n & 1) r = r * x;
        n >>= 1;
        x = x * x;
    }
    return r;
}

void closest_point_general_lanes(long n, const double *a, const double *uvw, double *out,
                                 unsigned char *done, double *t_out) {
    double a20 = a[0] * a[0], a21 = a[1] * a[1], a22 = a[2] * a[2];
    double amax = max2(a[0], max2(a[1], a[2]));
    for (long i = 0; i < n; i++) {
        double u = uvw[3 * i], v = uvw[3 * i + 1], w = uvw[3 * i + 2];
        double a2u2 = a20 * u * u, b2v2 = a21 * v * v, c2w2 = a22 * w * w;
        double x0 = u / a[0], x1 = v / a[1], x2 = w / a[2];
        double t;
        if (x0 * x0 + x1 * x1 + x2 * x2 < 1.0)
            t = 0.0;
        else
            t = amax * sqrt(u * u + v * v + w * w);
        out[3 * i] = NAN;
        out[3 * i + 1] = NAN;
        out[3 * i + 2] = NAN;
        done[i] = 0;
        for (int it = 0; it < 64; it++) {
            double P = t + a20, Q = t + a21, R = t + a22;
            double P2 = P * P, Q2 = Q * Q, R2 = R * R;
            double f = P2 * Q2 * R2 - a2u2 * Q2 * R2 - b2v2 * P2 * R2 - c2w2 * P2 * Q2;
            if (fabs(f) < 1e-09) {
                out[3 * i] = a20 * u / P;
                out[3 * i + 1] = a21 * v / Q;
                out[3 * i + 2] = a22 * w / R;
                done[i] = 1;
                break;
            }
            double PQ = P * Q, PR = P * R, QR = Q * R, PQR = P * Q * R;
            double fp = 2.0 * (PQR * (QR + PR + PQ) - a2u2 * QR * (Q + R) - b2v2 * PR * (P + R) -
                               c2w2 * PQ * (P + Q));
            t = t - f / fp;
        }
        t_out[i] = t;
    }
}

/* _residuals: the four equations of calcTangentPoint at (r, d1) and their derivatives;
   r, p, m, a, vs (3,), dr, dp, dvs (3, k), dd1, dvs4 (k,); e (4,), de (4, k) */
static void residuals(long k, const double *r, const double *dr, double d1, const double *dd1,
                      const double *p, const double *dp, const double *m, const double *a,
                      const double *vs, const double *dvs, double vs4, const double *dvs4,
                      double *e, double *de) {
    double e0 = vs[0] * r[0] + vs[1] * r[1] + vs[2] * r[2] + vs4;
    double s1 = 0.0;
    for (int i = 0; i < 3; i++) {
        double t = (r[i] - m[i]) / a[i];
        s1 += t * t;
    }
    double a0 = a[0] * a[0], a1_ = a[1] * a[1], a2_ = a[2] * a[2];
    double n0 = 2.0 * (r[0] - m[0]) / a0;
    double n1 = 2.0 * (r[1] - m[1]) / a1_;
    double n2 = 2.0 * (r[2] - m[2]) / a2_;
    double e2 = n0 * r[0] + n1 * r[1] + n2 * r[2] + d1;
    double e3 = n0 * p[0] + n1 * p[1] + n2 * p[2] + d1;
    e[0] = e0;
    e[1] = s1 - 1.0;
    e[2] = e2;
    e[3] = e3;
    for (long j = 0; j < k; j++) {
        double dr0 = dr[j], dr1 = dr[k + j], dr2 = dr[2 * k + j];
        de[j] = dvs[j] * r[0] + vs[0] * dr0 + dvs[k + j] * r[1] + vs[1] * dr1 +
                dvs[2 * k + j] * r[2] + vs[2] * dr2 + dvs4[j];
        double dn0 = 2.0 * dr0 / a0, dn1 = 2.0 * dr1 / a1_, dn2 = 2.0 * dr2 / a2_;
        de[k + j] = n0 * dr0 + n1 * dr1 + n2 * dr2;
        de[2 * k + j] = (dn0 * r[0] + n0 * dr0 + dn1 * r[1] + n1 * dr1 + dn2 * r[2] + n2 * dr2) +
                        dd1[j];
        de[3 * k + j] = (dn0 * p[0] + n0 * dp[j] + dn1 * p[1] + n1 * dp[k + j] + dn2 * p[2] +
                         n2 * dp[2 * k + j]) +
                        dd1[j];
    }
}

/* _unit: u = x/|x| (zero where |x| = 0) and its derivative; x, u (3,), dx, du (3, k) */
static void unit3(long k, const double *x, const double *dx, double *u, double *du) {
    double n = sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    if (n > 0.0) {
        for (int i = 0; i < 3; i++) u[i] = x[i] / n;
        for (long j = 0; j < k; j++) {
            double dn = (x[0] * dx[j] + x[1] * dx[k + j] + x[2] * dx[2 * k + j]) / n;
            for (int i = 0; i < 3; i++) du[i * k + j] = (dx[i * k + j] - u[i] * dn) / n;
        }
    } else {
        for (int i = 0; i < 3; i++) {
            u[i] = x[i] * 0.0;
            for (long j = 0; j < k; j++) du[i * k + j] = dx[i * k + j] * 0.0;
        }
    }
}

/* Numba's np.linalg.inv of the 4 x 4 row-major M into Mi (row-major): 0, or 1 (a NaN or an
   infinity in M), 2 (singular), 3 (no memory for dgetri's workspace) */
static int inv4(const double *M, double *Mi, getrf_t getrf, getri_t getri) {
    double acpy[16];
    int ipiv[4], n = 4, lda = 4, info = 0, lwork = -1;
    for (int i = 0; i < 16; i++)
        if (!isfinite(M[i])) return 1;
    for (int i = 0; i < 4; i++)
        for (int c = 0; c < 4; c++) acpy[c * 4 + i] = M[i * 4 + c];
    getrf(&n, &n, acpy, &lda, ipiv, &info);
    if (info != 0) return 2;
    double query;
    getri(&n, acpy, &lda, ipiv, &query, &lwork, &info);
    lwork = (int)query;
    if (lwork < 4) lwork = 4;
    double stack[512];
    double *work = lwork <= 512 ? stack : malloc(sizeof(double) * (size_t)lwork);
    if (work == NULL) return 3;
    getri(&n, acpy, &lda, ipiv, work, &lwork, &info);
    if (work != stack) free(work);
    if (info != 0) return 2;
    for (int i = 0; i < 4; i++)
        for (int c = 0; c < 4; c++) Mi[i * 4 + c] = acpy[c * 4 + i];
    return 0;
}

/* tangent_points_lanes: every lane's tangent point; r1 (n, 3), dr1 (n, 3, k) updated in place.
   p1 (n, 3), dp1 (n, 3, k), vs (n, 3), dvs (n, 3, k), vs4 (n,), dvs4 (n, k), m, a (3,).
   Returns 0, or inv4's status (the lane it stopped at in *bad_lane). */
int tangent_points_lanes(long n, long k, const double *p1, const double *dp1, double *r1,
                         double *dr1, const double *vs, const double *dvs, const double *vs4,
                         const double *dvs4, const double *m, const double *a, void *getrf_p,
                         void *getri_p, long *bad_lane) {
    getrf_t getrf = (getrf_t)getrf_p;
    getri_t getri = (getri_t)getri_p;
    long kk = k > 0 ? k : 1;
    /* de dv dvt (4k), dJ dJJ dM (16k), dx3 dp1m du (3k), dd1 ddd (k) */
    double *buf = malloc(sizeof(double) * (size_t)(3 * 4 * kk + 3 * 16 * kk + 3 * 3 * kk + 2 * kk));
    if (buf == NULL) return 3;
    double *de = buf, *dv = de + 4 * kk, *dvt = dv + 4 * kk, *dJ = dvt + 4 * kk;
    double *dJJ = dJ + 16 * kk, *dM = dJJ + 16 * kk, *dx3 = dM + 16 * kk, *dp1m = dx3 + 3 * kk;
    double *du = dp1m + 3 * kk, *dd1 = du + 3 * kk, *ddd = dd1 + kk;
    double e[4], J[16], JJ[16], M[16], Mi[16], v[4], vt[4], y[4], dy[4], x3[3], p1m[3], u[3];
    double a2[3] = {a[0] * a[0], a[1] * a[1], a[2] * a[2]};
    int status = 0;
    for (long ln = 0; ln < n && status == 0; ln++) {
        const double *p = p1 + 3 * ln, *dp = dp1 + 3 * k * ln;
        double *r = r1 + 3 * ln, *dr = dr1 + 3 * k * ln;
        const double *w = vs + 3 * ln, *dw = dvs + 3 * k * ln, *dw4 = dvs4 + k * ln;
        double w4 = vs4[ln];
        double alpha = 0.01;
        double d1 = 0.0;
        for (int i = 0; i < 3; i++) d1 -= 2.0 * (r[i] - m[i]) / a2[i] * r[i];
        for (long j = 0; j < k; j++) {
            double s = 0.0;
            for (int i = 0; i < 3; i++)
                s += 2.0 * dr[i * k + j] / a2[i] * r[i] + 2.0 * (r[i] - m[i]) / a2[i] * dr[i * k + j];
            dd1[j] = -s;
        }
        residuals(k, r, dr, d1, dd1, p, dp, m, a, w, dw, w4, dw4, e, de);
        double ssq = e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3];
        double ssqo = ssq;
        int nit = 0;
        for (int i = 0; i < 3; i++) {
            x3[i] = p[i] - m[i];
            for (long j = 0; j < k; j++) dx3[i * k + j] = dp[i * k + j];
        }
        unit3(k, x3, dx3, p1m, dp1m);
        while (ssq > ELLIPSOID_TINY_ && nit < 50) {
            nit += 1;
            for (int i = 0; i < 3; i++) { /* J[i, c], dJ[i, c, j] */
                J[i * 4] = w[i];
                J[i * 4 + 1] = 2.0 * (r[i] - m[i]) / a2[i];
                J[i * 4 + 2] = 2.0 * (2.0 * r[i] - m[i]) / a2[i];
                J[i * 4 + 3] = 2.0 * p[i] / a2[i];
                for (long j = 0; j < k; j++) {
                    dJ[(i * 4) * k + j] = dw[i * k + j];
                    dJ[(i * 4 + 1) * k + j] = 2.0 * dr[i * k + j] / a2[i];
                    dJ[(i * 4 + 2) * k + j] = 2.0 * (2.0 * dr[i * k + j]) / a2[i];
                    dJ[(i * 4 + 3) * k + j] = 2.0 * dp[i * k + j] / a2[i];
                }
            }
            J[12] = 0.0;
            J[13] = 0.0;
            J[14] = 1.0;
            J[15] = 1.0;
            for (long q = 12 * k; q < 16 * k; q++) dJ[q] = 0.0;
            for (int i = 0; i < 3; i++) {
                x3[i] = p[i] - r[i];
                for (long j = 0; j < k; j++) dx3[i * k + j] = dp[i * k + j] - dr[i * k + j];
            }
            unit3(k, x3, dx3, u, du);
            double pcos = u[0] * p1m[0] + u[1] * p1m[1] + u[2] * p1m[2];
            double dd;
            if (pcos > 0.1) {
                dd = 1.0 - powi(pcos, 100);
                for (long j = 0; j < k; j++) {
                    double dpc = 0.0;
                    for (int i = 0; i < 3; i++) dpc += du[i * k + j] * p1m[i] + u[i] * dp1m[i * k + j];
                    ddd[j] = -(100.0 * powi(pcos, 99) * dpc);
                }
            } else {
                dd = 1.0;
                for (long j = 0; j < k; j++) ddd[j] = 0.0;
            }
            for (int i = 0; i < 4; i++) { /* v = -J e, JJ = J J^T */
                double s = 0.0;
                for (int c = 0; c < 4; c++) s += J[i * 4 + c] * e[c];
                v[i] = -s;
                for (long j = 0; j < k; j++) {
                    s = 0.0;
                    for (int c = 0; c < 4; c++)
                        s += dJ[(i * 4 + c) * k + j] * e[c] + J[i * 4 + c] * de[c * k + j];
                    dv[i * k + j] = -s;
                }
                for (int i2 = 0; i2 < 4; i2++) {
                    s = 0.0;
                    for (int c = 0; c < 4; c++) s += J[i * 4 + c] * J[i2 * 4 + c];
                    JJ[i * 4 + i2] = s;
                    for (long j = 0; j < k; j++) {
                        s = 0.0;
                        for (int c = 0; c < 4; c++)
                            s += dJ[(i * 4 + c) * k + j] * J[i2 * 4 + c] +
                                 J[i * 4 + c] * dJ[(i2 * 4 + c) * k + j];
                        dJJ[(i * 4 + i2) * k + j] = s;
                    }
                }
            }
            for (int i = 0; i < 4; i++) vt[i] = 0.0;
            for (long q = 0; q < 4 * k; q++) dvt[q] = 0.0;
            int nit2 = 0;
            while (ssq >= ssqo && nit2 < 1000) {
                for (int q = 0; q < 16; q++) M[q] = JJ[q];
                for (long q = 0; q < 16 * k; q++) dM[q] = dJJ[q];
                for (int i = 0; i < 4; i++) {
                    M[i * 5] = JJ[i * 5] * (1.0 + alpha);
                    for (long j = 0; j < k; j++) dM[i * 5 * k + j] = dJJ[i * 5 * k + j] * (1.0 + alpha);
                }
                status = inv4(M, Mi, getrf, getri);
                if (status != 0) {
                    *bad_lane = ln;
                    break;
                }
                for (int i = 0; i < 4; i++) { /* y = M^-1 v */
                    double s = 0.0;
                    for (int c = 0; c < 4; c++) s += Mi[i * 4 + c] * v[c];
                    y[i] = s;
                }
                for (int i = 0; i < 4; i++) vt[i] = dd * y[i] / 16.0;
                for (long j = 0; j < k; j++) { /* d(M^-1 v) = M^-1 (dv - dM M^-1 v) */
                    for (int i = 0; i < 4; i++) {
                        double s = dv[i * k + j];
                        for (int c = 0; c < 4; c++) s -= dM[(i * 4 + c) * k + j] * y[c];
                        dy[i] = s;
                    }
                    for (int i = 0; i < 4; i++) {
                        double s = 0.0;
                        for (int c = 0; c < 4; c++) s += Mi[i * 4 + c] * dy[c];
                        dvt[i * k + j] = (ddd[j] * y[i] + dd * s) / 16.0;
                    }
                }
                for (int i = 0; i < 3; i++) {
                    r[i] += vt[i];
                    for (long j = 0; j < k; j++) dr[i * k + j] += dvt[i * k + j];
                }
                d1 += vt[3];
                for (long j = 0; j < k; j++) dd1[j] += dvt[3 * k + j];
                residuals(k, r, dr, d1, dd1, p, dp, m, a, w, dw, w4, dw4, e, de);
                ssqo = ssq;
                ssq = e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3];
                alpha *= 4.0;
                nit2 += 1;
            }
            if (status != 0) break;
            alpha /= 8.0;
            double fakt = 0.5;
            nit2 = 0;
            while (ssq <= ssqo && nit2 < 1000) {
                fakt *= 2.0;
                for (int i = 0; i < 3; i++) {
                    r[i] += vt[i] * fakt;
                    for (long j = 0; j < k; j++) dr[i * k + j] += dvt[i * k + j] * fakt;
                }
                d1 += vt[3] * fakt;
                for (long j = 0; j < k; j++) dd1[j] += dvt[3 * k + j] * fakt;
                residuals(k, r, dr, d1, dd1, p, dp, m, a, w, dw, w4, dw4, e, de);
                ssqo = ssq;
                ssq = e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3];
                nit2 += 1;
            }
            for (int i = 0; i < 3; i++) {
                r[i] -= vt[i] * fakt;
                for (long j = 0; j < k; j++) dr[i * k + j] -= dvt[i * k + j] * fakt;
            }
            d1 -= vt[3] * fakt;
            for (long j = 0; j < k; j++) dd1[j] -= dvt[3 * k + j] * fakt;
            residuals(k, r, dr, d1, dd1, p, dp, m, a, w, dw, w4, dw4, e, de);
            ssq = e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3];
            ssqo = ssq;
        }
    }
    free(buf);
    return status;
}

/* _fan_jacobian_add: sample (u, v, w)'s unit-blade Jacobian J added times w0 into out[0] and
   times w1 into out[1] (out: one frame's (2, 3, 3)) */
static void fan_jacobian_add(double a20, double a21, double a22, double u, double v, double w,
                             double t, double b0, double b1, double b2, double w0, double w1,
                             double *out) {
    double P = t + a20, Q = t + a21, R = t + a22;
    double P2 = P * P, Q2 = Q * Q, R2 = R * R;
    double a2u2 = a20 * u * u, b2v2 = a21 * v * v, c2w2 = a22 * w * w;
    double PQ = P * Q, PR = P * R, QR = Q * R, PQR = P * Q * R;
    double fp = 2.0 * (PQR * (QR + PR + PQ) - a2u2 * QR * (Q + R) - b2v2 * PR * (P + R) -
                       c2w2 * PQ * (P + Q));
    double h0 = 2.0 * a20 * u * Q2 * R2 / fp;
    double h1 = 2.0 * a21 * v * P2 * R2 / fp;
    double h2 = 2.0 * a22 * w * P2 * Q2 / fp;
    double g0 = a20 * u / (P * P), g1 = a21 * v / (Q * Q), g2 = a22 * w / (R * R);
    double dg0 = a20 / P - 1.0, dg1 = a21 / Q - 1.0, dg2 = a22 / R - 1.0;
    double B[9] = {-g0 * h0 + dg0, -g0 * h1,       -g0 * h2,
                   -g1 * h0,       -g1 * h1 + dg1, -g1 * h2,
                   -g2 * h0,       -g2 * h1,       -g2 * h2 + dg2};
    for (int j = 0; j < 3; j++) {
        double c0 = B[j], c1 = B[3 + j], c2 = B[6 + j];
        double ub = b0 * c0 + b1 * c1 + b2 * c2;
        double J0 = c0 - b0 * ub, J1 = c1 - b1 * ub, J2 = c2 - b2 * ub;
        out[j] += w0 * J0;
        out[9 + j] += w1 * J0;
        out[3 + j] += w0 * J1;
        out[12 + j] += w1 * J1;
        out[6 + j] += w0 * J2;
        out[15 + j] += w1 * J2;
    }
}

/* fan_jacobian_sums: flat, blades (n_frames * ns, 3), t, inv (n_frames * ns,), tt (ns,),
   out (n_frames, 2, 3, 3) */
void fan_jacobian_sums(long nf, long ns, const double *a, const double *flat, const double *t,
                       const double *blades, const double *inv, const double *tt, double *out) {
    double a20 = a[0] * a[0], a21 = a[1] * a[1], a22 = a[2] * a[2];
    for (long f = 0; f < nf; f++) {
        double *o = out + 18 * f;
        for (int q = 0; q < 18; q++) o[q] = 0.0;
        for (long sj = 0; sj < ns; sj++) {
            long n = f * ns + sj;
            double w0 = inv[n];
            if (w0 == 0.0) continue;
            fan_jacobian_add(a20, a21, a22, flat[3 * n], flat[3 * n + 1], flat[3 * n + 2], t[n],
                             blades[3 * n], blades[3 * n + 1], blades[3 * n + 2], w0, w0 * tt[sj],
                             o);
        }
    }
}

/* _newton_start */
static double newton_start(const double *a, double amax, double u, double v, double w) {
    double x0 = u / a[0], x1 = v / a[1], x2 = w / a[2];
    if (x0 * x0 + x1 * x1 + x2 * x2 < 1.0) return 0.0;
    return amax * sqrt(u * u + v * v + w * w);
}

/* _newton_step: 1 (converged; *t unchanged) or 0 (*t the next t); P, Q, R of this t */
static int newton_step(double *t, double a20, double a21, double a22, double a2u2, double b2v2,
                       double c2w2, double *P_, double *Q_, double *R_) {
    double tv = *t;
    double P = tv + a20, Q = tv + a21, R = tv + a22;
    double P2 = P * P, Q2 = Q * Q, R2 = R * R;
    double fv = P2 * Q2 * R2 - a2u2 * Q2 * R2 - b2v2 * P2 * R2 - c2w2 * P2 * Q2;
    *P_ = P;
    *Q_ = Q;
    *R_ = R;
    if (fabs(fv) < 1e-09) return 1;
    double PQ = P * Q, PR = P * R, QR = Q * R, PQR = P * Q * R;
    double fp = 2.0 * (PQR * (QR + PR + PQ) - a2u2 * QR * (Q + R) - b2v2 * PR * (P + R) -
                       c2w2 * PQ * (P + Q));
    *t = tv - fv / fp;
    return 0;
}

/* fan_lanes: r1, r1r2 (nf, 3), tt (ns,), v_acc (nf, 3), near (nf,), sums (nf, 2, 3, 3) with
   jet (else not written) */
void fan_lanes(long nf, long ns, const double *a, const double *r1, const double *r1r2,
               const double *tt, double roundoff, int jet, double *v_acc, unsigned char *near,
               double *sums) {
    double a20 = a[0] * a[0], a21 = a[1] * a[1], a22 = a[2] * a[2];
    double amax = max2(a[0], max2(a[1], a[2]));
    for (long f = 0; f < nf; f++) {
        double *o = jet ? sums + 18 * f : NULL;
        if (jet)
            for (int q = 0; q < 18; q++) o[q] = 0.0;
        double s0 = 0.0, s1 = 0.0, s2 = 0.0;
        int nr = 0;
        double x0 = r1[3 * f], x1 = r1[3 * f + 1], x2 = r1[3 * f + 2];
        double y0 = r1r2[3 * f], y1 = r1r2[3 * f + 1], y2 = r1r2[3 * f + 2];
        for (long sj = 0; sj < ns; sj += 4) {
            /* four samples (past the end: a converged dummy, not summed) */
            double U[4], V[4], W[4], K[4], L[4], Mq[4], T[4], P[4], Q[4], R[4];
            int D[4];
            for (int q = 0; q < 4; q++) {
                long jq = sj + q < ns - 1 ? sj + q : ns - 1;
                U[q] = x0 + tt[jq] * y0;
                V[q] = x1 + tt[jq] * y1;
                W[q] = x2 + tt[jq] * y2;
                K[q] = a20 * U[q] * U[q];
                L[q] = a21 * V[q] * V[q];
                Mq[q] = a22 * W[q] * W[q];
                T[q] = newton_start(a, amax, U[q], V[q], W[q]);
                D[q] = q > 0 && sj + q >= ns;
                P[q] = Q[q] = R[q] = 1.0;
            }
            for (int it = 0; it < 64; it++) {
                for (int q = 0; q < 4; q++)
                    if (!D[q])
                        D[q] = newton_step(&T[q], a20, a21, a22, K[q], L[q], Mq[q], &P[q], &Q[q],
                                           &R[q]);
                if (D[0] && D[1] && D[2] && D[3]) break;
            }
            for (int q = 0; q < 4; q++) {
                long j = sj + q;
                if (j >= ns) break;
                double u = U[q], v = V[q], w = W[q];
                if (fabs(u) <= roundoff || fabs(v) <= roundoff || fabs(w) <= roundoff) nr = 1;
                /* _fan_blade */
                double b0 = 0.0, b1 = 0.0, b2 = 0.0, w0 = 0.0;
                if (D[q]) {
                    double c0 = a20 * u / P[q] - u, c1 = a21 * v / Q[q] - v, c2 = a22 * w / R[q] - w;
                    double nb = sqrt(c0 * c0 + c1 * c1 + c2 * c2);
                    if (nb > 0.0) {
                        if (jet) {
                            double rn = 1.0 / nb;
                            b0 = c0 * rn;
                            b1 = c1 * rn;
                            b2 = c2 * rn;
                            w0 = rn;
                        } else {
                            b0 = c0 / nb;
                            b1 = c1 / nb;
                            b2 = c2 / nb;
                            w0 = 1.0 / nb;
                        }
                    }
                }
                s0 += b0;
                s1 += b1;
                s2 += b2;
                if (jet && w0 != 0.0)
                    fan_jacobian_add(a20, a21, a22, u, v, w, T[q], b0, b1, b2, w0, w0 * tt[j], o);
            }
        }
        v_acc[3 * f] = s0;
        v_acc[3 * f + 1] = s1;
        v_acc[3 * f + 2] = s2;
        near[f] = (unsigned char)nr;
    }
}
