"""Collision-free traffic in the highway-env engine (envs/vehicle.py, MomentumVehicle).

The fast tests pin each mechanism that made 16.5 m HGVs collide, on real highway-env roads
and vehicles, stepped at the gate envs' 5 Hz; the slow test runs one simulated hour.
"""

import gymnasium as gym
import numpy as np
import pytest
from highway_env.vehicle.behavior import IDMVehicle

import momentum_highway  # noqa: F401  (registers the envs)
from momentum_highway.envs.vehicle import MomentumVehicle, attach_kind, max_lane_change_heading
from momentum_highway.scenarios import COMBINED_NETWORK
from momentum_highway.units import kmh
from momentum_highway.vehicles import CAR, HGV

try:
    from momentum_highway.envs.momentum_road import MomentumRoad
    from momentum_highway.envs.networks import ALT, MAIN, gate_network, highway
except ImportError:  # the modules' names before the envs refactor
    from momentum_highway.envs.road import MomentumRoad
    from momentum_highway.envs.roads import ALT, MAIN, gate_network, highway

DT = 0.2  # s: the access and combined envs simulate at 5 Hz
HALF_LANE = 2.0  # m: highway-env's 4 m lanes

# Hand-derived cap for a 16.5 m x 2.55 m HGV: its outer rear corner sits
# R sin(h + phi) beside its centre, R = hypot(8.25, 1.275) = 8.3479 m,
# phi = atan(1.275 / 8.25) = 0.15333 rad; R sin(h + phi) <= 2 m gives
# h <= asin(2 / 8.3479) - phi = 0.24193 - 0.15333 = 0.08860 rad (5.08 degrees).
HGV_HEADING_CAP = 0.08860


def _road(lanes: int) -> MomentumRoad:
    return MomentumRoad(network=highway(3000.0, lanes, kmh(130)),
                        np_random=np.random.default_rng(0))


def _hgv(road, lane_id, x, speed, lateral=0.0, cls=MomentumVehicle):
    lane = road.network.get_lane(("a", "b", lane_id))
    kind = HGV.with_(v_max=speed)
    if cls is MomentumVehicle:
        v = MomentumVehicle(road, lane.position(x, lateral), 0.0, speed, kind=kind,
                            enable_lane_change=False)
    else:  # highway-env's own IDM vehicle with the HGV's footprint
        v = attach_kind(cls(road, lane.position(x, lateral), 0.0, speed, target_speed=speed,
                            enable_lane_change=False), kind)
    road.vehicles.append(v)
    return v


def _run(road, seconds):
    for _ in range(int(round(seconds / DT))):
        road.act()
        road.step(DT)
        yield


def test_heading_cap_is_the_hand_derived_value():
    assert max_lane_change_heading(HGV.length, HGV.width, HALF_LANE) == pytest.approx(
        HGV_HEADING_CAP, abs=2e-5)
    # A car's cap (0.51 rad) binds only below ~50 km/h; a motorcycle keeps highway-env's pi/4.
    assert max_lane_change_heading(CAR.length, CAR.width, HALF_LANE) == pytest.approx(
        0.5096, abs=1e-4)
    assert max_lane_change_heading(2.2, 0.8, HALF_LANE) == pytest.approx(np.pi / 4)


@pytest.mark.parametrize("cls", [MomentumVehicle, IDMVehicle])
def test_hgv_lane_change_at_40_kmh_stays_within_the_two_lanes(cls):
    road = _road(2)
    lane0, lane1 = (road.network.get_lane(("a", "b", k)) for k in (0, 1))
    hgv = _hgv(road, 0, 100.0, kmh(40), cls=cls)
    hgv.target_lane_index = ("a", "b", 1)  # towards +y; the two lanes span y in [-2, 6] m
    headings, lo, hi = [], [], []
    for _ in _run(road, 15.0):
        headings.append(abs(hgv.heading))
        corners = [lane0.local_coordinates(p)[1] for p in hgv.polygon()[:-1]]
        lo.append(min(corners))
        hi.append(max(corners))
    footprint = np.array(hi) - np.array(lo)
    assert hgv.lane_index == ("a", "b", 1)
    if cls is MomentumVehicle:
        assert abs(lane1.local_coordinates(hgv.position)[1]) < 0.05  # arrived, settled
        assert max(headings) <= HGV_HEADING_CAP + 1e-6
        assert max(headings) > HGV_HEADING_CAP - 1e-3  # the cap is what binds
        # L sin h + W cos h at the cap is one lane width: 16.5 * 0.0885 + 2.55 * 0.9961 = 4.
        assert footprint.max() <= 2 * HALF_LANE + 1e-6
        assert min(lo) >= -HALF_LANE and max(hi) <= 3 * HALF_LANE
    else:
        # highway-env's own controller: 0.35 rad, the body covers two lanes' width and the
        # nose overshoots the far line of the target lane (and it never settles: next test).
        assert max(headings) > 0.3
        assert footprint.max() > 4 * HALF_LANE - 0.5
        assert max(hi) > 3 * HALF_LANE + 1.0


