"""Gait events: foot strike and toe off of each foot, and the % of gait cycle.

Detected from the vertical ground reaction under each foot: a foot is in contact while its
vertical force exceeds a threshold (default :data:`DEFAULT_THRESHOLD_N` = 20 N, a common
force-plate contact threshold, e.g. Zeni, Richards & Higginson 2008, Gait Posture 27:710, and
the 20 N of OpenSim's gait examples); a **foot strike** is the time the force rises through the
threshold, a **toe off** the time it falls through it, both linearly interpolated between the two
samples around the crossing:

    t* = t_k + (F_thr − F_k) / (F_{k+1} − F_k) · (t_{k+1} − t_k).

Contact or swing phases shorter than ``min_phase_s`` (default 0.05 s, far shorter than any
stance or swing phase of walking or running) are treated as noise and removed, with the two
crossings that bound them. A crossing at the very first sample is not an event (the data start
inside a phase).

**% of gait cycle.** The reference cycle is the first pair of successive foot strikes of one foot
(the foot whose first strike comes first, right on a tie); time t maps to

    p(t) = 100 · (t − t_FS1) / (t_FS2 − t_FS1)   [%],

extended linearly outside [t_FS1, t_FS2]. Events may also be given (a setup's ``[events]``
table); then nothing is detected.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from musclesolve.errors import InputError

if TYPE_CHECKING:
    from musclesolve.table import Table

__all__ = [
    "DEFAULT_THRESHOLD_N",
    "SIDES",
    "GaitEvents",
    "detect_gait_events",
    "events_from_loads",
    "events_from_table",
    "side_of",
]

FloatArray = npt.NDArray[np.float64]

#: Vertical-force threshold of contact [N].
DEFAULT_THRESHOLD_N = 20.0
SIDES = ("right", "left")
_EVENT_KEYS = {f"{s}_{e}": (s, e) for s in SIDES for e in ("foot_strike", "toe_off")}


def side_of(name: str) -> str | None:
    """ "right", "left" or None from a name (``calcn_r``, ``hip_flexion_l``, ``right``, ``l_foot``
    …)."""
    n = name.lower()
    if n in ("right", "r") or n.endswith(("_r", "_right")) or n.startswith(("r_", "right_")):
        return "right"
    if n in ("left", "l") or n.endswith(("_l", "_left")) or n.startswith(("l_", "left_")):
        return "left"
    return None


@dataclasses.dataclass(frozen=True)
class GaitEvents:
    """Foot strikes and toe offs per foot [s].

    Attributes
    ----------
    foot_strikes, toe_offs
        side ("right", "left") → sorted event times [s].
    threshold_N
        The contact threshold used [N]; None when the events were given.
    source
        How the events were found (for the report).
    """

    foot_strikes: Mapping[str, tuple[float, ...]]
    toe_offs: Mapping[str, tuple[float, ...]]
    threshold_N: float | None = DEFAULT_THRESHOLD_N
    source: str = ""

    @property
    def cycle(self) -> tuple[str, float, float] | None:
        """(side, t_FS1, t_FS2) of the reference cycle (module docstring), or None."""
        best: tuple[str, float, float] | None = None
        for side in SIDES:
            fs = self.foot_strikes.get(side, ())
            if len(fs) >= 2 and (best is None or fs[0] < best[1]):
                best = (side, fs[0], fs[1])
        return best

    def percent(self, time: npt.ArrayLike) -> FloatArray:
        """% of the reference gait cycle at ``time`` [s] (module docstring).

        Raises
        ------
        InputError
            No foot has two foot strikes.
        """
        c = self.cycle
        if c is None:
            raise InputError("no complete gait cycle: no foot has two foot strikes")
        _, t0, t1 = c
        return 100.0 * (np.asarray(time, dtype=np.float64) - t0) / (t1 - t0)

    def within(self, t0: float, t1: float) -> GaitEvents:
        """The events with t0 ≤ t ≤ t1 [s]."""

        def keep(d: Mapping[str, tuple[float, ...]]) -> dict[str, tuple[float, ...]]:
            return {s: tuple(t for t in ts if t0 <= t <= t1) for s, ts in d.items()}

        return dataclasses.replace(
            self, foot_strikes=keep(self.foot_strikes), toe_offs=keep(self.toe_offs)
        )

    def events(self) -> list[tuple[str, str, float]]:
        """Every event as (side, "foot_strike" | "toe_off", time [s]), sorted by time."""
        out = [(s, "foot_strike", t) for s, ts in self.foot_strikes.items() for t in ts]
        out += [(s, "toe_off", t) for s, ts in self.toe_offs.items() for t in ts]
        return sorted(out, key=lambda e: e[2])

    def to_table(self) -> Table:
        """One row per event (index 0 … n-1): side, event, time_s, percent_cycle (NaN without
        a cycle)."""
        from musclesolve.table import Table

        ev = self.events()
        t = np.array([e[2] for e in ev], dtype=np.float64)
        pct = self.percent(t) if self.cycle is not None else np.full(t.size, np.nan)
        return Table.from_columns(
            np.arange(len(ev)),
            None,
            {
                "side": np.array([e[0] for e in ev], dtype=object),
                "event": np.array([e[1] for e in ev], dtype=object),
                "time_s": t,
                "percent_cycle": pct,
            },
        )

    def to_dataframe(self) -> Any:
        """:meth:`to_table` as a :class:`pandas.DataFrame`."""
        return self.to_table().to_pandas()


def _crossings(t: FloatArray, f: FloatArray, thr: float, min_phase_s: float):
    on = f > thr
    k = np.flatnonzero(on[1:] != on[:-1])  # a crossing between samples k and k + 1
    tc = t[k] + (thr - f[k]) / (f[k + 1] - f[k]) * (t[k + 1] - t[k])
    rising = on[k + 1]
    # drop phases shorter than min_phase_s (pairs of crossings), repeatedly from the shortest
    keep = list(zip(tc.tolist(), rising.tolist(), strict=True))
    while len(keep) >= 2:
        gaps = np.diff([c[0] for c in keep])
        i = int(np.argmin(gaps))
        if gaps[i] >= min_phase_s:
            break
        del keep[i : i + 2]
    strikes = tuple(float(c[0]) for c in keep if c[1])
    offs = tuple(float(c[0]) for c in keep if not c[1])
    return strikes, offs


def detect_gait_events(
    time: npt.ArrayLike,
    vertical_force: Mapping[str, npt.ArrayLike],
    *,
    threshold_N: float = DEFAULT_THRESHOLD_N,
    min_phase_s: float = 0.05,
    source: str = "",
) -> GaitEvents:
    """Foot strikes and toe offs from the vertical ground reaction of each foot.

    Parameters
    ----------
    time
        (n_samples,) [s], increasing.
    vertical_force
        side → (n_samples,) vertical ground reaction on that foot [N] (upwards positive).
    threshold_N
        Contact threshold [N] (> 0).
    min_phase_s
        Shortest contact or swing phase kept [s].

    Returns
    -------
    GaitEvents
    """
    t = np.asarray(time, dtype=np.float64).reshape(-1)
    if threshold_N <= 0 or not np.isfinite(threshold_N):
        raise InputError(f"gait events: the contact threshold must be > 0 N, got {threshold_N}")
    if t.size < 2 or np.any(np.diff(t) <= 0):
        raise InputError("gait events: the ground-reaction time stamps must increase")
    fs: dict[str, tuple[float, ...]] = {}
    to: dict[str, tuple[float, ...]] = {}
    for side, f in vertical_force.items():
        y = np.asarray(f, dtype=np.float64).reshape(-1)
        if y.shape != t.shape:
            raise InputError(f"gait events: {side} force has {y.size} samples, time {t.size}")
        if not np.all(np.isfinite(y)):
            k = int(np.flatnonzero(~np.isfinite(y))[0])
            raise InputError(f"gait events: {side} vertical force is not finite at t = {t[k]} s")
        fs[side], to[side] = _crossings(t, y, float(threshold_N), float(min_phase_s))
    desc = source or f"vertical ground reaction crossing {threshold_N:g} N"
    return GaitEvents(fs, to, float(threshold_N), desc)


def events_from_loads(
    loads: Any, *, up: Sequence[float] = (0.0, 1.0, 0.0), threshold_N: float = DEFAULT_THRESHOLD_N
) -> GaitEvents | None:
    """Gait events from an :class:`~musclesolve.io.external_loads.ExternalLoads` (its data at
    their own sampling rate): each ExternalForce applied to a right or left body (by name,
    :func:`side_of`, or by the force's own name) and expressed in ground is a foot; its vertical
    component is the force along ``up`` (the opposite of gravity). None when no foot is found.
    """
    from musclesolve.io.external_loads import identifier_columns

    data = getattr(loads, "data", None)
    if data is None:
        return None
    u = np.asarray(up, dtype=np.float64)
    u = u / np.linalg.norm(u)
    forces: dict[str, FloatArray] = {}
    for spec in loads.forces:
        if not spec.applies or not spec.force_identifier:
            continue
        if spec.force_expressed_in_body != "ground":
            continue
        side = side_of(spec.applied_to_body) or side_of(spec.name)
        if side is None:
            continue
        cols = identifier_columns(data, spec.force_identifier, what=f"ExternalForce {spec.name!r} ")
        f = np.asarray(data.columns(list(cols))) @ u
        forces[side] = forces[side] + f if side in forces else f
    if not forces:
        return None
    where = f" ({data.path.name})" if getattr(data, "path", None) else ""
    return detect_gait_events(
        data.time,
        forces,
        threshold_N=threshold_N,
        source=f"vertical ground reaction crossing {threshold_N:g} N{where}",
    )


def events_from_table(table: Mapping[str, Any], where: str = "setup") -> GaitEvents:
    """Events given in a setup's ``[events]`` table: ``right_foot_strike = [0.62, 1.85]``,
    ``right_toe_off``, ``left_foot_strike``, ``left_toe_off`` (times [s]).

    Raises
    ------
    InputError
        An unknown key or a value that is not a list of numbers.
    """
    fs: dict[str, tuple[float, ...]] = {}
    to: dict[str, tuple[float, ...]] = {}
    for key, value in table.items():
        if key not in _EVENT_KEYS:
            known = ", ".join(sorted(_EVENT_KEYS))
            raise InputError(f"{where}: unknown key {key!r} in [events]; known: {known}")
        vals = value if isinstance(value, list | tuple) else [value]
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
            raise InputError(f"{where}: [events] {key} must be a list of times in s, got {value!r}")
        side, kind = _EVENT_KEYS[key]
        (fs if kind == "foot_strike" else to)[side] = tuple(sorted(float(v) for v in vals))
    return GaitEvents(fs, to, None, f"given in {where}")
