"""The batch engine's frame, compiled: every vehicle of every run, ``n_frames`` frames per call.

``momentum_highway.engines.batch._BatchRun`` holds the state of its runs as runs x slots
arrays; ``advance`` moves them through the frames of one control period (entries, exits,
the gate and the speed process happen between calls, once per period, in Python). The model is
the batch engine's (its module docstring): IDM with the jam distance bumper to bumper, MOBIL
with its safety and gain checks and the politeness term, the abort of a lane change, the
first-order lateral motion, the lane bookkeeping, collisions. Every expression is the numpy
frame's, term by term in the same order, so the numbers are the same to the last bit (no
fastmath, no contraction into fused multiply-adds).

Per run and frame: its vehicles are kept sorted by (s, slot) with an insertion sort that starts
from the previous frame's order (nearly sorted: linear), then dealt into lane groups (group k:
approach lane k + main lane k; group n_lanes + k: approach lane k + alt lane k; an approach
vehicle is in both, a vehicle changing lanes, or whose body still reaches into the next lane,
also in that lane's group). A run reads and writes only its own slots, so its result does not
depend on the batch it is in nor on the number of threads: ``advance`` runs without the
GIL on a range of runs, and the engine gives disjoint ranges to its threads (plain Python
threads: no numba threading layer, fork-safe, one compiled kernel for any batch).

After each frame, the run's surrogate safety measures: the rows of
``SafetyAccumulator.update_vehicles`` (each vehicle on its lane, a vehicle changing lanes also
on its target lane, leaders by x on each road and lane), then the arithmetic of
``ssm_kernel.step_rows`` (written out in the frame, term by term) into the accumulator's
totals; the step's conflict rows go back to Python for the events. When a run records
trajectories, what the table needs (road, lane, target lane, s, v, acceleration,
lateral speed after the frame) is written to ``out`` arrays of (frames, runs, slots).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from momentum_highway.ssm_kernel import injury_probability

__all__ = ["P_NAMES", "SLOT_KEYS", "advance", "approach_clearance", "place_entries",
           "road_counts"]

APPROACH, MAIN, ALT = 0, 1, 2
#: the order of the IDM/MOBIL constants in the parameter vector ``P``
P_NAMES = ("comfort_acc_max", "comfort_acc_min", "acc_max", "time_wanted", "delta",
           "jam_distance", "politeness", "min_acc_gain", "max_braking_imposed",
           "lane_change_delay", "kp_lateral")
_CAM, _CMIN, _AMAX, _TW, _DELTA, _JAM, _POL, _GAIN, _BRAKE, _DELAY, _KP = range(11)
#: the per-vehicle arrays of ``_BatchRun.state``, in its first axis' order
SLOT_KEYS = ("kind", "s", "y", "v", "v0", "lane", "tlane", "route", "timer", "vid",
             "arrival", "t_enter", "risk_self", "risk_other", "lane_changes", "crashed",
             "compliant", "seen_mass", "lat_v",
             # v* followed (NaN: no advice) and how it acts (momentum_highway.actuation)
             "vref",
             # the vehicle's row in the safety accumulator (-1: not registered yet)
             "ssm_slot")
(_KIND, _S, _Y, _V, _V0, _LANE, _TLANE, _ROUTE, _TIMER, _VID, _ARRIVAL, _T_ENTER, _RISK_SELF,
 _RISK_OTHER, _LANE_CHANGES, _CRASHED, _COMPLIANT, _SEEN_MASS, _LAT_V, _VREF,
 _SSM_SLOT) = range(len(SLOT_KEYS))


@numba.njit(cache=True, error_model="numpy")
def _not_zero(x):  # pragma: no cover - compiled
    if abs(x) > 1e-2:
        return x
    return 1e-2 if x >= 0 else -1e-2


@numba.njit(cache=True, error_model="numpy")
def _gap(v_ego, v_front, len_ego, len_front, jam, tw, two_sqrt_ab):  # pragma: no cover
    """``batch.desired_gap``."""
    return jam + 0.5 * (len_ego + len_front) + v_ego * tw + v_ego * (v_ego - v_front) / two_sqrt_ab


@numba.njit(cache=True, error_model="numpy")
def _free(v_ego, v0_ego, cam, delta):  # pragma: no cover - compiled
    """The free-road term of ``batch.idm_acceleration`` (the same for any front vehicle: one
    per vehicle and frame)."""
    ratio = max(v_ego, 0.0) / abs(_not_zero(v0_ego))
    if delta == 4.0:
        r2 = ratio * ratio
        powered = r2 * r2
    else:
        powered = ratio ** delta
    return cam * (1.0 - powered)


@numba.njit(cache=True, error_model="numpy")
def _idm(free, v_ego, distance, v_front, len_ego, len_front, cam, jam, tw, two_sqrt_ab
         ):  # pragma: no cover - compiled
    """``batch.idm_acceleration`` of one vehicle from its free-road term ``free``
    (``distance`` inf: no front vehicle)."""
    if not math.isfinite(distance):
        return free - 0.0
    g = _gap(v_ego, v_front, len_ego, len_front, jam, tw, two_sqrt_ab) / _not_zero(distance)
    return free - cam * (g * g)


@numba.njit(cache=True, error_model="numpy")
def _sort_by_s(ordr, s, n):  # pragma: no cover - compiled
    """``ordr[:n]`` sorted by (s, slot) in place: an insertion sort, nearly free on the last
    frame's order."""
    for i in range(1, n):
        k = ordr[i]
        sk = s[k]
        j = i - 1
        while j >= 0 and (s[ordr[j]] > sk or (s[ordr[j]] == sk and ordr[j] > k)):
            ordr[j + 1] = ordr[j]
            j -= 1
        ordr[j + 1] = k


