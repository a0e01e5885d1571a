"""``momentum-highway train``: a Stable-Baselines3 agent on any highway-env task with our
wrappers (shield, risk reward), checkpointed and resumable, then evaluated.

The folder ``OUT``:

* ``train.json``: what is being trained (algorithm, env options, timesteps, seed, number of
  envs, hyperparameters); a rerun into the same folder must ask for the same, else it is
  refused;
* ``checkpoints/model_<steps>.zip`` (+ ``replay_<steps>.pkl`` for DQN, the replay buffer)
  every ``checkpoint_every`` steps, then ``checkpoint.json`` naming the latest; each file is
  written atomically and ``checkpoint.json`` last, so a kill at any moment leaves the previous
  checkpoint whole. A rerun loads the latest checkpoint and trains the remaining steps
  (``reset_num_timesteps=False``: the exploration schedule goes on where it was). The envs
  restart from fresh episodes, so a resumed training is not bit-identical to an uninterrupted
  one; an uninterrupted one is identical for the same seed, whatever ``--jobs``;
* ``model.zip``: the final model; ``evaluation/``: ``evaluate`` on it (seeded by
  ``eval_seed``, the same traffic for every model evaluated with that seed).

Vectorised envs: ``n_envs`` copies, ``DummyVecEnv`` with ``jobs`` = 1 (in this process),
``SubprocVecEnv`` (one process per env) with ``jobs`` > 1; env k is seeded ``seed + k``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
from pathlib import Path
from typing import Any

from momentum_highway.resultio import atomic_write, write_json_atomic
from momentum_highway.rl.envs import EnvOptions, make_env
from momentum_highway.rl.evaluate import evaluate
from momentum_highway.rl.policies import PolicySpec

__all__ = ["ALGOS", "default_hyperparameters", "train"]

ALGOS = ("dqn", "ppo")


def default_hyperparameters(algo: str, timesteps: int, n_envs: int) -> dict[str, Any]:
    """highway-env's quickstart settings for DQN (``net_arch`` 256x256, lr 5e-4, buffer 15000,
    gamma 0.8, target update 50); PPO with rollouts no longer than the training."""
    if algo == "dqn":
        return {"policy_kwargs": {"net_arch": [256, 256]}, "learning_rate": 5e-4,
                "buffer_size": 15000, "learning_starts": min(200, max(1, timesteps // 4)),
                "batch_size": 32, "gamma": 0.8, "train_freq": 1, "gradient_steps": 1,
                "target_update_interval": 50, "exploration_fraction": 0.5}
    n_steps = max(8, min(512, timesteps // n_envs))
    return {"policy_kwargs": {"net_arch": [256, 256]}, "learning_rate": 5e-4,
            "n_steps": n_steps, "batch_size": min(64, n_steps * n_envs), "n_epochs": 10,
            "gamma": 0.8}


def _sb3():
    try:
        import stable_baselines3
        import torch
    except ImportError:
        raise ValueError("train needs Stable-Baselines3 and torch: pip install "
                         "'momentum-highway[rl]'") from None
    return stable_baselines3, torch


def _callbacks(out: Path, every: int, total: int, progress: bool, start: int):
    """A tqdm bar over timesteps and the atomic checkpoints."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm.auto import tqdm

    class Checkpoints(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next = (start // every + 1) * every
            self.bar = None

        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, initial=self.model.num_timesteps, unit="step",
                            desc="train", disable=not progress)

        def _on_step(self) -> bool:
            n = self.model.num_timesteps
            self.bar.update(n - self.bar.n)
            if n >= self.next:
                save_checkpoint(self.model, out, n)
                self.next = (n // every + 1) * every
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return Checkpoints()


def save_checkpoint(model, out: Path, steps: int) -> None:
    """``checkpoints/model_<steps>.zip`` (+ replay buffer), then ``checkpoint.json``."""
    folder = out / "checkpoints"
    model_name = f"model_{steps:09d}.zip"
    atomic_write(folder / model_name, lambda fh: model.save(fh))
    entry: dict[str, Any] = {"steps": int(steps), "model": model_name, "replay": None}
    if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
        replay_name = f"replay_{steps:09d}.pkl"
        atomic_write(folder / replay_name, lambda fh: model.save_replay_buffer(fh))
        entry["replay"] = replay_name
    previous = _read_checkpoint(out)
    write_json_atomic(entry, out / "checkpoint.json")
    if previous is not None:  # keep the folder to the latest checkpoint
        for name in (previous["model"], previous.get("replay")):
            if name and name not in (entry["model"], entry["replay"]):
                (folder / name).unlink(missing_ok=True)


def _read_checkpoint(out: Path) -> dict[str, Any] | None:
    try:
        entry = json.loads((out / "checkpoint.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(entry, dict) or not (out / "checkpoints" / str(entry.get("model"))).is_file():
        return None
    return entry


def _make_training_env(options: EnvOptions):
    from stable_baselines3.common.monitor import Monitor

    return Monitor(make_env(options))


def train(out: str | Path, options: EnvOptions, *, algo: str = "dqn", timesteps: int = 20_000,
          seed: int = 0, n_envs: int = 1, jobs: int = 1, checkpoint_every: int | None = None,
          eval_episodes: int = 20, eval_seed: int = 0, progress: bool = True,
          hyperparameters: dict[str, Any] | None = None) -> dict[str, Any]:
    """Train (or resume) ``algo`` on ``options``, save ``model.zip``, evaluate it; returns a
    summary (also in ``OUT/train_summary.json``)."""
    if algo not in ALGOS:
        raise ValueError(f"--algo must be one of {', '.join(ALGOS)} (got {algo!r})")
    for name, value in (("--timesteps", timesteps), ("--n-envs", n_envs), ("--jobs", jobs),
                        ("--eval-episodes", eval_episodes)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1 (got {value!r})")
    for name, value in (("--seed", seed), ("--eval-seed", eval_seed)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{name} must be an integer >= 0 (got {value!r})")
    every = checkpoint_every or max(100, timesteps // 10)
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"--checkpoint-every must be an integer >= 1 (got {checkpoint_every!r})")
    sb3, torch = _sb3()
    torch.set_num_threads(1)
    out = Path(out)
    params = hyperparameters or default_hyperparameters(algo, timesteps, n_envs)
    plan = {"algo": algo, "env": options.to_json(), "timesteps": timesteps, "seed": seed,
            "n_envs": n_envs, "hyperparameters": params}
    plan_path = out / "train.json"
    if plan_path.is_file():
        try:
            old = json.loads(plan_path.read_text(encoding="utf-8"))
        except ValueError:
            old = None
        if old != json.loads(json.dumps(plan)):
            raise ValueError(f"--out {out} holds a training with other settings (train.json); "
                             "use another folder, or the same settings to resume it")
    else:
        write_json_atomic(plan, plan_path)

    t0 = time.perf_counter()
    cls = getattr(sb3, algo.upper())
    final = out / "model.zip"
    checkpoint = _read_checkpoint(out)
    done_steps = checkpoint["steps"] if checkpoint else 0
    resumed_from = None
    trained_now = not final.is_file()
    if trained_now:
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

        vec_cls = SubprocVecEnv if jobs > 1 else DummyVecEnv
        vec_env = make_vec_env(functools.partial(_make_training_env, options), n_envs=n_envs,
                               seed=seed, vec_env_cls=vec_cls)
        try:
            if checkpoint is not None:
                resumed_from = done_steps
                print(f"resuming from the checkpoint at {done_steps} steps", file=sys.stderr)
                model = cls.load(out / "checkpoints" / checkpoint["model"], env=vec_env,
                                 device="cpu")
                if checkpoint.get("replay"):
                    model.load_replay_buffer(out / "checkpoints" / checkpoint["replay"])
            else:
                model = cls("MlpPolicy", vec_env, seed=seed, device="cpu", verbose=0, **params)
            remaining = max(0, timesteps - model.num_timesteps)
            if remaining:
                model.learn(total_timesteps=remaining, reset_num_timesteps=checkpoint is None,
                            callback=_callbacks(out, every, timesteps, progress,
                                                model.num_timesteps))
            atomic_write(final, lambda fh: model.save(fh))
            done_steps = int(model.num_timesteps)
        finally:
            vec_env.close()
    train_wall = time.perf_counter() - t0
    if not trained_now and (out / "train_summary.json").is_file():
        # The model was finished by an earlier call: keep the time its training took.
        try:
            train_wall = float(json.loads((out / "train_summary.json").read_text(
                encoding="utf-8"))["train_wall_time_s"])
        except (OSError, ValueError, KeyError, TypeError):
            pass
    # The model is judged on the task's own reward: the risk term is a training signal only
    # (the shield stays: it is part of how the model drives).
    eval_options = dataclasses.replace(options, risk_weight=0.0)
    evaluation = evaluate(out / "evaluation", eval_options,
                          PolicySpec("sb3", algo=algo, path=str(final.resolve())),
                          episodes=eval_episodes, seed=eval_seed, jobs=1, progress=progress)
    summary = {"algo": algo, "env": options.env_id, "timesteps": timesteps,
               "trained_steps": done_steps, "seed": seed, "resumed_from": resumed_from,
               "train_wall_time_s": train_wall, "model": final.name,
               "evaluation": "evaluation/summary.json",
               "evaluation_headline": {k: evaluation.get(k) for k in (
                   "ego_collisions_per_episode", "ego_injury_self_per_hour",
                   "ego_injury_other_per_hour", "mean_speed", "return_per_episode")}}
    write_json_atomic(summary, out / "train_summary.json")
    return summary
