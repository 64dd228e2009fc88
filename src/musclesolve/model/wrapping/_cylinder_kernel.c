/* The cylinder's axial tangency iteration with derivatives, as C: spiral_adjust_lanes of
   _cylinder_kernel.py statement for statement (the same floating-point operations in the
   same order, the same libm functions; only the length's derivative, which the Numba kernel
   overwrites at every iteration, is computed once, at the exit), for the compiled-function cache
   (model/wrapping/_native.py). Compiled with -ffp-contract=off (no fused multiply-add), so
   that the results equal the Numba kernel's bit for bit (tests/test_wrapping_native.py).
   Edit the two together. */

#include <math.h>

#define DBL_EPS_ 2.220446049250313e-16      /* SimTK::Eps in NormalizeOrZero */
#define ROUNDOFF_ERROR_ 2e-13               /* SimmMacros.h ROUNDOFF_ERROR */
#define THRESHOLD_ (0.1 * 3.141592653589793 / 180.0) /* TANGENCY_THRESHOLD [rad] */
#define ACOS_MARGIN_ 1e-12                 /* see _cylinder_kernel._ACOS_MARGIN */

/* Python's min(max(x, -1.0), 1.0): max keeps x unless -1.0 > x, min keeps it unless
   1.0 < it (NaN stays NaN) */
static double clip1(double x) {
    double a = (-1.0 > x) ? -1.0 : x;
    return (1.0 < a) ? 1.0 : a;
}

/* the values of _adjust that _adjust_derivative needs */
typedef struct {
    double v1x, v1y, v1z, nv, v2z, cpx, cpy, denom, c2x, c2y, c2z, qx, qy, qz, t, vx, vy, vz;
} scratch;

/* One _adjust_tangent_point (axis z) on values: 1 when r slides (its new z in *z), else 0
   (*z the old z). */
static int adjust(double ptx, double pty, double ptz, double rx, double ry, double rz,
                  double wx, double wy, double wz, scratch *tmp, double *z) {
    double ax = rx - ptx, ay = ry - pty, az = rz - ptz;
    double n = sqrt(ax * ax + ay * ay + az * az);
    double prz = n >= DBL_EPS_ ? az / n : az * 0.0;
    double bx = wx - rx, by = wy - ry, bz = wz - rz;
    n = sqrt(bx * bx + by * by + bz * bz);
    double rwz = n >= DBL_EPS_ ? bz / n : bz * 0.0;
    *z = rz;
    /* |acos a - acos b| >= |a - b| (|acos'| >= 1): a difference of the cosines beyond the
       threshold (with a margin far above acos's rounding) slides without the angles */
    double ca = clip1(prz), cb = clip1(rwz);
    if (!(fabs(ca - cb) > THRESHOLD_ + ACOS_MARGIN_)) {
        double alpha = acos(ca);
        double omega = acos(cb);
        if (fabs(alpha - omega) <= THRESHOLD_) return 0;
    }
    double p1az = rz + (ptz - rz);
    double w1az = rz + (wz - rz);
    double vx = wx - ptx, vy = wy - pty, vz = wz - ptz;
    double nv = sqrt(vx * vx + vy * vy + vz * vz);
    double v1x = vx / nv, v1y = vy / nv, v1z = vz / nv;
    double e = w1az - p1az;
    double n2 = sqrt(e * e);
    if (n2 == 0.0) return 0;
    double v2z = e / n2;
    double cpx = v1y * v2z, cpy = 0.0 - v1x * v2z;
    double denom = cpx * cpx + cpy * cpy;
    if (fabs(denom) <= ROUNDOFF_ERROR_) return 0;
    double c2x = 0.0 - v1z * cpy, c2y = v1z * cpx, c2z = v1x * cpy - v1y * cpx;
    double qx = rx - ptx, qy = ry - pty, qz = p1az - ptz;
    double t = (qx * c2x + qy * c2y + qz * c2z) / denom;
    double inter_z = p1az + t * v2z;
    tmp->v1x = v1x; tmp->v1y = v1y; tmp->v1z = v1z; tmp->nv = nv; tmp->v2z = v2z;
    tmp->cpx = cpx; tmp->cpy = cpy; tmp->denom = denom;
    tmp->c2x = c2x; tmp->c2y = c2y; tmp->c2z = c2z;
    tmp->qx = qx; tmp->qy = qy; tmp->qz = qz; tmp->t = t;
    tmp->vx = vx; tmp->vy = vy; tmp->vz = vz;
    *z = rz + 1.5 * (inter_z - rz);
    return 1;
}

