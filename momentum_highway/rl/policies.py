"""Policy specs of ``evaluate``: who drives the ego.

* ``idm``: highway-env's own IDM/MOBIL ([`IDMEgo`][momentum_highway.rl.envs.IDMEgo]); the actions
  passed are ignored;
* ``random``: ``action_space.sample()``, the action space seeded with the episode's seed;
* ``sb3:ALGO:PATH``: a saved Stable-Baselines3 model (``ALGO`` one of [`SB3_ALGOS`][momentum_highway.rl.policies.SB3_ALGOS], case
  free; ``PATH`` its ``.zip``), deterministic actions (``model.predict(obs,
  deterministic=True)``); needs the ``rl`` extra;
* ``module:callable``: any importable function from observation to action
  (``mypkg.policies:keep_lane``).

[`parse_policy`][momentum_highway.rl.policies.parse_policy] checks a spec without loading anything heavy and says in one line what is
wrong; [`load_policy`][momentum_highway.rl.policies.load_policy] makes the callable.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from momentum_highway.resultio import FileDigest
from momentum_highway.rl.checks import checked_policy

__all__ = ["POLICY_FORMS", "SB3_ALGOS", "PolicySpec", "load_policy", "parse_policy", "raw_policy",
           "sb3_class"]

SB3_ALGOS: tuple[str, ...] = ("a2c", "dqn", "ppo", "sac", "td3", "ddpg")
"""Stable-Baselines3 algorithms a ``sb3:`` spec may name (lower case)."""

POLICY_FORMS = "idm, random, sb3:ALGO:PATH (ALGO one of " + "|".join(SB3_ALGOS) + \
    "), or module:callable"
"""The forms a policy spec may take, as the CLI's help prints them."""


@dataclass(frozen=True)
class PolicySpec:
    """A parsed policy spec.

    Make one with [`parse_policy`][momentum_highway.rl.policies.parse_policy].

    Parameters
    ----------
    kind : str
        ``"idm"``, ``"random"``, ``"sb3"`` or ``"callable"``.
    algo : str, optional
        The Stable-Baselines3 algorithm (``sb3``), lower case, one of
        [`SB3_ALGOS`][momentum_highway.rl.policies.SB3_ALGOS].
    path : str, optional
        The model's ``.zip``, an absolute path (``sb3``).
    target : str, optional
        The ``module:callable`` spec (``callable``).
    """

    kind: str
    algo: str | None = None
    path: str | None = None
    target: str | None = None

    @property
    def label(self) -> str:
        """The policy's short name in tables: ``sb3:ALGO:FILE``, the callable's spec, or the
        kind."""
        if self.kind == "sb3":
            return f"sb3:{self.algo}:{Path(self.path).name}"
        if self.kind == "callable":
            return self.target
        return self.kind

    def to_json(self) -> dict[str, Any]:
        """What identifies the policy in a result folder: a changed model file is another
        policy (its size and CRC32 are part of it), so a resume does not mix them."""
        out: dict[str, Any] = {"kind": self.kind, "algo": self.algo, "path": self.path,
                               "target": self.target}
        if self.kind == "sb3":
            out["model_file"] = FileDigest.of_file(self.path).to_json()
        return out

    @classmethod
    def from_json(cls, obj: dict[str, Any]) -> PolicySpec:
        """The spec of a dict that ``to_json`` wrote.

        See [`to_json`][momentum_highway.rl.policies.PolicySpec.to_json].

        Parameters
        ----------
        obj : dict
            ``kind`` and, where given, ``algo``, ``path``, ``target`` (other keys are
            ignored).

        Returns
        -------
        PolicySpec

        Raises
        ------
        KeyError
            Without ``kind``.
        """
        return cls(obj["kind"], obj.get("algo"), obj.get("path"), obj.get("target"))


