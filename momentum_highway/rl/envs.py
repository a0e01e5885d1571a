"""The env a learning agent drives or is judged in: any highway-env task, our wrappers on it.

[`EnvOptions`][momentum_highway.rl.envs.EnvOptions] says which task and which momentum wrappers (fleet, speed control, gate,
shield, risk reward); [`make_env`][momentum_highway.rl.envs.make_env] builds it the same way for ``evaluate`` and ``train``,
so a model is judged in the env it learnt in. [`IDMEgo`][momentum_highway.rl.envs.IDMEgo] hands the ego to highway-env's
own IDM/MOBIL model (the ``idm`` policy).

Our own envs (``momentum-*-v0``) run their own momentum control (config keys
``speed_control``, ``access_control``), so there the wrapper options must stay at their
defaults; the agent then drives the tracked vehicle (config ``"agent": True``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
from highway_env.vehicle.behavior import IDMVehicle

from momentum_highway._validation import check_choice, check_in_range
from momentum_highway.actuation import EGO_MODES, SPEED_ACTUATIONS
from momentum_highway.envs.wrappers import (
    MassAssignment,
    MomentumAccessGate,
    MomentumSpeedControl,
)
from momentum_highway.envs.wrappers.hooks import scene_hooks
from momentum_highway.envs.wrappers.mass import EGO_FROM_FLEET
from momentum_highway.vehicles import FLEETS, KINDS

__all__ = ["FLEETS", "EnvOptions", "IDMEgo", "is_momentum_env", "make_env"]

@dataclass(frozen=True)
class EnvOptions:
    """A task and the momentum wrappers on it; every field JSON-plain, so it is stored as is.

    The messages of a refused option name the command line's flag (``--ego-mode``, ...).
    On our own envs (``momentum-*-v0``) every field but ``env_id`` and ``config`` must keep
    its default: they run their own momentum control.

    Parameters
    ----------
    env_id : str, default "highway-fast-v0"
        A registered gymnasium id (highway-env's, or ours).
    config : dict, default {}
        The task's config overrides (highway-env keys).
    fleet : str, default "combined"
        A name of [`FLEETS`][momentum_highway.vehicles.FLEETS]: the kinds of the other
        vehicles.
    ego_kind : str, default "car"
        The agent's vehicle kind (a key of [`KINDS`][momentum_highway.vehicles.KINDS], or
        ``"fleet"``: drawn from the fleet).
    ego_mode : str, default "advice"
        [`MomentumSpeedControl`][momentum_highway.envs.wrappers.speed.MomentumSpeedControl]'s
        ``ego``: ``advice`` (``v*`` reported), ``cap`` (the ego's speed capped at ``v*``) or
        ``none``.
    compliance : float, default 0.0
        The share of the other vehicles that follow ``v*``, in [0, 1].
    speed_actuation : str, default "target"
        How ``v*`` acts on the complying vehicles (a mode of
        [`actuation`][momentum_highway.actuation]).
    gate : bool, default False
        Put the access gate
        ([`MomentumAccessGate`][momentum_highway.envs.wrappers.access.MomentumAccessGate])
        where the task spawns.
    risk_weight : float, default 0.0
        W >= 0 of the wrappers' reward term, minus W x the ego's risk of the step (m/s * s).
    shield : bool, default False
        Put [`SpeedShield`][momentum_highway.rl.shield.SpeedShield] on the actions (needs
        ``ego_mode="cap"``).
    shield_tolerance : float, default 0.5
        The shield's margin above ``v*``, m/s (>= 0).

    Raises
    ------
    ValueError
        For an unregistered ``env_id`` (the message lists close ids), a ``config`` that is not
        a dict, a choice or number out of range, a shield without ``ego_mode="cap"``, or a
        wrapper option on one of our own envs.

    Examples
    --------
    >>> options = EnvOptions("highway-fast-v0", ego_mode="cap", shield=True)
    >>> EnvOptions.from_json(options.to_json()) == options
    True
    """

    env_id: str = "highway-fast-v0"
    config: dict[str, Any] = field(default_factory=dict)
    fleet: str = "combined"
    ego_kind: str = "car"
    ego_mode: str = "advice"
    compliance: float = 0.0
    speed_actuation: str = "target"
    gate: bool = False
    risk_weight: float = 0.0
    shield: bool = False
    shield_tolerance: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.env_id, str) or self.env_id not in gym.registry:
            close = [i for i in gym.registry if isinstance(self.env_id, str)
                     and self.env_id.split("-")[0] in i][:5]
            hint = f"; close: {', '.join(close)}" if close else ""
            raise ValueError(f"--env {self.env_id!r} is not a registered gymnasium id (import "
                             f"highway_env registers highway-env's){hint}")
        if not isinstance(self.config, dict):
            raise ValueError(f"--config must be a JSON object of the task's config keys "
                             f"(got {self.config!r})")
        check_choice("--fleet", self.fleet, tuple(FLEETS))
        check_choice("--ego-kind", self.ego_kind, (*sorted(KINDS), EGO_FROM_FLEET))
        check_choice("--ego-mode", self.ego_mode, EGO_MODES)
        check_in_range("--compliance", self.compliance, 0.0, 1.0)
        check_choice("--speed-actuation", self.speed_actuation, SPEED_ACTUATIONS)
        if not (isinstance(self.risk_weight, (int, float)) and math.isfinite(self.risk_weight)
                and self.risk_weight >= 0):
            raise ValueError(f"--risk-weight must be a finite number >= 0 (got "
                             f"{self.risk_weight!r})")
        if not (isinstance(self.shield_tolerance, (int, float))
                and math.isfinite(self.shield_tolerance) and self.shield_tolerance >= 0):
            raise ValueError(f"--shield-tolerance must be a finite number >= 0 m/s (got "
                             f"{self.shield_tolerance!r})")
        if self.shield and self.ego_mode != "cap":
            raise ValueError(f"--shield needs the ego in cap mode (--ego-mode cap; got "
                             f"--ego-mode {self.ego_mode})")
        if is_momentum_env(self.env_id):
            changed = [f.name for f in dataclasses.fields(self)
                       if f.name not in ("env_id", "config")
                       and getattr(self, f.name) != f.default]
            if changed:
                raise ValueError(
                    f"--env {self.env_id} runs its own momentum control (config keys "
                    f"'speed_control', 'access_control'); the wrapper options "
                    f"{', '.join('--' + c.replace('_', '-') for c in changed)} are for stock "
                    "highway-env tasks")

    def to_json(self) -> dict[str, Any]:
        """The fields as a JSON-plain dict (``dataclasses.asdict``)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, obj: dict[str, Any]) -> EnvOptions:
        """The options of a dict that ``to_json`` wrote.

        See [`to_json`][momentum_highway.rl.envs.EnvOptions.to_json].

        Parameters
        ----------
        obj : dict
            Field name -> value; missing fields keep their defaults.

        Returns
        -------
        EnvOptions

        Raises
        ------
        TypeError
            For a key that is not a field.
        ValueError
            For a value the constructor refuses.
        """
        return cls(**obj)


