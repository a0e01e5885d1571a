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


def make_observation(env, config: dict) -> ObservationType:
    if config["type"] == "MomentumGate":
        return GateObservation(env, **config)
    return observation_factory(env, config)
