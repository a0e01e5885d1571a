"""What the momentum wrappers add per step to a stock highway-env task.

``python -m benchmarks.bench_wrappers`` times stock ``highway-fast-v0`` and ``highway-v0``
against the same tasks wrapped in ``MassAssignment`` + ``MomentumSpeedControl`` (safety
measures in ``info`` every frame, as a training pays them), in one process. The two envs run
side by side, step by step: each episode resets both with the same seed, then steps them in
turn (which goes first alternates), so a change in the machine's load hits both alike. Each
episode is replayed ``replays`` times; a seeded episode does the same work every time, so the
fastest of its replays is each step's time without the interruptions of other processes on a
shared machine (timeit's minimum). The figure is the ratio of the medians over all steps of
those per-step minima (``overhead``: wall time; ``cpu_overhead``: the process's CPU time, which
other processes' turns on the cores do not inflate); ``raw_overhead`` is the wall-time ratio
over every replay's times.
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


def _timed_step(env: gym.Env) -> tuple[tuple[float, float], bool]:
    """(wall, CPU) seconds of one IDLE step, and whether the episode ended."""
    t0, c0 = time.perf_counter(), time.thread_time()
    _, _, terminated, truncated, _ = env.step(1)
    return (time.perf_counter() - t0, time.thread_time() - c0), bool(terminated or truncated)


def _side_by_side(envs: dict[bool, gym.Env], seed: int, steps: int, turn: int = 0
                  ) -> dict[bool, list[tuple[float, float]]]:
    """One episode of each env (the same seed), stepped in turn: each env's step times."""
    times: dict[bool, list[tuple[float, float]]] = {w: [] for w in envs}
    running = list(envs)
    for env in envs.values():
        env.reset(seed=seed)
    for k in range(steps):
        for wrapped in (running if (turn + k) % 2 == 0 else running[::-1]):
            dt, ended = _timed_step(envs[wrapped])
            times[wrapped].append(dt)
            if ended:
                running = [w for w in running if w != wrapped]
        if not running:
            break
    return times


def wrapper_overhead(task: str, episodes: int = 6, steps: int = 20, replays: int = 3) -> dict:
    """Median step time of ``task`` stock and wrapped, and the relative overhead."""
    envs = {w: _make(task, w) for w in (False, True)}
    _side_by_side(envs, 0, 2)  # warm-up: imports, first reset, caches
    best: dict[bool, dict[tuple[int, int], tuple[float, float]]] = {False: {}, True: {}}
    raw: dict[bool, list[float]] = {False: [], True: []}
    for r in range(replays):
        for k in range(episodes):
            for wrapped, times in _side_by_side(envs, k, steps, turn=k + r).items():
                raw[wrapped] += [wall for wall, _ in times]
                for step, (wall, cpu) in enumerate(times):
                    old = best[wrapped].get((k, step), (wall, cpu))
                    best[wrapped][k, step] = (min(wall, old[0]), min(cpu, old[1]))
    for env in envs.values():
        env.close()

    def median(wrapped: bool, clock: int) -> float:
        return statistics.median(t[clock] for t in best[wrapped].values())

    stock, wrapped = median(False, 0), median(True, 0)
    return {"task": task, "stock_ms": 1e3 * stock, "wrapped_ms": 1e3 * wrapped,
            "overhead": wrapped / stock - 1.0,
            "stock_cpu_ms": 1e3 * median(False, 1), "wrapped_cpu_ms": 1e3 * median(True, 1),
            "cpu_overhead": median(True, 1) / median(False, 1) - 1.0,
            "raw_overhead": statistics.median(raw[True]) / statistics.median(raw[False]) - 1.0,
            "steps": len(best[False]), "wrapped_steps": len(best[True]), "replays": replays}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_wrappers",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--replays", type=int, default=3,
                        help="times each episode is run (each step's fastest is kept)")
    parser.add_argument("--repeats", type=int, default=1,
                        help="run the whole comparison this many times (median of the overheads)")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    parser.add_argument("--json", default=None, help="also write the results to this file")
    args = parser.parse_args(argv)
    rows = []
    for task in args.tasks:
        runs = [wrapper_overhead(task, args.episodes, args.steps, args.replays)
                for _ in range(args.repeats)]
        for r in runs:
            print(f"{r['task']}: stock {r['stock_ms']:.1f} ms/step, wrapped "
                  f"{r['wrapped_ms']:.1f} ms/step: +{100 * r['overhead']:.1f} % "
                  f"(CPU +{100 * r['cpu_overhead']:.1f} %; fastest of {r['replays']} replays "
                  f"of {r['steps']} and {r['wrapped_steps']} steps; every replay: "
                  f"+{100 * r['raw_overhead']:.1f} %)", flush=True)
        if len(runs) > 1:
            print(f"{task}: median overhead of {len(runs)} repeats "
                  f"+{100 * statistics.median(r['overhead'] for r in runs):.1f} %", flush=True)
        rows += runs
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