@numba.njit(cache=True, error_model="numpy")
def _run_frames(r0, r1, n_frames, dt, P, valid, kind_f, s_a, y_a, v_a, v0_a, lane_a, tlane_a,
                route_a, timer_a, latv_a, vref_a, lc_a, crashed_a, tenter_a, times, lanes,
                limit, k_len, k_wid, k_vmax, k_cap_sin, approach_length, lane_width,
                actuation, count_straddlers, order, n_order, crashes, crashes_on_main,
                record, out_road, out_lane, out_tlane, out_s, out_v, out_acc, out_latv,
                vid_a, ssm_slot_a, k_mass, ssm, ttc_threshold, drac_threshold, frontal, rear,
                conf, n_conf, bad):  # pragma: no cover - compiled
    n_slots = valid.shape[1]
    nl = lanes.max()
    n_groups = 2 * nl
    two_sqrt_ab = 2.0 * np.sqrt(-P[_CAM] * P[_CMIN])
    half_w = lane_width / 2
    b_ = -P[_CMIN]
    cam, jam, tw, delta = P[_CAM], P[_JAM], P[_TW], P[_DELTA]
    pol = P[_POL]
    # the loop's constants as scalars (a load from P after a store to any array is redone:
    # numba's arrays may alias)
    delay, brake, gain_min, amax, kp = P[_DELAY], P[_BRAKE], P[_GAIN], P[_AMAX], P[_KP]
    neg_brake, neg_amax = -brake, -amax
    # Scratch, as wide as the batch's slots, allocated once for the range of runs (per run
    # its forty-odd allocations cost more than a frame of its vehicles), as the rows of a
    # few blocks (an allocation each: for a small batch they were a tenth of the call).
    ib = np.empty((16, n_slots), np.int64)
    fb = np.empty((12, n_slots))
    kind, road, lane, tlane, lead = ib[0], ib[1], ib[2], ib[3], ib[4]
    pos1 = ib[5]  # index in its own lane's group
    pos2 = ib[6]  # in its second group (alt chain / target lane), -1
    g1, g2 = ib[7], ib[8]
    length, width, v0c, acc, free = fb[0], fb[1], fb[2], fb[3], fb[4]
    flags = np.zeros((2, n_slots), np.bool_)
    seen, changing = flags[0], flags[1]
    gm = np.empty((n_groups, n_slots), np.int64)  # each lane group's vehicles, by s
    gc = np.zeros(n_groups, np.int64)
    # the safety measures' rows: primary rows in slot order, then target-lane rows
    loc = ib[9]  # the vehicle's index among the run's, in slot order
    slot_of, new_road, zone_v, slot_v, extra_row, lzone = (ib[10], ib[11], ib[12], ib[13],
                                                           ib[14], ib[15])
    last_row = np.empty(3 * nl, np.int64)
    x, m_v = fb[5], fb[6]
    rb = np.empty((2, 2 * n_slots), np.int64)
    row_f, row_l = rb[0], rb[1]
    row_gap = np.empty(2 * n_slots)
    ttc_min, dr_max, dvf_max, dvl_max, received = fb[7], fb[8], fb[9], fb[10], fb[11]
    fr0, fr1, fr2 = frontal[0], frontal[1], frontal[2]
    re0, re1, re2 = rear[0], rear[1], rear[2]
    (time_s, tet_s, tit_s2, inj_self_s, inj_other_s, inj_received_s, min_ttc, max_drac,
     last_ttc) = ssm
    for r in range(r0, r1):
        # --- the run's vehicles: yesterday's order, minus those gone, plus the new ones
        seen[:] = False
        ordr = order[r]
        n = 0
        for i in range(n_order[r]):
            k = ordr[i]
            if k < n_slots and valid[r, k] and not seen[k]:
                seen[k] = True
                ordr[n] = k
                n += 1
        for k in range(n_slots):
            if valid[r, k] and not seen[k]:
                ordr[n] = k
                n += 1
        n_order[r] = n
        n_conf[r] = 0
        if n == 0:
            continue
        s, y, v = s_a[r], y_a[r], v_a[r]
        for i in range(n):
            k = ordr[i]
            kind[k] = int(kind_f[r, k])
            length[k] = k_len[kind[k]]
            width[k] = k_wid[kind[k]]
        j = 0
        for k in range(n_slots):
            if valid[r, k]:
                loc[k] = j
                slot_of[j] = k
                j += 1
        for j in range(n):
            k = slot_of[j]
            m_v[j] = k_mass[int(kind_f[r, k])]
            slot_v[j] = int(ssm_slot_a[r, k])
        for f in range(n_frames):
            # --- sort by (s, slot), from the last frame's order (after the first frame: the
            # order the last frame's safety measures sorted by the same s)
            if f == 0:
                _sort_by_s(ordr, s, n)
            # --- per vehicle: road, lanes, membership
            for g in range(n_groups):
                gc[g] = 0
            for i in range(n):
                k = ordr[i]
                rt = int(route_a[r, k])
                rd = APPROACH if (s[k] < approach_length or rt == 0) else rt
                road[k] = rd
                ln = int(lane_a[r, k])
                tl = int(tlane_a[r, k])
                lane[k], tlane[k] = ln, tl
                v0c[k] = min(max(v0_a[r, k], 0.0), limit[rd])
                n_road = lanes[rd]
                chain = nl if rd == ALT else 0
                offset = y[k] - ln * lane_width
                lv = latv_a[r, k]
                if lv == 0.0:
                    # sin_h = +-0: the same sum, exactly (x 1.0 and + 0.0 are exact)
                    reach = abs(offset) + 0.5 * width[k]
                else:
                    sin_h = min(max(lv / _not_zero(v[k]), -1.0), 1.0)
                    reach = (abs(offset) + 0.5 * width[k] * np.sqrt(1.0 - sin_h * sin_h)
                             + 0.5 * length[k] * abs(sin_h))
                st = -1
                if reach > half_w:
                    st = ln + (1 if offset > 0 else (-1 if offset < 0 else 0))
                    if not (st >= 0 and st < n_road):
                        st = -1
                if tl != ln:
                    sec = tl
                elif count_straddlers:
                    sec = st
                else:
                    sec = -1
                changing[k] = tl != ln
                ga = chain + ln
                g1[k] = ga
                pos1[k] = gc[ga]
                gm[ga, gc[ga]] = k
                gc[ga] += 1
                if rd == APPROACH:
                    gb = nl + ln
                elif sec >= 0:
                    gb = chain + sec
                else:
                    gb = -1
                g2[k] = gb
                if gb >= 0:
                    pos2[k] = gc[gb]
                    gm[gb, gc[gb]] = k
                    gc[gb] += 1
                else:
                    pos2[k] = -1
            # One pass in (s, slot) order for the leaders, the abort, IDM and MOBIL: each
            # reads of the others only what the passes before it wrote (a vehicle's abort
            # and MOBIL change only its own target lane; the vehicles ahead, whose target
            # lanes the abort reads, come later; the followers whose free-road terms MOBIL
            # reads, earlier), so the same numbers as one pass each.
            for i in range(n):
                k = ordr[i]
                # --- leaders: own lane; on the approach, the nearer of the two chains
                ga = g1[k]
                ld = gm[ga, pos1[k] + 1] if pos1[k] + 1 < gc[ga] else -1
                if road[k] == APPROACH:
                    gb = g2[k]
                    la = gm[gb, pos2[k] + 1] if pos2[k] + 1 < gc[gb] else -1
                    d_own = s[ld] if ld >= 0 else math.inf
                    d_alt = s[la] if la >= 0 else math.inf
                    if d_alt < d_own:
                        ld = la
                lead[k] = ld
                # --- abort a lane change when a vehicle ahead changes into the same lane too
                # close
                if changing[k]:
                    for j in range(i + 1, n):
                        a = ordr[j]
                        if changing[a] and road[a] == road[k] and tlane[a] == tlane[k]:
                            dist = s[a] - s[k]
                            dstar = _gap(v[k], v[a], length[k], length[a], jam, tw,
                                         two_sqrt_ab)
                            if dist > 0 and dist < dstar:
                                tlane[k] = lane[k]
                            break
                # --- IDM: the own lane, and the target lane during a change
                fk = _free(v[k], v0c[k], cam, delta)
                free[k] = fk
                ld = lead[k]
                if ld < 0:
                    a_k = fk - 0.0
                else:
                    a_k = _idm(fk, v[k], s[ld] - s[k], v[ld], length[k], length[ld], cam, jam,
                               tw, two_sqrt_ab)
                if tlane[k] != lane[k]:
                    gb = g2[k]
                    tld = gm[gb, pos2[k] + 1] if pos2[k] + 1 < gc[gb] else -1
                    if tld < 0:
                        a_t = fk - 0.0
                    else:
                        a_t = _idm(fk, v[k], s[tld] - s[k], v[tld], length[k], length[tld], cam,
                                   jam, tw, two_sqrt_ab)
                    a_k = min(a_k, a_t)
                acc[k] = a_k
                # --- MOBIL when the timer fires; every vehicle not changing resets it
                fires = (not changing[k]) and timer_a[r, k] > delay
                if fires:
                    timer_a[r, k] = 0.0
                if not (fires and road[k] != APPROACH and abs(v[k]) >= 1.0):
                    continue
                self_a = acc[k]
                new_target = tlane[k]
                ofg = 0.0
                if pol != 0.0:
                    ga = g1[k]
                    of = gm[ga, pos1[k] - 1] if pos1[k] > 0 else -1
                    if of >= 0:
                        ld = lead[k]
                        if ld < 0:
                            a_of = free[of] - 0.0
                        else:
                            a_of = _idm(free[of], v[of], s[ld] - s[of], v[ld], length[of],
                                        length[ld], cam, jam, tw, two_sqrt_ab)
                        ofg = a_of - _idm(free[of], v[of], s[k] - s[of], v[k], length[of],
                                          length[k], cam, jam, tw, two_sqrt_ab)
                chain = nl if road[k] == ALT else 0
                for step in (-1, 1):  # left, then right (the right lane wins if both pass)
                    cand = lane[k] + step
                    if not (cand >= 0 and cand < lanes[road[k]]):
                        continue
                    g = chain + cand
                    n_lead, n_follow = -1, -1
                    sk = s[k]
                    for j in range(gc[g]):
                        e = gm[g, j]
                        if s[e] < sk:
                            n_follow = e
                        elif s[e] > sk:
                            n_lead = e
                            break
                    gap_lead = (s[n_lead] - sk - 0.5 * (length[k] + length[n_lead])
                                if n_lead >= 0 else math.inf)
                    gap_follow = (sk - s[n_follow] - 0.5 * (length[k] + length[n_follow])
                                  if n_follow >= 0 else math.inf)
                    # the checks in turn, each only when the ones before pass (pure
                    # functions: the same decision)
                    if not (gap_lead >= jam and gap_follow >= jam):
                        continue
                    follow_pred = 0.0
                    if n_follow >= 0:
                        follow_pred = _idm(free[n_follow], v[n_follow], sk - s[n_follow], v[k],
                                           length[n_follow], length[k], cam, jam, tw,
                                           two_sqrt_ab)
                    if not follow_pred >= neg_brake:
                        continue
                    if n_lead < 0:
                        a_new = free[k] - 0.0
                    else:
                        a_new = _idm(free[k], v[k], s[n_lead] - sk, v[n_lead], length[k],
                                     length[n_lead], cam, jam, tw, two_sqrt_ab)
                    gain = a_new - self_a
                    if pol != 0.0:
                        nfn = 0.0
                        if n_follow >= 0:
                            if n_lead < 0:
                                nfn = free[n_follow] - 0.0
                            else:
                                nfn = _idm(free[n_follow], v[n_follow], s[n_lead] - s[n_follow],
                                           v[n_lead], length[n_follow], length[n_lead], cam,
                                           jam, tw, two_sqrt_ab)
                        gain = gain + pol * (follow_pred - nfn + ofg)
                    if gain >= gain_min:
                        new_target = cand
                tlane[k] = new_target
            # --- kinematics (highway-env's order: no reversing, the vehicle's maximum, Euler)
            t_now = times[f]
            for i in range(n):
                k = ordr[i]
                a_k = min(max(acc[k], neg_amax), amax)
                vk = v[k]
                if actuation != 0:
                    ref = vref_a[r, k]
                    if not np.isnan(ref):
                        reach_a = (ref - vk) / dt
                        if actuation == 1:
                            bound = max(reach_a, -b_)
                        else:
                            bound = min(max(reach_a, -b_), cam)
                        a_k = min(a_k, bound)
                if vk + a_k * dt < 0.0:
                    a_k = -vk / dt
                vmax = k_vmax[kind[k]]
                if vk > vmax:
                    a_k = min(a_k, vmax - vk)
                speed = abs(vk)
                if road[k] == APPROACH:
                    lat = 0.0
                else:
                    lat_gain = min(kp, speed / length[k])
                    lat_limit = speed * k_cap_sin[kind[k]]
                    lat = min(max(-lat_gain * (y[k] - tlane[k] * lane_width), -lat_limit),
                              lat_limit)
                vv = vk * vk
                if lat == 0.0 and vv >= 1e-300:
                    # sqrt(fl(v * v)) == |v| in binary floating point (v * v normal)
                    s_new = s[k] + speed * dt
                else:
                    s_new = s[k] + np.sqrt(max(vv - lat * lat, 0.0)) * dt
                y_new = y[k] + lat * dt
                v_new = vk + a_k * dt
                rt = int(route_a[r, k])
                nrd = APPROACH if (s_new < approach_length or rt == 0) else rt
                nln = int(math.floor(y_new / lane_width + 0.5))
                nln = min(max(nln, 0), lanes[nrd] - 1)
                if nln != lane[k] and nrd == MAIN:
                    lc_a[r, k] += 1.0
                s[k], y[k], v[k] = s_new, y_new, v_new
                lane_a[r, k] = nln
                tlane_a[r, k] = tlane[k]
                timer_a[r, k] += dt
                latv_a[r, k] = lat
                if nrd == MAIN and np.isnan(tenter_a[r, k]):
                    tenter_a[r, k] = t_now
                new_road[k] = nrd
                if not (math.isfinite(s_new) and math.isfinite(v_new)):
                    bad[r] = 1
                if record:
                    out_road[f, r, k] = nrd
                    out_lane[f, r, k] = nln
                    out_tlane[f, r, k] = tlane[k]
                    out_s[f, r, k] = s_new
                    out_v[f, r, k] = v_new
                    out_acc[f, r, k] = a_k
                    out_latv[f, r, k] = lat
            # --- collisions: neighbours on a lane group (before the move) whose bodies overlap
            for g in range(n_groups):
                for j in range(gc[g] - 1):
                    b, a = gm[g, j], gm[g, j + 1]
                    gap = s[a] - s[b] - 0.5 * (length[a] + length[b])
                    if gap < 0 and abs(y[a] - y[b]) < 0.5 * (width[a] + width[b]):
                        for h in (b, a):
                            if crashed_a[r, h] == 0:
                                crashed_a[r, h] = 1.0
                                crashes[r] += 1
                                if new_road[h] == MAIN:
                                    crashes_on_main[r] += 1
            # --- the safety measures after the frame, as ``SafetyAccumulator.update_vehicles``
            # of the frame's rows (``safety.following_pairs``, then ``ssm_kernel.step_rows``):
            # rows in the numpy feed's order, leaders by x on each (road, lane). Written
            # here, not called: a call with its fifty arguments cost a third of the frame.
            # sort by the new s (the next frame starts from this order)
            _sort_by_s(ordr, s, n)
            rows = n
            for j in range(n):
                k = slot_of[j]
                rd = new_road[k]
                x[j] = s[k] if rd == APPROACH else s[k] - approach_length
                zone_v[j] = 0 if rd == MAIN else 1
                row_f[j] = j
                row_l[j] = -1
                row_gap[j] = np.nan
                extra_row[k] = -1
                tl = tlane[k]
                if tl >= 0 and tl != int(lane_a[r, k]):
                    extra_row[k] = rows
                    row_f[rows] = j
                    row_l[rows] = -1
                    row_gap[rows] = np.nan
                    rows += 1
            for g in range(last_row.size):
                last_row[g] = -1
            for i in range(n):
                k = ordr[i]
                j = loc[k]
                base = new_road[k] * nl
                for h in range(2):
                    if h == 0:
                        g, row = base + int(lane_a[r, k]), j
                    else:
                        row = extra_row[k]
                        if row < 0:
                            break
                        g = base + tlane[k]
                    prev = last_row[g]
                    if prev >= 0:
                        fj = row_f[prev]
                        row_l[prev] = j
                        row_gap[prev] = x[j] - x[fj] - 0.5 * (length[slot_of[fj]] + length[k])
                    last_row[g] = row
            # ``ssm_kernel.step_rows``, inlined (the same arithmetic, term by term): per row,
            # the TTC, DRAC and dv shares; per vehicle, its minimum / maximum over its rows;
            # the conflict rows in row order
            for j in range(n):
                ttc_min[j] = np.inf
                dr_max[j] = np.nan
                dvf_max[j] = 0.0
                dvl_max[j] = 0.0
                received[j] = 0.0
                lzone[j] = 0
            for q in range(rows):
                fj, lj = row_f[q], row_l[q]
                vf, mf, rz = v[slot_of[fj]], m_v[fj], zone_v[fj]
                has = lj >= 0
                if has:
                    vl, ml = v[slot_of[lj]], m_v[lj]
                else:
                    vl, ml = vf, 1.0
                gq = row_gap[q]
                ok = has and gq > 0.0
                c = vf - vl
                if ok and c > 0.0:
                    ttc = gq / c
                elif has and not ok:
                    ttc = np.nan
                else:
                    ttc = np.inf
                cl = max(c, 0.0)
                share_f = ml / (mf + ml)
                if ok:
                    dr = cl * cl / (2.0 * gq)
                    dvf = share_f * cl
                    dvl = (1.0 - share_f) * cl
                else:
                    dr = np.nan
                    dvf = 0.0
                    dvl = 0.0
                t_row = np.inf if np.isnan(ttc) else ttc
                if t_row < ttc_min[fj]:
                    ttc_min[fj] = t_row
                if not np.isnan(dr) and (np.isnan(dr_max[fj]) or dr > dr_max[fj]):
                    dr_max[fj] = dr
                if dvf > dvf_max[fj]:
                    dvf_max[fj] = dvf
                if dvl > dvl_max[fj]:
                    dvl_max[fj] = dvl
                if has:
                    lzone[lj] = rz
                    if dvl > received[lj]:
                        received[lj] = dvl
                    if ttc < ttc_threshold or dr > drac_threshold:
                        i = n_conf[r]
                        n_conf[r] = i + 1
                        crow = conf[r, i]
                        crow[0] = f
                        crow[1] = vid_a[r, slot_of[fj]]
                        crow[2] = vid_a[r, slot_of[lj]]
                        crow[3] = rz
                        crow[4] = ttc
                        crow[5] = dr
                        crow[6] = c
                        crow[7] = mf
                        crow[8] = ml
                        crow[9] = dvf
                        crow[10] = dvl
            for j in range(n):
                sj, z = slot_v[j], zone_v[j]
                tm = ttc_min[j]
                time_s[sj, z] += dt
                if tm < ttc_threshold:
                    tet_s[sj, z] += dt
                    tit_s2[sj, z] += (ttc_threshold - tm) * dt
                if tm < min_ttc[sj, z]:
                    min_ttc[sj, z] = tm
                if not np.isnan(dr_max[j]) and (np.isnan(max_drac[sj, z])
                                                or dr_max[j] > max_drac[sj, z]):
                    max_drac[sj, z] = dr_max[j]
                last_ttc[sj] = tm
                inj_self_s[sj, z] += injury_probability(dvf_max[j], fr0, fr1, fr2) * dt
                inj_other_s[sj, z] += injury_probability(dvl_max[j], re0, re1, re2) * dt
            for j in range(n):
                if received[j] > 0.0:
                    inj_received_s[slot_v[j], lzone[j]] += injury_probability(
                        received[j], re0, re1, re2) * dt