/* _adjust_derivative: dpt, dr, dw are 3 x k (row-major), dz (k,) */
static void adjust_derivative(long k, const double *restrict dpt, const double *restrict dr,
                              const double *restrict dw, const scratch *tmp,
                              double *restrict dz) {
    double v1x = tmp->v1x, v1y = tmp->v1y, v1z = tmp->v1z, nv = tmp->nv, v2z = tmp->v2z;
    double cpx = tmp->cpx, cpy = tmp->cpy, denom = tmp->denom;
    double c2x = tmp->c2x, c2y = tmp->c2y, c2z = tmp->c2z;
    double qx = tmp->qx, qy = tmp->qy, qz = tmp->qz, t = tmp->t;
    double vx = tmp->vx, vy = tmp->vy, vz = tmp->vz;
    for (long j = 0; j < k; ++j) {
        double dp1az = dr[2 * k + j] + (dpt[2 * k + j] - dr[2 * k + j]);
        double dvx = dw[j] - dpt[j], dvy = dw[k + j] - dpt[k + j];
        double dvz = dw[2 * k + j] - dpt[2 * k + j];
        double dnv = (vx * dvx + vy * dvy + vz * dvz) / nv;
        double dv1x = (dvx - v1x * dnv) / nv;
        double dv1y = (dvy - v1y * dnv) / nv;
        double dv1z = (dvz - v1z * dnv) / nv;
        double dcpx = dv1y * v2z, dcpy = -dv1x * v2z;
        double ddenom = 2.0 * (cpx * dcpx + cpy * dcpy);
        double dc2x = -(dv1z * cpy + v1z * dcpy);
        double dc2y = dv1z * cpx + v1z * dcpx;
        double dc2z = dv1x * cpy + v1x * dcpy - dv1y * cpx - v1y * dcpx;
        double dqx = dr[j] - dpt[j], dqy = dr[k + j] - dpt[k + j], dqz = dp1az - dpt[2 * k + j];
        double dnum = dqx * c2x + qx * dc2x + dqy * c2y + qy * dc2y + dqz * c2z + qz * dc2z;
        double dt = (dnum - t * ddenom) / denom;
        dz[j] = dr[2 * k + j] + 1.5 * (dp1az + dt * v2z - dr[2 * k + j]);
    }
}

/* _spiral_point_derivative: d1, dw 3 x k */
static void spiral_point_derivative(long k, double a1x, double a1y, const double *restrict d1,
                                    double c, double sn, double f0, double f1,
                                    const double *restrict dtheta, const double *restrict dax,
                                    double *restrict dw) {
    for (long j = 0; j < k; ++j) {
        double dang = f0 * dtheta[j];
        dw[j] = d1[j] * c - d1[k + j] * sn - (a1x * sn + a1y * c) * dang;
        dw[k + j] = d1[k + j] * c + d1[j] * sn + (a1x * c - a1y * sn) * dang;
        dw[2 * k + j] = d1[2 * k + j] + f1 * dax[j];
    }
}

/* spiral_adjust_lanes (every array a buffer of its own: restrict): p, s, r1, r2 n x 3; dp, ds, dr1, dr2 n x 3 x k; radius (n,),
   long_wrap (n,) bytes 0/1; r1, dr1, r2, dr2 updated in place; length (n,), dlength n x k
   written; work: 6 k doubles of scratch. */
