"""``MomentumAccessGate``: the paper's ergodic access control (Level 1) where a task spawns."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from momentum_highway.controllers.access import ErgodicAccessController
from momentum_highway.envs.wrappers.base import MomentumWrapper
from momentum_highway.envs.wrappers.layer import check_seed, part_rng
from momentum_highway.physics import max_momentum
from momentum_highway.scenarios import COMBINED_ACCESS, AccessControlConfig

__all__ = ["GATE_STREAM", "MomentumAccessGate", "SpawnGate"]

GATE_STREAM = 3
"""Stream of the episode's seed that the admission draws come from (see ``layer.part_rng``)."""


class SpawnGate:
    """An ``ErgodicAccessController`` deciding on vehicles as the env creates them.

    A vehicle must be admitted or refused the moment it appears (a refused one never acts),
    while the controller advances once per control period with that period's arrivals. So a
    request draws its uniform u and is decided at once as u < p_class(pi), pi being the
    controller output the next step uses (``current_pi``, unchanged until the step); at the
    period's tick ``step_batch`` advances the controller with those same uniforms, which gives
    the same decisions, and they are checked to agree.

    Parameters
    ----------
    access : AccessControlConfig
        The controller, classes and logistic functions
        ([`AccessControlConfig`][momentum_highway.scenarios.AccessControlConfig]).
    seed : int or None
        Seed of the admission draws (>= 0); None seeds from fresh OS entropy until reset gives
        one.

    Raises
    ------
    ValueError
        If ``access`` is not an ``AccessControlConfig`` or ``seed`` is not None or an
        integer >= 0.
    """

    def __init__(self, access: AccessControlConfig, seed: int | None) -> None:
        if not isinstance(access, AccessControlConfig):
            raise ValueError("access must be a momentum_highway.scenarios.AccessControlConfig "
                             f"(got {access!r})")
        self.config = access
        self.period = access.period
        self.controller = ErgodicAccessController.from_config(access)
        self.names = self.controller.classes.names
        self.reseed(check_seed("seed", seed))
        self.begin_episode()

    def reseed(self, seed: int | None) -> None:
        """Seed the admission draws.

        Parameters
        ----------
        seed : int or None
            Reset's seed (>= 0), on the gate's own stream (``GATE_STREAM``); None: fresh OS
            entropy.
        """
        self.rng = part_rng(seed, GATE_STREAM)

    def begin_episode(self) -> None:
        """Reset the controller and the counts since reset (a new episode)."""
        self.controller.reset()
        self._pending: list[tuple[float, float, bool]] = []  # (rho_max, u, admitted)
        n = self.controller.n_classes
        self.requested = np.zeros(n, dtype=int)
        self.admitted = np.zeros(n, dtype=int)

    @property
    def pending(self) -> int:
        """Requests decided since the last tick, which the next controller step will count."""
        return len(self._pending)

    @staticmethod
    def decided(vehicle) -> bool:
        """Whether the gate has already decided on a vehicle.

        Parameters
        ----------
        vehicle : highway_env.vehicle.kinematics.Vehicle
            Any vehicle.

        Returns
        -------
        bool
            True if it carries an ``admitted`` decision.
        """
        return hasattr(vehicle, "admitted")

    def request(self, vehicle) -> bool:
        """Classify a vehicle by its maximum momentum and admit it or not.

        rho_max = m min(v_max, lane limit) (kg m/s) gives its class; it is admitted when its
        uniform draw u < p_class(pi). The vehicle gets ``momentum_class`` and ``admitted``.

        Parameters
        ----------
        vehicle : highway_env.vehicle.kinematics.Vehicle
            A vehicle with a ``mass`` (kg) and ``v_max`` (m/s), on its lane.

        Returns
        -------
        bool
            Whether it is admitted.
        """
        limit = vehicle.lane.speed_limit if vehicle.lane.speed_limit is not None else np.inf
        rho = float(max_momentum(vehicle.mass, vehicle.v_max, limit))
        cls = int(self.controller.classes.classify(rho))
        u = float(self.rng.random())
        admitted = bool(u < self.controller.probabilities(self.controller.current_pi)[cls])
        self._pending.append((rho, u, admitted))
        vehicle.momentum_class, vehicle.admitted = cls, admitted
        self.requested[cls] += 1
        self.admitted[cls] += admitted
        return admitted

    def tick(self) -> None:
        """One controller step with the arrivals decided since the last tick."""
        rho = np.array([p[0] for p in self._pending], dtype=float)
        u = np.array([p[1] for p in self._pending], dtype=float)
        decided = np.array([p[2] for p in self._pending], dtype=bool)
        admitted = self.controller.step_batch(rho, np.ones(rho.size, bool), u)
        if not np.array_equal(admitted, decided):
            raise RuntimeError("access gate: the controller step disagrees with the decisions "
                               "taken at spawn (pi changed between them)")
        self._pending = []

    def info(self) -> dict:
        """The gate's entries of ``info["momentum"]``.

        Returns
        -------
        dict
            ``requested``, ``admitted``, ``refused`` (class name -> count since reset) and
            ``pi`` (the controller output the next decision uses).
        """
        refused = self.requested - self.admitted
        return {
            "requested": dict(zip(self.names, self.requested.tolist(), strict=True)),
            "admitted": dict(zip(self.names, self.admitted.tolist(), strict=True)),
            "refused": dict(zip(self.names, refused.tolist(), strict=True)),
            "pi": float(self.controller.current_pi),
        }


