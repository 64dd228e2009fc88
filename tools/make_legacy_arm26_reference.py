"""Generate ``tests/data/opensim-4.6-legacy-arm26/``: OpenSim 4.6's muscle-tendon lengths,
lengthening speeds and moment arms of the OpenSim 1.x arm26 model of opensim-core's own
inverse-dynamics test (``../shared/data/opensim-core-tests/Applications/ID/tests/resources/
arm26.osim``, ``<OpenSimDocument Version="10901">``: muscles with ``<MusclePointSet>`` and
``<MuscleWrapSet>`` of ``<MusclePoint>`` and ``<MuscleWrap>`` elements, no GeometryPath),
as OpenSim 4.6 loads it (updating the old layout: ``Muscle::updateFromXMLNode``).

The states are those of the OpenSim 4.6 arm26 reference (``../shared/reference/opensim-4.6/
arm26/state_q.csv``, ``state_u.csv``: 121 frames), set as that case's README says:
``Coordinate.setValue(s, q, False)`` and ``setSpeedValue``, then ``realizeVelocity``.

Files (the layout of the shared references: a ``time`` column, then one column per muscle or
``muscle@coordinate``):

- ``mtu_length_m.csv``: ``GeometryPath::getLength`` [m];
- ``mtu_lengthening_speed_mps.csv``: ``GeometryPath::getLengtheningSpeed`` [m/s];
- ``moment_arms_m.csv``: ``Muscle::computeMomentArm`` [m] for every muscle and coordinate
  (all 12 pairs, zeros included);
- ``inverse_dynamics.sto``: what OpenSim 4.6's InverseDynamicsTool writes for the test's own
  setup, ``arm26_Setup_InverseDynamics.xml`` (Version 20303), run as testID.cpp runs it (in a
  temporary copy of the folder), with ``IO.SetScientific(True)``, ``IO.SetPrecision(15)`` (16
  significant digits instead of 8 decimals).

Run with OpenSim 4.6 (a few seconds)::

    /work/osim-venv/bin/python tools/make_legacy_arm26_reference.py
"""

from __future__ import annotations

import csv
import hashlib
import os
import shutil
import tempfile
from pathlib import Path

import opensim as osim

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
MODEL = SHARED / "data/opensim-core-tests/Applications/ID/tests/resources/arm26.osim"
STATES = SHARED / "reference/opensim-4.6/arm26"
OUT = ROOT / "tests" / "data" / "opensim-4.6-legacy-arm26"


def read_csv(path: Path) -> tuple[list[str], list[list[float]]]:
    with path.open() as f:
        rows = list(csv.reader(f))
    return rows[0], [[float(v) for v in r] for r in rows[1:]]


def write_csv(path: Path, header: list[str], rows: list[list[float]]) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        for r in rows:
            w.writerow([repr(float(v)) for v in r])


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    model = osim.Model(str(MODEL))
    s = model.initSystem()
    qh, q = read_csv(STATES / "state_q.csv")
    uh, u = read_csv(STATES / "state_u.csv")
    assert qh == uh and qh[0] == "time"
    coords = [model.getCoordinateSet().get(n) for n in qh[1:]]
    muscles = [model.getMuscles().get(i) for i in range(model.getMuscles().getSize())]
    names = [m.getName() for m in muscles]
    L_rows, V_rows, R_rows = [], [], []
    for qr, ur in zip(q, u, strict=True):
        for c, qv, uv in zip(coords, qr[1:], ur[1:], strict=True):
            c.setLocked(s, False)
            c.setValue(s, qv, False)
            c.setSpeedValue(s, uv)
        model.realizeVelocity(s)
        L_rows.append([qr[0]] + [m.getGeometryPath().getLength(s) for m in muscles])
        V_rows.append([qr[0]] + [m.getGeometryPath().getLengtheningSpeed(s) for m in muscles])
        R_rows.append([qr[0]] + [m.computeMomentArm(s, c) for m in muscles for c in coords])
    write_csv(OUT / "mtu_length_m.csv", ["time", *names], L_rows)
    write_csv(OUT / "mtu_lengthening_speed_mps.csv", ["time", *names], V_rows)
    write_csv(
        OUT / "moment_arms_m.csv",
        ["time", *(f"{m}@{c.getName()}" for m in names for c in coords)],
        R_rows,
    )
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) / "resources"
        shutil.copytree(MODEL.parent, work)
        cwd = os.getcwd()
        os.chdir(work)  # testID.cpp runs in the resources folder; the setup's paths are relative
        osim.IO.SetScientific(True)
        osim.IO.SetPrecision(15)
        try:
            osim.InverseDynamicsTool("arm26_Setup_InverseDynamics.xml").run()
        finally:
            os.chdir(cwd)
        shutil.copy(work / "Results" / "arm26_InverseDynamics.sto", OUT / "inverse_dynamics.sto")
    sha = hashlib.sha256(MODEL.read_bytes()).hexdigest()
    (OUT / "README.md").write_text(
        "# OpenSim 4.6: lengths and moment arms of the OpenSim 1.x arm26 model\n\n"
        f"Written by `tools/make_legacy_arm26_reference.py` (OpenSim `{osim.GetVersionAndDate()}`)"
        ": see its docstring for the model, the states and the columns.\n"
        "Model: `../shared/data/opensim-core-tests/Applications/ID/tests/resources/arm26.osim` "
        f"(sha256 `{sha[:16]}…`); states: `../shared/reference/opensim-4.6/arm26/state_q.csv`, "
        f"`state_u.csv` ({len(q)} frames).\n"
    )


if __name__ == "__main__":
    main()
