"""highway-env vehicles that carry a mass and a kind.

Besides the mass, `MomentumVehicle` changes four things in highway-env's (1.12) lateral
behaviour, all for one reason: highway-env's lane change is tuned for 5 m cars, and with
16.5 m HGVs among them its traffic collided (4-8 collisions, 8-16 crashed vehicles, per
simulated hour of the combined study's scenario A, every one involving an HGV: changing lanes,
swaying in its lane, or cut in on by a car), while the paper's SUMO traffic has none. The IDM
and MOBIL's incentive are unchanged. What was measured, and what each override does:

1. **Heading of a lane change** (``steering_control``, `MomentumVehicle.max_heading`).
   highway-env steers with a lateral speed of ``KP_LATERAL`` x the lateral offset (6.7 m/s
   for one 4 m lane) and a heading of arcsin(lateral speed / speed), clipped only at pi/4:
   0.5 rad at 50 km/h. The body turns about its centre, so at heading h it covers
   L sin h + W cos h of lateral road (length L, width W): an HGV at 0.25 rad (the crashes had
   0.1-0.3 rad) covers 6.6 m, more than 1.5 lanes, with its nose deep in the target lane
   while its tail is still deep in its own; at 40 km/h its nose overshoots the target lane's
   far line by 1.2 m. The heading is capped at `max_lane_change_heading` (0.0886 rad
   for an HGV, 0.51 rad for a car, pi/4 for a motorcycle), the largest heading at which the
   body covers at most one lane width: while its centre moves from one lane centre to the
   next no corner crosses the outer line of either lane. The slower lateral motion also gives
   highway-env's abort of a lane change (another vehicle entering the same lane) time to act.
2. **Lateral gain at low speed** (`MomentumVehicle.lateral_gain`). The kinematic model
   slides the centre sideways by the slip angle, arcsin(L/2 / speed x heading rate): for a
   long, slow vehicle that dominates the lateral motion, and at the gate envs' 5 Hz the
   lateral loop is unstable below L x KP_LATERAL / 2 / (1 + KP_LATERAL dt / 2): 42 km/h for an
   HGV, which then sways +-0.7 m for ever (on alt, two HGVs side by side touched). The gain is
   capped at speed / L, which halves that loop gain: stable at any speed for 5 Hz and above.
3. **MOBIL's safety criterion** (``mobil``). highway-env measures gaps centre to centre and its
   desired gap d0 + vT + v dv / (2 sqrt(ab)) has no floor, so a faster vehicle right alongside
   (bodies overlapping) passes as a "safe" new leader (Treiber's IDM floors s* at s0). And a
   vehicle counts on a lane only while that lane is its current or target lane: once a long
   vehicle's centre has crossed the lane line its rear, still up to 2 m into the lane it left,
   is invisible to the vehicles deciding to move there; nor does a vehicle see one that picked
   the same target lane from its other side in the same frame (MOBIL timers run in lockstep,
   so that happens). Before MOBIL runs, the lane change is refused when the bumper gap to a
   vehicle in the target lane, or to one beside it whose body reaches into it or who is
   entering it, is below ``JAM_DISTANCE``, or when such a vehicle beside the lane would need
   (or impose) more braking than MOBIL's own limit.
4. **Lane lookup** (``on_state_update``). highway-env re-assigns a vehicle every frame to the
   lane of the whole network that is closest in position plus heading; just past the fork a
   vehicle heading right in a lane change is closer, by heading, to alt's lanes (12 degrees)
   than to main's, and was re-assigned to alt while driving on main (and alt vehicles to main):
   it then follows no leader on main and drops out of main's speed control. The lookup is
   restricted to the roads the vehicle can be on: its current and target road and its route
   (or, without a route, the roads that follow its target road).
"""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

