"""Plug momentum-based speed control into highway-env's stock ``highway-v0`` task.

Every vehicle gets a kind (mass, maximum speed, size) from the combined study's fleet; every
second of simulated time 80 % of the other vehicles hold their IDM target speed at v*, and
``info["momentum"]`` reports every vehicle's delta-v exposure and running risk.

    python examples/speed_control_on_highway_v0.py
"""

import gymnasium as gym
import highway_env  # noqa: F401  (registers highway-v0)
import numpy as np

from momentum_highway.envs.wrappers import MassAssignment, MomentumSpeedControl
from momentum_highway.units import to_kmh

env = gym.make("highway-v0", config={"duration": 10, "vehicles_count": 30})
env = MomentumSpeedControl(MassAssignment(env, seed=0), compliance=0.8)
obs, info = env.reset(seed=0)
done = False
while not done:
    obs, reward, terminated, truncated, info = env.step(1)  # IDLE
    done = terminated or truncated
m = info["momentum"]["vehicles"]  # a VehicleTable: column name -> one value per vehicle
kinds = list(m["kind"])
print(f"{len(m)} vehicles: " + ", ".join(f"{k} x{kinds.count(k)}" for k in sorted(set(kinds))))
print(f"{m['compliant'].sum()} compliant vehicles; v* from "
      f"{to_kmh(np.nanmin(m['reference_speed'])):.1f} to "
      f"{to_kmh(np.nanmax(m['reference_speed'])):.1f} km/h")
agent = info["momentum"]["agents"].row(0)  # the controlled vehicle
print(f"agent ({agent['kind']}, {agent['mass']:.0f} kg): v {to_kmh(agent['speed']):.1f} km/h, "
      f"advised v* {to_kmh(agent['reference_speed']):.1f} km/h, "
      f"risk {agent['risk_self'] + agent['risk_other']:.2f} m/s*s, crashed={info['crashed']}")
