"""Run one overtake scene of the speed-control case study and save a video and its numbers.

    python examples/overtake_scene.py --leader motorcycle --follower hgv --video hgv.mp4
"""

import argparse

import gymnasium as gym

import momentum_highway  # noqa: F401  (registers the envs)
from momentum_highway.units import to_kmh
from momentum_highway.video import RecordFrames

parser = argparse.ArgumentParser()
parser.add_argument("--leader", default="hgv")
parser.add_argument("--follower", default="car")
parser.add_argument("--duration", type=float, default=60.0)
parser.add_argument("--video", default="overtake.mp4")
args = parser.parse_args()

env = gym.make("momentum-overtake-v0", render_mode="rgb_array", config={
    "leader": args.leader, "follower": args.follower, "duration": args.duration})
env = RecordFrames(env, args.video)
obs, info = env.reset(seed=0)
done = False
while not done:
    obs, reward, terminated, truncated, info = env.step(0)  # no agent: the action is ignored
    done = terminated or truncated
    if int(info["time"]) % 5 == 0:
        print(f"t={info['time']:5.1f} s  v={to_kmh(info['speed']):6.1f} km/h  "
              f"v*={to_kmh(info['reference_speed']):6.1f} km/h  "
              f"dv_self={to_kmh(info['dv_self']):5.1f}  dv_other={to_kmh(info['dv_other']):5.1f}")
print("video:", env.close())
