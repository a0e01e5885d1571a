"""The momentum layer of one highway-env env: the part every wrapper of this package shares.

One [`MomentumLayer`][momentum_highway.envs.wrappers.layer.MomentumLayer] lives on each wrapped env (``momentum_layer(env)``); the wrappers
only plug their piece into it: the kinds (``MassAssignment``), the spawn gate
(``MomentumAccessGate``) and the speed policy (``MomentumSpeedControl``). The layer runs them
in one fixed order, whatever the order the wrappers were stacked in:

* at reset, once the env has built its scene (before the first observation): kinds for every
  vehicle, the gate on every vehicle the env created (a refused one is removed), then the
  first control tick;
* on each vehicle the env spawns during the episode (``_spawn_vehicle``): its kind, the gate;
* before every simulation frame, once the vehicles have chosen their actions: the speed
  actuation (``cap``, ``hold``) bounds the compliant vehicles' accelerations;
* after every simulation frame: kinds for any new vehicle (and, if the env draws at all,
  every kind's colour), then, on the simulated-time clock of each (``period``), a gate tick
  and a speed tick; and the frame's surrogate safety measures (``momentum_highway.safety``):
  the road is captured after every frame, and the frames' steps run, in order, in one
  compiled call before anything reads them (the next speed tick, ``info["momentum"]``, or
  ``layer.safety``), so the measures are those of every frame, to the last bit.

A speed tick runs the same Level 2 as every engine
([`SpeedProcess`][momentum_highway.speed_process.SpeedProcess]) on ``vehicle_arrays`` of the road's vehicles (S_i is formed per highway-env edge,
any lane, as in the paper's SUMO code): the reports and their loss, the advice delay, the
compliance and seen-mass draws per vehicle, ``v*``, ``metrics.exposure`` for dv_self / dv_other;
the speed policy (if any) writes ``v*`` into target speeds (``target``, ``cap``), and
``ExposureTracker`` keeps the running risks (time integral of max(0, dv - threshold), sampled
once per period).

``info["momentum"]`` ([`MomentumLayer.snapshot`][momentum_highway.envs.wrappers.layer.MomentumLayer.snapshot]), SI units, a dict of:

* scalars: ``time`` (simulated s since reset), ``ego_index`` (row of highway-env's first
  controlled vehicle in ``vehicles``, -1 if none); with a gate, ``requested``, ``admitted``,
  ``refused`` (dicts of class name -> count since reset, ``{"I": n, ...}``) and ``pi`` (the
  controller output the next decision uses);
* ``vehicles``: a [`VehicleTable`][momentum_highway.envs.wrappers.table.VehicleTable], one row per
  vehicle on the road in road order, columns ``id`` (int, unique within the episode), ``kind``
  (str), ``mass`` (kg), ``speed`` (m/s), ``reference_speed`` (``v*`` of the last control tick, m/s;
  NaN before the vehicle's first tick and for an agent under ``ego="none"``), ``target_speed``
  (the IDM/agent target, m/s; NaN without one), ``dv_self``, ``dv_other`` (m/s, now),
  ``risk_self``, ``risk_other`` (m/s * s, since the vehicle appeared), ``ego`` (bool: a
  controlled vehicle), ``compliant`` (bool: it follows ``v*``), ``road`` (int code of its
  highway-env edge; S_i never spans two codes), ``position`` (m along its lane), ``ttc`` (s,
  now, to the vehicle ahead on its lane or target lane; inf: not closing or none ahead, NaN:
  overlapping it alongside, or before the first frame; ``momentum_highway.safety``);
* ``agents``: a ``VehicleTable`` with one row per controlled vehicle, in highway-env's order
  (``env.controlled_vehicles``; one row for a single-agent task): ``row`` (its row in
  ``vehicles``, -1 if it is not on the road), ``id``, ``kind``, ``mass``, ``speed``,
  ``reference_speed`` (its ``v*``: advice, or its cap under ``ego="cap"``), ``ttc``,
  ``injury_self`` and ``injury_other`` (s: time integral since reset, sampled every simulation
  frame, of P(MAIS3+) of the NHTSA frontal curve at the speed change it would suffer striking
  the vehicle ahead, and of the rear-end curve at the one it would inflict), ``risk_self``,
  ``risk_other``.

The tables are neither dicts nor ndarrays, so gymnasium's vector envs keep one per sub-env in
an object array: ``info["momentum"]["vehicles"][k]["mass"]`` is sub-env k's masses, with
``info["momentum"]["_vehicles"][k]`` True when sub-env k reported; the scalars stack into one
array each (``info["momentum"]["time"][k]``). ``table.to_frame()`` gives a pandas DataFrame.
No top-level entry is ever NaN: ``check_env`` compares scalars with ``==`` (NaN != NaN), so a
value that can be undefined (an agent's TTC, its injury exposure) lives in a table, whose
``==`` counts NaN equal to NaN.
"""

from __future__ import annotations

import itertools
from typing import Protocol

import gymnasium as gym
import numba
import numpy as np
from highway_env.road.lane import StraightLane

from momentum_highway._validation import as_positive
from momentum_highway.controllers.speed import MomentumSpeedController
from momentum_highway.envs.momentum_env import MomentumEnv, vehicle_arrays
from momentum_highway.envs.wrappers.hooks import scene_hooks
from momentum_highway.envs.wrappers.table import VehicleTable
from momentum_highway.metrics import ExposureTracker, exposure
from momentum_highway.safety import SafetyAccumulator
from momentum_highway.scenarios import SpeedControlConfig
from momentum_highway.speed_process import SpeedProcess
from momentum_highway.ssm_kernel import BAD_ROWS, vehicle_step_rows

__all__ = ["ControlClock", "LayerPart", "MomentumLayer", "check_seed", "momentum_layer",
           "part_rng", "task_name"]

SPEED_DEFAULTS = SpeedControlConfig()
"""Thresholds, radius and period of ``v*`` and of the exposure when no speed control is set."""

_ATTRIBUTE = "momentum_layer"


