"""Joint reactions of the musclesolve TOML ``[contact]`` step (our own static optimisation)
against OpenSim 4.6's JointReaction (with OpenSim's own SO forces): g10, g2392 and rlu-run.

The TOML setups are OpenSim's SO setups written as TOML, including ``moment_arm_method =
"opensim"`` (what an OpenSim setup read by musclesolve gets, io/opensim_setup.py): OpenSim's SO
uses its MomentArmSolver, which holds the wrap tangent points fixed. With the TOML default
("exact", −∂L/∂q) rlu-run's SO solves a different problem at its wrapped gastrocnemii and
vasti — our forces then differed from OpenSim's by up to 364 N (vaslat_l) and 345 N (gasmed_l),
which gave the walker_knee_r mx 37 % (12.3 N·m), subtalar_r fz 33 % (61 N) and ankle_r mz
33 % recorded here before. g10 and g2392 have no wrap objects, so the option does not change
them.

Two questions, tested apart:

1. Does the step compute OpenSim's JointReaction? Its tables equal what the JointReaction
   setup path (which matches OpenSim to ≤ 3.4e-12 N with OpenSim's forces, see
   test_joint_reaction_opensim.py) gives with the step's own forces: ≤ 1e-9 of each column's
   peak (measured 0 to round-off: the same code on the same q, u and forces).
2. Issue #15's bar, every column within 1 % of OpenSim's peak. The step's forces are our SO
   solution, which differs from OpenSim's by up to a few newtons per muscle (OpenSim's own SO
   run twice on two machines differs by 4.34 N on g10, 3.85 N on g2392: see the case READMEs);
   columns with small peaks — a locked toe joint carrying only its toe flexors — inherit that.
   Measured: g10 2 of 108 columns above 1 % (subtalar_r mx 1.36 %, hip_l fz 1.16 %; the rest
   ≤ 0.92 %); g2392 13 of 108 (mtp_r my 9.7 %, mtp_r fx 7.1 % = 4.9 N of 69 N; outside the
   mtp joints back fz 2.1 % = 0.73 N of 34 N, the rest ≤ 0.94 %). Recorded as a strict xfail
   with those numbers.
3. Which answer is right? tests/data/opensim-4.6-tight/ (tools/make_tight_reference.py) holds
   OpenSim 4.6's SO re-run with the tightest ``optimizer_convergence_criterion`` at which its
   IPOPT converges on every frame, and OpenSim's JointReaction of those forces. OpenSim's IPOPT
   fails ("Restoration failed") at 1e-8 and 1e-6 on every model: rlu-run converges at 1e-5,
   g2392 at 2e-5, g10 at no tolerance below its default 1e-4 (tested 1e-8 … 5e-5; see that
   folder's README). As OpenSim's tolerance tightens its answer moves to ours: rlu-run's force
   gap 14.2 N → 6.2 N and every [contact] column within 1 % of the tight JointReaction (worst
   0.57 %); g2392's 11.1 N → 5.1 N, its worst column 9.7 % → 3.6 % — OpenSim at 2e-5 is still
   not converged there (our Σ control² is below its on every frame).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
import pandas as pd
import pytest

from musclesolve.contact import ActuatorForces, run_joint_reaction_analyses
from musclesolve.io.storage import read_storage
from musclesolve.trial.run import run
from tests.conftest import shared_path

REF = ("reference", "opensim-4.6")
#: case → (start [s], end [s], low-pass cut-off [Hz]) of its OpenSim setups
CASES = {"g10": (0.0, 2.5, 6.0), "g2392": (0.5, 2.0, 6.0)}
RLU_RUN = (0.832, 1.546, 15.0)
#: Issue #15's tolerance: a fraction of each column's peak; floor as in
#: test_joint_reaction_opensim.py (round-off zeros of the 6-dof ground_pelvis joint).
FRACTION = 0.01
PEAK_FLOOR = 1e-6


def toml_setup(case: str, folder: Path) -> Path:
    d = shared_path(*REF, case)
    t0, t1, lowpass = CASES.get(case, RLU_RUN)
    p = folder / f"{case}.toml"
    p.write_text(
        f"""
