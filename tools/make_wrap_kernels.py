"""Generate ``src/musclesolve/model/wrapping/_cylinder_lanes_kernel.py`` (not shipped).

The single-wrap cylinder of OpenSim (``WrapCylinder::wrapLine`` up to the tangent points and the
helix length) is written once, over a small backend, in
:func:`musclesolve.model.wrapping.cylinder._cylinder_core`. Built on CasADi ``SX`` symbols it is
a straight-line program (every choice an ``if_else``); with its Jacobian with respect to the two
segment points (CasADi's automatic differentiation) it is about 3100 scalar instructions. This
script walks those instructions (``Function.instruction_id/input/output``) and writes them out as
plain Python statements inside a Numba kernel that loops over lanes, so the same operations
run in machine code, with their exact derivatives, without CasADi's virtual machine.

One kernel per kind of quadrant: unconstrained (``quadrant="all"``), and constrained about x, y
or z (the sign, ±1, is an input). Re-run after changing ``_cylinder_core``:

    .venv/bin/python tools/make_wrap_kernels.py

``tests/test_wrapping_kernels.py`` checks that the file is up to date (the source text it was
generated from is hashed into it: ``cylinder.lanes_source_stamp``) and that it agrees with
CasADi and with the numpy code.
"""

from __future__ import annotations

import sys
from pathlib import Path

import casadi as ca

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "src" / "musclesolve" / "model" / "wrapping" / "_cylinder_lanes_kernel.py"
#: the same kernels as C (compiled into the compiled-function cache, loaded with ctypes:
#: model/wrapping/_native.py), written from the same instructions
OUT_C = OUT.with_suffix(".c")

#: (function name, quadrant axis, constrained)
VARIANTS = (
    ("lanes_all", 0, False),
    ("lanes_x", 0, True),
    ("lanes_y", 1, True),
    ("lanes_z", 2, True),
)

_BIN = {
    "OP_ADD": "{0} + {1}",
    "OP_SUB": "{0} - {1}",
    "OP_MUL": "{0} * {1}",
    "OP_DIV": "{0} / {1}",
    "OP_ATAN2": "math.atan2({0}, {1})",
    # comparisons and logic without branches (a branch per instruction would give Numba
    # thousands of basic blocks): a bool times 1.0; if_else_zero through a small function
    "OP_LT": "({0} < {1}) * 1.0",
    "OP_LE": "({0} <= {1}) * 1.0",
    "OP_EQ": "({0} == {1}) * 1.0",
    "OP_NE": "({0} != {1}) * 1.0",
    "OP_AND": "(({0} != 0.0) & ({1} != 0.0)) * 1.0",
    "OP_OR": "(({0} != 0.0) | ({1} != 0.0)) * 1.0",
    "OP_IF_ELSE_ZERO": "_if_else_zero({0}, {1})",
}
_UN = {
    "OP_ASSIGN": "{0}",
    "OP_NEG": "-{0}",
    "OP_SQ": "{0} * {0}",
    "OP_TWICE": "2.0 * {0}",
    "OP_INV": "1.0 / {0}",
    "OP_SQRT": "math.sqrt({0})",
    "OP_FABS": "abs({0})",
    "OP_ACOS": "math.acos({0})",
    "OP_NOT": "({0} == 0.0) * 1.0",
}


def _function(axis: int, constrained: bool, jacobian: bool = True) -> ca.Function:
    from musclesolve.model.wrapping._ops import ca_ops
    from musclesolve.model.wrapping.cylinder import _cylinder_core

    o = ca_ops()
    p, s = ca.SX.sym("p", 3), ca.SX.sym("s", 3)
    radius, length, sign = ca.SX.sym("radius"), ca.SX.sym("length"), ca.SX.sym("sign")
    status, r1, r2, long_wrap, surf = _cylinder_core(
        o, (p[0], p[1], p[2]), (s[0], s[1], s[2]), radius, length, axis, sign if constrained else 0
    )
    y = ca.vertcat(*r1, *r2, surf)
    lw = ca.if_else(long_wrap, 1.0, 0.0) if isinstance(long_wrap, ca.SX) else ca.SX(0.0)
    if not jacobian:  # the same instructions for these outputs, without the Jacobian's
        return ca.Function("f", [p, s, radius, length, sign], [status, lw, y])
    jac = ca.densify(ca.jacobian(y, ca.vertcat(p, s)))
    return ca.Function("f", [p, s, radius, length, sign], [status, lw, y, jac])


