/* OpenSim's passes over the wrap objects of paths with several cylinders (values only), lane by
   lane: path._multi_wrap's numpy code (its per-frame bookkeeping: removing and inserting the
   tangent points, the candidate segments of each object's range, the first mandatory or least
   lengthening wrap, the cache of the wrap points' ground locations, the stopping test, the
   object-order swap) statement for statement on one lane's scalars, each segment wrapped by the
   cylinder kernels of this library (lanes_*_values, spiral_adjust_lanes) as
   cylinder_wrap_runs wraps it. The frame changes are those numpy computes: the body-frame
   product (np.einsum "nji,nj->ni": ((r0 d0 + r1 d1) + r2 d2); "nij,nj->ni": ((r0 x0 + r2 x2)
   + r1 x1)) and the wrap object's rotation (a (n, 3) @ (3, 3) product, which OpenBLAS computes
   as fma(x2, b2, fma(x1, b1, x0 b0))); the sums of the path lengths in path order, as numpy's.
   Also paths._fixed_tangent_gradient (OpenSim's moment-arm and speed gradients with the
   tangent points fixed on their bodies) frame by frame. tests/test_wrapping_native.py checks
   both against the numpy code bit for bit. Compiled with -ffp-contract=off (no multiply-add
   fused but the explicit fma). */

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* the statuses of model/wrapping/objects.py */
#define NO_WRAP_ 0
#define INSIDE_RADIUS_ 1
#define WRAPPED_ 2
#define MANDATORY_WRAP_ 3
/* the most slots (points and tangent points) a path may have here */
#define MAX_SLOTS_ 64
/* the numbers of a lane's cylinder: kernel (0 all, 1 x, 2 y, 3 z), radius, length, sign, the
   object's rotation in its body (row-major, v_body = R v_object), its origin in the body */
#define CYL_ 16

typedef void lanes_fn(long, const double *, const double *, double, double, double, double *);
extern lanes_fn lanes_all_values, lanes_x_values, lanes_y_values, lanes_z_values;
extern void spiral_adjust_lanes(long n, long k, const double *p, const double *dp,
                                const double *s, const double *ds, double *r1, double *dr1,
                                double *r2, double *dr2, const double *radius,
                                const unsigned char *long_wrap, double *length, double *dlength,
                                double *work);

static lanes_fn *const LANES[4] = {lanes_all_values, lanes_x_values, lanes_y_values,
                                   lanes_z_values};

/* path._to_local of one point: R^T (x - p) in the body, then (xb - t) @ Rw */
static void to_local(const double *cyl, const double *R, const double *P, const double *x,
                     double *out) {
    double d0 = x[0] - P[0], d1 = x[1] - P[1], d2 = x[2] - P[2];
    double y[3];
    for (int i = 0; i < 3; ++i) y[i] = (R[i] * d0 + R[3 + i] * d1) + R[6 + i] * d2;
    const double *rw = cyl + 4, *t = cyl + 13;
    double z0 = y[0] - t[0], z1 = y[1] - t[1], z2 = y[2] - t[2];
    for (int j = 0; j < 3; ++j) out[j] = fma(z2, rw[6 + j], fma(z1, rw[3 + j], z0 * rw[j]));
}

/* path._to_ground of one point: x @ Rw^T + t in the body, then R xb + p */
static void to_ground(const double *cyl, const double *R, const double *P, const double *x,
                      double *out) {
    const double *rw = cyl + 4, *t = cyl + 13;
    double xb[3];
    for (int i = 0; i < 3; ++i)
        xb[i] = fma(x[2], rw[3 * i + 2], fma(x[1], rw[3 * i + 1], x[0] * rw[3 * i])) + t[i];
    for (int i = 0; i < 3; ++i)
        out[i] = ((R[3 * i] * xb[0] + R[3 * i + 2] * xb[2]) + R[3 * i + 1] * xb[1]) + P[i];
}

static double dist(const double *a, const double *b) {
    double d0 = a[0] - b[0], d1 = a[1] - b[1], d2 = a[2] - b[2];
    return sqrt((d0 * d0 + d1 * d1) + d2 * d2);
}

