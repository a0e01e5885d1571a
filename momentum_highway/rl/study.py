"""The learning-agents study (issue 17, item 4): the IDM ego against DQN with the stock reward,
DQN with the shield and DQN with the risk reward, on highway-fast-v0 with the combined fleet.

``python -m momentum_highway.rl.study --out OUT [--seeds 3 --timesteps 20000 --episodes
100]`` (the full size; the defaults are the reduced size run for the docs). Every model is
evaluated on the same episode seeds as the IDM ego (``eval_seed``), so the differences to it
are paired per episode. Each training and evaluation resumes in its folder.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from momentum_highway.experiments.runner import load_records, write_json_atomic
from momentum_highway.rl.envs import EnvOptions
from momentum_highway.rl.evaluate import (
    evaluate,
    paired_differences,
    plot_arms,
    summarise_episodes,
)
from momentum_highway.rl.policies import PolicySpec

__all__ = ["ARMS", "run_study"]

#: Arm name -> the env options it trains and is judged in (None: the IDM ego, not trained).
ARMS: dict[str, dict[str, Any] | None] = {
    "idm": None,
    "dqn": {},
    "dqn_shield": {"ego_mode": "cap", "shield": True},
    "dqn_risk": {"risk_weight": 0.1},
}


def run_study(out: str | Path, *, seeds: int = 1, timesteps: int = 2000, episodes: int = 30,
              eval_seed: int = 0, env_id: str = "highway-fast-v0") -> dict[str, Any]:
    from momentum_highway.rl.train import train

    out = Path(out)
    t0 = time.perf_counter()
    runs: dict[str, list] = {}
    evaluate(out / "idm", EnvOptions(env_id=env_id), PolicySpec("idm"), episodes=episodes,
             seed=eval_seed, jobs=1)
    runs["idm"] = [r for r in load_records(out / "idm") if r.get("status") == "ok"]
    per_seed: dict[str, list] = {}
    for seed in range(seeds):
        for arm, extra in ARMS.items():
            if extra is None:
                continue
            folder = out / arm / f"seed_{seed}"
            train(folder, EnvOptions(env_id=env_id, **extra), algo="dqn", timesteps=timesteps,
                  seed=seed, eval_episodes=episodes, eval_seed=eval_seed)
            ok = [r for r in load_records(folder / "evaluation") if r.get("status") == "ok"]
            runs.setdefault(arm, []).extend(ok)
            per_seed.setdefault(arm, []).append(summarise_episodes(ok))
    summaries = {arm: summarise_episodes(r) for arm, r in runs.items()}
    paired = {arm: paired_differences(runs["idm"], r) for arm, r in runs.items() if arm != "idm"}
    figure = plot_arms(summaries, out / "study.png")
    doc = {"size": {"seeds": seeds, "timesteps": timesteps, "episodes": episodes},
           "env": env_id, "arms": {a: ARMS[a] for a in runs}, "summaries": summaries,
           "per_seed": per_seed, "paired_vs_idm": paired, "figures": [figure.name],
           "wall_time_s": time.perf_counter() - t0}
    write_json_atomic(doc, out / "study.json")
    return doc


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m momentum_highway.rl.study")
    parser.add_argument("--out", required=True)
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--timesteps", type=int, default=2000)
    parser.add_argument("--episodes", type=int, default=30)
    args = parser.parse_args(argv)
    doc = run_study(args.out, seeds=args.seeds, timesteps=args.timesteps,
                    episodes=args.episodes)
    print(f"study done in {doc['wall_time_s']:.0f} s: {Path(args.out) / 'study.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
