"""``--engine batch``: the highway engine's traffic model, many runs stepped as numpy arrays.

The gate network and its traffic are those of ``momentum-access-v0`` / ``momentum-combined-v0``
(:mod:`momentum_highway.envs.gate`), written as a structure of arrays over runs x vehicle
slots, with no Python loop over vehicles. What is the same, number for number:

* **Level 1**: the same :class:`~momentum_highway.gate_process.GateProcess` (demand, FIFO
  entry queue, classes, the gate's coins), so a run has the same arrivals as in every other
  engine given its seed. Entry as in the env: at each control tick the queue's head enters the
  approach lane with the most clearance if that is at least its length + the jam distance +
  1 s at the entry speed, one vehicle per lane and tick; the gate decides at the first tick at
  which a vehicle's centre is past it (or at spawn); a refused vehicle drives on alt.
* **IDM** (highway-env 1.12 ``IDMVehicle.acceleration``, with :class:`MomentumVehicle`'s
  bumper-to-bumper jam distance): the same parameters, read from highway-env's classes, the
  desired speed clipped by the lane's limit, the acceleration clipped at +-``ACC_MAX``, no
  reversing, the vehicle's maximum speed, explicit Euler at 5 Hz with the position advanced
  at the old speed. When changing lanes the acceleration is the smaller of the two lanes'.
* **MOBIL** (``IDMVehicle.change_lane_policy`` and ``mobil``, politeness 0): a decision every
  time the vehicle's timer passes ``LANE_CHANGE_DELAY`` (the same timer, started from the
  same entry position), only when not changing and moving; the new follower may not be made
  to brake harder than ``LANE_CHANGE_MAX_BRAKING_IMPOSED``, the gain must be at least
  ``LANE_CHANGE_MIN_ACC_GAIN``; the right lane wins when both pass. On the approach a
  vehicle keeps its lane (its route names the lane, as in the env). Before MOBIL, the
  bumper-gap check of ``MomentumVehicle.lane_change_clear`` against the target lane's
  vehicles. A lane change is aborted, as in highway-env, when a vehicle ahead changes into the
  same lane within the desired gap.
* **Speed control and exposure**: the same
  :class:`~momentum_highway.speed_process.SpeedProcess` as every engine, once per control
  period on the runs x vehicles arrays of main (its batch axis); it gives the IDM desired
  speed of each vehicle and the risks.
* **Leaving**: at each control tick, a vehicle within 1 m of the end of main or alt leaves;
  its travel time on main is from the frame it first was on main to that tick.

What is simpler (and why the numbers can differ a little; ``validate-engines`` measures it):

* **Lateral motion** is first order: the lateral speed is the env's lateral command,
  -min(KP_LATERAL, speed / length) x offset, limited to speed x sin(heading cap)
  (:func:`~momentum_highway.envs.vehicle.max_lane_change_heading`), without highway-env's
  0.2 s heading lag and its bicycle slip. The vehicle's lane is the one its centre is on.
* **Geometry** is one-dimensional per lane: approach lane k continues into main lane k and
  alt lane k (as in the env, where an approach vehicle sees the nearest vehicle on either);
  alt's bend is straightened, so a lane's longitudinal coordinate is arc length.
* **Who counts on a lane**: its own vehicles, those changing into it and those whose body
  still reaches into it after changing out (the env counts the first two only).
* **Collisions** are detected (overlapping bodies of neighbours on a lane, counted as in the
  env, per vehicle) but not acted out: the model has no impact dynamics.

Robustness: compliance, the advice delay, lost reports and the masses the controllers see
(misreport, noise) are the speed process's, as in every engine: the same seed loses the same
reports of the same vehicles here and in the highway engine.

Cost: all runs of a batch advance in one set of numpy calls per frame; arrays are as wide as
the largest number of vehicles any run of the batch has at once. Each run's numbers depend
only on its own slots (reductions over slots are sequential sums or exact min/max), so a run
gives the same result in any batch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
from highway_env.road.lane import AbstractLane
from highway_env.vehicle.controller import ControlledVehicle

from momentum_highway.actuation import actuated_acceleration
from momentum_highway.engines.base import Engine, GateEpisode
from momentum_highway.envs.vehicle import (
    IDM_CONSTANTS,
    JAM_DISTANCE,
    max_lane_change_heading,
)
from momentum_highway.gate_process import GateProcess
from momentum_highway.safety import SafetyAccumulator
from momentum_highway.scenarios import GateSetup
from momentum_highway.speed_process import SpeedProcess
from momentum_highway.trajectories import TrajectoryRecorder

__all__ = ["BatchEngine", "IDM_PARAMS", "idm_acceleration"]

LANE_WIDTH = AbstractLane.DEFAULT_WIDTH
SIMULATION_FREQUENCY = 5  # Hz, the gate envs' (envs/gate.py)
ENTRY_HEADWAY_S = 1.0  # s of entry speed the env keeps free ahead of a new vehicle
EXIT_MARGIN = 1.0  # m before the end of main or alt at which a vehicle leaves (envs/gate.py)
APPROACH, MAIN, ALT = 0, 1, 2  # road codes
ROAD_NAMES = np.array(["approach", "main", "alt"])  # as the gate envs name them
#: zones of the surrogate safety measures, as the highway engine's (envs/momentum_env.py)
SAFETY_ZONES = ("main", "other")


@dataclass(frozen=True)
class IDMParams:
    """highway-env's IDM/MOBIL constants (read from its classes, so they cannot drift)."""

    comfort_acc_max: float = IDM_CONSTANTS["COMFORT_ACC_MAX"]
    comfort_acc_min: float = IDM_CONSTANTS["COMFORT_ACC_MIN"]
    acc_max: float = IDM_CONSTANTS["ACC_MAX"]
    time_wanted: float = IDM_CONSTANTS["TIME_WANTED"]
    delta: float = IDM_CONSTANTS["DELTA"]
    jam_distance: float = JAM_DISTANCE
    politeness: float = IDM_CONSTANTS["POLITENESS"]
    min_acc_gain: float = IDM_CONSTANTS["LANE_CHANGE_MIN_ACC_GAIN"]
    max_braking_imposed: float = IDM_CONSTANTS["LANE_CHANGE_MAX_BRAKING_IMPOSED"]
    lane_change_delay: float = IDM_CONSTANTS["LANE_CHANGE_DELAY"]
    kp_lateral: float = ControlledVehicle.KP_LATERAL


