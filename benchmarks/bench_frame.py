"""The batch engine's frame against its numpy predecessor and a bare compiled IDM floor.

``python -m benchmarks`` runs :func:`frame_benchmark`: ns per vehicle-step of the batch engine
(gate, lane changes, speed control and safety measures on: combined D) at 1, 10, 100 and 250
runs stepped together, for the whole engine and for its frames alone, against

* **the numpy frame** the compiled kernel replaced (issue 23): :class:`NumpyFrameRun` is the
  engine with its frame as it was, frozen here (``_Lanes``, ``_move`` and ``_observe``
  copied verbatim from ``momentum_highway/engines/batch.py`` before the kernel; it exists only
  here, as the baseline to measure against);
* **a bare compiled IDM floor** (:func:`idm_floor`): single-lane IDM with an insertion sort per
  run and frame, the same numbers of runs and vehicles, in numba on the same threads;

plus a cProfile of the engine at 250 runs (where the remaining time goes) and the kernel's
compilation: the first call in a fresh process with an empty numba cache (cold) and with the
cache written by it (cached), each in its own subprocess.
"""

from __future__ import annotations

import cProfile
import io
import os
import pstats
import subprocess
import sys
import tempfile
import threading
import time

import numba
import numpy as np

from momentum_highway.actuation import actuated_acceleration
from momentum_highway.engines.batch import (
    ALT,
    APPROACH,
    LANE_WIDTH,
    MAIN,
    PARALLEL_MIN_RUNS,
    ROAD_NAMES,
    _BatchRun,
    _not_zero,
    desired_gap,
    idm_acceleration,
)

FRAME_HZ = 5
RUNS = (1, 10, 100, 250)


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




class NumpyFrameRun(_BatchRun):
    """The batch engine with its numpy frame of before the compiled kernel (frozen copy)."""

    count_straddlers = True

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.span = float(2.0 ** np.ceil(np.log2(self.road_end[1:].max() + 1e3)))

    def _frames(self, n_frames: int) -> None:
        for _ in range(n_frames):
            self._move(self.p, self.dt)
            self.time = round(self.time + self.dt, 9)

    def _move(self, p, dt: float) -> None:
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


# ------------------------------------------------------------------------------ the IDM floor
@numba.njit(cache=True)
def _floor_run(r, n_frames, dt, s, v, length, v0, order):  # pragma: no cover - compiled
    n = s.shape[1]
    o = order[r]
    for _ in range(n_frames):
        for i in range(1, n):
            k = o[i]
            sk = s[r, k]
            j = i - 1
            while j >= 0 and s[r, o[j]] > sk:
                o[j + 1] = o[j]
                j -= 1
            o[j + 1] = k
        for i in range(n):
            k = o[i]
            ratio = max(v[r, k], 0.0) / v0[r, k]
            r2 = ratio * ratio
            a = 3.0 * (1.0 - r2 * r2)
            if i + 1 < n:
                ld = o[i + 1]
                g = ((5.0 + 0.5 * (length[r, k] + length[r, ld]) + v[r, k] * 1.5
                      + v[r, k] * (v[r, k] - v[r, ld]) / 7.745966692414834)
                     / max(s[r, ld] - s[r, k], 1e-2))
                a -= 3.0 * g * g
            a = min(max(a, -6.0), 6.0)
            if v[r, k] + a * dt < 0.0:
                a = -v[r, k] / dt
            s[r, k] += v[r, k] * dt
            v[r, k] += a * dt


@numba.njit(cache=True, nogil=True)
def _floor(r0, r1, n_frames, dt, s, v, length, v0, order):  # pragma: no cover - compiled
    for r in range(r0, r1):
        _floor_run(r, n_frames, dt, s, v, length, v0, order)


