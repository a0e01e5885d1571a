"""``--engine batch``: the highway engine's traffic model, many runs stepped together, compiled.

The gate network and its traffic are those of ``momentum-access-v0`` / ``momentum-combined-v0``
(``momentum_highway.envs.gate``), written as a structure of arrays over runs x vehicle
slots. The frames of a control period (IDM, MOBIL, lateral motion, lanes, collisions and the
surrogate safety measures) are one call of a compiled kernel
(``momentum_highway.engines.batch_kernel``, numba, threads over runs); the control tick
(entries, the gate, the speed process, exits) works on whole batches of arrays in numpy, with
no Python loop over vehicles. What is the same, number for number:

* **Level 1**: the same ``GateProcess`` (demand, FIFO
  entry queue, classes, the gate's coins), so a run has the same arrivals as in every other
  engine given its seed. Entry as in the env: at each control tick the queue's head enters the
  approach lane with the most clearance if that is at least its length + the jam distance +
  1 s at the entry speed, one vehicle per lane and tick; the gate decides at the first tick at
  which a vehicle's centre is past it (or at spawn); a refused vehicle drives on alt.
* **IDM** (highway-env 1.12 ``IDMVehicle.acceleration``, with ``MomentumVehicle``'s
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
  ``SpeedProcess`` as every engine, once per control
  period on the runs x vehicles arrays of main (its batch axis); it gives the IDM desired
  speed of each vehicle and the risks.
* **Leaving**: at each control tick, a vehicle within 1 m of the end of main or alt leaves;
  its travel time on main is from the frame it first was on main to that tick.

What is simpler (and why the numbers can differ a little; ``validate-engines`` measures it):

* **Lateral motion** is first order: the lateral speed is the env's lateral command,
  -min(KP_LATERAL, speed / length) x offset, limited to speed x sin(heading cap)
  (``max_lane_change_heading``), without highway-env's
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

Cost: Python is entered once per control period, for the tick; the kernel advances every
vehicle of every run through the period's frames and streams the safety measures into the
run's ``SafetyAccumulator`` (its totals in compiled code,
``ssm_kernel.step_rows``; the rare conflict events in Python). Arrays are as wide as the
largest number of vehicles any run of the batch has at once. Each run's numbers depend only on
its own slots (a run's vehicles are sorted by (s, slot), reductions are sequential), so a run
gives the same result, bit for bit, in any batch and on any number of threads. The kernel is
compiled on first use and cached on disk next to the module (numba ``cache=True``).
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numba
import numpy as np

from momentum_highway import highway_params
from momentum_highway.actuation import SPEED_ACTUATIONS
from momentum_highway.engines.base import Engine, GateEpisode
from momentum_highway.engines.batch_kernel import (
    P_NAMES,
    SLOT_KEYS,
    advance,
    place_entries,
    road_counts,
)
from momentum_highway.gate_process import GateProcess
from momentum_highway.highway_params import (
    IDM_CONSTANTS,
    JAM_DISTANCE,
    KP_LATERAL,
    max_lane_change_heading,
)
from momentum_highway.safety import SafetyAccumulator
from momentum_highway.scenarios import GateSetup
from momentum_highway.speed_process import SpeedProcess
from momentum_highway.trajectories import TrajectoryRecorder

__all__ = ["BatchEngine", "IDM_PARAMS", "idm_acceleration"]

LANE_WIDTH = highway_params.LANE_WIDTH
SIMULATION_FREQUENCY = 5  # Hz, the gate envs' (envs/gate.py)
ENTRY_HEADWAY_S = 1.0  # s of entry speed the env keeps free ahead of a new vehicle
EXIT_MARGIN = 1.0  # m before the end of main or alt at which a vehicle leaves (envs/gate.py)
APPROACH, MAIN, ALT = 0, 1, 2  # road codes
ROAD_NAMES = np.array(["approach", "main", "alt"])  # as the gate envs name them
_ROUTE, _T_ENTER, _RISK_SELF, _RISK_OTHER, _CRASHED = (
    SLOT_KEYS.index(k) for k in ("route", "t_enter", "risk_self", "risk_other", "crashed"))
#: the slot arrays a vehicle's row takes as ints: vid, arrival, kind, route, lane changes
_ROW_INTS = [SLOT_KEYS.index(k) for k in ("vid", "arrival", "kind", "route", "lane_changes")]
#: zones of the surrogate safety measures, as the highway engine's (envs/momentum_env.py)
SAFETY_ZONES = ("main", "other")
#: at least this many runs per thread of the compiled frame (at most ``NUMBA_NUM_THREADS``
#: threads; the same results on any number): a thread costs about 0.1 ms per control period,
#: the frames of a period about 10 us per run
PARALLEL_MIN_RUNS = 32


# ------------------------------------------------------------ the control tick, compiled
# Who leaves, who is at the gate, who is on main, and the speed tick's outputs: each takes
# ``valid`` and the (keys, runs, slots) ``state`` block (and the used width ``w`` of the
# slots, where it reads only those), and replaces a chain of numpy calls over (runs, slots)
# arrays with one loop, with the same comparisons and additions in the same order (the same
# numbers to the last bit).
_KIND = SLOT_KEYS.index("kind")
_S = SLOT_KEYS.index("s")
_V = SLOT_KEYS.index("v")
_V0 = SLOT_KEYS.index("v0")
_VID = SLOT_KEYS.index("vid")
_ARRIVAL = SLOT_KEYS.index("arrival")
_COMPLIANT = SLOT_KEYS.index("compliant")
_SEEN_MASS = SLOT_KEYS.index("seen_mass")
_VREF = SLOT_KEYS.index("vref")


@numba.njit(cache=True, error_model="numpy")
def _leaving(valid, state, exit_at):  # pragma: no cover - compiled
    """The vehicles past ``exit_at[route]`` (the end of main or alt less the exit margin) on
    a decided route, in (run, slot) order: their runs and their slot arrays (keys, vehicles);
    their slots are freed."""
    runs, slots = valid.shape
    out = np.zeros((runs, slots), np.bool_)
    n = 0
    for r in range(runs):
        for k in range(slots):
            if not valid[r, k]:
                continue
            rt = int(state[_ROUTE, r, k])
            if rt > 0:
                rt = min(rt, 2)
                if state[_S, r, k] >= exit_at[rt]:
                    out[r, k] = True
                    n += 1
    run = np.empty(n, np.int64)
    rows = np.empty((state.shape[0], n))
    i = 0
    for r in range(runs):
        for k in range(slots):
            if out[r, k]:
                run[i] = r
                rows[:, i] = state[:, r, k]
                valid[r, k] = False
                i += 1
    return run, rows


@numba.njit(cache=True, error_model="numpy")
def _fewest_free(valid):  # pragma: no cover - compiled
    """The fewest free slots of any run."""
    runs, slots = valid.shape
    fewest = slots
    for r in range(runs):
        free = 0
        for k in range(slots):
            if not valid[r, k]:
                free += 1
        fewest = min(fewest, free)
    return fewest


@numba.njit(cache=True, error_model="numpy")
def _at_gate(valid, state, r, k, gate_x):  # pragma: no cover - compiled
    """Slot k of run r holds an undecided vehicle whose centre is past the gate."""
    return valid[r, k] and state[_ROUTE, r, k] == 0 and state[_S, r, k] >= gate_x


@numba.njit(cache=True, error_model="numpy")
def _on_main(valid, state, r, k, approach_length):  # pragma: no cover - compiled
    """Slot k of run r holds a vehicle routed to main and past the approach."""
    return (valid[r, k] and state[_ROUTE, r, k] == MAIN
            and not state[_S, r, k] < approach_length)


@numba.njit(cache=True, error_model="numpy")
def _gate_arrivals(valid, state, w, gate_x):  # pragma: no cover - compiled
    """The undecided vehicles whose centre is past ``gate_x``, per run oldest first: their
    arrival ticks (runs, m) padded with -1 and their slots; m is the most of any run (>= 1)."""
    runs = valid.shape[0]
    m = 1
    for r in range(runs):
        c = 0
        for k in range(w):
            if _at_gate(valid, state, r, k, gate_x):
                c += 1
        m = max(m, c)
    ids = np.full((runs, m), -1, np.int64)
    slot = np.zeros((runs, m), np.int64)
    for r in range(runs):
        c = 0
        for k in range(w):
            if _at_gate(valid, state, r, k, gate_x):
                tick = np.int64(state[_ARRIVAL, r, k])
                # insertion by arrival tick (unique within a run)
                j = c
                while j > 0 and ids[r, j - 1] > tick:
                    ids[r, j] = ids[r, j - 1]
                    slot[r, j] = slot[r, j - 1]
                    j -= 1
                ids[r, j] = tick
                slot[r, j] = k
                c += 1
    return ids, slot


@numba.njit(cache=True, error_model="numpy")
def _set_routes(state, ids, slot, admitted):  # pragma: no cover - compiled
    """The gate's decisions (``admitted``, aligned with ``_gate_arrivals``' ``ids`` and
    ``slot``) as the vehicles' routes: main or alt."""
    runs, m = ids.shape
    for r in range(runs):
        for j in range(m):
            if ids[r, j] >= 0:
                state[_ROUTE, r, slot[r, j]] = MAIN if admitted[r, j] else ALT


