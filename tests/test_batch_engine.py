"""The batch engine: highway-env's IDM/MOBIL model on arrays, many runs at once."""

from __future__ import annotations

import numpy as np
import pytest
from highway_env.road.lane import StraightLane
from highway_env.road.road import Road, RoadNetwork

from momentum_highway.engines import get_engine
from momentum_highway.engines.base import HISTORY_KEYS, VEHICLE_KEYS
from momentum_highway.engines.batch import IDM_PARAMS, desired_gap, idm_acceleration
from momentum_highway.envs.vehicle import JAM_DISTANCE, MomentumVehicle
from momentum_highway.scenarios import resolve_gate_setup
from momentum_highway.units import kmh
from momentum_highway.vehicles import CAR, HGV, MOTORCYCLE


def _pair(ego_kind, front_kind, gap_centres, v_ego, v_front, target):
    """Two real highway-env MomentumVehicles on one straight lane."""
    net = RoadNetwork()
    net.add_lane("a", "b", StraightLane([0, 0], [2000, 0], speed_limit=kmh(130)))
    road = Road(network=net, np_random=np.random.default_rng(0))
    lane = net.get_lane(("a", "b", 0))
    ego = MomentumVehicle(road, lane.position(100.0, 0), 0.0, v_ego, kind=ego_kind,
                          target_speed=target)
    front = MomentumVehicle(road, lane.position(100.0 + gap_centres, 0), 0.0, v_front,
                            kind=front_kind)
    road.vehicles.extend([ego, front])
    return ego, front


@pytest.mark.parametrize("ego_kind,front_kind,gap,v_ego,v_front,target", [
    (CAR, HGV, 40.0, 30.0, 20.0, 36.1),
    (HGV, CAR, 25.0, 20.0, 25.0, 30.0),
    (MOTORCYCLE, CAR, 12.0, 10.0, 0.0, 40.0),
    (CAR, CAR, 300.0, 36.0, 36.0, 36.1),
    (CAR, MOTORCYCLE, 15.0, 5.0, 20.0, 50.0),  # target above the 130 km/h lane limit
])
def test_idm_equals_highway_env_vehicle(ego_kind, front_kind, gap, v_ego, v_front, target):
    ego, front = _pair(ego_kind, front_kind, gap, v_ego, v_front, target)
    expected = ego.acceleration(ego_vehicle=ego, front_vehicle=front)
    v0 = min(target, ego.lane.speed_limit)
    got = idm_acceleration(v_ego, v0, gap, v_front, ego_kind.length, front_kind.length)
    assert got == pytest.approx(expected, rel=1e-12, abs=1e-12)
    free = ego.acceleration(ego_vehicle=ego, front_vehicle=None)
    assert idm_acceleration(v_ego, v0, np.inf, 0.0, ego_kind.length, 0.0) == pytest.approx(free)


def test_idm_by_hand():
    # Car at 20 m/s, 30 m (centres) behind a car at 20 m/s, desired 30 m/s:
    # free 3 (1 - (2/3)^4) = 2.4074; d* = 5 + 4.8 + 20 * 1.5 + 0 = 39.8; 3 (39.8/30)^2 = 5.2803
    got = idm_acceleration(20.0, 30.0, 30.0, 20.0, 4.8, 4.8)
    assert got == pytest.approx(3 * (1 - (2 / 3) ** 4) - 3 * (39.8 / 30) ** 2)
    assert desired_gap(20.0, 20.0, 4.8, 4.8) == pytest.approx(JAM_DISTANCE + 4.8 + 30.0)
    assert IDM_PARAMS.comfort_acc_max == 3.0 and IDM_PARAMS.time_wanted == 1.5


def _setup(study="combined", scenario="A", duration=120.0, **overrides):
    return resolve_gate_setup(study, scenario, overrides, duration, 0.0)


