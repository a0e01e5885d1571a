"""Safety and efficiency metrics on arrays, whatever engine produced them.

Exposure (paper Sec. IV-B and the authors' code): at each step vehicle i is exposed to
dv_self = max_{j in S_i} m_j/(m_i+m_j) max(0, v_i - v_j) and
dv_other = max_{j in S_i} m_i/(m_i+m_j) max(0, v_i - v_j). The risk of a vehicle is the time
integral of max(0, dv - threshold) over its stay on the controlled road (m/s * s), where a
step counts only if dv exceeds the threshold by more than [`THRESHOLD_TOLERANCE`][momentum_highway.metrics.THRESHOLD_TOLERANCE]
([`exceeds`][momentum_highway.metrics.exceeds], the one comparison with a threshold used everywhere).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from momentum_highway._validation import as_finite, as_nonnegative, as_positive, as_scalar
from momentum_highway.controllers.pairs import worst_exposure
from momentum_highway.controllers.speed import (
    check_vehicle_arrays,
    neutralise_padding,
    pair_rows,
    set_rows,
)


def exposure(
    position: ArrayLike,
    road: ArrayLike,
    speed: ArrayLike,
    mass: ArrayLike,
    radius: float = 300.0,
    valid: ArrayLike | None = None,
    in_set: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Worst (dv_self, dv_other) in m/s of every vehicle over its set S_i (0 when S_i is empty).

    ``in_set``: the sets S_i if already computed (``ahead_set`` of the same arrays), so an
    engine that also runs speed control on them forms them once.
    """
    check_vehicle_arrays(position, road, speed, mass, valid, in_set)
    position, speed, mass = neutralise_padding(valid, position, speed, mass)
    position = as_finite("position", position)
    speed = as_finite("speed", speed)
    mass = as_positive("mass", mass)
    radius = as_scalar("radius", radius, as_positive)
    rows = pair_rows(position, road, speed, mass, valid)
    sets, has_set = set_rows(in_set, speed.shape[-1])
    dv_self, dv_other = worst_exposure(rows.position, rows.road, rows.speed, rows.mass,
                                       rows.valid, float(radius), sets, has_set)
    return dv_self.reshape(speed.shape), dv_other.reshape(speed.shape)


THRESHOLD_TOLERANCE: float = 1e-3
"""m/s. How far above a threshold (dv_self_max, dv_other_max) an exposure must lie to exceed it;
within it either way a vehicle is *at the cap*. Why 1 mm/s (0.0036 km/h):  * it is half a unit
of the last digit the thresholds are stated in or less (23.19 and 30.86 km/h, to 0.01 km/h: an
excess below 0.005 km/h = 1.4 mm/s is not resolved by the threshold itself); * it is 11 orders
of magnitude above the round-off of ``v*`` = v_j + r_ij followed by dv = m_j / (m_i + m_j) (``v*`` -
v_j): at most 3.6e-15 m/s over every pair of the fleets' masses, leader speeds 0-36 m/s and four
threshold pairs; * it covers the settling of a vehicle onto ``v*``: highway-env's IDM approaches its
target speed only exponentially (time constant 1.96 s for the overtake's car), so a strict ``>``
counts a car held at ``v*`` as over its cap for as long as it is held (21.5 of the 38.7 s the
headline overtake scene reported, with excesses from 1 mm/s down to 2e-8 m/s); * it is far below
any excess that matters: the smallest one a test requires to count, 0.1 km/h, is 28 times
larger, and the headline scene's real excess peaks at 10.8 m/s."""


def exceeds(dv: ArrayLike, threshold: ArrayLike) -> np.ndarray:
    """Where ``dv`` exceeds ``threshold`` (m/s) by more than [`THRESHOLD_TOLERANCE`][momentum_highway.metrics.THRESHOLD_TOLERANCE].

    The one comparison of an exposure with its threshold, for every summary, plot, overlay,
    risk integral and report, so that they agree on what "over" means.
    """
    return np.asarray(dv, dtype=float) > np.asarray(threshold, dtype=float) + THRESHOLD_TOLERANCE


def at_cap(dv: ArrayLike, threshold: ArrayLike) -> np.ndarray:
    """Where ``dv`` is within [`THRESHOLD_TOLERANCE`][momentum_highway.metrics.THRESHOLD_TOLERANCE] of ``threshold`` (held at the cap)."""
    dv = np.asarray(dv, dtype=float)
    return np.abs(dv - np.asarray(threshold, dtype=float)) <= THRESHOLD_TOLERANCE


def threshold_status(dv: float, threshold: float) -> str:
    """``"over"``, ``"at cap"`` or ``"below"``: one value against its threshold (m/s)."""
    if exceeds(dv, threshold):
        return "over"
    return "at cap" if at_cap(dv, threshold) else "below"