@numba.njit(cache=True, error_model="numpy")
def _speed_inputs(valid, state, w, approach_length, k_top, k_mass):  # pragma: no cover
    """The speed process's inputs of the vehicles on main, packed to the left in slot order,
    (runs, m) each with m the most of any run: the mask, vid, position along main, speed, true
    mass, own desired speed (the kind's maximum capped by main's limit), seen mass, compliance,
    coin key (arrival tick) and the vehicle's slot; 0 (1 for masses) past a run's vehicles.

    Packed, the process's arrays are about half as wide as the slots (a vehicle's v*, exposure
    and risks depend on who is on main, not on slots; a run's risk is summed in slot order
    either way: the slots left out add exact zeros)."""
    runs = valid.shape[0]
    m = 0
    for r in range(runs):
        c = 0
        for k in range(w):
            if _on_main(valid, state, r, k, approach_length):
                c += 1
        m = max(m, c)
    on = np.zeros((runs, m), np.bool_)
    vid = np.zeros((runs, m), np.int64)
    key = np.zeros((runs, m), np.int64)
    slot = np.zeros((runs, m), np.int64)
    x = np.zeros((runs, m))
    v = np.zeros((runs, m))
    top = np.zeros((runs, m))
    mass = np.ones((runs, m))
    seen = np.ones((runs, m))
    comply = np.zeros((runs, m), np.bool_)
    for r in range(runs):
        j = 0
        for k in range(w):
            if not _on_main(valid, state, r, k, approach_length):
                continue
            s = state[_S, r, k]
            kd = int(state[_KIND, r, k])
            on[r, j] = True
            slot[r, j] = k
            vid[r, j] = np.int64(state[_VID, r, k])
            key[r, j] = np.int64(state[_ARRIVAL, r, k])
            x[r, j] = s - approach_length
            v[r, j] = state[_V, r, k]
            top[r, j] = k_top[kd]
            mass[r, j] = k_mass[kd]
            seen[r, j] = state[_SEEN_MASS, r, k]
            comply[r, j] = state[_COMPLIANT, r, k] > 0
            j += 1
    return on, vid, x, v, mass, top, seen, comply, key, slot


