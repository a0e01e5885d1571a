"""What every momentum wrapper does besides its own part: ``info["momentum"]``, the optional
risk term of the reward, real frames under any SDL driver, and a spec gymnasium can rebuild."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym

from momentum_highway._validation import as_nonnegative
from momentum_highway.envs.rendering import ensure_drawing_viewer
from momentum_highway.envs.wrappers.layer import MomentumLayer, momentum_layer

__all__ = ["MomentumWrapper"]


class MomentumWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Base of the momentum wrappers; subclasses plug their part into :attr:`layer`.

    ``risk_weight`` (>= 0, default 0: off) subtracts ``risk_weight`` x the risk the agent's
    vehicles accrued during the step (their risk_self + risk_other, m/s * s) from the reward,
    an RL term for the ego's own exposure; it is counted once per wrapper that sets it.
    """

    def __init__(self, env: gym.Env, *, risk_weight: float = 0.0, **recorded: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, risk_weight=risk_weight, **recorded)
        gym.Wrapper.__init__(self, env)
        self.risk_weight = float(as_nonnegative("risk_weight", risk_weight))
        self.layer: MomentumLayer = momentum_layer(env)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        ensure_drawing_viewer(self.env)
        obs, info = self.env.reset(seed=seed, options=options)
        return obs, self._with_momentum(info)

    def step(self, action) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        risk_before = self.layer.ego_risk()
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.risk_weight:
            reward = float(reward) - self.risk_weight * (self.layer.ego_risk() - risk_before)
        return obs, reward, terminated, truncated, self._with_momentum(info)

    def render(self):
        # highway-env may have opened (or a close may have dropped) the viewer since reset.
        ensure_drawing_viewer(self.env)
        return self.env.render()

    def _with_momentum(self, info: dict) -> dict:
        info = dict(info)
        info["momentum"] = self.layer.snapshot()
        return info
