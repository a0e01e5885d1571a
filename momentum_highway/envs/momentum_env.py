"""Base env: the control clock, momentum speed control and exposure bookkeeping.

The controllers run on their own clock (``control_period``, 1 s by default) whatever the
highway-env ``simulation_frequency`` and ``policy_frequency`` are; the agent, if any, acts at
``policy_frequency`` as in any highway-env task.
"""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.road.lane import StraightLane

from momentum_highway._validation import (
    as_nonnegative,
    as_positive,
    as_scalar,
    check_bool,
    check_positive_int,
    warn_unknown_keys,
)
from momentum_highway.actuation import (
    DEFAULT_SPEED_ACTUATION,
    check_speed_actuation,
    desired_speed,
)
from momentum_highway.controllers.speed import MomentumSpeedController
from momentum_highway.envs.observation import make_observation
from momentum_highway.envs.rendering import MomentumViewer
from momentum_highway.envs.vehicle import MomentumVehicle
from momentum_highway.memory import check_memory
from momentum_highway.metrics import ExposureTracker
from momentum_highway.safety import SafetyAccumulator
from momentum_highway.scenarios import DV_OTHER_MAX_PAPER, DV_SELF_MAX_PAPER, Robustness
from momentum_highway.speed_process import SpeedProcess
from momentum_highway.trajectories import TrajectoryRecorder, recording_bytes

SAFETY_ZONES: tuple[str, ...] = ("main", "other")
"""Zones of the surrogate safety measures: the controlled (protected) road, and the rest."""


def lane_positions(vehicles) -> np.ndarray:
    """Each vehicle's longitudinal coordinate on its lane (m).

    highway-env's ``vehicle.lane.local_coordinates(vehicle.position)[0]``, in one numpy pass
    for the straight lanes (a per-vehicle call costs more than the rest of a frame's
    bookkeeping).

    Parameters
    ----------
    vehicles : sequence of highway_env.vehicle.kinematics.Vehicle
        Vehicles on a lane (``vehicle.lane`` is not None).

    Returns
    -------
    numpy.ndarray
        One coordinate per vehicle, m.
    """
    x = np.empty(len(vehicles))
    straight, start, direction, position = [], [], [], []
    for i, veh in enumerate(vehicles):
        lane = veh.lane
        if type(lane) is StraightLane:
            straight.append(i)
            start.append(lane.start)
            direction.append(lane.direction)
            position.append(veh.position)
        else:
            x[i] = lane.local_coordinates(veh.position)[0]
    if straight:
        delta = np.asarray(position, dtype=float) - np.asarray(start, dtype=float)
        unit = np.asarray(direction, dtype=float)
        x[straight] = delta[:, 0] * unit[:, 0] + delta[:, 1] * unit[:, 1]
    return x


def vehicle_arrays(vehicles, road_code):
    """The vehicles with a road code, and their (x, road, speed, mass, v_max) arrays.

    Parameters
    ----------
    vehicles : iterable of MomentumVehicle
        Vehicles with ``speed``, ``mass``, ``v_max`` and a lane.
    road_code : callable
        ``road_code(vehicle)``: an int per road (S_i is formed within one road), or None to
        leave the vehicle out.

    Returns
    -------
    tuple
        ``(kept, x, road, v, m, v_max)``: the vehicles kept, their longitudinal coordinate on
        the lane (m, [`lane_positions`][momentum_highway.envs.momentum_env.lane_positions]),
        road code, speed (m/s), mass (kg) and maximum speed capped by the lane's speed limit
        (m/s).
    """
    kept, road, v, m, vmax = [], [], [], [], []
    for veh in vehicles:
        code = road_code(veh)
        if code is None:
            continue
        kept.append(veh)
        road.append(code)
        v.append(veh.speed)
        m.append(veh.mass)
        limit = veh.lane.speed_limit
        vmax.append(veh.v_max if limit is None else min(veh.v_max, limit))
    return (kept, lane_positions(kept), np.array(road, dtype=int), np.array(v, dtype=float),
            np.array(m, dtype=float), np.array(vmax, dtype=float))


