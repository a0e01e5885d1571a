"""Surrogate safety measures (SSMs) and injury-weighted exposure, from arrays of any engine.

The paper judges safety by one new metric (the time integral of dv above a threshold,
``momentum_highway.metrics``). Traffic-safety research judges a controller with the field's
surrogate safety measures; this module computes them from per-step arrays that every engine
can produce (highway-env, the batched numpy engine, SUMO, or a recorded trajectory table), so
one code path serves them all.

Definitions (SI units: m, s, m/s, m/s^2, kg)
--------------------------------------------
A **following pair** is a follower f and its leader l, the nearest vehicle ahead of f, by
position along the lane, on the same road and lane. During a lane change a vehicle occupies
its current lane *and* its target lane (as highway-env's MOBIL and SUMO's lane-change model
do), so it has a leader on each and it is a leader for the followers on each: the TTC "toward
the target lane". The bumper-to-bumper gap is g = x_l - x_f - (L_f + L_l) / 2 (centre
positions x along the lane, lengths L).

* **Time to collision** (Hayward 1972; FHWA SSAM, Gettman et al. 2008, FHWA-HRT-08-051;
  SUMO's SSM device, ``sumo.dlr.de/docs/Simulation/Output/SSM_Device.html``), at constant
  speeds: TTC = g / (v_f - v_l) when the follower is closing (v_f > v_l) and g > 0.
  **TTC = +inf when the pair is not closing, or f has no leader** (no collision course, not a
  fake zero), and **NaN when g <= 0**: the bodies overlap along the lane, which for two
  vehicles on different lanes during a lane change means they are alongside, not following
  (a real collision is counted by the engine as a crash).
* **Deceleration rate to avoid the crash** (DRAC; Cooper & Ferguson 1976, Almqvist, Hyden &
  Risser 1991; SUMO's SSM device for a leader-follower encounter at constant leader speed):
  DRAC = (v_f - v_l)^2 / (2 g), the constant braking that brings the follower to the leader's
  speed exactly at contact. 0 when not closing (no braking is needed: a true zero), NaN when
  g <= 0. SUMO's default conflict threshold is 3 m/s^2.
* **Time exposed TTC (TET) and time integrated TTC (TIT)** (Minderhoud & Bovy 2001, "Extended
  time-to-collision measures for road traffic safety assessment", Accident Analysis and
  Prevention 33): for vehicle i with TTC_i(t) at steps of length dt and threshold ``TTC*``,
  TET_i = sum_t dt [0 < TTC_i(t) < ``TTC*``] (s) and TIT_i = sum_t dt (``TTC*`` - TTC_i(t))
  [0 < TTC_i(t) < ``TTC*``] (s^2). With two leaders (a lane change) TTC_i(t) is the smaller.
  Default ``TTC*`` = 3 s, SUMO's default. (Minderhoud & Bovy write <= ``TTC*``; the two differ only
  at equality.)
* **Conflict events** (SSAM; SUMO's SSM device): an *encounter* is a follower/leader pair; it
  is a conflict while TTC < ``TTC*`` or DRAC > DRAC* (SUMO's rule: any measure past its
  threshold). An event is a maximal run of consecutive steps in which the same pair is in
  conflict; a step without it ends the event. Per event: the minimum TTC and its time, the
  maximum DRAC, the closing speed at the minimum TTC (SSAM's DeltaS), and **MaxDeltaV**
  (SSAM): the speed change each vehicle would undergo in a perfectly inelastic collision at
  that closing speed, dv_f = m_l / (m_f + m_l) (v_f - v_l) and dv_l = m_f / (m_f + m_l)
  (v_f - v_l) (``momentum_highway.physics.delta_v``), with the vehicles' real masses
  (SSAM, lacking masses, estimates them), and MaxDeltaV = max(dv_f, dv_l). ``ttc_conflict``
  and ``drac_conflict`` flag which threshold the event crossed; "conflicts" in the studies
  count TTC conflicts (the issue's definition), DRAC conflicts are counted apart.
* **Injury-weighted exposure** (this package; NHTSA MAIS(05/08) curves of Wang 2022,
  ``momentum_highway.injury``). At each step a closing pair has the collision speed
  changes dv_f, dv_l above. Following the paper's pairing (Sec. III-A, ``injury.py``: the
  frontal curve for the striking vehicle, the rear-end curve for the struck one):

  - ``inj_self`` of a follower = sum_t dt P_frontal(MAIS3+ | dv_f(t)): its own occupants'
    risk were it to strike its leader (the paper's dv_self, frontal curve);
  - ``inj_other`` of a follower = sum_t dt P_rear(MAIS3+ | dv_l(t)): the risk it poses to the
    occupants of the vehicle it would strike (the paper's dv_other, rear-end curve);
  - ``inj_received`` of a leader = sum_t dt P_rear(MAIS3+ | dv_l(t)) over the followers
    closing on it: the same harm, booked on the vehicle that would suffer it.

  Only steps in which the pair is closing with g > 0 count: with v_f <= v_l there is no
  collision in the 1-D model, so the contribution is 0 (P(dv = 0) of the curves, 0.09 %
  frontal MAIS3+, is the risk *given* a crash, not a crash), and with g <= 0 the two are
  alongside (see TTC). With two leaders the larger dv counts. Units: s (the
  expected time-weighted probability); per vehicle-hour: s per vehicle-hour on the road, or
  3600 x the time-average probability.

Unlike the paper's exposure (any vehicle within 300 m ahead, any lane), every measure here
is about the vehicle immediately ahead on the lane, as SSAM and SUMO define them.

Leaders are found within one road (one highway-env edge, one SUMO edge): a vehicle does not
see a leader on the next road across a junction (e.g. at the split of the gate network).
Positions are the centre's coordinate along the vehicle's current lane, used for the target
lane too (exact for the straight parallel lanes of every road but alt's short bend).

One code path, streaming
------------------------
``SafetyAccumulator`` is fed once per simulation step and never stores a trajectory:

* ``update_vehicles(t, dt, ids, road, lane, x, v, mass, length, target_lane=, zone=, run=)``
  takes one row per vehicle, finds the following pairs (``following_pairs``) and calls
* ``update_pairs(t, dt, follower, leader, gap, v_follower, v_leader, m_follower, m_leader,
  zone=, run=)``, one row per pair (``leader = -1``: no leader; the row still counts the
  follower's time on the road), if an engine knows its leaders itself (SUMO's ``getLeader``).

**Batched engines** (many runs stepped at once) pass ``run`` (the run index of every row)
with 1-D arrays, or 2-D arrays of shape (runs, vehicles) with ``run=None`` (the row index is
the run) and padding marked by ``ids < 0`` (``follower < 0`` for pairs); ids need only be
unique within a run. The results are then split with ``vehicle_table(run=r)`` and
``events(run=r)``. ``zone`` (an index into ``zones``) says where the follower is (e.g. the
protected road or elsewhere); every per-vehicle total is kept per zone.

``measures_from_trajectories`` builds the same per-step arrays from a trajectory table
(``momentum_highway.trajectories``) and runs the same accumulator, so a recorded run and
the streaming measures of that run agree by construction.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from momentum_highway._validation import as_float_array, as_positive, check_choice
from momentum_highway.injury import LEVELS, NHTSA_FRONTAL, NHTSA_REAR
from momentum_highway.ssm_kernel import (
    BAD_ROWS,
    accumulate_step,
    check_vehicle_rows,
    curve_coefficients,
    lane_order,
    leaders_in_order,
    vehicle_rows,
    vehicle_step,
)

__all__ = [
    "DRAC_THRESHOLD",
    "EVENT_KEYS",
    "TTC_THRESHOLD",
    "SafetyAccumulator",
    "closing_delta_v",
    "drac",
    "following_pairs",
    "injury_weighted_exposure",
    "measures_from_trajectories",
    "time_exposed_ttc",
    "time_integrated_ttc",
    "time_to_collision",
    "vehicle_keys",
]

TTC_THRESHOLD = 3.0
"""s; SUMO's SSM device default TTC conflict threshold (``device.ssm.thresholds``)."""