from momentum_highway.actuation import actuated_acceleration
from momentum_highway.highway_params import (
    IDM_CONSTANTS,
    JAM_DISTANCE,
    STOCK_MAX_HEADING,
    max_lane_change_heading,
)
from momentum_highway.vehicles import VehicleKind

# The IDM/MOBIL constants, the jam distance and the heading cap are highway-env's numbers
# (momentum_highway.highway_params, checked against its classes by the tests), imported here
# where the highway engine's vehicles use them.
__all__ = ["IDM_CONSTANTS", "JAM_DISTANCE", "STOCK_MAX_HEADING", "MomentumVehicle",
           "attach_kind", "max_lane_change_heading"]


def attach_kind(vehicle: Vehicle, kind: VehicleKind) -> Vehicle:
    """Give any highway-env vehicle the mass, kind, footprint and colour of ``kind``.

    Used for our IDM vehicles and for an RL agent's vehicle alike, so that every vehicle in
    our envs exposes ``.mass``, ``.kind`` and ``.v_max``.

    Parameters
    ----------
    vehicle : highway_env.vehicle.kinematics.Vehicle
        Any highway-env vehicle; changed in place.
    kind : VehicleKind
        The kind ([`VehicleKind`][momentum_highway.vehicles.VehicleKind]): ``kind`` (its
        name), ``mass`` (kg), ``v_max`` (m/s, also the kinematic ``MAX_SPEED``), colour,
        ``LENGTH`` and ``WIDTH`` (m) are set.

    Returns
    -------
    highway_env.vehicle.kinematics.Vehicle
        ``vehicle`` itself.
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


def _lateral_extent(vehicle: Vehicle, lane) -> tuple[float, float]:
    """(min, max) lateral coordinate on ``lane`` of the corners of ``vehicle``'s body."""
    lat = [lane.local_coordinates(p)[1] for p in vehicle.polygon()[:-1]]
    return min(lat), max(lat)


