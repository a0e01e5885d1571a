"""Callbacks from inside any highway-env env: at reset, once its scene is built, when it spawns
a vehicle during the episode, and after every simulation frame.

highway-env has no such extension points: ``AbstractEnv.reset`` builds the scene in ``_reset``
and observes it at once, ``_simulate`` steps the road ``simulation_frequency //
policy_frequency`` times per policy step, and ``IntersectionEnv.step`` spawns vehicles through
``_spawn_vehicle`` after those frames. [`scene_hooks`][momentum_highway.envs.wrappers.hooks.scene_hooks] installs the hooks once per env by
wrapping these methods on that env instance only (its class, and every other env, are
untouched):

* ``reset``: ``on_reset(seed)`` runs first, with the seed of the episode (None: not reseeded),
  before anything is built, so a wrapper's generator is seeded from reset's seed whichever
  object ``reset`` was called on (a wrapper, or ``env.unwrapped`` as ``check_env`` does);
* ``_reset``: ``on_scene()`` runs right after the env has built its scene, inside ``reset`` and
  before the first observation, so what the hooks change (a mass given, a refused vehicle
  removed) is what the agent first sees;
* ``_spawn_vehicle``, where the env has one: ``on_spawn(vehicle)`` runs on each vehicle the env
  creates; a hook returning False refuses it, and the vehicle leaves the road before it acts;
* every simulation frame: our envs (``MomentumEnv``) call their ``frame_hooks`` list; for a
  stock env the road's ``step`` is wrapped each time a scene is built (each reset makes a new
  road), so ``on_frame()`` runs after each ``road.step(dt)``, i.e. on simulated time whatever
  the policy frequency, and ``before_frame()`` runs at the start of ``road.step(dt)``: after
  ``road.act()`` has set every vehicle's action for the frame, before any vehicle moves.
"""

from __future__ import annotations

from collections.abc import Callable
from types import MethodType

import gymnasium as gym

__all__ = ["SceneHooks", "scene_hooks"]

_ATTRIBUTE = "momentum_scene_hooks"
"""Where the hooks of an env live: an attribute of the unwrapped env, shared by every wrapper."""


class SceneHooks:
    """The hook lists of one highway-env env; append callables to them.

    ``reset``: ``f(seed: int | None)``; ``scene``: ``f()``; ``spawn``: ``f(vehicle) -> bool``
    (False refuses the vehicle; later spawn hooks are not called for it); ``before_frame``
    and ``frame``: ``f()`` (``before_frame`` only on stock envs). Hooks run in the order they
    were added. Made by [`scene_hooks`][momentum_highway.envs.wrappers.hooks.scene_hooks],
    which installs them.

    Parameters
    ----------
    env : highway_env.envs.common.abstract.AbstractEnv
        The unwrapped env; its ``reset``, ``_reset``, ``_spawn_vehicle`` (if any) and road
        ``step`` are wrapped on this instance.
    """

    def __init__(self, env) -> None:
        self.env = env
        self.reset: list[Callable[[int | None], None]] = []
        self.scene: list[Callable[[], None]] = []
        self.spawn: list[Callable[[object], bool]] = []
        self.before_frame: list[Callable[[], None]] = []
        self.frame: list[Callable[[], None]] = []
        self._install()

    # --- installation -----------------------------------------------------------------------
    def _install(self) -> None:
        # Bound methods, not closures: ``copy.deepcopy`` of the env (highway-env's
        # ``simplify``, tree-search agents) rebinds them to the copy, whose hooks are copied too.
        env = self.env
        env.reset = MethodType(_hooked_reset, env)
        env._reset = MethodType(_hooked_build, env)
        if callable(getattr(env, "_spawn_vehicle", None)):
            env._spawn_vehicle = MethodType(_hooked_spawn, env)
        frame_hooks = getattr(env, "frame_hooks", None)
        if isinstance(frame_hooks, list):
            # A MomentumEnv calls these after each frame (after its own control tick).
            frame_hooks.append(self.run_frame)
        self.hook_road()

    def hook_road(self) -> None:
        """Run the frame hooks around each step of the env's current road (stock envs; a
        new road is built at each reset)."""
        env, road = self.env, self.env.road
        if road is None or isinstance(getattr(env, "frame_hooks", None), list):
            return
        if getattr(road, _ATTRIBUTE, None) is not self:
            setattr(road, _ATTRIBUTE, self)
            road.step = MethodType(_hooked_road_step, road)

    # --- dispatch ---------------------------------------------------------------------------
    def accept(self, vehicle) -> bool:
        """Run the spawn hooks on a vehicle just added to the road; remove it if one refuses.

        Parameters
        ----------
        vehicle : highway_env.vehicle.kinematics.Vehicle
            The vehicle the env has just created.

        Returns
        -------
        bool
            False if a hook refused it (it is then off the road).
        """
        for hook in list(self.spawn):
            if not hook(vehicle):
                road = self.env.road
                if any(v is vehicle for v in road.vehicles):
                    road.vehicles.remove(vehicle)
                return False
        return True

    def run_before_frame(self) -> None:
        """Run the ``before_frame`` hooks."""
        for hook in list(self.before_frame):
            hook()

    def run_frame(self) -> None:
        """Run the ``frame`` hooks."""
        for hook in list(self.frame):
            hook()


def _hooked_reset(env, *, seed: int | None = None, options: dict | None = None):
    hooks = getattr(env, _ATTRIBUTE)
    for hook in list(hooks.reset):
        hook(seed)
    return type(env).reset(env, seed=seed, options=options)


def _hooked_build(env) -> None:
    type(env)._reset(env)
    hooks = getattr(env, _ATTRIBUTE)
    hooks.hook_road()  # a new road each reset
    for hook in list(hooks.scene):
        hook()


def _hooked_spawn(env, *args, **kwargs):
    vehicle = type(env)._spawn_vehicle(env, *args, **kwargs)
    return vehicle if vehicle is None or getattr(env, _ATTRIBUTE).accept(vehicle) else None


def _hooked_road_step(road, dt: float) -> None:
    hooks = getattr(road, _ATTRIBUTE)
    if hooks.before_frame:
        hooks.run_before_frame()
    type(road).step(road, dt)
    hooks.run_frame()


def scene_hooks(env: gym.Env) -> SceneHooks:
    """The [`SceneHooks`][momentum_highway.envs.wrappers.hooks.SceneHooks] of an env,
    installed on first use.

    Parameters
    ----------
    env : gymnasium.Env
        A highway-env env, possibly wrapped.

    Returns
    -------
    SceneHooks
        The hooks of ``env.unwrapped`` (the same object at every call).

    Raises
    ------
    ValueError
        If ``env`` is not a highway-env env.
    """
    base = env.unwrapped
    hooks = getattr(base, _ATTRIBUTE, None)
    if hooks is None:
        if not hasattr(base, "_reset") or not hasattr(base, "road"):
            raise ValueError(f"env must be a highway-env env (got {type(base).__name__})")
        hooks = SceneHooks(base)
        setattr(base, _ATTRIBUTE, hooks)
    return hooks
