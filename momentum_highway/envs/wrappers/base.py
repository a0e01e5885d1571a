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
    """Base of the momentum wrappers; subclasses plug their part into
    [`layer`][momentum_highway.envs.wrappers.base.MomentumWrapper.layer].

    ``risk_weight`` subtracts ``risk_weight`` x the risk the agents' vehicles accrued during
    the step (their risk_self + risk_other, m/s * s) from the reward, an RL term for the
    agents' own exposure: from a scalar reward their sum, from a per-agent reward
    (highway-env's ``MultiAgentWrapper``) each agent's own. It is counted once per wrapper
    that sets it.

    Parameters
    ----------
    env : gymnasium.Env
        A stock highway-env task, possibly wrapped.
    risk_weight : float
        Weight of the step's risk in the reward, per m/s * s (>= 0; 0, the default: off).
    **recorded : Any
        The subclass's constructor arguments, recorded so that gymnasium can rebuild the
        wrapper from its spec.

    Raises
    ------
    ValueError
        If ``risk_weight`` is not finite and >= 0, or ``env`` is not a stock highway-env task.
    """

    def __init__(self, env: gym.Env, *, risk_weight: float = 0.0, **recorded: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, risk_weight=risk_weight, **recorded)
        gym.Wrapper.__init__(self, env)
        self.risk_weight = as_scalar("risk_weight", risk_weight, as_nonnegative)
        self.layer: MomentumLayer = momentum_layer(env)
        """The env's one momentum layer, shared by every momentum wrapper around it."""

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the env; ``info["momentum"]`` describes the new scene.

        Parameters
        ----------
        seed : int or None
            The episode's seed (>= 0): the env's and, on their own streams, every momentum
            part's; None: not reseeded.
        options : dict or None
            Passed to the env's reset.

        Returns
        -------
        tuple
            ``(observation, info)``, with ``info["momentum"]``.
        """
        ensure_drawing_viewer(self.env)
        obs, info = self.env.reset(seed=seed, options=options)
        return obs, self._with_momentum(info)

    def step(self, action) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env; the reward less the risk term, and ``info["momentum"]``.

        Parameters
        ----------
        action : object
            The env's action.

        Returns
        -------
        tuple
            ``(observation, reward, terminated, truncated, info)``.
        """
        risk_before = self.layer.agent_risks() if self.risk_weight else None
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
        """The env's frame, with every vehicle in its kind's colour.

        Returns
        -------
        numpy.ndarray or None
            What the env's ``render`` returns (an RGB array under ``rgb_array``).
        """
        # highway-env may have opened (or a close may have dropped) the viewer since reset,
        # and may have recoloured vehicles since the last frame.
        ensure_drawing_viewer(self.env)
        self.layer.give_kinds()
        return self.env.render()

    def _with_momentum(self, info: dict) -> dict:
        info = dict(info)
        info["momentum"] = self.layer.snapshot()
        return info
