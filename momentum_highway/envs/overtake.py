"""``momentum-overtake-v0``: the paper's overtake case study (Sec. III-C).

A fast follower (motorcycle, car or HGV) closes on a slow leader (a 60 km/h HGV or
motorcycle, or a stranded car) on a two-lane 130 km/h highway with a 60 km/h minimum speed,
and overtakes it. The follower starts far enough behind to be at 130 km/h when the leader
enters the 300 m radius.
"""

from __future__ import annotations

import numpy as np
from highway_env import utils

from momentum_highway._validation import (
    as_nonnegative,
    as_positive,
    as_scalar,
    check_choice,
    check_in_range,
)
from momentum_highway.envs.momentum_env import MomentumEnv
from momentum_highway.envs.momentum_road import MomentumRoad
from momentum_highway.envs.networks import highway
from momentum_highway.envs.observation import (
    HIGHWAY_OBSERVATIONS,
    check_observation_config,
    env_name,
)
from momentum_highway.envs.rendering import draw_text_box, speed_lines
from momentum_highway.envs.vehicle import MomentumVehicle, attach_kind
from momentum_highway.memory import check_memory, memory_limit
from momentum_highway.scenarios import MAX_LANES, OVERTAKE_PRESET
from momentum_highway.units import to_kmh
from momentum_highway.vehicles import OVERTAKE_FOLLOWERS, OVERTAKE_LEADERS

X_FOLLOWER = 50.0
"""m: where the follower starts, and how far before the road's end the scene ends."""
END_MARGIN = 50.0
"""m: how far before the road's end the scene ends (the same as
[`X_FOLLOWER`][momentum_highway.envs.overtake.X_FOLLOWER]).
"""
TRACE_BYTES_PER_FRAME = 320
"""Bytes of the trace per simulation frame: 8 Python lists of floats (32 B a value) and their
arrays at the end (8 B), rounded up."""


def check_trace_memory(duration: float, simulation_frequency: float) -> None:
    """Refuse a scene whose trace (one row per frame) would not fit, before running it.

    Parameters
    ----------
    duration : float
        The scene's length, s.
    simulation_frequency : float
        Frames per second, Hz.

    Raises
    ------
    ValueError
        When the trace would not fit in memory
        ([`TRACE_BYTES_PER_FRAME`][momentum_highway.envs.overtake.TRACE_BYTES_PER_FRAME] per
        frame); the message names ``duration``.
    """
    frames = duration * simulation_frequency + 1
    limit = memory_limit()
    most = "" if limit is None else (
        f"at most about {limit / TRACE_BYTES_PER_FRAME / simulation_frequency:.3g} s fits")
    check_memory(frames * TRACE_BYTES_PER_FRAME,
                 f"duration = {duration:g} s at {simulation_frequency:g} Hz: {frames:.3g} "
                 "frames of the overtake trace", most)