IDM_PARAMS = IDMParams()

#: highway-env's MOBIL attribute -> the :class:`IDMParams` field it sets (lane-change overrides).
_MOBIL_FIELDS = {"POLITENESS": "politeness", "LANE_CHANGE_MIN_ACC_GAIN": "min_acc_gain",
                 "LANE_CHANGE_MAX_BRAKING_IMPOSED": "max_braking_imposed",
                 "LANE_CHANGE_DELAY": "lane_change_delay"}
assert set(_MOBIL_FIELDS.values()) <= {f.name for f in fields(IDMParams)}


def idm_params(setup: GateSetup) -> IDMParams:
    """highway-env's constants with the run's MOBIL overrides (``setup.lane_change.mobil``)."""
    return replace(IDM_PARAMS, **{_MOBIL_FIELDS[k]: float(v)
                                  for k, v in setup.lane_change.mobil.items()})


def _not_zero(x: np.ndarray, eps: float = 1e-2) -> np.ndarray:
    """highway-env's ``utils.not_zero``, elementwise."""
    return np.where(np.abs(x) > eps, x, np.where(x >= 0, eps, -eps))


def desired_gap(v_ego, v_front, len_ego, len_front, p: IDMParams = IDM_PARAMS):
    """``MomentumVehicle.desired_gap``, centre to centre (m): highway-env's d* with the jam
    distance measured bumper to bumper."""
    ab = -p.comfort_acc_max * p.comfort_acc_min
    return (p.jam_distance + 0.5 * (len_ego + len_front) + v_ego * p.time_wanted
            + v_ego * (v_ego - v_front) / (2.0 * np.sqrt(ab)))


def idm_acceleration(v_ego, v0_ego, distance, v_front, len_ego, len_front,
                     p: IDMParams = IDM_PARAMS) -> np.ndarray:
    """highway-env's ``IDMVehicle.acceleration`` for arrays (before its clip at ACC_MAX).

    ``v0_ego`` is the desired speed already clipped by the lane's limit; ``distance`` is the
    centre-to-centre distance to the front vehicle along the lane, inf where there is none
    (``v_front``/``len_front`` are then ignored). Like highway-env the interaction term
    squares d*, whatever its sign.
    """
    v_ego = np.asarray(v_ego, float)
    ratio = np.maximum(v_ego, 0.0) / np.abs(_not_zero(np.asarray(v0_ego, float)))
    # x**4 as two squares: a fifth of np.power's cost, the same to the last bits but one.
    powered = np.square(np.square(ratio)) if p.delta == 4.0 else np.power(ratio, p.delta)
    free = p.comfort_acc_max * (1.0 - powered)
    has_front = np.isfinite(distance)
    d = np.where(has_front, distance, 1.0)
    gap = desired_gap(v_ego, np.where(has_front, v_front, 0.0), len_ego,
                      np.where(has_front, len_front, 0.0), p)
    return free - np.where(has_front, p.comfort_acc_max * (gap / _not_zero(d)) ** 2, 0.0)


