/* The tape interpreter of model/tape.py: a CasADi SX function's instructions, run over
   frames W at a time.

   A compiled model function (model/compiled.py) runs its straight-line code once per frame;
   a model-sized function is megabytes of machine code, fetched again for every frame, and
   takes gcc minutes (and gigabytes) to compile. Here the function is data: one record per
   CasADi instruction (operation, two argument registers, result register, constant), and each
   instruction is applied to W frames before the next is read, so that the dispatch is paid once
   per W frames and each operation is a loop over lanes that the compiler vectorises. Each
   operation is the one CasADi's virtual machine performs (casadi/core/calculus.hpp), in the
   same order, on doubles: the results equal the virtual machine's and the compiled code's
   bit for bit (compiled with -ffp-contract=off: nothing is fused).

   Registers: w[r * W + lane], r < the function's work size (CasADi reuses them). Inputs:
   inputs[i] is n x in_nnz[i] (frames first, C order); outputs likewise. The lanes past the last
   frame of the last block hold copies of lane 0 (finite values, never written out). */

#include <math.h>
#include <stdint.h>

enum {
    T_CONST, T_INPUT, T_OUTPUT, T_ASSIGN,
    T_ADD, T_SUB, T_MUL, T_DIV, T_NEG, T_SQ, T_TWICE, T_INV, T_SQRT, T_FABS,
    T_SIN, T_COS, T_TAN, T_ASIN, T_ACOS, T_ATAN, T_ATAN2, T_EXP, T_LOG, T_POW, T_CONSTPOW,
    T_LT, T_LE, T_EQ, T_NE, T_AND, T_OR, T_NOT, T_IF_ELSE_ZERO, T_FMIN, T_FMAX,
    T_FLOOR, T_CEIL, T_SIGN, T_TANH, T_SINH, T_COSH, T_FMOD, T_COPYSIGN, T_HYPOT, T_ERF,
    T_LOG1P, T_EXPM1, T_N_OPS
};

/* the number of operations this file knows (model/tape.py checks it against its table) */
int tape_n_ops(void) { return T_N_OPS; }

#define LOOP for (long l = 0; l < W; ++l)
#define UN(E) { double *r = w + (long)o[k] * W; const double *x = w + (long)a[k] * W; \
                LOOP { r[l] = (E); } } break;
#define BIN(E) { double *r = w + (long)o[k] * W; const double *x = w + (long)a[k] * W; \
                 const double *y = w + (long)b[k] * W; LOOP { r[l] = (E); } } break;