def check_seed(name: str, seed: object) -> int | None:
    """A seed as numpy's ``SeedSequence`` takes it.

    Parameters
    ----------
    name : str
        The parameter's name, for the error message.
    seed : object
        None, an integer >= 0, or an integral float (``3.0``, from JSON).

    Returns
    -------
    int or None
        ``seed`` as an int, or None.

    Raises
    ------
    ValueError
        If ``seed`` is not None and not an integer >= 0 (a bool is refused).
    """
    if seed is None:
        return None
    integral = isinstance(seed, (int, np.integer)) or (
        isinstance(seed, (float, np.floating)) and float(seed).is_integer())
    if isinstance(seed, (bool, np.bool_)) or not integral or seed < 0:
        raise ValueError(f"{name} must be None or an integer >= 0 (got {seed!r})")
    return int(seed)


def part_rng(seed: int | None, stream: int) -> np.random.Generator:
    """The generator of one part of the layer: its own stream of the episode's seed.

    Each part (kinds, compliance, gate) draws from its own stream, so adding a wrapper never
    changes what another one draws.

    Parameters
    ----------
    seed : int or None
        The episode's seed (>= 0); None seeds from fresh OS entropy.
    stream : int
        The part's stream (``MASS_STREAM``, ``SPEED_STREAM``, ``GATE_STREAM``).

    Returns
    -------
    numpy.random.Generator
        A generator on ``SeedSequence(seed, spawn_key=(stream,))``.
    """
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(stream,)))


def task_name(env) -> str:
    """The name of a highway-env task, for messages.

    Parameters
    ----------
    env : gymnasium.Env
        The env, possibly wrapped.

    Returns
    -------
    str
        Its registered id (``intersection-v0``), or its class name if it has none.
    """
    spec = getattr(env.unwrapped, "spec", None)
    return spec.id if spec is not None else type(env.unwrapped).__name__


class LayerPart(Protocol):
    """What the layer needs from a part plugged into it (the kinds, the gate, the speed
    policy)."""

    def reseed(self, seed: int | None) -> None:
        """Seed the part's generator.

        Parameters
        ----------
        seed : int or None
            Reset's seed (>= 0); None only at construction.
        """

    def begin_episode(self) -> None:
        """Forget the previous episode (called at every reset, before the scene is built)."""


class ControlClock:
    """Ticks once every ``period`` s of simulated time, counted in frames since reset.

    The tick at t = 0 is the caller's (at reset); [`due`][momentum_highway.envs.wrappers.layer.ControlClock.due]
    is then true at the first frame at or past each multiple of the period, so a period that
    is not a whole number of frames still ticks on average once per period.

    Parameters
    ----------
    period : float
        The period, s (> 0).

    Raises
    ------
    ValueError
        If ``period`` is not finite and > 0.
    """

    def __init__(self, period: float) -> None:
        self.period = float(as_positive("period", period))
        self.next = self.period

    def due(self, t: float) -> bool:
        """Whether a tick is due at time ``t``; if so, the next one is scheduled.

        Parameters
        ----------
        t : float
            Simulated time since reset, s.

        Returns
        -------
        bool
            True at the first call at or past the next multiple of the period (1e-9 s early
            counts, against round-off of frame counts times dt).
        """
        if t < self.next - 1e-9:
            return False
        self.next += self.period
        return True


_VEHICLE_COLUMNS = ("id", "kind", "mass", "speed", "reference_speed", "target_speed", "dv_self",
                    "dv_other", "risk_self", "risk_other", "ego", "compliant", "road",
                    "position", "ttc")
"""The columns of ``info["momentum"]["vehicles"]``, in order (see the module docstring)."""

_AGENT_COLUMNS = ("row", "id", "kind", "mass", "speed", "reference_speed", "ttc", "injury_self",
                  "injury_other", "risk_self", "risk_other")
"""The columns of ``info["momentum"]["agents"]``, in order."""

_MAX_PENDING = 64
"""Frames whose safety steps may wait for one compiled call (a tick or a snapshot runs them
sooner)."""

_NO_X = np.zeros(0)
"""``x_other`` of a frame without vehicles on lanes other than straight ones (never read)."""


@numba.njit(cache=True)
def _frame_columns(lane_key, target_key, position, lane_edge, lane_no, straight, start,
                   direction, edge_code, n_codes, x_other):  # pragma: no cover - compiled
    """Road code, lane, target lane and x along the lane of each vehicle of a frame.

    ``lane_key``/``target_key``: each vehicle's row in the lane tables (target -1: none);
    ``edge_code``: road code of each edge (-1: none yet; a new one is numbered here, in
    vehicle order, as ``dict.setdefault`` would); x = (p - start) . direction on a straight
    lane, term by term as ``momentum_env.lane_positions``, else ``x_other``."""
    n = lane_key.size
    road = np.empty(n, np.int64)
    lane = np.empty(n, np.int64)
    target = np.empty(n, np.int64)
    x = np.empty(n)
    for i in range(n):
        k = lane_key[i]
        e = lane_edge[k]
        if edge_code[e] < 0:
            edge_code[e] = n_codes[0]
            n_codes[0] += 1
        road[i] = edge_code[e]
        lane[i] = lane_no[k]
        t = target_key[i]
        target[i] = lane_no[t] if t >= 0 and lane_edge[t] == e else lane_no[k]
        if straight[k]:
            x[i] = ((position[i, 0] - start[k, 0]) * direction[k, 0]
                    + (position[i, 1] - start[k, 1]) * direction[k, 1])
        else:
            x[i] = x_other[i]
    return road, lane, target, x