class _Lanes:
    """Who is ahead and behind on a lane, for every run at once, from one sort per frame.

    Entries are (run, lane group, s, vehicle); a vehicle has one entry per lane it counts on.
    Lane groups are chains: group k is approach lane k + main lane k, group n_lanes + k is
    approach lane k + alt lane k, so an approach vehicle is in both and sees the nearest
    vehicle past the fork on either road, as highway-env's connected-lane search does. The
    leader of an entry is the next entry of its group; a vehicle not on a lane finds its place
    there by binary search (:meth:`query`).
    """

    def __init__(self, run, group, s, vehicle, n_groups: int, span: float) -> None:
        self.n_groups, self.span = n_groups, span
        gid = run * n_groups + group
        key = gid * span + s
        # Quicksort is 5x faster than a stable sort here; only equal keys (two vehicles at one
        # spot of a lane) need the stable order, which keeps a run's result batch-independent.
        order = np.argsort(key)
        if np.any(key[order][1:] == key[order][:-1]):
            order = np.argsort(key, kind="stable")
        self.keys = key[order]
        self.vehicle = vehicle[order]
        self.n = n = key.size
        self.position = np.empty(n, np.int64)
        self.position[order] = np.arange(n)
        gid = gid[order]
        same = gid[1:] == gid[:-1]
        self.next_vehicle = np.full(n, -1, np.int64)
        self.next_vehicle[:-1] = np.where(same, self.vehicle[1:], -1)
        self.prev_vehicle = np.full(n, -1, np.int64)
        self.prev_vehicle[1:] = np.where(same, self.vehicle[:-1], -1)
        self._same = same

    def leader(self, entry: np.ndarray) -> np.ndarray:
        """Vehicle ahead of each entry on its lane group (-1: none)."""
        return self.next_vehicle[self.position[entry]]

    def follower(self, entry: np.ndarray) -> np.ndarray:
        """Vehicle behind each entry on its lane group (-1: none)."""
        return self.prev_vehicle[self.position[entry]]

    def query(self, run, group, s):
        """(leader, follower) of a point (run, group, s) not on the lane; -1 where none."""
        base = (run * self.n_groups + group) * self.span
        q = base + s
        if self.n == 0:
            none = np.full(np.shape(q), -1)
            return none, none.copy()
        hi = np.searchsorted(self.keys, q, side="right")
        lo = np.searchsorted(self.keys, q, side="left") - 1
        hi_c = np.minimum(hi, self.n - 1)
        lo_c = np.maximum(lo, 0)
        lead = np.where((hi < self.n) & (self.keys[hi_c] < base + self.span),
                        self.vehicle[hi_c], -1)
        follow = np.where((lo >= 0) & (self.keys[lo_c] >= base), self.vehicle[lo_c], -1)
        return lead, follow

    def adjacent_pairs(self):
        """(behind, ahead) vehicles of consecutive entries on one lane group."""
        return self.vehicle[:-1][self._same], self.vehicle[1:][self._same]


