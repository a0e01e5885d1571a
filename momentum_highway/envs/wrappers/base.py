"""What every momentum wrapper does besides its own part: ``info["momentum"]``, the optional
risk term of the reward, real frames under any SDL driver, and a spec gymnasium can rebuild."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from momentum_highway._validation import as_nonnegative, as_scalar
from momentum_highway.envs.rendering import ensure_drawing_viewer
from momentum_highway.envs.wrappers.layer import MomentumLayer, momentum_layer

__all__ = ["MomentumWrapper"]


class MomentumWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Base of the momentum wrappers; subclasses plug their part into [`layer`][momentum_highway.envs.wrappers.base.MomentumWrapper.layer].

    ``risk_weight`` (>= 0, default 0: off) subtracts ``risk_weight`` x the risk the agents'
    vehicles accrued during the step (their risk_self + risk_other, m/s * s) from the reward,
    an RL term for the agents' own exposure: from a scalar reward their sum, from a per-agent
    reward (highway-env's ``MultiAgentWrapper``) each agent's own. It is counted once per
    wrapper that sets it.
    """

    def __init__(self, env: gym.Env, *, risk_weight: float = 0.0, **recorded: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, risk_weight=risk_weight, **recorded)
        gym.Wrapper.__init__(self, env)
        self.risk_weight = as_scalar("risk_weight", risk_weight, as_nonnegative)
        self.layer: MomentumLayer = momentum_layer(env)
        """The env's one momentum layer, shared by every momentum wrapper around it."""

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        ensure_drawing_viewer(self.env)
        obs, info = self.env.reset(seed=seed, options=options)
        return obs, self._with_momentum(info)

    def step(self, action) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        risk_before = self.layer.agent_risks()
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.risk_weight:
            risk_after = self.layer.agent_risks()
            step_risk = (risk_after - risk_before if risk_after.shape == risk_before.shape
                         else np.array([risk_after.sum() - risk_before.sum()]))
            reward = self._minus_risk(reward, step_risk)
        return obs, reward, terminated, truncated, self._with_momentum(info)

    def _minus_risk(self, reward, step_risk: np.ndarray):
        """The reward less ``risk_weight`` x the step's risk: per agent for a per-agent reward."""
        if isinstance(reward, (tuple, list, np.ndarray)) and len(reward) == step_risk.size:
            per_agent = [float(r) - self.risk_weight * k
                         for r, k in zip(reward, step_risk.tolist(), strict=True)]
            return np.asarray(per_agent) if isinstance(reward, np.ndarray) else type(reward)(
                per_agent)
        return float(reward) - self.risk_weight * float(step_risk.sum())

    def render(self):
        # highway-env may have opened (or a close may have dropped) the viewer since reset,
        # and may have recoloured vehicles since the last frame.
        ensure_drawing_viewer(self.env)
        self.layer.give_kinds()
        return self.env.render()

    def _with_momentum(self, info: dict) -> dict:
        info = dict(info)
        info["momentum"] = self.layer.snapshot()
        return info
