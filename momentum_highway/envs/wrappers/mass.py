"""``MassAssignment``: every vehicle a highway-env task creates gets a kind from a fleet."""

from __future__ import annotations

import gymnasium as gym
from highway_env.vehicle.graphics import VehicleGraphics

from momentum_highway.envs.vehicle import attach_kind
from momentum_highway.envs.wrappers.base import MomentumWrapper
from momentum_highway.envs.wrappers.layer import part_rng
from momentum_highway.vehicles import COMBINED_FLEET, KINDS, Fleet, VehicleKind, get_kind

__all__ = ["EGO_FROM_FLEET", "KindAssigner", "MassAssignment", "resolve_ego_kind"]

MASS_STREAM = 1
"""Stream of the episode's seed that the kinds are drawn from (see ``layer.part_rng``)."""

EGO_FROM_FLEET = "fleet"
"""``ego_kind`` value that draws the agent's kind from the fleet like any other vehicle's."""


def resolve_ego_kind(ego_kind: VehicleKind | str) -> VehicleKind | None:
    """The kind of the agent's vehicle; None: drawn from the fleet."""
    if isinstance(ego_kind, VehicleKind):
        return ego_kind
    if ego_kind == EGO_FROM_FLEET:
        return None
    try:
        return get_kind(ego_kind) if isinstance(ego_kind, str) else None
    except ValueError:
        pass
    raise ValueError(f"ego_kind must be a VehicleKind, {EGO_FROM_FLEET!r} or one of "
                     f"{sorted(KINDS)} (got {ego_kind!r})")


class KindAssigner:
    """Draws each new vehicle's kind from a fleet, in the order the env creates them."""

    def __init__(self, fleet: Fleet, ego_kind: VehicleKind | None, seed: int | None) -> None:
        self.fleet = fleet
        self.ego_kind = ego_kind
        self.reseed(seed)

    def reseed(self, seed: int | None) -> None:
        self.rng = part_rng(seed, MASS_STREAM)

    def begin_episode(self) -> None:
        """Nothing to forget: the kinds live on the vehicles, which are new each episode."""

    def assign(self, vehicle, is_ego: bool) -> None:
        """A kind for ``vehicle`` unless it has one (then only its colour is kept up)."""
        if getattr(vehicle, "mass", None) is not None:
            kind = getattr(vehicle, "momentum_kind", None)
            if kind is not None and not hasattr(vehicle, "color") and not is_ego:
                # intersection-v0 deletes the colour of a vehicle that has finished yielding.
                vehicle.color = kind.color
            return
        if is_ego and self.ego_kind is not None:
            kind = self.ego_kind
        else:
            kind = self.fleet.kinds[self.fleet.sample(self.rng)]
        attach_kind(vehicle, kind)
        vehicle.momentum_kind = kind
        # A vehicle neither drives nor wants to drive faster than its kind can: a 60 km/h HGV
        # placed at highway-v0's 25 m/s would otherwise brake hard on its first frame.
        vehicle.speed = min(vehicle.speed, kind.v_max)
        if getattr(vehicle, "target_speed", None) is not None:
            vehicle.target_speed = min(vehicle.target_speed, kind.v_max)
        if is_ego:
            # Sized as its kind, but drawn in highway-env's agent colour so it stays recognisable.
            vehicle.color = VehicleGraphics.EGO_COLOR


class MassAssignment(MomentumWrapper):
    """Give every vehicle of a highway-env task a kind: mass, maximum speed, size and colour.

    Vehicles created at reset and those the task spawns later (``intersection-v0``) get a kind
    drawn from ``fleet`` with the wrapper's own generator, on its own stream of reset's seed
    (``seed`` seeds it until the first seeded reset): the same seed gives the same kinds, and
    the env's own random draws are untouched. Each vehicle then carries ``.kind``, ``.mass``
    (kg) and ``.v_max`` (m/s), is drawn at its kind's size and colour, and never drives or aims
    faster than ``v_max``.

    ``ego_kind``: the agent's vehicle is a vehicle too. By default it is a ``"car"`` (highway-env
    draws and tunes its agent as a car), drawn in the agent colour; give another kind or kind
    name, or ``"fleet"`` to draw it from the fleet like the others.

    Adds ``info["momentum"]`` (see ``momentum_highway.envs.wrappers.layer``) at reset and at
    every step: masses, kinds, speeds, v* as advice, dv exposure and running risks.
    """

    def __init__(self, env: gym.Env, fleet: Fleet = COMBINED_FLEET, seed: int | None = None,
                 ego_kind: VehicleKind | str = "car", *, risk_weight: float = 0.0) -> None:
        if not isinstance(fleet, Fleet):
            raise ValueError(f"fleet must be a momentum_highway.vehicles.Fleet (got {fleet!r})")
        self.kinds = KindAssigner(fleet, resolve_ego_kind(ego_kind), seed)
        super().__init__(env, risk_weight=risk_weight, fleet=fleet, seed=seed, ego_kind=ego_kind)
        self.layer.plug("kinds", self.kinds, "MassAssignment")