class _BatchRun:
    """The state of ``len(seeds)`` runs of one setup, and their stepping."""

    #: A body still reaching into the lane it left counts on it (see the module docstring);
    #: False gives highway-env's membership (current and target lane only).
    count_straddlers = True

    SLOT_KEYS = ("kind", "s", "y", "v", "v0", "lane", "tlane", "route", "timer", "vid",
                 "arrival", "t_enter", "risk_self", "risk_other", "lane_changes", "crashed",
                 "compliant", "seen_mass", "lat_v",
                 # v* followed (NaN: no advice) and how it acts (momentum_highway.actuation)
                 "vref")

    def __init__(self, setup: GateSetup, seeds: Sequence[int], slots: int = 32,
                 trajectories: Sequence[bool] | None = None) -> None:
        self.setup = setup
        #: surrogate safety measures of every run, streamed after each frame as in the env
        self.safety = SafetyAccumulator(SAFETY_ZONES)
        #: one trajectory table per run that asked for one (None: not recorded)
        self.recorders = [TrajectoryRecorder() if want else None
                          for want in (trajectories or [False] * len(seeds))]
        self.p = idm_params(setup)
        self.actuation = setup.speed_actuation
        self.proc = GateProcess(setup, list(seeds))
        self.n_runs = self.proc.n_runs
        net = setup.network
        self.approach_length = net.approach_length
        self.lanes = np.array([net.approach_lanes, max(net.main_lanes, net.approach_lanes),
                               max(net.alt_lanes, net.approach_lanes)])
        self.n_lanes = int(self.lanes.max())
        self.limit = np.array([net.approach_speed, net.main_speed, net.alt_speed])
        self.road_end = np.array([np.inf, net.approach_length + net.main_length,
                                  net.approach_length + net.alt_length])
        self.span = float(2.0 ** np.ceil(np.log2(self.road_end[1:].max() + 1e3)))
        kinds = setup.fleet.kinds
        self.k_len = np.array([k.length for k in kinds])
        self.k_wid = np.array([k.width for k in kinds])
        self.k_vmax = np.array([k.v_max for k in kinds])
        self.k_mass = np.array([k.mass for k in kinds])
        self.k_cap_sin = np.sin([max_lane_change_heading(k.length, k.width, LANE_WIDTH / 2)
                                 for k in kinds])
        self.dt = 1.0 / SIMULATION_FREQUENCY
        frames = setup.period * SIMULATION_FREQUENCY
        if abs(frames - round(frames)) > 1e-9:
            raise ValueError(f"control period {setup.period} s is not a whole number of "
                             f"{SIMULATION_FREQUENCY} Hz frames")
        self.frames_per_tick = int(round(frames))
        #: Level 2 of every run (reports, delay, compliance, v*, exposure)
        self.speed = SpeedProcess.for_gate(setup, list(seeds))
        self.time = 0.0
        self.crashes = np.zeros(self.n_runs, np.int64)
        self.crashes_on_main = np.zeros(self.n_runs, np.int64)
        self.tick_risk = np.zeros((self.n_runs, 2))
        self.next_vid = np.zeros(self.n_runs, np.int64)
        self.done: list[dict[str, np.ndarray]] = []  # rows of vehicles that left
        self.valid = np.zeros((self.n_runs, slots), bool)
        self.a = {k: np.zeros((self.n_runs, slots)) for k in self.SLOT_KEYS}

    # ------------------------------------------------------------------------- slots
    def _grow(self) -> None:
        n = self.valid.shape[1]
        self.valid = np.concatenate([self.valid, np.zeros_like(self.valid)], axis=1)
        for k, arr in self.a.items():
            self.a[k] = np.concatenate([arr, np.zeros((self.n_runs, n))], axis=1)

    def _width(self) -> int:
        used = np.flatnonzero(self.valid.any(axis=0))
        return int(used[-1]) + 1 if used.size else 0

    def _view(self, w: int) -> dict[str, np.ndarray]:
        return {k: arr[:, :w] for k, arr in self.a.items()}

    def road_of(self, s, route) -> np.ndarray:
        """Road code: approach until past the fork with a decision, then main or alt."""
        return np.where((s < self.approach_length) | (route == 0), APPROACH, route).astype(int)

    # --------------------------------------------------------------------------- run
    def run(self) -> list[GateEpisode]:
        proc = self.proc
        self._tick()
        for _ in range(proc.n_ticks - 1):
            for _ in range(self.frames_per_tick):
                self._frame()
            self._tick()
        return self._episodes()

    # ------------------------------------------------------------------------- frame
    def _frame(self) -> None:
        self._move(self.p, self.dt)
        self.time = round(self.time + self.dt, 9)

    def _move(self, p: IDMParams, dt: float) -> None:
        """One frame of every vehicle of every run, on the flat arrays of the vehicles."""
        fi = np.flatnonzero(self.valid)
        if not fi.size:
            return
        flat = {k: arr.reshape(-1) for k, arr in self.a.items()}
        n_slots = self.valid.shape[1]
        run = fi // n_slots
        n = fi.size
        kind = flat["kind"][fi].astype(np.int64)
        s, y, v = flat["s"][fi], flat["y"][fi], flat["v"][fi]
        lane, tlane = flat["lane"][fi].astype(np.int64), flat["tlane"][fi].astype(np.int64)
        route, timer, lat_v = flat["route"][fi], flat["timer"][fi], flat["lat_v"][fi]
        length, width = self.k_len[kind], self.k_wid[kind]
        road = self.road_of(s, route)
        v0_all = np.clip(flat["v0"][fi], 0.0, self.limit[road])
        n_road_lanes = self.lanes[road]
        nl = self.n_lanes
        chain = np.where(road == ALT, nl, 0)

        # --- lane membership: the own lane; an approach vehicle also on the alt chain; and
        # the target lane, or the lane the body still reaches into after a change.
        sin_h = np.clip(lat_v / _not_zero(v), -1.0, 1.0)  # of the heading to the lane
        offset = y - lane * LANE_WIDTH
        reach = (np.abs(offset) + 0.5 * width * np.sqrt(1.0 - sin_h * sin_h)
                 + 0.5 * length * np.abs(sin_h))
        straddle = np.where(reach > LANE_WIDTH / 2, lane + np.sign(offset).astype(np.int64), -1)
        straddle = np.where((straddle >= 0) & (straddle < n_road_lanes), straddle, -1)
        second = np.where(tlane != lane, tlane, straddle if self.count_straddlers else -1)
        on_approach = road == APPROACH
        alt_member = np.flatnonzero(on_approach)
        second_member = np.flatnonzero(~on_approach & (second >= 0))
        vehicles = np.arange(n)
        lanes = _Lanes(
            np.concatenate([run, run[alt_member], run[second_member]]),
            np.concatenate([chain + lane, nl + lane[alt_member],
                            chain[second_member] + second[second_member]]),
            np.concatenate([s, s[alt_member], s[second_member]]),
            np.concatenate([vehicles, alt_member, second_member]),
            2 * nl, self.span)
        entry_alt = n + np.arange(alt_member.size)
        entry_second = np.full(n, -1, np.int64)
        entry_second[second_member] = n + alt_member.size + np.arange(second_member.size)

        def idm(ego, lead):
            """:func:`idm_acceleration` of vehicles ``ego`` behind ``lead`` (-1: free road)."""
            has = lead >= 0
            ld = np.maximum(lead, 0)
            d = np.where(has, s[ld] - s[ego], np.inf)
            return idm_acceleration(v[ego], v0_all[ego], d, v[ld], length[ego], length[ld], p)

        # --- leaders: own lane; on the approach, the nearer of the two chains
        lead = lanes.leader(vehicles)
        if alt_member.size:
            lead_alt = lanes.leader(entry_alt)
            d_own = np.where(lead[alt_member] >= 0, s[np.maximum(lead[alt_member], 0)], np.inf)
            d_alt = np.where(lead_alt >= 0, s[np.maximum(lead_alt, 0)], np.inf)
            lead[alt_member] = np.where(d_alt < d_own, lead_alt, lead[alt_member])
        changing = tlane != lane
        # --- abort a lane change when a vehicle ahead changes into the same lane too close
        changers = np.flatnonzero(changing)
        if changers.size:
            group = road[changers] * nl + tlane[changers]
            cl = _Lanes(run[changers], group, s[changers], changers, 3 * nl, self.span)
            ahead = cl.leader(np.arange(changers.size))
            has = ahead >= 0
            ah = np.maximum(ahead, 0)
            dist = s[ah] - s[changers]
            dstar = desired_gap(v[changers], v[ah], length[changers], length[ah], p)
            abort = changers[has & (dist > 0) & (dist < dstar)]
            tlane[abort] = lane[abort]
        # --- IDM: the own lane, and the target lane during a change
        acc = idm(vehicles, lead)
        still = np.flatnonzero(tlane != lane)
        if still.size:
            t_lead = lanes.leader(entry_second[still])
            acc[still] = np.minimum(acc[still], idm(still, t_lead))
        # --- MOBIL when the timer fires; every vehicle not changing resets it (a change
        # aborted in this frame decides again only at the next, as in highway-env)
        fires = ~changing & (timer > p.lane_change_delay)
        timer = np.where(fires, 0.0, timer)
        decide = np.flatnonzero(fires & ~on_approach & (np.abs(v) >= 1.0))
        if decide.size:
            self_a = acc[decide]  # not changing: the own-lane IDM
            new_target = tlane[decide].copy()
            if p.politeness:
                # MOBIL's courtesy to the old follower: its acceleration now, behind this
                # vehicle, and once this vehicle has left, behind this vehicle's leader.
                old_follow = lanes.follower(decide)
                of, has_of = np.maximum(old_follow, 0), old_follow >= 0
                old_follow_gain = np.where(has_of, idm(of, lead[decide]) - idm(of, decide), 0.0)
            for step in (-1, +1):  # left, then right (the right lane wins if both pass)
                cand = lane[decide] + step
                ok = (cand >= 0) & (cand < n_road_lanes[decide])
                if not ok.any():
                    continue
                who = decide[ok]
                n_lead, n_follow = lanes.query(run[who], chain[who] + cand[ok], s[who])
                nl_, nf = np.maximum(n_lead, 0), np.maximum(n_follow, 0)
                # MomentumVehicle.lane_change_clear: bumper gaps of at least the jam distance
                gap_lead = np.where(n_lead >= 0, s[nl_] - s[who] - 0.5 * (length[who] + length[nl_]),
                                    np.inf)
                gap_follow = np.where(n_follow >= 0,
                                      s[who] - s[nf] - 0.5 * (length[who] + length[nf]), np.inf)
                clear = (gap_lead >= p.jam_distance) & (gap_follow >= p.jam_distance)
                # MOBIL: the braking imposed on the new follower, then my own gain
                follow_pred = np.where(n_follow >= 0, idm_acceleration(
                    v[nf], v0_all[nf], s[who] - s[nf], v[who], length[nf], length[who], p), 0.0)
                gain = idm(who, n_lead) - self_a[ok]
                if p.politeness:
                    # highway-env's jerk: my gain plus politeness x both followers' changes
                    new_follow_now = np.where(n_follow >= 0, idm(nf, n_lead), 0.0)
                    gain = gain + p.politeness * (follow_pred - new_follow_now
                                                  + old_follow_gain[ok])
                accept = clear & (follow_pred >= -p.max_braking_imposed) & (gain >= p.min_acc_gain)
                sub = new_target[ok]
                sub[accept] = cand[ok][accept]
                new_target[ok] = sub
            tlane[decide] = new_target
        # --- kinematics (highway-env's order: no reversing, the vehicle's maximum, Euler)
        acc = np.clip(acc, -p.acc_max, p.acc_max)
        if self.actuation != "target":
            acc = actuated_acceleration(self.actuation, acc, v, flat["vref"][fi], dt,
                                        decel_limit=-p.comfort_acc_min,
                                        accel_limit=p.comfort_acc_max)
        acc = np.where(v + acc * dt < 0.0, -v / dt, acc)
        vmax = self.k_vmax[kind]
        acc = np.where(v > vmax, np.minimum(acc, vmax - v), acc)
        speed = np.abs(v)
        lat_gain = np.minimum(p.kp_lateral, speed / length)
        lat_limit = speed * self.k_cap_sin[kind]
        lat_v = np.where(on_approach, 0.0,
                         np.clip(-lat_gain * (y - tlane * LANE_WIDTH), -lat_limit, lat_limit))
        # The speed is the velocity's magnitude, as in highway-env: during a lane change only
        # its component along the lane, sqrt(v^2 - v_lat^2), advances the vehicle.
        s_new = s + np.sqrt(np.maximum(v * v - lat_v * lat_v, 0.0)) * dt
        y_new = y + lat_v * dt
        v_new = v + acc * dt
        new_road = self.road_of(s_new, route)
        new_lane = np.clip(np.floor(y_new / LANE_WIDTH + 0.5).astype(np.int64), 0,
                           self.lanes[new_road] - 1)
        flat["lane_changes"][fi] += (new_lane != lane) & (new_road == MAIN)
        flat["s"][fi], flat["y"][fi], flat["v"][fi] = s_new, y_new, v_new
        flat["lane"][fi], flat["tlane"][fi] = new_lane, tlane
        flat["timer"][fi], flat["lat_v"][fi] = timer + dt, lat_v
        self._observe(fi, run, kind, new_road, new_lane, tlane, s_new, v_new, acc, lat_v)
        # --- entering main, collisions
        first = (new_road == MAIN) & np.isnan(flat["t_enter"][fi])
        flat["t_enter"][fi[first]] = round(self.time + dt, 9)
        behind, ahead = lanes.adjacent_pairs()
        if behind.size:
            gap = s_new[ahead] - s_new[behind] - 0.5 * (length[ahead] + length[behind])
            touch = (gap < 0) & (np.abs(y_new[ahead] - y_new[behind])
                                 < 0.5 * (width[ahead] + width[behind]))
            if touch.any():
                hit = np.unique(np.concatenate([behind[touch], ahead[touch]]))
                new = hit[flat["crashed"][fi[hit]] == 0]
                if new.size:
                    flat["crashed"][fi[new]] = 1.0
                    np.add.at(self.crashes, run[new], 1)
                    np.add.at(self.crashes_on_main, run[new[new_road[new] == MAIN]], 1)

    def _observe(self, fi, run, kind, road, lane, tlane, s, v, acc, lat_v) -> None:
        """After a frame, as the env's ``observe_frame``: the safety measures, trajectories."""
        t = round(self.time + self.dt, 9)
        vid = self.a["vid"].reshape(-1)[fi].astype(np.int64)
        x = np.where(road == APPROACH, s, s - self.approach_length)  # along its own road
        mass, length = self.k_mass[kind], self.k_len[kind]
        self.safety.update_vehicles(t, self.dt, vid, road, lane, x, v, mass, length,
                                    target_lane=tlane, zone=np.where(road == MAIN, 0, 1),
                                    run=run)
        if not any(r is not None for r in self.recorders):
            return
        names = np.array([k.name for k in self.setup.fleet.kinds])
        heading = np.arcsin(np.clip(lat_v / _not_zero(v), -1.0, 1.0))
        bounds = np.searchsorted(run, np.arange(self.n_runs + 1))
        for r, rec in enumerate(self.recorders):
            if rec is None:
                continue
            sl = slice(bounds[r], bounds[r + 1])
            rec.record(t, vid[sl], names[kind[sl]], mass[sl], ROAD_NAMES[road[sl]], lane[sl],
                       x[sl], v[sl], acc[sl], heading[sl], length=length[sl],
                       target_lane=tlane[sl])

    # -------------------------------------------------------------------------- tick
    def _tick(self) -> None:
        proc = self.proc
        self._remove_finished()
        new = proc.begin_tick()
        gate_x = self.setup.gate_x
        if gate_x is None:
            ids = np.where(new, proc.tick, -1)[:, None]
            proc.decide(ids)
        self._insert()
        if gate_x is not None:
            self._gate(gate_x)
        self.tick_risk[:] = 0.0
        self._speed_control_and_exposure()
        self._end_tick()

    def _remove_finished(self) -> None:
        w = self._width()
        if not w:
            return
        a = self._view(w)
        valid = self.valid[:, :w]
        route = a["route"].astype(int)
        end = self.road_end[np.clip(route, 0, 2)]
        leave = valid & (route > 0) & (a["s"] >= end - EXIT_MARGIN)
        if not leave.any():
            return
        rows = self._rows(leave, w, exited=True)
        self.done.append(rows)
        self.valid[:, :w][leave] = False

    def _rows(self, mask: np.ndarray, w: int, exited: bool) -> dict[str, np.ndarray]:
        a = self._view(w)
        r, k = np.nonzero(mask)
        route = a["route"][r, k].astype(int)
        t_enter = a["t_enter"][r, k]
        on_main_ever = np.isfinite(t_enter)
        t_exit = np.where(exited & (route == MAIN) & on_main_ever, self.time, np.nan)
        return {"run": r, "vid": a["vid"][r, k].astype(np.int64),
                "arrival": a["arrival"][r, k].astype(np.int64),
                "kind": a["kind"][r, k].astype(np.int64), "route": route,
                "t_enter_main": t_enter, "t_exit_main": t_exit,
                "risk_self": a["risk_self"][r, k].copy(),
                "risk_other": a["risk_other"][r, k].copy(),
                "lane_changes": a["lane_changes"][r, k].astype(np.int64),
                "reports_lost": self.speed.reports_lost(a["vid"][r, k].astype(np.int64), r),
                "crashed": a["crashed"][r, k] > 0}

    def _insert(self) -> None:
        proc, net = self.proc, self.setup.network
        n_lanes = net.approach_lanes
        heads = proc.queue_heads(n_lanes)
        if not (heads >= 0).any():
            return
        w = self._width()
        clear = np.full((self.n_runs, n_lanes), np.inf)
        if w:
            a = self._view(w)
            kind = a["kind"].astype(int)
            on = self.valid[:, :w] & (self.road_of(a["s"], a["route"]) == APPROACH)
            rear = a["s"] - 0.5 * self.k_len[kind]
            lane = a["lane"].astype(int)
            for k in range(n_lanes):
                clear[:, k] = np.where(on & (lane == k), rear, np.inf).min(axis=1)
        placed = np.zeros(self.n_runs, np.int64)
        going = np.ones(self.n_runs, bool)
        runs = np.arange(self.n_runs)
        for j in range(n_lanes):
            tick = heads[:, j]
            active = going & (tick >= 0)
            if not active.any():
                break
            kind = proc.kind[runs, np.maximum(tick, 0)]
            v0 = np.minimum(net.approach_speed, self.k_vmax[kind])
            need = self.k_len[kind] + JAM_DISTANCE + v0 * ENTRY_HEADWAY_S
            # The lane with the most clearance (the lowest index on a tie) must fit.
            best = np.argmax(clear, axis=1)
            fits = active & (clear[runs, best] >= need)
            going &= fits
            if not fits.any():
                break
            free = ~self.valid
            if not free[fits].any(axis=1).all():
                self._grow()
                free = ~self.valid
            slot = np.argmax(free, axis=1)
            r, k = runs[fits], slot[fits]
            kd, ln = kind[fits], best[fits]
            self.valid[r, k] = True
            a = self.a
            length = self.k_len[kd]
            a["kind"][r, k] = kd
            a["s"][r, k] = 0.5 * length
            a["y"][r, k] = ln * LANE_WIDTH
            a["v"][r, k] = v0[fits]
            a["v0"][r, k] = self.k_vmax[kd]
            a["lane"][r, k] = ln
            a["tlane"][r, k] = ln
            decision = proc.decision[r, tick[fits]]
            a["route"][r, k] = np.where(decision == 1, MAIN, np.where(decision == 0, ALT, 0))
            # highway-env's IDMVehicle timer: (x + y of the entry position) * pi mod delay
            a["timer"][r, k] = np.mod((0.5 * length + ln * LANE_WIDTH) * np.pi,
                                      self.p.lane_change_delay)
            a["vid"][r, k] = self.next_vid[r]
            self.next_vid[r] += 1
            a["arrival"][r, k] = tick[fits]
            a["t_enter"][r, k] = np.nan
            for key in ("risk_self", "risk_other", "lane_changes", "crashed", "lat_v"):
                a[key][r, k] = 0.0
            a["vref"][r, k] = np.nan
            a["compliant"][r, k] = proc.compliant[r, tick[fits]]
            a["seen_mass"][r, k] = proc.seen_mass[r, tick[fits]]
            clear[r, ln] = -np.inf  # one vehicle per lane and tick
            placed[r] += 1
        proc.enter_counts(placed)

    def _gate(self, gate_x: float) -> None:
        w = self._width()
        at_gate = np.zeros((self.n_runs, 0), bool)
        if w:
            a = self._view(w)
            at_gate = self.valid[:, :w] & (a["route"] == 0) & (a["s"] >= gate_x)
        m = int(at_gate.sum(axis=1).max()) if at_gate.size else 0
        if m == 0:
            self.proc.decide(np.full((self.n_runs, 1), -1))
            return
        # Arrival ticks at the gate, oldest first, padded with -1.
        ticks = np.where(at_gate, a["arrival"], np.inf)
        order = np.argsort(ticks, axis=1, kind="stable")[:, :m]
        picked = np.take_along_axis(ticks, order, axis=1)
        ids = np.where(np.isfinite(picked), picked, -1).astype(np.int64)
        admitted = self.proc.decide(ids)
        r, j = np.nonzero(ids >= 0)
        k = order[r, j]
        a["route"][r, k] = np.where(admitted[r, j], MAIN, ALT)

    def _speed_control_and_exposure(self) -> None:
        """The speed process's tick on the vehicles on main (once per tick, even with none)."""
        w = self._width()
        on_main = np.zeros((self.n_runs, 0), bool)
        if w:
            a = self._view(w)
            on_main = self.valid[:, :w] & (self.road_of(a["s"], a["route"]) == MAIN)
        m = int(on_main.sum(axis=1).max()) if on_main.size else 0
        if m == 0:
            empty = np.zeros((self.n_runs, 0))
            self.speed.step(empty.astype(bool), empty, empty, empty, empty, empty + 1.0, empty)
            return
        # Compact the vehicles on main to (runs, m), in slot order (fixed within a run).
        order = np.argsort(~on_main, axis=1, kind="stable")[:, :m]
        ok = np.take_along_axis(on_main, order, axis=1)
        r_idx = np.broadcast_to(np.arange(self.n_runs)[:, None], order.shape)
        rows, cols = r_idx[ok], order[ok]

        def take(x):
            return np.take_along_axis(x, order, axis=1)

        kind = take(a["kind"]).astype(int)
        top = np.minimum(self.k_vmax[kind], self.limit[MAIN])
        out = self.speed.step(ok, take(a["vid"]).astype(np.int64),
                              take(a["s"]) - self.approach_length, np.zeros_like(kind),
                              take(a["v"]), self.k_mass[kind], top,
                              seen_mass=take(a["seen_mass"]), compliant=take(a["compliant"]) > 0,
                              key=take(a["arrival"]).astype(np.int64))
        a["vref"][rows, cols] = out.actuated[ok]
        a["v0"][rows, cols] = out.desired[ok]
        a["risk_self"][rows, cols] += out.risk_self[ok]
        a["risk_other"][rows, cols] += out.risk_other[ok]
        self.tick_risk[:] = out.run_risk()

    def _end_tick(self) -> None:
        proc = self.proc
        n_classes = proc.n_classes
        on_main = np.zeros((self.n_runs, n_classes), np.int64)
        on_approach = np.zeros(self.n_runs, np.int64)
        on_alt = np.zeros(self.n_runs, np.int64)
        w = self._width()
        if w:
            a = self._view(w)
            valid = self.valid[:, :w]
            road = self.road_of(a["s"], a["route"])
            cls = proc.kind_class[a["kind"].astype(int)]
            main = valid & (road == MAIN)
            for c in range(n_classes):
                on_main[:, c] = (main & (cls == c)).sum(axis=1)
            on_approach = (valid & (road == APPROACH)).sum(axis=1)
            on_alt = (valid & (road == ALT)).sum(axis=1)
        proc.end_tick(on_main=on_main, on_approach=on_approach, on_alt=on_alt,
                      risk_self=self.tick_risk[:, 0].copy(),
                      risk_other=self.tick_risk[:, 1].copy())

    # ------------------------------------------------------------------------ result
    def _episodes(self) -> list[GateEpisode]:
        w = self._width()
        parts = [*self.done, self._rows(self.valid[:, :w], w, exited=False)]
        rows = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        order = np.lexsort((rows["vid"], rows["run"]))
        rows = {k: v[order] for k, v in rows.items()}
        bounds = np.searchsorted(rows["run"], np.arange(self.n_runs + 1))
        names = np.array([k.name for k in self.setup.fleet.kinds], dtype=str)
        route_names = np.array(["approach", "main", "alt"], dtype=str)
        episodes = []
        for run in range(self.n_runs):
            part = {k: v[bounds[run]: bounds[run + 1]] for k, v in rows.items()}
            kind, route = part["kind"], part["route"]
            travel = np.where(route == MAIN, part["t_exit_main"] - part["t_enter_main"], np.nan)
            vehicles = {
                "vid": part["vid"], "arrival": part["arrival"], "kind": names[kind],
                "mass": self.k_mass[kind], "class": self.proc.kind_class[kind].astype(np.int64),
                "route": route_names[route], "t_enter_main": part["t_enter_main"],
                "t_exit_main": part["t_exit_main"], "travel_time_s": travel,
                "risk_self": part["risk_self"], "risk_other": part["risk_other"],
                "crashed": part["crashed"], "lane_changes": part["lane_changes"],
                "reports_lost": part["reports_lost"],
            }
            safety = {f"veh_{k}": v for k, v in self.safety.vehicle_table(run).items()}
            safety.update({f"event_{k}": v for k, v in self.safety.events(run).items()})
            # A run's rows are its own, numbered 0 as in every engine, whatever its slot in
            # the batch (so a run gives the same series in any batch).
            safety["veh_run"] = np.zeros_like(safety["veh_run"])
            safety["event_run"] = np.zeros_like(safety["event_run"])
            episodes.append(GateEpisode(
                history=self.proc.run_history(run), vehicles=vehicles,
                crashes=int(self.crashes[run]), crashes_on_main=int(self.crashes_on_main[run]),
                period=self.setup.period, engine=BatchEngine.name, safety=safety))
        return episodes


