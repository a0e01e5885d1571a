"""``MassAssignment``: every vehicle a highway-env task creates gets a kind from a fleet."""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
from highway_env.vehicle.graphics import VehicleGraphics

from momentum_highway.envs.vehicle import attach_kind
from momentum_highway.envs.wrappers.base import MomentumWrapper
from momentum_highway.envs.wrappers.layer import check_seed, part_rng, task_name
from momentum_highway.vehicles import COMBINED_FLEET, KINDS, Fleet, VehicleKind, get_kind

__all__ = ["EGO_FROM_FLEET", "AgentKinds", "KindAssigner", "MassAssignment", "resolve_ego_kind"]

MASS_STREAM = 1
"""Stream of the episode's seed that the kinds are drawn from (see ``layer.part_rng``)."""

EGO_FROM_FLEET = "fleet"
"""``ego_kind`` value that draws an agent's kind from the fleet like any other vehicle's."""

EgoKind = VehicleKind | str


def _one_kind(ego_kind: object, name: str) -> VehicleKind | None:
    """A kind, a kind name or ``"fleet"`` (None: drawn from the fleet)."""
    if isinstance(ego_kind, VehicleKind):
        return ego_kind
    if ego_kind == EGO_FROM_FLEET:
        return None
    if isinstance(ego_kind, str):
        try:
            return get_kind(ego_kind)
        except ValueError:
            pass
    raise ValueError(f"{name} must be a VehicleKind, {EGO_FROM_FLEET!r} or one of "
                     f"{sorted(KINDS)} (got {ego_kind!r})")


class AgentKinds:
    """The kinds of the controlled vehicles: one for all of them, or one per agent in order.

    Parameters
    ----------
    kinds : tuple of VehicleKind or None
        ``kinds[i]`` is agent i's kind (None: drawn from the fleet); with ``per_agent`` False
        the single entry applies to every controlled vehicle, whatever their number.
    per_agent : bool
        Whether ``kinds`` gives one kind per controlled vehicle.
    """

    def __init__(self, kinds: tuple[VehicleKind | None, ...], per_agent: bool) -> None:
        self.kinds = kinds
        self.per_agent = per_agent

    def of(self, agent: int) -> VehicleKind | None:
        """One agent's kind.

        Parameters
        ----------
        agent : int
            The agent's index among the controlled vehicles.

        Returns
        -------
        VehicleKind or None
            Its kind; None: drawn from the fleet.
        """
        return self.kinds[agent] if self.per_agent else self.kinds[0]

    def check_count(self, n_agents: int, task: str) -> None:
        """Refuse a per-agent sequence whose length is not the number of controlled vehicles.

        Parameters
        ----------
        n_agents : int
            The task's number of controlled vehicles.
        task : str
            The task's name, for the message.

        Raises
        ------
        ValueError
            If one kind per agent was given, and not ``n_agents`` of them.
        """
        if self.per_agent and len(self.kinds) != n_agents:
            raise ValueError(f"ego_kind gives {len(self.kinds)} kinds but {task} has {n_agents} "
                             "controlled vehicles (config 'controlled_vehicles'); give one kind "
                             "per controlled vehicle, or one kind (or 'fleet') for all")


def resolve_ego_kind(ego_kind: EgoKind | Sequence[EgoKind]) -> AgentKinds:
    """The agents' kinds of ``MassAssignment``'s ``ego_kind``.

    Parameters
    ----------
    ego_kind : VehicleKind, str or sequence of those
        A kind, a kind name or ``"fleet"`` for every agent, or a non-empty sequence of those,
        one per controlled vehicle (multi-agent tasks).

    Returns
    -------
    AgentKinds
        The kinds ([`AgentKinds`][momentum_highway.envs.wrappers.mass.AgentKinds]).

    Raises
    ------
    ValueError
        For anything else (an unknown kind name, an empty sequence).
    """
    if isinstance(ego_kind, (VehicleKind, str)):
        return AgentKinds((_one_kind(ego_kind, "ego_kind"),), per_agent=False)
    if isinstance(ego_kind, Sequence) and len(ego_kind) > 0:
        return AgentKinds(tuple(_one_kind(k, f"ego_kind[{i}]") for i, k in enumerate(ego_kind)),
                          per_agent=True)
    raise ValueError(f"ego_kind must be a VehicleKind, {EGO_FROM_FLEET!r}, one of "
                     f"{sorted(KINDS)}, or a non-empty sequence of those, one per controlled "
                     f"vehicle (got {ego_kind!r})")


