"""Policy specs of ``evaluate``: who drives the ego.

* ``idm``: highway-env's own IDM/MOBIL (:class:`~momentum_highway.rl.envs.IDMEgo`); the actions
  passed are ignored;
* ``random``: ``action_space.sample()``, the action space seeded with the episode's seed;
* ``sb3:ALGO:PATH``: a saved Stable-Baselines3 model (``ALGO`` one of :data:`SB3_ALGOS`, case
  free; ``PATH`` its ``.zip``), deterministic actions (``model.predict(obs,
  deterministic=True)``); needs the ``rl`` extra;
* ``module:callable``: any importable function from observation to action
  (``mypkg.policies:keep_lane``).

:func:`parse_policy` checks a spec without loading anything heavy and says in one line what is
wrong; :func:`load_policy` makes the callable.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from momentum_highway.resultio import FileDigest

__all__ = ["POLICY_FORMS", "SB3_ALGOS", "PolicySpec", "load_policy", "parse_policy"]

#: Stable-Baselines3 algorithms a ``sb3:`` spec may name (lower case).
SB3_ALGOS: tuple[str, ...] = ("a2c", "dqn", "ppo", "sac", "td3", "ddpg")

POLICY_FORMS = "idm, random, sb3:ALGO:PATH (ALGO one of " + "|".join(SB3_ALGOS) + \
    "), or module:callable"


@dataclass(frozen=True)
class PolicySpec:
    """A parsed policy spec: ``kind`` (idm, random, sb3, callable) and its parts."""

    kind: str
    algo: str | None = None
    path: str | None = None
    target: str | None = None

    @property
    def label(self) -> str:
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
        return cls(obj["kind"], obj.get("algo"), obj.get("path"), obj.get("target"))


def parse_policy(text: str) -> PolicySpec:
    """The spec ``text`` as a :class:`PolicySpec`, or a one-line ValueError."""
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
    return PolicySpec("callable", target=text)


def _sb3_class(algo: str):
    try:
        import stable_baselines3
    except ImportError:
        raise ValueError("sb3 policies need Stable-Baselines3: pip install "
                         "'momentum-highway[rl]'") from None
    return getattr(stable_baselines3, algo.upper())


def load_policy(spec: PolicySpec, env) -> Callable[[Any], Any]:
    """``policy(observation) -> action`` for ``env`` (the one the episode runs in).

    ``random`` samples ``env.action_space`` (seed it at each reset); ``idm`` returns the
    space's sample too, which the IDM ego ignores.
    """
    if spec.kind in ("idm", "random"):
        return lambda _obs: env.action_space.sample()
    if spec.kind == "sb3":
        import torch

        torch.set_num_threads(1)
        model = _sb3_class(spec.algo).load(spec.path, device="cpu")

        def act(obs):
            action, _state = model.predict(obs, deterministic=True)
            return action.item() if getattr(action, "ndim", 1) == 0 else action

        return act
    module, _, attr = spec.target.partition(":")
    return getattr(importlib.import_module(module), attr)
