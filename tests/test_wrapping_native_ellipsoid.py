"""The ellipsoid's and the frames' kernels as C from the compiled-function cache
(model/wrapping/_native.py: ``_ellipsoid_kernel.c``, ``_frames_kernel.c``).

The C is the Numba kernels' statements (the same operations in the same order, compiled with
``-ffp-contract=off``; the tangent-point iteration's 4 x 4 inverse is the LAPACK dgetrf and
dgetri that Numba's ``np.linalg.inv`` calls), so the results must equal the Numba kernels' bit
for bit: statuses, tangent points, lengths and their derivatives, for every PathWrap method,
quadrants, and degenerate segments (zero length, through the centre, on an axis: the one-frame
special cases, end points inside). A process that finds the library in the cache must import
neither Numba nor SciPy (the point of the library: ~0.5-1 s of an arm26 run).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from musclesolve.errors import ModelError
from musclesolve.model import compiled
from musclesolve.model import wrapping as W
from musclesolve.model.wrapping import _jet, _native, ellipsoid, path
from tests.native_cache import check_first_miss, equal_bits, frames_case, library_cache

pytestmark = [
    pytest.mark.skipif(not compiled.compiler_available(), reason="needs a C compiler"),
    pytest.mark.skipif(_native.scipy_lapack() is None, reason="needs SciPy's LAPACK (a wheel)"),
]


def _segments(seed: int, n: int, k: int, on_axis: bool = True) -> tuple[_jet.Jet, _jet.Jet]:
    """Segments around an ellipsoid of semi-axes ~(0.03, 0.02, 0.025) m (crossing it, missing
    it, end points inside), with k seeds; the last lanes degenerate: a zero-length segment,
    one through the centre, one along the y axis (sampled points on an axis: the one-frame
    special cases; without ``on_axis`` 1 mm beside it), one in the plane z = 0, one from the
    centre."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = rng.normal(scale=0.018, size=(n, 3))
    p, s = c + 0.05 * d, c - 0.05 * d
    odd = [
        ([0.03, 0.01, 0.02], [0.03, 0.01, 0.02]),
        ([0.05, 0.01, -0.03], [-0.05, -0.01, 0.03]),
        ([0.0 if on_axis else 0.001, 0.05, 0.0], [0.0 if on_axis else 0.001, -0.05, 0.0]),
        ([0.05, 0.01, 0.0], [-0.05, 0.002, 0.0]),
        ([0.0, 0.0, 0.0], [0.06, -0.02, 0.01]),
    ]
    for i, (a, b) in enumerate(odd):
        p[-1 - i], s[-1 - i] = a, b
    return _jet.Jet(p, rng.normal(size=(n, 3, k))), _jet.Jet(s, rng.normal(size=(n, 3, k)))


_equal = equal_bits


@pytest.fixture(scope="module")
def native_cache(tmp_path_factory):
    """The library in a cache of its own, reached as a first run reaches it
    (:func:`tests.native_cache.library_cache`)."""
    yield from library_cache(tmp_path_factory, _native.ellipsoid_kernels, "native-ellipsoid-cache")


def test_a_miss_uses_numba_and_compiles_the_library_in_the_background(native_cache):
    """The first run finds no library: None (the callers' Numba kernels), and one job, of C
    sources, for the background process, which leaves the library and nothing else."""
    check_first_miss(native_cache, _native.ELLIPSOID_LIBRARY)


def _count_calls(monkeypatch) -> dict[str, int]:
    calls = dict.fromkeys(
        ("tangent_points_lanes", "fan_lanes", "fan_jacobian_sums", "closest_point_general_lanes"),
        0,
    )
    for name in calls:
        real = getattr(_native.EllipsoidKernels, name)

        def counted(self, *a, _real=real, _name=name):  # type: ignore[no-untyped-def]
            calls[_name] += 1
            return _real(self, *a)

        monkeypatch.setattr(_native.EllipsoidKernels, name, counted)
    return calls


