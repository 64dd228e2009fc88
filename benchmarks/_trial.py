"""What several benchmarks start from: a reference case's SO setup, its model and kinematics."""

from __future__ import annotations

from pathlib import Path
from typing import Any

REF = Path(__file__).resolve().parents[1] / ".." / "shared" / "reference" / "opensim-4.6"


def so_trial(case: str) -> tuple[Any, Any, Any]:
    """``(setup, model, kinematics)`` of ``REF/<case>/setup_so_physiology_true.xml``, the
    kinematics processed as the setup says (as ``musclesolve run`` does)."""
    from musclesolve.io.osim import read_osim
    from musclesolve.trial.run import read_any_setup
    from musclesolve.trial.static_optimization import trial_kinematics

    setup = read_any_setup(REF / case / "setup_so_physiology_true.xml")
    model = read_osim(setup.model)
    kin = trial_kinematics(
        model,
        setup.coordinates,
        lowpass_hz=setup.lowpass_hz,
        time_range=setup.time_range,
        method=setup.processing_method,
    )
    return setup, model, kin