class MomentumEnv(AbstractEnv):
    """A highway-env env whose vehicles carry masses, under momentum-based speed control.

    Subclasses build the road and vehicles (``_reset``) and name the controlled roads
    (``controlled_roads``); this class runs the control clock, writes the reference speeds
    into the IDM target speeds and accumulates dv exposure and risk on the controlled roads.

    Parameters
    ----------
    config : dict, optional
        Config overrides: highway-env's keys and those of ``default_config()``
        (``speed_control``, ``speed_actuation``, ``dv_self_max``, ``dv_other_max`` (m/s),
        ``radius`` (m), ``control_period`` (s), ``v_min`` (m/s), ``duration`` (s),
        ``agent``, ``safety_measures``, ``trajectories``, ...). An unknown key warns
        ([`UnknownConfigKeyWarning`][momentum_highway.UnknownConfigKeyWarning]); values are
        checked at reset, with their names.
    render_mode : str, optional
        gymnasium's render mode (``"rgb_array"``, ``"human"``).
    """

    def __init__(self, config: dict | None = None, render_mode: str | None = None) -> None:
        # Called after every simulation frame; video recorders hook in here.
        self.frame_hooks: list = []
        super().__init__(config, render_mode)

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        utils.update_config(config, {
            "speed_control": True,
            # How v* acts on a vehicle: "target", "cap" or "hold" (momentum_highway.actuation)
            "speed_actuation": DEFAULT_SPEED_ACTUATION,
            "dv_self_max": DV_SELF_MAX_PAPER,  # m/s
            "dv_other_max": DV_OTHER_MAX_PAPER,  # m/s
            "radius": 300.0,  # m
            "control_period": 1.0,  # s
            "v_min": 0.0,  # m/s, floor of the reference speed on controlled roads
            "simulation_frequency": 15,
            "policy_frequency": 1,
            "duration": 60.0,  # s
            "agent": False,  # True: the tracked vehicle follows the agent's actions
            "overlay": True,
            "crash_removal_delay": 5.0,  # s a crashed vehicle stays before it is cleared
            # Look for leaders across lane ends (highway-env >= 1.12): without it a vehicle
            # at the end of the approach does not see the one just past the split.
            "neighbour_vehicles_connected_lanes": True,
            # Lane-membership cache for neighbour search (envs/momentum_road.py); False: stock search.
            "fast_neighbours": True,
            # Surrogate safety measures (momentum_highway.safety), streamed every frame.
            "safety_measures": True,
            # Record a per-vehicle, per-frame trajectory table (momentum_highway.trajectories).
            "trajectories": False,
        })
        return config

    def configure(self, config: dict | None) -> None:
        """Merge ``config`` into the env's config, warning for keys it does not know.

        Parameters
        ----------
        config : dict or None
            Config overrides.
        """
        # highway-env accepts any key; a misspelt one of ours would be silently ignored.
        warn_unknown_keys(f"{type(self).__name__} config", config or {}, self.default_config())
        super().configure(config)

    def _check_config(self) -> None:
        """The keys every momentum env shares, checked at each reset with name and range."""
        cfg = self.config
        for key, default in self.default_config().items():
            if isinstance(default, bool):  # "no" or 0 must not silently mean on or off
                check_bool(key, cfg[key])
        sim = check_positive_int("simulation_frequency", cfg["simulation_frequency"])
        policy = as_scalar("policy_frequency", cfg["policy_frequency"], as_positive)
        steps = sim / policy
        if policy > sim or abs(steps - round(steps)) > 1e-9:
            # _simulate runs sim // policy frames per agent step: anything else would make
            # an agent step last 0 frames (time never advances) or not 1/policy_frequency s.
            raise ValueError(f"policy_frequency must be in (0, simulation_frequency = {sim}] "
                             f"Hz and divide it into a whole number of frames per agent step "
                             f"(got {cfg['policy_frequency']!r})")
        period = as_scalar("control_period", cfg["control_period"], as_positive)
        frames = period * sim
        if abs(frames - round(frames)) > 1e-9 or round(frames) < 1:
            raise ValueError(f"control_period must be a multiple of the frame (1 / {sim} Hz): "
                             f"control_period * simulation_frequency a positive integer "
                             f"(got {period!r} s * {sim} Hz)")
        as_scalar("crash_removal_delay", cfg["crash_removal_delay"], as_nonnegative)
        for key in ("screen_width", "screen_height"):
            check_positive_int(key, cfg[key])
        as_scalar("scaling", cfg["scaling"], as_positive)

    def expected_vehicles(self) -> float:
        """About how many vehicles the scene holds at once (for memory estimates)."""
        return 2.0

    def _check_recording_memory(self) -> None:
        """Refuse a trajectory recording that would not fit (estimate, before recording)."""
        if not self.config["trajectories"]:
            return
        frames = self.duration * self.config["simulation_frequency"] + 1
        check_memory(recording_bytes(frames, self.expected_vehicles()),
                     f"duration = {self.duration:g} s with trajectories on: {frames:.3g} "
                     f"recorded frames of about {self.expected_vehicles():.0f} vehicles",
                     "a shorter duration, or trajectories off")

    # --- spaces -----------------------------------------------------------------------------
    def define_spaces(self) -> None:
        self.observation_type = make_observation(self, self.config["observation"])
        from highway_env.envs.common.action import action_factory

        self.action_type = action_factory(self, self.config["action"])
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()

    # --- scene --------------------------------------------------------------------------------
    controlled_roads: tuple[tuple[str, str], ...] = ()
    #: compliance, advice delay, message loss, seen masses; subclasses set it in ``_resolve``
    robustness: Robustness = Robustness()

    def _resolve(self) -> None:
        """This episode's numbers, from the config (kept apart: never written back into it).

        Subclasses whose numbers come from a preset override it; each value is checked here,
        at reset, with the parameter's name.
        """
        self._check_config()
        cfg = self.config
        self.speed_enabled = check_bool("speed_control", cfg["speed_control"])
        self.dv_self_max = as_scalar("dv_self_max", cfg["dv_self_max"], as_positive)
        self.dv_other_max = as_scalar("dv_other_max", cfg["dv_other_max"], as_positive)
        self.radius = as_scalar("radius", cfg["radius"], as_positive)
        self.v_min = as_scalar("v_min", cfg["v_min"], as_nonnegative)
        self.duration = as_scalar("duration", cfg["duration"], as_positive)
        step = 1.0 / float(cfg["policy_frequency"])
        if self.duration < step - 1e-9:
            raise ValueError(f"duration must be at least one agent step (1 / policy_frequency "
                             f"= {step:g} s) (got {self.duration:g} s)")
        self.speed_actuation = check_speed_actuation(cfg["speed_actuation"])

    def _reset_control(self) -> None:
        # Values checked by _check_config (from _resolve).
        period = float(self.config["control_period"])
        self._frames_per_tick = int(round(period * self.config["simulation_frequency"]))
        self._check_recording_memory()
        self._frame = 0
        self.time = 0.0
        self.speed_controller = MomentumSpeedController(
            self.dv_self_max, self.dv_other_max, self.radius, period,
        )
        self.tracker = ExposureTracker(self.dv_self_max, self.dv_other_max)
        self.crashes = 0  # crashed vehicles anywhere in the network
        self.crashes_controlled = 0  # of which on a controlled road
        self._crash_times: dict[int, float] = {}  # vid -> time of the crash
        self._step_risk = 0.0
        self._next_vid = 0
        #: Level 2 of this episode: reports, delay, compliance, v*, exposure
        self.speed_process = self._new_speed_process()
        #: the last control tick's robust speed control: what was observed, received, fed to
        #: the controller and delivered (None on the ideal path)
        self.speed_control_log: dict | None = None
        #: surrogate safety measures, fed after every simulation frame (None if switched off)
        self.safety = (SafetyAccumulator(SAFETY_ZONES)
                       if check_bool("safety_measures", self.config["safety_measures"]) else None)
        #: the trajectory table being recorded (None unless config "trajectories" is true)
        self.trajectories = (TrajectoryRecorder()
                             if check_bool("trajectories", self.config["trajectories"]) else None)

    def register_vehicle(self, vehicle, route_name: str = "", momentum_class: int = -1) -> int:
        """Give ``vehicle`` the next id and start its exposure record.

        Parameters
        ----------
        vehicle : MomentumVehicle
            A vehicle carrying a kind and a mass
            ([`attach_kind`][momentum_highway.envs.vehicle.attach_kind]).
        route_name : str, default ""
            Its route in the exposure tracker (``"main"``, ``"alt"``, ...).
        momentum_class : int, default -1
            Its class index (-1: none).

        Returns
        -------
        int
            The vehicle's id (``vehicle.vid``).
        """
        vid = self._next_vid
        self._next_vid += 1
        vehicle.vid = vid
        vehicle.dv_self = 0.0
        vehicle.dv_other = 0.0
        vehicle.reference_speed = getattr(vehicle, "reference_speed", vehicle.target_speed)
        self.tracker.register(vid, vehicle.kind, vehicle.mass, momentum_class, route_name)
        return vid

    def controlled_road_code(self, vehicle) -> int | None:
        """Index of the controlled road ``vehicle`` drives on, or None.

        Parameters
        ----------
        vehicle : highway_env.vehicle.kinematics.Vehicle
            A vehicle on the road network.

        Returns
        -------
        int or None
            Its road's index in ``controlled_roads``; None off them.
        """
        try:
            return self.controlled_roads.index(vehicle.lane_index[:2])
        except ValueError:
            return None

    def view_center(self) -> np.ndarray:
        return self.vehicle.position if self.vehicle is not None else np.zeros(2)

    # --- stepping -------------------------------------------------------------------------------
    def step(self, action):
        """One agent step: ``simulation_frequency / policy_frequency`` simulation frames.

        The controllers run on their own clock within them (every ``control_period``).

        Parameters
        ----------
        action : object
            The agent's action (acted on only with config ``agent``).

        Returns
        -------
        tuple
            ``(observation, reward, terminated, truncated, info)``; the reward is the tracked
            vehicle's speed over ``v_max`` minus the risk accrued in the step, ``info`` has
            ``time`` (s), ``crashes``, ``crashes_controlled`` and ``step_risk`` (m/s * s).

        Raises
        ------
        RuntimeError
            Before ``reset``.
        """
        if self.road is None:
            raise RuntimeError("reset() must be called before step()")
        self._step_risk = 0.0
        self._simulate(action)
        obs = self.observation_type.observe()
        reward = self._reward(action)
        terminated = self._is_terminated()
        truncated = self._is_truncated()
        info = self._info(obs, action)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def _simulate(self, action=None) -> None:
        frames = int(self.config["simulation_frequency"] // self.config["policy_frequency"])
        dt = 1.0 / self.config["simulation_frequency"]
        for frame in range(frames):
            if (action is not None and self.config["agent"] and self.vehicle is not None
                    and frame == 0):
                self.action_type.act(action)
            self.road.act()
            self.road.step(dt)
            self._frame += 1
            self.steps += 1
            self.time = self._frame * dt
            self._after_frame()
            self.observe_frame(dt)
            if self._frame % self._frames_per_tick == 0:
                self._control_tick()
            for hook in self.frame_hooks:
                hook()
            # As highway-env's own _simulate does: hand the intermediate frames to gymnasium's
            # RecordVideo (registered with set_record_video_wrapper) or the human window; the
            # last frame of the step is drawn by the recorder's step or render() as usual.
            # Without either the image would be drawn and thrown away, so it is skipped.
            wants_frames = self._record_video_wrapper is not None or self.render_mode == "human"
            if frame < frames - 1 and wants_frames:
                self._automatic_rendering()
        self.enable_auto_render = False

    def _control_tick(self) -> None:
        """Once per control period (the first at reset): scene events, speed control, exposure.

        Subclasses call it at the end of ``_reset`` so the reference speeds hold from t = 0.
        """
        self.tick_risk = (0.0, 0.0)  # (self, other) accrued at this tick, m/s * s
        self._on_control_tick()
        self._speed_tick()

    def _on_control_tick(self) -> None:
        """Hook for spawning and gating."""

    def _after_frame(self) -> None:
        """Hook after each simulation frame; counts and clears crashed vehicles."""
        for v in list(self.road.vehicles):
            # Keyed by vid, never id(): ids of removed vehicles are reused by new ones.
            if v.crashed and v.vid not in self._crash_times:
                self._crash_times[v.vid] = self.time
                self.tracker.records[v.vid].crashed = True
                self.crashes += 1
                if self.controlled_road_code(v) is not None:
                    self.crashes_controlled += 1

    # --- trajectories and surrogate safety measures --------------------------------------------
    #: road id (from, to) -> name in trajectory tables; unnamed roads are "from-to"
    road_names: dict[tuple[str, str], str] = {}

    def road_name(self, road_id: tuple[str, str]) -> str:
        """The name of a road in trajectory tables and safety zones.

        Parameters
        ----------
        road_id : tuple of str
            highway-env's ``(from, to)`` node pair.

        Returns
        -------
        str
            Its name in ``road_names``, else ``"from-to"``.
        """
        return self.road_names.get(tuple(road_id), "-".join(map(str, road_id)))

    def safety_zone_of_road(self) -> dict[str, str]:
        """Road name -> zone of the safety measures: the controlled roads are ``main``."""
        return {self.road_name(r): "main" for r in self.controlled_roads}

    def frame_arrays(self) -> dict[str, np.ndarray]:
        """This frame's state, one entry per registered vehicle (trajectory-table columns).

        ``target_lane`` is the lane index of the lane change under way (``lane`` if none, or
        if the target is on another road); ``a`` the IDM/MOBIL acceleration command.
        """
        rows: dict[str, list] = {k: [] for k in ("id", "kind", "mass", "length", "road", "lane",
                                                 "target_lane", "x", "v", "a", "heading")}
        kept = [veh for veh in self.road.vehicles
                if getattr(veh, "vid", None) is not None and veh.lane_index is not None]
        for veh in kept:
            vid = veh.vid
            li = veh.lane_index
            target = getattr(veh, "target_lane_index", None) or li
            rows["id"].append(vid)
            rows["kind"].append(veh.kind)
            rows["mass"].append(veh.mass)
            rows["length"].append(veh.LENGTH)
            rows["road"].append(self.road_name(li[:2]))
            rows["lane"].append(li[2])
            rows["target_lane"].append(target[2] if target[:2] == li[:2] else li[2])
            rows["v"].append(veh.speed)
            action = getattr(veh, "action", None) or {}
            rows["a"].append(action.get("acceleration", np.nan))
            rows["heading"].append(veh.heading)
        dtypes = {"id": np.int64, "lane": np.int64, "target_lane": np.int64, "kind": str,
                  "road": str}
        out = {k: np.array(v, dtype=dtypes.get(k, float)) for k, v in rows.items() if k != "x"}
        out["x"] = lane_positions(kept)
        return {k: out[k] for k in rows}

    def observe_frame(self, dt: float) -> None:
        """After each simulation frame: feed the safety measures, record the trajectories.

        Parameters
        ----------
        dt : float
            The frame's length, s.
        """
        if self.safety is None and self.trajectories is None:
            return
        f = self.frame_arrays()
        if self.trajectories is not None:
            self.trajectories.record(self.time, f["id"], f["kind"], f["mass"], f["road"],
                                     f["lane"], f["x"], f["v"], f["a"], f["heading"],
                                     length=f["length"], target_lane=f["target_lane"])
        if self.safety is not None:
            zones = self.safety_zone_of_road()
            zone = np.array([self.safety.zones.index(zones.get(r, "other")) for r in f["road"]],
                            dtype=np.int64)
            self.safety.update_vehicles(self.time, dt, f["id"], f["road"], f["lane"], f["x"],
                                        f["v"], f["mass"], f["length"],
                                        target_lane=f["target_lane"], zone=zone)

    def safety_arrays(self) -> dict[str, np.ndarray] | None:
        """The run's safety measures: ``veh_<column>`` per vehicle, ``event_<column>`` per
        conflict event (``momentum_highway.safety``); None if they were switched off."""
        if self.safety is None:
            return None
        out = {f"veh_{k}": v for k, v in self.safety.vehicle_table().items()}
        out.update({f"event_{k}": v for k, v in self.safety.events().items()})
        return out

    def trajectory_table(self) -> dict[str, np.ndarray] | None:
        """The recorded trajectory table (None unless config ``trajectories`` is true)."""
        return None if self.trajectories is None else self.trajectories.table()

    # --- speed control --------------------------------------------------------------------------
    def _controlled_arrays(self):
        """Vehicles on the controlled roads and their (x, road, v, m, v_max) arrays."""
        return vehicle_arrays(self.road.vehicles, self.controlled_road_code)

    def _new_speed_process(self) -> SpeedProcess:
        """This episode's Level 2; gate envs build theirs from the run seed (``envs.gate``)."""
        return SpeedProcess(self.speed_controller, robustness=self.robustness,
                            enabled=self.speed_enabled, v_min=self.v_min,
                            actuation=self.speed_actuation, log=True)

    def _speed_tick(self) -> None:
        """Level 2 on the controlled roads
        ([`SpeedProcess`][momentum_highway.speed_process.SpeedProcess]): `v*` into the IDM target
        speeds, dv exposure and one period of risk."""
        vehicles, x, road, v, m, vmax = self._controlled_arrays()
        out = self.speed_process.step(
            np.ones(len(vehicles), bool), [veh.vid for veh in vehicles], x, road, v, m, vmax,
            seen_mass=[getattr(veh, "seen_mass", veh.mass) for veh in vehicles],
            compliant=[getattr(veh, "compliant", True) for veh in vehicles],
            key=[getattr(veh, "arrival", veh.vid) for veh in vehicles])
        self.speed_control_log = (self.speed_process.log[0]
                                  if self.speed_process.log is not None else None)
        for veh, top, ref, follow, ds, do in zip(
                vehicles, vmax.tolist(), out.reference.tolist(), out.actuated.tolist(),
                out.dv_self.tolist(), out.dv_other.tolist(), strict=True):
            veh.reference_speed = ref
            self._actuate(veh, top, follow)
            veh.dv_self, veh.dv_other = ds, do
        if not vehicles:
            return
        ids = [veh.vid for veh in vehicles]
        self.tick_risk = self.tracker.update(self.time, self.speed_controller.period, ids,
                                             np.ones(len(ids), bool), out.dv_self, out.dv_other)
        self._step_risk += sum(self.tick_risk)

    def _actuate(self, veh, top: float, ref: float) -> None:
        """Make a vehicle follow ``ref`` (``v*``, NaN: none) under ``speed_actuation``; ``top``
        is its own desired speed (its maximum capped by the lane's limit)."""
        if isinstance(veh, MomentumVehicle) and not (self.config["agent"] and veh is self.vehicle):
            veh.speed_actuation = self.speed_actuation
            veh.actuated_reference = ref
            veh.target_speed = float(desired_speed(self.speed_actuation, top, ref))

    # --- gym API ----------------------------------------------------------------------------
    def _reward(self, action) -> float:
        # Throughput minus the risk accrued this step; an RL baseline, not part of the paper.
        if self.vehicle is None:
            return -self._step_risk
        return float(self.vehicle.speed / max(self.config.get("v_max", 36.1), 1e-6)
                     - self._step_risk)

    def _is_terminated(self) -> bool:
        return bool(self.vehicle is not None and self.vehicle.crashed)

    def _is_truncated(self) -> bool:
        return self.time >= self.duration - 1e-9

    def _info(self, obs, action=None) -> dict:
        return {"time": self.time, "crashes": self.crashes,
                "crashes_controlled": self.crashes_controlled, "step_risk": self._step_risk}

    def render(self):
        if self.viewer is None and self.render_mode is not None:
            self.viewer = MomentumViewer(self)
        return super().render()