DRAC_THRESHOLD = 3.0
"""m/s^2; SUMO's SSM device default DRAC conflict threshold."""

EVENT_KEYS: tuple[str, ...] = (
    "run", "follower", "leader", "zone", "t_start", "t_end", "duration_s", "min_ttc_s",
    "t_min_ttc", "max_drac", "closing_speed", "mass_follower", "mass_leader", "dv_follower",
    "dv_leader", "max_delta_v", "ttc_conflict", "drac_conflict", "open_at_end",
)
"""Columns of the conflict events (``SafetyAccumulator.events``), one row per conflict."""

#: Per-zone statistics of ``SafetyAccumulator.vehicle_table`` (column ``<stat>_<zone>``).
_VEHICLE_STATS: tuple[str, ...] = (
    "time_s", "tet_s", "tit_s2", "min_ttc_s", "max_drac", "inj_self_s", "inj_other_s",
    "inj_received_s", "conflicts", "drac_conflicts", "conflicts_as_leader",
)


def vehicle_keys(zones: Sequence[str]) -> tuple[str, ...]:
    """Columns of [`SafetyAccumulator.vehicle_table`][momentum_highway.safety.SafetyAccumulator.vehicle_table]
    for these zones.

    Parameters
    ----------
    zones : Sequence[str]
        The accumulator's zones.

    Returns
    -------
    tuple of str
        ``run``, ``id``, then ``<stat>_<zone>`` for every zone and statistic.
    """
    return ("run", "id", *(f"{s}_{z}" for z in zones for s in _VEHICLE_STATS))


def _arrays(**named: ArrayLike) -> list[np.ndarray]:
    out = [as_float_array(k, v) for k, v in named.items()]
    try:
        shape = np.broadcast_shapes(*(a.shape for a in out))
    except ValueError:
        raise ValueError("arrays " + ", ".join(f"{k} {a.shape}" for k, a in
                                               zip(named, out, strict=True))
                         + " do not broadcast") from None
    return [np.broadcast_to(a, shape) for a in out]


def _out(x: np.ndarray):
    return float(x) if np.ndim(x) == 0 else x


def time_to_collision(gap: ArrayLike, v_follower: ArrayLike, v_leader: ArrayLike):
    """Time to collision at constant speeds: gap / (v_f - v_l).

    Parameters
    ----------
    gap : array_like
        Bumper-to-bumper gap, m; NaN: no leader.
    v_follower : array_like
        The follower's speed, m/s.
    v_leader : array_like
        The leader's speed, m/s.

    Returns
    -------
    float or numpy.ndarray
        TTC, s (broadcast shape; a float for scalar input): inf when not closing or without a
        leader (no collision course), NaN when gap <= 0 (alongside).

    Raises
    ------
    ValueError
        If the inputs do not broadcast or are not numbers.
    """
    gap, vf, vl = _arrays(gap=gap, v_follower=v_follower, v_leader=v_leader)
    closing = vf - vl
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(closing > 0, gap / np.where(closing > 0, closing, 1.0), np.inf)
    ttc = np.where(np.isnan(gap), np.inf, np.where(gap <= 0, np.nan, ttc))
    return _out(ttc)