[trial]
name = "{case}"
[model]
file = "{d / "model.osim"}"
moment_arm_method = "opensim"
[inputs]
coordinates = "{d / "motion.mot"}"
external_loads = "{d / "external_loads.xml"}"
time_range = [{t0}, {t1}]
[processing]
lowpass_hz = {lowpass}
[optimization]
actuators = "{d / "reserve_actuators.xml"}"
[contact]
joints = ["all"]
on = "child"
in_frame = "child"
[output]
folder = "out"
formats = ["sto"]
"""
    )
    return p


@pytest.fixture(scope="module", params=list(CASES))
def contact_run(request, tmp_path_factory):
    case = request.param
    folder = tmp_path_factory.mktemp(f"contact_{case}")
    results = run(toml_setup(case, folder))
    table = pd.concat([t.to_pandas() for t in results.contact.values()], axis=1)
    return case, results, table, folder / "out"


def test_contact_step_is_opensims_joint_reaction_of_its_forces(contact_run):
    case, results, table, out = contact_run
    forces = ActuatorForces.from_solution(results.solution, results.time)
    jr = run_joint_reaction_analyses(shared_path(*REF, case, "setup_jr.xml"), forces=forces)
    ref = jr.results["child"]
    assert [c for c in table.columns if not c.endswith("_BW")] == list(ref.labels)
    np.testing.assert_allclose(table.index.to_numpy(), ref.time, atol=1e-9)
    for i, lab in enumerate(ref.labels):
        x = ref.data[:, i]
        peak = max(float(np.max(np.abs(x))), PEAK_FLOOR)
        assert np.max(np.abs(table[lab].to_numpy() - x)) <= 1e-9 * peak, lab
    # every joint's table is written, OpenSim's column names inside
    knee = read_storage(out / f"{case}_JointReaction_knee_r.sto")
    assert knee.labels[0] == "knee_r_on_tibia_r_in_tibia_r_fx"


@pytest.mark.xfail(
    strict=True,
    reason=(
        "OpenSim's SO stops at its tolerance 1e-4 (its own SO differs by 4.3 N between runs): "
        "g10 2/108 columns above 1 % (subtalar_r mx 1.36 %, hip_l fz 1.16 %); g2392 13/108 "
        "(mtp_r my 9.7 %, back fz 2.1 %). Against OpenSim's SO at its tightest converging "
        "tolerance see the *_tight tests: g2392 at 2e-5 moves to within 3.6 %; g10 converges "
        "at no tolerance below 1e-4"
    ),
)
def test_contact_step_every_column_within_one_percent_of_opensim(contact_run):
    case, _, table, _ = contact_run
    assert_within_one_percent(case, table)


def assert_within_one_percent(case: str, table: pd.DataFrame) -> None:
    ref = read_storage(shared_path(*REF, case, "joint_reaction_child.sto"))
    worst = []
    for lab in ref.labels:
        x = ref.column(lab)
        err = float(np.max(np.abs(table[lab].to_numpy() - x)))
        worst.append((err / max(float(np.max(np.abs(x))), PEAK_FLOOR), lab, err))
    worst.sort(reverse=True)
    assert worst[0][0] <= FRACTION, worst[:3]


TIGHT = Path(__file__).parent / "data" / "opensim-4.6-tight"


def assert_within_one_percent_of(ref_folder: Path, table: pd.DataFrame, frame: str) -> None:
    """Every column of ``ref_folder``'s ``joint_reaction_{frame}.sto`` (OpenSim's names) within
    1 % of its peak of the [contact] step's table in that frame."""
    ref = read_storage(ref_folder / f"joint_reaction_{frame}.sto")
    worst = []
    for lab in ref.labels:
        x = ref.column(lab)
        err = float(np.max(np.abs(table[lab].to_numpy() - x)))
        worst.append((err / max(float(np.max(np.abs(x))), PEAK_FLOOR), lab, err))
    worst.sort(reverse=True)
    assert worst[0][0] <= FRACTION, worst[:3]


