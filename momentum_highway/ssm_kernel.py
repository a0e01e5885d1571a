"""The arithmetic of one step of ``momentum_highway.safety.SafetyAccumulator``, compiled.

Why compiled: the accumulator runs after every simulation step of every engine, on arrays of
a few dozen to a few thousand rows. In numpy its sixty-odd array operations per step cost
their call overhead, not their arithmetic: about half of a SUMO run's wall time and a third
of a batch-engine run's went there. One pass in a numba loop does the same sums in
microseconds. The definitions (TTC, DRAC, dv, TET, TIT, injury-weighted exposure) are the
module docstring of ``momentum_highway.safety``; this module only evaluates them, and is
the only place they are evaluated per step.

Floating-point operations follow the numpy formulation they replace term by term (the same
products and sums in the same order); the logistic's ``exp`` may differ from numpy's SIMD
``exp`` in the last bit.

``vehicle_step`` (and ``vehicle_step_rows`` for compiled callers) is a whole one-run step from
one row per vehicle: the checks of ``check_vehicle_rows``, the rows and leaders of
``safety.following_pairs`` (a stable merge sort by road, lane, x and id: lexsort's order) and
``step_rows``, in one call, for callers that step one run every frame (the wrappers).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from momentum_highway.injury import InjuryCurve
from momentum_highway.units import MPH

__all__ = ["StepRows", "accumulate_step", "check_vehicle_rows", "curve_coefficients",
           "lane_order", "leaders_in_order", "step_rows", "vehicle_rows", "vehicle_step",
           "vehicle_step_rows"]


def curve_coefficients(curve: InjuryCurve) -> tuple[float, float, float]:
    """(b0, b1 per mph, validity limit in m/s; inf: none) of an injury curve, for the kernel."""
    limit = math.inf if curve.dv_valid_max is None else float(curve.dv_valid_max)
    return float(curve.b0), float(curve.b1), limit


@numba.njit(cache=True, inline="always")
def injury_probability(dv: float, b0: float, b1: float, limit: float) -> float:
    """``InjuryCurve.probability`` for dv > 0 (0 otherwise: no collision course)."""
    if not dv > 0.0:
        return 0.0
    if dv > limit:
        return math.nan
    z = b0 + b1 * (dv / MPH)
    ez = math.exp(-abs(z))
    return 1.0 / (1.0 + ez) if z >= 0.0 else ez / (1.0 + ez)


@numba.njit(cache=True)
def _step(n, f, ld, gap, vf, vl, mf, ml, row_zone, counts_time, slot, zone, dt, ttc_threshold,
          drac_threshold, frontal, rear, time_s, tet_s, tit_s2, inj_self_s, inj_other_s, inj_received_s,
          min_ttc, max_drac, last_ttc):  # pragma: no cover - compiled
    rows = f.size
    ttc, dr, closing = np.empty(rows), np.empty(rows), np.empty(rows)
    dv_f, dv_l = np.empty(rows), np.empty(rows)
    conflicts = np.empty(rows, np.int64)
    work = np.empty((5, n))
    leader_zone = np.empty(n, np.int64)
    n_conflicts = step_rows(rows, n, f, ld, gap, vf, vl, mf, ml, row_zone, counts_time, slot,
                            zone, dt, ttc_threshold, drac_threshold, frontal, rear, time_s,
                            tet_s, tit_s2, inj_self_s, inj_other_s, inj_received_s, min_ttc,
                            max_drac, last_ttc, ttc, dr, closing, dv_f, dv_l, conflicts, work,
                            leader_zone)
    return ttc, dr, closing, dv_f, dv_l, conflicts[:n_conflicts]


@numba.njit(cache=True, error_model="numpy")  # no division by zero can occur: no checks
def step_rows(rows, n, f, ld, gap, vf, vl, mf, ml, row_zone, counts_time, slot, zone, dt,
              ttc_threshold, drac_threshold, frontal, rear, time_s, tet_s, tit_s2, inj_self_s,
              inj_other_s, inj_received_s, min_ttc, max_drac, last_ttc, ttc, dr, closing, dv_f,
              dv_l, conflicts, work, leader_zone):  # pragma: no cover - compiled
    """One step, allocation-free (for compiled callers, e.g. the batch engine's frame): the
    first ``rows`` pair rows and ``n`` vehicles of the arrays; per-row results written to
    ``ttc, dr, closing, dv_f, dv_l`` and the conflict rows to ``conflicts`` (their number is
    returned); ``work`` (5 x >= n floats) and ``leader_zone`` (>= n ints) are scratch."""
    ttc_min, dr_max, dvf_max, dvl_max, received = work[0], work[1], work[2], work[3], work[4]
    for j in range(n):
        ttc_min[j] = np.inf
        dr_max[j] = np.nan
        dvf_max[j] = 0.0
        dvl_max[j] = 0.0
        received[j] = 0.0
        leader_zone[j] = 0
    for k in range(rows):
        has = ld[k] >= 0
        ok = has and gap[k] > 0.0
        c = vf[k] - vl[k]
        closing[k] = c
        if ok and c > 0.0:
            ttc[k] = gap[k] / c
        elif has and not ok:
            ttc[k] = np.nan
        else:
            ttc[k] = np.inf
        cl = max(c, 0.0)
        share_f = ml[k] / (mf[k] + ml[k])
        if ok:
            dr[k] = cl * cl / (2.0 * gap[k])
            dv_f[k] = share_f * cl
            dv_l[k] = (1.0 - share_f) * cl
        else:
            dr[k] = np.nan
            dv_f[k] = 0.0
            dv_l[k] = 0.0
        i = f[k]
        t_row = np.inf if np.isnan(ttc[k]) else ttc[k]
        if t_row < ttc_min[i]:
            ttc_min[i] = t_row
        if not np.isnan(dr[k]) and (np.isnan(dr_max[i]) or dr[k] > dr_max[i]):
            dr_max[i] = dr[k]
        if dv_f[k] > dvf_max[i]:
            dvf_max[i] = dv_f[k]
        if dv_l[k] > dvl_max[i]:
            dvl_max[i] = dv_l[k]
        if has:
            leader_zone[ld[k]] = row_zone[k]
            if dv_l[k] > received[ld[k]]:
                received[ld[k]] = dv_l[k]
    for j in range(n):
        if not counts_time[j]:
            continue
        s, z = slot[j], zone[j]
        tm = ttc_min[j]
        time_s[s, z] += dt
        if tm < ttc_threshold:
            tet_s[s, z] += dt
            tit_s2[s, z] += (ttc_threshold - tm) * dt
        if tm < min_ttc[s, z]:
            min_ttc[s, z] = tm
        if not np.isnan(dr_max[j]) and (np.isnan(max_drac[s, z]) or dr_max[j] > max_drac[s, z]):
            max_drac[s, z] = dr_max[j]
        last_ttc[s] = tm
        inj_self_s[s, z] += injury_probability(dvf_max[j], frontal[0], frontal[1], frontal[2]) * dt
        inj_other_s[s, z] += injury_probability(dvl_max[j], rear[0], rear[1], rear[2]) * dt
    for j in range(n):
        if received[j] > 0.0:
            inj_received_s[slot[j], leader_zone[j]] += injury_probability(
                received[j], rear[0], rear[1], rear[2]) * dt
    n_conflicts = 0
    for k in range(rows):
        if ld[k] >= 0 and (ttc[k] < ttc_threshold or dr[k] > drac_threshold):
            conflicts[n_conflicts] = k
            n_conflicts += 1
    return n_conflicts


class StepRows:
    """Per-row results of one step (the rows of the pair arrays), for the conflict events:
    ``conflicts`` are the rows in conflict (TTC or DRAC past its threshold), in row order."""

    __slots__ = ("closing", "conflicts", "drac", "dv_follower", "dv_leader", "ttc")

    def __init__(self, ttc, drac, closing, dv_follower, dv_leader, conflicts) -> None:
        self.ttc, self.drac, self.closing = ttc, drac, closing
        self.dv_follower, self.dv_leader = dv_follower, dv_leader
        self.conflicts = conflicts


def accumulate_step(n: int, follower: np.ndarray, leader: np.ndarray, gap: np.ndarray,
                    v_follower: np.ndarray, v_leader: np.ndarray, m_follower: np.ndarray,
                    m_leader: np.ndarray, row_zone: np.ndarray, counts_time: np.ndarray,
                    slot: np.ndarray, zone: np.ndarray, dt: float, ttc_threshold: float,
                    drac_threshold: float, frontal: tuple[float, float, float], rear: tuple[float, float, float],
                    stats: dict[str, np.ndarray], min_ttc: np.ndarray, max_drac: np.ndarray,
                    last_ttc: np.ndarray) -> StepRows:
    """Add one step of ``n`` vehicles to the per-(slot, zone) totals, in place.

    Pair rows: ``follower``/``leader`` are vehicle indices in ``[0, n)`` (``leader = -1``:
    none), with the row's ``gap`` (m), speeds, masses and zone (the follower's). Vehicles:
    ``counts_time`` (bool) marks those whose time on the road counts this step, ``slot`` their
    row in the totals, ``zone`` their zone. ``frontal``/``rear``: ``curve_coefficients``.
    ``stats``: the accumulator's ``time_s, tet_s, tit_s2, inj_self_s, inj_other_s,
    inj_received_s`` arrays of shape (slots, zones).
    """
    i64 = lambda a: np.ascontiguousarray(a, np.int64)  # noqa: E731
    f64 = lambda a: np.ascontiguousarray(a, np.float64)  # noqa: E731
    out = _step(int(n), i64(follower), i64(leader), f64(gap), f64(v_follower), f64(v_leader),
                f64(m_follower), f64(m_leader), i64(row_zone),
                np.ascontiguousarray(counts_time, np.bool_), i64(slot), i64(zone), float(dt),
                float(ttc_threshold), float(drac_threshold), f64(frontal), f64(rear), stats["time_s"], stats["tet_s"],
                stats["tit_s2"], stats["inj_self_s"], stats["inj_other_s"],
                stats["inj_received_s"], min_ttc, max_drac, last_ttc)
    return StepRows(*out)


@numba.njit(cache=True)
def _lane_key(run, road, lane, x):  # pragma: no cover - compiled
    n = x.size
    x_min, x_max = np.inf, -np.inf
    lane_min, lane_max, road_max = lane[0], lane[0], road[0]
    for k in range(n):
        x_min = min(x_min, x[k])
        x_max = max(x_max, x[k])
        lane_min = min(lane_min, lane[k])
        lane_max = max(lane_max, lane[k])
        road_max = max(road_max, road[k])
    span = 2.0 ** math.ceil(math.log2(x_max - x_min + 1.0))
    n_lanes = lane_max - lane_min + 1
    key = np.empty(n)
    group_max = 0
    for k in range(n):
        group = (run[k] * (road_max + 1) + road[k]) * n_lanes + (lane[k] - lane_min)
        group_max = max(group_max, group)
        key[k] = group * span + (x[k] - x_min)
    return key, (group_max + 1) * span < 2.0 ** 52


@numba.njit(cache=True)
def _distinct_in_order(key, order):  # pragma: no cover - compiled
    for k in range(1, order.size):
        if key[order[k]] == key[order[k - 1]]:
            return False
    return True


def lane_order(run: np.ndarray, road: np.ndarray, lane: np.ndarray, x: np.ndarray,
               ids: np.ndarray) -> np.ndarray:
    """``np.lexsort((ids, x, lane, road, run))`` (int arrays, ``road`` codes from 0, float x).

    One sort of a composite key (the (run, road, lane) group, then x within it; numpy's sort,
    three times faster than a compiled one for thousands of rows); where two keys are equal
    (the same x on one lane, or x closer than the key's resolution) the exact lexsort decides,
    so the order is always lexsort's.
    """
    if x.size < 2:
        return np.lexsort((ids, x, lane, road, run))
    key, fits = _lane_key(np.ascontiguousarray(run, np.int64),
                          np.ascontiguousarray(road, np.int64),
                          np.ascontiguousarray(lane, np.int64),
                          np.ascontiguousarray(x, np.float64))
    order = np.argsort(key)
    if fits and _distinct_in_order(key, order):
        return order
    return np.lexsort((ids, x, lane, road, run))


def leaders_in_order(order: np.ndarray, member: np.ndarray, run: np.ndarray,
                     road: np.ndarray, lane: np.ndarray, x: np.ndarray,
                     length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For rows sorted by ``order`` (lane groups, then x): each row's leader (the next row of
    its group, as an index into ``member``'s vehicles; -1 none) and the bumper-to-bumper gap
    to it (NaN without a leader). ``x``/``length`` are per vehicle, the rest per row."""
    i64 = lambda a: np.ascontiguousarray(a, np.int64)  # noqa: E731
    return _leaders(i64(order), i64(member), i64(run), i64(road), i64(lane),
                    np.ascontiguousarray(x, np.float64), np.ascontiguousarray(length, np.float64))


@numba.njit(cache=True)
def _leaders(order, member, run, road, lane, x, length):  # pragma: no cover - compiled
    rows = order.size
    leader = np.full(rows, -1, np.int64)
    gap = np.full(rows, np.nan)
    for k in range(rows - 1):
        a, b = order[k], order[k + 1]
        if run[a] == run[b] and road[a] == road[b] and lane[a] == lane[b]:
            fa, lb = member[a], member[b]
            leader[a] = lb
            gap[a] = x[lb] - x[fa] - 0.5 * (length[fa] + length[lb])
    return leader, gap


@numba.njit(cache=True)
def _vehicle_rows(f, ld, v, m, zone):  # pragma: no cover - compiled
    rows = f.size
    vf, vl, mf, ml = np.empty(rows), np.empty(rows), np.empty(rows), np.empty(rows)
    rz = np.empty(rows, np.int64)
    for k in range(rows):
        vf[k], mf[k], rz[k] = v[f[k]], m[f[k]], zone[f[k]]
        if ld[k] >= 0:
            vl[k], ml[k] = v[ld[k]], m[ld[k]]
        else:  # no leader: not closing, and a mass that keeps the shares finite
            vl[k], ml[k] = vf[k], 1.0
    return vf, vl, mf, ml, rz


def vehicle_rows(follower: np.ndarray, leader: np.ndarray, v: np.ndarray, mass: np.ndarray,
                 zone: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per pair row, from per-vehicle arrays: the follower's and leader's speed and mass and
    the follower's zone (a row without a leader gets the follower's speed and mass 1)."""
    i64 = lambda a: np.ascontiguousarray(a, np.int64)  # noqa: E731
    return _vehicle_rows(i64(follower), i64(leader), np.ascontiguousarray(v, np.float64),
                         np.ascontiguousarray(mass, np.float64), i64(zone))


@numba.njit(cache=True)
def _first_bad(x, v, mass, length):  # pragma: no cover - compiled
    for k in range(x.size):
        if not math.isfinite(x[k]):
            return 1
        if not math.isfinite(v[k]):
            return 2
        if not mass[k] > 0.0:
            return 3
        if not (length[k] > 0.0 and math.isfinite(length[k])):
            return 4
    return 0


#: What ``check_vehicle_rows`` reports, by the code of ``_first_bad``.
BAD_ROWS = {1: "x must be finite", 2: "v must be finite", 3: "mass must be > 0",
             4: "length must be finite and > 0"}


def check_vehicle_rows(x: np.ndarray, v: np.ndarray, mass: np.ndarray,
                       length: np.ndarray) -> None:
    """Raise ValueError naming the first of x, v, mass, length with a bad value (one pass)."""
    f64 = lambda a: np.ascontiguousarray(a, np.float64)  # noqa: E731
    code = _first_bad(f64(x), f64(v), f64(mass), f64(length))
    if code:
        raise ValueError(BAD_ROWS[code])


@numba.njit(cache=True, inline="always")
def _row_before(a, b, road, lane, x, ids):  # pragma: no cover - compiled
    """Whether row ``a`` sorts strictly before row ``b`` by (road, lane, x, id)."""
    if road[a] != road[b]:
        return road[a] < road[b]
    if lane[a] != lane[b]:
        return lane[a] < lane[b]
    if x[a] != x[b]:
        return x[a] < x[b]
    return ids[a] < ids[b]


@numba.njit(cache=True)
def _sorted_rows(road, lane, x, ids):  # pragma: no cover - compiled
    """``np.lexsort((ids, x, lane, road))``: a stable bottom-up merge sort of the row indices
    (finite x), so equal keys keep their row order as lexsort's stable sort does."""
    n = x.size
    order = np.arange(n)
    spare = np.empty(n, np.int64)
    width = 1
    while width < n:
        for lo in range(0, n, 2 * width):
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            i, j, k = lo, mid, lo
            while i < mid and j < hi:
                if _row_before(order[j], order[i], road, lane, x, ids):
                    spare[k] = order[j]
                    j += 1
                else:
                    spare[k] = order[i]
                    i += 1
                k += 1
            while i < mid:
                spare[k] = order[i]
                i += 1
                k += 1
            while j < hi:
                spare[k] = order[j]
                j += 1
                k += 1
        order, spare = spare, order
        width *= 2
    return order


@numba.njit(cache=True)
def vehicle_step_rows(ids, road, lane, target_lane, x, v, mass, length, slot, dt, ttc_threshold,
                      drac_threshold, frontal, rear, time_s, tet_s, tit_s2, inj_self_s,
                      inj_other_s, inj_received_s, min_ttc, max_drac, last_ttc
                      ):  # pragma: no cover - compiled
    """``vehicle_step`` for compiled callers (the wrappers' frame kernel): the same arguments,
    with the totals as separate arrays."""
    n = x.size
    bad = _first_bad(x, v, mass, length)
    if bad:
        return bad, np.empty(0, np.int64), np.empty(0, np.int64), np.empty((8, 0))
    # Rows: every vehicle on its lane, then each vehicle changing lanes on its target lane.
    rows = n
    for i in range(n):
        if target_lane[i] >= 0 and target_lane[i] != lane[i]:
            rows += 1
    member = np.empty(rows, np.int64)
    row_lane = np.empty(rows, np.int64)
    for i in range(n):
        member[i] = i
        row_lane[i] = lane[i]
    k = n
    for i in range(n):
        if target_lane[i] >= 0 and target_lane[i] != lane[i]:
            member[k] = i
            row_lane[k] = target_lane[i]
            k += 1
    row_run = np.zeros(rows, np.int64)
    row_road = np.empty(rows, np.int64)
    row_x = np.empty(rows)
    row_id = np.empty(rows, np.int64)
    for k in range(rows):
        row_road[k] = road[member[k]]
        row_x[k] = x[member[k]]
        row_id[k] = ids[member[k]]
    order = _sorted_rows(row_road, row_lane, row_x, row_id)
    leader, gap = _leaders(order, member, row_run, row_road, row_lane, x, length)
    zone = np.zeros(n, np.int64)
    vf, vl, mf, ml, rz = _vehicle_rows(member, leader, v, mass, zone)
    ttc, dr, closing = np.empty(rows), np.empty(rows), np.empty(rows)
    dv_f, dv_l = np.empty(rows), np.empty(rows)
    conflicts = np.empty(rows, np.int64)
    n_conflicts = step_rows(rows, n, member, leader, gap, vf, vl, mf, ml, rz, np.ones(n, np.bool_),
                            slot, zone, dt, ttc_threshold, drac_threshold, frontal, rear, time_s,
                            tet_s, tit_s2, inj_self_s, inj_other_s, inj_received_s, min_ttc,
                            max_drac, last_ttc, ttc, dr, closing, dv_f, dv_l, conflicts,
                            np.empty((5, n)), np.empty(n, np.int64))
    follower_id = np.empty(n_conflicts, np.int64)
    leader_id = np.empty(n_conflicts, np.int64)
    values = np.empty((8, n_conflicts))
    for c in range(n_conflicts):
        k = conflicts[c]
        follower_id[c] = ids[member[k]]
        leader_id[c] = ids[leader[k]]
        values[0, c], values[1, c], values[2, c] = ttc[k], dr[k], closing[k]
        values[3, c], values[4, c] = mf[k], ml[k]
        values[5, c], values[6, c] = dv_f[k], dv_l[k]
        values[7, c] = rz[k]
    return 0, follower_id, leader_id, values


def vehicle_step(ids: np.ndarray, road: np.ndarray, lane: np.ndarray, target_lane: np.ndarray,
                 x: np.ndarray, v: np.ndarray, mass: np.ndarray, length: np.ndarray,
                 slot: np.ndarray, dt: float, ttc_threshold: float, drac_threshold: float,
                 frontal: np.ndarray, rear: np.ndarray, stats: dict[str, np.ndarray],
                 min_ttc: np.ndarray, max_drac: np.ndarray, last_ttc: np.ndarray
                 ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """One step of one run in one zone from one row per vehicle, in one compiled pass: the
    checks of ``check_vehicle_rows``, the following pairs of
    ``momentum_highway.safety.following_pairs`` (the same rows, the same leaders) and the
    sums of ``accumulate_step``, added in place to the totals of ``slot``.

    The arrays must already have their kernel types (C-contiguous int64 ``ids``, ``road``,
    ``lane``, ``target_lane`` (< 0 or equal to ``lane``: not changing lanes) and ``slot``;
    float64 ``x``, ``v``, ``mass``, ``length``, ``frontal``, ``rear``); ids unique. Returns
    (0, or the ``BAD_ROWS`` code of the first bad input; the conflict rows' follower ids,
    leader ids, and an (8, conflicts) array of their ttc, drac, closing speed, follower
    and leader masses, dv_follower, dv_leader and zone).
    """
    return vehicle_step_rows(ids, road, lane, target_lane, x, v, mass, length, slot, dt,
                             ttc_threshold, drac_threshold, frontal, rear, stats["time_s"],
                             stats["tet_s"], stats["tit_s2"], stats["inj_self_s"],
                             stats["inj_other_s"], stats["inj_received_s"], min_ttc, max_drac,
                             last_ttc)
