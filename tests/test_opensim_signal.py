"""musclesolve.signal.opensim: OpenSim's coordinate processing vs OpenSim's own q, u, udot."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from musclesolve.errors import InputError, MuscleSolveWarning
from musclesolve.io.storage import read_storage
from musclesolve.signal.opensim import (
    butterworth_coordinates,
    lowpass_iir,
    opensim_coordinates,
    pad,
    time_window,
)
from tests.conftest import shared_path

TRANSLATIONS = {"pelvis_tx", "pelvis_ty", "pelvis_tz"}


def test_pad_point_reflects_time_and_data():
    t = np.arange(5.0)
    x = np.c_[t**2, -t]
    tp, xp = pad(t, x, 2)
    assert np.array_equal(tp, np.arange(-2.0, 7.0))
    assert np.array_equal(xp[:2, 0], [2 * 0 - 4, 2 * 0 - 1])  # 2·x0 − x2, 2·x0 − x1
    assert np.array_equal(xp[-2:, 0], [2 * 16 - 9, 2 * 16 - 4])  # 2·x4 − x3, 2·x4 − x2
    with pytest.raises(InputError):
        pad(t, x, 5)


def test_lowpass_iir_passes_dc_and_warns_above_nyquist():
    x = np.full((50, 2), 3.0)
    assert np.allclose(lowpass_iir(x, 0.01, 6.0), 3.0, atol=1e-12)
    with pytest.warns(MuscleSolveWarning, match="0.49"):
        lowpass_iir(x, 0.01, 80.0)


def _lowpass_iir_loop(x: np.ndarray, dt: float, fc: float) -> np.ndarray:
    """Signal::LowpassIIR as the per-sample loop musclesolve used before (the reference for the
    vectorised input terms): the coefficients and the sum in Signal.cpp's order."""
    wa = math.tan(2.0 * math.pi * fc * dt / 2.0)  # as lowpass_iir: wc = 2π·fc, tan(wc·dt/2)
    wa2, wa3 = wa * wa, wa * wa * wa
    d = (wa + 1) * (wa * wa + wa + 1.0)
    a0, a1, a2, a3 = wa3 / d, 3 * wa3 / d, 3 * wa3 / d, wa3 / d
    b1 = (3 * wa3 + 2 * wa2 - 2 * wa - 3) / d
    b2 = (3 * wa3 - 2 * wa2 - 2 * wa + 3) / d
    b3 = (wa - 1) * (wa2 - wa + 1) / d

    def one_pass(s: np.ndarray) -> np.ndarray:
        f = np.empty_like(s)
        f[:3] = s[:3]
        for i in range(3, s.shape[0]):
            f[i] = (
                a0 * s[i]
                + a1 * s[i - 1]
                + a2 * s[i - 2]
                + a3 * s[i - 3]
                - b1 * f[i - 1]
                - b2 * f[i - 2]
                - b3 * f[i - 3]
            )
        return f

    return one_pass(one_pass(x)[::-1].copy())[::-1].copy()


@pytest.mark.parametrize("n", [4, 5, 7, 300])
@pytest.mark.parametrize("k", [1, 39])
def test_lowpass_iir_is_bitwise_the_per_sample_loop(n, k):
    # Same operations in Signal.cpp's order (the input terms at once, the recursion per row):
    # exactly the loop's bits, so OpenSim's filtered coordinates are reproduced as before.
    rng = np.random.default_rng(n + k)
    x = np.cumsum(rng.standard_normal((n, k)), axis=0)
    for dt, fc in ((0.01, 6.0), (0.001, 15.0), (1 / 120, 6.0)):
        assert np.array_equal(lowpass_iir(x, dt, fc), _lowpass_iir_loop(x, dt, fc))


def test_time_window_follows_find_index_and_rejects_outside():
    t = np.array([-5e-7, 0.0166666, 0.0333332, 0.05])
    assert time_window(t, (0.0, 0.04)) == (0, 2)
    with pytest.raises(InputError, match="outside"):
        time_window(t, (1.0, 2.0))