@pytest.mark.parametrize("fan", [True, False], ids=["fan-pass", "fan-steps"])
@pytest.mark.parametrize("method", ["hybrid", "midpoint", "axial"])
@pytest.mark.parametrize("quadrant", ["all", "+y", "-z"])
@pytest.mark.parametrize("jets", [True, False], ids=["jets", "values"])
def test_c_kernels_equal_the_numba_kernels_bit_for_bit(
    native_cache, jets, quadrant, method, fan, monkeypatch
):
    """ellipsoid_wrap with the C kernels and with the Numba kernels: statuses, tangent
    points, surface and path lengths and their derivatives, the same bits (the hybrid fan in
    one pass, or as the closest points and the Jacobian sums)."""
    ell = W.WrapEllipsoid(name="e", body="b", dimensions=(0.03, 0.02, 0.025), quadrant=quadrant)
    # the midpoint method on the segment along an axis: a singular matrix (below)
    p, s = _segments(7, 90, 4, on_axis=method != "midpoint")
    pp, ss = (p, s) if jets else (p.v, s.v)
    calls = _count_calls(monkeypatch)
    monkeypatch.setattr(ellipsoid, "_FAN_COMPILED", fan)
    got = {}
    for native in (True, False):
        monkeypatch.setattr(ellipsoid, "_NATIVE", native)
        with np.errstate(all="ignore"):
            got[native] = W.ellipsoid_wrap(ell, pp, ss, method=method)
    # guards: the C kernels ran (with native only: Numba's calls are not counted), frames
    # wrap and do not
    assert calls["tangent_points_lanes"] >= 1
    if method == "hybrid":
        assert calls["fan_lanes" if fan else "closest_point_general_lanes"] >= 1
        assert (calls["fan_jacobian_sums"] > 0) == (jets and not fan)
    assert 20 < int(np.sum(got[True].active)) < 85
    for f in ("status", "r1", "r2", "surface_length", "length", "length_gradient"):
        _equal(getattr(got[True], f), getattr(got[False], f), f)
    assert (got[True].length_gradient is not None) == jets


def test_closest_point_kernel_bit_for_bit(native_cache, monkeypatch):
    """findClosestPoint's Newton iteration, C vs Numba: points outside, inside, at the
    centre (its t stays 0: converged there) and far away; the same points, flags and t."""
    rng = np.random.default_rng(5)
    a = np.array([1.2, 0.8, 1.0])
    uvw = np.concatenate([rng.normal(scale=1.5, size=(500, 3)), [[0.0, 0.0, 0.0], [1e6, 2, 3]]])
    got = {}
    for native in (True, False):
        monkeypatch.setattr(ellipsoid, "_NATIVE", native)
        got[native] = ellipsoid._closest_point_general_t(a, uvw)
    assert got[True][1][:500].all()  # guard: they converge
    for x, y in zip(got[True], got[False], strict=True):
        _equal(x, y, "closest point")


def test_frames_kernel_bit_for_bit(native_cache, monkeypatch):
    """Jets moved between a wrap body's frame and ground, C vs Numba, both directions."""
    rot, pos, x, obj = frames_case()
    calls = []
    real = _native.EllipsoidKernels.rotate_lanes

    def counted(self, *a):  # type: ignore[no-untyped-def]
        calls.append(a[6])
        return real(self, *a)

    monkeypatch.setattr(_native.EllipsoidKernels, "rotate_lanes", counted)
    got = {}
    for native in (True, False):
        monkeypatch.setattr(path, "_NATIVE_FRAMES", native)
        got[native] = (path._to_local(obj, rot, pos, x), path._to_ground(obj, rot, pos, x))
    assert calls == [True, False]
    for a, b in zip(got[True], got[False], strict=True):
        assert np.abs(a.d).max() > 0.1
        _equal(a.v, b.v, "values")
        _equal(a.d, b.d, "derivatives")


def test_a_matrix_the_iteration_cannot_invert_raises_as_numba(native_cache, monkeypatch):
    """A lane whose wrapping plane is infinite makes the iteration's matrix infinite: C and
    Numba both raise numpy's LinAlgError (Numba's np.linalg.inv refuses it)."""
    n, k = 3, 2
    p1 = np.array([[0.9, 0.3, 0.1], [0.8, -0.4, 0.2], [1.1, 0.2, -0.3]])
    r1 = np.array([[0.7, 0.2, 0.1], [0.6, -0.3, 0.1], [0.8, 0.1, -0.2]])
    vs = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, np.inf], [0.0, 1.0, 0.0]])
    args = (np.zeros((n, 3, k)), vs, np.zeros((n, 3, k)), np.zeros(n), np.zeros((n, k)))
    m, a = np.zeros(3), np.array([1.0, 0.8, 0.9])
    for native in (True, False):
        kernel = _native.ellipsoid_kernel("tangent_points_lanes", native)
        with pytest.raises(np.linalg.LinAlgError, match="infs or NaNs"), np.errstate(all="ignore"):
            kernel(p1, args[0], r1.copy(), np.zeros((n, 3, k)), *args[1:], m, a)