@numba.njit(cache=True, nogil=True, error_model="numpy")
def advance(r0, r1, n_frames, dt, P, valid, kind, s, y, v, v0, lane, tlane, route, timer,
            lat_v, vref, lane_changes, crashed, t_enter, times, lanes, limit, k_len, k_wid,
            k_vmax, k_cap_sin, approach_length, lane_width, actuation, count_straddlers, order,
            n_order, crashes, crashes_on_main, record, out_road, out_lane, out_tlane, out_s,
            out_v, out_acc, out_latv, vid, ssm_slot, k_mass, ssm, ttc_threshold,
            drac_threshold, frontal, rear, conf, n_conf, bad):  # pragma: no cover - compiled
    """``n_frames`` frames of runs ``r0`` to ``r1 - 1`` (in place on the runs x slots state
    arrays). Without the GIL: threads may advance disjoint ranges of runs at once."""
    _run_frames(r0, r1, n_frames, dt, P, valid, kind, s, y, v, v0, lane, tlane, route, timer,
                lat_v, vref, lane_changes, crashed, t_enter, times, lanes, limit, k_len,
                k_wid, k_vmax, k_cap_sin, approach_length, lane_width, actuation,
                count_straddlers, order, n_order, crashes, crashes_on_main, record,
                out_road, out_lane, out_tlane, out_s, out_v, out_acc, out_latv, vid,
                ssm_slot, k_mass, ssm, ttc_threshold, drac_threshold, frontal, rear, conf,
                n_conf, bad)


