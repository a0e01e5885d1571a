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

ARMS: dict[str, dict[str, Any] | None] = {
    "idm": None,
    "dqn": {},
    "dqn_shield": {"ego_mode": "cap", "shield": True},
    "dqn_risk": {"risk_weight": 0.1},
}
"""Arm name -> the env options it trains and is judged in (None: the IDM ego, not trained)."""


def _study_task(out: Path, arm: str, seed: int, timesteps: int, episodes: int,
                eval_seed: int, env_id: str, config: dict[str, Any], progress: bool) -> str:
    """One unit of the study: the IDM ego's evaluation, or one arm's training seed trained
    and evaluated (each resumes in its own folder)."""
    extra = ARMS[arm]
    if extra is None:
        evaluate(out / arm, EnvOptions(env_id=env_id, config=config), PolicySpec("idm"),
                 episodes=episodes,
                 seed=eval_seed, jobs=1, progress=progress)
        return arm
    from momentum_highway.rl.train import train

    train(out / arm / f"seed_{seed}", EnvOptions(env_id=env_id, config=config, **extra),
          algo="dqn",
          timesteps=timesteps, seed=seed, eval_episodes=episodes, eval_seed=eval_seed,
          progress=progress)
    return f"{arm} seed {seed}"


def run_study(out: str | Path, *, seeds: int = 1, timesteps: int = 2000, episodes: int = 30,
              eval_seed: int = 0, env_id: str = "highway-fast-v0",
              config: dict[str, Any] | None = None, jobs: int = 1) -> dict[str, Any]:
    """Run (or resume) the study in ``out``.

    The IDM ego is evaluated once; every trained arm of [`ARMS`][momentum_highway.rl.study.ARMS]
    is trained (DQN) with seeds ``0 .. seeds - 1`` and each model evaluated on the IDM ego's
    episode seeds. Seed 0 of every arm runs first, so a study stopped early has every arm.

    Parameters
    ----------
    out : str or pathlib.Path
        The study's folder: ``idm/``, ``<arm>/seed_<k>/`` and ``study.json``, ``study.png``.
    seeds : int, default 1
        Training seeds per trained arm (>= 1).
    timesteps : int, default 2000
        Training steps per model (>= 1).
    episodes : int, default 30
        Evaluation episodes per model (>= 1).
    eval_seed : int, default 0
        The root seed of every evaluation.
    env_id : str, default "highway-fast-v0"
        The task.
    config : dict, optional
        The task's config overrides, for every arm.
    jobs : int, default 1
        Trainings at a time (>= 1), each in its own process; every training and evaluation is
        seeded on its own, so the numbers do not depend on it.

    Returns
    -------
    dict
        What ``study.json`` holds: ``size``, ``env``, ``config``, ``arms``, ``summaries``
        (per arm, episodes pooled over its models), ``per_seed``, ``paired_vs_idm``
        ([`paired_differences`][momentum_highway.rl.evaluate.paired_differences] against the
        IDM ego), ``figures``, ``wall_time_s`` and ``jobs``.

    Raises
    ------
    ValueError
        For a count that is not an integer >= 1, or anything the trainings and evaluations
        refuse.
    """
    for name, value in (("--seeds", seeds), ("--timesteps", timesteps),
                        ("--episodes", episodes), ("--jobs", jobs)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1 (got {value!r})")
    from tqdm.auto import tqdm

    out = Path(out)
    t0 = time.perf_counter()
    # Seed 0 of every arm first, so a study stopped early has every arm.
    units = [("idm", 0)] + [(arm, seed) for seed in range(seeds)
                            for arm, extra in ARMS.items() if extra is not None]
    args = [(out, arm, seed, timesteps, episodes, eval_seed, env_id, dict(config or {}))
            for arm, seed in units]
    with tqdm(total=len(units), desc="study", unit="model") as bar:
        if jobs == 1:
            for a in args:
                bar.set_postfix_str(_study_task(*a, True))
                bar.update()
        else:
            import concurrent.futures
            import multiprocessing
            import os

            from momentum_highway.workers import bind_to_parent, stop_pool

            # spawn: torch and SB3 are not fork-safe; bound to this process, so a killed study
            # leaves no training running on into its folders.
            pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=min(jobs, len(units)), mp_context=multiprocessing.get_context("spawn"),
                initializer=bind_to_parent, initargs=(os.getpid(),))
            try:
                for done in concurrent.futures.as_completed(
                        [pool.submit(_study_task, *a, False) for a in args]):
                    bar.set_postfix_str(done.result())
                    bar.update()
            except BaseException:
                stop_pool(pool)
                raise
            pool.shutdown()
    models = finished_models(out)
    runs = {arm: [r for episodes in by_model.values() for r in episodes]
            for arm, by_model in models.items()}
    per_seed = {arm: [summarise_episodes(models.get(arm, {}).get(f"seed_{seed}", []))
                      for seed in range(seeds)]
                for arm, extra in ARMS.items() if extra is not None}
    summaries = {arm: summarise_episodes(r) for arm, r in runs.items()}
    paired = {arm: paired_differences(runs["idm"], r) for arm, r in runs.items() if arm != "idm"}
    figure = plot_arms(summaries, out / "study.png", per_model=per_seed)
    doc = {"size": {"seeds": seeds, "timesteps": timesteps, "episodes": episodes},
           "env": env_id, "config": dict(config or {}), "arms": {a: ARMS.get(a) for a in runs}, "summaries": summaries,
           "per_seed": per_seed, "paired_vs_idm": paired, "figures": [figure.name],
           "wall_time_s": time.perf_counter() - t0, "jobs": jobs}
    write_json_atomic(doc, out / "study.json")
    return doc