@pytest.mark.parametrize("native", [True, False], ids=["C", "Numba"])
def test_the_midpoint_method_along_an_axis_raises_in_both(native_cache, native, monkeypatch):
    """The midpoint method on a segment along the ellipsoid's y axis, through its centre,
    meets a singular matrix in the tangent-point iteration (Numba's np.linalg.inv and the C
    kernel alike: OpenSim's calcTangentPoint inverts without a check). The error names the
    ellipsoid, the method and the segment (row 1 of three; rows 0 and 2 wrap normally), and
    what handles it."""
    ell = W.WrapEllipsoid(name="e", body="b", dimensions=(0.03, 0.02, 0.025))
    monkeypatch.setattr(ellipsoid, "_NATIVE", native)
    p = np.array([[0.01, 0.05, 0.004], [0.0, 0.05, 0.0], [-0.01, 0.05, 0.003]])
    s = np.array([[-0.01, -0.05, 0.002], [0.0, -0.05, 0.0], [0.008, -0.05, -0.004]])
    with pytest.raises(ModelError, match=r"ellipsoid 'e', method 'midpoint'.*singular.*\[1\]"):
        with np.errstate(all="ignore"):
            W.ellipsoid_wrap(ell, p, s, method="midpoint")
    with np.errstate(all="ignore"):
        res = W.ellipsoid_wrap(ell, p[[0, 2]], s[[0, 2]], method="midpoint")
    assert list(res.status) == [W.MANDATORY_WRAP] * 2  # the other two segments wrap
    assert np.all(np.isfinite(res.length)) and np.all(res.surface_length > 0)


def test_the_kernels_refuse_arrays_they_would_not_write_back(native_cache):
    """A strided or read-only output, or a flags array that is not bool, is an error (a
    silent copy would lose the results)."""
    kern = native_cache["kernels"]
    a, uvw = np.ones(3), np.ones((4, 3))
    with pytest.raises(TypeError, match="C-contiguous"):
        kern.closest_point_general_lanes(a, uvw, np.zeros((4, 6))[:, ::2], np.zeros(4, bool),
                                         np.zeros(4))  # fmt: skip
    with pytest.raises(TypeError, match="bool"):
        kern.closest_point_general_lanes(a, uvw, np.zeros((4, 3)), np.zeros(4), np.zeros(4))
    out = np.zeros((4, 3))
    out.flags.writeable = False
    with pytest.raises(TypeError, match="read-only"):
        kern.closest_point_general_lanes(a, uvw, out, np.zeros(4, bool), np.zeros(4))
    with pytest.raises(ValueError, match="shapes"):
        kern.closest_point_general_lanes(a, uvw, np.zeros((3, 3)), np.zeros(4, bool), np.zeros(4))