class MomentumVehicle(IDMVehicle):
    """An IDM/MOBIL vehicle with a mass (kg), a kind and its own maximum speed (m/s).

    ``target_speed`` is the IDM desired speed; the speed controller writes ``v*`` into it once per
    control period. The IDM jam distance is measured bumper to bumper, so a 16.5 m HGV keeps
    the same 5 m standstill gap as a car (highway-env's centre-to-centre 10 m would overlap).
    Lane changes are geometry-aware (see the module docstring): a length-dependent heading
    cap, a lateral gain that keeps long, slow vehicles stable, a MOBIL safety check that sees
    bodies rather than centres, and a lane lookup along the route.

    Parameters
    ----------
    road : highway_env.road.road.Road
        The road it drives on.
    position : array_like
        Its centre, m (world coordinates).
    heading : float, default 0
        rad.
    speed : float, default 0
        m/s.
    kind : VehicleKind
        Its kind: mass, maximum speed, footprint, colour
        ([`attach_kind`][momentum_highway.envs.vehicle.attach_kind]).
    target_speed : float, optional
        The IDM desired speed, m/s; default the kind's ``v_max``.
    route : list, optional
        highway-env's route (lane indices).
    target_lane_index : tuple, optional
        highway-env's target lane.
    enable_lane_change : bool, default True
        MOBIL lane changes on.
    timer : float, optional
        highway-env's lane-change timer, s.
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
        """highway-env's IDM/MOBIL decision; a kind with ``v_max = 0`` brakes to a standstill.

        Parameters
        ----------
        action : dict or str, optional
            Passed to highway-env's ``IDMVehicle.act`` (which ignores it).
        """
        if self.momentum_kind.v_max <= 0.0:
            # A stranded vehicle stands still; the IDM would creep towards a zero target.
            Vehicle.act(self, {"steering": 0.0, "acceleration": -self.speed})
            return
        super().act(action)

    #: how the speed controller's v* acts on this vehicle (``momentum_highway.actuation``);
    #: under ``target`` it is only the IDM's desired speed (``target_speed``)
    speed_actuation: str = "target"
    #: the v* the actuation bounds the speed with (NaN: no advice in force)
    actuated_reference: float = float("nan")

    def step(self, dt: float) -> None:
        """One kinematic step; the acceleration is bounded by the actuation, and never reverses.

        Under ``cap`` or ``hold`` the command is bounded by ``actuated_reference``
        ([`actuated_acceleration`][momentum_highway.actuation.actuated_acceleration]); a
        command that would take the speed below 0 stops the vehicle instead.

        Parameters
        ----------
        dt : float
            The frame's length, s.
        """
        if self.action and self.speed_actuation != "target":
            self.action["acceleration"] = float(actuated_acceleration(
                self.speed_actuation, self.action["acceleration"], self.speed,
                self.actuated_reference, dt, decel_limit=-self.COMFORT_ACC_MIN,
                accel_limit=self.COMFORT_ACC_MAX))
        # highway-env's IDM can brake through zero and reverse; a road vehicle stops instead.
        if self.action and self.speed + self.action["acceleration"] * dt < 0.0:
            self.action["acceleration"] = -self.speed / dt
        super().step(dt)

    @classmethod
    def create_from(cls, vehicle: MomentumVehicle) -> MomentumVehicle:
        """A copy of ``vehicle`` (highway-env's history and prediction use it).

        Parameters
        ----------
        vehicle : MomentumVehicle
            The vehicle to copy: position, heading, speed, kind, target speed, route, target
            lane and timer.

        Returns
        -------
        MomentumVehicle
        """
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
        """highway-env's collision check, only with a vehicle on the same level.

        See [`level`][momentum_highway.envs.vehicle.MomentumVehicle.level].

        Parameters
        ----------
        other : highway_env.vehicle.kinematics.Vehicle
            The other vehicle.
        dt : float, default 0
            The frame's length, s.
        """
        if self.level != getattr(other, "level", 0):
            return
        super().handle_collisions(other, dt)

    def desired_gap(self, ego_vehicle: Vehicle, front_vehicle: Vehicle = None,
                    projected: bool = True) -> float:
        """The IDM's desired centre gap, with a bumper-to-bumper jam distance.

        highway-env's fixed centre gap ``DISTANCE_WANTED`` is replaced by ``JAM_DISTANCE``
        plus both half lengths.

        Parameters
        ----------
        ego_vehicle : highway_env.vehicle.kinematics.Vehicle
            The follower.
        front_vehicle : highway_env.vehicle.kinematics.Vehicle, optional
            The leader (default length highway-env's, 5 m, when it has none).
        projected : bool, default True
            As highway-env's: the closing speed projected on the follower's direction.

        Returns
        -------
        float
            The desired gap, m, centre to centre.
        """
        gap = super().desired_gap(ego_vehicle, front_vehicle, projected)
        # Replace the fixed centre-gap jam term by the bumper gap plus both half lengths.
        front_length = getattr(front_vehicle, "LENGTH", Vehicle.LENGTH)
        return gap - self.DISTANCE_WANTED + JAM_DISTANCE + (ego_vehicle.LENGTH + front_length) / 2

    # --- lateral control -----------------------------------------------------------------
    def max_heading(self, lane=None) -> float:
        """Cap of the lane-change heading (rad) on ``lane``.

        [`max_lane_change_heading`][momentum_highway.envs.vehicle.max_lane_change_heading] of
        the body and the lane's width where the vehicle is.

        Parameters
        ----------
        lane : highway_env.road.lane.AbstractLane, optional
            The lane (its width where the vehicle is); default the vehicle's own.

        Returns
        -------
        float
            rad.
        """
        lane = lane or self.lane
        half = 0.5 * lane.width_at(lane.local_coordinates(self.position)[0])
        return max_lane_change_heading(self.LENGTH, self.WIDTH, half)

    def lateral_gain(self) -> float:
        """Gain (1/s) from lateral offset to lateral speed: ``KP_LATERAL``, at most speed/LENGTH.

        Linearised on a straight lane, one frame dt of highway-env's cascade (heading gain
        k = KP_HEADING dt, 1 at 5 Hz; lateral gain a; rho = a L / (2 v), the slip term) maps
        (offset e, heading h) to  e' = e (1 - k rho) + h (v dt - k L / 2),
        h' = h (1 - k) - k a e / v.  Jury's test: stable iff 2 k rho < 4 - 2 k + k a dt and
        k rho < 2 - k + k a dt (and a dt < 1 + rho). At 5 Hz with a = KP_LATERAL that needs
        v > a L / (2 + a dt): 42 km/h for an HGV (12 km/h for a car). With a <= v / L, rho <=
        1/2 and both hold for every speed and every k <= 1 (5 Hz and faster). The heading
        command then is arcsin(offset / LENGTH): aim at the lane centre one vehicle length
        ahead. The limit speed / LENGTH binds for HGVs below 99 km/h, cars below 29 km/h,
        motorcycles below 13 km/h.
        """
        return min(self.KP_LATERAL, abs(self.speed) / self.LENGTH)

    def steering_control(self, target_lane_index) -> float:
        """highway-env 1.12's ``ControlledVehicle.steering_control`` with two changes: the
        lateral gain is `lateral_gain` instead of ``KP_LATERAL``, and the heading command
        is clipped at `max_heading` (length-dependent) instead of pi/4.

        The lateral speed of a lane change is therefore at most about speed x sin(cap): an HGV
        changes lanes at 1.0 m/s at 40 km/h and 3.2 m/s at 130 km/h (highway-env commands
        6.7 m/s for a 4 m offset at any speed).

        Parameters
        ----------
        target_lane_index : tuple
            highway-env's lane index ``(from, to, k)`` to steer to.

        Returns
        -------
        float
            The steering angle, rad, within ``MAX_STEERING_ANGLE``.
        """
        target_lane = self.road.network.get_lane(target_lane_index)
        lane_coords = target_lane.local_coordinates(self.position)
        lane_next_coords = lane_coords[0] + self.speed * self.TAU_PURSUIT
        lane_future_heading = target_lane.heading_at(lane_next_coords)
        lateral_speed_command = -self.lateral_gain() * lane_coords[1]
        heading_command = np.arcsin(
            np.clip(lateral_speed_command / utils.not_zero(self.speed), -1, 1))
        cap = self.max_heading(target_lane)
        heading_ref = lane_future_heading + np.clip(heading_command, -cap, cap)
        heading_rate_command = self.KP_HEADING * utils.wrap_to_pi(heading_ref - self.heading)
        slip_angle = np.arcsin(np.clip(
            self.LENGTH / 2 / utils.not_zero(self.speed) * heading_rate_command, -1, 1))
        steering_angle = np.arctan(2 * np.tan(slip_angle))
        return float(np.clip(steering_angle, -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))

    # --- lane-change decision -------------------------------------------------------------
    def mobil(self, lane_index) -> bool:
        """highway-env's MOBIL, after a geometric check of the target lane's gaps.

        Parameters
        ----------
        lane_index : tuple
            The candidate lane ``(from, to, k)``.

        Returns
        -------
        bool
            Change to it: there is room
            ([`lane_change_clear`][momentum_highway.envs.vehicle.MomentumVehicle.lane_change_clear])
            and MOBIL's own criteria hold.
        """
        if not self.lane_change_clear(lane_index):
            return False
        return super().mobil(lane_index)

    def lane_change_clear(self, lane_index) -> bool:
        """Is there room for this vehicle's body in the target lane ``lane_index``?

        Looked at: the nearest vehicles ahead and behind on the target lane (as MOBIL sees
        them: current or target lane there) and, on each lane beside the target lane, the
        nearest vehicles ahead and behind if their body reaches into the target lane (a long
        vehicle finishing a lane change) or if they have just chosen it as their own target
        (vehicles decide one after the other within a frame, MOBIL timers tick in lockstep, so
        two vehicles on either side of a lane often pick it in the same frame, and the lane
        membership the neighbour search uses is that of the frame's start). Refused if a bumper
        gap to any of them is below ``JAM_DISTANCE`` (IDM's s0, the gap IDM keeps at a
        standstill), or if such a vehicle beside the lane, ahead, would make this vehicle brake,
        or, behind, would have to brake, harder than MOBIL's ``LANE_CHANGE_MAX_BRAKING_IMPOSED``
        (MOBIL's own test for the new follower).

        Parameters
        ----------
        lane_index : tuple
            The candidate lane ``(from, to, k)``.

        Returns
        -------
        bool
            True when there is room.
        """
        network, road = self.road.network, self.road
        lane = network.get_lane(lane_index)
        s_self = lane.local_coordinates(self.position)[0]
        half_width = 0.5 * lane.width_at(s_self)
        on_lane = [v for v in road.neighbour_vehicles(self, lane_index) if v is not None]
        beside = []
        for side in network.side_lanes(lane_index):
            for v in road.neighbour_vehicles(self, side):
                if v is None or any(v is w for w in on_lane + beside):
                    continue
                entering = getattr(v, "target_lane_index", None) == lane_index
                lo, hi = _lateral_extent(v, lane)
                if entering or (lo < half_width and hi > -half_width):
                    beside.append(v)
        for v in on_lane + beside:
            ds = lane.local_coordinates(v.position)[0] - s_self
            if abs(ds) - 0.5 * (self.LENGTH + v.LENGTH) < JAM_DISTANCE:
                return False
        limit = -self.LANE_CHANGE_MAX_BRAKING_IMPOSED
        for v in beside:
            if lane.local_coordinates(v.position)[0] >= s_self:
                if self.acceleration(ego_vehicle=self, front_vehicle=v) < limit:
                    return False
            elif self.acceleration(ego_vehicle=v, front_vehicle=self) < limit:
                return False
        return True

    # --- lane lookup ------------------------------------------------------------------------
    def on_state_update(self) -> None:
        """highway-env's update of ``lane_index``, restricted to the roads this vehicle is on.

        highway-env searches the whole network; where two roads fork from one point the
        closest lane by position and heading can belong to the road the vehicle is not taking.
        """
        if not self.road:
            return
        if self.lane_index is None:
            super().on_state_update()
            return
        self.lane_index = self._closest_lane_on_route()
        self.lane = self.road.network.get_lane(self.lane_index)
        if self.road.record_history:
            self.history.appendleft(self.create_from(self))

    def _candidate_roads(self) -> list[tuple[str, str]]:
        graph = self.road.network.graph
        roads = [self.lane_index[:2]]
        target = self.target_lane_index[:2] if self.target_lane_index else roads[0]
        if target not in roads:
            roads.append(target)
        ahead = [tuple(r[:2]) for r in (self.route or []) if tuple(r[:2]) not in roads]
        if not ahead:
            # No known next road: any road that follows the target road.
            ahead = [(target[1], nxt) for nxt in graph.get(target[1], {})]
        roads.extend(r for r in ahead if r not in roads)
        return roads

    def _closest_lane_on_route(self):
        graph = self.road.network.graph
        best, best_d = None, np.inf
        for _from, _to in self._candidate_roads():
            for k, lane in enumerate(graph.get(_from, {}).get(_to, ())):
                d = lane.distance_with_heading(self.position, self.heading)
                if d < best_d:
                    best, best_d = (_from, _to, k), d
        return best if best is not None else self.road.network.get_closest_lane_index(
            self.position, self.heading)


for _name, _value in IDM_CONSTANTS.items():
    setattr(MomentumVehicle, _name, _value)