@numba.njit(cache=True, error_model="numpy")
def _apply_speed(state, on, slot, actuated, desired, risk_self, risk_other, run_risk
                 ):  # pragma: no cover - compiled
    """The speed tick's outputs (packed as ``_speed_inputs`` packs) into the vehicles' slots
    (v*, desired speed, risks), and each run's risk summed in slot order
    (``SpeedTick.run_risk``) into ``run_risk``."""
    runs, m = on.shape
    for r in range(runs):
        for j in range(m):
            if on[r, j]:
                k = slot[r, j]
                state[_VREF, r, k] = actuated[r, j]
                state[_V0, r, k] = desired[r, j]
                state[_RISK_SELF, r, k] += risk_self[r, j]
                state[_RISK_OTHER, r, k] += risk_other[r, j]
        if m:
            a, b = risk_self[r, 0], risk_other[r, 0]
            for j in range(1, m):
                a += risk_self[r, j]
                b += risk_other[r, j]
            run_risk[r, 0] = a
            run_risk[r, 1] = b
        else:
            run_risk[r, 0] = 0.0
            run_risk[r, 1] = 0.0


@dataclass(frozen=True)
class IDMParams:
    """highway-env's IDM/MOBIL constants (``momentum_highway.highway_params``, checked against
    its classes by the tests, so they cannot drift)."""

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
    kp_lateral: float = KP_LATERAL