/* One segment pa -> pb (ground) over a lane's cylinder, as _SegmentMemo._wrap_new and
   _wrap_groups: its status, tangent points in ground and surface length; 0, or -1 where
   cylinder_wrap_runs would raise (points or length not finite). */
static int wrap_segment(const double *cyl, const double *R, const double *P, const double *pa,
                        const double *pb, long *status, double *r1g, double *r2g,
                        double *surf) {
    double pl[3], sl[3], out[51];
    to_local(cyl, R, P, pa, pl);
    to_local(cyl, R, P, pb, sl);
    for (int i = 0; i < 3; ++i)
        if (!isfinite(pl[i]) || !isfinite(sl[i])) return -1;
    LANES[(int)cyl[0]](1, pl, sl, cyl[1], cyl[2], cyl[3], out);
    if (isnan(out[0])) return -1;
    long st = (long)rint(out[0]);
    double r1[3] = {out[2], out[3], out[4]}, r2[3] = {out[5], out[6], out[7]};
    double sf = out[8];
    int act = st >= WRAPPED_;
    if (act) {
        unsigned char lw = out[1] > 0.5;
        double length, dummy[6], work[6];
        spiral_adjust_lanes(1, 0, pl, dummy, sl, dummy, r1, dummy, r2, dummy, cyl + 1, &lw,
                            &length, dummy, work);
        sf = length;
    } else {
        for (int i = 0; i < 3; ++i) {
            r1[i] = pl[i];
            r2[i] = sl[i];
        }
        sf = 0.0;
    }
    /* segment.finish's check of the segment's length */
    double length = act ? (dist(pl, r1) + sf) + dist(r2, sl) : dist(pl, sl);
    if (!isfinite(length)) return -1;
    to_ground(cyl, R, P, r1, r1g);
    to_ground(cyl, R, P, r2, r2g);
    *status = st;
    *surf = sf;
    return 0;
}

/* A segment a lane has wrapped over one of its objects (from slot a to slot b), with the
   versions its end points had: wrap_segment of the same points gives the same result, so a
   segment whose end points have not moved since is taken from here (path._SegmentMemo: a sixth
   of the segments of RajagopalLaiUhlrich2023's gastrocnemii, a ninth of their wraps) */
typedef struct {
    long va, vb, status;
    double r1g[3], r2g[3], surf;
    int valid;
} memo_entry;

typedef struct {
    long n_pts, n_slots, n_w;
    double *pos, *cached, *surface;
    long *order;
    unsigned char is_cached[MAX_SLOTS_];
} lane;

static long slot_wrap(const lane *L, long s) { return s >= L->n_pts ? (s - L->n_pts) / 2 : -1; }

/* ground_values: the location OpenSim reports for slot s, caching a wrap point's first one */
static const double *ground(lane *L, long s) {
    if (s < L->n_pts) return L->pos + 3 * s;
    if (!L->is_cached[s]) {
        for (int i = 0; i < 3; ++i) L->cached[3 * s + i] = L->pos[3 * s + i];
        L->is_cached[s] = 1;
    }
    return L->cached + 3 * s;
}

/* remove: wrap wi's two tangent points out of the path */
static void remove_wrap(lane *L, long wi) {
    long m = 0;
    for (long c = 0; c < L->n_slots; ++c) {
        long s = L->order[c];
        if (s >= 0 && slot_wrap(L, s) != wi) L->order[m++] = s;
    }
    for (; m < L->n_slots; ++m) L->order[m] = -1;
}

/* path_length_values (and the final length's values): every present slot's ground location
   asked for, the straight and surface parts summed in path order */
static double path_length(lane *L) {
    for (long c = 0; c < L->n_slots; ++c)
        if (L->order[c] >= 0) ground(L, L->order[c]);
    double total = 0.0;
    for (long c = 0; c + 1 < L->n_slots; ++c) {
        long a = L->order[c], b = L->order[c + 1];
        double part = 0.0;
        if (a >= 0 && b >= 0) {
            long wa = slot_wrap(L, a), wb = slot_wrap(L, b);
            if (wa >= 0 && wa == wb)
                part = L->surface[wb];
            else
                part = dist(ground(L, a), ground(L, b));
        }
        total = total + part;
    }
    return total;
}

