"""Speed of the combined-study env: our lane-membership road against stock highway-env search.

Run: ``python benchmarks/bench_neighbours.py``. Prints simulated seconds per wall second for
both, and their ratio, measured in the same run on the same seeds.
"""

from __future__ import annotations

import time

import gymnasium as gym

import momentum_highway  # noqa: F401


def sim_rate(fast: bool, scenario: str, duration: float, seed: int) -> float:
    env = gym.make("momentum-combined-v0", config={
        "scenario": scenario, "duration": duration, "fast_neighbours": fast})
    env.reset(seed=seed)
    t0 = time.perf_counter()
    done = False
    while not done:
        *_, term, trunc, _ = env.step(0)
        done = term or trunc
    return duration / (time.perf_counter() - t0)


def main() -> None:
    for scenario in ("A", "D"):
        stock = sim_rate(False, scenario, 200.0, 1)
        fast = sim_rate(True, scenario, 200.0, 1)
        print(f"combined {scenario}: stock {stock:6.1f} sim-s/s   fast {fast:6.1f} sim-s/s   "
              f"ratio {fast / stock:4.2f}x")


if __name__ == "__main__":
    main()