IDM_PARAMS = IDMParams()
"""highway-env's IDM/MOBIL constants as the batch engine uses them (no lane-change overrides)."""

#: highway-env's MOBIL attribute -> the ``IDMParams`` field it sets (lane-change overrides).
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

    The free-road term is ``comfort_acc_max * (1 - (max(v_ego, 0) / |v0_ego|) ** delta)``;
    with a front vehicle, ``comfort_acc_max * (d* / distance) ** 2`` is subtracted, d* the
    desired gap (centre to centre: the jam distance bumper to bumper, plus half of both
    lengths, plus the time headway and the approach term). ``v0_ego`` and ``distance`` are
    kept away from zero as highway-env's ``utils.not_zero`` does (|x| >= 0.01). The
    arrays broadcast together.

    Parameters
    ----------
    v_ego : float or array_like
        The vehicles' speeds, m/s.
    v0_ego : float or array_like
        Their desired speeds (already clipped by the lane's limit), m/s.
    distance : float or array_like
        Centre-to-centre distance to the front vehicle along the lane, m; inf where there is
        none.
    v_front : float or array_like
        The front vehicle's speed, m/s (ignored where ``distance`` is inf).
    len_ego : float or array_like
        The vehicles' lengths, m.
    len_front : float or array_like
        The front vehicle's length, m (ignored where ``distance`` is inf).
    p : IDMParams, default IDM_PARAMS
        The IDM constants ([`IDM_PARAMS`][momentum_highway.engines.batch.IDM_PARAMS]:
        highway-env's).

    Returns
    -------
    numpy.ndarray
        The IDM acceleration, m/s**2, not clipped.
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


class _BatchRun:
    """The state of ``len(seeds)`` runs of one setup, and their stepping."""

    #: A body still reaching into the lane it left counts on it (see the module docstring);
    #: False gives highway-env's membership (current and target lane only).
    count_straddlers = True

    SLOT_KEYS = SLOT_KEYS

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
        kinds = setup.fleet.kinds
        self.k_len = np.array([k.length for k in kinds])
        self.k_wid = np.array([k.width for k in kinds])
        self.k_vmax = np.array([k.v_max for k in kinds])
        self.k_mass = np.array([k.mass for k in kinds])
        #: a kind's own desired speed on main: its maximum capped by main's limit
        self.k_top = np.minimum(self.k_vmax, self.limit[MAIN])
        #: where a vehicle leaves, per route code (m along its lane)
        self.exit_at = self.road_end - EXIT_MARGIN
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
        #: every slot array in one (keys, runs, slots) block, so compiled code takes them as
        #: one argument; ``a[key]`` is the (runs, slots) view of one
        self.state = np.zeros((len(self.SLOT_KEYS), self.n_runs, slots))
        self.a = {k: self.state[i] for i, k in enumerate(self.SLOT_KEYS)}
        #: the compiled frame's: IDM/MOBIL constants, actuation code, each run's vehicles
        #: in the order of the last frame (by s), and their number
        self._P = np.array([getattr(self.p, name) for name in P_NAMES], float)
        self._actuation_code = SPEED_ACTUATIONS.index(self.actuation)
        self.order = np.zeros((self.n_runs, slots), np.int64)
        self.n_order = np.zeros(self.n_runs, np.int64)
        #: the kernel's conflict rows of a call (per run) and their number
        self._conf = np.empty((self.n_runs, 0, 11))
        #: helper threads of the frames while ``run`` runs (None: the calling thread only)
        self._pool: ThreadPoolExecutor | None = None
        self._threads = 1
        self._n_conf = np.zeros(self.n_runs, np.int64)
        #: some run records its trajectories (the kernel's per-frame outputs are kept)
        self._recording = any(rec is not None for rec in self.recorders)
        self._no_out = ([np.zeros((1, 1, 1), np.int64) for _ in range(3)],
                        [np.zeros((1, 1, 1)) for _ in range(4)])

    # ------------------------------------------------------------------------- slots
    def _grow(self) -> None:
        self.valid = np.concatenate([self.valid, np.zeros_like(self.valid)], axis=1)
        self.state = np.concatenate([self.state, np.zeros_like(self.state)], axis=2)
        self.a = {k: self.state[i] for i, k in enumerate(self.SLOT_KEYS)}

    def _width(self) -> int:
        used = np.flatnonzero(self.valid.any(axis=0))
        return int(used[-1]) + 1 if used.size else 0

    def road_of(self, s, route) -> np.ndarray:
        """Road code: approach until past the fork with a decision, then main or alt."""
        return np.where((s < self.approach_length) | (route == 0), APPROACH, route).astype(int)

    # --------------------------------------------------------------------------- run
    def run(self) -> list[GateEpisode]:
        proc = self.proc
        threads = min(numba.config.NUMBA_NUM_THREADS, self.n_runs // PARALLEL_MIN_RUNS)
        # Helper threads for the whole run (starting one per control period cost a tenth
        # of the period's frames); none for a small batch.
        with ThreadPoolExecutor(max(threads - 1, 1)) if threads > 1 else nullcontext() as pool:
            self._pool, self._threads = pool, max(threads, 1)
            self._tick()
            for _ in range(proc.n_ticks - 1):
                self._frames(self.frames_per_tick)
                self._tick()
        self._pool, self._threads = None, 1
        return self._episodes()

    # ------------------------------------------------------------------------ frames
    def _move(self, p: IDMParams, dt: float) -> None:
        """One frame of every vehicle of every run (``p``/``dt``: the run's own, as always)."""
        if p != self.p or dt != self.dt:
            raise ValueError("the batch engine's frame runs with the run's own p and dt")
        self._frames(1)

    def _frames(self, n_frames: int) -> None:
        """``n_frames`` frames of every vehicle of every run, with the safety measures of each
        frame: one call of the compiled kernel
        (``advance``); then the frames' conflict
        events and, for the runs that record them, the trajectories."""
        times = np.empty(n_frames)
        t = self.time
        for f in range(n_frames):
            t = times[f] = round(t + self.dt, 9)
        if not self.valid.any():
            self.time = t
            return
        runs, slots = self.valid.shape
        a = self.a
        if self.order.shape[1] != slots:
            order = np.zeros((runs, slots), np.int64)
            order[:, :self.order.shape[1]] = self.order
            self.order = order
        new = self.valid & (a["ssm_slot"] < 0)
        if new.any():
            r, k = np.nonzero(new)
            a["ssm_slot"][r, k] = self.safety.register(r, a["vid"][r, k].astype(np.int64))
        cap = n_frames * 2 * slots
        if self._conf.shape[1] < cap:
            self._conf = np.empty((runs, cap, 11))
        record = self._recording
        if record:
            shape = (n_frames, runs, slots)
            out_i = [np.zeros(shape, np.int64) for _ in range(3)]
            out_f = [np.zeros(shape) for _ in range(4)]
        else:  # placeholders the kernel does not touch
            out_i, out_f = self._no_out
        *stats, frontal, rear = self.safety.kernel_arrays()
        bad = np.zeros(runs, np.int64)
        args = (n_frames, self.dt, self._P, self.valid, a["kind"], a["s"], a["y"], a["v"],
                a["v0"], a["lane"], a["tlane"], a["route"], a["timer"], a["lat_v"], a["vref"],
                a["lane_changes"], a["crashed"], a["t_enter"], times, self.lanes, self.limit,
                self.k_len, self.k_wid, self.k_vmax, self.k_cap_sin,
                float(self.approach_length), float(LANE_WIDTH), self._actuation_code,
                bool(self.count_straddlers), self.order, self.n_order, self.crashes,
                self.crashes_on_main, record, *out_i, *out_f, a["vid"], a["ssm_slot"],
                self.k_mass, tuple(stats), self.safety.ttc_threshold,
                self.safety.drac_threshold, frontal, rear, self._conf, self._n_conf, bad)
        if self._pool is None:
            advance(0, runs, *args)
        else:
            # Disjoint ranges of runs, one per thread (the kernel releases the GIL).
            bounds = np.linspace(0, runs, self._threads + 1).astype(int)
            helpers = [self._pool.submit(advance, int(lo), int(hi), *args)
                       for lo, hi in zip(bounds[1:-1], bounds[2:], strict=True)]
            advance(0, int(bounds[1]), *args)
            for h in helpers:
                h.result()
        if bad.any():
            raise FloatingPointError(f"non-finite position or speed in runs "
                                     f"{np.flatnonzero(bad).tolist()}")
        self._conflict_events(times)
        if record:
            fi = np.flatnonzero(self.valid)
            run = fi // slots
            kind = a["kind"].reshape(-1)[fi].astype(np.int64)
            for f in range(n_frames):
                road, lane, tlane = (o[f].reshape(-1)[fi] for o in out_i)
                s, v, acc, lat_v = (o[f].reshape(-1)[fi] for o in out_f)
                self._record(fi, run, kind, road, lane, tlane, s, v, acc, lat_v)
                self.time = times[f]
        self.time = t

    def _conflict_events(self, times: np.ndarray) -> None:
        """The frames' conflict rows (from the kernel, per run in row order) to the events."""
        safety, counts = self.safety, self._n_conf
        if not counts.any() and not safety._open:
            safety.steps += times.size
            safety.t = float(times[-1])
            return
        runs = np.repeat(np.arange(self.n_runs), counts)
        rows = np.concatenate([self._conf[r, :c] for r, c in enumerate(counts) if c]
                              ) if counts.any() else np.zeros((0, 11))
        frame = rows[:, 0].astype(np.int64)
        for f, t in enumerate(times):
            m = frame == f
            c = rows[m]
            safety.conflict_step(float(t), self.dt, runs[m], c[:, 1].astype(np.int64),
                                 c[:, 2].astype(np.int64), c[:, 3].astype(np.int64), c[:, 4],
                                 c[:, 5], c[:, 6], c[:, 7], c[:, 8], c[:, 9], c[:, 10])

    def _record(self, fi, run, kind, road, lane, tlane, s, v, acc, lat_v) -> None:
        """After a frame, as the env's ``observe_frame``: the trajectories of the runs that
        record them (the safety measures are the kernel's)."""
        t = round(self.time + self.dt, 9)
        vid = self.a["vid"].reshape(-1)[fi].astype(np.int64)
        x = np.where(road == APPROACH, s, s - self.approach_length)  # along its own road
        mass, length = self.k_mass[kind], self.k_len[kind]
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
        w = self._width()  # the gate changes routes, not slots
        if gate_x is not None:
            self._gate(gate_x, w)
        self._speed_control_and_exposure(w)
        self._end_tick()

    def _remove_finished(self) -> None:
        run, g = _leaving(self.valid, self.state, self.exit_at)
        if run.size:
            # Their slot arrays as they leave; the table's rows are made once, at the end
            # (``_episodes``), for every vehicle at once.
            self.done.append({"run": run, "slots": g, "time": np.full(run.size, self.time)})

    def _rows(self, r: np.ndarray, g: np.ndarray, t: np.ndarray | None
              ) -> dict[str, np.ndarray]:
        """The vehicle table's rows of vehicles of runs ``r`` whose slot arrays are ``g``
        (keys, vehicles), and who left at times ``t`` (None: still on the road)."""
        ints = g[_ROW_INTS].astype(np.int64)
        vid, arrival, kind, route, lane_changes = ints
        t_enter = g[_T_ENTER]
        if t is not None:
            t_exit = np.where((route == MAIN) & np.isfinite(t_enter), t, np.nan)
        else:
            t_exit = np.full(r.size, np.nan)
        # (a vehicle's reports stop with it: its count of lost ones is final when it leaves)
        return {"run": r, "vid": vid, "arrival": arrival, "kind": kind, "route": route,
                "t_enter_main": t_enter, "t_exit_main": t_exit,
                "risk_self": g[_RISK_SELF], "risk_other": g[_RISK_OTHER],
                "lane_changes": lane_changes,
                "reports_lost": self.speed.reports_lost(vid, r),
                "crashed": g[_CRASHED] > 0}

    def _insert(self) -> None:
        """The queue's heads onto the approach, as the env's spawn (``place_entries``)."""
        proc, net = self.proc, self.setup.network
        n_lanes = net.approach_lanes
        heads = proc.queue_heads(n_lanes)
        if not (heads >= 0).any():
            return
        # Room for a full tick of entries in every run (a run's slot choice does not depend
        # on the batch's width: the first free slot).
        if _fewest_free(self.valid) < n_lanes:
            self._grow()
        placed = place_entries(
            heads, proc.kind, proc.decision, proc.compliant, proc.seen_mass, self.valid,
            self.state, self.next_vid, self.k_len, self.k_vmax, float(net.approach_speed),
            float(self.approach_length), float(JAM_DISTANCE), float(ENTRY_HEADWAY_S),
            float(LANE_WIDTH), float(self.p.lane_change_delay))
        proc.enter_counts(placed)

    def _gate(self, gate_x: float, w: int | None = None) -> None:
        # Arrival ticks at the gate, oldest first, padded with -1 (at least one column).
        w = self._width() if w is None else w
        ids, slot = _gate_arrivals(self.valid, self.state, w, gate_x)
        _set_routes(self.state, ids, slot, self.proc.decide(ids))

    def _speed_control_and_exposure(self, w: int | None = None) -> None:
        """The speed process's tick on the vehicles on main (once per tick, even with none),
        packed in slot order (``_speed_inputs``): S_i, v* and the exposure depend on who is
        on main, not on their slots, and a run's risk is summed sequentially in slot order."""
        on_main, vid, x, v, mass, top, seen, comply, key, slot = _speed_inputs(
            self.valid, self.state, self._width() if w is None else w,
            float(self.approach_length), self.k_top,
            self.k_mass)
        out = self.speed.step(on_main, vid, x, 0, v, mass, top, seen_mass=seen,
                              compliant=comply, key=key)
        _apply_speed(self.state, on_main, slot, out.actuated, out.desired, out.risk_self,
                     out.risk_other, self.tick_risk)

    def _end_tick(self) -> None:
        proc = self.proc
        n_classes = proc.n_classes
        a = self.a
        on_main, on_approach, on_alt = road_counts(
            self.valid, a["s"], a["route"], a["kind"],
            np.ascontiguousarray(proc.kind_class, np.int64), float(self.approach_length),
            n_classes)
        proc.end_tick(on_main=on_main, on_approach=on_approach, on_alt=on_alt,
                      risk_self=self.tick_risk[:, 0], risk_other=self.tick_risk[:, 1])

    # ------------------------------------------------------------------------ result
    def _episodes(self) -> list[GateEpisode]:
        run_of, slot_of = np.nonzero(self.valid)  # the vehicles still on the road
        parts = [self._rows(run_of, self.state[:, run_of, slot_of], None)]
        if self.done:
            left = {key: np.concatenate([d[key] for d in self.done], axis=-1)
                    for key in self.done[0]}
            self.done = []  # the run is over: its per-tick pieces go as they are joined
            parts.append(self._rows(left["run"], left["slots"], left["time"]))
            del left
        rows = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        order = np.lexsort((rows["vid"], rows["run"]))
        rows = {k: v[order] for k, v in rows.items()}
        bounds = np.searchsorted(rows["run"], np.arange(self.n_runs + 1))
        names = np.array([k.name for k in self.setup.fleet.kinds], dtype=str)
        route_names = np.array(["approach", "main", "alt"], dtype=str)
        # The safety tables of every run at once, sorted by run (a run's rows are those of
        # its own table): one pass over the batch's vehicles, not one per run.
        veh = self.safety.vehicle_table()
        events = self.safety.events()
        # Its measures are in the tables now: the run's accumulator (per-vehicle totals and
        # the index of every vehicle of the batch) goes before the episodes are built.
        self.safety = SafetyAccumulator(SAFETY_ZONES)
        histories = self.proc.take_histories()
        veh_bounds = np.searchsorted(veh["run"], np.arange(self.n_runs + 1))
        event_bounds = np.searchsorted(events["run"], np.arange(self.n_runs + 1))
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
            vlo, vhi = veh_bounds[run], veh_bounds[run + 1]
            elo, ehi = event_bounds[run], event_bounds[run + 1]
            safety = {f"veh_{k}": v[vlo:vhi] for k, v in veh.items()}
            safety.update({f"event_{k}": v[elo:ehi] for k, v in events.items()})
            # A run's rows are its own, numbered 0 as in every engine, whatever its slot in
            # the batch (so a run gives the same series in any batch).
            safety["veh_run"] = np.zeros_like(safety["veh_run"])
            safety["event_run"] = np.zeros_like(safety["event_run"])
            episodes.append(GateEpisode(
                history={k: v[run] for k, v in histories.items()}, vehicles=vehicles,
                crashes=int(self.crashes[run]), crashes_on_main=int(self.crashes_on_main[run]),
                period=self.setup.period, engine=BatchEngine.name, safety=safety))
        return episodes


class BatchEngine(Engine):
    """Many runs of one gate setup stepped together (see the module docstring)."""

    name = "batch"
    # Runs per batch: the tick's numpy calls are shared by all of them and the compiled
    # frame runs in parallel over them (``python -m benchmarks``,
    # docs/results/benchmarks.md), and 250 runs of the paper's 3600 s hold well under 1 GB
    # per worker.
    batch_size = 250
    traffic = True
    records_trajectories = True
    supports_overtake = False  # the overtake scene runs on the highway and SUMO engines
    overtake_trajectories = False
    one_run_per_process = False

    def run_gate(self, setup: GateSetup, seed: int, *,
                 trajectories: str | Path | None = None) -> GateEpisode:
        """One run of a gate study: a batch of one
        ([`run_gate_batch`][momentum_highway.engines.batch.BatchEngine.run_gate_batch]).

        Parameters
        ----------
        setup : GateSetup
            The run in preset terms
            ([`resolve_gate_setup`][momentum_highway.scenarios.resolve_gate_setup]).
        seed : int
            The run seed (split by [`run_streams`][momentum_highway.gate_process.run_streams]).
        trajectories : str or pathlib.Path, optional
            A ``.npz`` path where the run's
            [`TrajectoryRecorder`][momentum_highway.trajectories.TrajectoryRecorder] table is
            written; None: none is recorded.

        Returns
        -------
        GateEpisode
            The run's [`GateEpisode`][momentum_highway.engines.base.GateEpisode].

        Raises
        ------
        ValueError
            For a control period that is not a whole number of the 5 Hz frames, or a seed
            the gate process refuses.
        FloatingPointError
            When a vehicle's position or speed becomes non-finite.
        """
        return self.run_gate_batch([setup], [seed], trajectories=[trajectories])[0]

    def run_gate_batch(self, setups: Sequence[GateSetup], seeds: Sequence[int], *,
                       trajectories: Sequence[str | Path | None] | None = None
                       ) -> list[GateEpisode]:
        """Runs of equal setups are stepped together; ``trajectories``: per run, a path for
        its trajectory table (``.npz``), or None.

        The runs are grouped by equal setups (``==``); each group is one batch of runs
        stepped in lockstep, and a run's result does not depend on the batch it is in.

        Parameters
        ----------
        setups : sequence of GateSetup
            One setup per run.
        seeds : sequence of int
            One run seed per run.
        trajectories : sequence of str or pathlib.Path or None, optional
            One ``.npz`` path (or None: not recorded) per run; None: none recorded.

        Returns
        -------
        list of GateEpisode
            One per run, in the order of ``setups`` (empty for no runs).

        Raises
        ------
        ValueError
            For sequences of different lengths, a control period that is not a whole number
            of the 5 Hz frames, or a seed the gate process refuses.
        FloatingPointError
            When a vehicle's position or speed becomes non-finite.
        """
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
