"""The arithmetic of one step of :class:`momentum_highway.safety.SafetyAccumulator`, compiled.

Why compiled: the accumulator runs after every simulation step of every engine, on arrays of
a few dozen to a few thousand rows. In numpy its sixty-odd array operations per step cost
their call overhead, not their arithmetic: about half of a SUMO run's wall time and a third
of a batch-engine run's went there. One pass in a numba loop does the same sums in
microseconds. The definitions (TTC, DRAC, dv, TET, TIT, injury-weighted exposure) are the
module docstring of :mod:`momentum_highway.safety`; this module only evaluates them, and is
the only place they are evaluated per step.

Floating-point operations follow the numpy formulation they replace term by term (the same
products and sums in the same order); the logistic's ``exp`` may differ from numpy's SIMD
``exp`` in the last bit.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from momentum_highway.injury import InjuryCurve
from momentum_highway.units import MPH

__all__ = ["StepRows", "accumulate_step", "curve_coefficients"]


def curve_coefficients(curve: InjuryCurve) -> tuple[float, float, float]:
    """(b0, b1 per mph, validity limit in m/s; inf: none) of an injury curve, for the kernel."""
    limit = math.inf if curve.dv_valid_max is None else float(curve.dv_valid_max)
    return float(curve.b0), float(curve.b1), limit


@numba.njit(cache=True, inline="always")
def _probability(dv: float, b0: float, b1: float, limit: float) -> float:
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
          frontal, rear, time_s, tet_s, tit_s2, inj_self_s, inj_other_s, inj_received_s,
          min_ttc, max_drac, last_ttc):  # pragma: no cover - compiled
    rows = f.size
    ttc = np.empty(rows)
    dr = np.empty(rows)
    closing = np.empty(rows)
    dv_f = np.empty(rows)
    dv_l = np.empty(rows)
    ttc_min = np.full(n, np.inf)
    dr_max = np.full(n, np.nan)
    dvf_max = np.zeros(n)
    dvl_max = np.zeros(n)
    received = np.zeros(n)
    leader_zone = np.zeros(n, np.int64)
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
        inj_self_s[s, z] += _probability(dvf_max[j], frontal[0], frontal[1], frontal[2]) * dt
        inj_other_s[s, z] += _probability(dvl_max[j], rear[0], rear[1], rear[2]) * dt
    for j in range(n):
        if received[j] > 0.0:
            inj_received_s[slot[j], leader_zone[j]] += _probability(
                received[j], rear[0], rear[1], rear[2]) * dt
    return ttc, dr, closing, dv_f, dv_l


class StepRows:
    """Per-row results of one step (the rows of the pair arrays), for the conflict events."""

    __slots__ = ("closing", "drac", "dv_follower", "dv_leader", "ttc")

    def __init__(self, ttc, drac, closing, dv_follower, dv_leader) -> None:
        self.ttc, self.drac, self.closing = ttc, drac, closing
        self.dv_follower, self.dv_leader = dv_follower, dv_leader


def accumulate_step(n: int, follower: np.ndarray, leader: np.ndarray, gap: np.ndarray,
                    v_follower: np.ndarray, v_leader: np.ndarray, m_follower: np.ndarray,
                    m_leader: np.ndarray, row_zone: np.ndarray, counts_time: np.ndarray,
                    slot: np.ndarray, zone: np.ndarray, dt: float, ttc_threshold: float,
                    frontal: tuple[float, float, float], rear: tuple[float, float, float],
                    stats: dict[str, np.ndarray], min_ttc: np.ndarray, max_drac: np.ndarray,
                    last_ttc: np.ndarray) -> StepRows:
    """Add one step of ``n`` vehicles to the per-(slot, zone) totals, in place.

    Pair rows: ``follower``/``leader`` are vehicle indices in ``[0, n)`` (``leader = -1``:
    none), with the row's ``gap`` (m), speeds, masses and zone (the follower's). Vehicles:
    ``counts_time`` (bool) marks those whose time on the road counts this step, ``slot`` their
    row in the totals, ``zone`` their zone. ``frontal``/``rear``: :func:`curve_coefficients`.
    ``stats``: the accumulator's ``time_s, tet_s, tit_s2, inj_self_s, inj_other_s,
    inj_received_s`` arrays of shape (slots, zones).
    """
    out = _step(int(n), follower.astype(np.int64, copy=False),
                leader.astype(np.int64, copy=False), gap.astype(np.float64, copy=False),
                v_follower.astype(np.float64, copy=False), v_leader.astype(np.float64, copy=False),
                m_follower.astype(np.float64, copy=False), m_leader.astype(np.float64, copy=False),
                row_zone.astype(np.int64, copy=False), counts_time.astype(np.bool_, copy=False),
                slot.astype(np.int64, copy=False), zone.astype(np.int64, copy=False), float(dt),
                float(ttc_threshold), np.asarray(frontal, np.float64),
                np.asarray(rear, np.float64), stats["time_s"], stats["tet_s"], stats["tit_s2"],
                stats["inj_self_s"], stats["inj_other_s"], stats["inj_received_s"], min_ttc,
                max_drac, last_ttc)
    return StepRows(*out)