@pytest.mark.parametrize("cls", [MomentumVehicle, IDMVehicle])
def test_slow_hgv_settles_on_its_lane_centre(cls):
    # With highway-env's gains the 5 Hz lateral loop of an HGV is unstable below
    # L KP_LATERAL / (2 + KP_LATERAL dt) = 16.5 * (1/0.6) / 2.333 = 11.8 m/s (42 km/h).
    road = _road(2)
    lane0 = road.network.get_lane(("a", "b", 0))
    hgv = _hgv(road, 0, 100.0, kmh(30), lateral=0.5, cls=cls)
    offsets = [lane0.local_coordinates(hgv.position)[1] for _ in _run(road, 30.0)]
    late = np.abs(offsets[-25:])  # the last 5 s
    if cls is MomentumVehicle:
        assert late.max() < 0.01
    else:
        assert late.max() > 0.3  # a sustained sway of about +-0.6 m


def _car(road, lane_id, x, speed, v_max=None):
    lane = road.network.get_lane(("a", "b", lane_id))
    v = MomentumVehicle(road, lane.position(x, 0.0), 0.0, speed,
                        kind=CAR.with_(v_max=v_max or speed), enable_lane_change=False)
    road.vehicles.append(v)
    return v


def test_mobil_refuses_a_lane_change_onto_a_faster_vehicle_alongside():
    road = _road(2)
    hgv = _hgv(road, 1, 200.0, kmh(60))
    _car(road, 1, 235.0, kmh(40))  # a slower leader: the HGV wants to leave lane 1
    alongside = _car(road, 0, 203.0, kmh(126))  # centre 3 m ahead: the bodies overlap
    target = ("a", "b", 0)
    # highway-env's MOBIL (centre gaps, desired gap without a floor) calls this safe ...
    assert IDMVehicle.mobil(hgv, target)
    # ... ours sees a bumper gap of 3 - (16.5 + 4.8) / 2 = -7.65 m < JAM_DISTANCE.
    assert not hgv.lane_change_clear(target)
    assert not hgv.mobil(target)
    alongside.position[0] = 240.0  # 40 m ahead: a 29 m bumper gap, pulling away
    assert hgv.lane_change_clear(target) and hgv.mobil(target)


def test_a_straddling_hgv_blocks_the_lane_it_is_leaving():
    road = _road(3)
    # An HGV whose centre has just crossed from lane 1 into lane 2 (1.4 m past the line):
    # its body still covers y from 5.3 m, i.e. 0.7 m of lane 1 (2..6 m).
    hgv = _hgv(road, 2, 200.0, kmh(50), lateral=-1.4)
    assert hgv.lane_index == ("a", "b", 2)
    car = _car(road, 0, 170.0, kmh(110))  # in lane 0, closing fast, 19 m bumper gap
    target = ("a", "b", 1)
    assert road.neighbour_vehicles(car, target) == (None, None)  # lane 1 looks empty
    assert not car.lane_change_clear(target)
    hgv.position[1] = 8.0  # the HGV centred in lane 2: lane 1 is free
    assert car.lane_change_clear(target)


def test_a_vehicle_entering_the_lane_from_its_other_side_in_the_same_frame_blocks_it():
    road = _road(3)
    first = _hgv(road, 0, 200.0, kmh(60))
    second = _hgv(road, 2, 190.0, kmh(60))
    target = ("a", "b", 1)
    assert second.lane_change_clear(target)  # this frame's lane membership is now cached
    first.target_lane_index = target  # MOBIL sent the first one there, earlier in this frame
    assert road.neighbour_vehicles(second, target) == (None, None)  # not in the cache
    assert not second.lane_change_clear(target)


def test_lane_lookup_past_the_fork_stays_on_the_route():
    # A main-bound HGV changing lanes 26 m past the split, heading 0.25 rad to the right:
    # highway-env's nearest lane by position + heading is on alt (12 degrees).
    net = gate_network(COMBINED_NETWORK)
    road = MomentumRoad(network=net, np_random=np.random.default_rng(0))
    position, heading = np.array([195.5, 2.08]), 0.252
    assert net.get_closest_lane_index(position, heading)[:2] == ALT
    hgv = MomentumVehicle(road, position, heading, kmh(58), kind=HGV,
                          route=[(*MAIN, None)], target_lane_index=(*MAIN, 1))
    hgv.lane_index = (*MAIN, 0)  # where the previous frame had it
    hgv.on_state_update()
    assert hgv.lane_index[:2] == MAIN


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["A", "C"])
def test_one_hour_of_combined_traffic_is_collision_free(scenario):
    env = gym.make("momentum-combined-v0", config={"scenario": scenario, "duration": 3600.0})
    env.reset(seed=11)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(0)
        done = terminated or truncated
    assert env.unwrapped.time == pytest.approx(3600.0)
    assert env.unwrapped.crashes == 0
    env.close()