def test_fresh_process_with_the_library_in_the_cache_imports_no_numba_nor_scipy(
    native_cache, tmp_path
):
    """What a second run does: a new process wraps jets over an ellipsoid (tangent points,
    the hybrid fan) and moves jets between frames from the cache's library — importing
    neither Numba nor SciPy — and gets this process's Numba-kernel results bit for bit."""
    code = textwrap.dedent(
        """
        import sys
        import numpy as np
        sys.path.insert(0, sys.argv[2])
        from test_wrapping_native_ellipsoid import _segments
        from musclesolve.model import wrapping as W
        from musclesolve.model.wrapping import _jet, path

        ell = W.WrapEllipsoid(name="e", body="b", dimensions=(0.03, 0.02, 0.025), quadrant="+y")
        p, s = _segments(3, 60, 3)
        with np.errstate(all="ignore"):
            r = W.ellipsoid_wrap(ell, p, s)
        rot = _jet.Jet(np.tile(np.eye(3), (60, 1, 1)), np.ones((60, 3, 3, 3)))
        g = path._to_ground(ell, rot, p, s)
        np.savez(sys.argv[1], length=r.length, gradient=r.length_gradient, r1=r.r1, g=g.d)
        print(sorted(m for m in sys.modules if m.split(".")[0] in ("numba", "scipy")))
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
    assert res.stdout.strip() == "[]"  # no numba nor scipy module at all
    ell = W.WrapEllipsoid(name="e", body="b", dimensions=(0.03, 0.02, 0.025), quadrant="+y")
    p, s = _segments(3, 60, 3)
    saved = ellipsoid._NATIVE, path._NATIVE_FRAMES
    try:
        ellipsoid._NATIVE = path._NATIVE_FRAMES = False  # the Numba kernels
        with np.errstate(all="ignore"):
            ref = W.ellipsoid_wrap(ell, p, s)
        rot = _jet.Jet(np.tile(np.eye(3), (60, 1, 1)), np.ones((60, 3, 3, 3)))
        g = path._to_ground(ell, rot, p, s)
    finally:
        ellipsoid._NATIVE, path._NATIVE_FRAMES = saved
    got = np.load(out)
    assert int(np.sum(ref.active)) > 15  # guard: many frames wrap
    _equal(got["length"], ref.length, "length")
    _equal(got["gradient"], ref.length_gradient, "length gradient")
    _equal(got["r1"], ref.r1, "r1")
    _equal(got["g"], g.d, "frames")


_ARM26 = """
import sys
import numpy as np
from musclesolve.io.osim import read_osim
from musclesolve.model import PathGeometry
from musclesolve.model.wrapping import ellipsoid, path
native = sys.argv[3] == "c"
ellipsoid._NATIVE = path._NATIVE_FRAMES = native
model = read_osim(sys.argv[2] + "/model.osim")
names = list(model.coordinate_names)
out = {}
for f in ("q", "u"):
    with open(sys.argv[2] + f"/state_{f}.csv") as fh:
        head = fh.readline().strip().split(",")
    data = np.loadtxt(sys.argv[2] + f"/state_{f}.csv", delimiter=",", skiprows=1)
    out[f] = data[::4, [head.index(n) for n in names]]
res = {}
for method in ("exact", "opensim"):
    geo = PathGeometry(model, moment_arm_method=method)
    for name, x in zip(("length", "speed", "arms"), geo.evaluate(out["q"], out["u"])):
        res[f"{method}_{name}"] = x
np.savez(sys.argv[1], **res)
print(sorted(m for m in sys.modules if m.split(".")[0] in ("numba", "scipy")))
"""


def test_arm26_fresh_process_imports_no_numba_nor_scipy_and_gets_numbas_bits(
    native_cache, tmp_path, shared
):
    """A warm arm26 geometry evaluation (lengths, speeds, moment arms by both methods) in a new
    process with both wrapping libraries in the cache (the cylinder's compiled here) imports
    neither Numba nor SciPy, and its results equal those of a process with the ellipsoid's
    and frames' Numba kernels bit for bit (that one imports numba: the probe sees it)."""
    from musclesolve.model.wrapping import _native as N

    assert N.compile_now() is not None  # the cylinder's library, into the test's cache
    ref = shared("reference", "opensim-4.6", "arm26")
    env = dict(os.environ, MUSCLESOLVE_CACHE_DIR=str(native_cache["folder"]))
    env["MUSCLESOLVE_BACKGROUND_COMPILE"] = "0"
    got, mods = {}, {}
    for kind in ("c", "numba"):
        out = tmp_path / f"{kind}.npz"
        res = subprocess.run(
            [sys.executable, "-c", _ARM26, str(out), str(ref), kind],
            capture_output=True,
            text=True,
            timeout=600,
            env=env,
        )
        assert res.returncode == 0, res.stderr
        mods[kind] = res.stdout.strip()
        got[kind] = dict(np.load(out))
    assert mods["c"] == "[]"
    assert "'numba'" in mods["numba"]
    assert sorted(got["c"]) == sorted(got["numba"]) and len(got["c"]) == 6
    for name in got["c"]:
        _equal(got["c"][name], got["numba"][name], name)
    assert np.ptp(got["c"]["exact_arms"]) > 0.01  # guard: moment arms vary over the motion


@pytest.mark.parametrize("name", ["_ellipsoid_kernel", "_frames_kernel"])
def test_the_c_ports_name_the_numba_source_they_port(name):
    """The C is a hand port of the Numba kernels, not generated: its header names the sha256
    of the Python module it ports, so that an edit of the Numba kernels fails here until the
    C is edited with them (and the stamp updated)."""
    import hashlib

    folder = Path(_native.__file__).parent
    digest = hashlib.sha256((folder / f"{name}.py").read_bytes()).hexdigest()[:16]
    assert f"Ported from {name}.py of sha256 {digest} " in (folder / f"{name}.c").read_text()
