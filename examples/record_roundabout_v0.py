"""Record a video of highway-env's ``roundabout-v0`` with all three momentum wrappers.

Every simulation frame (not only the agent's steps) is written, off-screen, under any SDL
driver; vehicles are drawn at their kind's size and colour (orange motorcycles, blue cars,
purple HGVs; the agent in green).

    python examples/record_roundabout_v0.py --video roundabout.mp4
"""

import argparse

import gymnasium as gym
import highway_env  # noqa: F401  (registers roundabout-v0)

from momentum_highway.envs.wrappers import (
    MassAssignment,
    MomentumAccessGate,
    MomentumSpeedControl,
)
from momentum_highway.video import RecordFrames

parser = argparse.ArgumentParser()
parser.add_argument("--video", default="roundabout.mp4", help=".mp4 or .gif")
parser.add_argument("--duration", type=float, default=6.0, help="simulated seconds")
args = parser.parse_args()

env = gym.make("roundabout-v0", render_mode="rgb_array",
               config={"duration": args.duration, "vehicles_count": 8})
env = MomentumSpeedControl(MomentumAccessGate(MassAssignment(env)), ego="cap")
env = RecordFrames(env, args.video)
obs, info = env.reset(seed=0)
done = False
while not done:
    obs, reward, terminated, truncated, info = env.step(1)
    done = terminated or truncated
path = env.close()
print(f"video: {path} ({env.writer.n_frames} frames), refused: {info['momentum']['refused']}")
