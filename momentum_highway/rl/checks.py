"""What ``evaluate`` and ``train`` check before their first episode or step.

Each check raises a one-line ValueError that names the flag or config key and what is
allowed, in the user's units; the command line turns it into exit code 2 with nothing
written. In order: the task (`check_task`: a highway-env task with an ego vehicle that
the policy kind can drive), its config (`check_config`: known keys, the types of the
task's defaults, the ranges highway-env needs), the memory an episode count needs
(`check_episode_memory`); then `momentum_highway.rl.preflight` checks a
Stable-Baselines3 model against its spec and the env and makes one real start, the policy's
action on the first observation checked here (`check_action`).
"""

from __future__ import annotations

import difflib
import json
import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from momentum_highway.envs.observation import HIGHWAY_OBSERVATIONS, observation_config
from momentum_highway.memory import check_memory, memory_limit

__all__ = ["EPISODE_BYTES", "MAX_N_ENVS", "SEED_MAX", "ActionError", "check_action",
           "check_config", "check_episode_memory", "check_seed", "check_task",
           "checked_policy", "env_class", "one_line"]

EPISODE_BYTES = 16 * 1024
"""Bytes an episode costs the process that evaluates, beyond the episode's own env: its task,
its record (about 40 scalars) and its row of runs.csv; as the studies count a run
(``experiments.gate_study.TASK_BYTES``), rounded up."""
SEED_MAX = 2**32 - 1
"""Largest seed the libraries take: numpy's global seed (Stable-Baselines3 seeds it) is 32
bits."""
MAX_N_ENVS = 64
"""Most vectorised envs a training may ask for (each is a whole highway-env scene; with
``--jobs`` > 1 each is a process)."""
ENV_BYTES = 64 * 2**20
"""Measured memory of one highway-fast-v0 env with the wrappers (DummyVecEnv), and of a
SubprocVecEnv worker process (Python, torch and highway-env imported), rounded up."""
PROCESS_BYTES = 400 * 2**20

HIGHWAY_ACTIONS = ("ContinuousAction", "DiscreteAction", "DiscreteMetaAction",
                   "MultiAgentAction")
"""highway-env's action types (``action_factory``)."""
GATE_ENVS = ("momentum-access-v0", "momentum-combined-v0")
"""Our gate envs: no vehicle for a policy to drive."""


def one_line(exc: BaseException) -> str:
    """``Type: message`` of an exception on one line."""
    text = " ".join(str(exc).split()) or "(no message)"
    return text if isinstance(exc, ValueError) else f"{type(exc).__name__}: {text}"


def check_seed(flag: str, value: Any, *, high: int | None = None) -> int:
    """An integer seed in [0, ``high``] (default: any integer >= 0)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0 or (
            high is not None and value > high):
        allowed = "an integer >= 0" if high is None else f"an integer in [0, {high}]"
        raise ValueError(f"{flag} must be {allowed} (got {value!r})")
    return int(value)


def env_class(env_id: str) -> type:
    """The class a gymnasium id makes (its entry point, loaded)."""
    from gymnasium.envs.registration import load_env_creator

    entry = gym.registry[env_id].entry_point
    return load_env_creator(entry) if isinstance(entry, str) else entry


def check_task(env_id: str, policy_kind: str | None = None, *, flag: str = "--env") -> type:
    """The task's class, if ``evaluate`` / ``train`` can run ``policy_kind`` on it."""
    from highway_env.envs.common.abstract import AbstractEnv

    cls = env_class(env_id)
    if not (isinstance(cls, type) and issubclass(cls, AbstractEnv)):
        raise ValueError(f"{flag} {env_id} is not a highway-env task (its env is "
                         f"{getattr(cls, '__name__', cls)}); the wrappers and the measures need "
                         "one: highway-v0, highway-fast-v0, merge-v0, roundabout-v0, "
                         "intersection-v0, racetrack-v0, ... or momentum-overtake-v0")
    if env_id in GATE_ENVS:
        raise ValueError(f"{flag} {env_id} has no ego vehicle for a policy to drive (every "
                         "vehicle is IDM/MOBIL behind the access gate); evaluate and train "
                         "take momentum-overtake-v0 and highway-env's tasks")
    if policy_kind == "idm":
        from highway_env.envs.parking_env import ParkingEnv

        if issubclass(cls, ParkingEnv):
            raise ValueError(f"--policy idm on {flag} {env_id}: highway-env's IDM follows "
                             "lanes, and a parking ego has a goal to reach and no lane to "
                             "follow; use another --policy (random, sb3:..., module:callable)")
    return cls


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _type_name(default: Any) -> str:
    if isinstance(default, bool):
        return "true or false"
    if isinstance(default, (int, float)):
        return "a finite number"
    if isinstance(default, str):
        return "a string"
    if isinstance(default, (list, tuple)):
        return "a list"
    return "a JSON object"