static inline __attribute__((always_inline)) void run(
    const long W, long n, long n_instr, const int32_t *op, const int32_t *a, const int32_t *b,
    const int32_t *o, const double *cst, const double *const *inputs, const long *in_nnz,
    double *const *outputs, const long *out_nnz, double *w) {
    for (long f0 = 0; f0 < n; f0 += W) {
        const long m = n - f0 < W ? n - f0 : W;
        for (long k = 0; k < n_instr; ++k) {
            switch (op[k]) {
            case T_CONST: { double *r = w + (long)o[k] * W; const double c = cst[k];
                            LOOP { r[l] = c; } } break;
            case T_INPUT: {
                double *r = w + (long)o[k] * W;
                const long s = in_nnz[a[k]];
                const double *src = inputs[a[k]] + f0 * s + b[k];
                for (long l = 0; l < m; ++l) r[l] = src[l * s];
                for (long l = m; l < W; ++l) r[l] = r[0];
            } break;
            case T_OUTPUT: {
                const double *x = w + (long)a[k] * W;
                const long s = out_nnz[o[k]];
                double *dst = outputs[o[k]] + f0 * s + b[k];
                for (long l = 0; l < m; ++l) dst[l * s] = x[l];
            } break;
            case T_ASSIGN: UN(x[l])
            case T_ADD: BIN(x[l] + y[l])
            case T_SUB: BIN(x[l] - y[l])
            case T_MUL: BIN(x[l] * y[l])
            case T_DIV: BIN(x[l] / y[l])
            case T_NEG: UN(-x[l])
            case T_SQ: UN(x[l] * x[l])
            case T_TWICE: UN(2.0 * x[l])
            case T_INV: UN(1.0 / x[l])
            case T_SQRT: UN(sqrt(x[l]))
            case T_FABS: UN(fabs(x[l]))
            case T_SIN: UN(sin(x[l]))
            case T_COS: UN(cos(x[l]))
            case T_TAN: UN(tan(x[l]))
            case T_ASIN: UN(asin(x[l]))
            case T_ACOS: UN(acos(x[l]))
            case T_ATAN: UN(atan(x[l]))
            case T_ATAN2: BIN(atan2(x[l], y[l]))
            case T_EXP: UN(exp(x[l]))
            case T_LOG: UN(log(x[l]))
            case T_POW: BIN(pow(x[l], y[l]))
            case T_CONSTPOW: BIN(pow(x[l], y[l]))
            case T_LT: BIN((double)(x[l] < y[l]))
            case T_LE: BIN((double)(x[l] <= y[l]))
            case T_EQ: BIN((double)(x[l] == y[l]))
            case T_NE: BIN((double)(x[l] != y[l]))
            case T_AND: BIN((double)((x[l] != 0.0) & (y[l] != 0.0)))
            case T_OR: BIN((double)((x[l] != 0.0) | (y[l] != 0.0)))
            case T_NOT: UN((double)(x[l] == 0.0))
            case T_IF_ELSE_ZERO: BIN(x[l] != 0.0 ? y[l] : 0.0)
            case T_FMIN: BIN(fmin(x[l], y[l]))
            case T_FMAX: BIN(fmax(x[l], y[l]))
            case T_FLOOR: UN(floor(x[l]))
            case T_CEIL: UN(ceil(x[l]))
            case T_SIGN: UN(x[l] < 0.0 ? -1.0 : (x[l] > 0.0 ? 1.0 : x[l]))
            case T_TANH: UN(tanh(x[l]))
            case T_SINH: UN(sinh(x[l]))
            case T_COSH: UN(cosh(x[l]))
            case T_FMOD: BIN(fmod(x[l], y[l]))
            case T_COPYSIGN: BIN(copysign(x[l], y[l]))
            case T_HYPOT: BIN(hypot(x[l], y[l]))
            case T_ERF: UN(erf(x[l]))
            case T_LOG1P: UN(log1p(x[l]))
            case T_EXPM1: UN(expm1(x[l]))
            default: break;
            }
        }
    }
}

/* n frames, W lanes at a time (work: sz_w * W doubles), for W = 8, 12, ..., 40: model/tape.py
   picks the W that covers a call's frames in the fewest blocks of at most 40 with the fewest
   lanes past the last frame (each block reads the whole tape: its dispatch, not the lanes'
   arithmetic, is most of the time; measured on rlu-run's mtu_geometry, 72 frames: 3.0-3.6 ms
   in three blocks of 32, 2.2-2.8 ms in two of 36, 2.6-3.0 ms in one of 72, whose registers
   no longer fit the cache). W is a constant in each, so that its lane loops are unrolled and
   vectorised: as one function taking W, 36 lanes took 2.9 ms. */
#define TAPE_RUN(W_)                                                                            \
    void tape_run_##W_(long n, long n_instr, const int32_t *op, const int32_t *a,              \
                       const int32_t *b, const int32_t *o, const double *cst,                  \
                       const double *const *inputs, const long *in_nnz,                        \
                       double *const *outputs, const long *out_nnz, double *w) {               \
        run(W_, n, n_instr, op, a, b, o, cst, inputs, in_nnz, outputs, out_nnz, w);            \
    }
TAPE_RUN(8)
TAPE_RUN(12)
TAPE_RUN(16)
TAPE_RUN(20)
TAPE_RUN(24)
TAPE_RUN(28)
TAPE_RUN(32)
TAPE_RUN(36)
TAPE_RUN(40)
