"""The cylinder's kernels as C from the compiled-function cache (model/wrapping/_native.py).

The C lane kernels are generated from the same CasADi instructions as the Numba ones
(tools/make_wrap_kernels.py), the axial iteration is the Numba kernel's statements in C, and
both are compiled with ``-ffp-contract=off``: the same operations in the same order, so the
results must equal the Numba kernels' bit for bit (values, derivatives, NaN where they have
NaN), on the lanes of every quadrant and on degenerate segments. A process that finds the
library in the cache must not import Numba (the point of the library: ~0.5 s of a run).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from musclesolve.errors import InputError
from musclesolve.model import compiled
from musclesolve.model import wrapping as W
from musclesolve.model.wrapping import _jet, _native, cylinder
from tests.native_cache import check_first_miss, equal_bits, library_cache

pytestmark = pytest.mark.skipif(not compiled.compiler_available(), reason="needs a C compiler")

QUADRANTS = ["all", "+x", "-x", "+y", "-y", "+z", "-z"]


def _segments(seed: int, n: int, k: int) -> tuple[_jet.Jet, _jet.Jet]:
    """Segments around cylinders of radius ~0.02 m, length ~0.2 m (wrapped, mandatory,
    no-wrap and inside-radius lanes), with k seeds; the last lanes degenerate: a zero-length
    segment, a point on the axis, a segment along the axis, parallel to it, through it."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = rng.normal(size=(n, 3)) * np.array([0.015, 0.015, 0.04])
    p, s = c + 0.06 * d, c - 0.06 * d
    odd = [
        ([0.03, 0.01, 0.02], [0.03, 0.01, 0.02]),
        ([0.0, 0.0, 0.01], [0.05, -0.02, -0.03]),
        ([0.0, 0.0, 0.05], [0.0, 0.0, -0.05]),
        ([0.03, 0.0, 0.05], [0.03, 0.0, -0.05]),
        ([0.05, 0.0, 0.0], [-0.05, 0.0, 0.0]),
    ]
    for i, (a, b) in enumerate(odd):
        p[-1 - i], s[-1 - i] = a, b
    return _jet.Jet(p, rng.normal(size=(n, 3, k))), _jet.Jet(s, rng.normal(size=(n, 3, k)))


_equal = equal_bits


@pytest.fixture(scope="module")
def native_cache(tmp_path_factory):
    """The library in a cache of its own, reached as a first run reaches it
    (:func:`tests.native_cache.library_cache`)."""
    yield from library_cache(tmp_path_factory, _native.kernels, "native-cache")


def test_a_miss_uses_numba_and_compiles_the_library_in_the_background(native_cache):
    """The first run finds no library: None (the callers' Numba kernels), and one job, of C
    sources, for the background process, which leaves the library and nothing else."""
    check_first_miss(native_cache, _native.LIBRARY)


@pytest.mark.parametrize("single_wrap", [True, False], ids=["single", "multi"])
@pytest.mark.parametrize("jets", [True, False], ids=["jets", "values"])
def test_c_kernels_equal_the_numba_kernels_bit_for_bit(
    native_cache, single_wrap, jets, monkeypatch
):
    """cylinder_wrap_runs over cylinders of every quadrant (radii and lengths differ) with the
    C kernels and with the Numba kernels: statuses, tangent points, surface and path lengths
    and their derivatives, the same bits; the axial iteration (multi) runs in C too."""
    cyls = [
        W.WrapCylinder(name=f"c{i}", body="b", radius=0.02 - 0.001 * i, length=0.2, quadrant=q)
        for i, q in enumerate(QUADRANTS)
    ]
    sizes = [60] * len(cyls)
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    p, s = _segments(23, int(bounds[-1]), 13)
    pp, ss = (p, s) if jets else (p.v, s.v)
    calls = {"lanes_runs": 0, "spiral_adjust_lanes": 0}
    for name in calls:
        real = getattr(_native.NativeKernels, name)

        def counted(self, *a, _real=real, _name=name, **kw):  # type: ignore[no-untyped-def]
            calls[_name] += 1
            return _real(self, *a, **kw)

        monkeypatch.setattr(_native.NativeKernels, name, counted)
    got = {}
    for native in (True, False):
        monkeypatch.setattr(cylinder, "_NATIVE", native)
        with np.errstate(all="ignore"):
            got[native] = W.cylinder_wrap_runs(cyls, bounds, pp, ss, single_wrap=single_wrap)
    # guards: the C kernels ran (lanes once, the axial iteration for the multi-object case),
    # and every outcome occurs
    assert calls["lanes_runs"] == 1
    assert calls["spiral_adjust_lanes"] == (0 if single_wrap else 1)
    statuses = set(got[True].status.tolist())
    assert {W.NO_WRAP, W.INSIDE_RADIUS, W.MANDATORY_WRAP, W.WRAPPED} <= statuses
    for f in ("status", "r1", "r2", "surface_length", "length", "length_gradient"):
        _equal(getattr(got[True], f), getattr(got[False], f), f)
    assert (got[True].length_gradient is not None) == jets