def test_episode_contract_and_common_random_numbers():
    setup = _setup("access", "C", 150.0)
    batch = get_engine("batch").run_gate(setup, 7)
    gate = get_engine("gate").run_gate(setup, 7)
    assert set(HISTORY_KEYS) <= set(batch.history) and set(VEHICLE_KEYS) <= set(batch.vehicles)
    # Same seed, same demand: the arrivals at the entry are the gate process's, in any engine.
    np.testing.assert_array_equal(batch.history["arrivals"], gate.history["arrivals"])
    # Vehicles spawn, the gate admits and refuses, refused vehicles drive on alt.
    routes = set(batch.vehicles["route"].tolist())
    assert {"main", "alt"} <= routes
    assert np.nanmax(batch.history["on_alt"]) > 0
    assert batch.crashes == 0


def test_a_run_does_not_depend_on_its_batch():
    setup = _setup("combined", "D", 90.0)
    engine = get_engine("batch")
    alone = engine.run_gate(setup, 11)
    together = engine.run_gate_batch([setup] * 3, [5, 11, 3])[1]
    for key in HISTORY_KEYS:
        np.testing.assert_array_equal(alone.history[key], together.history[key], err_msg=key)
    for key in VEHICLE_KEYS:
        np.testing.assert_array_equal(alone.vehicles[key], together.vehicles[key], err_msg=key)


def test_mixed_setups_in_one_batch_are_split():
    engine = get_engine("batch")
    a, b = _setup("combined", "A", 60.0), _setup("combined", "B", 60.0)
    mixed = engine.run_gate_batch([a, b, a], [1, 2, 3])
    np.testing.assert_array_equal(mixed[1].history["on_main"],
                                  engine.run_gate(b, 2).history["on_main"])
    assert [ep.engine for ep in mixed] == ["batch"] * 3


def test_travel_time_of_a_lone_vehicle():
    # A few arrivals in 5 minutes: each enters at 50 km/h and speeds up to its maximum on main.
    setup = _setup("combined", "A", 300.0, arrival_probability=0.03, gate_position="spawn")
    ep = get_engine("batch").run_gate(setup, 3)
    main = ep.vehicles["route"] == "main"
    done = main & np.isfinite(ep.vehicles["travel_time_s"])
    assert done.any()
    for kind, t in zip(ep.vehicles["kind"][done], ep.vehicles["travel_time_s"][done],
                       strict=True):
        v_top = {"motorcycle": kmh(130), "car": kmh(130), "hgv": kmh(130),
                 "hgv_slow": kmh(60)}[str(kind)]
        # Never faster than the road (or vehicle) allows; not much slower than 800 m at
        # that speed plus the IDM's acceleration from 50 km/h and the 1 s exit clock.
        assert t >= (800.0 - 1.0) / v_top - 1e-9
        assert t <= 800.0 / v_top + 12.0


def test_speed_control_caps_vehicles_on_main():
    setup = _setup("combined", "B", 200.0)
    ep = get_engine("batch").run_gate(setup, 2)
    off = get_engine("batch").run_gate(_setup("combined", "A", 200.0), 2)
    # Same arrivals, speed control on in B: a lower risk and a longer travel time than A.
    np.testing.assert_array_equal(ep.history["arrivals"], off.history["arrivals"])
    main_b, main_a = ep.vehicles["route"] == "main", off.vehicles["route"] == "main"
    assert ep.vehicles["risk_self"][main_b].mean() < 0.2 * off.vehicles["risk_self"][main_a].mean()
    assert np.nanmean(ep.vehicles["travel_time_s"]) > np.nanmean(off.vehicles["travel_time_s"])


def test_robust_speed_control_options_act():
    engine = get_engine("batch")
    seeds = [0, 1, 2]
    ideal = engine.run_gate_batch([_setup("combined", "D", 300.0)] * 3, seeds)

    def risk(episodes):
        return np.mean([ep.vehicles["risk_self"][ep.vehicles["route"] == "main"].mean()
                        for ep in episodes])

    for option, value in (("advice_delay_s", 4.0), ("message_loss", 0.6), ("compliance", 0.3)):
        worse = engine.run_gate_batch([_setup("combined", "D", 300.0, **{option: value})] * 3,
                                      seeds)
        # Same demand and gate, worse speed control: more risk on main.
        np.testing.assert_array_equal(worse[0].history["arrivals"], ideal[0].history["arrivals"])
        assert risk(worse) > risk(ideal) + 0.2, option