def threshold_times(dv: ArrayLike, threshold: float, dt: float) -> tuple[float, float]:
    """Seconds a trace sampled every ``dt`` s spends over ``threshold`` and at its cap."""
    return (float(np.sum(exceeds(dv, threshold)) * dt),
            float(np.sum(at_cap(dv, threshold)) * dt))


def exceedance(dv: ArrayLike, threshold: float, dt: float) -> np.ndarray:
    """One step's contribution to the risk integral (m/s * s): (dv - threshold) * dt where
    [`exceeds`][momentum_highway.metrics.exceeds] holds, else 0.

    The integral counts exactly the samples reported over the threshold, from the threshold
    itself (a real excess is not shortened by the tolerance), so a vehicle reported at its
    cap accrues no risk; each sample left out is at most ``THRESHOLD_TOLERANCE * dt``.
    """
    dv = np.asarray(dv, dtype=float)
    dt = as_scalar("dt", dt, as_nonnegative)
    return np.where(exceeds(dv, threshold), dv - threshold, 0.0) * dt


@dataclass
class VehicleRecord:
    """What one vehicle of a gate study did: its class, route, times and risks.

    Parameters
    ----------
    kind : str
        The vehicle kind's name.
    mass : float
        Mass, kg.
    momentum_class : int
        0 for class I, 1 for class II, ...
    route : str
        The road it took (``main`` or ``alt``).
    t_enter, t_exit : float or None
        When it entered and left the restricted road, s (None: it did not).
    risk_self, risk_other : float
        Time integral of the speed change over its threshold, to self and to the other, m/s * s.
    max_dv_self, max_dv_other : float
        The largest speed change to self and to the other, m/s.
    crashed : bool
        Whether it crashed.
    """
    kind: str
    mass: float
    momentum_class: int
    route: str
    t_enter: float | None = None
    t_exit: float | None = None
    risk_self: float = 0.0
    risk_other: float = 0.0
    max_dv_self: float = 0.0
    max_dv_other: float = 0.0
    crashed: bool = False

    @property
    def travel_time(self) -> float | None:
        if self.t_enter is None or self.t_exit is None:
            return None
        return self.t_exit - self.t_enter


@dataclass
class ExposureTracker:
    """Accumulates per-vehicle risk and travel time on the controlled road, step by step."""

    dv_self_max: float
    dv_other_max: float
    records: dict[int, VehicleRecord] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.dv_self_max = as_scalar("dv_self_max", self.dv_self_max, as_positive)
        self.dv_other_max = as_scalar("dv_other_max", self.dv_other_max, as_positive)

    def register(self, vid: int, kind: str, mass: float, momentum_class: int, route: str) -> None:
        self.records[vid] = VehicleRecord(kind, float(mass), int(momentum_class), route)

    def update(
        self,
        t: float,
        dt: float,
        ids: ArrayLike,
        on_road: ArrayLike,
        dv_self: ArrayLike,
        dv_other: ArrayLike,
    ) -> tuple[float, float]:
        """Add one step of exposure for the vehicles ``ids`` (those with ``on_road`` True count).

        Returns this step's risk (self, other) summed over the vehicles that counted.
        """
        risk_s = exceedance(dv_self, self.dv_self_max, dt)
        risk_o = exceedance(dv_other, self.dv_other_max, dt)
        step_self = step_other = 0.0
        for vid, on, rs, ro, ds, do in zip(
            np.asarray(ids).tolist(), np.asarray(on_road).tolist(), risk_s.tolist(),
            risk_o.tolist(), np.asarray(dv_self).tolist(), np.asarray(dv_other).tolist(),
            strict=True,
        ):
            rec = self.records.get(vid)
            if rec is None:
                raise ValueError(f"ids: vehicle {vid} was never registered (register it first)")
            if not on or rec.t_exit is not None:
                continue
            if rec.t_enter is None:
                rec.t_enter = t
            rec.risk_self += rs
            rec.risk_other += ro
            step_self += rs
            step_other += ro
            rec.max_dv_self = max(rec.max_dv_self, ds)
            rec.max_dv_other = max(rec.max_dv_other, do)
        return step_self, step_other

    def leave(self, vid: int, t: float) -> None:
        rec = self.records[vid]
        if rec.t_enter is not None and rec.t_exit is None:
            rec.t_exit = t

    def summary(self) -> dict:
        """Means over vehicles that drove on the controlled road (paper Figs. 13-14 and 16-17)."""
        on = [r for r in self.records.values() if r.t_enter is not None]
        done = [r for r in on if r.travel_time is not None]
        return {
            "vehicles_on_road": len(on),
            "risk_self": float(np.mean([r.risk_self for r in on])) if on else 0.0,
            "risk_other": float(np.mean([r.risk_other for r in on])) if on else 0.0,
            "travel_time_s": float(np.mean([r.travel_time for r in done])) if done else float("nan"),
        }