@numba.njit(cache=True)
def _frames_step(offsets, lane_key, target_key, position, x_other, ids, speed, mass_of,
                 length_of, dt,
                 lane_edge, lane_no, straight, start, direction, edge_code, n_codes, slot_of,
                 ttc_threshold, drac_threshold, frontal, rear, time_s, tet_s, tit_s2,
                 inj_self_s, inj_other_s, inj_received_s, min_ttc, max_drac, last_ttc
                 ):  # pragma: no cover - compiled
    """The safety steps of several frames, in order, in one call: for frame f, the rows
    ``offsets[f]:offsets[f + 1]`` of the per-vehicle arrays, ``_frame_columns`` then
    ``vehicle_step_rows`` (one step of ``dt[f]`` s), exactly as one call per frame would.

    ``mass_of``/``length_of``/``slot_of``: each vehicle id's mass (kg), length (m) and row in
    the accumulator (-1: none yet). Returns (code, the frame it concerns, road, x, each row's
    TTC after its step, its mass, and the conflict rows' frame, follower id, leader id and
    (8, conflicts) values). code -1: a vehicle has no row yet
    (nothing was changed: register it and call again); else the ``vehicle_step_rows`` code
    of that frame (0: every frame done; otherwise the frames before it are done)."""
    n_frames = offsets.size - 1
    total = offsets[n_frames]
    road = np.empty(total, np.int64)
    x = np.empty(total)
    ttc = np.empty(total)
    slot = np.empty(total, np.int64)
    mass = np.empty(total)
    length = np.empty(total)
    cap = 2 * total
    frame_of = np.empty(cap, np.int64)
    follower_id = np.empty(cap, np.int64)
    leader_id = np.empty(cap, np.int64)
    values = np.empty((8, cap))
    for i in range(total):
        s = slot_of[ids[i]] if ids[i] < slot_of.size else -1
        if s < 0:
            return (-1, 0, road, x, ttc, mass, frame_of[:0], follower_id[:0], leader_id[:0],
                    values[:, :0])
        slot[i] = s
        mass[i] = mass_of[ids[i]]
        length[i] = length_of[ids[i]]
    n_conflicts = 0
    for f in range(n_frames):
        a, b = offsets[f], offsets[f + 1]
        fr_road, fr_lane, fr_target, fr_x = _frame_columns(
            lane_key[a:b], target_key[a:b], position[a:b], lane_edge, lane_no, straight,
            start, direction, edge_code, n_codes, x_other[a:b] if x_other.size else x_other)
        code, follower, leader, rows = vehicle_step_rows(
            ids[a:b], fr_road, fr_lane, fr_target, fr_x, speed[a:b], mass[a:b], length[a:b],
            slot[a:b], dt[f], ttc_threshold, drac_threshold, frontal, rear, time_s, tet_s,
            tit_s2, inj_self_s, inj_other_s, inj_received_s, min_ttc, max_drac, last_ttc)
        if code:
            return (code, f, road, x, ttc, mass, frame_of[:n_conflicts],
                    follower_id[:n_conflicts], leader_id[:n_conflicts], values[:, :n_conflicts])
        for i in range(b - a):
            road[a + i] = fr_road[i]
            x[a + i] = fr_x[i]
            ttc[a + i] = last_ttc[slot[a + i]]
        for c in range(follower.size):
            frame_of[n_conflicts] = f
            follower_id[n_conflicts] = follower[c]
            leader_id[n_conflicts] = leader[c]
            for r in range(8):
                values[r, n_conflicts] = rows[r, c]
            n_conflicts += 1
    return (0, n_frames, road, x, ttc, mass, frame_of[:n_conflicts], follower_id[:n_conflicts],
            leader_id[:n_conflicts], values[:, :n_conflicts])


class _Record:
    """One frame as captured from the road, before its safety step runs (the layer runs the
    steps of the frames of a control period in one compiled call, in order).

    ``key``: (episode, frame); ``vehicles``: the road's vehicles on a lane then
    (``complete``: all of them), with ``id_list``, ``lane_key``, ``target_key`` (lane-table
    rows, -1: no target), ``position`` ((n, 2) copy, m), ``speed`` (m/s), ``x_other`` (x on a
    lane that is not straight, else 0; None without such lanes); ``t``/``dt``: the step's
    time and length (s; ``dt`` None: no safety step); ``frame``: its ``_Frame`` once made.
    """

    __slots__ = ("complete", "dt", "frame", "id_list", "key", "lane_key", "position", "speed",
                 "t", "target_key", "vehicles", "x_other")


class _Frame:
    """The road's vehicles at one moment as arrays, gathered once (``MomentumLayer.frame``).

    ``vehicles``: those on a lane (``lane_index`` not None), in road order; ``complete``:
    whether that is every vehicle on the road. Per vehicle: ``ids`` (int64) and ``id_list``,
    ``road`` (road code), ``x`` (m along its lane), ``speed`` (m/s), ``mass`` (kg); ``ttc`` (s):
    each vehicle's TTC of the safety step run on this frame, None if none was. Never changed
    once built.
    """

    __slots__ = ("complete", "id_list", "ids", "mass", "road", "speed", "ttc", "vehicles", "x")

    def __init__(self, vehicles, complete, id_list, ids, road, x, speed, mass, ttc) -> None:
        self.vehicles, self.complete, self.id_list, self.ids = vehicles, complete, id_list, ids
        self.road, self.x, self.speed, self.mass, self.ttc = road, x, speed, mass, ttc

    @classmethod
    def empty(cls, complete: bool) -> _Frame:
        return cls([], complete, [], np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0),
                   np.zeros(0), np.zeros(0), None)


