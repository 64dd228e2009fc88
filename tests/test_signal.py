"""Signal processing: Butterworth, the compatible filter, derivatives, gaps, residual analysis."""

from __future__ import annotations

import numpy as np
import pytest

from musclesolve.errors import InputError
from musclesolve.signal import (
    ButterworthSmoother,
    GaitAnalysisToolKitSmoother,
    Unfiltered,
    butterworth_lowpass,
    check_gaps,
    check_time,
    derivative,
    double_pass_correction,
    find_gaps,
    residual_analysis,
    second_derivative,
    smooth_with_gaps,
)
from tests.conftest import shared_path


def test_double_pass_correction_is_winters_0802():
    assert double_pass_correction(2) == pytest.approx(0.802, abs=5e-4)


def test_butterworth_is_minus_3db_at_cutoff_and_zero_lag():
    fs, fc = 1000.0, 10.0
    t = np.arange(20000) / fs
    x = np.sin(2 * np.pi * fc * t)
    y = butterworth_lowpass(x, fs, fc)
    mid = slice(5000, 15000)  # away from the ends' transients
    gain = np.std(y[mid]) / np.std(x[mid])
    # With the double-pass correction the combined filter is −3 dB (1/√2) at the cutoff; 1e-3
    # allows for the finite record.
    assert gain == pytest.approx(1 / np.sqrt(2), abs=1e-3)
    lag = np.argmax(np.correlate(y[mid], x[mid], "full")) - (10000 - 1)
    assert lag == 0
    slow = np.sin(2 * np.pi * 1.0 * t)
    np.testing.assert_allclose(butterworth_lowpass(slow, fs, fc)[mid], slow[mid], atol=1e-3)


def test_butterworth_refuses_bad_cutoff_and_nan():
    with pytest.raises(InputError, match="Nyquist"):
        butterworth_lowpass(np.zeros(100), 100.0, 45.0)
    x = np.zeros(100)
    x[3] = np.nan
    with pytest.raises(InputError, match="frame 3"):
        butterworth_lowpass(x, 100.0, 6.0)


def test_derivatives_exact_for_polynomials():
    t = np.linspace(0.0, 1.0, 101)
    x = 3 * t**2 - t + 2
    np.testing.assert_allclose(derivative(x, t), 6 * t - 1, atol=1e-10)
    np.testing.assert_allclose(second_derivative(x, t), np.full_like(t, 6.0), atol=1e-8)
    x4 = t**4
    np.testing.assert_allclose(
        second_derivative(x4, t, accuracy=4)[2:-2], 12 * t[2:-2] ** 2, atol=1e-8
    )
    np.testing.assert_allclose(derivative(x4, t, accuracy=4)[2:-2], 4 * t[2:-2] ** 3, atol=1e-10)


def test_nonuniform_second_derivative():
    t = np.cumsum(np.r_[0.0, np.random.default_rng(1).uniform(0.005, 0.015, 200)])
    np.testing.assert_allclose(second_derivative(t**2, t), np.full_like(t, 2.0), atol=1e-8)


def test_check_time_rejects_duplicates_and_decreasing():
    with pytest.raises(InputError, match="duplicate time stamps at frames 1 and 2"):
        check_time([0.0, 0.1, 0.1, 0.2])
    with pytest.raises(InputError, match="decreasing"):
        check_time([0.0, 0.2, 0.1])


def test_find_and_check_gaps():
    m = np.array([0, 1, 1, 0, 0, 1, 0], bool)
    assert [(g.start, g.stop) for g in find_gaps(m)] == [(1, 3), (5, 6)]
    x = np.ones((40, 2))
    x[10:22] = np.nan
    with pytest.raises(InputError, match=r"marker 'KNEE': gap of 12 frames, frames 10–21"):
        check_gaps(x, "KNEE")
    assert check_gaps(x, "KNEE", max_gap=12).sum() == 12
    x = np.ones((40, 2))
    x[:2] = np.nan
    with pytest.raises(InputError, match="start of the trial"):
        check_gaps(x, "HEEL")
    x = np.ones((40, 2))
    x[5, 0] = np.nan
    with pytest.raises(InputError, match="both valid or both NaN"):
        check_gaps(x, "TOE")


