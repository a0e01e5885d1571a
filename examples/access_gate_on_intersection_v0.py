"""The ergodic access gate where highway-env's ``intersection-v0`` spawns its vehicles.

Each vehicle the task creates (at reset and during the episode) is classified by its maximum
momentum and admitted with its class's logistic probability; a refused one is never created.

    python examples/access_gate_on_intersection_v0.py
"""

import gymnasium as gym
import highway_env  # noqa: F401  (registers intersection-v0)

from momentum_highway.envs.wrappers import MassAssignment, MomentumAccessGate
from momentum_highway.scenarios import COMBINED_ACCESS

env = gym.make("intersection-v0", config={"spawn_probability": 1.0, "duration": 13})
env = MomentumAccessGate(MassAssignment(env), access=COMBINED_ACCESS)
obs, info = env.reset(seed=0)
done = False
while not done:
    obs, reward, terminated, truncated, info = env.step(1)
    done = terminated or truncated
m = info["momentum"]
print(f"after {m['time']:.0f} s, pi = {m['pi']:+.2f}")
for name in m["requested"]:
    print(f"class {name:3s}: requested {m['requested'][name]:2d}, admitted "
          f"{m['admitted'][name]:2d}, refused {m['refused'][name]:2d}")
