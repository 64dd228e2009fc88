"""The compiled lane kernels of the cylinder (model/wrapping/_cylinder_lanes_kernel.py).

They are generated (tools/make_wrap_kernels.py) from CasADi's instructions for
``cylinder._cylinder_core`` and its Jacobian: the same operations as the CasADi lanes, so they
must agree with them to round-off, and with the numpy jets of the same function.
"""

from __future__ import annotations

import numpy as np
import pytest

from musclesolve.errors import InputError
from musclesolve.model import wrapping as W
from musclesolve.model.wrapping import _cylinder_lanes_kernel as K
from musclesolve.model.wrapping import _jet, cylinder, ellipsoid
from tests.native_cache import frames_case

QUADRANTS = ["all", "+x", "-x", "+y", "-y", "+z", "-z"]


def test_generated_kernels_are_up_to_date():
    """Guards against editing ``_cylinder_core`` without re-running tools/make_wrap_kernels.py
    (the kernels would then compute the old method)."""
    assert K.SOURCE_STAMP == cylinder.lanes_source_stamp()


def _segments(rng: np.random.Generator, n: int, k: int) -> tuple[_jet.Jet, _jet.Jet]:
    """Segments around a cylinder of radius 0.02 m, length 0.2 m: most cross or pass near it
    (so wrapped, mandatory, no-wrap and inside-radius lanes all occur), with k seeds."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = rng.normal(size=(n, 3)) * np.array([0.015, 0.015, 0.04])
    p = c + 0.06 * d
    s = c - 0.06 * d
    return (
        _jet.Jet(p, rng.normal(size=(n, 3, k))),
        _jet.Jet(s, rng.normal(size=(n, 3, k))),
    )


@pytest.mark.parametrize("quadrant", QUADRANTS)
def test_kernel_lanes_match_casadi_and_numpy(quadrant, monkeypatch):
    """cylinder_wrap through the kernel vs through CasADi's lanes vs the numpy jets."""
    cyl = W.WrapCylinder(name="c", body="b", radius=0.02, length=0.2, quadrant=quadrant)
    rng = np.random.default_rng(11)
    p, s = _segments(rng, 400, 3)
    results = {}
    for name, compiled, casadi in (("kernel", True, True), ("casadi", False, True)):
        monkeypatch.setattr(cylinder, "_LANES_COMPILED", compiled)
        monkeypatch.setattr(cylinder, "_LANES_IN_CASADI", casadi)
        monkeypatch.setattr(cylinder, "_LANES_MIN_DIRECTIONS", 0)
        results[name] = W.cylinder_wrap(cyl, p, s)
    monkeypatch.setattr(cylinder, "_LANES_COMPILED", False)
    monkeypatch.setattr(cylinder, "_LANES_IN_CASADI", False)
    results["numpy"] = W.cylinder_wrap(cyl, p, s)
    ref = results["kernel"]
    statuses = set(ref.status.tolist())
    # every outcome occurs (an unconstrained cylinder never returns WRAPPED)
    expected = {W.NO_WRAP, W.INSIDE_RADIUS, W.MANDATORY_WRAP}
    assert expected | ({W.WRAPPED} if quadrant != "all" else set()) <= statuses
    assert ref.length_gradient is not None
    for name in ("casadi", "numpy"):
        other = results[name]
        np.testing.assert_array_equal(ref.status, other.status, err_msg=name)
        # 1e-12 m: CasADi's instructions run as machine code (measured identical to the
        # bit); numpy evaluates the same expression in its own operation order (round-off)
        for a, b in ((ref.r1, other.r1), (ref.r2, other.r2), (ref.length, other.length)):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12, err_msg=name)
        assert other.length_gradient is not None
        # 1e-10 per unit seed (gradients of order 1–10 here): the derivatives divide by
        # small norms, so round-off grows with them (numpy vs kernel: 1.7e-12 measured)
        np.testing.assert_allclose(
            ref.length_gradient, other.length_gradient, rtol=0, atol=1e-10, err_msg=name
        )


