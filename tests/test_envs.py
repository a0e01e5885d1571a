"""The registered envs: gymnasium API, mass-carrying vehicles, gate behaviour, errors."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import momentum_highway  # noqa: F401  (registers the ids)
from momentum_highway.envs.networks import ALT, MAIN
from momentum_highway.units import kmh

ENV_IDS = ["momentum-overtake-v0", "momentum-access-v0", "momentum-combined-v0"]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_check_env(env_id):
    env = gym.make(env_id, config={"duration": 5})
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_rgb_array_render_headless(env_id):
    env = gym.make(env_id, config={"duration": 5}, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(0)
    frame = env.render()
    cfg = env.unwrapped.config
    assert frame.shape == (cfg["screen_height"], cfg["screen_width"], 3)
    assert frame.dtype == np.uint8
    # The overlay panel is white; the road is grey: a real picture, not a blank surface.
    assert frame.max() >= 250 and frame.std() > 10
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_vehicle_has_mass_and_kind(env_id):
    env = gym.make(env_id, config={"duration": 30})
    env.reset(seed=1)
    for _ in range(30):
        env.step(0)
    vehicles = env.unwrapped.road.vehicles
    assert vehicles
    for v in vehicles:
        assert v.mass > 0 and isinstance(v.kind, str)
        assert v.v_max >= 0


def test_controllers_period_is_independent_of_frequencies():
    """Speed control acts once per second whatever simulation/policy frequencies are."""
    counts = []
    for sim, pol in [(15, 1), (10, 5), (20, 2)]:
        env = gym.make("momentum-overtake-v0", config={
            "simulation_frequency": sim, "policy_frequency": pol, "duration": 6})
        env.reset(seed=0)
        base = env.unwrapped
        ticks = []
        original = base._control_tick

        def counting(orig=original, ticks=ticks, base=base):
            ticks.append(base.time)
            orig()

        base._control_tick = counting
        done = False
        while not done:
            *_, term, trunc, _ = env.step(0)
            done = term or trunc
        counts.append(ticks)
    for ticks in counts:
        assert np.allclose(ticks, np.arange(1, 7))


def test_bad_control_period_rejected():
    with pytest.raises(ValueError, match="control_period"):
        gym.make("momentum-overtake-v0", config={"control_period": 0.33})


@pytest.mark.parametrize("key,value,match", [
    ("leader", "bus", "leader"), ("follower", "tram", "follower"),
])
def test_unknown_overtake_vehicle(key, value, match):
    with pytest.raises(ValueError, match=match):
        gym.make("momentum-overtake-v0", config={key: value})


def test_unknown_scenario():
    with pytest.raises(ValueError, match="scenario must be one of"):
        gym.make("momentum-combined-v0", config={"scenario": "Z"})
    with pytest.raises(ValueError, match="arrival_probability"):
        gym.make("momentum-access-v0", config={"arrival_probability": 1.5})
    with pytest.raises(ValueError, match="gate_position"):
        gym.make("momentum-access-v0", config={"gate_position": 500.0})


def run_gate(env_id, config, seed=0):
    env = gym.make(env_id, config=config)
    env.reset(seed=seed)
    done = False
    while not done:
        *_, term, trunc, _ = env.step(0)
        done = term or trunc
    return env.unwrapped


def test_access_gate_routes_refused_vehicles_to_alt():
    base = run_gate("momentum-access-v0", {"scenario": "C", "duration": 150})
    h = base.history_arrays()
    assert h["requests"].sum() > 50
    assert 0 < h["admitted"].sum() < h["requests"].sum()
    admitted_total = h["admitted"].sum()
    routes = [r["route"] for r in base.vehicle_table()]
    # Every decided vehicle went where the gate sent it; the rest are still approaching.
    assert routes.count("main") == admitted_total
    assert routes.count("alt") == h["requests"].sum() - admitted_total
    for v in base.road.vehicles:
        if getattr(v, "gate_decided", False) and v.lane_index[:2] in (MAIN, ALT):
            expected = (MAIN if v.admitted else ALT)[1]
            assert v.route[-1][1] == expected


def test_access_controller_is_stepped_once_per_second():
    base = run_gate("momentum-access-v0", {"scenario": "B", "duration": 40})
    # One tick at reset and one per second after: 41 controller samples for 40 s.
    assert base.access.steps == 41
    assert len(base.history_arrays()["t"]) == 41


def test_gate_at_spawn_decides_before_the_approach():
    base = run_gate("momentum-access-v0", {"scenario": "C", "duration": 60,
                                           "gate_position": "spawn"})
    on_approach = [v for v in base.road.vehicles if v.lane_index[:2] == ("approach_start", "split")]
    assert on_approach and all(v.gate_decided for v in on_approach)


def test_entry_queue_counts_what_cannot_enter():
    """One approach lane at 50 km/h cannot take 33 veh/min: the queue grows, nothing is lost."""
    base = run_gate("momentum-access-v0", {"scenario": "C", "duration": 200,
                                           "approach_lanes": 1})
    h = base.history_arrays()
    entered = len(base.tracker.records)
    assert h["queue"][-1] > 5
    arrivals = entered + base.queue_length
    assert arrivals == h["arrivals"].sum()
    # Bernoulli(0.55) over 201 ticks: everything that arrived is either inside or queued.
    assert abs(arrivals - 0.55 * 201) < 4 * np.sqrt(201 * 0.55 * 0.45)


def test_combined_without_access_control_admits_all_and_speed_control_caps():
    base = run_gate("momentum-combined-v0", {"scenario": "B", "duration": 120})
    h = base.history_arrays()
    assert (h["admitted"] == h["requests"]).all()
    assert np.isnan(h["pi"]).all()
    on_main = [v for v in base.road.vehicles if base.controlled_road_code(v) is not None]
    for v in on_main:
        assert v.target_speed <= min(v.v_max, kmh(130)) + 1e-9


def test_same_seed_same_episode():
    a = run_gate("momentum-combined-v0", {"scenario": "D", "duration": 60}, seed=5)
    b = run_gate("momentum-combined-v0", {"scenario": "D", "duration": 60}, seed=5)
    for key, value in a.history_arrays().items():
        np.testing.assert_array_equal(value, b.history_arrays()[key], err_msg=key)


def test_intersection_env_does_not_retune_our_vehicles():
    """highway-env's IntersectionEnv writes COMFORT_ACC_MAX 6, COMFORT_ACC_MIN -3 and
    DISTANCE_WANTED 7 onto IDMVehicle, process-wide; our vehicles keep highway-env's own."""
    from highway_env.vehicle.behavior import IDMVehicle

    from momentum_highway.engines import get_engine
    from momentum_highway.envs.vehicle import IDM_CONSTANTS, MomentumVehicle
    from momentum_highway.scenarios import resolve_gate_setup

    setup = resolve_gate_setup("combined", "B", duration=60.0, warmup=0.0)
    before = get_engine("highway").run_gate(setup, 3)
    saved = {k: getattr(IDMVehicle, k) for k in IDM_CONSTANTS}
    env = gym.make("intersection-v0")
    try:
        env.reset(seed=0)
        assert IDMVehicle.COMFORT_ACC_MIN == -3  # what highway-env does to its own class
        assert (MomentumVehicle.COMFORT_ACC_MIN, MomentumVehicle.COMFORT_ACC_MAX,
                MomentumVehicle.DISTANCE_WANTED) == (-5.0, 3.0, IDM_CONSTANTS["DISTANCE_WANTED"])
        after = get_engine("highway").run_gate(setup, 3)
    finally:
        env.close()
        for k, v in saved.items():
            setattr(IDMVehicle, k, v)
    np.testing.assert_array_equal(before.vehicles["travel_time_s"], after.vehicles["travel_time_s"])
    np.testing.assert_array_equal(before.vehicles["risk_self"], after.vehicles["risk_self"])
