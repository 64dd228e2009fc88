"""A static-optimisation trial from the command line imports no SciPy (issue #16: its import,
with numpy.testing, f2py, ma and fft pulled in by its array-API layer, cost 0.23 s of a run).
The GCV splines solve their band systems in numpy (signal/gcvspline.py) and the batched solver
sums by index arrays in numpy (staticopt/backends/batched_.py); SciPy stays for the paths that
need it (EMG filters, linprog, the qpsolvers backends, solution bounds), imported there."""

from __future__ import annotations

import os
import subprocess
import sys

from tests.conftest import shared_path

REF = ("reference", "opensim-4.6")


def test_command_line_so_trial_imports_no_scipy(tmp_path):
    setup_path = shared_path(*REF, "g10", "setup_so_physiology_true.xml")
    code = (
        "import sys\n"
        "from musclesolve.cli import main\n"
        f"rc = main(['-q', 'run', {str(setup_path)!r}, '-o', {str(tmp_path)!r}])\n"
        "print(rc, sorted(m for m in sys.modules if m == 'scipy' or m.startswith('scipy.')))\n"
    )
    env = {**os.environ, "MUSCLESOLVE_BACKGROUND_COMPILE": "0"}
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "0 []", proc.stdout
    # the trial ran to its end: its forces, activations and report were written
    for suffix in ("_StaticOptimization_force.sto", "_StaticOptimization_activation.sto"):
        assert len(list(tmp_path.glob(f"*{suffix}"))) == 1, suffix
    assert len(list(tmp_path.glob("*_report.html"))) == 1
