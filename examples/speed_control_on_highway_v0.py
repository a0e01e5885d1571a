"""Plug momentum-based speed control into highway-env's stock ``highway-v0`` task.

Every vehicle gets a mass from the combined study's fleet; every second the other vehicles'
IDM target speeds become v*, and ``info`` reports the agent's delta-v exposure.

    python examples/speed_control_on_highway_v0.py
"""

import gymnasium as gym
import highway_env  # noqa: F401

from momentum_highway.envs.wrappers import MomentumSpeedControl
from momentum_highway.units import to_kmh

env = MomentumSpeedControl(gym.make("highway-v0", config={"duration": 20}))
obs, info = env.reset(seed=0)
risk = 0.0
done = False
while not done:
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    risk += info["risk_self"] + info["risk_other"]
    done = terminated or truncated
print(f"agent mass {info['mass']:.0f} kg, last v* {to_kmh(info['reference_speed']):.1f} km/h, "
      f"accumulated exceedance {risk:.2f} m/s*s, crashed={info['crashed']}")
