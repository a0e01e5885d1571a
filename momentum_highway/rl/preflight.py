"""Before the first episode or step: the model file against its spec, then one real start.

`check_model` reads what a Stable-Baselines3 zip holds and the spaces it was trained on;
`probe` builds the task, resets it, checks the policy's action on the first observation
and takes one step, so that ``evaluate`` and ``train`` refuse a bad start in one line before
they write anything.
"""

from __future__ import annotations

import json
import zipfile

from gymnasium import spaces

from momentum_highway.rl.checks import ActionError, check_action, one_line
from momentum_highway.rl.envs import make_env
from momentum_highway.rl.policies import raw_policy, sb3_class

__all__ = ["check_model", "probe"]




def _model_algo(path: str, text: str) -> str | None:
    """The algorithm a Stable-Baselines3 zip holds (from the keys of its ``data``: PPO and A2C
    share a policy class), None if it cannot tell; a ValueError if it is no such zip."""
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data").decode("utf-8"))
    except (zipfile.BadZipFile, KeyError, OSError, ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"--policy {text}: {path} is not a Stable-Baselines3 model file "
                         f"(a zip holding 'data': {one_line(exc)})") from None
    if not isinstance(data, dict) or "policy_class" not in data:
        raise ValueError(f"--policy {text}: {path} names no policy class; not a model saved "
                         "by Stable-Baselines3's model.save")
    module = str((data.get("policy_class") or {}).get("__module__", ""))
    if "clip_range" in data:
        return "ppo"
    if "exploration_schedule" in data or ".dqn." in module:
        return "dqn"
    if ".sac." in module:
        return "sac"
    if ".td3." in module:
        return "td3"  # or DDPG, which is TD3 with other settings
    if "gae_lambda" in data:
        return "a2c"
    return None


def check_model(spec, env) -> None:
    """A ``sb3:ALGO:PATH`` spec: the file holds a model of ALGO, it loads, and it was made
    for the observation and action spaces of ``env``."""
    text = f"sb3:{spec.algo}:{spec.path}"
    held = _model_algo(spec.path, text)
    if held is not None and held != spec.algo and {held, spec.algo} != {"td3", "ddpg"}:
        raise ValueError(f"--policy {text}: the file holds a {held.upper()} model, not "
                         f"{spec.algo.upper()}; give sb3:{held}:{spec.path}")
    import torch

    torch.set_num_threads(1)
    try:
        model = sb3_class(spec.algo).load(spec.path, device="cpu")
    except Exception as exc:  # a damaged or foreign file: whatever SB3 raises
        raise ValueError(f"--policy {text}: the model cannot be loaded ({one_line(exc)})"
                         ) from None
    for what, mine, theirs in (("observations", model.observation_space, env.observation_space),
                               ("actions", model.action_space, env.action_space)):
        if not _same_space(mine, theirs):
            raise ValueError(f"--policy {text}: the model was trained on {what} {mine}, the "
                             f"task gives {theirs}; evaluate it with the --env and --config "
                             "(observation, action) it was trained with")


def _same_space(a: spaces.Space, b: spaces.Space) -> bool:
    if type(a) is not type(b):
        return False
    if isinstance(a, spaces.Box):
        return a.shape == b.shape
    if isinstance(a, spaces.Discrete):
        return a.n == b.n
    if isinstance(a, spaces.Dict):
        return a.keys() == b.keys() and all(_same_space(a[k], b[k]) for k in a.keys())
    return a == b


def probe(options, spec, seed: int) -> None:
    """One real start of the first episode: the env built and reset with ``seed``, the
    policy's action on the first observation checked, one step taken; every failure a
    one-line ValueError naming the flag it comes from."""
    where = f"--env {options.env_id}" + (" with this --config" if options.config else "")
    try:
        env = make_env(options, idm_ego=spec.kind == "idm")
    except Exception as exc:
        raise ValueError(f"{where}: the task cannot be built: {one_line(exc)}") from None
    try:
        if spec.kind == "sb3":
            check_model(spec, env)
        policy = raw_policy(spec, env)  # its action is checked below, once
        try:
            obs, _info = env.reset(seed=seed)
            env.action_space.seed(seed)
        except Exception as exc:
            raise ValueError(f"{where}: its first reset fails: {one_line(exc)}") from None
        try:
            action = policy(obs)
        except Exception as exc:
            raise ValueError(f"--policy {spec.label} raised on the first observation: "
                             f"{one_line(exc)}") from None
        if spec.kind != "idm":
            try:
                action = check_action(action, env.action_space, env)
            except ActionError as exc:
                raise ValueError(f"--policy {spec.label} on the first observation: {exc}"
                                 ) from None
        try:
            env.step(action)
        except Exception as exc:
            raise ValueError(f"{where}: its first step with --policy {spec.label} fails: "
                             f"{one_line(exc)}") from None
    finally:
        env.close()
