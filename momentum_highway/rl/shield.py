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
    """The meta-action (``"FASTER"``, ``"IDLE"``, ...) the shield lets through."""
    if speed > v_star + tolerance:
        return "SLOWER"
    if action == "FASTER" and speed >= v_star:
        return "IDLE"
    return action


def shield_acceleration(acceleration: float, speed: float, v_star: float, period: float,
                        accel_range: tuple[float, float]) -> float:
    """``acceleration`` (m/s^2) clipped so that ``speed + a * period`` <= ``v_star``, kept
    within ``accel_range`` (its lower end is the hardest brake the action can command)."""
    bound = max((v_star - speed) / period, accel_range[0])
    return float(min(acceleration, bound))


def ego_cap(vehicle) -> float:
    """The ego's cap (m/s): min(``v*``, v_max); inf before its first control tick."""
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
        self.interventions = 0
        obs, info = self.env.reset(**kwargs)
        return obs, dict(info, shield=False)

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, reward, terminated, truncated, dict(info, shield=self._changed)

    def action(self, action: Any) -> Any:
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