def test_kernel_values_without_derivatives_match_with(monkeypatch):
    """The value-only call (no jets) returns the values of the jet call."""
    cyl = W.WrapCylinder(name="c", body="b", radius=0.02, length=0.2, quadrant="-y")
    p, s = _segments(np.random.default_rng(3), 100, 2)
    with_d = W.cylinder_wrap(cyl, p, s, single_wrap=False)
    without = W.cylinder_wrap(cyl, p.v, s.v, single_wrap=False)
    np.testing.assert_array_equal(with_d.status, without.status)
    np.testing.assert_array_equal(with_d.length, without.length)


@pytest.mark.parametrize("single_wrap", [True, False], ids=["single", "multi"])
@pytest.mark.parametrize("compiled", [True, False], ids=["kernels", "numpy"])
def test_cylinder_wrap_runs_equal_one_call_per_cylinder(compiled, single_wrap, monkeypatch):
    """cylinder_wrap_runs (lanes of several cylinders in one call: radii, lengths and
    quadrants differ, one cylinder twice) gives each run's lanes bit for bit what cylinder_wrap
    gives for that cylinder alone (every step is per lane), values and derivatives, with the
    compiled kernels and with the numpy code; with the axial tangency iteration too."""
    monkeypatch.setattr(cylinder, "_LANES_COMPILED", compiled)
    monkeypatch.setattr(cylinder, "_COMPILED", compiled)
    monkeypatch.setattr(cylinder, "_LANES_IN_CASADI", compiled)
    c1 = W.WrapCylinder(name="c1", body="b", radius=0.02, length=0.2, quadrant="+x")
    c2 = W.WrapCylinder(name="c2", body="b", radius=0.015, length=0.1)
    c3 = W.WrapCylinder(name="c3", body="b", radius=0.025, length=0.3, quadrant="-y")
    cyls, sizes = [c1, c2, c3, c1], [40, 30, 25, 10]
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    p, s = _segments(np.random.default_rng(17), int(bounds[-1]), 3)
    for pp, ss in ((p, s), (p.v, s.v)):  # jets, values
        runs = W.cylinder_wrap_runs(cyls, bounds, pp, ss, single_wrap=single_wrap)
        moved = 0
        for g, cyl in enumerate(cyls):
            m = slice(int(bounds[g]), int(bounds[g + 1]))
            one = W.cylinder_wrap(cyl, pp[m], ss[m], single_wrap=single_wrap)
            assert np.any(one.active)  # guard: every run wraps
            for f in ("status", "r1", "r2", "surface_length", "length", "length_gradient"):
                a, b = getattr(runs, f), getattr(one, f)
                assert (a is None) == (b is None), f
                if a is not None:
                    np.testing.assert_array_equal(a[m], b, err_msg=f"{f} of run {g}")
            if not single_wrap:
                closed = W.cylinder_wrap(cyl, pp[m], ss[m], single_wrap=True)
                moved += int(np.sum(np.abs(closed.r1 - one.r1).max(axis=1) > 0))
        assert single_wrap or moved > 5  # guard: the axial iteration moves tangent points
    with pytest.raises(InputError, match="bounds"):
        W.cylinder_wrap_runs(cyls, [0, 40, 70, 95], p, s)