def test_fresh_process_with_the_library_in_the_cache_imports_no_numba(native_cache, tmp_path):
    """What a second run does: a new process wraps multi-object cylinder segments (the lane
    kernels and the axial iteration, with derivatives) from the cache's library — without
    importing Numba — and gets this process's Numba-kernel results bit for bit."""
    code = textwrap.dedent(
        """
        import sys
        import numpy as np
        sys.path.insert(0, sys.argv[2])
        from test_wrapping_native import _segments
        from musclesolve.model import wrapping as W

        cyls = [W.WrapCylinder(name="a", body="b", radius=0.02, length=0.2, quadrant="-y"),
                W.WrapCylinder(name="c", body="b", radius=0.015, length=0.1)]
        p, s = _segments(5, 120, 4)
        with np.errstate(all="ignore"):
            r = W.cylinder_wrap_runs(cyls, [0, 70, 120], p, s, single_wrap=False)
        np.savez(sys.argv[1], length=r.length, gradient=r.length_gradient, r1=r.r1)
        print(sorted(m for m in sys.modules if m.split(".")[0] == "numba"))
        """
    )
    out = tmp_path / "result.npz"
    env = dict(os.environ, MUSCLESOLVE_CACHE_DIR=str(native_cache["folder"]))
    env["MUSCLESOLVE_BACKGROUND_COMPILE"] = "0"
    res = subprocess.run(
        [sys.executable, "-c", code, str(out), str(Path(__file__).parent)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"  # no numba module at all
    cyls = [
        W.WrapCylinder(name="a", body="b", radius=0.02, length=0.2, quadrant="-y"),
        W.WrapCylinder(name="c", body="b", radius=0.015, length=0.1),
    ]
    p, s = _segments(5, 120, 4)
    cylinder_native = cylinder._NATIVE
    try:
        cylinder._NATIVE = False  # the Numba kernels
        with np.errstate(all="ignore"):
            ref = W.cylinder_wrap_runs(cyls, [0, 70, 120], p, s, single_wrap=False)
    finally:
        cylinder._NATIVE = cylinder_native
    got = np.load(out)
    assert int(np.sum(ref.active)) > 20  # guard: many lanes wrap
    _equal(got["length"], ref.length, "length")
    _equal(got["gradient"], ref.length_gradient, "length gradient")
    _equal(got["r1"], ref.r1, "r1")


@pytest.mark.parametrize("quadrant", QUADRANTS)
def test_the_value_kernels_write_the_full_kernels_values(native_cache, quadrant):
    """``lanes_runs(values_only=True)`` (the ``lanes_*_values`` kernels, the same instructions
    without the Jacobian's) writes the first 9 columns of the full kernel, the same bits (NaN
    where it has NaN), and leaves the Jacobian's columns as they were."""
    k = native_cache["kernels"]
    cyl = W.WrapCylinder(name="c", body="b", radius=0.018, length=0.2, quadrant=quadrant)
    p, s = _segments(29, 300, 1)
    run = [(cylinder._lanes_kernel_name(cyl), 0, 300, cyl.radius, cyl.length, cyl.wrap_sign)]
    full, vals = np.zeros((300, 51)), np.full((300, 51), 7.0)
    k.lanes_runs(run, p.v, s.v, full)
    k.lanes_runs(run, p.v, s.v, vals, values_only=True)
    statuses = set(np.rint(full[:, 0]).astype(int).tolist())
    assert W.NO_WRAP in statuses and max(statuses) >= W.WRAPPED  # guard: some wrap, some not
    _equal(vals[:, :9], full[:, :9], "values")
    assert np.all(vals[:, 9:] == 7.0)


def test_the_kernels_refuse_arrays_they_would_not_write_back(native_cache):
    """The C kernels take C-contiguous float64 arrays; a strided or read-only output is an
    error (a silent copy would lose the results)."""
    k = native_cache["kernels"]
    p = np.zeros((4, 3))
    out = np.zeros((4, 51))
    with pytest.raises(TypeError, match="C-contiguous"):
        k.lanes_runs([("lanes_all", 0, 4, 0.02, 0.2, 0.0)], p, p, np.zeros((4, 102))[:, ::2])
    out.flags.writeable = False
    with pytest.raises(TypeError, match="read-only"):
        k.lanes_runs([("lanes_all", 0, 4, 0.02, 0.2, 0.0)], p, p, out)
    with pytest.raises(ValueError, match="run 2:9"):
        k.lanes_runs([("lanes_all", 2, 9, 0.02, 0.2, 0.0)], p, p, np.zeros((4, 51)))


def test_the_c_sources_are_up_to_date():
    """Guards against editing ``_cylinder_core`` or the generator without re-running
    tools/make_wrap_kernels.py: the generated C is what the generator writes now."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    try:
        import make_wrap_kernels
    finally:
        sys.path.pop(0)
    assert _native.SOURCES[0].read_text() == make_wrap_kernels.generate_c()


def _multi_cylinder_paths(seed: int) -> list[dict]:
    """wrapped_path_lengths' arguments for paths over several cylinders (every quadrant kind,
    rotated and offset objects, point ranges, an inactive object, three objects), frames
    scattered so that segments miss, wrap, must wrap and start inside a cylinder."""
    rng = np.random.default_rng(seed)
    cyl = W.WrapCylinder
    c1 = cyl(name="c1", body="b", radius=0.01, length=0.2, xyz_body_rotation=(0.3, 0, 0))
    c2 = cyl(name="c2", body="b", radius=0.01, length=0.2, translation=(0.1, 0.0, 0.0))
    c3 = cyl(name="c3", body="b", radius=0.015, length=0.3, quadrant="+y")
    c4 = cyl(
        name="c4", body="b", radius=0.012, length=0.05, quadrant="-x", translation=(0.05, 0, 0)
    )
    off = cyl(name="off", body="b", radius=0.015, length=0.3, active=False)
    base = np.array([[-0.05, 0.005, 0.03], [0.05, 0.004, -0.02], [0.15, 0.003, 0.01]])
    specs = [  # (objects, ranges, frames, scatter [m])
        ((c1, c2), ((-1, -1), (-1, -1)), 40, 0.01),
        ((c3, c2), ((1, 2), (2, 3)), 43, 0.01),
        ((c4, c1), ((-1, -1), (-1, -1)), 40, 0.03),
        ((off, c1), ((-1, -1), (-1, -1)), 30, 0.01),
        ((c2, c1), ((-1, -1), (-1, -1)), 40, 0.03),
        ((c1, c2, c4), ((-1, -1),) * 3, 40, 0.02),
    ]
    paths = []
    for objs, ranges, n, scatter in specs:
        pts = base[None] + scatter * rng.standard_normal((n, 3, 3))
        paths.append(
            {
                "points": pts,
                "path_wraps": [
                    W.PathWrap(o.name, range=r) for o, r in zip(objs, ranges, strict=True)
                ],
                "wrap_objects": list(objs),
                "wrap_body_rotations": [
                    W.body_fixed_xyz(tuple(0.2 * rng.standard_normal(3)))[None] for _ in objs
                ],
                "wrap_body_positions": [0.005 * rng.standard_normal((n, 3)) for _ in objs],
            }
        )
    return paths


def _count_multi_wrap_calls(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The statuses of the C multi-wrap kernel's calls from now on (the kernel still runs)."""
    calls: list[int] = []
    real = _native.NativeKernels.multi_wrap_cylinders

    def counted(self, *a):  # type: ignore[no-untyped-def]
        out = real(self, *a)
        calls.append(out[0])
        return out

    monkeypatch.setattr(_native.NativeKernels, "multi_wrap_cylinders", counted)
    return calls


@pytest.mark.parametrize("seed", [7, 11])
def test_multi_wrap_in_c_equals_the_numpy_passes_bit_for_bit(native_cache, seed, monkeypatch):
    """Paths over several cylinders without derivatives run OpenSim's passes in the C kernel
    (``_multi_wrap_kernel.c``); its lengths, wrapped objects, segments, tangent points (where
    they are and where OpenSim's cache reports them) and final paths are the numpy code's, bit
    for bit, lane by lane, for batched paths of different objects, ranges and poses. (The
    check each process makes before using the kernel, ``_native_multi_agrees``, passes here.)"""
    from musclesolve.model.wrapping import path as P

    assert P._native_multi_agrees()  # the check a process makes once (before counting calls)
    paths = _multi_cylinder_paths(seed)
    calls = _count_multi_wrap_calls(monkeypatch)
    got = {}
    for native in (True, False):
        monkeypatch.setattr(P, "_NATIVE_MULTI", native)
        got[native] = W.wrapped_path_lengths(paths)
    assert calls and all(c == 0 for c in calls), calls  # guard: the C kernel ran, and finished
    wrapped = both = 0
    for a, b in zip(got[True], got[False], strict=True):
        for f in ("length", "wrap_active", "segment", "r1", "r2", "cached_r1", "cached_r2"):
            _equal(getattr(a, f), getattr(b, f), f)
        _equal(a.extras["order"], b.extras["order"], "order")
        wrapped += int(a.wrap_active.sum())
        both += int(np.all(a.wrap_active, axis=1).sum())
    assert wrapped > 100 and both > 10, (wrapped, both)  # guard: the passes are exercised


def test_the_multi_wrap_check_is_remembered_per_blas_environment(native_cache, monkeypatch):
    """The answer of the C-equals-numpy check is kept on disk for this library, numpy and the
    environment variables that pick numpy's or OpenBLAS's kernels (an ``OPENBLAS_CORETYPE``
    override sums otherwise under the same numpy): the same environment reads the remembered
    answer; another one runs the check again and remembers it apart."""
    from musclesolve.model.wrapping import path as P

    for name in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(P, "_AGREES", {})
    runs: list[int] = []
    check = P._check_native_multi
    monkeypatch.setattr(P, "_check_native_multi", lambda: runs.append(1) or check())
    folder = Path(os.environ["MUSCLESOLVE_CACHE_DIR"])
    before = set(folder.glob("multi_wrap_agrees-*.check"))

    def ask() -> bool:
        P._AGREES.clear()  # as a new process
        return P._native_multi_agrees()

    assert ask() and ask()
    assert len(runs) <= 1  # (0: an earlier test of this cache asked in this environment)
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Haswell")
    runs.clear()
    assert ask() and ask()
    assert runs == [1]
    assert len(set(folder.glob("multi_wrap_agrees-*.check")) - before) >= 1


def test_multi_wrap_in_c_leaves_bad_points_to_the_numpy_code(native_cache, monkeypatch):
    """A non-finite point: the C kernel stops (its status: 1 + the lane) and the numpy code
    raises its error, which names the frame."""
    from musclesolve.model.wrapping import path as P

    assert P._native_multi_agrees()  # the check a process makes once (before counting calls)
    paths = _multi_cylinder_paths(7)[:1]
    paths[0]["points"] = paths[0]["points"].copy()
    paths[0]["points"][5, 1, 2] = np.nan
    calls = _count_multi_wrap_calls(monkeypatch)
    with pytest.raises(InputError, match="non-finite coordinates at frame"):
        W.wrapped_path_lengths(paths)
    assert calls == [6]


def _layouts(rng: np.random.Generator, shape: tuple[int, ...]) -> dict[str, np.ndarray]:
    """An array of ``shape`` (derivative directions last) C-contiguous, and with the
    directions outermost in memory (the layout of ``PathGeometry``'s Jacobian rows taken by
    fancy indexing, ``J[frames, rows][:, :, cols]``)."""
    a = rng.standard_normal(shape)
    outer = np.moveaxis(np.ascontiguousarray(np.moveaxis(a, -1, 0)), 0, -1)
    return {"contiguous": a, "directions-outer": outer}


@pytest.mark.parametrize("k", [1, 5])
@pytest.mark.parametrize("layout", ["contiguous", "directions-outer"])
def test_einsum_order_is_the_one_the_c_gradient_assumes(k, layout):
    """``_native.einsum_inner`` says in which order numpy's einsum sums the three products of
    ``"nijk,nj->nik"`` on a layout; the C gradient sums them in that order (a numpy whose
    einsum changed its order fails here, and the C gradient then needs the new one)."""
    rng = np.random.default_rng(3)
    d = _layouts(rng, (40, 3, 3, k))[layout]
    rel = rng.standard_normal((40, 3))
    got = np.einsum("nijk,nj->nik", d, rel)
    p = [d[:, :, j, :] * rel[:, None, j, None] for j in range(3)]
    inner = _native.einsum_inner(d, 2, 3)
    assert inner == (k == 1 or layout == "directions-outer")
    _equal(got, (p[0] + p[2]) + p[1] if inner else (p[0] + p[1]) + p[2], "einsum order")


@pytest.mark.parametrize("k", [1, 7])
@pytest.mark.parametrize("layout", ["contiguous", "directions-outer"])
def test_fixed_tangent_gradient_in_c_equals_numpy_bit_for_bit(native_cache, k, layout):
    """OpenSim's moment-arm and speed gradients with the tangent points fixed on their bodies
    (``paths._fixed_tangent_gradient``) in C equal the numpy code's bit for bit, on paths over
    several cylinders (wrapped, unwrapped, swapped frames), for both layouts of the
    derivatives and one or several directions."""
    from musclesolve.model import paths as P

    assert P._native_gradient_agrees(native_cache["kernels"])  # the process's check, once
    rng = np.random.default_rng(5)
    kw = _multi_cylinder_paths(11)[5]  # three cylinders
    res = W.wrapped_path_lengths([kw])[0]
    n, n_pts, _ = kw["points"].shape
    n_w = len(kw["wrap_objects"])
    rots = [np.ascontiguousarray(np.broadcast_to(r, (n, 3, 3))) for r in kw["wrap_body_rotations"]]
    poss = [np.ascontiguousarray(p) for p in kw["wrap_body_positions"]]
    dpts = _layouts(rng, (n, n_pts, 3, k))[layout]
    drots = [_layouts(rng, (n, 3, 3, k))[layout] for _ in range(n_w)]
    dposs = [_layouts(rng, (n, 3, k))[layout] for _ in range(n_w)]
    bodies = (["ground", "b", "shank"], ["b", "shank", "b"])
    got = {}
    for native in (True, False):
        mp = pytest.MonkeyPatch()
        mp.setattr(P, "_NATIVE_GRADIENT", native)
        calls = []
        real = _native.NativeKernels.fixed_tangent_gradient

        def counted(self, *a, _real=real, _calls=calls):  # type: ignore[no-untyped-def]
            _calls.append(1)
            return _real(self, *a)

        mp.setattr(_native.NativeKernels, "fixed_tangent_gradient", counted)
        got[native] = P._fixed_tangent_gradient(
            res, kw["points"], dpts, rots, poss, drots, dposs, *bodies
        )
        mp.undo()
        assert len(calls) == (1 if native else 0)  # guard: the C kernel ran (or did not)
    for i, what in enumerate(("g_ma", "g_v")):
        _equal(got[True][i], got[False][i], what)
    assert int(res.wrap_active.sum()) > 20  # guard: tangent points on the paths
