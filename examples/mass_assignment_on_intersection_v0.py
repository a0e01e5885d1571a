"""Give every vehicle of highway-env's ``intersection-v0`` a kind, also those spawned later.

``intersection-v0`` creates vehicles during the episode; ``MassAssignment`` draws a kind for
each (its own generator, seeded from reset's seed) the moment it appears.

    python examples/mass_assignment_on_intersection_v0.py
"""

import gymnasium as gym
import highway_env  # noqa: F401  (registers intersection-v0)

from momentum_highway.envs.wrappers import MassAssignment

env = MassAssignment(gym.make("intersection-v0", config={"spawn_probability": 0.9}),
                     ego_kind="car")
obs, info = env.reset(seed=1)
vehicles = info["momentum"]["vehicles"]  # a VehicleTable: one row per vehicle
seen = {int(i) for i in vehicles["id"]}
print(f"at reset: {len(seen)} vehicles, kinds {sorted(set(vehicles['kind']))}")
for _ in range(8):
    obs, reward, terminated, truncated, info = env.step(1)
    m, vehicles = info["momentum"], info["momentum"]["vehicles"]
    for vid, kind, mass in zip(vehicles["id"], vehicles["kind"], vehicles["mass"], strict=True):
        if int(vid) not in seen:
            seen.add(int(vid))
            print(f"t={m['time']:4.1f} s  new vehicle {int(vid):2d}: {kind:10s} {mass:7.0f} kg")
    if terminated or truncated:
        break