def parse_policy(text: str) -> PolicySpec:
    """The spec ``text`` as a ``PolicySpec``, or a one-line ValueError.

    A ``module:callable`` spec is imported (to check it), a ``sb3:`` model file is only
    checked to exist.

    Parameters
    ----------
    text : str
        One of [`POLICY_FORMS`][momentum_highway.rl.policies.POLICY_FORMS].

    Returns
    -------
    PolicySpec
        The parsed spec ([`PolicySpec`][momentum_highway.rl.policies.PolicySpec]).

    Raises
    ------
    ValueError
        For an empty or malformed spec, an unknown algorithm, a missing model file, a module
        that does not import or lacks the name, or a target that cannot be a policy (not
        callable, a class, a standard-library or built-in function, or a function that cannot
        take one observation).

    Examples
    --------
    >>> parse_policy("idm")
    PolicySpec(kind='idm', algo=None, path=None, target=None)
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"--policy must be one of {POLICY_FORMS} (got {text!r})")
    text = text.strip()
    if text in ("idm", "random"):
        return PolicySpec(text)
    if text.startswith("sb3:"):
        parts = text.split(":", 2)
        if len(parts) != 3 or not parts[2]:
            raise ValueError(f"--policy {text!r}: a Stable-Baselines3 model is sb3:ALGO:PATH, "
                             f"ALGO one of {'|'.join(SB3_ALGOS)}")
        algo, path = parts[1].lower(), parts[2]
        if algo not in SB3_ALGOS:
            raise ValueError(f"--policy {text!r}: unknown algorithm {parts[1]!r}; one of "
                             f"{'|'.join(SB3_ALGOS)}")
        if not Path(path).is_file():
            raise ValueError(f"--policy {text!r}: no model file {path}")
        return PolicySpec("sb3", algo=algo, path=os.path.abspath(path))
    module, sep, attr = text.partition(":")
    if not sep or not module or not attr or ":" in attr:
        raise ValueError(f"--policy {text!r}: must be one of {POLICY_FORMS}")
    try:
        target = getattr(importlib.import_module(module), attr)
    except ImportError as exc:
        raise ValueError(f"--policy {text!r}: cannot import module {module!r} ({exc})") from None
    except AttributeError:
        raise ValueError(f"--policy {text!r}: module {module!r} has no {attr!r}") from None
    if not callable(target):
        raise ValueError(f"--policy {text!r}: {module}.{attr} is not callable")
    _check_policy_callable(text, target)
    return PolicySpec("callable", target=text)


def _check_policy_callable(text: str, target: Any) -> None:
    """Refuse, before calling it, what cannot be a policy: a standard-library or built-in
    function (``os:system`` would run the observation as a command), a class, or a function
    that cannot take one observation argument."""
    import inspect
    import sys

    where = str(getattr(target, "__module__", None) or "").split(".")[0]
    if where in sys.stdlib_module_names or where == "builtins":
        raise ValueError(f"--policy {text!r}: {getattr(target, '__qualname__', text)} is a "
                         f"function of the standard library ({where}), not a policy; give a "
                         "function of yours from observation to action")
    if inspect.isclass(target):
        raise ValueError(f"--policy {text!r} is a class; give a function from observation to "
                         "action (or an instance's method)")
    try:
        signature = inspect.signature(target)
    except (TypeError, ValueError):  # no signature to look at: the first step tells
        return
    try:
        signature.bind(None)
    except TypeError:
        raise ValueError(f"--policy {text!r}: {attr_name(target)}{signature} cannot be called "
                         "with one observation; a policy is f(observation) -> action") from None


def attr_name(target: Any) -> str:
    return str(getattr(target, "__qualname__", getattr(target, "__name__", target)))


def sb3_class(algo: str):
    """The Stable-Baselines3 class of ``algo`` (``ppo`` -> ``PPO``).

    Parameters
    ----------
    algo : str
        One of [`SB3_ALGOS`][momentum_highway.rl.policies.SB3_ALGOS], any case.

    Returns
    -------
    type
        The algorithm's class.

    Raises
    ------
    ValueError
        When Stable-Baselines3 is not installed (the ``rl`` extra).
    AttributeError
        For a name Stable-Baselines3 does not have.
    """
    try:
        import stable_baselines3
    except ImportError:
        raise ValueError("sb3 policies need Stable-Baselines3: pip install "
                         "'momentum-highway[rl]'") from None
    return getattr(stable_baselines3, algo.upper())


def load_policy(spec: PolicySpec, env) -> Callable[[Any], Any]:
    """``policy(observation) -> action`` for ``env`` (the one the episode runs in).

    ``random`` samples ``env.action_space`` (seed it at each reset); ``idm`` returns the
    space's sample too, which the IDM ego ignores. The actions of a model or a function are
    checked against the action space at every step (``rl.checks.checked_policy``): an
    action that is not one is an error naming the policy and the step, never turned into
    another action.

    Parameters
    ----------
    spec : PolicySpec
        The policy ([`parse_policy`][momentum_highway.rl.policies.parse_policy]).
    env : gymnasium.Env
        The env the episodes run in ([`make_env`][momentum_highway.rl.envs.make_env]).

    Returns
    -------
    callable
        ``policy(observation) -> action``.

    Raises
    ------
    ValueError
        For a ``sb3`` spec without Stable-Baselines3 installed.
    """
    policy = raw_policy(spec, env)
    return policy if spec.kind in ("idm", "random") else checked_policy(policy, env, spec.label)


def raw_policy(spec: PolicySpec, env) -> Callable[[Any], Any]:
    """The policy of ``spec`` as it acts, its actions not yet checked.

    A ``sb3`` model is loaded on the CPU (torch limited to one thread) and acts
    deterministically.

    Parameters
    ----------
    spec : PolicySpec
        The policy ([`parse_policy`][momentum_highway.rl.policies.parse_policy]).
    env : gymnasium.Env
        The env the episodes run in; ``idm`` and ``random`` sample its action space.

    Returns
    -------
    callable
        ``policy(observation) -> action``.

    Raises
    ------
    ValueError
        For a ``sb3`` spec without Stable-Baselines3 installed.
    """
    if spec.kind in ("idm", "random"):
        return lambda _obs: env.action_space.sample()
    if spec.kind == "sb3":
        import torch

        torch.set_num_threads(1)
        model = sb3_class(spec.algo).load(spec.path, device="cpu")

        def act(obs):
            action, _state = model.predict(obs, deterministic=True)
            return action.item() if getattr(action, "ndim", 1) == 0 else action

        return act
    module, _, attr = spec.target.partition(":")
    return getattr(importlib.import_module(module), attr)