def so_gaps(results, folder: Path) -> tuple[float, float, npt.NDArray[np.float64]]:
    """(max |ΔF| over muscles [N], max |Δa|, per-frame Σ control² ours / OpenSim's − 1)
    against the SO of ``folder`` (so_force.sto, so_activation.sto). Σ control² is OpenSim's
    objective with activation_exponent 2: muscle activations and the other actuators'
    controls (force / optimal force, which OpenSim's activation file holds)."""
    sol = results.solution
    f = read_storage(folder / "so_force.sto")
    a = read_storage(folder / "so_activation.sto")
    names, acts = list(sol.muscle_names), list(sol.actuator_names)
    np.testing.assert_allclose(f.time, results.time, atol=1e-9)
    df = float(np.max(np.abs(sol.forces - f.columns(names))))
    da = float(np.max(np.abs(sol.activations - a.columns(names))))
    ours = np.sum(sol.activations**2, axis=1) + np.sum(sol.actuator_controls**2, axis=1)
    theirs = np.sum(a.columns(names) ** 2, axis=1) + np.sum(a.columns(acts) ** 2, axis=1)
    return df, da, ours / theirs - 1


_JR_CACHE: dict[tuple[str, str], pd.DataFrame] = {}


def contact_table(case: str, results, frame: str) -> pd.DataFrame:
    """The [contact] step's reactions in ``frame``: "child" is the step's own table; "ground"
    is the JointReaction setup path (the case's setup_jr.xml, whose second analysis expresses
    the same reactions in ground) fed the step's forces — the same code the step runs, which
    the tests above show equal to the step's tables to ≤ 1e-9 of each peak."""
    key = (case, frame)
    if key not in _JR_CACHE:
        forces = ActuatorForces.from_solution(results.solution, results.time)
        jr = run_joint_reaction_analyses(shared_path(*REF, case, "setup_jr.xml"), forces=forces)
        for fr, res in jr.results.items():
            _JR_CACHE[(case, fr)] = pd.DataFrame(res.data, columns=list(res.labels))
    return _JR_CACHE[key]


@pytest.fixture(scope="module")
def rlu_contact_run(tmp_path_factory):
    results = run(toml_setup("rlu-run", tmp_path_factory.mktemp("contact_rlu")))
    return results, pd.concat([t.to_pandas() for t in results.contact.values()], axis=1)


def test_rlu_run_contact_step_is_opensims_joint_reaction_of_its_forces(rlu_contact_run):
    """The step's reactions are the JointReaction setup path's (OpenSim's JR to ≤ 2.6e-5 of
    each peak, test_joint_reaction_opensim.py) fed with the step's forces: same code, same q,
    u, loads and actuators, so ≤ 1e-9 of each column's peak (measured 0.0)."""
    results, table = rlu_contact_run
    forces = ActuatorForces.from_solution(results.solution, results.time)
    ref = run_joint_reaction_analyses(
        shared_path(*REF, "rlu-run", "setup_jr.xml"), forces=forces
    ).results["child"]
    for i, lab in enumerate(ref.labels):
        x = ref.data[:, i]
        peak = max(float(np.max(np.abs(x))), PEAK_FLOOR)
        assert np.max(np.abs(table[lab].to_numpy() - x)) <= 1e-9 * peak, lab


@pytest.mark.xfail(
    strict=True,
    reason=(
        "OpenSim's SO stops at its tolerance 1e-4, not the JR: 1 of 198 columns above 1 % "
        "(patellofemoral_l my 1.26 % = 0.36 N·m); forces within 14.2 N of ours. Against "
        "OpenSim's SO at 1e-5 (test_rlu_run_contact_step_within_one_percent_of_opensim_tight) "
        "every column is within 1 % (worst 0.57 %) and the forces within 6.2 N"
    ),
)
def test_rlu_run_contact_step_every_column_within_one_percent_of_opensim(rlu_contact_run):
    assert_within_one_percent("rlu-run", rlu_contact_run[1])


# ---- 3. against OpenSim's SO at its tightest converging tolerance (tests/data/opensim-4.6-tight)