@pytest.mark.slow
def test_agrees_with_highway_engine_on_a_paired_run():
    setup = _setup("combined", "A", 400.0)
    hw = get_engine("highway").run_gate(setup, 0)
    bt = get_engine("batch").run_gate(setup, 0)
    main_h, main_b = hw.vehicles["route"] == "main", bt.vehicles["route"] == "main"
    assert np.nanmean(bt.vehicles["travel_time_s"]) == pytest.approx(
        np.nanmean(hw.vehicles["travel_time_s"]), rel=0.05)
    assert bt.vehicles["risk_self"][main_b].mean() == pytest.approx(
        hw.vehicles["risk_self"][main_h].mean(), rel=0.5)


def test_trajectories_and_safety_measures(tmp_path):
    from momentum_highway.experiments.summaries import safety_scalars
    from momentum_highway.physics import class_names
    from momentum_highway.trajectories import TRAJECTORY_KEYS, load_trajectories

    setup = _setup("combined", "A", 120.0)
    engine = get_engine("batch")
    paths = [tmp_path / "r0.npz", None, tmp_path / "r2.npz"]
    episodes = engine.run_gate_batch([setup] * 3, [4, 5, 6], trajectories=paths)
    plain = engine.run_gate(setup, 4)
    # Recording changes nothing, and only the runs that asked write a table.
    np.testing.assert_array_equal(plain.history["on_main"], episodes[0].history["on_main"])
    assert paths[0].is_file() and paths[2].is_file() and len(list(tmp_path.iterdir())) == 2
    table = load_trajectories(paths[0], as_frame=False)
    assert set(TRAJECTORY_KEYS) <= set(table)
    assert set(np.unique(table["road"])) <= {"approach", "main", "alt"}
    # Every vehicle of the run appears, at 5 Hz, with the right mass and within its road.
    assert set(np.unique(table["id"])) == set(episodes[0].vehicles["vid"].tolist())
    np.testing.assert_allclose(np.diff(np.unique(table["t"])), 0.2)
    main = table["road"] == "main"
    # (a vehicle leaves at the first control tick after it passed the end: up to 1 s later)
    assert np.all((table["x"][main] >= 0) & (table["x"][main] <= 800.0 + kmh(130) * 1.0))
    # The surrogate safety measures are streamed as in the highway engine.
    scalars = safety_scalars(episodes[0].series(), class_names(3))
    assert scalars["ssm_vehicle_hours"] > 0
    assert scalars["ssm_min_ttc_s"] is None or scalars["ssm_min_ttc_s"] > 0


def _digest(episodes) -> str:
    import hashlib

    h = hashlib.sha256()
    for ep in episodes:
        for key, arr in sorted(ep.series().items()):
            h.update(key.encode())
            h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


_DIGEST_SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from test_batch_engine import _digest, _setup
from momentum_highway.engines import get_engine
from momentum_highway.engines.batch import PARALLEL_MIN_RUNS
n = 2 * PARALLEL_MIN_RUNS
print(_digest(get_engine("batch").run_gate_batch([_setup("combined", "D", 40.0)] * n,
                                                 list(range(n)))))
"""


def test_same_numbers_whatever_the_batch_and_the_threads():
    import os
    import subprocess
    import sys
    from pathlib import Path

    from momentum_highway.engines.batch import PARALLEL_MIN_RUNS

    # A batch large enough for two threads: each run as alone (one thread).
    n = 2 * PARALLEL_MIN_RUNS
    setup = _setup("combined", "D", 40.0)
    batch = get_engine("batch").run_gate_batch([setup] * n, list(range(n)))
    for seed in (0, n - 1):
        alone = get_engine("batch").run_gate(setup, seed)
        for key, arr in alone.series().items():
            np.testing.assert_array_equal(arr, batch[seed].series()[key], err_msg=key)
    # One thread or two: the same numbers, bit for bit.
    script = _DIGEST_SCRIPT.format(tests=str(Path(__file__).resolve().parent))
    digests = {subprocess.run([sys.executable, "-c", script], check=True, text=True,
                              capture_output=True,
                              env={**os.environ, "NUMBA_NUM_THREADS": str(t)}).stdout.strip()
               for t in (1, 2)}
    assert digests == {_digest(batch)}
