"""Segment tables: Winter/Dempster against BSP_DempsterWinter.txt; de Leva 1996 consistency."""

from __future__ import annotations

import math

import pytest

from musclesolve.anthropometry import (
    DE_LEVA_1996_FEMALE,
    DE_LEVA_1996_MALE,
    WINTER_DEMPSTER,
    de_leva,
    winter_segment,
)
from musclesolve.errors import InputError
from tests.conftest import shared_path


def test_winter_table_equals_the_file():
    path = shared_path("data", "winter-table-a1", "BSP_DempsterWinter.txt")
    lines = path.read_text().splitlines()[1:]
    seen = set()
    for line in lines:
        cells = line.split("\t")
        name, definition, *nums = cells
        row = WINTER_DEMPSTER[name]
        seen.add(name)
        assert row.definition == definition
        ours = (
            row.mass,
            row.com_proximal,
            row.com_distal,
            row.rg_com,
            row.rg_proximal,
            row.rg_distal,
        )
        for a, b in zip(ours, nums, strict=True):
            if b.strip() == "NaN":
                assert math.isnan(a), (name, ours)
            else:
                assert a == float(b), (name, ours, nums)  # transcribed exactly
    assert seen == set(WINTER_DEMPSTER)


def test_winter_com_fractions_sum_to_one():
    for row in WINTER_DEMPSTER.values():
        assert row.com_proximal + row.com_distal == pytest.approx(1.0, abs=1e-9), row.name


def test_winter_inertia():
    thigh = winter_segment("thigh")
    assert thigh.inertia(80.0, 0.4) == pytest.approx(0.1 * 80 * (0.323 * 0.4) ** 2)
    with pytest.raises(InputError, match="no radius of gyration"):
        winter_segment("Pelvis").inertia(80, 0.2)
    with pytest.raises(InputError, match="unknown"):
        winter_segment("tail")


@pytest.mark.parametrize("table", [DE_LEVA_1996_MALE, DE_LEVA_1996_FEMALE])
def test_de_leva_masses_sum_to_body_mass(table):
    # Head + trunk + 2 × (upper arm, forearm, hand, thigh, shank, foot) = 100 % (Table 4 is
    # normalised so; the last digit's rounding allows 0.1 %).
    limbs = ("Upper arm", "Forearm", "Hand", "Thigh", "Shank", "Foot")
    total = table["Head"].mass + table["Trunk"].mass + 2 * sum(table[s].mass for s in limbs)
    assert total == pytest.approx(1.0, abs=1e-3)
    # The trunk's three parts add up to the trunk (±0.1 % body mass).
    parts = sum(table[s].mass for s in ("Upper trunk", "Middle trunk", "Lower trunk"))
    assert parts == pytest.approx(table["Trunk"].mass, abs=1e-3)


def test_de_leva_lookup_and_values():
    assert de_leva("thigh", "male").mass == 0.1416
    assert de_leva("Shank", "female").com == 0.4416
    assert de_leva("foot", "f").origin == "HEEL"
    with pytest.raises(InputError, match="sex"):
        de_leva("thigh", "x")
    thigh = de_leva("thigh")
    assert thigh.inertia_sagittal(73.0) == pytest.approx(0.1416 * 73 * (0.329 * 0.4222) ** 2)
