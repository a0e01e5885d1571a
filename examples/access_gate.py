"""Watch the ergodic access gate shape the flow onto the protected road (access study, C).

    python examples/access_gate.py --duration 600
"""

import argparse

import gymnasium as gym
import numpy as np

import momentum_highway  # noqa: F401

parser = argparse.ArgumentParser()
parser.add_argument("--scenario", default="C", choices=["A", "B", "C"])
parser.add_argument("--duration", type=float, default=600.0)
args = parser.parse_args()

env = gym.make("momentum-access-v0", config={"scenario": args.scenario,
                                             "duration": args.duration})
env.reset(seed=0)
done = False
while not done:
    *_, terminated, truncated, info = env.step(0)
    done = terminated or truncated
h = env.unwrapped.history_arrays()
after = h["t"] >= 100.0  # the paper's warm-up
requested, admitted = h["requests"][after].sum(0), h["admitted"][after].sum(0)
print(f"admitted flow {60 * admitted.sum() / after.sum():.2f} veh/min (r = 9), "
      f"mean error {np.mean(h['e'][after]):+.2f} veh/min")
for name, req, adm in zip(["I", "II", "III"], requested, admitted, strict=True):
    print(f"class {name}: admitted {adm}/{req} = {adm / max(req, 1):.0%}")