/* _multi_wrap's passes for n lanes (values): pts (n, n_pts, 3) the points in ground; for wrap w
   and lane f, rots[(w n + f) 9] its body's rotation (row-major), poss[(w n + f) 3] its origin,
   cyl[(w n + f) CYL_] its cylinder, range[(w n + f) 2] its first and last point, active[w n + f]
   whether the object is active. Out: pos, cached (n, n_slots, 3), surface (n, n_w), order
   (n, n_slots), length (n). Returns 0, or 1 + the first lane where a segment's points or length
   are not finite, or -1 for too many slots (the caller then runs the numpy code, which raises
   its error there). */
long multi_wrap_cylinders(long n, long n_pts, long n_w, const double *pts, const double *rots,
                          const double *poss, const double *cyl, const long *range,
                          const unsigned char *active, double *pos, double *cached,
                          double *surface, long *order, double *length) {
    long n_slots = n_pts + 2 * n_w;
    if (n_slots > MAX_SLOTS_) return -1;
    /* the lane's memo of wrapped segments (none if it cannot be had: every segment wrapped) */
    long n_memo = n_w * n_slots * n_slots;
    memo_entry *memo = malloc(sizeof(memo_entry) * (size_t)(n_memo > 0 ? n_memo : 1));
    long status = 0;
    for (long f = 0; f < n && status == 0; ++f) {
        long version[MAX_SLOTS_] = {0}; /* bumped when a slot's location changes */
        if (memo) memset(memo, 0, sizeof(memo_entry) * (size_t)n_memo);
        lane L = {n_pts, n_slots, n_w, pos + 3 * n_slots * f, cached + 3 * n_slots * f,
                  surface + n_w * f, order + n_slots * f, {0}};
        for (long s = 0; s < n_slots; ++s) {
            for (int i = 0; i < 3; ++i) {
                L.pos[3 * s + i] = s < n_pts ? pts[3 * (n_pts * f + s) + i] : 0.0;
                L.cached[3 * s + i] = 0.0;
            }
            L.order[s] = s < n_pts ? s : -1;
        }
        for (long w = 0; w < n_w; ++w) L.surface[w] = 0.0;
        long orders[MAX_SLOTS_], results[MAX_SLOTS_];
        for (long i = 0; i < n_w; ++i) {
            orders[i] = i;
            results[i] = 0;
        }
        double last_length = INFINITY;
        int running = 1;
        for (int kk = 0; kk < 8 && running; ++kk) {
            for (long i = 0; i < n_w; ++i) {
                long wi = orders[i];
                long lw = wi * n + f;
                results[i] = NO_WRAP_;
                remove_wrap(&L, wi);
                if (!active[lw]) continue;
                long start = 0, end = 0;
                for (long c = n_slots - 1; c >= 0; --c) {
                    if (L.order[c] == range[2 * lw]) start = c;
                    if (L.order[c] == range[2 * lw + 1]) end = c;
                }
                long st[MAX_SLOTS_];
                double r1g[MAX_SLOTS_][3], r2g[MAX_SLOTS_][3], surf[MAX_SLOTS_];
                int cand[MAX_SLOTS_];
                long first_m = n_slots, last_looked = -1, n_cand = 0;
                for (long c = 0; c + 1 < n_slots; ++c) {
                    long a = L.order[c], b = L.order[c + 1];
                    long wa = a >= 0 ? slot_wrap(&L, a) : -1, wb = b >= 0 ? slot_wrap(&L, b) : -1;
                    cand[c] = c >= start && c < end && !(wa >= 0 && wa == wb);
                    if (!cand[c]) continue;
                    ++n_cand;
                    memo_entry *me = memo ? memo + (wi * n_slots + a) * n_slots + b : 0;
                    if (me && me->valid && me->va == version[a] && me->vb == version[b]) {
                        st[c] = me->status;
                        for (int q = 0; q < 3; ++q) {
                            r1g[c][q] = me->r1g[q];
                            r2g[c][q] = me->r2g[q];
                        }
                        surf[c] = me->surf;
                    } else {
                        if (wrap_segment(cyl + CYL_ * lw, rots + 9 * lw, poss + 3 * lw,
                                         L.pos + 3 * a, L.pos + 3 * b, &st[c], r1g[c], r2g[c],
                                         &surf[c])) {
                            status = 1 + f;
                            break;
                        }
                        if (me) {
                            me->valid = 1;
                            me->va = version[a];
                            me->vb = version[b];
                            me->status = st[c];
                            for (int q = 0; q < 3; ++q) {
                                me->r1g[q] = r1g[c][q];
                                me->r2g[q] = r2g[c][q];
                            }
                            me->surf = surf[c];
                        }
                    }
                    if (st[c] == MANDATORY_WRAP_ && first_m == n_slots) first_m = c;
                }
                if (status) break;
                if (n_cand == 0) continue;
                for (long c = 0; c + 1 < n_slots; ++c)
                    if (cand[c] && c <= first_m) last_looked = c;
                if (last_looked >= 0) results[i] = st[last_looked];
                /* the least change among the wrapped segments before the first mandatory */
                /* (np.argmin: the first of equal changes; taken when one is finite) */
                long best = -1;
                int finite = 0;
                double best_change = INFINITY;
                for (long c = 0; c + 1 < n_slots; ++c) {
                    if (!cand[c] || st[c] != WRAPPED_ || c >= first_m) continue;
                    const double *ga = ground(&L, L.order[c]), *gb = ground(&L, L.order[c + 1]);
                    double ch = ((dist(ga, r1g[c]) + surf[c]) + dist(gb, r2g[c])) - dist(ga, gb);
                    if (isnan(ch)) ch = INFINITY; /* never taken */
                    finite |= isfinite(ch) != 0;
                    if (ch < best_change) {
                        best_change = ch;
                        best = c;
                    }
                }
                long j = first_m < n_slots ? first_m : finite ? best : -1;
                if (j < 0) continue;
                long s1 = n_pts + 2 * wi;
                /* a slot moves when its bits change (the memo's entries of its segments then
                   no longer apply) */
                if (memcmp(L.pos + 3 * s1, r1g[j], sizeof(double) * 3) != 0) ++version[s1];
                if (memcmp(L.pos + 3 * (s1 + 1), r2g[j], sizeof(double) * 3) != 0)
                    ++version[s1 + 1];
                for (int k = 0; k < 3; ++k) {
                    L.pos[3 * s1 + k] = r1g[j][k];
                    L.pos[3 * (s1 + 1) + k] = r2g[j][k];
                }
                L.surface[wi] = surf[j];
                long old[MAX_SLOTS_];
                for (long p = 0; p < n_slots; ++p) old[p] = L.order[p];
                for (long p = 0; p < n_slots; ++p) {
                    long src = p <= j ? p : p - 2;
                    if (src < 0) src = 0;
                    L.order[p] = p == j + 1 ? s1 : p == j + 2 ? s1 + 1 : old[src];
                }
            }
            if (status) break;
            double length_k = path_length(&L);
            if (fabs(length_k - last_length) < 0.0005) {
                running = 0;
            } else {
                last_length = length_k;
                if (kk == 0 && n_w > 1 && results[0] == NO_WRAP_ &&
                    results[1] == INSIDE_RADIUS_) {
                    orders[0] = 1;
                    orders[1] = 0;
                    remove_wrap(&L, 0);
                }
            }
        }
        if (status) break;
        length[f] = path_length(&L);
    }
    free(memo);
    return status;
}

