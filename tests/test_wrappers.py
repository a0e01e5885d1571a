"""Momentum speed control plugged into a stock highway-env task."""

import gymnasium as gym
import highway_env  # noqa: F401
import numpy as np

from momentum_highway.envs.wrappers import MomentumSpeedControl


def test_wrapper_on_highway_v0_caps_target_speeds():
    env = MomentumSpeedControl(gym.make("highway-v0", config={"vehicles_count": 15,
                                                               "duration": 5}))
    env.reset(seed=3)
    base = env.unwrapped
    assert all(v.mass > 0 for v in base.road.vehicles)
    for _ in range(4):
        _, _, terminated, truncated, info = env.step(1)
        if terminated or truncated:
            break
    assert {"dv_self", "dv_other", "reference_speed", "mass"} <= set(info)
    others = [v for v in base.road.vehicles if v is not base.vehicle]
    # Non-agent vehicles follow v*; the agent keeps the target speed of its own actions.
    for v in others:
        assert np.isclose(v.target_speed, v.reference_speed)
    speeds = [v.reference_speed for v in others]
    assert min(speeds) < max(speeds)  # the controller differentiates by mass and traffic