def drac(gap: ArrayLike, v_follower: ArrayLike, v_leader: ArrayLike):
    """Deceleration rate to avoid the crash: (v_f - v_l)^2 / (2 gap).

    Parameters
    ----------
    gap : array_like
        Bumper-to-bumper gap, m; NaN: no leader.
    v_follower : array_like
        The follower's speed, m/s.
    v_leader : array_like
        The leader's speed, m/s.

    Returns
    -------
    float or numpy.ndarray
        DRAC, m/s^2 (broadcast shape): 0 when not closing, NaN when gap <= 0 or NaN.

    Raises
    ------
    ValueError
        If the inputs do not broadcast or are not numbers.
    """
    gap, vf, vl = _arrays(gap=gap, v_follower=v_follower, v_leader=v_leader)
    closing = np.maximum(vf - vl, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(gap > 0, closing**2 / (2.0 * np.where(gap > 0, gap, 1.0)), np.nan)
    return _out(out)


def closing_delta_v(m_follower: ArrayLike, m_leader: ArrayLike, v_follower: ArrayLike,
                    v_leader: ArrayLike):
    """The speed changes of a perfectly inelastic collision at the closing speed.

    [`delta_v`][momentum_highway.physics.delta_v] of max(0, v_f - v_l): SSAM's MaxDeltaV with
    the vehicles' masses.

    Parameters
    ----------
    m_follower : array_like
        The follower's mass, kg (> 0).
    m_leader : array_like
        The leader's mass, kg (> 0).
    v_follower : array_like
        The follower's speed, m/s.
    v_leader : array_like
        The leader's speed, m/s.

    Returns
    -------
    tuple of numpy.ndarray
        (dv_f, dv_l), m/s: m_l / (m_f + m_l) and m_f / (m_f + m_l) times the closing speed; 0
        when the pair is opening.

    Raises
    ------
    ValueError
        If the inputs do not broadcast or are not numbers.
    """
    from momentum_highway.physics import delta_v

    mf, ml, vf, vl = _arrays(m_follower=m_follower, m_leader=m_leader, v_follower=v_follower,
                             v_leader=v_leader)
    closing = np.maximum(vf - vl, 0.0)
    return delta_v(mf, ml, closing, np.zeros_like(closing))


def _window(ttc: ArrayLike, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    threshold = float(as_positive("threshold", threshold))
    ttc = as_float_array("ttc", ttc)
    if np.any(ttc[np.isfinite(ttc)] < 0):
        raise ValueError("ttc must be >= 0, inf or NaN (got a negative value)")
    with np.errstate(invalid="ignore"):
        under = (ttc > 0) & (ttc < threshold)
    return ttc, under


def time_exposed_ttc(ttc: ArrayLike, dt: float, threshold: float = TTC_THRESHOLD,
                     axis: int = -1):
    """Time exposed TTC (Minderhoud & Bovy 2001): sum of dt over the steps with
    0 < TTC < threshold.

    Parameters
    ----------
    ttc : array_like
        TTC per step, s (>= 0, inf or NaN; those two do not count).
    dt : float
        Length of a step, s (> 0).
    threshold : float
        ``TTC*``, s (> 0).
    axis : int
        The time axis of ``ttc``.

    Returns
    -------
    float or numpy.ndarray
        TET, s, summed along ``axis``.

    Raises
    ------
    ValueError
        For a negative TTC, or ``dt`` or ``threshold`` not finite and > 0.
    """
    dt = float(as_positive("dt", dt))
    _, under = _window(ttc, threshold)
    return _out(np.sum(under, axis=axis) * dt)


def time_integrated_ttc(ttc: ArrayLike, dt: float, threshold: float = TTC_THRESHOLD,
                        axis: int = -1):
    """Time integrated TTC (Minderhoud & Bovy 2001): sum of dt (threshold - TTC) over the
    steps with 0 < TTC < threshold.

    Parameters
    ----------
    ttc : array_like
        TTC per step, s (>= 0, inf or NaN; those two do not count).
    dt : float
        Length of a step, s (> 0).
    threshold : float
        ``TTC*``, s (> 0).
    axis : int
        The time axis of ``ttc``.

    Returns
    -------
    float or numpy.ndarray
        TIT, s^2, summed along ``axis``.

    Raises
    ------
    ValueError
        For a negative TTC, or ``dt`` or ``threshold`` not finite and > 0.
    """
    dt = float(as_positive("dt", dt))
    ttc, under = _window(ttc, threshold)
    return _out(np.sum(np.where(under, float(threshold) - np.where(under, ttc, 0.0), 0.0),
                       axis=axis) * dt)


def _curve(kind: str, level: str):
    check_choice("level", level, set(LEVELS))
    return (NHTSA_FRONTAL if kind == "frontal" else NHTSA_REAR)[level]


def injury_weighted_exposure(dv: ArrayLike, dt: float, kind: str = "frontal",
                             level: str = "MAIS3+", axis: int = -1):
    """Time integral of P(``level`` | dv(t)) on an NHTSA injury curve, closing steps only.

    Steps with dv = 0 or NaN (not closing, no leader) contribute 0 (see the module
    docstring).

    Parameters
    ----------
    dv : array_like
        A collision speed change per step, m/s (>= 0 or NaN).
    dt : float
        Length of a step, s (> 0).
    kind : str
        ``"frontal"`` (the striking vehicle, the paper's dv_self) or ``"rear"`` (the struck
        one, dv_other).
    level : str
        The injury level (``momentum_highway.injury.LEVELS``), ``"MAIS3+"`` by default.
    axis : int
        The time axis of ``dv``.

    Returns
    -------
    float or numpy.ndarray
        The expected time-weighted probability, s, summed along ``axis``.

    Raises
    ------
    ValueError
        For a negative dv, an unknown ``kind`` or ``level``, or ``dt`` not finite and > 0.
    """
    dt = float(as_positive("dt", dt))
    check_choice("kind", kind, {"frontal", "rear"})
    dv = as_float_array("dv", dv)
    if np.any(dv[np.isfinite(dv)] < 0):
        raise ValueError("dv must be >= 0 (got a negative value)")
    closing = np.isfinite(dv) & (dv > 0)
    p = np.asarray(_curve(kind, level).probability(np.where(closing, dv, 0.0)), dtype=float)
    return _out(np.sum(np.where(closing, p, 0.0), axis=axis) * dt)


# --------------------------------------------------------------------------------------------
# Following pairs
# --------------------------------------------------------------------------------------------


def following_pairs(road: ArrayLike, lane: ArrayLike, x: ArrayLike, length: ArrayLike,
                    target_lane: ArrayLike | None = None, run: ArrayLike | None = None,
                    ids: ArrayLike | None = None) -> dict[str, np.ndarray]:
    """Follower/leader rows of one step from one row per vehicle.

    Every vehicle has one row for its current lane; a vehicle changing lanes has a second row
    for its target lane, and counts on both lanes as a leader.

    Parameters
    ----------
    road : array_like
        Road of each vehicle (any codes: ints or str); leaders are found within one road.
    lane : array_like
        Lane of each vehicle (int).
    x : array_like
        Centre position along the lane, m (finite).
    length : array_like
        Vehicle length, m (> 0; broadcasts).
    target_lane : array_like or None
        The lane each vehicle is changing to (int; equal to ``lane`` or < 0 when it is not).
    run : array_like or None
        Run of each row (int), for many runs at once.
    ids : array_like or None
        Vehicle ids; they only break ties in ``x``.

    Returns
    -------
    dict of numpy.ndarray
        ``follower`` and ``leader`` (row indices into the inputs, ``leader = -1``: none) and
        ``gap`` (bumper to bumper, m; NaN without a leader).

    Raises
    ------
    ValueError
        If the arrays differ in length, an x is not finite or a length not > 0.
    """
    x = as_float_array("x", x).ravel()
    n = x.size
    length = np.broadcast_to(as_positive("length", length), (n,)) if n else np.zeros(0)
    lane = np.asarray(lane).ravel().astype(np.int64)
    road = np.asarray(road).ravel()
    if lane.size != n or road.size != n:
        raise ValueError(f"road, lane and x must have one entry per vehicle (got {road.size}, "
                         f"{lane.size}, {n})")
    if not np.all(np.isfinite(x)):
        raise ValueError("x must be finite")
    return _pairs(road, lane, x, length, target_lane, run, ids)


def _pairs(road: np.ndarray, lane: np.ndarray, x: np.ndarray, length: np.ndarray,
           target_lane: ArrayLike | None, run: ArrayLike | None, ids: ArrayLike | None
           ) -> dict[str, np.ndarray]:
    """``following_pairs`` of checked 1-D inputs (``lane`` int64)."""
    n = x.size
    run_a = np.zeros(n, np.int64) if run is None else np.asarray(run).ravel().astype(np.int64)
    ids_a = np.arange(n) if ids is None else np.asarray(ids).ravel()
    member = np.arange(n)
    member_lane = lane
    if target_lane is not None:
        tl = np.asarray(target_lane).ravel().astype(np.int64)
        changing = (tl >= 0) & (tl != lane)
        if changing.any():
            extra = np.flatnonzero(changing)
            member = np.concatenate([member, extra])
            member_lane = np.concatenate([lane, tl[extra]])
    if np.issubdtype(road.dtype, np.integer):
        road_code = road.astype(np.int64) - (int(road.min()) if n else 0)
    else:
        road_code = np.unique(road, return_inverse=True)[1].ravel()
    r, rd, ln, xm = run_a[member], road_code[member], member_lane, x[member]
    order = lane_order(r, rd, ln, xm, ids_a[member])
    leader, gap = leaders_in_order(order, member, r, rd, ln, x, length)
    follower = member
    return {"follower": follower, "leader": leader, "gap": gap}


# --------------------------------------------------------------------------------------------
# The streaming accumulator
# --------------------------------------------------------------------------------------------

_ID_SHIFT = np.int64(1) << np.int64(40)
_KEY_SHIFT = 1 << 40  # the same, for keys as Python ints


def _flat_rows(ids: ArrayLike, run: ArrayLike | None
               ) -> tuple[np.ndarray, tuple[int, ...], ArrayLike | None]:
    """``ids`` flattened (int64), their shape, and the run of each row: as given, or for 2-D
    (runs, rows) input without ``run``, the row's first index."""
    arr = np.asarray(ids)
    shape = arr.shape
    if arr.ndim == 2 and run is None:
        run = np.broadcast_to(np.arange(shape[0])[:, None], shape)
    return arr.ravel().astype(np.int64), shape, run


class SafetyAccumulator:
    """Streaming SSMs and injury-weighted exposure, per vehicle and per zone (see the module
    docstring).

    Fed once per simulation step
    ([`update_vehicles`][momentum_highway.safety.SafetyAccumulator.update_vehicles],
    [`update_pairs`][momentum_highway.safety.SafetyAccumulator.update_pairs],
    [`update_frame`][momentum_highway.safety.SafetyAccumulator.update_frame], or compiled code
    through [`register`][momentum_highway.safety.SafetyAccumulator.register],
    [`kernel_arrays`][momentum_highway.safety.SafetyAccumulator.kernel_arrays] and
    [`conflict_step`][momentum_highway.safety.SafetyAccumulator.conflict_step]); read with
    [`vehicle_table`][momentum_highway.safety.SafetyAccumulator.vehicle_table],
    [`events`][momentum_highway.safety.SafetyAccumulator.events],
    [`totals`][momentum_highway.safety.SafetyAccumulator.totals] and
    [`ttc_now`][momentum_highway.safety.SafetyAccumulator.ttc_now].

    Parameters
    ----------
    zones : Sequence[str]
        Names of the places a follower can be (index ``zone`` in the updates); distinct, at
        least one.
    ttc_threshold : float
        ``TTC*``, s (> 0): TET, TIT and TTC conflicts.
    drac_threshold : float
        DRAC*, m/s^2 (> 0): DRAC conflicts.
    level : str
        The NHTSA injury level of the injury curves (``momentum_highway.injury.LEVELS``).

    Raises
    ------
    ValueError
        For repeated or no zones, a threshold not finite and > 0, or an unknown level.
    """

    def __init__(self, zones: Sequence[str] = ("all",), ttc_threshold: float = TTC_THRESHOLD,
                 drac_threshold: float = DRAC_THRESHOLD, level: str = "MAIS3+") -> None:
        self.zones = tuple(str(z) for z in zones)
        if not self.zones or len(set(self.zones)) != len(self.zones):
            raise ValueError(f"zones must be distinct names, at least one (got {zones!r})")
        self.ttc_threshold = float(as_positive("ttc_threshold", ttc_threshold))
        self.drac_threshold = float(as_positive("drac_threshold", drac_threshold))
        self.level = str(check_choice("level", level, set(LEVELS)))
        self._frontal_coef = curve_coefficients(NHTSA_FRONTAL[self.level])
        self._rear_coef = curve_coefficients(NHTSA_REAR[self.level])
        self._frontal_array = np.array(self._frontal_coef)
        self._rear_array = np.array(self._rear_coef)
        self._n = 0
        self._sorted_keys = np.zeros(0, np.int64)
        self._sorted_slots = np.zeros(0, np.int64)
        #: (keys, slots) registered but not yet merged into the sorted index (``register``)
        self._pending: list[tuple[np.ndarray, np.ndarray]] = []
        #: key -> slot of every vehicle, for the lookups of one vehicle
        self._slot_by_key: dict[int, int] = {}
        self._run = np.zeros(0, np.int64)
        self._id = np.zeros(0, np.int64)
        nz = len(self.zones)
        self._stats = {s: np.zeros((0, nz)) for s in ("time_s", "tet_s", "tit_s2", "inj_self_s",
                                                       "inj_other_s", "inj_received_s")}
        self._min_ttc = np.zeros((0, nz))
        self._max_drac = np.zeros((0, nz))
        self._last_ttc = np.zeros(0)
        self._last_lookup: tuple[np.ndarray, np.ndarray] | None = None
        #: (slots registered, their order by run and id, the run of each), for the tables
        self._order_cache: tuple[int, np.ndarray, np.ndarray] | None = None
        self._open: dict[tuple[int, int, int], dict[str, Any]] = {}
        self._closed: list[dict[str, Any]] = []
        self.steps = 0
        self.t = None

    # --- slots ------------------------------------------------------------------------------
    def _grow(self, need: int) -> None:
        cap = self._run.size
        if need <= cap:
            return
        new = max(need, 2 * cap, 64)
        pad = new - cap
        nz = len(self.zones)
        self._run = np.concatenate([self._run, np.zeros(pad, np.int64)])
        self._id = np.concatenate([self._id, np.zeros(pad, np.int64)])
        for k, v in self._stats.items():
            self._stats[k] = np.concatenate([v, np.zeros((pad, nz))])
        self._min_ttc = np.concatenate([self._min_ttc, np.full((pad, nz), np.inf)])
        self._max_drac = np.concatenate([self._max_drac, np.full((pad, nz), np.nan)])
        self._last_ttc = np.concatenate([self._last_ttc, np.full(pad, np.nan)])

    def _slots(self, run: np.ndarray | None, ids: np.ndarray) -> np.ndarray:
        """The slot of each (run, id) row (``run`` None: run 0), new vehicles registered."""
        keys = ids.copy() if run is None else run * _ID_SHIFT + ids
        # Between entries and exits the vehicles of a step are those of the previous one:
        # reuse their slots (a slot never changes once given).
        last = self._last_lookup
        # Both int64: equal bytes are equal keys (and far cheaper to compare than array_equal).
        if (last is not None and last[0].dtype == keys.dtype and last[0].size == keys.size
                and last[0].tobytes() == keys.tobytes()):
            return last[1]
        slots = self._lookup(keys, run, ids)
        self._last_lookup = (keys, slots)
        return slots

    def _merge_pending(self) -> None:
        """Merge the vehicles ``register`` appended into the sorted index (one sort)."""
        if not self._pending:
            return
        all_keys = np.concatenate([self._sorted_keys, *(k for k, _ in self._pending)])
        all_slots = np.concatenate([self._sorted_slots, *(s for _, s in self._pending)])
        self._pending = []
        order = np.argsort(all_keys, kind="stable")
        self._sorted_keys, self._sorted_slots = all_keys[order], all_slots[order]

    def _lookup(self, keys: np.ndarray, run: np.ndarray | None, ids: np.ndarray) -> np.ndarray:
        self._merge_pending()
        pos = np.searchsorted(self._sorted_keys, keys)
        if self._sorted_keys.size:
            found = self._sorted_keys[np.minimum(pos, self._sorted_keys.size - 1)] == keys
        else:
            found = np.zeros(keys.size, bool)
        if not np.all(found):
            new_keys, first = np.unique(keys[~found], return_index=True)
            idx = np.nonzero(~found)[0][first]
            start = self._n
            self._grow(start + new_keys.size)
            slots = np.arange(start, start + new_keys.size)
            self._run[slots] = 0 if run is None else run[idx]
            self._id[slots] = ids[idx]
            self._n += new_keys.size
            self._slot_by_key.update(zip(new_keys.tolist(), slots.tolist(), strict=True))
            all_keys = np.concatenate([self._sorted_keys, new_keys])
            all_slots = np.concatenate([self._sorted_slots, slots])
            order = np.argsort(all_keys, kind="stable")
            self._sorted_keys, self._sorted_slots = all_keys[order], all_slots[order]
            pos = np.searchsorted(self._sorted_keys, keys)
        return self._sorted_slots[pos]

    # --- updates ------------------------------------------------------------------------------
    def update_vehicles(self, t: float, dt: float, ids: ArrayLike, road: ArrayLike,
                        lane: ArrayLike, x: ArrayLike, v: ArrayLike, mass: ArrayLike,
                        length: ArrayLike, target_lane: ArrayLike | None = None,
                        zone: ArrayLike | None = None, run: ArrayLike | None = None) -> None:
        """One step from one row per vehicle: its following pairs, then their measures.

        Arrays are 1-D (one row per vehicle, with ``run`` for many runs), or (runs, vehicles)
        with ``run=None`` (the row index is the run) and ``ids < 0`` marking padding; the
        others broadcast to the shape of ``ids``.

        Parameters
        ----------
        t : float
            Time of the step, s (finite).
        dt : float
            Length of the step, s (> 0).
        ids : array_like
            Vehicle ids (int), unique within a run at each step.
        road : array_like
            Road of each vehicle (any codes); leaders are found within one road.
        lane : array_like
            Lane of each vehicle (int).
        x : array_like
            Centre position along the lane, m (finite).
        v : array_like
            Speed, m/s (finite).
        mass : array_like
            Mass, kg (> 0).
        length : array_like
            Length, m (finite, > 0).
        target_lane : array_like or None
            The lane each vehicle is changing to (equal to ``lane`` or < 0 when it is not).
        zone : array_like or None
            Zone index of each vehicle (into ``zones``); None: zone 0.
        run : array_like or None
            Run of each row (int); None: run 0, or the row index of 2-D input.

        Raises
        ------
        ValueError
            For a bad t or dt, a value out of its range above, arrays that differ in length,
            or a zone out of range.
        """
        dt, t = self._check_step(t, dt)
        ids_a, shape, run = _flat_rows(ids, run)
        keep = ids_a >= 0
        every = bool(keep.all())

        def flat(a, dtype=None):
            a = np.asarray(a, dtype=dtype)
            if a.shape != shape:
                a = np.broadcast_to(a, shape)
            a = a.ravel()
            return a if every else a[keep]

        ids_k = ids_a if every else ids_a[keep]
        run_k = np.zeros(ids_k.size, np.int64) if run is None else flat(run, np.int64)
        zone_k = np.zeros(ids_k.size, np.int64) if zone is None else flat(zone, np.int64)
        x_k, v_k = flat(as_float_array("x", x)), flat(as_float_array("v", v))
        m_k, len_k = flat(as_float_array("mass", mass)), flat(as_float_array("length", length))
        check_vehicle_rows(x_k, v_k, m_k, len_k)
        lane_k, road_k = flat(lane).astype(np.int64), flat(road)
        if lane_k.size != x_k.size or road_k.size != x_k.size:
            raise ValueError(f"road, lane and x must have one entry per vehicle (got "
                             f"{road_k.size}, {lane_k.size}, {x_k.size})")
        pairs = _pairs(road_k, lane_k, x_k, len_k,
                       None if target_lane is None else flat(target_lane), run_k, ids_k)
        slot = self._slots(run_k, ids_k)
        f, ld = pairs["follower"], pairs["leader"]
        self._accumulate(t, dt, slot, f, ld, pairs["gap"], v_k, m_k, zone_k, run_k, ids_k)

    def update_frame(self, t: float, dt: float, ids: np.ndarray, road: np.ndarray,
                     lane: np.ndarray, target_lane: np.ndarray, x: np.ndarray, v: np.ndarray,
                     mass: np.ndarray, length: np.ndarray) -> None:
        """One step of one run, in one zone, from arrays that are already in kernel form.

        The same step as [`update_vehicles`][momentum_highway.safety.SafetyAccumulator.update_vehicles]
        with ``run`` and ``zone`` left out (run 0, zone 0), for a caller that builds its arrays
        itself once per frame (the wrappers' layer): no conversion, no broadcasting, and the
        pairs, sums and checks of the values in one compiled pass
        (``momentum_highway.ssm_kernel.vehicle_step``). The totals and events are the same to
        the last bit.

        Parameters
        ----------
        t : float
            Time of the step, s (finite; not checked).
        dt : float
            Length of the step, s (> 0; not checked).
        ids : numpy.ndarray
            int64, one per vehicle, unique (not checked).
        road : numpy.ndarray
            int64 road codes (>= 0).
        lane : numpy.ndarray
            int64 lane of each vehicle.
        target_lane : numpy.ndarray
            int64 lane a vehicle is changing to; equal to ``lane`` (or < 0) when it is not.
        x : numpy.ndarray
            float64 centre position along the lane, m.
        v : numpy.ndarray
            float64 speed, m/s.
        mass : numpy.ndarray
            float64 mass, kg.
        length : numpy.ndarray
            float64 length, m.

        Raises
        ------
        ValueError
            If an x or a v is not finite, a mass not > 0 or a length not finite and > 0
            (the step is then not counted).
        """
        n = ids.size
        if n == 0:
            self.steps += 1
            self.t = t
            self._close_missing(set())
            return
        slot = self._slots(None, ids)
        code, follower, leader, rows = vehicle_step(
            ids, road, lane, target_lane, x, v, mass, length, slot, dt, self.ttc_threshold,
            self.drac_threshold, self._frontal_array, self._rear_array, self._stats,
            self._min_ttc, self._max_drac, self._last_ttc)
        if code:
            raise ValueError(BAD_ROWS[code])
        self.steps += 1
        self.t = t
        if follower.size or self._open:
            self._conflict_rows(t, dt, np.zeros(follower.size, np.int64), follower, leader,
                                rows[7], rows[0], rows[1], rows[2], rows[3], rows[4], rows[5],
                                rows[6])

    def update_pairs(self, t: float, dt: float, follower: ArrayLike, leader: ArrayLike,
                     gap: ArrayLike, v_follower: ArrayLike, v_leader: ArrayLike,
                     m_follower: ArrayLike, m_leader: ArrayLike, zone: ArrayLike | None = None,
                     run: ArrayLike | None = None) -> None:
        """One step from one row per following pair, for an engine that knows its leaders
        (SUMO's ``getLeader``).

        Every vehicle present should have at least one row as a follower (its time on the road
        counts once per step, whatever its number of rows). 2-D (runs, rows) arrays with
        ``run=None`` use the row index as the run; ``follower < 0`` marks padding.

        Parameters
        ----------
        t : float
            Time of the step, s (finite).
        dt : float
            Length of the step, s (> 0).
        follower : array_like
            The follower's id (int).
        leader : array_like
            The leader's id (int); -1: no leader (its other columns are then ignored).
        gap : array_like
            Bumper-to-bumper gap, m.
        v_follower : array_like
            The follower's speed, m/s (finite).
        v_leader : array_like
            The leader's speed, m/s (finite where there is a leader).
        m_follower : array_like
            The follower's mass, kg (> 0).
        m_leader : array_like
            The leader's mass, kg (> 0 where there is a leader).
        zone : array_like or None
            Zone index of the follower; None: zone 0.
        run : array_like or None
            Run of each row (int); None: run 0, or the row index of 2-D input.

        Raises
        ------
        ValueError
            For a bad t or dt, a speed that is not finite, a mass not > 0, or a zone out of
            range.
        """
        dt, t = self._check_step(t, dt)
        fol, shape, run = _flat_rows(follower, run)
        keep = fol >= 0

        def flat(name, a, dtype=float):
            arr = as_float_array(name, a) if dtype is float else np.asarray(a, dtype=dtype)
            return np.broadcast_to(arr, shape).ravel()[keep]

        fol = fol[keep]
        lead = flat("leader", leader, np.int64)
        gap = flat("gap", gap)
        vf, vl = flat("v_follower", v_follower), flat("v_leader", v_leader)
        mf, ml = flat("m_follower", m_follower), flat("m_leader", m_leader)
        run_a = np.zeros(fol.size, np.int64) if run is None else flat("run", run, np.int64)
        zone_a = np.zeros(fol.size, np.int64) if zone is None else flat("zone", zone, np.int64)
        has = lead >= 0
        if np.any(~np.isfinite(vf)) or np.any(~np.isfinite(vl[has])):
            raise ValueError("v_follower and v_leader must be finite for every pair")
        if np.any(~(mf > 0)) or np.any(~(ml[has] > 0)):
            raise ValueError("m_follower and m_leader must be > 0 for every pair")
        # Vehicles of this step: the followers, then leaders that are no follower's row.
        keys = np.concatenate([run_a * _ID_SHIFT + fol, run_a[has] * _ID_SHIFT + lead[has]])
        uk, first, inv = np.unique(keys, return_index=True, return_inverse=True)
        n_rows = fol.size
        runs_all = np.concatenate([run_a, run_a[has]])
        ids_all = np.concatenate([fol, lead[has]])
        v_all = np.concatenate([vf, vl[has]])
        m_all = np.concatenate([mf, ml[has]])
        zone_all = np.concatenate([zone_a, zone_a[has]])
        f_idx = inv[:n_rows]
        l_idx = np.full(n_rows, -1, np.int64)
        l_idx[has] = inv[n_rows:]
        is_follower = np.zeros(uk.size, bool)
        is_follower[f_idx] = True
        slot = self._slots(runs_all[first], ids_all[first])
        # Leaders' speed and mass per row as given (v_all[first] would pick one row's value).
        self._accumulate(t, dt, slot, f_idx, l_idx, np.where(has, gap, np.nan), v_all[first],
                         m_all[first], zone_all[first], runs_all[first], ids_all[first],
                         row_vf=vf, row_vl=np.where(has, vl, vf), row_mf=mf,
                         row_ml=np.where(has, ml, 1.0), row_zone=zone_a,
                         counts_time=is_follower)

    def _check_step(self, t: float, dt: float) -> tuple[float, float]:
        dt = float(as_positive("dt", dt))
        t = float(as_float_array("t", t))
        if not np.isfinite(t):
            raise ValueError(f"t must be finite (got {t!r})")
        return dt, t

    def _accumulate(self, t: float, dt: float, slot: np.ndarray, f: np.ndarray, ld: np.ndarray,
                    gap: np.ndarray, v: np.ndarray, m: np.ndarray, zone: np.ndarray,
                    run: np.ndarray, ids: np.ndarray, *, row_vf=None, row_vl=None, row_mf=None,
                    row_ml=None, row_zone=None, counts_time=None) -> None:
        """The one step of every update: ``n`` vehicles (``slot``, ``v``, ``m``, ``zone``,
        ``run``, ``ids``) and pair rows (``f``, ``ld``: vehicle indices, ``ld = -1`` none)."""
        if zone.size and (zone.min() < 0 or zone.max() >= len(self.zones)):
            raise ValueError(f"zone must be in [0, {len(self.zones) - 1}] (zones {self.zones})")
        self.steps += 1
        self.t = t
        n = slot.size
        if n == 0:
            self._close_missing(set())
            return
        if row_vf is None:
            vf, vl, mf, ml, rz = vehicle_rows(f, ld, v, m, zone)
        else:
            vf, vl, mf, ml, rz = row_vf, row_vl, row_mf, row_ml, row_zone
        counts = np.ones(n, bool) if counts_time is None else counts_time
        rows = accumulate_step(n, f, ld, gap, vf, vl, mf, ml, rz, counts, slot, zone, dt,
                               self.ttc_threshold, self.drac_threshold, self._frontal_coef,
                               self._rear_coef, self._stats, self._min_ttc, self._max_drac,
                               self._last_ttc)
        conflicts = rows.conflicts
        self._conflict_rows(t, dt, run[f[conflicts]], ids[f[conflicts]], ids[ld[conflicts]],
                            rz[conflicts], rows.ttc[conflicts], rows.drac[conflicts],
                            rows.closing[conflicts], mf[conflicts], ml[conflicts],
                            rows.dv_follower[conflicts], rows.dv_leader[conflicts])

    # --- for engines that evaluate the step in their own compiled code ------------------------
    def register(self, run: ArrayLike, ids: ArrayLike) -> np.ndarray:
        """New rows (slots) for vehicles not seen yet, for an engine that evaluates the step
        in its own compiled code (``momentum_highway.ssm_kernel.step_rows``) on
        [`kernel_arrays`][momentum_highway.safety.SafetyAccumulator.kernel_arrays] and then
        reports the step's conflicts
        ([`conflict_step`][momentum_highway.safety.SafetyAccumulator.conflict_step]).

        Appended in O(new): the sorted index is merged at the next lookup.

        Parameters
        ----------
        run : array_like
            Run of each vehicle (int; broadcasts against ``ids``).
        ids : array_like
            Their ids (int); every (run, id) pair new and distinct.

        Returns
        -------
        numpy.ndarray
            The vehicles' slots (int64), rows of the ``kernel_arrays`` totals.
        """
        run_a = np.asarray(run, np.int64).ravel()
        ids_a = np.asarray(ids, np.int64).ravel()
        start, n = self._n, run_a.size
        self._grow(start + n)
        slots = np.arange(start, start + n)
        self._run[slots] = run_a
        self._id[slots] = ids_a
        self._n += n
        if n:
            keys = run_a * _ID_SHIFT + ids_a
            self._pending.append((keys, slots))
            self._slot_by_key.update(zip(keys.tolist(), slots.tolist(), strict=True))
        return slots

    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """The arrays compiled code adds a step to.

        Returns
        -------
        tuple of numpy.ndarray
            The totals ``momentum_highway.ssm_kernel.step_rows`` adds to, in its argument order
            (``time_s, tet_s, tit_s2, inj_self_s, inj_other_s, inj_received_s, min_ttc,
            max_drac``: (slots, zones); ``last_ttc``: (slots,)), then the frontal and rear
            injury curves' coefficients (b0, b1 per mph, validity limit in m/s). Valid until
            the next [`register`][momentum_highway.safety.SafetyAccumulator.register].
        """
        s = self._stats
        return (s["time_s"], s["tet_s"], s["tit_s2"], s["inj_self_s"], s["inj_other_s"],
                s["inj_received_s"], self._min_ttc, self._max_drac, self._last_ttc,
                np.array(self._frontal_coef), np.array(self._rear_coef))

    def conflict_step(self, t: float, dt: float, run: np.ndarray, follower: np.ndarray,
                      leader: np.ndarray, zone: np.ndarray, ttc: np.ndarray, drac: np.ndarray,
                      closing: np.ndarray, m_follower: np.ndarray, m_leader: np.ndarray,
                      dv_follower: np.ndarray, dv_leader: np.ndarray) -> None:
        """One step whose totals were added by compiled code: its conflict rows, which open,
        extend and close the events.

        Parameters
        ----------
        t : float
            Time of the step, s.
        dt : float
            Length of the step, s.
        run : numpy.ndarray
            Run of each conflict row (int), in row order.
        follower : numpy.ndarray
            The follower's id (int).
        leader : numpy.ndarray
            The leader's id (int).
        zone : numpy.ndarray
            The follower's zone index.
        ttc : numpy.ndarray
            TTC of the row, s.
        drac : numpy.ndarray
            DRAC of the row, m/s^2.
        closing : numpy.ndarray
            Closing speed v_f - v_l, m/s.
        m_follower : numpy.ndarray
            The follower's mass, kg.
        m_leader : numpy.ndarray
            The leader's mass, kg.
        dv_follower : numpy.ndarray
            The follower's collision speed change, m/s.
        dv_leader : numpy.ndarray
            The leader's collision speed change, m/s.
        """
        self.steps += 1
        self.t = t
        self._conflict_rows(t, dt, run, follower, leader, zone, ttc, drac, closing, m_follower,
                            m_leader, dv_follower, dv_leader)

    def conflict_steps(self, t: Sequence[float], dt: Sequence[float], step: np.ndarray,
                       follower: np.ndarray, leader: np.ndarray, zone: np.ndarray,
                       ttc: np.ndarray, drac: np.ndarray, closing: np.ndarray,
                       m_follower: np.ndarray, m_leader: np.ndarray, dv_follower: np.ndarray,
                       dv_leader: np.ndarray) -> None:
        """[`conflict_step`][momentum_highway.safety.SafetyAccumulator.conflict_step] of
        several consecutive steps of run 0, whose totals compiled code has added: the same
        events as one call per step.

        Parameters
        ----------
        t : Sequence[float]
            Time of each step, s, in order.
        dt : Sequence[float]
            Length of each step, s.
        step : numpy.ndarray
            Index (into ``t``) of the step of each conflict row (int, non-decreasing).
        follower : numpy.ndarray
            The follower's id (int), rows in row order within a step.
        leader : numpy.ndarray
            The leader's id (int).
        zone : numpy.ndarray
            The follower's zone index.
        ttc : numpy.ndarray
            TTC of the row, s.
        drac : numpy.ndarray
            DRAC of the row, m/s^2.
        closing : numpy.ndarray
            Closing speed v_f - v_l, m/s.
        m_follower : numpy.ndarray
            The follower's mass, kg.
        m_leader : numpy.ndarray
            The leader's mass, kg.
        dv_follower : numpy.ndarray
            The follower's collision speed change, m/s.
        dv_leader : numpy.ndarray
            The leader's collision speed change, m/s.
        """
        n = len(t)
        if n == 0:
            return
        if step.size == 0 and not self._open:  # no event opens, extends or closes
            self.steps += n
            self.t = t[-1]
            return
        bounds = np.searchsorted(step, np.arange(n + 1))
        for k in range(n):
            a, b = bounds[k], bounds[k + 1]
            self.steps += 1
            self.t = t[k]
            self._conflict_rows(t[k], dt[k], np.zeros(b - a, np.int64), follower[a:b],
                                leader[a:b], zone[a:b], ttc[a:b], drac[a:b], closing[a:b],
                                m_follower[a:b], m_leader[a:b], dv_follower[a:b],
                                dv_leader[a:b])

    def _conflict_rows(self, t, dt, run, follower, leader, zone, ttc, dr, closing, mf, ml,
                       dv_f, dv_l) -> None:
        current: set[tuple[int, int, int]] = set()
        for k in range(len(follower)):
            key = (int(run[k]), int(follower[k]), int(leader[k]))
            current.add(key)
            ev = self._open.get(key)
            tk = float(ttc[k])
            if ev is None:
                ev = self._open[key] = {
                    "run": key[0], "follower": key[1], "leader": key[2], "zone": int(zone[k]),
                    "t_start": t, "n": 0, "min_ttc_s": np.inf, "t_min_ttc": t,
                    "max_drac": float(dr[k]), "closing_speed": float(closing[k]),
                    "mass_follower": float(mf[k]), "mass_leader": float(ml[k]),
                    "dv_follower": float(dv_f[k]), "dv_leader": float(dv_l[k]),
                }
            ev["n"] += 1
            ev["t_end"] = t
            ev["max_drac"] = max(ev["max_drac"], float(dr[k]))
            if tk < ev["min_ttc_s"]:
                ev.update(min_ttc_s=tk, t_min_ttc=t, closing_speed=float(closing[k]),
                          mass_follower=float(mf[k]), mass_leader=float(ml[k]),
                          dv_follower=float(dv_f[k]), dv_leader=float(dv_l[k]))
            ev["dt"] = dt
        if current or self._open:
            self._close_missing(current)

    def _close_missing(self, current: set, open_at_end: bool = False) -> None:
        for key in [k for k in self._open if k not in current]:
            self._closed.append(self._finish_event(self._open.pop(key), open_at_end))

    def _finish_event(self, ev: dict[str, Any], open_at_end: bool) -> dict[str, Any]:
        out = {k: ev[k] for k in EVENT_KEYS if k in ev}
        out["duration_s"] = ev["n"] * ev["dt"]
        out["max_delta_v"] = max(ev["dv_follower"], ev["dv_leader"])
        out["ttc_conflict"] = bool(ev["min_ttc_s"] < self.ttc_threshold)
        out["drac_conflict"] = bool(ev["max_drac"] > self.drac_threshold)
        out["open_at_end"] = bool(open_at_end)
        return out

    # --- results ------------------------------------------------------------------------------
    def ttc_now(self, vehicle_id: int, run: int = 0) -> float:
        """A vehicle's TTC at the last step it was in.

        Parameters
        ----------
        vehicle_id : int
            The vehicle's id.
        run : int
            Its run.

        Returns
        -------
        float
            TTC, s: inf when it was not closing on a leader or had none, NaN when it
            overlapped its leader or was never seen.
        """
        slot = self._slot_by_key.get(int(run) * _KEY_SHIFT + int(vehicle_id))
        return float("nan") if slot is None else float(self._last_ttc[slot])

    def ttc_of(self, vehicle_ids: ArrayLike, run: int = 0) -> np.ndarray:
        """[`ttc_now`][momentum_highway.safety.SafetyAccumulator.ttc_now] of many vehicles of one
        run at once.

        Parameters
        ----------
        vehicle_ids : array_like
            Vehicle ids (int).
        run : int
            Their run.

        Returns
        -------
        numpy.ndarray
            Each vehicle's TTC at the last step, s (float, the shape of ``vehicle_ids``): inf
            when it was not closing on a leader or had none, NaN when it overlapped its leader
            or was never seen.
        """
        self._merge_pending()
        keys = np.int64(run) * _ID_SHIFT + np.asarray(vehicle_ids, np.int64)
        if self._sorted_keys.size == 0:
            return np.full(keys.shape, np.nan)
        pos = np.minimum(np.searchsorted(self._sorted_keys, keys), self._sorted_keys.size - 1)
        found = self._sorted_keys[pos] == keys
        return np.where(found, self._last_ttc[self._sorted_slots[pos]], np.nan)

    def totals(self, vehicle_id: int, run: int = 0) -> dict[str, float]:
        """One vehicle's totals so far, summed over the zones.

        Parameters
        ----------
        vehicle_id : int
            The vehicle's id.
        run : int
            Its run.

        Returns
        -------
        dict of float
            ``time_s``, ``tet_s`` (s), ``tit_s2`` (s^2), ``inj_self_s``, ``inj_other_s``,
            ``inj_received_s`` (s); every one NaN for a vehicle never seen.
        """
        s = self._slot_by_key.get(int(run) * _KEY_SHIFT + int(vehicle_id))
        if s is None:
            return {k: float("nan") for k in self._stats}
        if len(self.zones) == 1:  # the sum of one zone is its value
            return {k: float(v[s, 0]) for k, v in self._stats.items()}
        return {k: float(v[s].sum()) for k, v in self._stats.items()}

    def events(self, run: int | None = None, *, include_open: bool = True
               ) -> dict[str, np.ndarray]:
        """The conflict events so far.

        Parameters
        ----------
        run : int or None
            Only this run's events; None: every run's.
        include_open : bool
            Whether events still open are included, closed as ``open_at_end`` (their duration
            is censored).

        Returns
        -------
        dict of numpy.ndarray
            One column per ``EVENT_KEYS`` entry, one row per event, sorted by run, start,
            follower and leader.
        """
        rows = list(self._closed)
        if include_open:
            rows += [self._finish_event(ev, True) for ev in self._open.values()]
        if run is not None:
            rows = [r for r in rows if r["run"] == run]
        rows.sort(key=lambda r: (r["run"], r["t_start"], r["follower"], r["leader"]))
        ints = ("run", "follower", "leader", "zone")
        bools = ("ttc_conflict", "drac_conflict", "open_at_end")
        out = {}
        for k in EVENT_KEYS:
            dtype = np.int64 if k in ints else bool if k in bools else float
            out[k] = np.array([r[k] for r in rows], dtype=dtype)
        return out

    def _table_order(self, run: int | None) -> np.ndarray:
        """The slots of ``run``'s vehicles (None: every run's), sorted by run and id.

        One sort of every slot serves the tables of all runs: slots keep their run and id
        once given, so the order holds until a vehicle is registered."""
        n = self._n
        if self._order_cache is None or self._order_cache[0] != n:
            order = np.lexsort((self._id[:n], self._run[:n]))
            self._order_cache = (n, order, self._run[order])
        _, order, runs = self._order_cache
        if run is None:
            return order
        return order[np.searchsorted(runs, run, "left"):np.searchsorted(runs, run, "right")]

    @staticmethod
    def _rows_in(order: np.ndarray, slots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where ``slots`` are in ``order`` (a table's slots): the rows of those that are
        there, and the mask of them."""
        by_slot = np.argsort(order)
        sorted_slots = order[by_slot]
        pos = np.searchsorted(sorted_slots, slots)
        found = pos < order.size
        found[found] = sorted_slots[pos[found]] == slots[found]
        return by_slot[pos[found]], found

    def vehicle_table(self, run: int | None = None) -> dict[str, np.ndarray]:
        """Per-vehicle totals, one row per vehicle seen.

        Parameters
        ----------
        run : int or None
            Only this run's vehicles; None: every run's.

        Returns
        -------
        dict of numpy.ndarray
            The [`vehicle_keys`][momentum_highway.safety.vehicle_keys] columns, rows sorted by
            run and id. ``min_ttc_s_<zone>`` is inf if the vehicle never closed on a leader
            there and NaN if it was never there; ``max_drac_<zone>`` is NaN without any leader
            there.
        """
        order = self._table_order(run)
        ev = self.events(run)
        fslot = self._slots(ev["run"], ev["follower"])
        lslot = self._slots(ev["run"], ev["leader"])
        nz = len(self.zones)
        # The conflict counts of the table's rows only: a batch holds every run's vehicles, and
        # counts over all of them for each run's table cost more than the rest of it.
        counts = {k: np.zeros((order.size, nz)) for k in ("conflicts", "drac_conflicts",
                                                          "conflicts_as_leader")}
        if ev["run"].size:
            frow, fin = self._rows_in(order, fslot)
            lrow, lin = self._rows_in(order, lslot)
            zone = ev["zone"]
            np.add.at(counts["conflicts"], (frow, zone[fin]), ev["ttc_conflict"][fin])
            np.add.at(counts["drac_conflicts"], (frow, zone[fin]), ev["drac_conflict"][fin])
            np.add.at(counts["conflicts_as_leader"], (lrow, zone[lin]), ev["ttc_conflict"][lin])
        # one gather of each array's rows (every zone), then a column per zone
        rows = {s: a[order] for s, a in self._stats.items()}
        min_ttc, max_drac = self._min_ttc[order], self._max_drac[order]
        out: dict[str, np.ndarray] = {"run": self._run[order], "id": self._id[order]}
        for zi, zname in enumerate(self.zones):
            seen = rows["time_s"][:, zi] > 0
            for s in _VEHICLE_STATS:
                if s == "min_ttc_s":
                    col = np.where(seen, min_ttc[:, zi], np.nan)
                elif s == "max_drac":
                    col = max_drac[:, zi].copy()
                elif s in counts:
                    col = counts[s][:, zi].astype(np.int64)
                else:
                    col = rows[s][:, zi].copy()
                out[f"{s}_{zname}"] = col
        return out


# --------------------------------------------------------------------------------------------
# From a trajectory table
# --------------------------------------------------------------------------------------------


def measures_from_trajectories(table: Any, zone_of_road: Mapping[str, str] | None = None,
                               zones: Sequence[str] | None = None, dt: float | None = None,
                               **thresholds: Any) -> SafetyAccumulator:
    """Run a [`SafetyAccumulator`][momentum_highway.safety.SafetyAccumulator] over a
    trajectory table, step by step (the rows of one time are one update).

    Parameters
    ----------
    table : Mapping or pandas.DataFrame
        Columns of [`TRAJECTORY_KEYS`][momentum_highway.trajectories.TRAJECTORY_KEYS]
        (``run`` optional).
    zone_of_road : Mapping[str, str] or None
        Road name -> zone name (roads not in it go to the zone ``"other"``); None: every row
        is in the single zone ``"all"``.
    zones : Sequence[str] or None
        The zones, in order; None: those of ``zone_of_road`` and ``"other"``.
    dt : float or None
        The step, s; None infers it from the spacing of the recorded times.
    **thresholds : Any
        ``ttc_threshold``, ``drac_threshold``, ``level`` of the accumulator.

    Returns
    -------
    SafetyAccumulator
        The accumulator after the last step.

    Raises
    ------
    ValueError
        If ``zones`` lacks a zone of ``zone_of_road`` (or ``"other"``, when a road is not in
        it), or ``dt`` is None for a table of fewer than two times.
    """
    cols = {k: np.asarray(table[k]) for k in ("t", "id", "mass", "length", "road", "lane",
                                              "target_lane", "x", "v")}
    run = np.asarray(table["run"]) if "run" in getattr(table, "columns", table) else None
    if zone_of_road is None:
        zones = tuple(zones) if zones is not None else ("all",)
        zone = np.zeros(cols["t"].size, np.int64)
    else:
        zones = tuple(zones) if zones is not None else tuple(
            dict.fromkeys([*zone_of_road.values(), "other"]))
        index = {z: k for k, z in enumerate(zones)}
        missing = {z for z in zone_of_road.values() if z not in index}
        if missing or ("other" not in index and not set(np.unique(cols["road"])) <= set(
                zone_of_road)):
            raise ValueError(f"zones {zones} must hold every zone of zone_of_road and 'other'")
        zone = np.array([index[zone_of_road.get(str(r), "other")] for r in cols["road"]],
                        np.int64) if cols["road"].size else np.zeros(0, np.int64)
    acc = SafetyAccumulator(zones, **thresholds)
    t = cols["t"].astype(float)
    times, start = np.unique(t, return_index=True)
    if dt is None:
        if times.size < 2:
            raise ValueError("dt must be given for a table with fewer than two time steps")
        dt = float(np.median(np.diff(times)))
    order = np.argsort(t, kind="stable")
    bounds = np.searchsorted(t[order], times, side="left")
    bounds = np.append(bounds, t.size)
    for k, tk in enumerate(times):
        rows = order[bounds[k]:bounds[k + 1]]
        acc.update_vehicles(float(tk), dt, cols["id"][rows], cols["road"][rows],
                            cols["lane"][rows], cols["x"][rows], cols["v"][rows],
                            cols["mass"][rows], cols["length"][rows],
                            target_lane=cols["target_lane"][rows], zone=zone[rows],
                            run=None if run is None else run[rows])
    return acc
