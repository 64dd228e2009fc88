"""Signal processing: filtering (pluggable smoothers), cutoff choice, derivatives, gaps."""

from musclesolve.signal.derivatives import check_time, derivative, sampling_rate, second_derivative
from musclesolve.signal.filters import (
    ButterworthSmoother,
    GaitAnalysisToolKitSmoother,
    Smoothed,
    Smoother,
    Unfiltered,
    butterworth_lowpass,
    double_pass_correction,
)
from musclesolve.signal.gaps import (
    DEFAULT_MAX_GAP,
    Gap,
    check_gaps,
    find_gaps,
    smooth_markers,
    smooth_with_gaps,
)
from musclesolve.signal.residual import ResidualAnalysis, residual_analysis

__all__ = [
    "DEFAULT_MAX_GAP",
    "ButterworthSmoother",
    "GaitAnalysisToolKitSmoother",
    "Gap",
    "ResidualAnalysis",
    "Smoothed",
    "Smoother",
    "Unfiltered",
    "butterworth_lowpass",
    "check_gaps",
    "check_time",
    "derivative",
    "double_pass_correction",
    "find_gaps",
    "residual_analysis",
    "sampling_rate",
    "second_derivative",
    "smooth_markers",
    "smooth_with_gaps",
]
