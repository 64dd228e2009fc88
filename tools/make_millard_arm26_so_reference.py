"""Generate ``tests/data/opensim-4.6-arm26-millard-so/``: OpenSim 4.6's static optimisation of
opensim-core's testStaticOptimization section "Millard2012EquilibriumMuscle".

That section (Applications/Analyze/tests/testStaticOptimization.cpp, ``testArm26``) reads the
Thelen2003Muscle arm26 models of ``../shared/data/opensim-core-tests/Applications/Analyze/tests/
resources`` (``arm26.osim``, ``arm26_bounds.osim``) as Millard2012EquilibriumMuscle
(``Object::renameType("Thelen2003Muscle", "Millard2012EquilibriumMuscle")``) and runs
``arm26_Setup_StaticOptimization.xml`` and ``arm26_bounds_Setup_StaticOptimization.xml``. Here the
class name is replaced in copies of the two model files (what the rename does when the file is
read) and the two setups are run by OpenSim 4.6's AnalyzeTool in a temporary copy of the folder
(their ``output_precision`` 20 keeps the digits). Its ``std_Millard2012EquilibriumMuscle_*``
standards come from an older OpenSim; these files are what 4.6 computes.

Files: ``<setup>_StaticOptimization_activation.sto`` and ``_force.sto`` for ``arm26`` and
``arm26_bounds``, as OpenSim writes them.

Run with OpenSim 4.6 (a few seconds)::

    /work/osim-venv/bin/python tools/make_millard_arm26_so_reference.py
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from pathlib import Path

import opensim as osim

ROOT = Path(__file__).resolve().parents[1]
RESOURCES = ROOT.parent / "shared/data/opensim-core-tests/Applications/Analyze/tests/resources"
OUT = ROOT / "tests" / "data" / "opensim-4.6-arm26-millard-so"
SETUPS = ("arm26", "arm26_bounds")


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    sums = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) / "resources"
        shutil.copytree(RESOURCES, work)
        for name in SETUPS:
            model = work / f"{name}.osim"
            model.write_text(
                model.read_text().replace("Thelen2003Muscle", "Millard2012EquilibriumMuscle")
            )
            sums.append(
                f"`{name}.osim` sha256 `{hashlib.sha256(model.read_bytes()).hexdigest()[:16]}…`"
            )
        cwd = os.getcwd()
        os.chdir(work)  # the setups' paths are relative to the folder
        try:
            for name in SETUPS:
                tool = osim.AnalyzeTool(f"{name}_Setup_StaticOptimization.xml")
                tool.setResultsDir(f"Results_{name}")
                tool.run()
        finally:
            os.chdir(cwd)
        for name in SETUPS:
            for kind in ("activation", "force"):
                f = f"{name}_StaticOptimization_{kind}.sto"
                shutil.copy(work / f"Results_{name}" / f, OUT / f)
    (OUT / "README.md").write_text(
        "# OpenSim 4.6: arm26 static optimisation with Millard2012EquilibriumMuscle\n\n"
        "Written by `tools/make_millard_arm26_so_reference.py` (OpenSim "
        f"`{osim.GetVersionAndDate()}`): see its docstring. The models after the class rename: "
        + "; ".join(sums)
        + ".\n"
    )


if __name__ == "__main__":
    main()
