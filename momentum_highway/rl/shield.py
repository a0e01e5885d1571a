"""The speed advice as a shield: the ego's own action cannot take it above its ``v*``.

``MomentumSpeedControl(ego="cap")`` already caps the ego's speed in the vehicle model, at
every frame: its target speed is lowered to its cap and its acceleration bounded so that no
action takes it past the cap within a frame (``SpeedPolicy.actuate``). [`SpeedShield`][momentum_highway.rl.shield.SpeedShield]
adds the cap to the *actions*, so the agent sees which actions were changed
(``info["shield"]``) and a learner is never credited for an action it could not take. With
``v*`` the ego's cap, min(its ``v*``, its v_max), and ``tolerance`` (m/s, default 0.5):

* ``DiscreteMetaAction`` (highway-env's default): at or above ``v*`` (speed >= ``v*``), FASTER becomes
  IDLE; above ``v*`` + tolerance, every action becomes SLOWER (a lane change is refused while the
  ego is too fast, it brakes first). Below ``v*`` nothing changes.
* ``ContinuousAction`` with throttle: the acceleration is clipped so that, held for the
  policy period T = 1 / policy_frequency, it does not take the speed above ``v*``:
  a <= (``v*`` - v) / T, within the action's acceleration range (above ``v*`` this is a brake).
  Steering is untouched.

[`shield_meta_action`][momentum_highway.rl.shield.shield_meta_action] and [`shield_acceleration`][momentum_highway.rl.shield.shield_acceleration] are the rules on their own, for
hand-made states. The guarantee the tests check, frame by frame on random-policy episodes
whatever IDM constants the process holds: the ego never speeds up past the ``v*`` in force
(after a frame its speed is at most max(``v*``, its speed before - b dt), b its comfortable
braking). ``v*`` itself may drop at a control tick below the speed the ego has; the ego then
brakes at least at b, and from the next policy step on the shield turns every action into
SLOWER while it is more than ``tolerance`` above ``v*``. How far above ``v*`` a step can end depends
on the drop and on b: measured, not guaranteed (docs/guide/learning-agents.md).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from highway_env.envs.common.action import ContinuousAction, DiscreteAction, DiscreteMetaAction

from momentum_highway._validation import as_nonnegative, as_scalar
from momentum_highway.envs.wrappers.layer import momentum_layer

__all__ = ["SpeedShield", "ego_cap", "shield_acceleration", "shield_meta_action"]


def shield_meta_action(action: str, speed: float, v_star: float, tolerance: float) -> str:
    """The meta-action (``"FASTER"``, ``"IDLE"``, ...) the shield lets through.

    Parameters
    ----------
    action : str
        The agent's meta-action, a name of ``DiscreteMetaAction.actions``.
    speed : float
        The ego's speed, m/s.
    v_star : float
        The ego's cap, m/s ([`ego_cap`][momentum_highway.rl.shield.ego_cap]).
    tolerance : float
        The margin above ``v_star`` before every action becomes SLOWER, m/s.

    Returns
    -------
    str
        ``"SLOWER"`` above ``v_star + tolerance``; ``"IDLE"`` for FASTER at or above
        ``v_star``; else ``action``.

    Examples
    --------
    >>> shield_meta_action("FASTER", 25.0, 25.0, 0.5)
    'IDLE'
    >>> shield_meta_action("LANE_LEFT", 26.0, 25.0, 0.5)
    'SLOWER'
    """
    if speed > v_star + tolerance:
        return "SLOWER"
    if action == "FASTER" and speed >= v_star:
        return "IDLE"
    return action


def shield_acceleration(acceleration: float, speed: float, v_star: float, period: float,
                        accel_range: tuple[float, float]) -> float:
    """``acceleration`` clipped so that ``speed + a * period`` <= ``v_star``.

    The bound is never below ``accel_range[0]``, the hardest brake the action can command, so
    above ``v_star`` the result brakes at most that hard.

    Parameters
    ----------
    acceleration : float
        The agent's acceleration, m/s^2.
    speed : float
        The ego's speed, m/s.
    v_star : float
        The ego's cap, m/s ([`ego_cap`][momentum_highway.rl.shield.ego_cap]).
    period : float
        The policy period T, s (> 0).
    accel_range : tuple of float
        ``(low, high)``, the action's acceleration range, m/s^2.

    Returns
    -------
    float
        ``min(acceleration, max((v_star - speed) / period, accel_range[0]))``, m/s^2.

    Examples
    --------
    >>> shield_acceleration(5.0, 20.0, 21.0, 1.0, (-5.0, 5.0))
    1.0
    """
    bound = max((v_star - speed) / period, accel_range[0])
    return float(min(acceleration, bound))


def ego_cap(vehicle) -> float:
    """The ego's cap (m/s): min(``v*``, v_max); inf before its first control tick.

    Parameters
    ----------
    vehicle : highway_env.vehicle.kinematics.Vehicle
        The ego; its ``reference_speed`` (``v*``, m/s; None or NaN: none yet) and ``v_max``
        (default inf) are read.

    Returns
    -------
    float
        The cap, m/s.
    """
    ref = getattr(vehicle, "reference_speed", None)
    if ref is None or np.isnan(ref):
        return float("inf")
    return float(min(ref, getattr(vehicle, "v_max", np.inf)))


class SpeedShield(gym.ActionWrapper):
    """Applies [`shield_meta_action`][momentum_highway.rl.shield.shield_meta_action] / [`shield_acceleration`][momentum_highway.rl.shield.shield_acceleration] to the ego's actions.

    Needs ``MomentumSpeedControl(..., ego="cap")`` inside (a ValueError otherwise) and a
    single-agent task with a ``DiscreteMetaAction`` or a ``ContinuousAction`` with throttle.
    ``info["shield"]`` (bool): whether the step's action was changed; ``interventions``
    counts them since reset.

    Parameters
    ----------
    env : gymnasium.Env
        A stock highway-env task wrapped in ``MomentumSpeedControl(..., ego="cap")``.
    tolerance : float, default 0.5
        The margin above ``v*`` before every meta-action becomes SLOWER, m/s (>= 0).

    Raises
    ------
    ValueError
        For a negative or non-finite tolerance, an env without the speed control in cap mode
        (or one of our own ``momentum-*-v0`` envs), or an action type the shield does not
        handle (a ``ContinuousAction`` without throttle, ``DiscreteAction``, multi-agent).
    """

    def __init__(self, env: gym.Env, tolerance: float = 0.5) -> None:
        super().__init__(env)
        self.tolerance = float(as_scalar("tolerance", tolerance, as_nonnegative))
        speed = momentum_layer(env).speed
        if speed is None or speed.ego != "cap":
            raise ValueError("SpeedShield needs the ego in cap mode: wrap the env in "
                             "MomentumSpeedControl(..., ego='cap') first (--ego-mode cap)")
        action_type = env.unwrapped.action_type
        if isinstance(action_type, DiscreteAction) or not isinstance(
                action_type, (DiscreteMetaAction, ContinuousAction)):
            raise ValueError(f"SpeedShield handles DiscreteMetaAction and ContinuousAction "
                             f"(single agent); {type(action_type).__name__} is not one")
        if isinstance(action_type, ContinuousAction) and not action_type.longitudinal:
            raise ValueError("SpeedShield needs a ContinuousAction with throttle "
                             "(longitudinal=True): steering alone cannot exceed v*")
        self.interventions = 0
        self._changed = False

    def reset(self, **kwargs):
        """Reset the env and the intervention count; ``info["shield"]`` is False.

        Parameters
        ----------
        **kwargs
            Passed on to the env's ``reset`` (``seed``, ``options``).

        Returns
        -------
        tuple
            ``(observation, info)``.
        """
        self.interventions = 0
        obs, info = self.env.reset(**kwargs)
        return obs, dict(info, shield=False)

    def step(self, action):
        """Step the env with the shielded action; ``info["shield"]``: whether it changed.

        Parameters
        ----------
        action : int or array_like
            The agent's action (see [`action`][momentum_highway.rl.shield.SpeedShield.action]).

        Returns
        -------
        tuple
            ``(observation, reward, terminated, truncated, info)``.
        """
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, reward, terminated, truncated, dict(info, shield=self._changed)

    def action(self, action: Any) -> Any:
        """The agent's action as the shield lets it through.

        Parameters
        ----------
        action : int or array_like
            A ``DiscreteMetaAction`` index, or a ``ContinuousAction`` array (throttle first,
            in [-1, 1]).

        Returns
        -------
        int or numpy.ndarray
            The same kind of action, changed where the rules above say so.
        """
        base = self.env.unwrapped
        ego = base.vehicle
        v_star = ego_cap(ego)
        action_type = base.action_type
        if isinstance(action_type, DiscreteMetaAction):
            name = action_type.actions[int(action)]
            allowed = shield_meta_action(name, float(ego.speed), v_star, self.tolerance)
            out = action_type.actions_indexes.get(allowed, action_type.actions_indexes["IDLE"])
            changed = out != int(action)
            shielded: Any = type(action)(out) if isinstance(action, (int, np.integer)) else out
        else:
            arr = np.array(action, dtype=np.float32, copy=True).reshape(-1)
            low, high = action_type.acceleration_range
            u = float(np.clip(arr[0], -1.0, 1.0))
            accel = low + (u + 1.0) * (high - low) / 2.0
            period = 1.0 / base.config["policy_frequency"]
            bounded = shield_acceleration(accel, float(ego.speed), v_star, period, (low, high))
            changed = bounded < accel
            if changed:
                arr[0] = 2.0 * (bounded - low) / (high - low) - 1.0
            shielded = arr.reshape(np.shape(action))
        self._changed = bool(changed)
        self.interventions += int(changed)
        return shielded