def _fits(default: Any, value: Any) -> bool:
    if default is None:
        return True
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, (int, float)):
        return _is_number(value)
    if isinstance(default, str):
        return isinstance(value, str)
    if isinstance(default, (list, tuple)):
        return isinstance(value, (list, tuple))
    if isinstance(default, dict):
        return isinstance(value, dict)
    return True


def check_config(env_id: str, config: dict[str, Any]) -> dict[str, Any]:
    """``config`` checked against the task's ``default_config()``: known keys, their default's
    type, and the ranges highway-env needs (it checks none of them itself); returns the
    merged config. Our envs check their own keys again at reset (with names and ranges)."""
    cls = env_class(env_id)
    defaults = cls.default_config()
    merged = {**defaults, **config}
    for key, value in config.items():
        if key not in defaults:
            close = difflib.get_close_matches(str(key), list(defaults), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"--config key {key!r} is not one of {env_id}'s config keys{hint}")
        if not _fits(defaults[key], value):
            raise ValueError(f"--config key {key!r} must be {_type_name(defaults[key])}, like "
                             f"{env_id}'s default {json.dumps(defaults[key])} (got "
                             f"{json.dumps(value)})")
    sim = merged.get("simulation_frequency")
    ranges: list[tuple[str, Callable[[Any], bool], str]] = [
        ("duration", lambda v: _is_number(v) and v > 0, "a number > 0 (s)"),
        ("simulation_frequency", lambda v: _is_int(v) and v >= 1, "an integer >= 1 (Hz)"),
        ("policy_frequency", lambda v: _is_number(v) and v > 0 and (
            not _is_number(sim) or v <= sim),
         f"a number in (0, simulation_frequency = {sim}] (Hz)"),
        ("lanes_count", lambda v: _is_int(v) and v >= 1, "an integer >= 1"),
        ("vehicles_count", lambda v: _is_int(v) and v >= 0, "an integer >= 0"),
        ("controlled_vehicles", lambda v: _is_int(v) and v >= 1, "an integer >= 1"),
        ("vehicles_density", lambda v: _is_number(v) and v > 0, "a number > 0"),
        ("ego_spacing", lambda v: _is_number(v) and v > 0, "a number > 0"),
        ("screen_width", lambda v: _is_int(v) and v >= 1, "an integer >= 1 (pixels)"),
        ("screen_height", lambda v: _is_int(v) and v >= 1, "an integer >= 1 (pixels)"),
        ("scaling", lambda v: _is_number(v) and v > 0, "a number > 0 (pixels per m)"),
    ]
    for key, ok, allowed in ranges:
        if key in config and merged[key] is not None and not ok(merged[key]):
            raise ValueError(f"--config key {key!r} must be {allowed} (got "
                             f"{json.dumps(merged[key])})")
    lanes = merged.get("lanes_count")
    lane_id = config.get("initial_lane_id")
    if lane_id is not None and _is_int(lanes) and not (_is_int(lane_id)
                                                        and 0 <= lane_id < lanes):
        raise ValueError(f"--config key 'initial_lane_id' must be null or an integer in "
                         f"[0, lanes_count - 1 = {lanes - 1}] (got {json.dumps(lane_id)})")
    for key, known in (("observation", (*HIGHWAY_OBSERVATIONS, "MomentumGate")),
                       ("action", HIGHWAY_ACTIONS)):
        if key in config and not (isinstance(config[key], dict)
                                  and config[key].get("type") in known):
            got = config[key].get("type") if isinstance(config[key], dict) else config[key]
            raise ValueError(f"--config key {key!r} must be an object with a 'type', one of "
                             f"{', '.join(known)} (got {json.dumps(got)})")
    if "observation" in config:
        merged["observation"] = observation_config(config["observation"])
    return merged


def check_episode_memory(episodes: int, flag: str = "--episodes") -> None:
    """Refuse an episode count whose tasks and records alone would not fit, before building
    any (as the studies refuse a run count)."""
    limit = memory_limit()
    most = "" if limit is None else f"at most about {limit / EPISODE_BYTES:.3g} episodes fit"
    check_memory(episodes * EPISODE_BYTES,
                 f"{flag} {episodes}: {episodes:.3g} episodes (their tasks and records)",
                 most or "fewer episodes")