@pytest.mark.parametrize("smoother", [ButterworthSmoother(6.0), GaitAnalysisToolKitSmoother(6.0)])
def test_gaps_filled_after_filtering_leave_no_nan(smoother):
    t = 1.0 + np.arange(300) / 100.0
    x = np.column_stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * t)])
    x[100:105] = np.nan
    s = smooth_with_gaps(smoother, t, x, "M")
    assert np.all(np.isfinite(s.value)) and np.all(np.isfinite(s.acceleration))
    # A 1 Hz signal (6 Hz filter) in a 60 ms gap: linear interpolation errs by at most
    # Δ²/8·max|ẍ| = 0.06²/8·(2π)² = 0.018; the Butterworth path also filters the bridged chord,
    # which pulls the neighbouring frames a little (measured total 0.024). Bound: 0.03.
    truth = np.column_stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * t)])
    assert np.max(np.abs(s.value[100:105] - truth[100:105])) < 0.03


def test_compatible_filter_derivative_is_consistent():
    # The state's first derivative agrees with a finite difference of the filtered signal.
    t = 2.0 + np.arange(500) / 100.0
    x = np.sin(2 * np.pi * 0.8 * t)
    s = GaitAnalysisToolKitSmoother(6.0)(t, x)
    fd = np.gradient(s.value, t)
    # Interior only: the reference's start-up (continuing across the t₀ → −t₀ jump) disturbs the
    # first samples. 2 % of the 5 rad/s peak covers the O(h²) difference error.
    assert np.max(np.abs(fd[20:-20] - s.velocity[20:-20])) < 0.02 * 2 * np.pi * 0.8


def test_unfiltered_is_identity():
    t = np.arange(10) / 10.0
    x = t**2
    s = Unfiltered()(t, x)
    np.testing.assert_array_equal(s.value, x)
    np.testing.assert_allclose(s.acceleration, 2.0, atol=1e-9)


def _winter():
    raw = np.loadtxt(shared_path("data", "winter-table-a1", "WinterTableA1.txt"), skiprows=2)
    sm = np.loadtxt(shared_path("data", "winter-table-a1", "wn35b.txt"), skiprows=3)
    # Raw coordinates are cm; wn35b's header says cm but its values are metres (data README).
    # The raw time column is rounded to ms (steps 0.014/0.015 s); wn35b's 0.0143 s is the step.
    return raw[:, 2:] / 100.0, sm[:, 1:], 1.0 / 0.0143


def _angle(p, i, j):
    return np.unwrap(np.arctan2(p[:, 2 * j + 1] - p[:, 2 * i + 1], p[:, 2 * j] - p[:, 2 * i]))


def test_residual_analysis_on_winter_table_a1():
    x, smooth, fs = _winter()
    r = residual_analysis(x, fs)
    # Winter's walking markers: the residual method picks a few Hz (he uses ≈ 6 Hz); bound it
    # to 2–8 Hz, a range that would catch a broken residual curve or noise line.
    assert np.all((r.cutoff > 2.0) & (r.cutoff < 8.0)), r.cutoff
    # The noise estimate (intercept) is of the order of digitising noise: 1–5 mm.
    assert np.all((r.intercept > 1e-3) & (r.intercept < 5e-3)), r.intercept
    y = np.column_stack([butterworth_lowpass(x[:, j], fs, r.cutoff[j]) for j in range(x.shape[1])])
    t = np.arange(x.shape[0]) / fs
    for i, j in ((1, 2), (2, 4), (4, 6)):  # thigh hip→knee, leg knee→ankle, foot ankle→MT5
        ours, ref, raw = _angle(y, i, j), _angle(smooth, i, j), _angle(x, i, j)
        length = np.mean(np.hypot(*(smooth[:, 2 * j : 2 * j + 2] - smooth[:, 2 * i : 2 * i + 2]).T))
        # Tolerance: the angular noise of the raw data, from the residual analysis' own noise
        # estimates of the two markers' coordinates: sqrt(Σ a²/2)/L [rad]. Two filters agreeing
        # within the data's noise are indistinguishable by it.
        noise = np.sqrt(np.sum(r.intercept[[2 * i, 2 * i + 1, 2 * j, 2 * j + 1]] ** 2) / 2) / length
        rms = np.sqrt(np.mean((ours - ref) ** 2))
        assert rms < noise, (i, j, np.degrees(rms), np.degrees(noise))
        # Smooth: the peak angular acceleration is within 25 % of the smoothed reference's
        # (measured 3–5 %), and under half the raw data's.
        acc = np.max(np.abs(second_derivative(ours, t)))
        acc_ref = np.max(np.abs(second_derivative(ref, t)))
        acc_raw = np.max(np.abs(second_derivative(raw, t)))
        assert abs(acc / acc_ref - 1) < 0.25 and acc < 0.5 * acc_raw, (acc, acc_ref, acc_raw)