void spiral_adjust_lanes(long n, long k, const double *restrict p, const double *restrict dp,
                         const double *restrict s, const double *restrict ds,
                         double *restrict r1, double *restrict dr1, double *restrict r2,
                         double *restrict dr2, const double *restrict radius,
                         const unsigned char *restrict long_wrap, double *restrict length,
                         double *restrict dlength, double *restrict work) {
    double *restrict dw = work, *restrict dtheta = work + 3 * k;
    double *restrict dax = work + 4 * k, *restrict dz = work + 5 * k;
    scratch tmp;
    for (long i = 0; i < n; ++i) {
        length[i] = 0.0;
        for (long j = 0; j < k; ++j) dlength[i * k + j] = 0.0;
    }
    for (long i = 0; i < n; ++i) {
        double sense = long_wrap[i] ? -1.0 : 1.0;
        double rad = radius[i];
        double *d1 = dr1 + 3 * k * i, *d2 = dr2 + 3 * k * i;
        double a1x = r1[3 * i], a1y = r1[3 * i + 1], a1z = r1[3 * i + 2];
        double a2x = r2[3 * i], a2y = r2[3 * i + 1], a2z = r2[3 * i + 2];
        /* only the points' z moves: the angle, and the rotations of one segment count
           (cached), are the same at every iteration */
        double y = a1x * a2y - a1y * a2x;
        double x = a1x * a2x + a1y * a2y;
        double theta = atan2(y, x);
        double xy2 = x * x + y * y;
        if (long_wrap[i]) theta = 2.0 * 3.141592653589793 - theta;
        double rt = rad * theta;
        long seg_cached = 0;
        double t = 0.0, c1 = 0.0, s1 = 0.0, c2 = 0.0, s2 = 0.0;
        for (long iterations = 0; iterations < 101; ++iterations) {
            double axd = a2z - a1z;
            for (long j = 0; j < k; ++j) {
                dax[j] = d2[2 * k + j] - d1[2 * k + j];
                double dy = d1[j] * a2y + a1x * d2[k + j] - d1[k + j] * a2x - a1y * d2[j];
                double dx = d1[j] * a2x + a1x * d2[j] + d1[k + j] * a2y + a1y * d2[k + j];
                dtheta[j] = (x * dy - y * dx) / xy2;
            }
            if (long_wrap[i]) {
                for (long j = 0; j < k; ++j) dtheta[j] = -dtheta[j];
            }
            double li = sqrt(rt * rt + axd * axd);
            length[i] = li;
            /* the length's derivative is that of the last iteration's top: written at the two
               exits only (the Numba kernel writes it every iteration, the same values) */
            long n_seg = (long)(li / 0.002);
            if (n_seg < 1) n_seg = 1;
            if (n_seg < 2 || iterations >= 100) {
                for (long j = 0; j < k; ++j)
                    dlength[i * k + j] = (rad * rt * dtheta[j] + axd * dax[j]) / li;
                break;
            }
            if (n_seg != seg_cached) { /* (the division off the iteration's critical path) */
                t = 1.0 / (double)n_seg;
                double ang1 = (sense * t) * theta, ang2 = (sense * (1.0 - t)) * theta;
                c1 = cos(ang1);
                s1 = sin(ang1);
                c2 = cos(ang2);
                s2 = sin(ang2);
                seg_cached = n_seg;
            }
            double f0 = sense * t, f1 = t;
            double c = c1, sn = s1;
            double wx = a1x * c + (0.0 - a1y) * sn;
            double wy = a1y * c + a1x * sn;
            double wz = a1z * c + a1z * (1.0 - c) + f1 * axd;
            double z;
            int adj1 = adjust(p[3 * i], p[3 * i + 1], p[3 * i + 2], a1x, a1y, a1z, wx, wy, wz,
                              &tmp, &z);
            if (adj1) {
                if (k) {
                    spiral_point_derivative(k, a1x, a1y, d1, c, sn, f0, f1, dtheta, dax, dw);
                    adjust_derivative(k, dp + 3 * k * i, d1, dw, &tmp, dz);
                    for (long j = 0; j < k; ++j) d1[2 * k + j] = dz[j];
                }
                a1z = z;
            }
            f0 = sense * (1.0 - t);
            f1 = 1.0 - t;
            c = c2;
            sn = s2;
            wx = a1x * c + (0.0 - a1y) * sn;
            wy = a1y * c + a1x * sn;
            wz = a1z * c + a1z * (1.0 - c) + f1 * axd;
            int adj2 = adjust(s[3 * i], s[3 * i + 1], s[3 * i + 2], a2x, a2y, a2z, wx, wy, wz,
                              &tmp, &z);
            if (adj2) {
                if (k) {
                    spiral_point_derivative(k, a1x, a1y, d1, c, sn, f0, f1, dtheta, dax, dw);
                    adjust_derivative(k, ds + 3 * k * i, d2, dw, &tmp, dz);
                    for (long j = 0; j < k; ++j) d2[2 * k + j] = dz[j];
                }
                a2z = z;
            }
            if (!(adj1 || adj2)) {
                /* nothing moved: d1, d2, dtheta and dax are those of this iteration's top */
                for (long j = 0; j < k; ++j)
                    dlength[i * k + j] = (rad * rt * dtheta[j] + axd * dax[j]) / li;
                break;
            }
        }
        r1[3 * i + 2] = a1z;
        r2[3 * i + 2] = a2z;
    }
}
