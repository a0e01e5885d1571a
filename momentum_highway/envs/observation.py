"""Observations: highway-env's own types, plus a gate-state vector for envs with no agent.

[`check_observation_config`][momentum_highway.envs.observation.check_observation_config] is what our envs check their ``observation`` config with, at
construction and at every reset: a dict with a ``type`` they can serve, or one line naming
the key and the allowed types. [`observation_config`][momentum_highway.envs.observation.observation_config] turns the JSON lists of a config
into the tuples highway-env expects (``GrayscaleObservation``'s ``observation_shape``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.observation import ObservationType, observation_factory

__all__ = ["HIGHWAY_OBSERVATIONS", "SCENE_OBSERVATIONS", "VEHICLE_OBSERVATIONS",
           "GateObservation", "check_observation_config", "env_name", "make_observation",
           "observation_config"]

VEHICLE_OBSERVATIONS: tuple[str, ...] = (
    "Kinematics", "OccupancyGrid", "TimeToCollision", "KinematicsGoal", "LidarObservation",
    "LaneLidarObservation", "ExitObservation", "NavigationObservation",
    "RelativeGoalObservation", "MultiAgentObservation", "TupleObservation", "DictObservation")
"""highway-env's observation types that observe from a vehicle (the ego, or every agent)."""
SCENE_OBSERVATIONS: tuple[str, ...] = ("GrayscaleObservation", "AttributesObservation")
"""Types that observe the scene or the env, with no observer vehicle."""
HIGHWAY_OBSERVATIONS: tuple[str, ...] = VEHICLE_OBSERVATIONS + SCENE_OBSERVATIONS
"""Every type ``observation_factory`` knows (highway-env 1.10 to 1.12)."""

_TUPLE_KEYS = ("observation_shape",)
"""Keys of an observation config that highway-env concatenates as tuples."""


class GateObservation(ObservationType):
    """The access gate's state: what a traffic operator (or an RL gate policy) sees.

    Features, in order: controller output pi, filtered admitted flow yhat (veh/min), error e
    (veh/min), entry-queue length, then the vehicles on the protected road per momentum class.
    Read from the env's ``gate_state()`` (zeros for an env without one), clipped to
    ``[-BOUND, BOUND]`` (counts at 0 and above).

    Parameters
    ----------
    env : gymnasium.Env
        The env observed (a gate env of ours).
    n_classes : int, default 3
        The number of momentum classes.
    **kwargs
        The rest of the observation config (``type``), ignored.
    """

    def __init__(self, env, n_classes: int = 3, **kwargs) -> None:
        super().__init__(env)
        self.n_classes = int(n_classes)

    @property
    def size(self) -> int:
        """The number of features: 4 + ``n_classes``."""
        return 4 + self.n_classes

    BOUND = 1e4  # generous: |pi| stays below ~10 r for the lag controller's DC gain of 10

    def space(self) -> spaces.Space:
        low = np.full(self.size, -self.BOUND, dtype=np.float32)
        low[3:] = 0.0
        return spaces.Box(low, np.float32(self.BOUND), shape=(self.size,), dtype=np.float32)

    def observe(self) -> np.ndarray:
        state = getattr(self.env, "gate_state", None)
        if state is None:
            return np.zeros(self.size, dtype=np.float32)
        obs = np.asarray(state(), dtype=np.float32).reshape(self.size)
        return np.clip(obs, self.space().low, self.space().high)


def observation_config(config: Any) -> Any:
    """An observation config with the JSON lists highway-env needs as tuples made tuples.

    Also inside ``MultiAgentObservation`` / ``TupleObservation`` configs.

    Parameters
    ----------
    config : object
        An observation config (a mapping); any other value is returned as it is.

    Returns
    -------
    object
        A new dict for a mapping (``observation_shape`` a tuple), else ``config``.

    Examples
    --------
    >>> observation_config({"type": "GrayscaleObservation", "observation_shape": [128, 64]})
    {'type': 'GrayscaleObservation', 'observation_shape': (128, 64)}
    """
    if not isinstance(config, Mapping):
        return config
    out = dict(config)
    for key in _TUPLE_KEYS:
        if isinstance(out.get(key), list):
            out[key] = tuple(out[key])
    if isinstance(out.get("observation_config"), Mapping):
        out["observation_config"] = observation_config(out["observation_config"])
    if isinstance(out.get("observation_configs"), list):
        out["observation_configs"] = [observation_config(c) for c in out["observation_configs"]]
    return out


