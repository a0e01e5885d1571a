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
* after every simulation frame: kinds for any new vehicle (and every kind's colour), then, on
  the simulated-time clock of each (``period``), a gate tick and a speed tick.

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

from typing import Protocol

import gymnasium as gym
import numpy as np

from momentum_highway._validation import as_positive
from momentum_highway.controllers.speed import MomentumSpeedController
from momentum_highway.envs.momentum_env import MomentumEnv, lane_positions, vehicle_arrays
from momentum_highway.envs.wrappers.hooks import scene_hooks
from momentum_highway.envs.wrappers.table import VehicleTable
from momentum_highway.metrics import ExposureTracker, exposure
from momentum_highway.safety import SafetyAccumulator
from momentum_highway.scenarios import SpeedControlConfig
from momentum_highway.speed_process import SpeedProcess

__all__ = ["ControlClock", "LayerPart", "MomentumLayer", "check_seed", "momentum_layer",
           "part_rng", "task_name"]

SPEED_DEFAULTS = SpeedControlConfig()
"""Thresholds, radius and period of ``v*`` and of the exposure when no speed control is set."""

_ATTRIBUTE = "momentum_layer"


def check_seed(name: str, seed: object) -> int | None:
    """``seed`` if it is None or an integer >= 0 (what numpy's SeedSequence takes), else a
    ValueError naming ``name``; an integral float (``3.0``, from JSON) is taken as an int."""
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
    changes what another one draws; None seeds from fresh OS entropy.
    """
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(stream,)))


def task_name(env) -> str:
    """The env's registered id (``intersection-v0``), or its class name if it has none."""
    spec = getattr(env.unwrapped, "spec", None)
    return spec.id if spec is not None else type(env.unwrapped).__name__


class LayerPart(Protocol):
    """What the layer needs from a part plugged into it."""

    def reseed(self, seed: int | None) -> None:
        """Seed the part's generator (reset's seed; None only at construction)."""

    def begin_episode(self) -> None:
        """Forget the previous episode (called at every reset, before the scene is built)."""


class ControlClock:
    """Ticks once every ``period`` s of simulated time, counted in frames since reset.

    The tick at t = 0 is the caller's (at reset); [`due`][momentum_highway.envs.wrappers.layer.ControlClock.due] is then true at the first frame
    at or past each multiple of the period, so a period that is not a whole number of frames
    still ticks on average once per period.
    """

    def __init__(self, period: float) -> None:
        self.period = float(as_positive("period", period))
        self.next = self.period

    def due(self, t: float) -> bool:
        """Whether a tick is due at time ``t`` (s); if so, the next one is scheduled."""
        if t < self.next - 1e-9:
            return False
        self.next += self.period
        return True


class MomentumLayer:
    """Kinds, gate, speed policy, control clocks, exposure and risks of one env."""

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
        self.safety = SafetyAccumulator()
        self.speed_clock = ControlClock(self.controller.period)
        self.process = self.new_speed_process()
        self.gate_clock: ControlClock | None = None
        self._road_codes: dict = {}
        self._next_id = 0
        self._agent_key: tuple = ()
        self._agent_of: dict[int, int] = {}
        self._episode = 0
        self._snapshot: tuple[tuple[int, int], dict] | None = None
        hooks = scene_hooks(env)
        hooks.reset.append(self.begin_episode)
        hooks.scene.append(self.on_scene)
        hooks.spawn.append(self.on_spawn)
        hooks.before_frame.append(self.before_frame)
        hooks.frame.append(self.on_frame)

    # --- parts ------------------------------------------------------------------------------
    def plug(self, slot: str, part, owner: str) -> None:
        """Put ``part`` into ``slot`` ("kinds", "gate" or "speed"); one of each per env."""
        if getattr(self, slot) is not None:
            raise ValueError(f"{owner} is already applied to this env; wrap it only once")
        setattr(self, slot, part)

    def parts(self) -> list[LayerPart]:
        return [p for p in (self.kinds, self.gate, self.speed) if p is not None]

    def set_speed_controller(self, controller: MomentumSpeedController, v_min: float) -> None:
        self.controller = controller
        self.v_min = float(v_min)

    @property
    def dt(self) -> float:
        """The simulation step (s)."""
        return 1.0 / self.env.config["simulation_frequency"]

    # --- hooks ------------------------------------------------------------------------------
    def begin_episode(self, seed: int | None) -> None:
        for part in self.parts():
            if seed is not None:
                part.reseed(seed)
            part.begin_episode()

    def on_scene(self) -> None:
        self.time, self.frames, self._next_id = 0.0, 0, 0
        self._episode += 1
        self._road_codes = {}
        ctrl = self.controller
        self.tracker = ExposureTracker(ctrl.dv_self_max, ctrl.dv_other_max)
        self.safety = SafetyAccumulator()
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
        agent = self.agent_index(vehicle)
        if self.kinds is not None:
            self.kinds.assign(vehicle, agent)
        return self.gate is None or agent is not None or self.gate.request(vehicle)

    def before_frame(self) -> None:
        if self.speed is not None:
            vehicles = self.env.road.vehicles
            self.speed.actuate(vehicles, [self._is_ego(v) for v in vehicles], self.dt)

    def on_frame(self) -> None:
        self.frames += 1
        self.time = self.frames * self.dt
        self.give_kinds()
        if self.gate is not None and self.gate_clock.due(self.time):
            self.gate.tick()
        if self.speed_clock.due(self.time):
            self.speed_tick()
        self.safety_step(self.dt)
        if self.speed is not None:
            vehicles = self.env.road.vehicles
            self.speed.hold(vehicles, [self._is_ego(v) for v in vehicles])

    # --- speed tick ---------------------------------------------------------------------------
    def _road_code(self, vehicle) -> int:
        return self._road_codes.setdefault(vehicle.lane_index[:2], len(self._road_codes))

    def arrays(self):
        """``vehicle_arrays`` of every vehicle on the road, one road code per edge."""
        return vehicle_arrays(self.env.road.vehicles, self._road_code)

    def new_speed_process(self) -> SpeedProcess:
        """This episode's Level 2: the speed policy's robustness options and stream, or the
        ideal process (``v*`` as advice) without one."""
        if self.speed is None:
            return SpeedProcess(self.controller, v_min=self.v_min)
        return SpeedProcess(self.controller, robustness=self.speed.robustness, v_min=self.v_min,
                            actuation=self.speed.actuation, streams=[self.speed.stream])

    def _heaviest(self, mass: np.ndarray) -> np.ndarray:
        """Vehicles of the fleet's heaviest kind (those ``mass_misreport`` concerns); without
        a fleet of ours, the heaviest on the road now."""
        top = (self.kinds.fleet.masses.max() if self.kinds is not None
               else (mass.max() if mass.size else 0.0))
        return mass >= top

    def speed_tick(self) -> None:
        """The speed process's tick (``v*``, the speed policy, dv exposure, one period of risk) on
        every vehicle; every period, with or without vehicles (advice in transit ages)."""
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
            self.speed.apply(vehicles, [self._is_ego(veh) for veh in vehicles], compliant)
        self.tracker.update(self.time, self.controller.period, ids, np.ones(len(ids), bool),
                            out.dv_self, out.dv_other)

    # --- surrogate safety measures -----------------------------------------------------------
    def safety_step(self, dt: float) -> None:
        """One frame of TTC and injury-weighted exposure for every vehicle on the road."""
        rows = [veh for veh in self.env.road.vehicles if veh.lane_index is not None]
        if not rows:
            return
        lane_of = [veh.lane_index for veh in rows]
        targets = [getattr(veh, "target_lane_index", None) or li
                   for veh, li in zip(rows, lane_of, strict=True)]
        self.safety.update_vehicles(
            self.time, dt, [self._id(veh) for veh in rows],
            [self._road_code(veh) for veh in rows], [li[2] for li in lane_of],
            lane_positions(rows),
            [veh.speed for veh in rows], [veh.mass for veh in rows],
            [getattr(veh, "LENGTH", 5.0) for veh in rows],
            target_lane=[t[2] if t[:2] == li[:2] else li[2]
                         for t, li in zip(targets, lane_of, strict=True)])

    # --- vehicles -------------------------------------------------------------------------------
    def agent_index(self, vehicle) -> int | None:
        """``vehicle``'s index among the env's controlled vehicles; None for traffic."""
        # Asked for every vehicle at every frame: a map rebuilt only when the agents change
        # (the list holds the agents, so their ids cannot be reused while they are in it).
        key = tuple(map(id, self.env.controlled_vehicles))
        if key != self._agent_key:
            self._agent_key = key
            self._agent_of = {k: i for i, k in enumerate(key)}
        return self._agent_of.get(id(vehicle))

    def _is_ego(self, vehicle) -> bool:
        return self.agent_index(vehicle) is not None

    def give_kinds(self) -> None:
        """A kind for every vehicle on the road that has none, and every kind's colour."""
        if self.kinds is None:
            for v in self.env.road.vehicles:
                if getattr(v, "mass", None) is None:
                    raise ValueError(
                        "the momentum wrappers need every vehicle to carry a mass: wrap the env "
                        "in MassAssignment too, e.g. MomentumSpeedControl(MassAssignment(env))")
            return
        for v in self.env.road.vehicles:
            self.kinds.assign(v, self.agent_index(v))

    def _id(self, vehicle) -> int:
        """The vehicle's id in this episode; registers it with the tracker on first sight."""
        vid = getattr(vehicle, "momentum_id", None)
        if vid is None:
            vid = vehicle.momentum_id = self._next_id
            self._next_id += 1
            self.tracker.register(vid, vehicle.kind, vehicle.mass,
                                  getattr(vehicle, "momentum_class", -1), "")
        return vid

    def agent_risks(self) -> np.ndarray:
        """risk_self + risk_other accrued so far by each controlled vehicle (m/s * s)."""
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
        """``info["momentum"]``: see the module docstring.

        Each wrapper of the env asks for it after the same step; it is built once per frame
        (its tables are read-only, so the wrappers may share them)."""
        key = (self._episode, self.frames)
        if self._snapshot is not None and self._snapshot[0] == key:
            return dict(self._snapshot[1])
        info = self._build_snapshot()
        self._snapshot = (key, info)
        return dict(info)

    def _build_snapshot(self) -> dict:
        self.give_kinds()  # vehicles the env added outside its spawn hook, if any
        vehicles, x, road, v, m, _ = self.arrays()
        dv_self, dv_other = exposure(x, road, v, m, self.controller.radius)
        ids = [self._id(veh) for veh in vehicles]
        records = [self.tracker.records[i] for i in ids]

        def column(name: str) -> np.ndarray:
            return np.array([float(getattr(veh, name, np.nan)) for veh in vehicles], dtype=float)

        table = VehicleTable({
            "id": np.array(ids, dtype=int),
            "kind": np.array([str(veh.kind) for veh in vehicles], dtype=str),
            "mass": m.astype(float),
            "speed": v.astype(float),
            "reference_speed": column("reference_speed"),
            "target_speed": column("target_speed"),
            "dv_self": np.asarray(dv_self, dtype=float),
            "dv_other": np.asarray(dv_other, dtype=float),
            "risk_self": np.array([r.risk_self for r in records], dtype=float),
            "risk_other": np.array([r.risk_other for r in records], dtype=float),
            "ego": np.array([self._is_ego(veh) for veh in vehicles], dtype=bool),
            "compliant": np.array([bool(getattr(veh, "compliant", False)) for veh in vehicles],
                                  dtype=bool),
            "road": np.asarray(road, dtype=int),
            "position": x.astype(float),
            "ttc": np.array([self.safety.ttc_now(i) for i in ids], dtype=float),
        })
        agents = self.agents_table(vehicles)
        info = {
            "time": float(self.time),
            "ego_index": int(agents["row"][0]) if len(agents) else -1,
            "vehicles": table,
            "agents": agents,
        }
        if self.gate is not None:
            info.update(self.gate.info())
        return info

    def agents_table(self, vehicles: list) -> VehicleTable:
        """One row per controlled vehicle (see the module docstring)."""
        rows, ids, totals = [], [], []
        for ego in self.env.controlled_vehicles:
            rows.append(next((k for k, veh in enumerate(vehicles) if veh is ego), -1))
            ids.append(self._id(ego))
            totals.append(self.safety.totals(ids[-1]))
        agents = self.env.controlled_vehicles
        records = [self.tracker.records[i] for i in ids]
        return VehicleTable({
            "row": np.array(rows, dtype=int),
            "id": np.array(ids, dtype=int),
            "kind": np.array([str(ego.kind) for ego in agents], dtype=str),
            "mass": np.array([ego.mass for ego in agents], dtype=float),
            "speed": np.array([ego.speed for ego in agents], dtype=float),
            "reference_speed": np.array([getattr(ego, "reference_speed", np.nan)
                                         for ego in agents], dtype=float),
            "ttc": np.array([self.safety.ttc_now(i) for i in ids], dtype=float),
            "injury_self": np.array([t["inj_self_s"] for t in totals], dtype=float),
            "injury_other": np.array([t["inj_other_s"] for t in totals], dtype=float),
            "risk_self": np.array([r.risk_self for r in records], dtype=float),
            "risk_other": np.array([r.risk_other for r in records], dtype=float),
        })


def momentum_layer(env: gym.Env) -> MomentumLayer:
    """The [`MomentumLayer`][momentum_highway.envs.wrappers.layer.MomentumLayer] of ``env``'s unwrapped highway-env env, made on first use.

    Our own envs (``momentum-*-v0``) already carry masses, speed control and a gate; the
    wrappers are for every other highway-env task, so they refuse ours.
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