/* A product summed over 3 terms in one of numpy's einsum orders: sequential where the
   contracted axis is not the innermost of its loops, else the first and last, then the middle
   (inner = 1: the contracted axis has the smallest stride, or the free axis has one column) */
static double dot3(double a0, double b0, double a1, double b1, double a2, double b2, int inner) {
    return inner ? (a0 * b0 + a2 * b2) + a1 * b1 : (a0 * b0 + a1 * b1) + a2 * b2;
}

/* paths._fixed_tangent_gradient (values) lane by lane, its numpy operations in their order.
   pts (nf, npts, 3), dpts (nf, npts, 3, k); per wrap w (first axis n_w): rots (nf, 3, 3), poss
   (nf, 3), drots (nf, 3, 3, k), dposs (nf, 3, k); r1, r2, c1, c2 (nf, n_w, 3) the tangent points
   and their cached ground locations, active (nf, n_w); path (nf, S) the final path's slots (-1
   padding), slot_body (S + 1) each slot's body index (-1 last); work S * 3 * (k + 1) doubles;
   inner: the order of numpy's einsum "nijk,nj->nik" on the caller's drots (see dot3; the term
   "npi,npik->npk" is on contiguous arrays, inner when k is 1). Out: g_ma, g_v (nf, k). */
void fixed_tangent_gradient(long nf, long npts, long n_w, long k, long inner, const double *pts,
                            const double *dpts, const double *rots, const double *poss,
                            const double *drots, const double *dposs, const double *r1,
                            const double *r2, const double *c1, const double *c2,
                            const unsigned char *active, const long *path,
                            const long *slot_body, double *work, double *g_ma, double *g_v) {
    long S = npts + 2 * n_w;
    double *G = work, *D = work + 3 * S;
    for (long f = 0; f < nf; ++f) {
        for (long s = 0; s < npts; ++s) {
            for (int i = 0; i < 3; ++i) {
                G[3 * s + i] = pts[3 * (npts * f + s) + i];
                for (long j = 0; j < k; ++j)
                    D[(3 * s + i) * k + j] = dpts[((npts * f + s) * 3 + i) * k + j];
            }
        }
        for (long w = 0; w < n_w; ++w) {
            long fw = w * nf + f;
            const double *R = rots + 9 * fw, *P = poss + 3 * fw;
            const double *dR = drots + 9 * k * fw, *dP = dposs + 3 * k * fw;
            int on = active[n_w * f + w];
            for (int sd = 0; sd < 2; ++sd) {
                const double *r = (sd ? r2 : r1) + 3 * (n_w * f + w);
                const double *c = (sd ? c2 : c1) + 3 * (n_w * f + w);
                long slot = npts + 2 * w + sd;
                double d[3], rel[3];
                for (int i = 0; i < 3; ++i) d[i] = (on ? r[i] : 0.0) - P[i];
                for (int i = 0; i < 3; ++i) rel[i] = (R[i] * d[0] + R[3 + i] * d[1]) + R[6 + i] * d[2];
                for (int i = 0; i < 3; ++i) {
                    G[3 * slot + i] = on ? c[i] : 0.0;
                    for (long j = 0; j < k; ++j)
                        D[(3 * slot + i) * k + j] =
                            dot3(dR[(3 * i + 0) * k + j], rel[0], dR[(3 * i + 1) * k + j], rel[1],
                                 dR[(3 * i + 2) * k + j], rel[2], (int)inner) +
                            dP[i * k + j];
                }
            }
        }
        double *gm = g_ma + k * f, *gv = g_v + k * f;
        for (long j = 0; j < k; ++j) gm[j] = gv[j] = 0.0;
        const long *pf = path + S * f;
        for (long c = 0; c + 1 < S; ++c) {
            long a = pf[c], b = pf[c + 1];
            int valid = a >= 0 && b >= 0;
            long ia = a > 0 ? a : 0, ib = b > 0 ? b : 0;
            int other = valid && slot_body[a >= 0 ? a : S] != slot_body[b >= 0 ? b : S];
            double e0 = G[3 * ia] - G[3 * ib], e1 = G[3 * ia + 1] - G[3 * ib + 1];
            double e2 = G[3 * ia + 2] - G[3 * ib + 2];
            double nrm = sqrt((e0 * e0 + e1 * e1) + e2 * e2);
            e0 = e0 / nrm;
            e1 = e1 / nrm;
            e2 = e2 / nrm;
            for (long j = 0; j < k; ++j) {
                double t = dot3(e0, D[(3 * ia) * k + j] - D[(3 * ib) * k + j], e1,
                                D[(3 * ia + 1) * k + j] - D[(3 * ib + 1) * k + j], e2,
                                D[(3 * ia + 2) * k + j] - D[(3 * ib + 2) * k + j], k == 1);
                t = valid ? t : 0.0;
                gv[j] = gv[j] + t;
                gm[j] = gm[j] + (other ? t : 0.0);
            }
        }
    }
}