def is_momentum_env(env_id: str) -> bool:
    """True for our registered envs (``momentum-*-v0``), which carry their own control.

    Parameters
    ----------
    env_id : str
        A registered gymnasium id.

    Returns
    -------
    bool
        Whether its entry point is in ``momentum_highway``.

    Raises
    ------
    KeyError
        For an id gymnasium has not registered.
    """
    entry = gym.registry[env_id].entry_point
    return isinstance(entry, str) and entry.startswith("momentum_highway")


class IDMEgo(gym.Wrapper):
    """The ego is driven by highway-env's own IDM (longitudinal) and MOBIL (lane changes).

    At every reset, once the task has built its scene and before anything observes it (a scene
    hook, [`momentum_highway.envs.wrappers.hooks`][momentum_highway.envs.wrappers.hooks], run before the momentum layer's), each
    controlled vehicle is replaced by an ``IDMVehicle`` in the same state: position, heading,
    speed, lane and route. Its desired speed is the agent's fastest target speed
    (``MDPVehicle.target_speeds[-1]``, 30 m/s on highway-v0) or else its own target speed or
    the lane's limit. ``IDMVehicle.act`` ignores any action, so the actions passed to
    ``step`` change nothing; observation, reward and termination are the task's own, on the
    IDM vehicle.

    Parameters
    ----------
    env : gymnasium.Env
        A highway-env task (or a wrapper of one), before the momentum wrappers.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        hooks = scene_hooks(env)
        hooks.scene.insert(0, self._replace_agents)

    @staticmethod
    def _desired_speed(vehicle) -> float:
        speeds = getattr(vehicle, "target_speeds", None)
        if speeds is not None and len(speeds):
            return float(speeds[-1])
        target = getattr(vehicle, "target_speed", None)
        if target is not None:
            return float(target)
        limit = vehicle.lane.speed_limit if vehicle.lane is not None else None
        return float(limit if limit is not None else vehicle.speed)

    def _replace_agents(self) -> None:
        base = self.env.unwrapped
        road = base.road
        replaced = []
        for agent in list(base.controlled_vehicles):
            idm = IDMVehicle(road, agent.position, heading=agent.heading, speed=agent.speed,
                             target_lane_index=getattr(agent, "target_lane_index", None)
                             or agent.lane_index,
                             target_speed=self._desired_speed(agent),
                             route=getattr(agent, "route", None))
            road.vehicles[road.vehicles.index(agent)] = idm
            replaced.append(idm)
        base.controlled_vehicles = replaced
        # Multi-agent action and observation types hold their vehicle; single-agent ones
        # follow env.vehicle (controlled_vehicles[0]).
        for kind in (getattr(base.action_type, "agents_action_types", []),
                     getattr(base.observation_type, "agents_observation_types", [])):
            for part, vehicle in zip(kind, replaced, strict=False):
                if hasattr(part, "controlled_vehicle"):
                    part.controlled_vehicle = vehicle
                if hasattr(part, "observer_vehicle"):
                    part.observer_vehicle = vehicle


def make_env(options: EnvOptions, *, idm_ego: bool = False,
             render_mode: str | None = None) -> gym.Env:
    """The task of ``options`` with its wrappers: IDM ego (innermost), kinds, gate, speed
    control, then the shield outermost (it sees the agent's actions first).

    Parameters
    ----------
    options : EnvOptions
        The task and the wrappers on it ([`EnvOptions`][momentum_highway.rl.envs.EnvOptions]).
    idm_ego : bool
        Drive the agent's vehicle by the IDM (the baseline arm of ``evaluate``).
    render_mode : str or None
        gymnasium's render mode (``"rgb_array"`` for videos).

    Returns
    -------
    gymnasium.Env
        The wrapped env; its ``info["momentum"]`` carries the momentum layer's snapshot.

    Raises
    ------
    ValueError
        For options the task cannot take (checked by ``EnvOptions``).

    Examples
    --------
    >>> env = make_env(EnvOptions("highway-fast-v0", ego_mode="cap", shield=True))
    >>> obs, info = env.reset(seed=0)
    >>> "momentum" in info
    True
    >>> env.close()
    """
    from momentum_highway.envs.observation import observation_config

    config = dict(options.config)
    if "observation" in config:  # JSON lists where highway-env expects tuples
        config["observation"] = observation_config(config["observation"])
    # Only when asked: some tasks (lane-keeping-v0) take no render_mode argument.
    render = {} if render_mode is None else {"render_mode": render_mode}
    if is_momentum_env(options.env_id):
        # Our envs: the agent drives the tracked vehicle; without it (idm) their own
        # IDM/MOBIL MomentumVehicle does.
        config.setdefault("agent", not idm_ego)
        return gym.make(options.env_id, config=config, **render)
    env = gym.make(options.env_id, **render, **({"config": config} if config else {}))
    if idm_ego:
        env = IDMEgo(env)
    env = MassAssignment(env, fleet=FLEETS[options.fleet], ego_kind=options.ego_kind)
    if options.gate:
        env = MomentumAccessGate(env)
    env = MomentumSpeedControl(env, ego=options.ego_mode, compliance=options.compliance,
                               speed_actuation=options.speed_actuation,
                               risk_weight=options.risk_weight)
    if options.shield:
        from momentum_highway.rl.shield import SpeedShield

        env = SpeedShield(env, tolerance=options.shield_tolerance)
    return env