class MomentumAccessGate(MomentumWrapper):
    """The ergodic access gate at the places a highway-env task creates vehicles.

    Every vehicle the task creates, except the agent's, asks for access: the ones built at reset
    (every task; they all reach the gate at t = 0) and, in tasks that spawn during the episode
    (``intersection-v0``'s ``_spawn_vehicle``), each new one when it appears. It is classified
    by rho_max = mass x min(v_max, its lane's speed limit) with ``access.class_boundaries`` and
    admitted with the logistic probability of its class at the controller's pi; a refused
    vehicle is removed before it acts (it takes "the alternative road": it never enters this
    task). The lag controller and the moving-average filter advance once per ``access.period``
    s of simulated time, towards ``access.reference_veh_per_min`` admitted vehicles per minute.
    Admission draws use the wrapper's own generator (``seed``: None or an integer >= 0, then
    reset's seed).

    Masses come from [`MassAssignment`][momentum_highway.envs.wrappers.mass.MassAssignment] on the same env. ``info["momentum"]`` gains
    ``requested``, ``admitted`` and ``refused`` (per class name, since reset) and ``pi``.

    Parameters
    ----------
    env : gymnasium.Env
        A highway-env task (any id), possibly wrapped.
    access : AccessControlConfig
        The controller, classes and logistic functions
        ([`AccessControlConfig`][momentum_highway.scenarios.AccessControlConfig]); the combined
        study's by default.
    seed : int or None
        Seed of the admission draws (>= 0); None takes reset's seed.
    risk_weight : float
        Weight (>= 0) of the agent's momentum risk subtracted from the reward, per m/s * s.

    Raises
    ------
    ValueError
        For a negative seed or risk weight.

    Examples
    --------
    >>> import gymnasium as gym
    >>> import highway_env  # noqa: F401
    >>> from momentum_highway.envs.wrappers import MassAssignment
    >>> env = MomentumAccessGate(MassAssignment(gym.make("highway-fast-v0")), seed=0)
    >>> _, info = env.reset(seed=0)
    >>> "momentum" in info
    True
    >>> env.close()
    """

    def __init__(self, env: gym.Env, access: AccessControlConfig = COMBINED_ACCESS,
                 seed: int | None = None, *, risk_weight: float = 0.0) -> None:
        self.gate = SpawnGate(access, seed)
        super().__init__(env, risk_weight=risk_weight, access=access, seed=seed)
        self.layer.plug("gate", self.gate, "MomentumAccessGate")
