"""Plug momentum speed control into any highway-env task (highway-v0, merge-v0, ...).

``MomentumSpeedControl`` gives every vehicle a mass (sampled from a fleet unless it has one),
writes the reference speed v* into the IDM target speed of every non-agent IDM vehicle once per
control period, and reports the agent's dv exposure and reference speed in ``info``.
Roads are highway-env's (from, to) edges; S_i is taken per edge, any lane.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from highway_env.vehicle.behavior import IDMVehicle

from momentum_highway.controllers.speed import MomentumSpeedController
from momentum_highway.envs.common import vehicle_arrays
from momentum_highway.envs.vehicle import attach_kind
from momentum_highway.metrics import exceedance, exposure
from momentum_highway.scenarios import DV_OTHER_MAX_PAPER, DV_SELF_MAX_PAPER
from momentum_highway.vehicles import COMBINED_FLEET, Fleet


class MomentumSpeedControl(gym.Wrapper):
    """Momentum-based speed control for a highway-env env.

    The period is counted in policy steps: with highway-env's default ``policy_frequency`` of
    1 Hz and ``period=1.0`` the controller acts before every step. Set ``control_agent`` to
    also overwrite the agent's target speed (a speed-advisory compliance experiment).
    """

    def __init__(self, env: gym.Env, fleet: Fleet = COMBINED_FLEET,
                 dv_self_max: float = DV_SELF_MAX_PAPER, dv_other_max: float = DV_OTHER_MAX_PAPER,
                 radius: float = 300.0, period: float = 1.0, v_min: float = 0.0,
                 control_agent: bool = False) -> None:
        super().__init__(env)
        self.controller = MomentumSpeedController(dv_self_max, dv_other_max, radius, period)
        self.fleet = fleet
        self.v_min = float(v_min)
        self.control_agent = bool(control_agent)
        self._since = np.inf

    def _give_masses(self) -> None:
        base = self.env.unwrapped
        for v in base.road.vehicles:
            if not hasattr(v, "mass"):
                kind = self.fleet.kinds[self.fleet.sample(base.np_random)]
                # Keep the env's own speeds: only the mass, size and colour are new.
                keep_max = getattr(v, "MAX_SPEED", None)
                attach_kind(v, kind)
                v.v_max = min(kind.v_max, keep_max) if keep_max else kind.v_max
                v.MAX_SPEED = keep_max if keep_max is not None else v.MAX_SPEED

    def _arrays(self):
        roads: dict = {}
        return vehicle_arrays(self.env.unwrapped.road.vehicles,
                              lambda v: roads.setdefault(v.lane_index[:2], len(roads)))

    def _control(self) -> None:
        self._give_masses()
        vehicles, x, road, speed, mass, vmax = self._arrays()
        v_ref = self.controller.reference_speeds(x, road, speed, mass, vmax, self.v_min)
        agents = set(map(id, self.env.unwrapped.controlled_vehicles))
        for v, ref in zip(vehicles, v_ref, strict=True):
            v.reference_speed = float(ref)
            if isinstance(v, IDMVehicle) and (self.control_agent or id(v) not in agents):
                v.target_speed = float(ref)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._since = np.inf
        self._give_masses()
        return obs, info

    def step(self, action):
        base = self.env.unwrapped
        dt = 1.0 / base.config["policy_frequency"]
        if self._since >= self.controller.period - 1e-9:
            self._control()
            self._since = 0.0
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._since += dt
        self._give_masses()  # vehicles spawned during the step
        vehicles, x, road, speed, mass, _ = self._arrays()
        dv_self, dv_other = exposure(x, road, speed, mass, self.controller.radius)
        ego = base.vehicle
        if ego is not None and ego in vehicles:
            k = vehicles.index(ego)
            info = dict(info)
            info.update({
                "mass": ego.mass,
                "reference_speed": getattr(ego, "reference_speed", ego.speed),
                "dv_self": float(dv_self[k]), "dv_other": float(dv_other[k]),
                "risk_self": float(exceedance(dv_self[k], self.controller.dv_self_max, dt)),
                "risk_other": float(exceedance(dv_other[k], self.controller.dv_other_max, dt)),
            })
        return obs, reward, terminated, truncated, info
