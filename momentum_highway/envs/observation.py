"""Observations: highway-env's own types, plus a gate-state vector for envs with no agent."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.observation import ObservationType, observation_factory


class GateObservation(ObservationType):
    """The access gate's state: what a traffic operator (or an RL gate policy) sees.

    Features, in order: controller output pi, filtered admitted flow yhat (veh/min), error e
    (veh/min), entry-queue length, then the vehicles on the protected road per momentum class.
    """

    def __init__(self, env, n_classes: int = 3, **kwargs) -> None:
        super().__init__(env)
        self.n_classes = int(n_classes)

    @property
    def size(self) -> int:
        return 4 + self.n_classes

    def space(self) -> spaces.Space:
        return spaces.Box(-np.inf, np.inf, shape=(self.size,), dtype=np.float32)

    def observe(self) -> np.ndarray:
        state = getattr(self.env, "gate_state", None)
        if state is None:
            return np.zeros(self.size, dtype=np.float32)
        return np.asarray(state(), dtype=np.float32).reshape(self.size)


def make_observation(env, config: dict) -> ObservationType:
    if config["type"] == "MomentumGate":
        return GateObservation(env, **config)
    return observation_factory(env, config)