#: the C spelling of the operations (``_C_BIN``/``_C_UN``: the same operation as in
#: ``_BIN``/``_UN``, IEEE double arithmetic, the same libm functions)
_C_BIN = {
    "OP_ADD": "{0} + {1}",
    "OP_SUB": "{0} - {1}",
    "OP_MUL": "{0} * {1}",
    "OP_DIV": "{0} / {1}",
    "OP_ATAN2": "atan2({0}, {1})",
    "OP_LT": "(double)({0} < {1})",
    "OP_LE": "(double)({0} <= {1})",
    "OP_EQ": "(double)({0} == {1})",
    "OP_NE": "(double)({0} != {1})",
    "OP_AND": "(double)(({0} != 0.0) & ({1} != 0.0))",
    "OP_OR": "(double)(({0} != 0.0) | ({1} != 0.0))",
    "OP_IF_ELSE_ZERO": "if_else_zero({0}, {1})",
}
_C_UN = {
    "OP_ASSIGN": "{0}",
    "OP_NEG": "-{0}",
    "OP_SQ": "{0} * {0}",
    "OP_TWICE": "2.0 * {0}",
    "OP_INV": "1.0 / {0}",
    "OP_SQRT": "sqrt({0})",
    "OP_FABS": "fabs({0})",
    "OP_ACOS": "acos({0})",
    "OP_NOT": "(double)({0} == 0.0)",
}


def _c_constant(x: float) -> str:
    if x != x:
        return "NAN"
    if x in (float("inf"), float("-inf")):
        return "INFINITY" if x > 0 else "-INFINITY"
    return repr(x)


def _body(f: ca.Function, c: bool = False) -> list[str]:
    names = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}
    offsets = [0]
    for k in range(f.n_out()):
        offsets.append(offsets[-1] + f.nnz_out(k))
    if c:
        args: tuple[str, ...] = ("p[3 * i + {}]", "s[3 * i + {}]", "radius", "length", "sign")
        binary, unary = _C_BIN, _C_UN
    else:
        args = ("p[i, {}]", "s[i, {}]", "radius", "length", "sign")
        binary, unary = _BIN, _UN
    lines = []
    # CasADi reuses its work registers; here every instruction gets a variable of its own
    # (static single assignment: what Numba would otherwise reconstruct, at a cost)
    cur: dict[int, str] = {}

    def w(j: int) -> str:
        return cur[j]

    for k in range(f.n_instructions()):
        op = names[f.instruction_id(k)]
        i_, o_ = f.instruction_input(k), f.instruction_output(k)
        if op == "OP_OUTPUT":
            at = offsets[o_[0]] + o_[1]
            lines.append(f"o[{at}] = {w(i_[0])};" if c else f"out[i, {at}] = {w(i_[0])}")
            continue
        if op == "OP_CONST":
            x = float(f.instruction_constant(k))
            rhs = _c_constant(x) if c else repr(x)
        elif op == "OP_INPUT":
            rhs = args[i_[0]].format(i_[1])
        elif op in binary:
            rhs = binary[op].format(w(i_[0]), w(i_[1]))
        elif op in unary:
            rhs = unary[op].format(w(i_[0]))
        else:
            raise SystemExit(f"make_wrap_kernels: CasADi operation {op} has no translation")
        cur[o_[0]] = f"t{k}"
        lines.append(f"const double t{k} = {rhs};" if c else f"t{k} = {rhs}")
    return lines


