"""Generate ``tests/data/opensim-4.6-contact/``: OpenSim 4.6's inverse dynamics on a model with
SmoothSphereHalfSpaceForce contacts (issue #15), and the contact forces' record values.

The model and motion are opensim-core's Moco example
``OpenSim/Examples/Moco/example2DWalking/2D_gait.osim`` and ``referenceCoordinates.sto``
(Apache-2.0), copied unchanged from the mirror at /work/.mirror/opensim-org+opensim-core/repo
(HEAD). The model has 4 SmoothSphereHalfSpaceForces (heel and front spheres of each calcn on the
ground's floor half-space), a CoordinateActuator and 18 DeGrooteFregly2016Muscles.

Writes, each OpenSim tool in a fresh Python process:

- ``setup_id.xml`` → ``inverse_dynamics.sto``: InverseDynamicsTool, forces_to_exclude Muscles,
  no filter (every enabled force acts: the contacts are in the ID);
- ``setup_id_no_contact.xml`` → ``inverse_dynamics_no_contact.sto``: the same with the four
  contact forces excluded by name too (the difference is the contacts' generalized forces);
- ``setup_id_components.xml`` → ``inverse_dynamics_components.sto``: the same as setup_id.xml on
  the unchanged 2D_gait.osim, whose forces are in the Model's ``<components>``: there
  forces_to_exclude Muscles does not reach the muscles, which act at their default state (the
  reason ``model.osim`` moves them into the ForceSet, and musclesolve refuses such a model);
- ``setup_jr.xml`` → ``joint_reaction_JointReaction_ReactionLoads.sto``: AnalyzeTool with a
  JointReaction (all joints, on the child, in ground) at the coordinates (no filter) with the
  actuator forces of ``actuator_forces.sto`` (synthetic, smooth: see write_actuator_forces);
- ``setup_so.xml`` (+ ``reserve_actuators.xml``: residuals on the pelvis, 100 N / N·m, reserves
  of 1 N·m on hips, knees, ankles) → ``so_StaticOptimization_activation.sto``, ``_force.sto``:
  AnalyzeTool + StaticOptimization (Σ a², use_muscle_physiology true) at coordinates.mot;
- the unchanged 2D_gait.osim (forces in its ``<components>``: contacts, lumbarAct and the
  muscles act in every tool, the muscles at their default state, none solved for) with
  ``reserve_actuators_components.xml`` (residuals on the pelvis, 100 N / N·m, reserves of
  200 N·m on lumbar, hips, knees and ankles: one actuator per coordinate, so the SO solution is
  unique): ``setup_so_components.xml`` → ``so_components_StaticOptimization_force.sto``,
  ``_activation.sto``; ``so_components_force_actuators.sto``, that force file's time and
  reserve columns only; ``setup_jr_components.xml`` →
  ``joint_reaction_components_jr_ReactionLoads.sto``: JointReaction (as setup_jr.xml) with the
  reserves and ``so_components_force_actuators.sto`` as its forces_file (OpenSim 4.6's
  JointReaction reads the first N_actuators columns of a forces file by position: on the SO
  file itself, whose 67 record columns of the components' forces come first, it would apply
  those to the reserves);
- ``model_hc.osim`` (:func:`write_hc_model`), ``setup_id_hc.xml`` → ``inverse_dynamics_hc.sto``,
  ``hunt_crossley_forces.csv``: the same with two HuntCrossleyForces instead of the contacts;
- ``contact_forces.csv``: at q = the reference coordinates and u = ``numpy.gradient(q, t)``
  (written in the file, 17 digits), each contact force's ``getRecordValues`` after
  ``realizeDynamics`` (force and torque on the sphere's body and on the half-space's body, in
  ground, torque about the body origin);
- ``provenance.json``.

Run from the project root with OpenSim 4.6::

    /work/osim-venv/bin/python tools/make_contact_reference.py
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "tests" / "data" / "opensim-4.6-contact"
MIRROR = "/work/.mirror/opensim-org+opensim-core/repo"
SRC = "OpenSim/Examples/Moco/example2DWalking"
FILES = ("2D_gait.osim", "referenceCoordinates.sto")
CONTACTS = ("contactHeel_r", "contactHeel_l", "contactFront_r", "contactFront_l")

SETUP = """<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40600">
\t<InverseDynamicsTool name="id">
\t\t<results_directory>.</results_directory>
\t\t<model_file>{model}</model_file>
\t\t<time_range> 0 0.47008941</time_range>
\t\t<forces_to_exclude>{exclude}</forces_to_exclude>
\t\t<external_loads_file />
\t\t<coordinates_file>coordinates.mot</coordinates_file>
\t\t<lowpass_cutoff_frequency_for_coordinates>-1</lowpass_cutoff_frequency_for_coordinates>
\t\t<output_gen_force_file>{out}</output_gen_force_file>
\t\t<joints_to_report_body_forces />
\t\t<output_body_forces_file>body_forces_at_joints.sto</output_body_forces_file>
\t</InverseDynamicsTool>
</OpenSimDocument>
"""

RUN_TOOL = """
import sys, opensim as osim
ok = getattr(osim, sys.argv[2])(sys.argv[1]).run()
print("OK", ok)
"""

SETUP_JR = """<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40600">
\t<AnalyzeTool name="joint_reaction">
\t\t<model_file>model.osim</model_file>
\t\t<replace_force_set>false</replace_force_set>
\t\t<force_set_files />
\t\t<results_directory>.</results_directory>
\t\t<output_precision>15</output_precision>
\t\t<initial_time>0</initial_time>
\t\t<final_time>0.47008941</final_time>
\t\t<solve_for_equilibrium_for_auxiliary_states>false</solve_for_equilibrium_for_auxiliary_states>
\t\t<AnalysisSet name="Analyses">
\t\t\t<objects>
\t\t\t\t<JointReaction name="jr">
\t\t\t\t\t<on>true</on>
\t\t\t\t\t<start_time>0</start_time>
\t\t\t\t\t<end_time>0.47008941</end_time>
\t\t\t\t\t<step_interval>1</step_interval>
\t\t\t\t\t<in_degrees>true</in_degrees>
\t\t\t\t\t<forces_file>actuator_forces.sto</forces_file>
\t\t\t\t\t<joint_names> All</joint_names>
\t\t\t\t\t<apply_on_bodies> child</apply_on_bodies>
\t\t\t\t\t<express_in_frame> ground</express_in_frame>
\t\t\t\t</JointReaction>
\t\t\t</objects>
\t\t\t<groups />
\t\t</AnalysisSet>
\t\t<ControllerSet name="Controllers">
\t\t\t<objects />
\t\t\t<groups />
\t\t</ControllerSet>
\t\t<external_loads_file />
\t\t<states_file />
\t\t<coordinates_file>coordinates.mot</coordinates_file>
\t\t<speeds_file />
\t\t<lowpass_cutoff_frequency_for_coordinates>-1</lowpass_cutoff_frequency_for_coordinates>
\t</AnalyzeTool>
</OpenSimDocument>
"""


SETUP_SO = (
    SETUP_JR.replace('"joint_reaction"', '"so"')
    .replace("<force_set_files />", "<force_set_files>reserve_actuators.xml</force_set_files>")
    .split("\t\t\t\t<JointReaction")[0]
    + """\t\t\t\t<StaticOptimization name="StaticOptimization">