class KindAssigner:
    """Draws each new vehicle's kind from a fleet, in the order the env creates them, and keeps
    every vehicle drawn in its kind's colour.

    Parameters
    ----------
    fleet : Fleet
        The kinds and their shares ([`Fleet`][momentum_highway.vehicles.Fleet]).
    ego_kinds : AgentKinds
        The controlled vehicles' kinds.
    seed : int or None
        Seed of the draws (>= 0), on the kinds' own stream (``MASS_STREAM``); None: fresh OS
        entropy until reset gives one.
    """

    def __init__(self, fleet: Fleet, ego_kinds: AgentKinds, seed: int | None) -> None:
        self.fleet = fleet
        self.ego_kinds = ego_kinds
        self.reseed(seed)

    @property
    def heaviest_mass(self) -> float:
        """The mass of the fleet's heaviest kind, kg (the kind ``mass_misreport`` concerns)."""
        cached = getattr(self, "_heaviest", None)
        if cached is None or cached[0] is not self.fleet:
            cached = self._heaviest = (self.fleet, float(self.fleet.masses.max()))
        return cached[1]

    def reseed(self, seed: int | None) -> None:
        """Seed the draws.

        Parameters
        ----------
        seed : int or None
            Reset's seed (>= 0); None: fresh OS entropy.
        """
        self.rng = part_rng(seed, MASS_STREAM)

    def begin_episode(self) -> None:
        """Nothing to forget: the kinds live on the vehicles, which are new each episode."""

    def assign(self, vehicle, agent: int | None) -> None:
        """A kind for a vehicle unless it has one; then its colour, whatever highway-env did
        to it.

        A vehicle that has a mass but no kind of ours is left alone. A new kind also caps the
        vehicle's speed and target speed at the kind's ``v_max``.

        Parameters
        ----------
        vehicle : highway_env.vehicle.kinematics.Vehicle
            Any vehicle on the road.
        agent : int or None
            Its index among the controlled vehicles; None for traffic.
        """
        kind = getattr(vehicle, "momentum_kind", None)
        if kind is None:
            if getattr(vehicle, "mass", None) is not None:
                return  # a mass from elsewhere: not ours to change
            kind = self.ego_kinds.of(agent) if agent is not None else None
            if kind is None:
                kind = self.fleet.kinds[self.fleet.sample(self.rng)]
            attach_kind(vehicle, kind)
            vehicle.momentum_kind = kind
            # A vehicle neither drives nor wants to drive faster than its kind can: a 60 km/h
            # HGV placed at highway-v0's 25 m/s would otherwise brake hard on its first frame.
            vehicle.speed = min(vehicle.speed, kind.v_max)
            if getattr(vehicle, "target_speed", None) is not None:
                vehicle.target_speed = min(vehicle.target_speed, kind.v_max)
        # highway-env recolours vehicles on its own: RegulatedRoad (intersection-v0) sets
        # ``color = None`` on a vehicle that must yield and deletes the attribute once it may go,
        # parking sets its agent's; ``VehicleGraphics`` then falls back to its default colours.
        # Painting on every call (spawn, snapshot, render, and every frame of an env that
        # draws) undoes any of those before the next picture. An agent is drawn in highway-env's agent colour so it stays
        # recognisable, at its kind's size.
        vehicle.color = VehicleGraphics.EGO_COLOR if agent is not None else kind.color

    def assign_all(self, vehicles, agents: dict[int, int]) -> None:
        """[`assign`][momentum_highway.envs.wrappers.mass.KindAssigner.assign] on every vehicle
        of a frame, in order.

        Parameters
        ----------
        vehicles : list
            The vehicles (highway-env's ``road.vehicles``).
        agents : dict
            ``id(vehicle)`` -> index among the controlled vehicles, for each agent.
        """
        ego_color = VehicleGraphics.EGO_COLOR
        for vehicle in vehicles:
            kind = getattr(vehicle, "momentum_kind", None)
            agent = agents.get(id(vehicle))
            if kind is None:
                self.assign(vehicle, agent)
            else:  # assign's last line, for a vehicle that has its kind
                vehicle.color = ego_color if agent is not None else kind.color


