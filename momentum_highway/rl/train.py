"""``momentum-highway train``: a Stable-Baselines3 agent on any highway-env task with our
wrappers (shield, risk reward), checkpointed and resumable, then evaluated.

The folder ``OUT``:

* ``train.json``: what is being trained (algorithm, env options, timesteps, seed, number of
  envs, hyperparameters); a rerun into the same folder must ask for the same, else it is
  refused;
* ``checkpoints/model_<steps>.zip``, ``state_<steps>.pkl`` (+ ``replay_<steps>.pkl`` for
  DQN, the replay buffer): a checkpoint at the first rollout boundary at or after every
  ``checkpoint_every`` steps (deterministic step counts: one step per env for DQN, a whole
  rollout for PPO), and at the end; then ``checkpoint.json`` naming the latest. Each file is
  written atomically and ``checkpoint.json`` last, so a kill at any moment leaves the previous
  checkpoint whole. The state file holds what the model file does not: every env as it is
  (mid-episode, with its generators), the last observation, and the generators of Python,
  numpy, torch and the model's action space. A rerun loads the latest checkpoint, restores
  all of it and trains the remaining steps (``reset_num_timesteps=False``: the schedules go
  on where they were), so a resumed training gives the same model as an uninterrupted one
  with the same seed (tested with a SIGKILL, ``tests/test_rl_train.py``);
* ``model.zip``: the final model; ``evaluation/``: ``evaluate`` on it (seeded by
  ``eval_seed``, the same traffic for every model evaluated with that seed).

Vectorised envs: ``n_envs`` copies (at most `MAX_N_ENVS`),
``DummyVecEnv`` with ``jobs`` = 1 (in this process), ``SubprocVecEnv`` (one process per env)
with ``jobs`` > 1; env k is seeded ``seed + k``.

Everything is checked before ``train.json`` is written (`check_training`): the numbers
and their ranges (``--seed`` in [0, 2**32 - 1], numpy's), the task, its config and one real
start of it, the algorithm against its action and observation spaces, and the model built; a
refusal leaves nothing in ``OUT``. A folder holding only a ``train.json`` (no checkpoint, no
model) is taken as new.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym

from momentum_highway.resultio import atomic_write, write_json_atomic
from momentum_highway.rl.envs import EnvOptions, make_env
from momentum_highway.rl.evaluate import evaluate
from momentum_highway.rl.policies import PolicySpec

__all__ = ["ALGOS", "default_hyperparameters", "train"]

ALGOS = ("dqn", "ppo")
"""The algorithms ``train`` accepts (Stable-Baselines3's DQN and PPO)."""


def default_hyperparameters(algo: str, timesteps: int, n_envs: int) -> dict[str, Any]:
    """The hyperparameters [`train`][momentum_highway.rl.train.train] uses unless given others.

    highway-env's quickstart settings for DQN (``net_arch`` 256x256, lr 5e-4, buffer 15000,
    gamma 0.8, target update 50); PPO with rollouts no longer than the training.

    Parameters
    ----------
    algo : str
        ``"dqn"``; any other value gets PPO's settings.
    timesteps : int
        The training's length, steps (DQN's ``learning_starts`` and PPO's ``n_steps``
        follow it).
    n_envs : int
        Vectorised envs (PPO's ``n_steps`` is per env).

    Returns
    -------
    dict
        Keyword arguments of the Stable-Baselines3 class.
    """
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


class Snapshot(gym.Wrapper):
    """The outermost wrapper of a training env: ``snapshot()`` pickles the env below it as it
    is (scene, vehicles, generators, Monitor), ``restore(blob)`` puts such a copy in its
    place; called through ``VecEnv.env_method``, so it works in SubprocVecEnv workers too."""

    def snapshot(self) -> bytes:
        import cloudpickle

        return cloudpickle.dumps(self.env)

    def restore(self, blob: bytes) -> None:
        import pickle

        self.env = pickle.loads(blob)


def _callbacks(out: Path, every: int, total: int, progress: bool, start: int):
    """A tqdm bar over timesteps, and the checkpoints: at the first rollout boundary at or
    after each multiple of ``every`` (where nothing of a step is half done: its transition is
    stored, its gradient steps taken), and at the end of the training."""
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

        def _on_rollout_start(self) -> None:
            n = self.model.num_timesteps
            if n >= self.next:
                save_checkpoint(self.model, out, n)
                self.next = (n // every + 1) * every

        def _on_step(self) -> bool:
            self.bar.update(self.model.num_timesteps - self.bar.n)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()
            n = self.model.num_timesteps
            latest = _read_checkpoint(out)
            if latest is None or latest["steps"] != n:
                save_checkpoint(self.model, out, n)

    return Checkpoints()


def _rng_state(model) -> dict[str, Any]:
    """What the model file does not hold: the generators, the last observation, the envs."""
    import random

    import numpy as np
    import torch

    return {"python": random.getstate(), "numpy": np.random.get_state(),  # noqa: NPY002
            "torch": torch.get_rng_state(),
            "action_space": model.action_space.np_random.bit_generator.state,
            "last_obs": model._last_obs, "last_episode_starts": model._last_episode_starts,
            "last_original_obs": model._last_original_obs,
            "ep_info_buffer": model.ep_info_buffer, "ep_success_buffer": model.ep_success_buffer,
            "episode_num": model._episode_num,
            "envs": model.get_env().env_method("snapshot")}


def _restore_state(model, state: dict[str, Any]) -> None:
    import random

    import numpy as np
    import torch

    vec_env = model.get_env()
    for k, blob in enumerate(state["envs"]):
        vec_env.env_method("restore", blob, indices=[k])
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002 (SB3 draws from it)
    torch.set_rng_state(state["torch"])
    model.action_space.np_random.bit_generator.state = state["action_space"]
    model._last_obs = state["last_obs"]
    model._last_episode_starts = state["last_episode_starts"]
    model._last_original_obs = state["last_original_obs"]
    model.ep_info_buffer = state["ep_info_buffer"]
    model.ep_success_buffer = state["ep_success_buffer"]
    model._episode_num = state["episode_num"]


def save_checkpoint(model, out: Path, steps: int) -> None:
    """``checkpoints/model_<steps>.zip``, ``state_<steps>.pkl`` (+ replay buffer), then
    ``checkpoint.json``."""
    import pickle

    folder = out / "checkpoints"
    model_name = f"model_{steps:09d}.zip"
    state_name = f"state_{steps:09d}.pkl"
    atomic_write(folder / model_name, lambda fh: model.save(fh))
    state = _rng_state(model)
    atomic_write(folder / state_name, lambda fh: pickle.dump(state, fh))
    entry: dict[str, Any] = {"steps": int(steps), "model": model_name, "state": state_name,
                             "replay": None}
    if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
        replay_name = f"replay_{steps:09d}.pkl"
        atomic_write(folder / replay_name, lambda fh: model.save_replay_buffer(fh))
        entry["replay"] = replay_name
    previous = _read_checkpoint(out)
    write_json_atomic(entry, out / "checkpoint.json")
    if previous is not None:  # keep the folder to the latest checkpoint
        for name in (previous["model"], previous.get("state"), previous.get("replay")):
            if name and name not in (entry["model"], entry["state"], entry["replay"]):
                (folder / name).unlink(missing_ok=True)


def _read_checkpoint(out: Path) -> dict[str, Any] | None:
    try:
        entry = json.loads((out / "checkpoint.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(entry, dict) or not (out / "checkpoints" / str(entry.get("model"))).is_file():
        return None
    return entry


def _policy_name(observation_space) -> str:
    from gymnasium import spaces

    return "MultiInputPolicy" if isinstance(observation_space, spaces.Dict) else "MlpPolicy"


def _check_spaces(algo: str, options: EnvOptions) -> None:
    """The algorithm takes the task's action and observation spaces (Stable-Baselines3's
    own checks are assertions naming no flag)."""
    from gymnasium import spaces

    env = make_env(options)
    try:
        act, obs = env.action_space, env.observation_space
    finally:
        env.close()
    where = f"--env {options.env_id}" + (" with this --config" if options.config else "")
    if isinstance(obs, spaces.Tuple) or isinstance(act, spaces.Tuple):
        raise ValueError(f"{where} is multi-agent (observations {obs}, actions {act}); "
                         "Stable-Baselines3 trains one agent: controlled_vehicles 1, no "
                         "MultiAgentObservation / MultiAgentAction")
    if algo == "dqn" and not isinstance(act, spaces.Discrete):
        raise ValueError(f"--algo dqn needs discrete actions, and {where} has {act}; use "
                         "--algo ppo, or --config '{\"action\": {\"type\": "
                         "\"DiscreteMetaAction\"}}'")
    if algo == "ppo" and not isinstance(act, (spaces.Discrete, spaces.Box, spaces.MultiDiscrete,
                                              spaces.MultiBinary)):
        raise ValueError(f"--algo ppo cannot act in {act} ({where})")


def check_training(options: EnvOptions, *, algo: str, timesteps: int, seed: int, n_envs: int,
                   jobs: int, checkpoint_every: int | None, eval_episodes: int,
                   eval_seed: int) -> int:
    """Everything [`train`][momentum_highway.rl.train.train] can check before it builds its envs.

    Parameters
    ----------
    options : EnvOptions
        The task and its wrappers.
    algo : str
        One of [`ALGOS`][momentum_highway.rl.train.ALGOS].
    timesteps, jobs, eval_episodes : int
        As [`train`][momentum_highway.rl.train.train]'s (>= 1).
    seed : int
        The training seed, in [0, 2**32 - 1].
    n_envs : int
        Vectorised envs, in [1, ``rl.checks.MAX_N_ENVS``], within memory.
    checkpoint_every : int or None
        Steps between checkpoints; None: a tenth of ``timesteps``, at least 100.
    eval_seed : int
        The evaluation's root seed (>= 0).

    Returns
    -------
    int
        The checkpoint interval, steps.

    Raises
    ------
    ValueError
        One line naming the flag or key and its range, for anything that would fail (also
        one real start of the task and the algorithm against its spaces).
    """
    from momentum_highway.rl import checks, preflight
    from momentum_highway.rl.policies import PolicySpec

    if algo not in ALGOS:
        raise ValueError(f"--algo must be one of {', '.join(ALGOS)} (got {algo!r})")
    for name, value in (("--timesteps", timesteps), ("--jobs", jobs),
                        ("--eval-episodes", eval_episodes)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1 (got {value!r})")
    checks.check_seed("--seed", seed, high=checks.SEED_MAX)
    checks.check_seed("--eval-seed", eval_seed)
    checks.check_n_envs(n_envs, jobs)
    every = checkpoint_every or max(100, timesteps // 10)
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"--checkpoint-every must be an integer >= 1 (got {checkpoint_every!r})")
    checks.check_episode_memory(eval_episodes, "--eval-episodes")
    checks.check_task(options.env_id)
    checks.check_config(options.env_id, options.config)
    preflight.probe(options, PolicySpec("random"), seed)
    _check_spaces(algo, options)
    return every


def _fresh_folder(out: Path) -> bool:
    """No checkpoint and no model: a train.json here is what a refused start left."""
    if (out / "checkpoint.json").exists() or (out / "model.zip").exists():
        return False
    folder = out / "checkpoints"
    return not (folder.is_dir() and any(folder.iterdir()))


def _build(cls, options: EnvOptions, *, n_envs: int, jobs: int, seed: int,
           params: dict[str, Any], out: Path, checkpoint: dict[str, Any] | None):
    """The vectorised envs and the model (new, or the checkpoint's with all its state)."""
    import pickle

    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    vec_cls = SubprocVecEnv if jobs > 1 else DummyVecEnv
    vec_env = make_vec_env(functools.partial(make_env, options), n_envs=n_envs, seed=seed,
                           vec_env_cls=vec_cls, wrapper_class=Snapshot)
    try:
        if checkpoint is None:
            try:
                model = cls(_policy_name(vec_env.observation_space), vec_env, seed=seed,
                            device="cpu", verbose=0, **params)
            except Exception as exc:  # SB3's assertions name no flag
                from momentum_highway.rl.checks import one_line

                raise ValueError(f"--algo {cls.__name__.lower()} on --env {options.env_id}: "
                                 f"the model cannot be built: {one_line(exc)}") from None
            return vec_env, model
        folder = out / "checkpoints"
        model = cls.load(folder / checkpoint["model"], env=vec_env, device="cpu",
                         force_reset=False)
        if checkpoint.get("replay"):
            model.load_replay_buffer(folder / checkpoint["replay"])
        if checkpoint.get("state") and (folder / checkpoint["state"]).is_file():
            with open(folder / checkpoint["state"], "rb") as fh:
                _restore_state(model, pickle.load(fh))
        else:  # a checkpoint of an earlier version: fresh episodes
            model._last_obs = None
        return vec_env, model
    except BaseException:
        vec_env.close()
        raise


def train(out: str | Path, options: EnvOptions, *, algo: str = "dqn", timesteps: int = 20_000,
          seed: int = 0, n_envs: int = 1, jobs: int = 1, checkpoint_every: int | None = None,
          eval_episodes: int = 20, eval_seed: int = 0, progress: bool = True,
          hyperparameters: dict[str, Any] | None = None,
          keep_going: bool = False) -> dict[str, Any]:
    """Train (or resume) ``algo`` on ``options``, save ``model.zip``, evaluate it.

    Everything is checked first (``check_training``).
    A folder that holds a finished ``model.zip`` is not trained again, only evaluated. The
    model is evaluated on the task's own reward (``risk_weight`` 0; the shield stays).

    Parameters
    ----------
    out : str or pathlib.Path
        The training folder ``OUT`` (see the module's introduction).
    options : EnvOptions
        The task and its wrappers ([`EnvOptions`][momentum_highway.rl.envs.EnvOptions]).
    algo : str, default "dqn"
        One of [`ALGOS`][momentum_highway.rl.train.ALGOS].
    timesteps : int, default 20000
        Training steps in all (>= 1), over all envs.
    seed : int, default 0
        The training seed, in [0, 2**32 - 1]; env k is seeded ``seed + k``.
    n_envs : int, default 1
        Vectorised envs.
    jobs : int, default 1
        1: the envs in this process (``DummyVecEnv``); more: one process per env
        (``SubprocVecEnv``).
    checkpoint_every : int, optional
        Steps between checkpoints; default a tenth of ``timesteps``, at least 100.
    eval_episodes : int, default 20
        Episodes of the evaluation of the model (>= 1).
    eval_seed : int, default 0
        The evaluation's root seed (the same traffic for every model evaluated with it).
    progress : bool, default True
        Show progress bars.
    hyperparameters : dict, optional
        Keyword arguments of the Stable-Baselines3 class; default (also for an empty dict)
        [`default_hyperparameters`][momentum_highway.rl.train.default_hyperparameters].
    keep_going : bool, default False
        As [`evaluate`][momentum_highway.rl.evaluate.evaluate]'s, for the evaluation of the
        model.

    Returns
    -------
    dict
        The summary, also in ``OUT/train_summary.json``: ``algo``, ``env``, ``timesteps``,
        ``trained_steps``, ``seed``, ``resumed_from`` (steps, or None), ``train_wall_time_s``,
        ``model``, ``evaluation`` (its summary's path) and ``evaluation_headline``.

    Raises
    ------
    ValueError
        For anything ``check_training`` refuses, without Stable-Baselines3 and torch, or when
        ``OUT`` holds a training with other settings.
    EpisodeFailed
        From the evaluation, as [`evaluate`][momentum_highway.rl.evaluate.evaluate]'s.
    """
    every = check_training(options, algo=algo, timesteps=timesteps, seed=seed, n_envs=n_envs,
                           jobs=jobs, checkpoint_every=checkpoint_every,
                           eval_episodes=eval_episodes, eval_seed=eval_seed)
    sb3, torch = _sb3()
    torch.set_num_threads(1)
    out = Path(out)
    params = hyperparameters or default_hyperparameters(algo, timesteps, n_envs)
    plan = {"algo": algo, "env": options.to_json(), "timesteps": timesteps, "seed": seed,
            "n_envs": n_envs, "hyperparameters": params}
    plan_path = out / "train.json"
    if plan_path.is_file() and not _fresh_folder(out):
        try:
            old = json.loads(plan_path.read_text(encoding="utf-8"))
        except ValueError:
            old = None
        if old != json.loads(json.dumps(plan)):
            raise ValueError(f"--out {out} holds a training with other settings (train.json); "
                             "use another folder, or the same settings to resume it")

    t0 = time.perf_counter()
    cls = getattr(sb3, algo.upper())
    final = out / "model.zip"
    checkpoint = _read_checkpoint(out)
    done_steps = checkpoint["steps"] if checkpoint else 0
    resumed_from = None
    trained_now = not final.is_file()
    if trained_now:
        vec_env, model = _build(cls, options, n_envs=n_envs, jobs=jobs, seed=seed,
                                params=params, out=out, checkpoint=checkpoint)
        try:
            # Only now, with the model built: a refused start leaves nothing behind.
            write_json_atomic(plan, plan_path)
            if checkpoint is not None:
                resumed_from = done_steps
                print(f"resuming from the checkpoint at {done_steps} steps", file=sys.stderr)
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
                          episodes=eval_episodes, seed=eval_seed, jobs=1, progress=progress,
                          keep_going=keep_going)
    summary = {"algo": algo, "env": options.env_id, "timesteps": timesteps,
               "trained_steps": done_steps, "seed": seed, "resumed_from": resumed_from,
               "train_wall_time_s": train_wall, "model": final.name,
               "evaluation": "evaluation/summary.json",
               "evaluation_headline": {k: evaluation.get(k) for k in (
                   "ego_collisions_per_episode", "ego_injury_self_per_hour",
                   "ego_injury_other_per_hour", "mean_speed", "return_per_episode")}}
    write_json_atomic(summary, out / "train_summary.json")
    return summary