\t\t\t\t\t<on>true</on>
\t\t\t\t\t<start_time>0</start_time>
\t\t\t\t\t<end_time>0.47008941</end_time>
\t\t\t\t\t<step_interval>1</step_interval>
\t\t\t\t\t<in_degrees>true</in_degrees>
\t\t\t\t\t<use_model_force_set>true</use_model_force_set>
\t\t\t\t\t<activation_exponent>2</activation_exponent>
\t\t\t\t\t<use_muscle_physiology>true</use_muscle_physiology>
\t\t\t\t\t<optimizer_convergence_criterion>0.0001</optimizer_convergence_criterion>
\t\t\t\t\t<optimizer_max_iterations>100</optimizer_max_iterations>
\t\t\t\t</StaticOptimization>
"""
    + "\t\t\t</objects>"
    + SETUP_JR.split("\t\t\t</objects>")[1]
)

#: Reserve actuators for the SO: residuals on the pelvis, reserves on the joints [N, N·m].
RESERVES = {"pelvis_tilt": 100.0, "pelvis_tx": 100.0, "pelvis_ty": 100.0}
RESERVE_JOINTS = ("hip_flexion", "knee_angle", "ankle_angle")


def write_reserves() -> None:
    objs = [(f"reserve_{c}", c, v) for c, v in RESERVES.items()]
    objs += [(f"reserve_{j}_{s}", f"{j}_{s}", 1.0) for j in RESERVE_JOINTS for s in "lr"]
    body = "".join(
        f"""\t\t\t<CoordinateActuator name="{n}">
