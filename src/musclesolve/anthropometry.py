"""Body-segment parameter tables, as data with their sources.

* :data:`WINTER_DEMPSTER` — Winter's table of Dempster's (1955) cadaver data: D. A. Winter,
  *Biomechanics and Motor Control of Human Movement*, 4th ed. (Wiley 2009), Table 4.1 (the
  anthropometric table of the appendix), as redistributed in demotu/BMC
  (``BSP_DempsterWinter.txt``). Mass as a fraction of body mass; centre of mass and radii of
  gyration as fractions of the segment length (``definition``: proximal–distal landmarks).
  Where the source gives no radius of gyration the value is ``nan`` (no inertia available).
* :data:`DE_LEVA_1996_MALE`, :data:`DE_LEVA_1996_FEMALE` — P. de Leva (1996) "Adjustments to
  Zatsiorsky–Seluyanov's segment inertia parameters", J. Biomech. 29(9):1223–1230, Table 4
  (segments referred to joint centres where possible). Mass as a fraction of body mass; centre of
  mass as a fraction of the length from the origin landmark; radii of gyration (sagittal,
  transverse, longitudinal) as fractions of the length; mean segment length of the reference
  sample [m].
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from types import MappingProxyType

from musclesolve.errors import InputError

__all__ = [
    "DE_LEVA_1996_FEMALE",
    "DE_LEVA_1996_MALE",
    "DE_LEVA_SOURCE",
    "WINTER_DEMPSTER",
    "WINTER_SOURCE",
    "DeLevaSegment",
    "WinterSegment",
    "de_leva",
    "winter_segment",
]

NAN = math.nan

WINTER_SOURCE = (
    "D. A. Winter, Biomechanics and Motor Control of Human Movement, 4th ed., Wiley 2009, "
    "Table 4.1 (after Dempster 1955); as in demotu/BMC data/BSP_DempsterWinter.txt"
)
DE_LEVA_SOURCE = (
    "P. de Leva, Adjustments to Zatsiorsky-Seluyanov's segment inertia parameters, "
    "J. Biomech. 29(9):1223-1230, 1996, Table 4"
)


@dataclasses.dataclass(frozen=True)
class WinterSegment:
    """One row of Winter's Dempster table (fractions; see the module docstring).

    Attributes
    ----------
    name, definition
        Segment and its proximal–distal landmarks (e.g. ``"GTR-KJC"``).
    mass
        Segment mass / body mass.
    com_proximal, com_distal
        Distance of the COM from the proximal / distal end / segment length.
    rg_com, rg_proximal, rg_distal
        Radius of gyration about the COM / proximal / distal end / segment length (``nan`` where
        the source gives none).
    """

    name: str
    definition: str
    mass: float
    com_proximal: float
    com_distal: float
    rg_com: float
    rg_proximal: float
    rg_distal: float

    def inertia(self, body_mass: float, length: float) -> float:
        """Moment of inertia about the COM [kg·m²]: ``m·(ρ·L)²`` (body mass [kg], length [m])."""
        if math.isnan(self.rg_com):
            raise InputError(f"Winter/Dempster segment {self.name!r} has no radius of gyration")
        return self.mass * body_mass * (self.rg_com * length) ** 2


_W = WinterSegment
# Winter 2009 Table 4.1 (Dempster via Winter), every row of BSP_DempsterWinter.txt:
#   name, definition, mass, COM prox, COM dist, Rg COM, Rg prox, Rg dist
WINTER_DEMPSTER: Mapping[str, WinterSegment] = MappingProxyType(
    {
        s.name: s
        for s in (
            _W("Hand", "WJC-KNU2", 0.006, 0.506, 0.494, 0.297, 0.587, 0.577),
            _W("Forearm", "EJC-STYL", 0.016, 0.43, 0.57, 0.303, 0.526, 0.647),
            _W("Upper arm", "SJC-EJC", 0.028, 0.436, 0.564, 0.322, 0.542, 0.645),
            _W("Forearm hand", "EJC-STYL", 0.022, 0.682, 0.318, 0.468, 0.827, 0.565),
            _W("Total arm", "SJC-STYL", 0.05, 0.53, 0.47, 0.368, 0.645, 0.596),
            _W("Foot", "LMAL-MT2", 0.0145, 0.5, 0.5, 0.475, 0.69, 0.69),
            _W("Leg", "KJC-MMAL", 0.0465, 0.433, 0.567, 0.302, 0.528, 0.643),
            _W("Thigh", "GTR-KJC", 0.1, 0.433, 0.567, 0.323, 0.54, 0.653),
            _W("Head neck", "C7T1-RIB1EAR", 0.081, 1.0, 0.0, 0.495, 0.116, NAN),
            _W("Thorax", "C7T1-T12L1-DIAP", 0.216, 0.82, 0.18, NAN, NAN, NAN),
            _W("Abdomen", "T12L1-GTR", 0.139, 0.44, 0.56, NAN, NAN, NAN),
            _W("Pelvis", "L4L5-GTR", 0.142, 0.105, 0.895, NAN, NAN, NAN),
            _W("Trunk", "GTR-SJC", 0.497, 0.5, 0.5, NAN, NAN, NAN),
            _W("Trunk head neck", "GTR-SJC", 0.578, 0.66, 0.34, 0.503, 0.83, 0.607),
            _W("HAT", "GTR-SJC", 0.678, 0.626, 0.374, 0.496, 0.798, 0.621),
            _W("Foot leg", "KJC-MMAL", 0.061, 0.606, 0.394, 0.416, 0.735, 0.572),
            _W("Total leg", "GTR-MMAL", 0.161, 0.447, 0.553, 0.326, 0.56, 0.65),
            _W("Thorax abdomen", "C7T1-L4L5", 0.355, 0.63, 0.37, NAN, NAN, NAN),
            _W("Abdomen pelvis", "T12L1-GTR", 0.281, 0.27, 0.73, NAN, NAN, NAN),
        )
    }
)


def winter_segment(name: str) -> WinterSegment:
    """A row of :data:`WINTER_DEMPSTER` by name (case-insensitive)."""
    for k, v in WINTER_DEMPSTER.items():
        if k.lower() == name.lower():
            return v
    raise InputError(
        f"unknown Winter/Dempster segment {name!r}; known: {', '.join(WINTER_DEMPSTER)}"
    )


@dataclasses.dataclass(frozen=True)
class DeLevaSegment:
    """One row of de Leva (1996) Table 4 for one sex (fractions; see the module docstring).

    Attributes
    ----------
    name
        Segment.
    origin, other
        The landmarks the length runs between; the COM is measured from ``origin``
        (VERT vertex, MIDG mid-gonion, SUPR suprasternale, XYPH xiphoid, OMPH omphalion, MIDH
        mid-hip-joint-centres, SJC/EJC/WJC/HJC/KJC joint centres, MET3 3rd metacarpale,
        LMAL lateral malleolus, HEEL, TTIP tip of the longest toe).
    mass
        Segment mass / body mass.
    com
        COM distance from ``origin`` / segment length.
    r_sagittal, r_transverse, r_longitudinal
        Radii of gyration about the COM / segment length (sagittal, transverse and longitudinal
        axes, as the table's columns).
    length
        Mean segment length of the reference sample [m].
    """

    name: str
    origin: str
    other: str
    mass: float
    com: float
    r_sagittal: float
    r_transverse: float
    r_longitudinal: float
    length: float

    def inertia_sagittal(self, body_mass: float, length: float | None = None) -> float:
        """Moment of inertia about the sagittal axis through the COM [kg·m²]: ``m·(r·L)²``."""
        L = self.length if length is None else length
        return self.mass * body_mass * (self.r_sagittal * L) ** 2


_D = DeLevaSegment
# de Leva 1996 Table 4: mass %, CM %, radii % (sagittal, transverse, longitudinal), length [mm]
# written here as fractions and metres. Male:
DE_LEVA_1996_MALE: Mapping[str, DeLevaSegment] = MappingProxyType(
    {
        s.name: s
        for s in (
            _D("Head", "VERT", "MIDG", 0.0694, 0.5976, 0.362, 0.376, 0.312, 0.2033),
            _D("Trunk", "SUPR", "MIDH", 0.4346, 0.4486, 0.372, 0.347, 0.191, 0.5319),
            _D("Upper trunk", "SUPR", "XYPH", 0.1596, 0.2999, 0.716, 0.454, 0.659, 0.1707),
            _D("Middle trunk", "XYPH", "OMPH", 0.1633, 0.4502, 0.482, 0.383, 0.468, 0.2155),
            _D("Lower trunk", "OMPH", "MIDH", 0.1117, 0.6115, 0.615, 0.551, 0.587, 0.1457),
            _D("Upper arm", "SJC", "EJC", 0.0271, 0.5772, 0.285, 0.269, 0.158, 0.2817),
            _D("Forearm", "EJC", "WJC", 0.0162, 0.4574, 0.276, 0.265, 0.121, 0.2689),
            _D("Hand", "WJC", "MET3", 0.0061, 0.7900, 0.628, 0.513, 0.401, 0.0862),
            _D("Thigh", "HJC", "KJC", 0.1416, 0.4095, 0.329, 0.329, 0.149, 0.4222),
            _D("Shank", "KJC", "LMAL", 0.0433, 0.4459, 0.255, 0.249, 0.103, 0.4340),
            _D("Foot", "HEEL", "TTIP", 0.0137, 0.4415, 0.257, 0.245, 0.124, 0.2581),
        )
    }
)
# Female:
DE_LEVA_1996_FEMALE: Mapping[str, DeLevaSegment] = MappingProxyType(
    {
        s.name: s
        for s in (
            _D("Head", "VERT", "MIDG", 0.0668, 0.5894, 0.330, 0.359, 0.318, 0.2002),
            _D("Trunk", "SUPR", "MIDH", 0.4257, 0.4151, 0.357, 0.339, 0.171, 0.5293),
            _D("Upper trunk", "SUPR", "XYPH", 0.1545, 0.2077, 0.746, 0.502, 0.718, 0.1425),
            _D("Middle trunk", "XYPH", "OMPH", 0.1465, 0.4512, 0.433, 0.354, 0.415, 0.2053),
            _D("Lower trunk", "OMPH", "MIDH", 0.1247, 0.4920, 0.433, 0.402, 0.444, 0.1815),
            _D("Upper arm", "SJC", "EJC", 0.0255, 0.5754, 0.278, 0.260, 0.148, 0.2751),
            _D("Forearm", "EJC", "WJC", 0.0138, 0.4559, 0.261, 0.257, 0.094, 0.2643),
            _D("Hand", "WJC", "MET3", 0.0056, 0.7474, 0.531, 0.454, 0.335, 0.0780),
            _D("Thigh", "HJC", "KJC", 0.1478, 0.3612, 0.369, 0.364, 0.162, 0.3685),
            _D("Shank", "KJC", "LMAL", 0.0481, 0.4416, 0.271, 0.267, 0.093, 0.4323),
            _D("Foot", "HEEL", "TTIP", 0.0129, 0.4014, 0.299, 0.279, 0.139, 0.2283),
        )
    }
)


def de_leva(name: str, sex: str = "male") -> DeLevaSegment:
    """A row of de Leva (1996) Table 4 by segment name (case-insensitive) and sex."""
    s = sex.lower()
    if s in ("male", "m"):
        table = DE_LEVA_1996_MALE
    elif s in ("female", "f"):
        table = DE_LEVA_1996_FEMALE
    else:
        raise InputError(f"de_leva: sex must be 'male' or 'female', got {sex!r}")
    for k, v in table.items():
        if k.lower() == name.lower():
            return v
    raise InputError(f"unknown de Leva segment {name!r}; known: {', '.join(table)}")