# ------------------------------------------------------------------- the control tick's counts
@numba.njit(cache=True, error_model="numpy")
def road_counts(valid, s, route, kind, kind_class, approach_length, n_classes
                ):  # pragma: no cover - compiled
    """Per run: vehicles on main per class, on the approach, on alt (``_BatchRun.road_of``)."""
    runs, slots = valid.shape
    on_main = np.zeros((runs, n_classes), np.int64)
    on_approach = np.zeros(runs, np.int64)
    on_alt = np.zeros(runs, np.int64)
    for r in range(runs):
        for k in range(slots):
            if not valid[r, k]:
                continue
            rt = int(route[r, k])
            rd = APPROACH if (s[r, k] < approach_length or rt == 0) else rt
            if rd == MAIN:
                on_main[r, kind_class[int(kind[r, k])]] += 1
            elif rd == APPROACH:
                on_approach[r] += 1
            else:
                on_alt[r] += 1
    return on_main, on_approach, on_alt


@numba.njit(cache=True, error_model="numpy")
def approach_clearance(valid, s, route, lane, kind, k_len, approach_length, n_lanes
                       ):  # pragma: no cover - compiled
    """Per run and approach lane: the rear of the last vehicle on it (inf: none)."""
    runs, slots = valid.shape
    clear = np.full((runs, n_lanes), np.inf)
    for r in range(runs):
        for k in range(slots):
            if not valid[r, k]:
                continue
            rt = int(route[r, k])
            if not (s[r, k] < approach_length or rt == 0):
                continue
            ln = int(lane[r, k])
            if 0 <= ln < n_lanes:
                rear = s[r, k] - 0.5 * k_len[int(kind[r, k])]
                if rear < clear[r, ln]:
                    clear[r, ln] = rear
    return clear


