"""highway-env vehicles that carry a mass and a kind."""

from __future__ import annotations

from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

from momentum_highway.vehicles import VehicleKind

JAM_DISTANCE = 5.0
"""Bumper-to-bumper jam distance of the IDM (m); highway-env's 10 m centre gap for 5 m cars."""


def attach_kind(vehicle: Vehicle, kind: VehicleKind) -> Vehicle:
    """Give any highway-env vehicle the mass, kind, footprint and colour of ``kind``.

    Used for our IDM vehicles and for an RL agent's vehicle alike, so that every vehicle in
    our envs exposes ``.mass``, ``.kind`` and ``.v_max``.
    """
    vehicle.kind = kind.name
    vehicle.mass = float(kind.mass)
    vehicle.v_max = float(kind.v_max)
    vehicle.color = kind.color
    vehicle.LENGTH = kind.length
    vehicle.WIDTH = kind.width
    vehicle.diagonal = (kind.length**2 + kind.width**2) ** 0.5
    # The kinematic model clips speed at MAX_SPEED; a vehicle cannot beat its own maximum.
    vehicle.MAX_SPEED = max(float(kind.v_max), 0.0)
    return vehicle


class MomentumVehicle(IDMVehicle):
    """An IDM/MOBIL vehicle with a mass (kg), a kind and its own maximum speed (m/s).

    ``target_speed`` is the IDM desired speed; the speed controller writes v* into it once per
    control period. The IDM jam distance is measured bumper to bumper, so a 16.5 m HGV keeps
    the same 5 m standstill gap as a car (highway-env's centre-to-centre 10 m would overlap).
    """

    def __init__(self, road, position, heading: float = 0, speed: float = 0, *,
                 kind: VehicleKind, target_speed: float | None = None, route=None,
                 target_lane_index=None, enable_lane_change: bool = True,
                 timer: float | None = None) -> None:
        self.LENGTH = kind.length
        self.WIDTH = kind.width
        super().__init__(road, position, heading, speed, target_lane_index=target_lane_index,
                         target_speed=None, route=route,
                         enable_lane_change=enable_lane_change, timer=timer)
        attach_kind(self, kind)
        self.momentum_kind = kind
        # "or self.speed" in highway-env turns a 0 target into the current speed; be explicit.
        self.target_speed = float(kind.v_max if target_speed is None else target_speed)
        self.reference_speed = self.target_speed

    def act(self, action=None) -> None:
        if self.momentum_kind.v_max <= 0.0:
            # A stranded vehicle stands still; the IDM would creep towards a zero target.
            Vehicle.act(self, {"steering": 0.0, "acceleration": -self.speed})
            return
        super().act(action)

    def step(self, dt: float) -> None:
        # highway-env's IDM can brake through zero and reverse; a road vehicle stops instead.
        if self.action and self.speed + self.action["acceleration"] * dt < 0.0:
            self.action["acceleration"] = -self.speed / dt
        super().step(dt)

    @classmethod
    def create_from(cls, vehicle: MomentumVehicle) -> MomentumVehicle:
        v = cls(vehicle.road, vehicle.position, heading=vehicle.heading, speed=vehicle.speed,
                kind=vehicle.momentum_kind, target_speed=vehicle.target_speed,
                route=vehicle.route, target_lane_index=vehicle.target_lane_index,
                timer=getattr(vehicle, "timer", None))
        return v

    flyover_from_x: float | None = None
    """World x from which this vehicle drives on a grade-separated road (None: never)."""

    @property
    def level(self) -> int:
        """0 on the ground, 1 on a fly-over; vehicles collide only on the same level."""
        x0 = self.flyover_from_x
        # By the front bumper: a long HGV's nose turns onto the fly-over before its centre.
        return int(x0 is not None and self.position[0] + self.LENGTH / 2 >= x0)

    def handle_collisions(self, other, dt: float = 0) -> None:
        if self.level != getattr(other, "level", 0):
            return
        super().handle_collisions(other, dt)

    def desired_gap(self, ego_vehicle: Vehicle, front_vehicle: Vehicle = None,
                    projected: bool = True) -> float:
        gap = super().desired_gap(ego_vehicle, front_vehicle, projected)
        # Replace the fixed centre-gap jam term by the bumper gap plus both half lengths.
        front_length = getattr(front_vehicle, "LENGTH", Vehicle.LENGTH)
        return gap - self.DISTANCE_WANTED + JAM_DISTANCE + (ego_vehicle.LENGTH + front_length) / 2
