"""Muscle parameters read from an OpenSim model, with OpenSim 4.6's defaults.

One :class:`MuscleParameters` per muscle (frozen), parsed from the muscle's XML element by
:func:`muscle_parameters_from_element` for the classes ``Millard2012EquilibriumMuscle``,
``Thelen2003Muscle`` and ``DeGrooteFregly2016Muscle`` (OpenSim 4.x files, and the older 3.x
layout in which the pennation property was called ``pennation_angle``). Where the file gives no
value the OpenSim 4.6 default is used (the defaults of a default-constructed object, as listed in
``reference/opensim-4.6/curves/default_properties.json``). :func:`stack_parameters` stacks a list
of them into arrays for computations vectorised over (n_frames, n_muscles).

Defaults of the nested Millard curve objects follow OpenSim's deserialisation: a curve element
that is absent keeps the muscle's default curve; a curve element that is present is read into a
default-constructed curve object, so a property it omits takes that *class's* default (for
``ActiveForceLengthCurve.minimum_value`` the class default is 0.1, the muscle's is 0 — and the
damped Millard model sets it to 0 anyway, see :func:`millard_effective_curves`).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from musclesolve.errors import ModelError

__all__ = [
    "SUPPORTED_MUSCLE_CLASSES",
    "DeGrooteParameters",
    "MillardActiveForceLength",
    "MillardCurveParameters",
    "MillardFiberForceLength",
    "MillardForceVelocity",
    "MillardTendonForceLength",
    "MuscleParameterArrays",
    "MuscleParameters",
    "ThelenParameters",
    "millard_effective_curves",
    "muscle_parameters_from_element",
    "stack_parameters",
]

SUPPORTED_MUSCLE_CLASSES = (
    "Millard2012EquilibriumMuscle",
    "Thelen2003Muscle",
    "DeGrooteFregly2016Muscle",
)

#: Millard2012EquilibriumMuscle switches to the undamped model below this damping (OpenSim).
MIN_NONZERO_DAMPING_COEFFICIENT = 0.001


@dataclass(frozen=True)
class MillardActiveForceLength:
    """``ActiveForceLengthCurve`` properties (normalised fibre lengths, slope, minimum value)."""

    min_norm_active_fiber_length: float = 0.47 - 0.0259
    transition_norm_fiber_length: float = 0.73
    max_norm_active_fiber_length: float = 1.8123
    shallow_ascending_slope: float = 0.8616
    minimum_value: float = 0.1  # class default; the Millard muscle's own default curve has 0


@dataclass(frozen=True)
class MillardForceVelocity:
    """``ForceVelocityCurve`` properties (slopes in normalised units)."""

    concentric_slope_at_vmax: float = 0.0
    concentric_slope_near_vmax: float = 0.25
    isometric_slope: float = 5.0
    eccentric_slope_at_vmax: float = 0.0
    eccentric_slope_near_vmax: float = 0.15
    max_eccentric_velocity_force_multiplier: float = 1.4
    concentric_curviness: float = 0.6
    eccentric_curviness: float = 0.9


@dataclass(frozen=True)
class MillardFiberForceLength:
    """``FiberForceLengthCurve`` properties; the optional ones are None when not given."""

    strain_at_zero_force: float = 0.0
    strain_at_one_norm_force: float = 0.7
    stiffness_at_low_force: float | None = None
    stiffness_at_one_norm_force: float | None = None
    curviness: float | None = None


@dataclass(frozen=True)
class MillardTendonForceLength:
    """``TendonForceLengthCurve`` properties; the optional ones are None when not given."""

    strain_at_one_norm_force: float = 0.049
    stiffness_at_one_norm_force: float | None = None
    norm_force_at_toe_end: float | None = None
    curviness: float | None = None


@dataclass(frozen=True)
class MillardCurveParameters:
    """The four curves of a Millard2012EquilibriumMuscle."""

    active_force_length: MillardActiveForceLength = field(
        default_factory=lambda: MillardActiveForceLength(minimum_value=0.0)
    )
    force_velocity: MillardForceVelocity = field(default_factory=MillardForceVelocity)
    fiber_force_length: MillardFiberForceLength = field(default_factory=MillardFiberForceLength)
    tendon_force_length: MillardTendonForceLength = field(default_factory=MillardTendonForceLength)


@dataclass(frozen=True)
class ThelenParameters:
    """Thelen2003Muscle curve parameters (OpenSim property names)."""

    FmaxTendonStrain: float = 0.04
    FmaxMuscleStrain: float = 0.6
    KshapeActive: float = 0.45
    KshapePassive: float = 5.0
    Af: float = 0.25
    Flen: float = 1.4
    fv_linear_extrap_threshold: float = 0.95


@dataclass(frozen=True)
class DeGrooteParameters:
    """DeGrooteFregly2016Muscle curve parameters (OpenSim property names)."""

    active_force_width_scale: float = 1.0
    passive_fiber_strain_at_one_norm_force: float = 0.6
    tendon_strain_at_one_norm_force: float = 0.049
    ignore_passive_fiber_force: bool = False


@dataclass(frozen=True)
class MuscleParameters:
    """Parameters of one muscle.

    Attributes
    ----------
    name, class_name
        Muscle name and OpenSim class.
    max_isometric_force
        F0 [N].
    optimal_fiber_length
        l_opt [m].
    tendon_slack_length
        l_ts [m].
    pennation_angle_at_optimal
        α_opt [rad].
    max_contraction_velocity
        v_max [optimal fibre lengths per s].
    maximum_pennation_angle
        Clamp of the pennation angle [rad] (OpenSim default acos(0.1)).
    fiber_damping
        β, normalised damping of the fibre (Millard default 0.1, DeGroote 0, Thelen none → 0).
    ignore_tendon_compliance
        The file's ``ignore_tendon_compliance`` flag.
    minimum_activation
        Lower activation bound of the class (Millard and Thelen 0.01, DeGroote 0).
    millard, thelen, degroote
        Class-specific curve parameters (the one matching ``class_name`` is set).
    """

    name: str
    class_name: str
    max_isometric_force: float = 1000.0
    optimal_fiber_length: float = 0.1
    tendon_slack_length: float = 0.2
    pennation_angle_at_optimal: float = 0.0
    max_contraction_velocity: float = 10.0
    maximum_pennation_angle: float = math.acos(0.1)
    fiber_damping: float = 0.0
    ignore_tendon_compliance: bool = False
    minimum_activation: float = 0.01
    millard: MillardCurveParameters | None = None
    thelen: ThelenParameters | None = None
    degroote: DeGrooteParameters | None = None

    @property
    def parallelogram_height(self) -> float:
        """Constant fibre "thickness" h = l_opt·sin α_opt [m]."""
        return self.optimal_fiber_length * math.sin(self.pennation_angle_at_optimal)

    @property
    def minimum_fiber_length(self) -> float:
        """Shortest fibre length the model allows [m] (OpenSim's ``getMinimumFiberLength``).

        Pennation model: h / sin(α_max) (or 1 % of l_opt when α_max = 0). Millard additionally
        takes max with the shortest active length min_norm_active_fiber_length·l_opt and with
        SimTK::SignificantReal.
        """
        if self.maximum_pennation_angle > _SIGNIFICANT_REAL:
            lmin = self.parallelogram_height / math.sin(self.maximum_pennation_angle)
        else:
            lmin = 0.01 * self.optimal_fiber_length
        if self.class_name == "Millard2012EquilibriumMuscle" and self.millard is not None:
            fal = self.millard.active_force_length.min_norm_active_fiber_length
            lmin = max(_SIGNIFICANT_REAL, max(fal * self.optimal_fiber_length, lmin))
        return lmin


_SIGNIFICANT_REAL = float(np.finfo(float).eps ** (7.0 / 8.0))  # SimTK::SignificantReal


def millard_effective_curves(p: MuscleParameters) -> MillardCurveParameters:
    """The curve parameters a Millard2012EquilibriumMuscle actually uses after finalising.

    OpenSim's ``extendFinalizeFromProperties`` changes some curve properties
    (Millard2012EquilibriumMuscle.cpp): with fibre damping ≥ 0.001 or a rigid tendon (the damped
    model) the active force-length minimum value becomes 0 and both force-velocity slopes at
    v_max become 0; with an elastic tendon and no damping (the classic Hill model) the minimum
    value is raised to at least 0.1 and each slope at v_max to at least half the slope near v_max.
    """
    if p.millard is None:
        raise ValueError(f"muscle {p.name!r} has no Millard curve parameters")
    m = p.millard
    damped = p.fiber_damping >= MIN_NONZERO_DAMPING_COEFFICIENT
    fal, fv = m.active_force_length, m.force_velocity
    if not p.ignore_tendon_compliance and not damped:
        fal = replace(fal, minimum_value=max(fal.minimum_value, 0.1))
        fv = replace(
            fv,
            concentric_slope_at_vmax=max(
                fv.concentric_slope_at_vmax, 0.5 * fv.concentric_slope_near_vmax
            ),
            eccentric_slope_at_vmax=max(
                fv.eccentric_slope_at_vmax, 0.5 * fv.eccentric_slope_near_vmax
            ),
        )
    else:
        fal = replace(fal, minimum_value=0.0)
        fv = replace(fv, concentric_slope_at_vmax=0.0, eccentric_slope_at_vmax=0.0)
    return replace(m, active_force_length=fal, force_velocity=fv)


# --------------------------------------------------------------------------------------------
# XML parsing
# --------------------------------------------------------------------------------------------

#: OpenSim ≤ 2.3 names of muscle properties, renamed by ``Muscle::updateFromXMLNode`` in
#: documents of Version ≤ :data:`RENAMED_UNTIL` only (OpenSim/Simulation/Model/Muscle.cpp:94 in
#: opensim-core 0435b08); in a later document the old name is an unknown property, which
#: OpenSim ignores
_RENAMED = {"pennation_angle_at_optimal": ("pennation_angle",)}
RENAMED_UNTIL = 20301


def _where(element: ET.Element) -> str:
    return f"<{element.tag} name={element.get('name', '?')!r}>"


def _child(element: ET.Element, tag: str, renamed: bool = True) -> ET.Element | None:
    for name in (tag, *(_RENAMED.get(tag, ()) if renamed else ())):
        c = element.find(name)
        if c is not None:
            return c
    return None


def _float(
    element: ET.Element, tag: str, default: float, muscle: str, renamed: bool = True
) -> float:
    c = _child(element, tag, renamed)
    if c is None or c.text is None or not c.text.strip():
        return default
    text = c.text.strip()
    try:
        return float(text)
    except ValueError:
        raise ModelError(
            f"muscle {muscle!r}: property <{tag}> of {_where(element)} must be a number, "
            f"got {text!r}"
        ) from None


def _opt_float(element: ET.Element, tag: str, muscle: str) -> float | None:
    c = _child(element, tag)
    if c is None or c.text is None or not c.text.strip() or c.text.strip() == "()":
        return None
    text = c.text.strip().strip("()").strip()
    if not text:
        return None
    try:
        return float(text)
    except ValueError:
        raise ModelError(
            f"muscle {muscle!r}: property <{tag}> of {_where(element)} must be a number, "
            f"got {text!r}"
        ) from None


def _bool(element: ET.Element, tag: str, default: bool, muscle: str) -> bool:
    c = _child(element, tag)
    if c is None or c.text is None or not c.text.strip():
        return default
    text = c.text.strip().lower()
    if text in ("true", "1"):
        return True
    if text in ("false", "0"):
        return False
    raise ModelError(
        f"muscle {muscle!r}: property <{tag}> of {_where(element)} must be true or false, "
        f"got {c.text.strip()!r}"
    )


def _curve_element(muscle_el: ET.Element, tag: str) -> ET.Element | None:
    """The nested curve object, directly under the muscle (4.x) or one level deeper (3.x)."""
    el = muscle_el.find(tag)
    if el is not None:
        return el
    for child in muscle_el:
        inner = child.find(tag)
        if inner is not None:
            return inner
    return None


def _parse_millard(el: ET.Element, name: str) -> MillardCurveParameters:
    default = MillardCurveParameters()
    fal_el = _curve_element(el, "ActiveForceLengthCurve")
    if fal_el is None:
        fal = default.active_force_length
    else:
        d = MillardActiveForceLength()  # class defaults (minimum_value 0.1)
        fal = MillardActiveForceLength(
            min_norm_active_fiber_length=_float(
                fal_el, "min_norm_active_fiber_length", d.min_norm_active_fiber_length, name
            ),
            transition_norm_fiber_length=_float(
                fal_el, "transition_norm_fiber_length", d.transition_norm_fiber_length, name
            ),
            max_norm_active_fiber_length=_float(
                fal_el, "max_norm_active_fiber_length", d.max_norm_active_fiber_length, name
            ),
            shallow_ascending_slope=_float(
                fal_el, "shallow_ascending_slope", d.shallow_ascending_slope, name
            ),
            minimum_value=_float(fal_el, "minimum_value", d.minimum_value, name),
        )
    fv_el = _curve_element(el, "ForceVelocityCurve")
    dv = MillardForceVelocity()
    if fv_el is None:
        fv = dv
    else:
        fv = MillardForceVelocity(
            **{
                k: _float(fv_el, k, getattr(dv, k), name)
                for k in MillardForceVelocity.__dataclass_fields__
            }
        )
    fpe_el = _curve_element(el, "FiberForceLengthCurve")
    dp = MillardFiberForceLength()
    if fpe_el is None:
        fpe = dp
    else:
        fpe = MillardFiberForceLength(
            strain_at_zero_force=_float(
                fpe_el, "strain_at_zero_force", dp.strain_at_zero_force, name
            ),
            strain_at_one_norm_force=_float(
                fpe_el, "strain_at_one_norm_force", dp.strain_at_one_norm_force, name
            ),
            stiffness_at_low_force=_opt_float(fpe_el, "stiffness_at_low_force", name),
            stiffness_at_one_norm_force=_opt_float(fpe_el, "stiffness_at_one_norm_force", name),
            curviness=_opt_float(fpe_el, "curviness", name),
        )
    fse_el = _curve_element(el, "TendonForceLengthCurve")
    dt = MillardTendonForceLength()
    if fse_el is None:
        fse = dt
    else:
        fse = MillardTendonForceLength(
            strain_at_one_norm_force=_float(
                fse_el, "strain_at_one_norm_force", dt.strain_at_one_norm_force, name
            ),
            stiffness_at_one_norm_force=_opt_float(fse_el, "stiffness_at_one_norm_force", name),
            norm_force_at_toe_end=_opt_float(fse_el, "norm_force_at_toe_end", name),
            curviness=_opt_float(fse_el, "curviness", name),
        )
    for label, values in (
        (
            "FiberForceLengthCurve",
            (fpe.stiffness_at_low_force, fpe.stiffness_at_one_norm_force, fpe.curviness),
        ),
        (
            "TendonForceLengthCurve",
            (fse.stiffness_at_one_norm_force, fse.norm_force_at_toe_end, fse.curviness),
        ),
    ):
        n_set = sum(v is not None for v in values)
        if n_set not in (0, 3):
            raise ModelError(
                f"muscle {name!r}: the optional properties of its {label} (stiffnesses and "
                "curviness) must either all be set or all be empty (as OpenSim requires)"
            )
    return MillardCurveParameters(fal, fv, fpe, fse)


def muscle_parameters_from_element(
    element: ET.Element, *, document_version: int | None = None
) -> MuscleParameters:
    """Parse one muscle element of an .osim file.

    Parameters
    ----------
    element
        The muscle's XML element (tag = its OpenSim class, attribute ``name``).
    document_version
        The file's ``<OpenSimDocument Version>``: the OpenSim ≤ 2.3 name ``pennation_angle``
        is read (as ``pennation_angle_at_optimal``) only up to Version
        :data:`RENAMED_UNTIL`, as OpenSim does; None: in any document.

    Returns
    -------
    MuscleParameters
        With OpenSim 4.6 defaults for every property the element does not give.

    Raises
    ------
    ModelError
        For an unsupported muscle class (the message lists the supported ones) or a property
        that is not a number.
    """
    cls = element.tag
    name = element.get("name", "")
    legacy = document_version is None or document_version <= RENAMED_UNTIL
    if cls not in SUPPORTED_MUSCLE_CLASSES:
        raise ModelError(
            f"muscle {name!r} is a {cls}, which is not supported; supported muscle classes: "
            + ", ".join(SUPPORTED_MUSCLE_CLASSES)
        )
    common = {
        "max_isometric_force": _float(element, "max_isometric_force", 1000.0, name),
        "optimal_fiber_length": _float(element, "optimal_fiber_length", 0.1, name),
        "tendon_slack_length": _float(element, "tendon_slack_length", 0.2, name),
        "pennation_angle_at_optimal": _float(
            element, "pennation_angle_at_optimal", 0.0, name, renamed=legacy
        ),
        "max_contraction_velocity": _float(element, "max_contraction_velocity", 10.0, name),
        "ignore_tendon_compliance": _bool(element, "ignore_tendon_compliance", False, name),
    }
    if cls == "Millard2012EquilibriumMuscle":
        return MuscleParameters(
            name=name,
            class_name=cls,
            maximum_pennation_angle=_float(
                element, "maximum_pennation_angle", math.acos(0.1), name
            ),
            fiber_damping=_float(element, "fiber_damping", 0.1, name),
            minimum_activation=_float(element, "minimum_activation", 0.01, name),
            millard=_parse_millard(element, name),
            **common,  # type: ignore[arg-type]
        )
    if cls == "Thelen2003Muscle":
        d = ThelenParameters()
        th = ThelenParameters(
            **{
                k: _float(element, k, getattr(d, k), name)
                for k in ThelenParameters.__dataclass_fields__
            }
        )
        return MuscleParameters(
            name=name,
            class_name=cls,
            maximum_pennation_angle=_float(
                element, "maximum_pennation_angle", math.acos(0.1), name
            ),
            fiber_damping=0.0,
            minimum_activation=_float(element, "minimum_activation", 0.01, name),
            thelen=th,
            **common,  # type: ignore[arg-type]
        )
    dg = DeGrooteParameters(
        active_force_width_scale=_float(element, "active_force_width_scale", 1.0, name),
        passive_fiber_strain_at_one_norm_force=_float(
            element, "passive_fiber_strain_at_one_norm_force", 0.6, name
        ),
        tendon_strain_at_one_norm_force=_float(
            element, "tendon_strain_at_one_norm_force", 0.049, name
        ),
        ignore_passive_fiber_force=_bool(element, "ignore_passive_fiber_force", False, name),
    )
    # DeGrooteFregly2016Muscle has no pennation clamp property; OpenSim limits nothing but the
    # equations are singular at 90°, so the same acos(0.1) clamp as the other classes is used.
    return MuscleParameters(
        name=name,
        class_name=cls,
        fiber_damping=_float(element, "fiber_damping", 0.0, name),
        minimum_activation=0.0,
        degroote=dg,
        **common,  # type: ignore[arg-type]
    )


# --------------------------------------------------------------------------------------------
# Stacking
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MuscleParameterArrays:
    """The common parameters of n muscles as read-only arrays of shape (n_muscles,).

    Broadcast against (n_frames, n_muscles) arrays. ``params`` keeps the per-muscle objects
    (for the class-specific curves), ``names`` the muscle names in column order.
    """

    names: tuple[str, ...]
    class_names: tuple[str, ...]
    params: tuple[MuscleParameters, ...]
    max_isometric_force: NDArray[np.float64]
    optimal_fiber_length: NDArray[np.float64]
    tendon_slack_length: NDArray[np.float64]
    pennation_angle_at_optimal: NDArray[np.float64]
    max_contraction_velocity: NDArray[np.float64]
    maximum_pennation_angle: NDArray[np.float64]
    fiber_damping: NDArray[np.float64]
    minimum_fiber_length: NDArray[np.float64]
    parallelogram_height: NDArray[np.float64]

    @property
    def n_muscles(self) -> int:
        """Number of muscles."""
        return len(self.names)


def stack_parameters(params: Sequence[MuscleParameters]) -> MuscleParameterArrays:
    """Stack muscle parameters into arrays of shape (n_muscles,), in the given order."""
    ps = tuple(params)

    def arr(values: Sequence[float]) -> NDArray[np.float64]:
        a = np.array(values, dtype=float)
        a.setflags(write=False)
        return a

    return MuscleParameterArrays(
        names=tuple(p.name for p in ps),
        class_names=tuple(p.class_name for p in ps),
        params=ps,
        max_isometric_force=arr([p.max_isometric_force for p in ps]),
        optimal_fiber_length=arr([p.optimal_fiber_length for p in ps]),
        tendon_slack_length=arr([p.tendon_slack_length for p in ps]),
        pennation_angle_at_optimal=arr([p.pennation_angle_at_optimal for p in ps]),
        max_contraction_velocity=arr([p.max_contraction_velocity for p in ps]),
        maximum_pennation_angle=arr([p.maximum_pennation_angle for p in ps]),
        fiber_damping=arr([p.fiber_damping for p in ps]),
        minimum_fiber_length=arr([p.minimum_fiber_length for p in ps]),
        parallelogram_height=arr([p.parallelogram_height for p in ps]),
    )