@numba.njit(cache=True, error_model="numpy")
def place_entries(heads, tick_kind, tick_decision, tick_compliant, tick_seen_mass, valid,
                  state, next_vid, k_len, k_vmax, approach_speed, approach_length, jam,
                  headway, lane_width, lane_change_delay):  # pragma: no cover - compiled
    """The queue's heads of every run onto the approach (the env's spawn), in place.

    Per run, head j (``heads[r, j]``, its arrival tick; -1: none) enters the approach lane
    with the most clearance (the lowest index on a tie) if that is at least its length + the
    jam distance + ``headway`` s at its entry speed, into the first free slot; one vehicle
    per lane and tick, and the first head that does not fit stops the run's entries.
    ``tick_*`` are the gate process's per-arrival arrays (kind, decision, compliance, seen
    mass); there must be a free slot for each head. Returns the number placed per run."""
    runs, n_lanes = heads.shape
    clear = approach_clearance(valid, state[_S], state[_ROUTE], state[_LANE], state[_KIND],
                               k_len, approach_length, n_lanes)
    placed = np.zeros(runs, np.int64)
    slots = valid.shape[1]
    for r in range(runs):
        for j in range(n_lanes):
            tick = heads[r, j]
            if tick < 0:
                break
            kd = tick_kind[r, tick]
            v0 = min(approach_speed, k_vmax[kd])
            length = k_len[kd]
            need = length + jam + v0 * headway
            best = 0
            for ln in range(1, n_lanes):
                if clear[r, ln] > clear[r, best]:
                    best = ln
            if not clear[r, best] >= need:
                break
            k = 0
            while valid[r, k]:
                k += 1
            if k >= slots:  # pragma: no cover - the caller makes room
                break
            valid[r, k] = True
            state[_KIND, r, k] = kd
            state[_S, r, k] = 0.5 * length
            state[_Y, r, k] = best * lane_width
            state[_V, r, k] = v0
            state[_V0, r, k] = k_vmax[kd]
            state[_LANE, r, k] = best
            state[_TLANE, r, k] = best
            decision = tick_decision[r, tick]
            state[_ROUTE, r, k] = MAIN if decision == 1 else (ALT if decision == 0 else 0)
            # highway-env's IDMVehicle timer: (x + y of the entry position) * pi mod delay
            state[_TIMER, r, k] = np.mod((0.5 * length + best * lane_width) * np.pi,
                                         lane_change_delay)
            state[_VID, r, k] = next_vid[r]
            next_vid[r] += 1
            state[_ARRIVAL, r, k] = tick
            state[_T_ENTER, r, k] = np.nan
            state[_RISK_SELF, r, k] = 0.0
            state[_RISK_OTHER, r, k] = 0.0
            state[_LANE_CHANGES, r, k] = 0.0
            state[_CRASHED, r, k] = 0.0
            state[_LAT_V, r, k] = 0.0
            state[_VREF, r, k] = np.nan
            state[_SSM_SLOT, r, k] = -1.0
            state[_COMPLIANT, r, k] = tick_compliant[r, tick]
            state[_SEEN_MASS, r, k] = tick_seen_mass[r, tick]
            clear[r, best] = -np.inf  # one vehicle per lane and tick
            placed[r] += 1
    return placed