class BatchEngine(Engine):
    """Many runs of one gate setup stepped together (see the module docstring)."""

    name = "batch"
    # Runs per batch: numpy's per-call cost is shared by all of them (1.5 us per vehicle-step
    # at 100 runs, 1.0 at 250, measured by ``python -m benchmarks``), and 250 runs of the
    # paper's 3600 s hold well under 1 GB per worker.
    batch_size = 250
    traffic = True
    records_trajectories = True
    supports_overtake = False  # the overtake scene runs on the highway and SUMO engines
    overtake_trajectories = False
    one_run_per_process = False

    def run_gate(self, setup: GateSetup, seed: int, *,
                 trajectories: str | Path | None = None) -> GateEpisode:
        return self.run_gate_batch([setup], [seed], trajectories=[trajectories])[0]

    def run_gate_batch(self, setups: Sequence[GateSetup], seeds: Sequence[int], *,
                       trajectories: Sequence[str | Path | None] | None = None
                       ) -> list[GateEpisode]:
        """Runs of equal setups are stepped together; ``trajectories``: per run, a path for
        its trajectory table (``.npz``), or None."""
        setups, seeds = list(setups), list(seeds)
        paths = list(trajectories) if trajectories is not None else [None] * len(setups)
        if not len(setups) == len(seeds) == len(paths):
            raise ValueError("setups, seeds and trajectories must have the same length")
        if not setups:
            return []
        groups: dict[int, list[int]] = {}
        for i, s in enumerate(setups):
            key = next((j for j in groups if setups[j] == s), i)
            groups.setdefault(key, []).append(i)
        out: list[GateEpisode | None] = [None] * len(setups)
        for first, members in groups.items():
            sim = _BatchRun(setups[first], [seeds[i] for i in members],
                            trajectories=[paths[i] is not None for i in members])
            episodes = sim.run()
            for j, (i, ep) in enumerate(zip(members, episodes, strict=True)):
                out[i] = ep
                if paths[i] is not None:
                    sim.recorders[j].save(paths[i])
        return [ep for ep in out if ep is not None]