def _floor_threads(n_frames, dt, s, v, length, v0, order) -> None:
    """The floor on the engine's threads (disjoint ranges of runs, as ``_BatchRun._frames``)."""
    runs = s.shape[0]
    threads = min(numba.config.NUMBA_NUM_THREADS, runs // PARALLEL_MIN_RUNS)
    if threads <= 1:
        _floor(0, runs, n_frames, dt, s, v, length, v0, order)
        return
    bounds = np.linspace(0, runs, threads + 1).astype(int)
    helpers = [threading.Thread(target=_floor, args=(int(lo), int(hi), n_frames, dt, s, v,
                                                     length, v0, order))
               for lo, hi in zip(bounds[1:-1], bounds[2:], strict=True)]
    for h in helpers:
        h.start()
    _floor(0, int(bounds[1]), n_frames, dt, s, v, length, v0, order)
    for h in helpers:
        h.join()


def idm_floor(runs: int, vehicles: int, frames: int = 3000, repeats: int = 3) -> float:
    """ns per vehicle-step of bare single-lane IDM (insertion sort, Euler) in numba: ``runs``
    runs of ``vehicles`` vehicles, ``frames`` frames per call (the best of ``repeats``)."""
    rng = np.random.default_rng(0)
    n = max(int(round(vehicles)), 2)
    s = np.sort(rng.uniform(0.0, 30.0 * n, (runs, n)), axis=1)
    v = rng.uniform(20.0, 30.0, (runs, n))
    length = np.full((runs, n), 4.8)
    v0 = np.full((runs, n), 36.1)
    order = np.tile(np.arange(n), (runs, 1))
    floor = _floor_threads
    floor(1, 0.2, s.copy(), v.copy(), length, v0, order.copy())
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        floor(frames, 0.2, s.copy(), v.copy(), length, v0, order.copy())
        best = min(best, time.perf_counter() - t0)
    return best / (frames * runs * n) * 1e9


# ------------------------------------------------------------------------------ measurements
def _vehicle_steps(episodes) -> float:
    return FRAME_HZ * episodes[0].period * sum(
        float(np.sum(ep.history["on_main"]) + np.sum(ep.history["on_approach"])
              + np.sum(ep.history["on_alt"])) for ep in episodes)


def engine_rate(cls, runs: int, duration: float, scenario: str = "D") -> dict:
    """Wall time of ``runs`` runs of combined ``scenario`` stepped together by ``cls``, whole
    and in its frames alone (ns per vehicle-step)."""
    from momentum_highway.scenarios import resolve_gate_setup

    setup = resolve_gate_setup("combined", scenario, {}, duration, 0.0)
    sim = cls(setup, list(range(runs)))
    spent = [0.0, 0.0]
    frames = sim._frames

    def timed(n):
        t, c = time.perf_counter(), time.process_time()
        frames(n)
        spent[0] += time.perf_counter() - t
        spent[1] += time.process_time() - c

    sim._frames = timed
    t0, c0 = time.perf_counter(), time.process_time()
    episodes = sim.run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = _vehicle_steps(episodes)
    # CPU time (all threads) as well as wall: on a shared machine it moves less with the load.
    return {"runs": runs, "vehicles_per_run": steps / (runs * duration * FRAME_HZ),
            "wall_s": wall, "ns_per_vehicle_step": wall / steps * 1e9,
            "frame_ns_per_vehicle_step": spent[0] / steps * 1e9,
            "cpu_ns_per_vehicle_step": cpu / steps * 1e9,
            "frame_cpu_ns_per_vehicle_step": spent[1] / steps * 1e9}


def profile(runs: int, duration: float, top: int = 12) -> str:
    """cProfile of the engine (combined D), the ``top`` entries by own time."""
    from momentum_highway.scenarios import resolve_gate_setup

    setup = resolve_gate_setup("combined", "D", {}, duration, 0.0)
    sim = _BatchRun(setup, list(range(runs)))
    prof = cProfile.Profile()
    prof.enable()
    sim.run()
    prof.disable()
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(top)
    lines = [ln for ln in out.getvalue().splitlines() if ln.strip()]
    start = next(i for i, ln in enumerate(lines) if ln.lstrip().startswith("ncalls"))
    return "\n".join(lines[start:start + top + 1])


_FIRST_CALL = """
import time
t0 = time.perf_counter()
from momentum_highway.engines import get_engine
from momentum_highway.scenarios import resolve_gate_setup
t1 = time.perf_counter()
get_engine("batch").run_gate(resolve_gate_setup("combined", "D", {}, 10.0, 0.0), 0)
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def first_call(cache_dir: str) -> dict:
    """A fresh process's import and first 10 s run, with numba's cache in ``cache_dir``."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    out = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    return {"import_s": float(out[0]), "first_run_s": float(out[1])}


def compilation() -> dict:
    """First call in a fresh process: cold (empty cache), then cached (the cache it wrote)."""
    with tempfile.TemporaryDirectory() as tmp:
        cold = first_call(tmp)
        cached = first_call(tmp)
    return {"cold": cold, "cached": cached}


def frame_benchmark(duration: float = 200.0, runs=RUNS, baseline_max_runs: int = 250,
                    repeats: int = 2) -> dict:
    """Every measurement of the module (printed as it goes)."""
    rows = []
    engine_rate(_BatchRun, 1, 10.0)  # compile (or load) the kernel before timing
    def best(a, b):
        return a if b is None or a["wall_s"] <= b["wall_s"] else b

    for n in runs:
        # Interleaved and repeated, the best of each: the machine's load varies in a run.
        ours = old = None
        for _ in range(repeats):
            ours = best(engine_rate(_BatchRun, n, duration), ours)
            if n <= baseline_max_runs:
                old = best(engine_rate(NumpyFrameRun, n, duration), old)
        floor = idm_floor(n, ours["vehicles_per_run"])
        row = {"runs": n, "compiled": ours, "numpy_frame": old, "idm_floor_ns": floor}
        rows.append(row)
        msg = (f"  runs {n:4d} ({ours['vehicles_per_run']:.0f} veh/run): engine "
               f"{ours['ns_per_vehicle_step']:8.0f} ns/veh-step (frames "
               f"{ours['frame_ns_per_vehicle_step']:7.0f})")
        if old is not None:
            msg += (f" | numpy frame: engine {old['ns_per_vehicle_step']:8.0f} (frames "
                    f"{old['frame_ns_per_vehicle_step']:7.0f}), frames x"
                    f"{old['frame_ns_per_vehicle_step'] / ours['frame_ns_per_vehicle_step']:.0f}")
        msg += (f" | IDM floor {floor:5.1f} ns, frames x"
                f"{ours['frame_ns_per_vehicle_step'] / floor:.0f} the floor | CPU ns: engine "
                f"{ours['cpu_ns_per_vehicle_step']:.0f}, frames "
                f"{ours['frame_cpu_ns_per_vehicle_step']:.0f}")
        if old is not None:
            msg += (f" (numpy frame: {old['cpu_ns_per_vehicle_step']:.0f}, "
                    f"{old['frame_cpu_ns_per_vehicle_step']:.0f})")
        print(msg, flush=True)
    prof = profile(max(runs), duration)
    print(f"  profile of the engine, combined D, {max(runs)} runs x {duration:g} s "
          f"(top by own time):")
    print("\n".join("    " + ln for ln in prof.splitlines()))
    comp = compilation()
    print(f"  first call in a fresh process (import + 10 s run): cold cache "
          f"{comp['cold']['import_s']:.1f} + {comp['cold']['first_run_s']:.1f} s, cached "
          f"{comp['cached']['import_s']:.1f} + {comp['cached']['first_run_s']:.1f} s", flush=True)
    return {"rows": rows, "profile": prof, "compilation": comp,
            "threads": numba.get_num_threads(), "duration_s": duration}


if __name__ == "__main__":
    frame_benchmark()