\t\t\t\t<coordinate>{c}</coordinate>
\t\t\t\t<optimal_force>{v}</optimal_force>
\t\t\t</CoordinateActuator>
"""
        for n, c, v in objs
    )
    (OUT / "reserve_actuators.xml").write_text(
        '<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40600">\n'
        '\t<ForceSet name="reserves">\n\t\t<objects>\n'
        + body
        + "\t\t</objects>\n\t</ForceSet>\n</OpenSimDocument>\n"
    )


#: The components case's reserves: one actuator per coordinate [N, N·m].
RESERVES_COMPONENTS = {
    **RESERVES,
    "lumbar": 200.0,
    **{f"{j}_{s}": 200.0 for j in RESERVE_JOINTS for s in "lr"},
}


def write_components_reserves() -> None:
    body = "".join(
        f"""\t\t\t<CoordinateActuator name="reserve_{c}">
\t\t\t\t<coordinate>{c}</coordinate>
\t\t\t\t<optimal_force>{v}</optimal_force>
\t\t\t</CoordinateActuator>
"""
        for c, v in RESERVES_COMPONENTS.items()
    )
    (OUT / "reserve_actuators_components.xml").write_text(
        '<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40600">\n'
        '\t<ForceSet name="reserves">\n\t\t<objects>\n'
        + body
        + "\t\t</objects>\n\t</ForceSet>\n</OpenSimDocument>\n"
    )


def keep_columns(src: Path, dst: Path, keep: list[str]) -> None:
    """Copy the storage file ``src`` to ``dst`` with its time and ``keep`` columns only (the
    numbers copied as text)."""
    lines = src.read_text().splitlines()
    end = lines.index("endheader")
    labels = lines[end + 1].split("\t")
    idx = [0] + [labels.index(c) for c in keep]
    head = [f"nColumns={len(idx)}" if x.startswith("nColumns=") else x for x in lines[:end]]
    rows = ["\t".join(r.split("\t")[i] for i in idx) for r in lines[end + 1 :] if r.strip()]
    dst.write_text("\n".join([*head, "endheader", *rows]) + "\n")


def write_components_cases() -> None:
    """SO and JointReaction on the unchanged 2D_gait.osim (forces in ``<components>``)."""
    write_components_reserves()
    so = (
        SETUP_SO.replace('"so"', '"so_components"')
        .replace("<model_file>model.osim", "<model_file>2D_gait.osim")
        .replace("reserve_actuators.xml", "reserve_actuators_components.xml")
    )
    (OUT / "setup_so_components.xml").write_text(so)
    print("setup_so_components.xml", run(RUN_TOOL, "setup_so_components.xml", "AnalyzeTool"))
    reserves = [f"reserve_{c}" for c in RESERVES_COMPONENTS]
    keep_columns(
        OUT / "so_components_StaticOptimization_force.sto",
        OUT / "so_components_force_actuators.sto",
        reserves,
    )
    jr = (
        SETUP_JR.replace('"joint_reaction"', '"joint_reaction_components"')
        .replace("<model_file>model.osim", "<model_file>2D_gait.osim")
        .replace(
            "<force_set_files />",
            "<force_set_files>reserve_actuators_components.xml</force_set_files>",
        )
        .replace("actuator_forces.sto", "so_components_force_actuators.sto")
    )
    (OUT / "setup_jr_components.xml").write_text(jr)
    print("setup_jr_components.xml", run(RUN_TOOL, "setup_jr_components.xml", "AnalyzeTool"))


def write_actuator_forces() -> None:
    """``actuator_forces.sto``: a force for every actuator (the 18 muscles 50 + 30·sin(...) N,
    lumbarAct 5·cos(...) N·m, smooth and different per actuator) at the coordinates' times,
    for the JointReaction (its forces_file)."""
    import xml.etree.ElementTree as ET

    import numpy as np

    model = ET.parse(OUT / "model.osim").getroot().find("Model")
    assert model is not None
    names = [
        e.get("name", "")
        for e in model.findall("ForceSet/objects/*")
        if e.tag in ("DeGrooteFregly2016Muscle", "CoordinateActuator")
    ]
    lines = (OUT / "coordinates.mot").read_text().splitlines()
    k = lines.index("endheader")
    t = np.array([float(x.split()[0]) for x in lines[k + 2 :] if x.strip()])
    cols = []
    for i, n in enumerate(names):
        if n == "lumbarAct":
            cols.append(5.0 * np.cos(7.0 * t + i))
        else:
            cols.append(50.0 + 30.0 * np.sin((3.0 + 0.5 * i) * t + 0.3 * i))
    data = np.column_stack([t, *cols])
    head = ["actuator_forces", "version=1", f"nRows={len(t)}", f"nColumns={len(names) + 1}"]
    head += ["inDegrees=no", "endheader", "\t".join(["time", *names])]
    body = ["\t".join(repr(float(v)) for v in row) for row in data]
    (OUT / "actuator_forces.sto").write_text("\n".join(head + body) + "\n")


RECORD = """
import numpy as np, opensim as osim
names = %r
model = osim.Model(%r)
s = model.initSystem()
table = osim.TimeSeriesTable("referenceCoordinates.sto")
labels = [x for x in table.getColumnLabels()]
t = np.array(table.getIndependentColumn())
q = np.array([[table.getRowAtIndex(r)[k] for k in range(len(labels))]
              for r in range(table.getNumRows())])