def env_name(env) -> str:
    """The gymnasium id an env of ours is registered under (else its class name).

    Parameters
    ----------
    env : gymnasium.Env
        An unwrapped env.

    Returns
    -------
    str
        ``momentum-*-v0`` for our envs, else the class's name.
    """
    from momentum_highway.envs import ENTRY_POINTS

    cls = type(env).__name__
    return next((i for i, ep in ENTRY_POINTS.items() if ep.endswith(":" + cls)), cls)


def check_observation_config(config: Any, allowed: Iterable[str], env_name: str,
                             why: str = "") -> str:
    """The type of the observation config ``config``, checked.

    ``GrayscaleObservation``'s ``observation_shape``, ``stack_size`` and ``weights`` are
    checked too.

    Parameters
    ----------
    config : object
        The env's ``observation`` config.
    allowed : iterable of str
        The types the env can serve.
    env_name : str
        The env's name in the message ([`env_name`][momentum_highway.envs.observation.env_name]).
    why : str, default ""
        What the known types that are not allowed lack (added to the message).

    Returns
    -------
    str
        The type.

    Raises
    ------
    ValueError
        One line naming the config key ``observation`` and the ``allowed`` types, for a
        config that is not a dict with a ``type``, a type not allowed, or a bad
        ``GrayscaleObservation`` option.
    """
    allowed = tuple(allowed)
    names = ", ".join(allowed)
    if not isinstance(config, Mapping) or not isinstance(config.get("type"), str):
        raise ValueError(f"observation must be a dict with a 'type', one of {names} "
                         f"(got {config!r})")
    kind = config["type"]
    if kind not in allowed:
        known = kind in HIGHWAY_OBSERVATIONS or kind == "MomentumGate"
        reason = f" ({why})" if why and known else ""
        raise ValueError(f"observation type {kind!r} is not one {env_name} can serve"
                         f"{reason}; observation 'type' must be one of {names}")
    if kind == "GrayscaleObservation":
        shape = config.get("observation_shape")
        if not (isinstance(shape, (list, tuple)) and len(shape) == 2 and all(
                isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in shape)):
            raise ValueError("observation 'observation_shape' of GrayscaleObservation must be "
                             f"two integers >= 1, [width, height] in pixels (got {shape!r})")
        stack = config.get("stack_size")
        if isinstance(stack, bool) or not isinstance(stack, int) or stack < 1:
            raise ValueError("observation 'stack_size' of GrayscaleObservation must be an "
                             f"integer >= 1, the frames stacked (got {stack!r})")
        weights = config.get("weights")
        if not (isinstance(weights, (list, tuple)) and len(weights) == 3 and all(
                isinstance(w, (int, float)) and not isinstance(w, bool) and np.isfinite(w)
                for w in weights)):
            raise ValueError("observation 'weights' of GrayscaleObservation must be three "
                             f"numbers, the weights of red, green, blue (got {weights!r})")
    return kind


def make_observation(env, config: dict) -> ObservationType:
    """The observation type of ``config`` for ``env``: ours (``MomentumGate``) or highway-env's.

    Parameters
    ----------
    env : gymnasium.Env
        The highway-env environment the observation reads.
    config : dict
        An observation config (``type`` and its options); its JSON lists are made tuples by
        [`observation_config`][momentum_highway.envs.observation.observation_config].

    Returns
    -------
    highway_env.envs.common.observation.ObservationType
    """
    config = observation_config(config)
    if config["type"] == "MomentumGate":
        return GateObservation(env, **config)
    return observation_factory(env, config)