class MassAssignment(MomentumWrapper):
    """Give every vehicle of a highway-env task a kind: mass, maximum speed, size and colour.

    Vehicles created at reset and those the task spawns later (``intersection-v0``) get a kind
    drawn from ``fleet`` with the wrapper's own generator, on its own stream of reset's seed
    (``seed``, None or an integer >= 0, seeds it until the first seeded reset): the same seed
    gives the same kinds, and the env's own random draws are untouched. Each vehicle then
    carries ``.kind``, ``.mass`` (kg) and ``.v_max`` (m/s), is drawn at its kind's size and
    colour in every frame, and never drives or aims faster than ``v_max``.

    ``ego_kind``: the agents' vehicles are vehicles too. By default each is a ``"car"``
    (highway-env draws and tunes its agents as cars), drawn in the agent colour. Give another
    kind or kind name for every controlled vehicle, ``"fleet"`` to draw each from the fleet
    like the others, or (multi-agent tasks, ``controlled_vehicles`` > 1) a sequence with one
    kind, name or ``"fleet"`` per controlled vehicle, in highway-env's order.

    Adds ``info["momentum"]`` (see [`layer`][momentum_highway.envs.wrappers.layer]) at reset
    and at every step: masses, kinds, speeds, ``v*`` as advice, dv exposure, running risks and
    the surrogate safety measures of every simulation frame.

    Parameters
    ----------
    env : gymnasium.Env
        A stock highway-env task (any id), possibly wrapped.
    fleet : Fleet
        The kinds and their shares ([`Fleet`][momentum_highway.vehicles.Fleet]); the combined
        study's by default.
    seed : int or None
        Seed of the kinds' draws (>= 0) until the first seeded reset; None: fresh OS entropy.
    ego_kind : VehicleKind, str or sequence of those
        The agents' kinds: a kind, a kind name or ``"fleet"`` for every controlled vehicle, or
        one per controlled vehicle.
    risk_weight : float
        Weight (>= 0) of the agents' momentum risk subtracted from the reward, per m/s * s.

    Raises
    ------
    ValueError
        For a fleet that is not a ``Fleet``, an unknown kind, a per-agent ``ego_kind`` of the
        wrong length, a bad seed or risk weight, a wrapper applied twice, or an env that is
        not a stock highway-env task.

    Examples
    --------
    >>> import gymnasium as gym
    >>> import highway_env  # noqa: F401
    >>> env = MassAssignment(gym.make("highway-fast-v0"), seed=0)
    >>> _, info = env.reset(seed=0)
    >>> vehicles = info["momentum"]["vehicles"]
    >>> bool((vehicles["mass"] > 0).all())
    True
    >>> env.close()
    """

    def __init__(self, env: gym.Env, fleet: Fleet = COMBINED_FLEET, seed: int | None = None,
                 ego_kind: EgoKind | Sequence[EgoKind] = "car", *,
                 risk_weight: float = 0.0) -> None:
        if not isinstance(fleet, Fleet):
            raise ValueError(f"fleet must be a momentum_highway.vehicles.Fleet (got {fleet!r})")
        ego_kinds = resolve_ego_kind(ego_kind)
        # A highway-env env builds a first scene in its constructor: its controlled vehicles
        # say how many agents there are (checked again at every reset).
        ego_kinds.check_count(len(getattr(env.unwrapped, "controlled_vehicles", ())),
                              task_name(env))
        self.kinds = KindAssigner(fleet, ego_kinds, check_seed("seed", seed))
        super().__init__(env, risk_weight=risk_weight, fleet=fleet, seed=seed, ego_kind=ego_kind)
        self.layer.plug("kinds", self.kinds, "MassAssignment")
