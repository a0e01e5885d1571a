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
from momentum_highway.controllers.pairs import pair_pass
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

    ``in_set``: the sets S_i if already computed
    ([`ahead_set`][momentum_highway.controllers.speed.ahead_set] of the same arrays), so an
    engine that also runs speed control on them forms them once. For j in S_i,
    dv_self = m_j / (m_i + m_j) max(0, v_i - v_j) and dv_other = m_i / (m_i + m_j)
    max(0, v_i - v_j); each is maximised over S_i on its own.

    Parameters
    ----------
    position : array_like
        Longitudinal positions along the road, m, shape (..., n).
    road : array_like
        Road codes (numbers or names, not NaN), the same shape: S_i never spans two roads.
    speed : array_like
        Speeds, m/s, the same shape.
    mass : array_like
        True masses, kg (> 0), the same shape.
    radius : float, default 300.0
        How far ahead S_i reaches, m (> 0; used only without ``in_set``, but checked).
    valid : array_like of bool, optional
        The real vehicles (False: padding, whatever it holds), the same shape; None: all.
    in_set : numpy.ndarray of bool, optional
        The sets S_i, shape (..., n, n); None: formed here from the arrays and ``radius``.

    Returns
    -------
    dv_self, dv_other : numpy.ndarray
        The worst speed change to self and to the other, m/s, each of the shape of
        ``speed``; 0 for an empty S_i (a padded entry's, unless ``in_set`` gives it one).

    Raises
    ------
    ValueError
        For arrays of mismatched shapes (see
        [`check_vehicle_arrays`][momentum_highway.controllers.speed.check_vehicle_arrays]),
        on a valid entry a position or speed that is not finite or a mass that is not finite
        and > 0, or a ``radius`` that is not one finite number > 0.
    """
    check_vehicle_arrays(position, road, speed, mass, valid, in_set)
    position, speed, mass = neutralise_padding(valid, position, speed, mass)
    position = as_finite("position", position)
    speed = as_finite("speed", speed)
    mass = as_positive("mass", mass)
    radius = as_scalar("radius", radius, as_positive)
    rows = pair_rows(position, road, speed, mass, valid)
    sets, has_set = set_rows(in_set, speed.shape[-1])
    # (v* is not asked for: its bounds and thresholds are placeholders)
    _, dv_self, dv_other = pair_pass(rows.position, rows.road, rows.speed, rows.mass,
                                     rows.mass, rows.valid, rows.speed, rows.speed,
                                     float(radius), 1.0, 1.0, sets, has_set, False, True)
    return dv_self.reshape(speed.shape), dv_other.reshape(speed.shape)


THRESHOLD_TOLERANCE: float = 1e-3
"""m/s. How far above a threshold (dv_self_max, dv_other_max) an exposure must lie to exceed it;
within it either way a vehicle is *at the cap*. Why 1 mm/s (0.0036 km/h):

* it is half a unit of the last digit the thresholds are stated in or less (23.19 and
  30.86 km/h, to 0.01 km/h: an excess below 0.005 km/h = 1.4 mm/s is not resolved by the
  threshold itself);
* it is 11 orders of magnitude above the round-off of ``v*`` = v_j + r_ij followed by
  dv = m_j / (m_i + m_j) (``v*`` - v_j): at most 3.6e-15 m/s over every pair of the fleets'
  masses, leader speeds 0-36 m/s and four threshold pairs;
* it covers the settling of a vehicle onto ``v*``: highway-env's IDM approaches its target
  speed only exponentially (time constant 1.96 s for the overtake's car), so a strict ``>``
  counts a car held at ``v*`` as over its cap for as long as it is held (21.5 of the 38.7 s
  the headline overtake scene reported, with excesses from 1 mm/s down to 2e-8 m/s);
* it is far below any excess that matters: the smallest one a test requires to count,
  0.1 km/h, is 28 times larger, and the headline scene's real excess peaks at 10.8 m/s."""


def exceeds(dv: ArrayLike, threshold: ArrayLike) -> np.ndarray:
    """Where ``dv`` exceeds ``threshold`` (m/s) by more than [`THRESHOLD_TOLERANCE`][momentum_highway.metrics.THRESHOLD_TOLERANCE].

    The one comparison of an exposure with its threshold, for every summary, plot, overlay,
    risk integral and report, so that they agree on what "over" means.

    Parameters
    ----------
    dv : float or array_like
        Speed changes (exposures), m/s.
    threshold : float or array_like
        Their thresholds, m/s; broadcast with ``dv``.

    Returns
    -------
    numpy.ndarray of bool
        ``dv > threshold + THRESHOLD_TOLERANCE``, elementwise (a 0-d array for scalars).
    """
    return np.asarray(dv, dtype=float) > np.asarray(threshold, dtype=float) + THRESHOLD_TOLERANCE


def at_cap(dv: ArrayLike, threshold: ArrayLike) -> np.ndarray:
    """Where ``dv`` is within [`THRESHOLD_TOLERANCE`][momentum_highway.metrics.THRESHOLD_TOLERANCE] of ``threshold`` (held at the cap).

    Parameters
    ----------
    dv : float or array_like
        Speed changes (exposures), m/s.
    threshold : float or array_like
        Their thresholds, m/s; broadcast with ``dv``.

    Returns
    -------
    numpy.ndarray of bool
        ``|dv - threshold| <= THRESHOLD_TOLERANCE``, elementwise (a 0-d array for scalars).
    """
    dv = np.asarray(dv, dtype=float)
    return np.abs(dv - np.asarray(threshold, dtype=float)) <= THRESHOLD_TOLERANCE


def threshold_status(dv: float, threshold: float) -> str:
    """``"over"``, ``"at cap"`` or ``"below"``: one value against its threshold (m/s).

    Parameters
    ----------
    dv : float
        One speed change (exposure), m/s.
    threshold : float
        Its threshold, m/s.

    Returns
    -------
    str
        ``"over"`` where [`exceeds`][momentum_highway.metrics.exceeds] holds, else
        ``"at cap"`` where [`at_cap`][momentum_highway.metrics.at_cap] holds, else
        ``"below"``.
    """
    if exceeds(dv, threshold):
        return "over"
    return "at cap" if at_cap(dv, threshold) else "below"


def threshold_times(dv: ArrayLike, threshold: float, dt: float) -> tuple[float, float]:
    """Seconds a trace sampled every ``dt`` s spends over ``threshold`` and at its cap.

    Parameters
    ----------
    dv : array_like
        The trace of one speed change (exposure), m/s, one sample per step.
    threshold : float
        Its threshold, m/s.
    dt : float
        The time between samples, s.

    Returns
    -------
    over, at_cap : float
        The number of samples over the threshold
        ([`exceeds`][momentum_highway.metrics.exceeds]) and at its cap
        ([`at_cap`][momentum_highway.metrics.at_cap]), each times ``dt``, s.
    """
    return (float(np.sum(exceeds(dv, threshold)) * dt),
            float(np.sum(at_cap(dv, threshold)) * dt))


def exceedance(dv: ArrayLike, threshold: float, dt: float) -> np.ndarray:
    """One step's contribution to the risk integral (m/s * s): (dv - threshold) * dt where
    [`exceeds`][momentum_highway.metrics.exceeds] holds, else 0.

    The integral counts exactly the samples reported over the threshold, from the threshold
    itself (a real excess is not shortened by the tolerance), so a vehicle reported at its
    cap accrues no risk; each sample left out is at most ``THRESHOLD_TOLERANCE * dt``.

    Parameters
    ----------
    dv : array_like
        Speed changes (exposures) of one step, m/s.
    threshold : float
        Their threshold, m/s.
    dt : float
        The step's length, s (finite, >= 0).

    Returns
    -------
    numpy.ndarray
        The contribution of each entry of ``dv``, m/s * s (the shape of ``dv``).

    Raises
    ------
    ValueError
        For a ``dt`` that is not one finite number >= 0.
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
        """``t_exit - t_enter``, s; None unless the vehicle both entered and left."""
        if self.t_enter is None or self.t_exit is None:
            return None
        return self.t_exit - self.t_enter


@dataclass
class ExposureTracker:
    """Accumulates per-vehicle risk and travel time on the controlled road, step by step.

    Each vehicle is registered once
    ([`register`][momentum_highway.metrics.ExposureTracker.register]), then
    [`update`][momentum_highway.metrics.ExposureTracker.update] adds each step's exposure
    and [`leave`][momentum_highway.metrics.ExposureTracker.leave] closes its stay;
    [`summary`][momentum_highway.metrics.ExposureTracker.summary] gives the means.

    Parameters
    ----------
    dv_self_max : float
        The threshold on the speed change to self, m/s (> 0).
    dv_other_max : float
        The threshold on the speed change to the other, m/s (> 0).
    records : dict of int to VehicleRecord, optional
        The [`VehicleRecord`][momentum_highway.metrics.VehicleRecord] of each vehicle id,
        updated in place; default: a new empty dict.

    Raises
    ------
    ValueError
        For a threshold that is not one finite number > 0.
    """

    dv_self_max: float
    dv_other_max: float
    records: dict[int, VehicleRecord] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.dv_self_max = as_scalar("dv_self_max", self.dv_self_max, as_positive)
        self.dv_other_max = as_scalar("dv_other_max", self.dv_other_max, as_positive)

    def register(self, vid: int, kind: str, mass: float, momentum_class: int, route: str) -> None:
        """Start the record of vehicle ``vid`` (replacing any record it had).

        Parameters
        ----------
        vid : int
            The vehicle's id.
        kind : str
            The vehicle kind's name.
        mass : float
            Its mass, kg.
        momentum_class : int
            Its momentum class, 0 for class I.
        route : str
            The road it takes (``main`` or ``alt``).
        """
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

        A vehicle counts while it is on the road and has not left
        ([`leave`][momentum_highway.metrics.ExposureTracker.leave]); its first counted step
        sets its ``t_enter``. A counted step adds its
        [`exceedance`][momentum_highway.metrics.exceedance] over each threshold to its risks
        and raises its largest speed changes to ``dv_self``/``dv_other``.

        Parameters
        ----------
        t : float
            The step's time, s (recorded as ``t_enter`` on a first counted step).
        dt : float
            The step's length, s (>= 0).
        ids : array_like of int
            The vehicles' ids, each registered.
        on_road : array_like of bool
            Whether each is on the controlled road.
        dv_self, dv_other : array_like
            Each one's speed change to self and to the other this step, m/s.

        Returns
        -------
        risk_self, risk_other : float
            This step's risks summed over the vehicles that counted, m/s * s.

        Raises
        ------
        ValueError
            For an id that was never registered, arrays of different lengths, or a ``dt``
            that is not one finite number >= 0.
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
        """Close the stay of vehicle ``vid`` at time ``t`` (if it entered and has not left).

        Parameters
        ----------
        vid : int
            The vehicle's id (registered).
        t : float
            The time it left, s.

        Raises
        ------
        KeyError
            For an id that was never registered.
        """
        rec = self.records[vid]
        if rec.t_enter is not None and rec.t_exit is None:
            rec.t_exit = t

    def summary(self) -> dict:
        """Means over vehicles that drove on the controlled road (paper Figs. 13-14 and 16-17).

        Returns
        -------
        dict
            ``vehicles_on_road`` (those that entered), ``risk_self`` and ``risk_other`` (their
            mean risks, m/s * s; 0 with none) and ``travel_time_s`` (the mean travel time of
            those that also left, s; NaN with none).
        """
        on = [r for r in self.records.values() if r.t_enter is not None]
        done = [r for r in on if r.travel_time is not None]
        return {
            "vehicles_on_road": len(on),
            "risk_self": float(np.mean([r.risk_self for r in on])) if on else 0.0,
            "risk_other": float(np.mean([r.risk_other for r in on])) if on else 0.0,
            "travel_time_s": float(np.mean([r.travel_time for r in done])) if done else float("nan"),
        }