@pytest.mark.parametrize(
    ("case", "window"), [("g10", (0, 2.5)), ("g2392", (0.5, 2.0)), ("arm26", (0, 1))]
)
def test_matches_opensim_id_kinematics(case, window):
    ref_dir = shared_path("reference", "opensim-4.6", case)
    st = read_storage(ref_dir / "motion.mot")
    rotational = set(st.labels) - TRANSLATIONS
    pc = opensim_coordinates(
        st.time,
        st.data,
        st.labels,
        lowpass_cutoff=6.0,
        in_degrees=st.in_degrees,
        rotational=rotational,
        time_range=window,
    )
    # Same algorithm, same double arithmetic: agreement at round-off. Measured: q ≤ 4e-15 rad,
    # u ≤ 2e-13, udot ≤ 4e-11 (spline 2nd derivatives amplify round-off by ~1/h²).
    for name, tol in (("q", 1e-12), ("u", 1e-10), ("udot", 1e-8)):
        ref = pd.read_csv(ref_dir / f"id_kinematics_{name}.csv")
        cols = [c for c in ref.columns if c != "time"]
        got = getattr(pc, name)[:, [pc.labels.index(c) for c in cols]]
        assert got.shape == ref[cols].shape
        assert np.max(np.abs(pc.time - ref["time"].to_numpy())) < 1e-12
        assert np.max(np.abs(got - ref[cols].to_numpy())) < tol, name


def test_butterworth_alternative_is_close_but_not_identical():
    ref_dir = shared_path("reference", "opensim-4.6", "g10")
    st = read_storage(ref_dir / "motion.mot")
    rot = set(st.labels) - TRANSLATIONS
    ours = butterworth_coordinates(
        st.time,
        st.data,
        st.labels,
        cutoff=6.0,
        in_degrees=True,
        rotational=rot,
        time_range=(0, 2.5),
    )
    ref = pd.read_csv(ref_dir / "id_kinematics_q.csv")
    cols = list(st.labels)
    d = np.abs(ours.q - ref[cols].to_numpy())
    # different filter (4th-order zero-lag, corrected cut-off) and end handling: a few 0.01 rad
    # at most, never round-off level
    assert 1e-6 < d.max() < 0.05


def test_process_coordinates_is_the_one_entry_point():
    """One convention for "no filter" (lowpass_hz=None), the tool chosen by name; the results
    are those of the tool's own function (same arrays: the same code runs)."""
    from musclesolve.signal.opensim import analyze_tool_coordinates, process_coordinates

    st = read_storage(shared_path("reference", "opensim-4.6", "g10", "motion.mot"))
    rotational = set(st.labels) - TRANSLATIONS
    kw = dict(in_degrees=st.in_degrees, rotational=rotational, time_range=(0.0, 2.5))
    for tool, fn in (
        ("analyze", analyze_tool_coordinates),
        ("inverse_dynamics", opensim_coordinates),
    ):
        for hz, cutoff in ((None, -1.0), (6.0, 6.0)):
            a = process_coordinates(st.time, st.data, st.labels, tool=tool, lowpass_hz=hz, **kw)
            b = fn(st.time, st.data, st.labels, lowpass_cutoff=cutoff, **kw)
            np.testing.assert_array_equal(a.udot, b.udot)
            np.testing.assert_array_equal(a.time, b.time)
    with pytest.raises(InputError, match="≥ 0"):
        process_coordinates(st.time, st.data, st.labels, lowpass_hz=-1.0)
    with pytest.raises(InputError, match="needs a positive lowpass_hz"):
        process_coordinates(st.time, st.data, st.labels, method="butterworth")
    with pytest.raises(InputError, match="unknown tool 'cmc'"):
        process_coordinates(st.time, st.data, st.labels, tool="cmc")