def test_rlu_run_so_against_opensim_tight(rlu_contact_run):
    """OpenSim's SO at optimizer_convergence_criterion 1e-5 (every frame converged; 1e-6 and
    1e-8 fail) is within 6.2 N of ours (vaslat_l; 14.2 N at OpenSim's default 1e-4) and within
    0.0019 in activation (0.006 at 1e-4). Tolerances: 7 N and 0.0025, just above the measured
    gaps, far below issue #15's 15 N / 0.01 bar — the gap that remains is OpenSim's stopping
    point at 1e-5. Σ control²: equal to within 3e-6 relative on every frame (measured
    −1.9e-6 … +2.7e-6, ours lower on 64 of 72 frames; at 1e-4 OpenSim's was up to 1.7e-5
    higher): tolerance 5e-6, IPOPT's relative stopping test at tol 1e-5 on this ~1e2 objective
    leaves it no closer."""
    results, _ = rlu_contact_run
    df, da, ratio = so_gaps(results, TIGHT / "rlu-run")
    assert df <= 7.0, df
    assert da <= 0.0025, da
    assert np.max(np.abs(ratio)) <= 5e-6, (ratio.min(), ratio.max())


@pytest.mark.parametrize(
    "frame",
    [
        "child",
        pytest.param(
            "ground",
            marks=pytest.mark.xfail(
                strict=True,
                reason=(
                    "1 of 198 ground-frame columns above 1 %: patellofemoral_l mx in ground "
                    "2.8 % (0.155 N·m of a 5.6 N·m peak; the same moment is 0.57 % in the "
                    "patella frame, where its peak is larger); next mtp_l mz 0.27 %. OpenSim's "
                    "SO at 1e-5 is still 6.2 N from ours (vaslat_l, whose patellar tendon "
                    "force this moment carries)"
                ),
            ),
        ),
    ],
)
def test_rlu_run_contact_step_within_one_percent_of_opensim_tight(rlu_contact_run, frame):
    """Issue #15's bar against OpenSim's JointReaction of its tight SO forces: every one of the
    198 columns within 1 % of its peak, OpenSim's column names (measured worst, child frame:
    patellofemoral_l my 0.57 %, then subtalar_r mx 0.23 %)."""
    results, _ = rlu_contact_run
    assert_within_one_percent_of(TIGHT / "rlu-run", contact_table("rlu-run", results, frame), frame)


def test_g2392_so_against_opensim_tight(contact_run):
    """g2392: OpenSim converges on every frame at 2e-5 (fails at 1e-5). Its forces are within
    5.1 N of ours (soleus_l; 11.1 N at 1e-4), activations within 0.0027 (0.0066); our
    Σ control² is lower on every frame (ratio − 1 from −8.0e-7 to −6.2e-9; at 1e-4 down to
    −7.6e-6): OpenSim's answer approaches ours as its tolerance tightens. Tolerances 6 N and
    0.0035 (just above the measured gaps); Σ control² ours ≤ OpenSim's × (1 + 1e-9) — a
    round-off margin, the answer must not be worse than OpenSim's on any frame — and
    ≥ × (1 − 2e-6), IPOPT's stopping point at 2e-5."""
    case, results, _, _ = contact_run
    if case != "g2392":
        pytest.skip("g10: OpenSim's IPOPT converges at no tolerance below 1e-4 (scan.json)")
    df, da, ratio = so_gaps(results, TIGHT / "g2392")
    assert df <= 6.0, df
    assert da <= 0.0035, da
    assert np.max(ratio) <= 1e-9, ratio.max()
    assert np.min(ratio) >= -2e-6, ratio.min()


@pytest.mark.xfail(
    strict=True,
    reason=(
        "OpenSim's g2392 SO converges on every frame only down to 2e-5, still short of the "
        "minimum (our Σ control² is lower on all 91 frames): 11 of 108 child-frame columns "
        "above 1 % (mtp_r fy 3.6 %, fz 3.2 %, fx 3.0 %; at 1e-4: 13 columns, mtp_r my 9.7 %); "
        "the same loads in ground also miss the bar"
    ),
)
@pytest.mark.parametrize("frame", ["child", "ground"])
def test_g2392_contact_step_within_one_percent_of_opensim_tight(contact_run, frame):
    case, results, _, _ = contact_run
    if case != "g2392":
        pytest.skip("g10: OpenSim's IPOPT converges at no tolerance below 1e-4 (scan.json)")
    assert_within_one_percent_of(TIGHT / "g2392", contact_table(case, results, frame), frame)