@pytest.mark.parametrize("quadrant", ["all", "+y"])
def test_ellipsoid_tangent_point_kernel_matches_numpy(quadrant, monkeypatch):
    """ellipsoid_wrap with the tangent-point iterations in the compiled kernel vs in numpy
    jets (the same steps, stopping tests and iteration counts), values and derivatives."""
    ell = W.WrapEllipsoid(name="e", body="b", dimensions=(0.03, 0.02, 0.025), quadrant=quadrant)
    rng = np.random.default_rng(21)
    n, k = 60, 3
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = rng.normal(scale=0.018, size=(n, 3))
    p = _jet.Jet(c + 0.05 * d, rng.normal(size=(n, 3, k)))
    s = _jet.Jet(c - 0.05 * d, rng.normal(size=(n, 3, k)))
    got = {}
    for compiled in (True, False):
        monkeypatch.setattr(ellipsoid, "_COMPILED", compiled)
        got[compiled] = W.ellipsoid_wrap(ell, p, s)
    kern, ref = got[True], got[False]
    assert n // 4 < int(np.sum(kern.active)) < n  # wrapping and non-wrapping frames
    np.testing.assert_array_equal(kern.status, ref.status)
    # 1e-12 m: the same operations; only the 4 x 4 inverse (LAPACK through Numba vs numpy)
    # and the order of a few sums differ (round-off, ~1e-17 m measured)
    for a, b in ((kern.r1, ref.r1), (kern.r2, ref.r2), (kern.length, ref.length)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    assert kern.length_gradient is not None and ref.length_gradient is not None
    # 1e-10 per unit seed: derivatives of an unrolled iteration, round-off amplified by it
    np.testing.assert_allclose(kern.length_gradient, ref.length_gradient, rtol=0, atol=1e-10)
    values = W.ellipsoid_wrap(ell, p.v, s.v)  # no derivatives: the same values
    # 1e-15 m: the numpy steps around the kernel take other paths with jets (round-off)
    np.testing.assert_allclose(values.length, kern.length, rtol=0, atol=1e-15)


def test_ellipsoid_closest_point_kernel_matches_numpy(monkeypatch):
    """findClosestPoint's Newton iteration (general case) in the compiled kernel vs numpy:
    the same operations in the same order, so the same bits — closest points, convergence
    and final multipliers — for points outside and inside the ellipsoid."""
    rng = np.random.default_rng(5)
    a = np.array([1.2, 0.8, 1.0])  # the normalised semi-axes (3 / sum of the dimensions)
    uvw = rng.normal(scale=1.5, size=(2000, 3))
    assert 100 < int(np.sum(np.sum((uvw / a) ** 2, axis=1) < 1.0)) < 1900  # both sides
    got = {}
    for compiled in (True, False):
        monkeypatch.setattr(ellipsoid, "_COMPILED", compiled)
        got[compiled] = ellipsoid._closest_point_general_t(a, uvw)
    (xk, dk, tk), (xn, dn, tn) = got[True], got[False]
    assert dk.all()
    np.testing.assert_array_equal(dk, dn)
    np.testing.assert_array_equal(xk, xn)
    np.testing.assert_array_equal(tk, tn)
    # the points are on the ellipsoid (|f| < 1e-9 at convergence)
    np.testing.assert_allclose(np.sum((xk / a) ** 2, axis=1), 1.0, rtol=0, atol=1e-6)


@pytest.mark.slow
def test_wrapping_kernels_compiled_by_the_build_are_loaded_not_compiled(tmp_path):
    """What the package's build does for the wrapping kernels (setup.py: _precompiled
    .precompile with the module's signatures), for the small axial-iteration kernel, into a
    folder; a new process with an empty Numba cache looking there loads it, compiles nothing."""
    import os
    import subprocess
    import sys

    shipped, numba_cache = tmp_path / "shipped", tmp_path / "numba"
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    mod = "musclesolve.model.wrapping._cylinder_kernel"
    build = (
        f"import sys, {mod} as m; from musclesolve.staticopt import _precompiled as p; "
        f"print(p.precompile(sys.argv[1], m.KERNELS, module='{mod}', signatures=m.signature))"
    )
    subprocess.run([sys.executable, "-c", build, str(shipped)], check=True, env=env)
    assert sorted(f.suffix for f in shipped.iterdir()) == [".nbc", ".nbi"]
    use = (
        "import sys, pathlib, numpy as np; from musclesolve.staticopt import _precompiled as p; "
        "p.SHIPPED = pathlib.Path(sys.argv[1]); from musclesolve.model import wrapping as W; "
        # the Numba kernel, also where the compiled-function cache has the C kernels
        "from musclesolve.model.wrapping import cylinder; cylinder._NATIVE = False; "
        f"import {mod} as m; "
        "c = W.WrapCylinder(name='c', body='b', radius=0.01, length=0.2, quadrant='+x'); "
        "r = W.cylinder_wrap(c, np.array([[0.005, 0.04, 0.02]]), np.array([[0.005, -0.04, "
        "-0.02]]), single_wrap=False); assert r.active[0]; d = m.spiral_adjust_lanes; "
        "print(sum(d.stats.cache_hits.values()), sum(d.stats.cache_misses.values()))"
    )
    r = subprocess.run(
        [sys.executable, "-c", use, str(shipped)],
        check=True,
        env=dict(env, NUMBA_CACHE_DIR=str(numba_cache)),
        capture_output=True,
        text=True,
    )
    assert r.stdout.split() == ["1", "0"]  # one load from the shipped folder, no compile
    assert not list(numba_cache.rglob("_cylinder_kernel.*.nb[ic]"))


@pytest.mark.parametrize("jets", [True, False])
def test_ellipsoid_fan_kernel_matches_numpy_steps_to_the_bit(jets, monkeypatch):
    """The hybrid method's fan in one compiled pass (``_ellipsoid_kernel.fan_lanes``: 298
    samples per frame, their closest points with four Newton iterations interleaved, unit
    blades, their sequential sum and the Jacobian sums) vs the numpy steps it replaced
    around the closest-point kernel: the same operations in the same order per sample, so
    the same bits — statuses, tangent points, lengths and length gradients."""
    ell = W.WrapEllipsoid(name="e", body="b", dimensions=(0.03, 0.02, 0.025), quadrant="+y")
    rng = np.random.default_rng(8)
    n, k = 80, 3
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = rng.normal(scale=0.018, size=(n, 3))
    p: object = _jet.Jet(c + 0.05 * d, rng.normal(size=(n, 3, k)))
    s: object = _jet.Jet(c - 0.05 * d, rng.normal(size=(n, 3, k)))
    if not jets:
        p, s = p.v, s.v  # type: ignore[attr-defined]
    calls = []
    real = ellipsoid._fan_compiled

    def counted(*args, **kwargs):  # type: ignore[no-untyped-def]
        calls.append(len(args[1]))
        return real(*args, **kwargs)

    got = {}
    for fan in (True, False):
        monkeypatch.setattr(ellipsoid, "_FAN_COMPILED", fan)
        monkeypatch.setattr(ellipsoid, "_fan_compiled", counted)
        got[fan] = W.ellipsoid_wrap(ell, p, s)
    assert len(calls) == 1 and calls[0] > n // 4  # the fan ran, for many frames
    kern, ref = got[True], got[False]
    assert n // 4 < int(np.sum(kern.active)) < n
    np.testing.assert_array_equal(kern.status, ref.status)
    for a, b in ((kern.r1, ref.r1), (kern.r2, ref.r2), (kern.length, ref.length)):
        np.testing.assert_array_equal(a, b)
    if jets:
        np.testing.assert_array_equal(kern.length_gradient, ref.length_gradient)


def test_frames_kernel_matches_the_jets_to_the_bit(monkeypatch):
    """Jets moved between a wrap body's frame and ground in the compiled kernel
    (``_frames_kernel.rotate_lanes``) vs the jets' own numpy operations: the same products
    and sums in the same order, so the same bits, values and derivatives."""
    from musclesolve.model.wrapping import path

    rot, pos, x, obj = frames_case()
    got = {}
    for compiled in (True, False):
        monkeypatch.setattr(path, "_COMPILED_FRAMES", compiled)
        got[compiled] = (path._to_local(obj, rot, pos, x), path._to_ground(obj, rot, pos, x))
    for a, b in zip(got[True], got[False], strict=True):
        assert np.abs(a.d).max() > 0.1
        np.testing.assert_array_equal(a.v, b.v)
        np.testing.assert_array_equal(a.d, b.d)
