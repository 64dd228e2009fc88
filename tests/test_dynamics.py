"""musclesolve.model.dynamics: generalized inverse dynamics against OpenSim 4.6.

Fed with the exact q, u, udot OpenSim used (id_kinematics_*.csv), the dynamics alone must
reproduce inverse_dynamics.sto to its printed precision (%.15e of values ≤ 170, i.e. ~1e-13;
measured 3e-12 for g10, 9e-13 for g2392, 2e-15 for arm26; the bar 1e-8 leaves room for
round-off of a different but equivalent algorithm).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from musclesolve.errors import InputError
from musclesolve.io.external_loads import read_external_loads, sample_external_loads
from musclesolve.io.osim import read_osim
from musclesolve.io.storage import read_storage
from musclesolve.model.dynamics import (
    BodyLoad,
    InverseDynamics,
    generalized_force_labels,
    tree_order,
)
from tests.conftest import shared_path


def _kinematics(ref_dir, names):
    out = []
    for k in ("q", "u", "udot"):
        df = pd.read_csv(ref_dir / f"id_kinematics_{k}.csv")
        out.append(df[list(names)].to_numpy())
    return df["time"].to_numpy(), out


@pytest.mark.parametrize("case", ["g10", "g2392", "arm26"])
def test_dynamics_alone_reproduces_opensim(case):
    ref_dir = shared_path("reference", "opensim-4.6", case)
    model = read_osim(ref_dir / "model.osim")
    idy = InverseDynamics(model)
    t, (q, u, a) = _kinematics(ref_dir, model.coordinate_names)
    loads = []
    if (ref_dir / "external_loads.xml").exists():
        el = read_external_loads(ref_dir / "external_loads.xml")
        for s in sample_external_loads(el, t, body_names=model.body_names):
            loads.append(
                BodyLoad(
                    s.spec.applied_to_body,
                    s.force,
                    s.point,
                    s.torque,
                    s.spec.force_expressed_in_body,
                    s.spec.point_expressed_in_body,
                )
            )
    tau = idy.generalized_forces(q, u, a, loads)
    ref = read_storage(ref_dir / "inverse_dynamics.sto")
    assert ref.labels == generalized_force_labels(model)
    names = list(model.coordinate_names)
    got = tau[:, [names.index(c) for c in tree_order(model)]]
    assert np.max(np.abs(got - ref.data)) < 1e-8


def test_static_pendulum_and_point_force():
    # arm26 at rest: τ is the gravity moment only; a force at a point adds −Jᵀ·F exactly.
    model = read_osim(shared_path("reference", "opensim-4.6", "arm26", "model.osim"))
    idy = InverseDynamics(model)
    n = len(model.coordinates)
    q = np.zeros((2, n))
    q[1] = 0.3
    z = np.zeros_like(q)
    tau0 = idy.generalized_forces(q, z, z)
    # doubling gravity-free accelerations: τ is linear in udot (mass matrix symmetric positive)
    e = np.eye(n)
    M = np.stack(
        [idy.generalized_forces(q[:1], z[:1], e[i : i + 1])[0] - tau0[0] for i in range(n)]
    )
    assert np.allclose(M, M.T, atol=1e-12) and np.all(np.linalg.eigvalsh(M) > 0)
    # a vertical force of m·g on the hand at its COM cancels the hand's own weight
    hand = model.bodies[model.body_index("r_ulna_radius_hand")]
    F = np.tile([0.0, hand.mass * 9.8066, 0.0], (2, 1))
    P = np.tile(hand.mass_center, (2, 1))
    lo = BodyLoad(hand.name, force=F, point=P, point_frame=hand.name)
    tau1 = idy.generalized_forces(q, z, z, [lo])
    assert np.all(np.abs(tau1) < np.abs(tau0) + 1e-12)
    with pytest.raises(InputError, match="not a body"):
        idy.generalized_forces(q, z, z, [BodyLoad("nosuch", force=F)])
    with pytest.raises(InputError, match="shape"):
        idy.generalized_forces(q[:, :1], z, z)