def check_n_envs(n_envs: int, jobs: int) -> None:
    """``--n-envs`` in [1, `MAX_N_ENVS`], and their envs (processes) in memory."""
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or not 1 <= n_envs <= MAX_N_ENVS:
        raise ValueError(f"--n-envs must be an integer in [1, {MAX_N_ENVS}] (got {n_envs!r})")
    each = PROCESS_BYTES if jobs > 1 else ENV_BYTES
    check_memory(n_envs * each, f"--n-envs {n_envs}"
                 + (" with --jobs > 1 (one process each)" if jobs > 1 else ""),
                 "fewer envs" + ("" if jobs > 1 else ", or --jobs 1"))


# --------------------------------------------------------------------------------------------
# Actions
# --------------------------------------------------------------------------------------------


class ActionError(ValueError):
    """A policy returned something that is not an action of the env's action space."""


def _describe(action: Any) -> str:
    if isinstance(action, np.ndarray):
        return f"an array of shape {action.shape} ({np.array2string(action.ravel()[:6])})"
    text = repr(action)
    return text if len(text) <= 60 else text[:57] + "..."


def _action_names(env) -> str:
    actions = getattr(getattr(env.unwrapped, "action_type", None), "actions", None)
    if isinstance(actions, dict):
        return " (" + ", ".join(f"{k} {v}" for k, v in actions.items()) + ")"
    return ""


def check_action(action: Any, space: spaces.Space, env=None) -> Any:
    """``action`` as an action of ``space``, or `ActionError` saying why not: None,
    NaN, a float that is not a whole number, an index out of range or an array of the wrong
    shape is never turned into something else silently."""
    if action is None:
        raise ActionError("returned None, not an action")
    if isinstance(space, spaces.Discrete):
        value = action
        if isinstance(value, np.ndarray):
            if value.size != 1:
                raise ActionError(f"returned {_describe(action)}; the action space is "
                                  f"{space} (one integer)")
            value = value.reshape(()).item()
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ActionError(f"returned {_describe(action)}; the action space is {space}: "
                              f"an integer in [{space.start}, {space.start + space.n - 1}]"
                              f"{_action_names(env) if env is not None else ''}")
        if isinstance(value, float) and not (math.isfinite(value) and value == int(value)):
            raise ActionError(f"returned {_describe(action)}, not a whole number; the action "
                              f"space is {space}: an integer in [{space.start}, "
                              f"{space.start + space.n - 1}]")
        value = int(value)
        if not space.start <= value < space.start + space.n:
            raise ActionError(f"returned {value}, out of range: an integer in [{space.start}, "
                              f"{space.start + space.n - 1}]"
                              f"{_action_names(env) if env is not None else ''}")
        return value
    if isinstance(space, spaces.Box):
        try:
            arr = np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            raise ActionError(f"returned {_describe(action)}; the action space is {space}"
                              ) from None
        if arr.shape != space.shape and arr.size == int(np.prod(space.shape)) and arr.size == 1:
            arr = arr.reshape(space.shape)
        if arr.shape != space.shape:
            raise ActionError(f"returned {_describe(action)}; the action space is {space} "
                              f"(shape {space.shape})")
        if not np.isfinite(arr).all():
            raise ActionError(f"returned {_describe(action)}, not finite")
        if (arr < space.low).any() or (arr > space.high).any():
            raise ActionError(f"returned {_describe(action)}, outside the action space's "
                              f"range [{np.array2string(space.low)}, "
                              f"{np.array2string(space.high)}]")
        return arr.astype(space.dtype)
    if isinstance(space, spaces.Tuple):
        if not isinstance(action, (tuple, list, np.ndarray)) or len(action) != len(space):
            raise ActionError(f"returned {_describe(action)}; the action space is a tuple of "
                              f"{len(space)} actions, one per controlled vehicle")
        return tuple(check_action(a, s, env) for a, s in zip(action, space.spaces, strict=True))
    if not space.contains(action):
        raise ActionError(f"returned {_describe(action)}, not in the action space {space}")
    return action


def checked_policy(policy: Callable[[Any], Any], env, label: str) -> Callable[[Any], Any]:
    """``policy`` whose every action is checked (`check_action`); a bad one raises
    `ActionError` naming the policy and the step."""
    step = [0]

    def act(obs):
        action = policy(obs)
        try:
            return check_action(action, env.action_space, env)
        except ActionError as exc:
            raise ActionError(f"--policy {label} at step {step[0]}: {exc}") from None
        finally:
            step[0] += 1

    return act