def _cell(entry: dict[str, Any] | None, scale: float = 1.0, digits: str = ".3g") -> str:
    if not entry or entry.get("value") is None:
        return "n/a"
    value, ci = entry["value"] * scale, entry.get("ci95")
    text = format(value, digits)
    return text + (f" [{ci[0] * scale:{digits}}, {ci[1] * scale:{digits}}]" if ci else "")


def finished_models(out: str | Path) -> dict[str, dict[str, list]]:
    """Arm -> model (``idm``, or its ``seed_<k>`` folder) -> its successful episodes, for
    every evaluation finished so far in ``out``."""
    out = Path(out)
    models: dict[str, dict[str, list]] = {}
    if (out / "idm" / "summary.json").is_file():
        models["idm"] = {"idm": [r for r in load_records(out / "idm")
                                 if r.get("status") == "ok"]}
    # The study's arms, then any other arm folder (a model judged with other options, say).
    others = sorted(p.name for p in out.iterdir() if p.is_dir() and p.name not in ARMS)
    for arm in [*ARMS, *others]:
        for folder in sorted((out / arm).glob("seed_*/evaluation")):
            if (folder / "summary.json").is_file():
                models.setdefault(arm, {})[folder.parent.name] = [
                    r for r in load_records(folder) if r.get("status") == "ok"]
    return models


def finished_arms(out: str | Path) -> dict[str, list]:
    """The successful episodes of every arm finished so far in ``out`` (all seeds pooled)."""
    return {arm: [r for runs in by_model.values() for r in runs]
            for arm, by_model in finished_models(out).items()}


def markdown_table(out: str | Path) -> str:
    """The docs tables of the arms finished in ``out``: per arm, value [95 % interval] of
    each measure over the pooled episodes and the paired difference to the IDM ego; then per
    model (training seed), the same measures without intervals."""
    models = finished_models(out)
    runs = {arm: [r for episodes in by_model.values() for r in episodes]
            for arm, by_model in models.items()}
    rows = ["| arm | models x episodes | ego collisions / episode | per 100 km | injury "
            "exposure self (s/h) | others (s/h) | mean speed (km/h) | return / episode | "
            "paired return - IDM |", "|---|---|---|---|---|---|---|---|---|"]
    for arm, episodes in runs.items():
        s = summarise_episodes(episodes)
        n_models = len(models[arm])
        paired = ("" if arm == "idm" or "idm" not in runs else
                  _cell({"value": (d := paired_differences(runs["idm"], episodes)["return"])[
                      "mean_difference"], "ci95": d["ci95"]}))
        rows.append(f"| {arm} | {n_models} x {len(episodes) // max(n_models, 1)} | "
                    f"{_cell(s['ego_collisions_per_episode'])} | "
                    f"{_cell(s['ego_collisions_per_100km'])} | "
                    f"{_cell(s['ego_injury_self_per_hour'])} | "
                    f"{_cell(s['ego_injury_other_per_hour'])} | "
                    f"{_cell(s['mean_speed'], 3.6)} | {_cell(s['return_per_episode'])} | "
                    f"{paired} |")
    rows += ["", "| arm | model | episodes | ego collisions / episode | injury exposure self "
             "(s/h) | others (s/h) | mean speed (km/h) | return / episode | max rise above "
             "v\\* (m/s) |", "|---|---|---|---|---|---|---|---|---|"]
    per_model: dict[str, list] = {}
    for arm, by_model in models.items():
        for name, episodes in by_model.items():
            s = summarise_episodes(episodes)
            per_model.setdefault(arm, []).append(s)
            rise = s.get("max_rise_above_vstar", {}).get("max")
            rows.append(
                f"| {arm} | {name} | {len(episodes)} | "
                f"{_cell({'value': s['ego_collisions_per_episode']['value']})} | "
                f"{_cell({'value': s['ego_injury_self_per_hour']['value']})} | "
                f"{_cell({'value': s['ego_injury_other_per_hour']['value']})} | "
                f"{_cell({'value': s['mean_speed']['value']}, 3.6)} | "
                f"{_cell({'value': s['return_per_episode']['value']})} | "
                f"{'n/a' if rise is None else format(rise, '.2g')} |")
    plot_arms({arm: summarise_episodes(e) for arm, e in runs.items()}, Path(out) / "study.png",
              per_model=per_model)
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m momentum_highway.rl.study")
    parser.add_argument("--out", required=True)
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--timesteps", type=int, default=2000)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--jobs", type=int, default=1,
                        help="trainings at a time, one process each (numbers do not depend "
                             "on it)")
    parser.add_argument("--table", action="store_true",
                        help="only print the table of the arms finished so far in --out")
    args = parser.parse_args(argv)
    if args.table:
        print(markdown_table(args.out))
        return 0
    doc = run_study(args.out, seeds=args.seeds, timesteps=args.timesteps,
                    episodes=args.episodes, jobs=args.jobs)
    print(f"study done in {doc['wall_time_s']:.0f} s: {Path(args.out) / 'study.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