class OvertakeEnv(MomentumEnv):
    """Config keys beyond highway-env's: ``leader``, ``follower``, ``speed_control``,
    ``dv_self_max``/``dv_other_max`` (m/s), ``radius`` (m), ``v_max``/``v_min`` (m/s),
    ``lanes``, ``road_length`` (m), ``initial_gap`` (m, follower behind leader; default: so
    that the leader enters the radius ``approach_time`` s after the start)."""

    controlled_roads = (("a", "b"),)
    road_names = {("a", "b"): "highway"}

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        utils.update_config(config, {
            # The numbers of the case study come from its preset (scenarios.py).
            "leader": OVERTAKE_PRESET.leader,
            "follower": OVERTAKE_PRESET.follower,
            "speed_control": OVERTAKE_PRESET.speed_control,
            "dv_self_max": OVERTAKE_PRESET.speed.dv_self_max,
            "dv_other_max": OVERTAKE_PRESET.speed.dv_other_max,
            "radius": OVERTAKE_PRESET.speed.radius,
            "control_period": OVERTAKE_PRESET.speed.period,
            "v_max": OVERTAKE_PRESET.v_max,
            "v_min": OVERTAKE_PRESET.v_min,
            "lanes": OVERTAKE_PRESET.lanes,
            "road_length": OVERTAKE_PRESET.road_length,
            "duration": OVERTAKE_PRESET.duration,
            "approach_time": 5.0,
            # The follower starts in the passing lane so the IDM's own look-ahead does not
            # brake it before the leader enters the radius; "right" starts it behind the leader.
            "follower_lane": "left",
            # MOBIL's incentive threshold (m/s2); highway-env's 0.2 makes the follower leave
            # the right lane 400 m before the leader, 1.0 keeps right until it closes in.
            "lane_change_min_acc_gain": 1.0,  # s at full speed before the leader enters the radius
            "initial_gap": None,
            "observation": {"type": "Kinematics", "vehicles_count": 2, "absolute": False,
                            "normalize": True},
            "action": {"type": "DiscreteMetaAction"},
            "screen_width": 1200,
            "screen_height": 250,
            "scaling": 4.0,
            "centering_position": [0.5, 0.72],
        })
        return config

    def define_spaces(self) -> None:
        # At construction and at every reset, before anything observes: every highway-env
        # observation type observes the follower; TimeToCollision needs the speed grid of
        # highway-env's action-driven vehicle ("agent": True). MomentumGate is the gate envs'.
        allowed = tuple(t for t in HIGHWAY_OBSERVATIONS
                        if self.config["agent"] is True or t != "TimeToCollision")
        obs = self.config["observation"]
        gate = isinstance(obs, dict) and obs.get("type") == "MomentumGate"
        check_observation_config(
            obs, allowed, env_name(self),
            "the gate state is the gate envs'" if gate
            else "it needs the speed grid of the agent's vehicle: set \"agent\": true")
        super().define_spaces()

    def _resolve(self) -> None:
        super()._resolve()
        cfg = self.config
        check_choice("leader", cfg["leader"], OVERTAKE_LEADERS)
        check_choice("follower", cfg["follower"], OVERTAKE_FOLLOWERS)
        check_choice("follower_lane", cfg["follower_lane"], {"left", "right"})
        self.v_max = as_scalar("v_max", cfg["v_max"], as_positive)
        check_in_range("v_min", self.v_min, 0.0, self.v_max)
        lanes = cfg["lanes"]
        if isinstance(lanes, (bool, np.bool_)) or not isinstance(lanes, (int, float, np.number)) \
                or not 2 <= lanes <= MAX_LANES or lanes != int(lanes):
            raise ValueError(f"lanes must be an integer in [2, {MAX_LANES}] to overtake "
                             f"(got {lanes!r})")
        self.lanes = int(lanes)
        self.road_length = as_scalar("road_length", cfg["road_length"], as_positive)
        self.initial_gap = cfg["initial_gap"]
        if self.initial_gap is not None:
            self.initial_gap = check_in_range("initial_gap", self.initial_gap, 0.0,
                                              self.road_length, low_open=True)
        self.approach_time = as_scalar("approach_time", cfg["approach_time"], as_nonnegative)
        # The same range as the gate studies' mobil_min_acc_gain (m/s^2).
        self.lane_change_min_acc_gain = check_in_range(
            "lane_change_min_acc_gain", cfg["lane_change_min_acc_gain"], 0.0, 10.0)
        # The leader must start on the road, short of where the scene ends (50 m before the end).
        start = X_FOLLOWER + self._gap()
        if start > self.road_length - END_MARGIN:
            raise ValueError(f"road_length must exceed the leader's start ({start:g} m) by "
                             f"{END_MARGIN:g} m: road_length > {start + END_MARGIN:g} m "
                             f"(got {self.road_length:g} m)")
        check_trace_memory(self.duration, cfg["simulation_frequency"])

    def _gap(self) -> float:
        """Initial gap follower -> leader (m): the config's, or the approach time's."""
        if self.initial_gap is not None:
            return self.initial_gap
        _, leader_speed = OVERTAKE_LEADERS[self.config["leader"]]
        v_follow = min(OVERTAKE_FOLLOWERS[self.config["follower"]].v_max, self.v_max)
        return self.radius + (v_follow - leader_speed) * self.approach_time

    def _reset(self) -> None:
        cfg = self.config
        self._resolve()
        self._reset_control()
        net = highway(self.road_length, self.lanes, self.v_max)
        self.road = MomentumRoad(network=net, np_random=self.np_random,
                         record_history=cfg["show_trajectories"],
                                 fast_neighbours=cfg["fast_neighbours"])
        right = self.lanes - 1
        lane = net.get_lane(("a", "b", right))
        follower_lane = net.get_lane(("a", "b", 0 if cfg["follower_lane"] == "left" else right))

        leader_kind, leader_speed = OVERTAKE_LEADERS[cfg["leader"]]
        follower_kind = OVERTAKE_FOLLOWERS[cfg["follower"]]
        v_follow = min(follower_kind.v_max, self.v_max)
        x_follower = X_FOLLOWER
        x_leader = x_follower + self._gap()

        self.leader = MomentumVehicle(self.road, lane.position(x_leader, 0), lane.heading_at(0),
                                      leader_speed, kind=leader_kind, enable_lane_change=False)
        if cfg["agent"]:
            self.follower = self.action_type.vehicle_class(
                self.road, follower_lane.position(x_follower, 0), 0.0, v_follow)
            attach_kind(self.follower, follower_kind)
            self.follower.target_speed = v_follow
        else:
            self.follower = MomentumVehicle(self.road, follower_lane.position(x_follower, 0),
                                            0.0, v_follow, kind=follower_kind)
            self.follower.LANE_CHANGE_MIN_ACC_GAIN = self.lane_change_min_acc_gain
        self.road.vehicles.extend([self.follower, self.leader])
        self.controlled_vehicles = [self.follower]
        self.register_vehicle(self.leader, "leader")
        self.register_vehicle(self.follower, "follower")
        self.trace: dict[str, list[float]] = {k: [] for k in (
            "t", "speed", "reference_speed", "dv_self", "dv_other", "gap", "lane",
            "leader_speed")}
        self._control_tick()
        self._record_trace()

    def _record_trace(self) -> None:
        f, lead = self.follower, self.leader
        self.trace["t"].append(self.time)
        self.trace["speed"].append(f.speed)
        self.trace["reference_speed"].append(getattr(f, "reference_speed", f.target_speed))
        self.trace["dv_self"].append(getattr(f, "dv_self", 0.0))
        self.trace["dv_other"].append(getattr(f, "dv_other", 0.0))
        self.trace["gap"].append(float(lead.position[0] - f.position[0]))
        self.trace["lane"].append(float(f.lane_index[2]))
        self.trace["leader_speed"].append(lead.speed)

    def _after_frame(self) -> None:
        super()._after_frame()
        # Exposure on the frame clock gives smooth plots; the risk integral stays on the
        # control clock (paper: one sample per 1 s step).
        from momentum_highway.metrics import exposure

        vs = [self.follower, self.leader]
        x = np.array([v.position[0] for v in vs])
        speed = np.array([v.speed for v in vs])
        mass = np.array([v.mass for v in vs])
        ds, do = exposure(x, np.zeros(2, int), speed, mass, self.radius)
        self.follower.dv_self, self.follower.dv_other = float(ds[0]), float(do[0])
        self._record_trace()

    def trace_arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.trace.items()}

    def safety_summary(self) -> dict[str, float | int | None]:
        """Surrogate safety measures of the scene (``momentum_highway.safety``), per role.

        ``min_ttc_<role>_s``: the smallest TTC (s) of the follower / the leader to the vehicle
        ahead of it on its lane (the leader has one only once the follower has cut in ahead);
        None if it never closed on one (TTC inf) or measures are off. ``max_drac_<role>``
        (m/s^2, None without a vehicle ahead), ``tet_<role>_s`` (s under 3 s TTC) and
        ``conflicts_<role>`` (TTC conflict events as the follower of the pair).
        """
        out: dict[str, float | int | None] = {}
        table = self.safety.vehicle_table() if self.safety is not None else None
        for role, veh in (("follower", self.follower), ("leader", self.leader)):
            row = (np.nonzero(table["id"] == veh.vid)[0] if table is not None
                   else np.zeros(0, int))
            if row.size == 0:
                out.update({f"min_ttc_{role}_s": None, f"max_drac_{role}": None,
                            f"tet_{role}_s": None, f"conflicts_{role}": None})
                continue
            k = int(row[0])
            zones = self.safety.zones
            ttcs = [float(table[f"min_ttc_s_{z}"][k]) for z in zones]
            ttc = min((x for x in ttcs if not np.isnan(x)), default=np.inf)
            drac = [float(table[f"max_drac_{z}"][k]) for z in zones]
            drac = [d for d in drac if np.isfinite(d)]
            out[f"min_ttc_{role}_s"] = ttc if np.isfinite(ttc) else None
            out[f"max_drac_{role}"] = max(drac) if drac else None
            out[f"tet_{role}_s"] = float(sum(table[f"tet_s_{z}"][k] for z in zones))
            out[f"conflicts_{role}"] = int(sum(table[f"conflicts_{z}"][k] for z in zones))
        return out

    def overtaken(self) -> bool:
        return bool(self.follower.position[0] > self.leader.position[0] + 20.0)

    def _is_terminated(self) -> bool:
        f = self.follower
        return bool(f.crashed or f.position[0] > self.road_length - END_MARGIN)

    def _info(self, obs, action=None) -> dict:
        info = super()._info(obs, action)
        f = self.follower
        info.update({
            "speed": f.speed, "reference_speed": getattr(f, "reference_speed", f.target_speed),
            "dv_self": f.dv_self, "dv_other": f.dv_other, "overtaken": self.overtaken(),
            "crashed": f.crashed,
        })
        return info

    def view_center(self) -> np.ndarray:
        # Keep both vehicles in view once they are close; before that, look ahead of the
        # follower so the leader appears at the right edge as it comes into range.
        half_view = 0.5 * self.config["screen_width"] / self.config["scaling"]
        f, lead = self.follower.position, self.leader.position
        if abs(lead[0] - f[0]) < 1.6 * half_view:
            x = 0.5 * (f[0] + lead[0])
        else:
            x = f[0] + 0.8 * half_view
        return np.array([x, 0.5 * (f[1] + lead[1])])

    def draw_overlay(self, surface) -> None:
        """Draw the time, the speed control's state, the follower's speeds and dv, the gap.

        Parameters
        ----------
        surface : highway_env.envs.common.graphics.WorldSurface
            The viewer's surface.
        """
        lines = speed_lines(self.follower, self.dv_self_max, self.dv_other_max)
        mode = "speed control ON" if self.speed_enabled else "speed control OFF"
        lines.insert(0, (f"t = {self.time:5.1f} s   {mode}", (20, 20, 20)))
        gap = self.leader.position[0] - self.follower.position[0]
        lines.append((f"leader: {self.leader.kind} at {to_kmh(self.leader.speed):.0f} km/h, "
                      f"gap {gap:6.1f} m", (20, 20, 20)))
        draw_text_box(surface, lines)
