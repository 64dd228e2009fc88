"""TRC reader on the gait10dof18musc trial."""

from __future__ import annotations

import numpy as np
import pytest

from musclesolve.errors import InputError
from musclesolve.io.trc import read_trc
from tests.conftest import shared_path


def test_read_subject01_walk():
    p = shared_path(
        "data",
        "opensim-models",
        "Pipelines",
        "Gait10dof18musc",
        "ExperimentalData",
        "subject01_walk.trc",
    )
    m = read_trc(p)
    assert m.positions.shape == (151, 41, 3) and m.rate == 60.0 and m.units == "mm"
    assert m.labels[0] == "R.ASIS"
    # First data row: R.ASIS 617.247620 1055.275020 170.781980 mm → metres.
    np.testing.assert_allclose(
        m.marker("R.ASIS")[0], [0.61724762, 1.05527502, 0.17078198], rtol=0, atol=1e-12
    )
    # The file writes its Time column rounded to the millisecond (0.016, 0.017, …).
    np.testing.assert_allclose(np.diff(m.time), 1 / 60.0, atol=1e-3 + 1e-12)
    assert "R.ASIS_x_m" in m.to_dataframe()
    with pytest.raises(InputError, match="not found"):
        m.marker("NOPE")


def test_missing_cells_are_nan_and_bad_files_raise(tmp_path):
    text = (
        "PathFileType\t4\t(X/Y/Z)\tx.trc\n"
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\n"
        "100\t100\t2\t1\tmm\n"
        "Frame#\tTime\tA\t\t\n"
        "\t\tX1\tY1\tZ1\n\n"
        "1\t0.00\t1\t2\t3\n"
        "2\t0.01\t\t\t\n"
    )
    p = tmp_path / "x.trc"
    p.write_text(text)
    m = read_trc(p)
    assert np.isnan(m.positions[1]).all()
    p.write_text(text.replace("0.01", "0.00"))
    with pytest.raises(InputError, match="duplicate"):
        read_trc(p)
    p.write_text(text.replace("\tmm\n", "\tinch\n"))
    with pytest.raises(InputError, match="unknown Units"):
        read_trc(p)