u = np.gradient(q, t, axis=0)
coords = [osim.Coordinate.safeDownCast(model.getComponent(lab.rsplit("/", 1)[0]))
          for lab in labels]
forces = [model.getForceSet().get(n) for n in names]
cols = [c.getName() + "/value" for c in coords] + [c.getName() + "/speed" for c in coords]
for f in forces:
    rl = f.getRecordLabels()
    cols += [rl.get(i) for i in range(rl.getSize())]
out = ["time," + ",".join(cols)]
for r in range(len(t)):
    for k, c in enumerate(coords):
        c.setValue(s, q[r, k], False)
        c.setSpeedValue(s, u[r, k])
    s.setTime(t[r])
    model.realizeDynamics(s)
    vals = list(q[r]) + list(u[r])
    for f in forces:
        rv = f.getRecordValues(s)
        vals += [rv.get(i) for i in range(rv.size())]
    out.append(repr(float(t[r])) + "," + ",".join(repr(float(v)) for v in vals))
open(%r, "w").write("\\n".join(out) + "\\n")
"""


def write_model_and_motion() -> None:
    """``model.osim``: 2D_gait.osim with its Model-level ``<components>`` (the contacts, the
    CoordinateActuator, the muscles) moved into the ForceSet, where OpenSim's
    ``forces_to_exclude`` finds them (``DynamicsTool::disableModelForces`` searches the ForceSet
    only: muscles left in ``<components>`` would act in OpenSim's ID at their default state);
    ``coordinates.mot``: referenceCoordinates.sto with coordinate names as column labels (the
    InverseDynamicsTool does not map ``/jointset/…/value`` labels and would use default values),
    the numbers copied as text."""
    import xml.etree.ElementTree as ET

    tree = ET.parse(OUT / "2D_gait.osim")
    model = tree.getroot().find("Model")
    assert model is not None
    comps = model.find("components")
    objects = model.find("ForceSet/objects")
    assert comps is not None and objects is not None
    for c in list(comps):
        comps.remove(c)
        objects.append(c)
    model.remove(comps)
    tree.write(OUT / "model.osim", encoding="UTF-8", xml_declaration=True)
    lines = (OUT / "referenceCoordinates.sto").read_text().splitlines()
    k = next(i for i, x in enumerate(lines) if x.strip() == "endheader")
    labels = lines[k + 1].split("\t")
    labels = [labels[0]] + [x.rsplit("/", 2)[-2] for x in labels[1:]]
    rows = [x.strip() for x in lines[k + 2 :] if x.strip()]
    head = ["coordinates", "version=1", f"nRows={len(rows)}", f"nColumns={len(labels)}"]
    head += ["inDegrees=no", "endheader", "\t".join(labels)]
    (OUT / "coordinates.mot").write_text("\n".join(head + rows) + "\n")


#: The HuntCrossleyForce model (model_hc.osim): per foot, the floor's material and the foot
#: spheres' (stiffness [N/m²], dissipation [s/m], static, dynamic, viscous [s/m] friction).
HC_FLOOR = (2e7, 1.0, 0.9, 0.7, 0.3)
HC_FOOT = (3e6, 2.0, 0.8, 0.6, 0.5)
HC_TRANSITION = 0.1  # [m/s]


def write_hc_model() -> None:
    """``model_hc.osim``: model.osim with the four SmoothSphereHalfSpaceForces replaced by two
    HuntCrossleyForces (hc_r, hc_l), each with two ContactParameters — the floor's (HC_FLOOR)
    and the foot spheres' (HC_FOOT), so the two materials combine — written as XML (OpenSim's
    Python bindings do not expose HuntCrossleyForce::ContactParameters)."""
    import xml.etree.ElementTree as ET

    tree = ET.parse(OUT / "model.osim")
    objects = tree.getroot().find("Model/ForceSet/objects")
    assert objects is not None
    for f in list(objects):
        if f.tag == "SmoothSphereHalfSpaceForce":
            objects.remove(f)
    keys = ("stiffness", "dissipation", "static_friction", "dynamic_friction", "viscous_friction")
    for k, side in enumerate("rl"):
        hc = ET.Element("HuntCrossleyForce", name=f"hc_{side}")
        cps = ET.SubElement(
            hc, "HuntCrossleyForce::ContactParametersSet", name="contact_parameters"
        )
        objs = ET.SubElement(cps, "objects")
        for geometry, values in (("floor", HC_FLOOR), (f"heel_{side} front_{side}", HC_FOOT)):
            cp = ET.SubElement(objs, "HuntCrossleyForce::ContactParameters")
            ET.SubElement(cp, "geometry").text = geometry
            for key, v in zip(keys, values, strict=True):
                ET.SubElement(cp, key).text = repr(v)
        ET.SubElement(cps, "groups")
        ET.SubElement(hc, "transition_velocity").text = repr(HC_TRANSITION)
        objects.insert(k, hc)
    tree.write(OUT / "model_hc.osim", encoding="UTF-8", xml_declaration=True)


def sha256(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def run(code: str, *args: str) -> str:
    res = subprocess.run(
        [sys.executable, "-c", code, *args], cwd=OUT, capture_output=True, text=True, check=False
    )
    if res.returncode != 0:
        raise SystemExit(f"failed: {res.stdout}\n{res.stderr}")
    return res.stdout


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    commit = subprocess.run(
        ["git", f"--git-dir={MIRROR}", "rev-parse", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    for name in FILES:
        blob = subprocess.run(
            ["git", f"--git-dir={MIRROR}", "show", f"HEAD:{SRC}/{name}"],
            capture_output=True,
            check=True,
        ).stdout
        (OUT / name).write_bytes(blob)
    write_model_and_motion()
    setups = {
        "setup_id.xml": ("model.osim", " Muscles", "inverse_dynamics.sto"),
        "setup_id_no_contact.xml": (
            "model.osim",
            " Muscles " + " ".join(CONTACTS),
            "inverse_dynamics_no_contact.sto",
        ),
        "setup_id_components.xml": ("2D_gait.osim", " Muscles", "inverse_dynamics_components.sto"),
    }
    for setup, (model, exclude, out) in setups.items():
        (OUT / setup).write_text(SETUP.format(model=model, exclude=exclude, out=out))
        print(setup, run(RUN_TOOL, setup, "InverseDynamicsTool").strip().splitlines()[-1])
    write_actuator_forces()
    (OUT / "setup_jr.xml").write_text(SETUP_JR)
    print("setup_jr.xml", run(RUN_TOOL, "setup_jr.xml", "AnalyzeTool").strip().splitlines()[-1])
    write_reserves()
    (OUT / "setup_so.xml").write_text(SETUP_SO)
    print("setup_so.xml", run(RUN_TOOL, "setup_so.xml", "AnalyzeTool").strip().splitlines()[-1])
    write_components_cases()
    run(RECORD % (CONTACTS, "model.osim", "contact_forces.csv"))
    write_hc_model()
    (OUT / "setup_id_hc.xml").write_text(
        SETUP.format(model="model_hc.osim", exclude=" Muscles", out="inverse_dynamics_hc.sto")
    )
    print(
        "setup_id_hc.xml",
        run(RUN_TOOL, "setup_id_hc.xml", "InverseDynamicsTool").strip().splitlines()[-1],
    )
    run(RECORD % (("hc_r", "hc_l"), "model_hc.osim", "hunt_crossley_forces.csv"))
    (OUT / "opensim.log").unlink(missing_ok=True)
    for name in ("so", "so_components"):
        (OUT / f"{name}_StaticOptimization_controls.xml").unlink(missing_ok=True)
    import opensim as osim

    prov = {
        "opensim_version": osim.GetVersionAndDate(),
        "source": f"opensim-core {commit}: {SRC}/{{{','.join(FILES)}}} (Apache-2.0)",
        "generator": "tools/make_contact_reference.py",
        "files": {p.name: sha256(p) for p in sorted(OUT.iterdir()) if p.suffix != ".json"},
    }
    (OUT / "provenance.json").write_text(json.dumps(prov, indent=1) + "\n")


if __name__ == "__main__":
    main()