class MomentumLayer:
    """Kinds, gate, speed policy, control clocks, exposure and risks of one env.

    Made by [`momentum_layer`][momentum_highway.envs.wrappers.layer.momentum_layer], once
    per env; it installs the env's [`SceneHooks`][momentum_highway.envs.wrappers.hooks.SceneHooks]
    and runs on them (see the module docstring for what runs when).

    Parameters
    ----------
    env : highway_env.envs.common.abstract.AbstractEnv
        The unwrapped highway-env env.

    Raises
    ------
    ValueError
        If ``env`` is not a highway-env env.
    """

    def __init__(self, env) -> None:
        self.env = env
        self.task = task_name(env)
        self.kinds = None  # set by MassAssignment: .assign(vehicle, agent), .ego_kinds
        self.gate = None  # set by MomentumAccessGate: .request(vehicle) -> bool, .tick(), .info()
        self.speed = None  # set by MomentumSpeedControl: .apply(...) per tick, .hold(...) per frame
        self.controller = MomentumSpeedController.from_config(SPEED_DEFAULTS)
        self.v_min = 0.0
        self.time = 0.0
        self.frames = 0
        self.tracker = ExposureTracker(self.controller.dv_self_max, self.controller.dv_other_max)
        self._safety = SafetyAccumulator()
        self.speed_clock = ControlClock(self.controller.period)
        self.process = self.new_speed_process()
        self.gate_clock: ControlClock | None = None
        self._next_id = 0
        self._agent_key: tuple = ()
        self._agent_of: dict[int, int] = {}
        self._episode = 0
        self._snapshot: tuple[tuple[int, int], dict] | None = None
        self._held: tuple[int, int] | None = None  # (episode, frames) of the last tick's hold
        self._forget_scene()
        hooks = scene_hooks(env)
        hooks.reset.append(self.begin_episode)
        hooks.scene.append(self.on_scene)
        hooks.spawn.append(self.on_spawn)
        hooks.frame.append(self.on_frame)
        self._hooks = hooks

    def _forget_scene(self) -> None:
        """Empty the per-scene caches: the lanes and roads seen, the vehicles' fixed values."""
        # Lanes (any lane index seen, as a vehicle's lane or its target): row k of the tables.
        self._lanes: dict[tuple, int] = {}
        self._edges: dict[tuple, int] = {}
        self._lane_edge: list[int] = []
        self._lane_no: list[int] = []
        self._lane_straight: list[bool] = []
        self._lane_start: list[tuple[float, float]] = []
        self._lane_direction: list[tuple[float, float]] = []
        self._lane_tables: tuple[np.ndarray, ...] | None = None
        self._curved = False  # some lane is not a StraightLane (x from its own geometry)
        self._edge_code = np.zeros(0, np.int64)  # road code of each edge, -1: none yet
        self._n_codes = np.zeros(1, np.int64)
        # Per vehicle id (fixed for a vehicle's life): mass, length, kind.
        self._mass_of = np.zeros(0)
        self._length_of = np.zeros(0)
        self._kind_of: list[str] = []
        self._slot_of = np.zeros(0, np.int64)  # row in the safety accumulator, -1: none yet
        self._pending: list[_Record] = []  # frames whose safety step has not run yet
        self._last: _Record | None = None  # the last capture of the road
        self._kinds_given: list = []  # the road's vehicles at the last give_kinds
        self._ssm_arrays: tuple | None = None  # (accumulator, its kernel arrays)

    # --- parts ------------------------------------------------------------------------------
    def plug(self, slot: str, part, owner: str) -> None:
        """Put a part into its slot; one of each per env.

        Parameters
        ----------
        slot : str
            ``"kinds"``, ``"gate"`` or ``"speed"``.
        part : LayerPart
            The part ([`LayerPart`][momentum_highway.envs.wrappers.layer.LayerPart]).
        owner : str
            The wrapper plugging it, for the error message.

        Raises
        ------
        ValueError
            If the slot is taken (the wrapper was applied twice to this env).
        """
        if getattr(self, slot) is not None:
            raise ValueError(f"{owner} is already applied to this env; wrap it only once")
        setattr(self, slot, part)
        if slot == "speed" and part.bounds_accelerations:
            # Only a policy that bounds accelerations acts before the frames.
            self._hooks.before_frame.append(self.before_frame)

    def parts(self) -> list[LayerPart]:
        """The parts plugged in, in the layer's order (kinds, gate, speed)."""
        return [p for p in (self.kinds, self.gate, self.speed) if p is not None]

    def set_speed_controller(self, controller: MomentumSpeedController, v_min: float) -> None:
        """Use the speed policy's controller from the next reset on.

        Parameters
        ----------
        controller : MomentumSpeedController
            Its thresholds, radius and period
            ([`MomentumSpeedController`][momentum_highway.controllers.speed.MomentumSpeedController]).
        v_min : float
            The road minimum speed, m/s (>= 0).
        """
        self.controller = controller
        self.v_min = float(v_min)

    @property
    def dt(self) -> float:
        """The simulation step (s)."""
        return 1.0 / self.env.config["simulation_frequency"]

    # --- hooks ------------------------------------------------------------------------------
    def begin_episode(self, seed: int | None) -> None:
        """The reset hook: reseed the parts (with a seed) and let them forget the episode.

        Parameters
        ----------
        seed : int or None
            Reset's seed; None: not reseeded.
        """
        for part in self.parts():
            if seed is not None:
                part.reseed(seed)
            part.begin_episode()

    def on_scene(self) -> None:
        """The scene hook: a new episode on the scene the env just built (kinds, gate, the
        first control tick)."""
        self._flush()  # the last episode's measures are complete
        self.time, self.frames, self._next_id = 0.0, 0, 0
        self._episode += 1
        self._forget_scene()
        ctrl = self.controller
        self.tracker = ExposureTracker(ctrl.dv_self_max, ctrl.dv_other_max)
        self._safety = SafetyAccumulator()
        self.speed_clock = ControlClock(ctrl.period)
        self.process = self.new_speed_process()
        self.gate_clock = ControlClock(self.gate.period) if self.gate is not None else None
        if self.kinds is not None:
            self.kinds.ego_kinds.check_count(len(self.env.controlled_vehicles), self.task)
        self.give_kinds()
        if self.gate is not None:
            road = self.env.road
            for v in list(road.vehicles):
                if not self._is_ego(v) and not self.gate.decided(v) and not self.gate.request(v):
                    road.vehicles.remove(v)
            self.gate.tick()
        self.speed_tick()

    def on_spawn(self, vehicle) -> bool:
        """The spawn hook: a kind for a vehicle the env creates, and the gate's decision.

        Parameters
        ----------
        vehicle : highway_env.vehicle.kinematics.Vehicle
            The new vehicle, already on the road.

        Returns
        -------
        bool
            False if the gate refuses it (the env then removes it).
        """
        agent = self.agent_index(vehicle)
        if self.kinds is not None:
            self.kinds.assign(vehicle, agent)
        return self.gate is None or agent is not None or self.gate.request(vehicle)

    def before_frame(self) -> None:
        """The hook before each simulation frame: the speed actuation bounds the compliant
        vehicles' (and under ``ego="cap"`` the agents') accelerations for the frame."""
        if self.speed is not None and self.speed.bounds_accelerations:
            vehicles = self.env.road.vehicles
            self.speed.actuate(vehicles, self._ego_flags(vehicles), self.dt)

    def on_frame(self) -> None:
        """The hook after each simulation frame: kinds, the gate and speed ticks when due, the
        frame's safety measures, the compliant targets."""
        dt = self.dt
        self.frames += 1
        self.time = self.frames * dt
        self._frame_kinds()
        if self.gate is not None and self.gate_clock.due(self.time):
            self.gate.tick()
        # The frame's safety step reads the road as it is now; it runs with the others of the
        # period, in order, in one compiled call (before anything reads the measures, the
        # tick's arrays or a snapshot). It and the tick read the same state and change
        # nothing the other reads (a tick writes target and reference speeds).
        self._pending.append(self._record(dt))
        if self.speed_clock.due(self.time):
            self.speed_tick()
        elif len(self._pending) >= _MAX_PENDING:
            self._flush()
        # A tick that applied the policy has just held the vehicles (SpeedPolicy.apply ends
        # with hold): a second hold in the same frame would change nothing.
        if self.speed is not None and self._held != (self._episode, self.frames):
            self.speed.hold_frame(self.env.road.vehicles, self._agents())

    def _frame_kinds(self) -> None:
        """``give_kinds`` after a frame: a kind for any new vehicle, and (if the env draws at
        all) every kind's colour; nothing to do for the same vehicles, undrawn."""
        vehicles = self.env.road.vehicles
        if self.env.render_mode is None and vehicles == self._kinds_given:
            return
        self.give_kinds()
        self._kinds_given = list(vehicles)

    # --- the vehicles of a frame ------------------------------------------------------------
    @property
    def safety(self) -> SafetyAccumulator:
        """The episode's surrogate safety measures, up to the last frame
        ([`SafetyAccumulator`][momentum_highway.safety.SafetyAccumulator])."""
        self._flush()
        self._ssm_arrays = None  # the caller may grow it
        return self._safety

    def frame(self) -> _Frame:
        """The vehicles on the road now, as the arrays the tick, the safety measures and the
        snapshot read: one pass over the road in road order, with what is fixed for a vehicle
        (id, mass, length, kind) or a lane (road code, number, geometry) cached.

        Returns
        -------
        _Frame
            The frame (see ``_Frame``); a vehicle seen for the first time gets its id here.
        """
        self._flush()
        return self._columns(self._record(None))

    def _frame_now(self) -> _Frame:
        """The road now: the last frame captured if the env has not stepped since and has the
        same vehicles (highway-env moves vehicles only within ``road.step``: between the last
        frame of a step and ``step``'s return it only observes them, or, in
        ``intersection-v0``, removes and spawns some), else a new capture."""
        self._flush()
        last = self._last
        if (last is not None and last.frame is not None and last.complete
                and last.key == (self._episode, self.frames)
                and last.vehicles == self.env.road.vehicles):
            return last.frame
        return self._columns(self._record(None))

    def _record(self, step_dt: float | None) -> _Record:
        """Capture the road now (what changes from frame to frame, copied); the frame's
        safety step, of ``step_dt`` s, is to run on it (None: none)."""
        rec = _Record()
        rec.key, rec.t, rec.dt, rec.frame = (self._episode, self.frames), self.time, step_dt, None
        on_road = self.env.road.vehicles
        vehicles = rec.vehicles = [v for v in on_road if v.lane_index is not None]
        rec.complete = len(vehicles) == len(on_road)
        try:
            rec.id_list = [v.momentum_id for v in vehicles]
        except AttributeError:
            rec.id_list = [self._id(v) for v in vehicles]
        lanes = self._lanes
        try:
            lane_key = [lanes[v.lane_index] for v in vehicles]
        except KeyError:
            lane_key = [self._lane_key(v.lane_index) for v in vehicles]
        rec.lane_key = lane_key
        # ``target_lane_index or lane_index``: a falsy target is none.
        targets = [getattr(v, "target_lane_index", None) for v in vehicles]
        try:
            rec.target_key = [lanes[t] if t else -1 for t in targets]
        except KeyError:
            rec.target_key = [self._lane_key(t) if t else -1 for t in targets]
        rec.position = (np.array([v.position for v in vehicles], np.float64) if vehicles
                        else np.zeros((0, 2)))
        rec.speed = [v.speed for v in vehicles]
        rec.x_other = None
        if self._curved:
            straight = self._lane_straight
            rec.x_other = [0.0 if straight[k] else float(v.lane.local_coordinates(v.position)[0])
                           for v, k in zip(vehicles, lane_key, strict=True)]
        self._last = rec
        return rec

    def _tables(self) -> tuple[np.ndarray, ...]:
        """The lane tables as the kernels take them (rebuilt after a new lane)."""
        if self._lane_tables is None:
            self._lane_tables = (
                np.array(self._lane_edge, np.int64), np.array(self._lane_no, np.int64),
                np.array(self._lane_straight, np.bool_),
                np.array(self._lane_start, np.float64).reshape(-1, 2),
                np.array(self._lane_direction, np.float64).reshape(-1, 2))
        return self._lane_tables

    def _columns(self, rec: _Record) -> _Frame:
        """The ``_Frame`` of a capture without a safety step (road codes numbered now)."""
        if not rec.vehicles:
            rec.frame = _Frame.empty(rec.complete)
            return rec.frame
        ids = np.array(rec.id_list, np.int64)
        x_other = _NO_X if rec.x_other is None else np.array(rec.x_other, np.float64)
        road, _, _, x = _frame_columns(np.array(rec.lane_key, np.int64),
                                       np.array(rec.target_key, np.int64), rec.position,
                                       *self._tables(), self._edge_code, self._n_codes, x_other)
        rec.frame = _Frame(rec.vehicles, rec.complete, rec.id_list, ids, road, x,
                           np.array(rec.speed, np.float64), self._mass_of[ids], None)
        return rec.frame

    def _flush(self) -> None:
        """Run the safety steps of the frames captured since the last flush, in order, in one
        compiled call; the last one's ``_Frame`` is kept for the tick and the snapshot."""
        if not self._pending:
            return
        pending = [rec for rec in self._pending if rec.vehicles]
        self._pending = []
        if not pending:  # frames without vehicles: no step (as a step without rows)
            return
        sizes = [len(rec.id_list) for rec in pending]
        total, n_frames = sum(sizes), len(pending)
        chain = itertools.chain.from_iterable
        ints = np.fromiter(itertools.chain(
            itertools.accumulate(sizes, initial=0), chain(rec.id_list for rec in pending),
            chain(rec.lane_key for rec in pending), chain(rec.target_key for rec in pending)),
            np.int64, n_frames + 1 + 3 * total)
        offsets, ids = ints[:n_frames + 1], ints[n_frames + 1:n_frames + 1 + total]
        keys = ints[n_frames + 1 + total:]
        floats = np.fromiter(itertools.chain(chain(rec.speed for rec in pending),
                                             (rec.dt for rec in pending)),
                             np.float64, total + n_frames)
        x_other = _NO_X
        if any(rec.x_other is not None for rec in pending):
            x_other = np.fromiter(chain(rec.x_other or [0.0] * len(rec.id_list)
                                        for rec in pending), np.float64, total)
        args = (offsets, keys[:total], keys[total:],
                np.concatenate([rec.position for rec in pending]), x_other, ids,
                floats[:total], self._mass_of, self._length_of, floats[total:])
        while True:
            acc, arrays = self._kernel_arrays()
            code, done, road, x, ttc, mass, frame_of, follower, leader, rows = _frames_step(
                *args, *self._tables(), self._edge_code, self._n_codes, self._slot_of,
                acc.ttc_threshold, acc.drac_threshold, *arrays)
            if code != -1:
                break
            self._register_slots(ids)
        acc.conflict_steps([rec.t for rec in pending[:done]],
                           [rec.dt for rec in pending[:done]], frame_of, follower, leader,
                           rows[7], rows[0], rows[1], rows[2], rows[3], rows[4], rows[5],
                           rows[6])
        if code:
            raise ValueError(BAD_ROWS[code])
        last = pending[-1]
        a = total - sizes[-1]
        last.frame = _Frame(last.vehicles, last.complete, last.id_list, ids[a:], road[a:],
                            x[a:], floats[a:total], mass[a:], ttc[a:])

    def _kernel_arrays(self) -> tuple[SafetyAccumulator, tuple[np.ndarray, ...]]:
        """The accumulator and its ``kernel_arrays``, in ``_frames_step``'s order (kept until
        a vehicle is registered or someone else reads the accumulator: either may grow it)."""
        cached = self._ssm_arrays
        if cached is None or cached[0] is not self._safety:
            *totals, frontal, rear = self._safety.kernel_arrays()
            cached = self._ssm_arrays = (self._safety, (frontal, rear, *totals))
        return cached

    def _register_slots(self, ids: np.ndarray) -> None:
        """Rows in the safety accumulator for the vehicles of ``ids`` that have none."""
        if self._slot_of.size < self._mass_of.size:
            grow = self._mass_of.size - self._slot_of.size
            self._slot_of = np.concatenate([self._slot_of, np.full(grow, -1, np.int64)])
        new = np.unique(ids[self._slot_of[ids] < 0])
        self._slot_of[new] = self._safety.register(np.zeros(new.size, np.int64), new)
        self._ssm_arrays = None

    def _lane_key(self, index) -> int:
        """The row of a lane index (from, to, lane) in the lane tables, added on first sight."""
        k = self._lanes.get(index)
        if k is not None:
            return k
        edge = index[:2]
        e = self._edges.setdefault(edge, len(self._edges))
        if e == self._edge_code.size:
            self._edge_code = np.append(self._edge_code, np.int64(-1))
        try:
            lane = self.env.road.network.get_lane(index)
        except (KeyError, IndexError, TypeError, ValueError):
            lane = None
        # The exact type, as lane_positions: a subclass (SineLane) has its own coordinates.
        straight = type(lane) is StraightLane
        k = len(self._lane_no)
        self._lane_edge.append(e)
        self._lane_no.append(int(index[2]))
        self._lane_straight.append(straight)
        self._lane_start.append(tuple(map(float, lane.start)) if straight else (0.0, 0.0))
        self._lane_direction.append(tuple(map(float, lane.direction)) if straight
                                    else (0.0, 0.0))
        self._curved = self._curved or not straight
        self._lanes[index] = k
        self._lane_tables = None
        return k

    # --- speed tick ---------------------------------------------------------------------------
    def _road_code(self, vehicle) -> int:
        """The road code of the vehicle's highway-env edge, numbered in order of first sight."""
        e = self._lane_edge[self._lane_key(vehicle.lane_index)]
        if self._edge_code[e] < 0:
            self._edge_code[e] = self._n_codes[0]
            self._n_codes[0] += 1
        return int(self._edge_code[e])

    def arrays(self):
        """The road's vehicles as the speed process takes them.

        Returns
        -------
        tuple
            ``(vehicles, x, road, v, m, vmax)`` of ``momentum_env.vehicle_arrays``: the
            vehicles in road order, their position along the lane (m), road code (one per
            highway-env edge), speed (m/s), mass (kg) and maximum speed capped by the lane's
            limit (m/s).
        """
        return vehicle_arrays(self.env.road.vehicles, self._road_code)

    def new_speed_process(self) -> SpeedProcess:
        """This episode's Level 2.

        Returns
        -------
        SpeedProcess
            With the speed policy's robustness options, actuation and stream, or the ideal
            process (``v*`` as advice) without a speed policy
            ([`SpeedProcess`][momentum_highway.speed_process.SpeedProcess]).
        """
        if self.speed is None:
            return SpeedProcess(self.controller, v_min=self.v_min)
        return SpeedProcess(self.controller, robustness=self.speed.robustness, v_min=self.v_min,
                            actuation=self.speed.actuation, streams=[self.speed.stream])

    def _heaviest(self, mass: np.ndarray) -> np.ndarray:
        """Vehicles of the fleet's heaviest kind (those ``mass_misreport`` concerns); without
        a fleet of ours, the heaviest on the road now."""
        top = (self.kinds.heaviest_mass if self.kinds is not None
               else (mass.max() if mass.size else 0.0))
        return mass >= top

    def speed_tick(self) -> None:
        """The speed process's tick (``v*``, the speed policy, dv exposure, one period of risk)
        on every vehicle; every period, with or without vehicles (advice in transit ages)."""
        fr = self._frame_now()
        if fr.complete:
            vehicles, x, road, v, m, ids = fr.vehicles, fr.x, fr.road, fr.speed, fr.mass, fr.ids
            vmax = np.array([veh.v_max if (limit := veh.lane.speed_limit) is None
                             else min(veh.v_max, limit) for veh in vehicles], dtype=float)
        else:  # a vehicle off the lanes: the general path (which refuses it)
            vehicles, x, road, v, m, vmax = self.arrays()
            ids = np.array([self._id(veh) for veh in vehicles], dtype=np.int64)
        compliant, seen = self.process.vehicle_draws(ids, m, self._heaviest(m))
        out = self.process.step(np.ones(len(ids), bool), ids, x, road, v, m, vmax,
                                seen_mass=seen, compliant=compliant)
        for veh, ref, ds, do in zip(vehicles, out.reference.tolist(), out.dv_self.tolist(),
                                    out.dv_other.tolist(), strict=True):
            veh.reference_speed = ref
            veh.dv_self, veh.dv_other = ds, do
        if not vehicles:
            return
        if self.speed is not None:
            agents = self._agents()
            self.speed.apply(vehicles, [id(v) in agents for v in vehicles], compliant,
                             agents=agents)
            self._held = (self._episode, self.frames)
        self.tracker.update(self.time, self.controller.period, ids, np.ones(len(ids), bool),
                            out.dv_self, out.dv_other)

    # --- surrogate safety measures -----------------------------------------------------------
    def safety_step(self, dt: float) -> None:
        """One frame of TTC and injury-weighted exposure for every vehicle on a lane.

        Parameters
        ----------
        dt : float
            The frame's length, s.
        """
        self._pending.append(self._record(dt))
        self._flush()

    # --- vehicles -------------------------------------------------------------------------------
    def _agents(self) -> dict[int, int]:
        """``id(vehicle)`` -> index of each controlled vehicle."""
        # Asked for at every frame: a map rebuilt only when the agents change (the list holds
        # the agents, so their ids cannot be reused while they are in it).
        key = tuple(map(id, self.env.controlled_vehicles))
        if key != self._agent_key:
            self._agent_key = key
            self._agent_of = {k: i for i, k in enumerate(key)}
        return self._agent_of

    def _ego_flags(self, vehicles) -> list[bool]:
        agents = self._agents()
        return [id(v) in agents for v in vehicles]

    def agent_index(self, vehicle) -> int | None:
        """A vehicle's index among the env's controlled vehicles.

        Parameters
        ----------
        vehicle : highway_env.vehicle.kinematics.Vehicle
            Any vehicle.

        Returns
        -------
        int or None
            Its index in ``env.controlled_vehicles``; None for traffic.
        """
        return self._agents().get(id(vehicle))

    def _is_ego(self, vehicle) -> bool:
        return id(vehicle) in self._agents()

    def give_kinds(self) -> None:
        """A kind for every vehicle on the road that has none, and every kind's colour.

        Raises
        ------
        ValueError
            Without ``MassAssignment``, if a vehicle on the road carries no mass.
        """
        if self.kinds is None:
            for v in self.env.road.vehicles:
                if getattr(v, "mass", None) is None:
                    raise ValueError(
                        "the momentum wrappers need every vehicle to carry a mass: wrap the env "
                        "in MassAssignment too, e.g. MomentumSpeedControl(MassAssignment(env))")
            return
        self.kinds.assign_all(self.env.road.vehicles, self._agents())

    def _id(self, vehicle) -> int:
        """The vehicle's id in this episode; registers it with the tracker on first sight, and
        keeps what is fixed for its life (mass, length, kind) for the frames."""
        vid = getattr(vehicle, "momentum_id", None)
        if vid is None:
            vid = vehicle.momentum_id = self._next_id
            self._next_id += 1
            self.tracker.register(vid, vehicle.kind, vehicle.mass,
                                  getattr(vehicle, "momentum_class", -1), "")
            if vid >= self._mass_of.size:
                grow = max(64, self._mass_of.size)
                self._mass_of = np.concatenate([self._mass_of, np.ones(grow)])
                self._length_of = np.concatenate([self._length_of, np.ones(grow)])
            self._mass_of[vid] = float(vehicle.mass)
            self._length_of[vid] = float(getattr(vehicle, "LENGTH", 5.0))
            self._kind_of.append(str(vehicle.kind))
        return vid

    def agent_risks(self) -> np.ndarray:
        """The risk accrued so far by each controlled vehicle.

        Returns
        -------
        numpy.ndarray
            risk_self + risk_other of each, m/s * s, in ``env.controlled_vehicles`` order (0
            for a vehicle not seen yet).
        """
        risks = []
        for ego in self.env.controlled_vehicles:
            rec = self.tracker.records.get(getattr(ego, "momentum_id", None))
            risks.append(0.0 if rec is None else rec.risk_self + rec.risk_other)
        return np.array(risks, dtype=float)

    def ego_risk(self) -> float:
        """risk_self + risk_other accrued so far by all the controlled vehicles (m/s * s)."""
        return float(self.agent_risks().sum())

    # --- info -------------------------------------------------------------------------------
    def snapshot(self) -> dict:
        """``info["momentum"]`` now: see the module docstring.

        Each wrapper of the env asks for it after the same step; it is built once per frame
        (its tables are read-only, so the wrappers may share them).

        Returns
        -------
        dict
            A new dict each call (the tables in it are shared).
        """
        key = (self._episode, self.frames)
        if self._snapshot is not None and self._snapshot[0] == key:
            return dict(self._snapshot[1])
        info = self._build_snapshot()
        self._snapshot = (key, info)
        return dict(info)

    def _build_snapshot(self) -> dict:
        self._frame_kinds()  # vehicles the env added outside its spawn hook, if any
        fr = self._frame_now()
        if fr.complete:
            vehicles, x, road, v, m = fr.vehicles, fr.x, fr.road, fr.speed, fr.mass
            ids, id_list, frame_ttc = fr.ids, fr.id_list, fr.ttc
        else:  # a vehicle off the lanes: the general path (which refuses it)
            vehicles, x, road, v, m, _ = self.arrays()
            id_list = [self._id(veh) for veh in vehicles]
            ids, frame_ttc = np.array(id_list, dtype=np.int64), None
        # What changes after this step is read now; the arrays are made on first use, from
        # these values and from arrays that never change (the frame's, the kinds by id).
        records = self.tracker.records
        recs = [records[i] for i in id_list]
        agents = self._agents()
        reference = [getattr(veh, "reference_speed", np.nan) for veh in vehicles]
        target = [getattr(veh, "target_speed", np.nan) for veh in vehicles]
        risk_self = [r.risk_self for r in recs]
        risk_other = [r.risk_other for r in recs]
        ego = [id(veh) in agents for veh in vehicles]
        compliant = [getattr(veh, "compliant", False) for veh in vehicles]
        ttc = self._safety.ttc_of(ids) if frame_ttc is None else frame_ttc
        kinds, radius = self._kind_of, self.controller.radius

        def columns() -> dict[str, np.ndarray]:
            dv_self, dv_other = exposure(x, road, v, m, radius)
            return {
                "id": np.array(ids, dtype=int),
                "kind": np.array([kinds[i] for i in id_list], dtype=str),
                "mass": m.astype(float),
                "speed": v.astype(float),
                "reference_speed": np.array([float(r) for r in reference], dtype=float),
                "target_speed": np.array([float(t) for t in target], dtype=float),
                "dv_self": np.array(dv_self, dtype=float),
                "dv_other": np.array(dv_other, dtype=float),
                "risk_self": np.array(risk_self, dtype=float),
                "risk_other": np.array(risk_other, dtype=float),
                "ego": np.array(ego, dtype=bool),
                "compliant": np.array([bool(c) for c in compliant], dtype=bool),
                "road": np.array(road, dtype=int),
                "position": x.astype(float),
                "ttc": np.array(ttc, dtype=float),
            }

        table = VehicleTable._lazy(_VEHICLE_COLUMNS, len(vehicles), columns)
        agents_table = self.agents_table(vehicles, frame_ttc)
        egos = self.env.controlled_vehicles
        info = {
            "time": float(self.time),
            "ego_index": next((k for k, veh in enumerate(vehicles) if veh is egos[0]), -1)
            if egos else -1,
            "vehicles": table,
            "agents": agents_table,
        }
        if self.gate is not None:
            info.update(self.gate.info())
        return info

    def agents_table(self, vehicles: list, ttc: np.ndarray | None = None) -> VehicleTable:
        """One row per controlled vehicle (see the module docstring).

        Parameters
        ----------
        vehicles : list
            The vehicles of the ``vehicles`` table, in its row order.
        ttc : numpy.ndarray or None
            Their TTC at the last safety step, if they are the vehicles of that step (s);
            None: read from the accumulator.

        Returns
        -------
        VehicleTable
            The ``agents`` table of ``info["momentum"]``.
        """
        self._flush()
        safety, records = self._safety, self.tracker.records
        agents = list(self.env.controlled_vehicles)
        ids, now = [], []
        for ego in agents:
            vid = self._id(ego)
            ids.append(vid)
            total, rec = safety.totals(vid), records[vid]
            # What changes after this step, read now.
            now.append((ego.speed, getattr(ego, "reference_speed", np.nan),
                        total["inj_self_s"], total["inj_other_s"], rec.risk_self,
                        rec.risk_other))
        rows = [next((k for k, veh in enumerate(vehicles) if veh is ego), -1) for ego in agents]
        ttcs = [safety.ttc_now(i) if ttc is None or k < 0 else ttc[k]
                for i, k in zip(ids, rows, strict=True)]

        def columns() -> dict[str, np.ndarray]:
            def floats(column: int) -> np.ndarray:
                return np.array([values[column] for values in now], dtype=float)

            return {
                "row": np.array(rows, dtype=int),
                "id": np.array(ids, dtype=int),
                "kind": np.array([str(ego.kind) for ego in agents], dtype=str),
                "mass": np.array([ego.mass for ego in agents], dtype=float),
                "speed": floats(0),
                "reference_speed": floats(1),
                "ttc": np.array(ttcs, dtype=float),
                "injury_self": floats(2),
                "injury_other": floats(3),
                "risk_self": floats(4),
                "risk_other": floats(5),
            }

        return VehicleTable._lazy(_AGENT_COLUMNS, len(agents), columns)


def momentum_layer(env: gym.Env) -> MomentumLayer:
    """The [`MomentumLayer`][momentum_highway.envs.wrappers.layer.MomentumLayer] of an env,
    made on first use.

    Our own envs (``momentum-*-v0``) already carry masses, speed control and a gate; the
    wrappers are for every other highway-env task, so they refuse ours.

    Parameters
    ----------
    env : gymnasium.Env
        A highway-env task, possibly wrapped.

    Returns
    -------
    MomentumLayer
        The layer of ``env.unwrapped`` (the same object for every wrapper of it).

    Raises
    ------
    ValueError
        If ``env`` is one of our own momentum envs, or not a highway-env env.
    """
    base = env.unwrapped
    if isinstance(base, MomentumEnv):
        raise ValueError(
            f"{task_name(base)} ({type(base).__name__}) runs its own momentum control (config "
            "keys 'speed_control', 'access_control'); the wrappers are for stock highway-env "
            "tasks")
    layer = getattr(base, _ATTRIBUTE, None)
    if layer is None:
        layer = MomentumLayer(base)
        setattr(base, _ATTRIBUTE, layer)
    return layer