def generate() -> str:
    from musclesolve.model.wrapping.cylinder import lanes_source_stamp

    parts = [
        '"""Generated by tools/make_wrap_kernels.py from ``cylinder._cylinder_core``: do not edit.',
        "",
        "OpenSim's single-wrap cylinder (``WrapCylinder::wrapLine`` up to the tangent points, and",
        "the helix length) over lanes, with the Jacobian of (r1, r2, surface length) with respect",
        "to the two segment points (CasADi's automatic differentiation of the same expression),",
        "as straight-line Numba code. Each kernel: ``p``, ``s`` (n, 3) points in the cylinder's",
        "frame [m], ``radius``, ``length`` [m], ``sign`` (the quadrant's ±1; unused by",
        "``lanes_all``), ``out`` (n, 51): status, long_wrap (1/0), r1, r2, surface length, then",
        "the 7 × 6 Jacobian ∂(r1, r2, surface)/∂(p, s) column-major.",
        '"""',
        "",
        "# ruff: noqa",
        "# fmt: off",
        "",
        "from __future__ import annotations",
        "",
        "import math",
        "",
        "import numba",
        "",
        f'SOURCE_STAMP = "{lanes_source_stamp()}"',
        "#: width of a lane's output row",
        "N_OUT = 51",
        "#: the kernels, compiled into the package by its build (setup.py)",
        f"KERNELS = {tuple(v[0] for v in VARIANTS)!r}",
        "",
        "",
        "def signature(name: str) -> object:",
        '    """The one signature compiled for each kernel (C-contiguous float64 arrays)."""',
        "    from numba import types",
        "",
        '    a2 = types.Array(types.float64, 2, "C")',
        "    f8 = types.float64",
        "    return types.void(a2, a2, f8, f8, f8, a2)",
        "",
        "",
        "@numba.njit(cache=True, nogil=True)",
        "def _if_else_zero(c, x):  # pragma: no cover (machine code)",
        '    """CasADi\'s if_else_zero: x where c is nonzero, else 0 (also for x = inf or NaN)."""',
        "    return x if c != 0.0 else 0.0",
        "",
    ]
    for name, axis, constrained in VARIANTS:
        f = _function(axis, constrained)
        assert sum(f.nnz_out(k) for k in range(f.n_out())) == 51
        parts += [
            "",
            '@numba.njit(cache=True, nogil=True, error_model="numpy")',
            f"def {name}(p, s, radius, length, sign, out):  # pragma: no cover (machine code)",
            "    for i in range(p.shape[0]):",
        ]
        parts += ["        " + line for line in _body(f)]
        parts.append("")
    return "\n".join(parts)


def generate_c() -> str:
    """The C translation unit of the same kernels: ``void lanes_<quadrant>(long n, const
    double *p, const double *s, double radius, double length, double sign, double *out)``,
    the arrays C-contiguous as the Numba kernels take them."""
    from musclesolve.model.wrapping.cylinder import lanes_source_stamp

    parts = [
        "/* Generated by tools/make_wrap_kernels.py from cylinder._cylinder_core: do not edit.",
        "",
        "   The kernels of _cylinder_lanes_kernel.py (the same CasADi instructions, the same",
        "   operations in the same order) as C, for the compiled-function cache",
        "   (model/wrapping/_native.py); compiled with -ffp-contract=off so that no",
        "   multiply-add is fused and the results equal the Numba kernels' bit for bit.",
        "   p, s: n x 3, out: n x 51 (status, long_wrap, r1, r2, surface length, then the",
        "   7 x 6 Jacobian d(r1, r2, surface)/d(p, s) column-major), C order. The",
        "   lanes_<quadrant>_values kernels write the first 9 columns only (the values,",
        "   from the same instructions without the Jacobian's: the same bits, ~4x less work).",
        f"   SOURCE_STAMP {lanes_source_stamp()} */",
        "",
        "#include <math.h>",
        "#include <stdint.h>",
        "#include <string.h>",
        "",
        "/* CasADi's if_else_zero: x where c is nonzero, else +0.0 (also for x = inf or NaN),",
        "   without a branch (a mask on x's bits: the kernels have hundreds of them, and",
        "   branches on the lanes' data are mispredicted) */",
        "static inline double if_else_zero(double c, double x) {",
        "    uint64_t bits;",
        "    memcpy(&bits, &x, sizeof bits);",
        "    bits &= -(uint64_t)(c != 0.0);",
        "    memcpy(&x, &bits, sizeof bits);",
        "    return x;",
        "}",
        "",
    ]
    for name, axis, constrained in VARIANTS:
        f = _function(axis, constrained)
        parts += [
            f"void {name}(long n, const double *p, const double *s, double radius,",
            "        double length, double sign, double *out) {",
            "    (void)sign;",
            "    for (long i = 0; i < n; ++i) {",
            "        double *o = out + 51 * i;",
        ]
        parts += ["        " + line for line in _body(f, c=True)]
        parts += ["    }", "}", ""]
    for name, axis, constrained in VARIANTS:
        f = _function(axis, constrained, jacobian=False)
        assert sum(f.nnz_out(k) for k in range(f.n_out())) == 9
        parts += [
            f"void {name}_values(long n, const double *p, const double *s, double radius,",
            "        double length, double sign, double *out) {",
            "    (void)sign;",
            "    for (long i = 0; i < n; ++i) {",
            "        double *o = out + 51 * i;",
        ]
        parts += ["        " + line for line in _body(f, c=True)]
        parts += ["    }", "}", ""]
    return "\n".join(parts)


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "src"))
    OUT.write_text(generate())
    OUT_C.write_text(generate_c())
    print(f"wrote {OUT.relative_to(ROOT)}, {OUT_C.relative_to(ROOT)}")
