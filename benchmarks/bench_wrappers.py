"""What the momentum wrappers add per step to a stock highway-env task.

``python -m benchmarks.bench_wrappers`` times stock ``highway-fast-v0`` and ``highway-v0``
against the same tasks wrapped in ``MassAssignment`` + ``MomentumSpeedControl`` (safety
measures in ``info`` every frame, as a training pays them), in one process, stock and wrapped
episodes interleaved so that a change in the machine's load hits both. The figure is the
ratio of the medians of the per-step times.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import gymnasium as gym

import momentum_highway  # noqa: F401  (registers the envs)
from momentum_highway.envs.wrappers import MassAssignment, MomentumSpeedControl

TASKS = ("highway-fast-v0", "highway-v0")


def _make(task: str, wrapped: bool) -> gym.Env:
    env = gym.make(task)
    if wrapped:
        env = MomentumSpeedControl(MassAssignment(env, seed=0), seed=0)
    return env


def _step_times(env: gym.Env, seed: int, steps: int) -> list[float]:
    """Wall seconds of each step of one episode (IDLE actions, the same seed)."""
    env.reset(seed=seed)
    out = []
    for _ in range(steps):
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(1)
        out.append(time.perf_counter() - t0)
        if terminated or truncated:
            break
    return out


def wrapper_overhead(task: str, episodes: int = 6, steps: int = 20) -> dict:
    """Median step time of ``task`` stock and wrapped, and the relative overhead."""
    envs = {w: _make(task, w) for w in (False, True)}
    for env in envs.values():  # warm-up: imports, first reset, caches
        _step_times(env, 0, 2)
    times: dict[bool, list[float]] = {False: [], True: []}
    for k in range(episodes):
        for wrapped in ((False, True) if k % 2 == 0 else (True, False)):
            times[wrapped] += _step_times(envs[wrapped], k, steps)
    for env in envs.values():
        env.close()
    stock, wrapped = statistics.median(times[False]), statistics.median(times[True])
    return {"task": task, "stock_ms": 1e3 * stock, "wrapped_ms": 1e3 * wrapped,
            "overhead": wrapped / stock - 1.0, "steps": len(times[False])}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_wrappers",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--json", default=None, help="also write the results to this file")
    args = parser.parse_args(argv)
    rows = [wrapper_overhead(t, args.episodes, args.steps) for t in TASKS]
    for r in rows:
        print(f"{r['task']}: stock {r['stock_ms']:.1f} ms/step, wrapped {r['wrapped_ms']:.1f} "
              f"ms/step: +{100 * r['overhead']:.1f} % ({r['steps']} steps each)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
