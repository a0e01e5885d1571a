"""The speed shield: its rules on hand-made states, and on random-policy episodes the shielded
ego never exceeds the v* in force by more than the tolerance."""

from __future__ import annotations

import gymnasium as gym
import highway_env  # noqa: F401  (registers the stock ids)
import numpy as np
import pytest

from momentum_highway.envs.wrappers import MassAssignment, MomentumSpeedControl
from momentum_highway.rl.envs import EnvOptions, make_env
from momentum_highway.rl.shield import SpeedShield, shield_acceleration, shield_meta_action

TOL = 0.5
SHORT = {"duration": 10}


@pytest.mark.parametrize(("action", "speed", "v_star", "expected"), [
    ("FASTER", 20.0, 25.0, "FASTER"),      # below v*: free
    ("FASTER", 25.0, 25.0, "IDLE"),        # at v*: no FASTER
    ("FASTER", 25.3, 25.0, "IDLE"),        # above, within the tolerance
    ("LANE_LEFT", 25.3, 25.0, "LANE_LEFT"),
    ("IDLE", 25.6, 25.0, "SLOWER"),        # above v* + tolerance: brake
    ("LANE_RIGHT", 30.0, 25.0, "SLOWER"),
    ("FASTER", 30.0, 25.0, "SLOWER"),
    ("SLOWER", 10.0, 25.0, "SLOWER"),
    ("FASTER", 20.0, float("inf"), "FASTER"),  # no v* yet
])
def test_meta_action_rule(action, speed, v_star, expected):
    assert shield_meta_action(action, speed, v_star, TOL) == expected


@pytest.mark.parametrize(("accel", "speed", "v_star", "expected"), [
    (3.0, 20.0, 22.0, 2.0),     # would reach 23 m/s in 1 s: clipped to reach 22
    (1.0, 20.0, 22.0, 1.0),     # already within
    (0.0, 25.0, 22.0, -3.0),    # above v*: a brake to v*
    (4.0, 30.0, 10.0, -5.0),    # the hardest brake the action range allows
    (-4.0, 30.0, 10.0, -5.0),   # min of the command and the bound
])
def test_acceleration_rule(accel, speed, v_star, expected):
    assert shield_acceleration(accel, speed, v_star, 1.0, (-5.0, 5.0)) == pytest.approx(expected)


def _shielded(config: dict | None = None) -> gym.Env:
    return make_env(EnvOptions(config=config or {}, ego_mode="cap", shield=True))


def test_discrete_actions_on_a_hand_made_state():
    env = _shielded()
    env.reset(seed=0)
    ego = env.unwrapped.vehicle
    index = env.unwrapped.action_type.actions_indexes
    ego.reference_speed, ego.speed = 25.0, 25.0
    assert env.action(index["FASTER"]) == index["IDLE"]
    assert env.action(index["LANE_LEFT"]) == index["LANE_LEFT"]
    ego.speed = 27.0
    assert env.action(index["LANE_LEFT"]) == index["SLOWER"]
    ego.speed = 20.0
    assert env.action(index["FASTER"]) == index["FASTER"]
    ego.reference_speed = 50.0  # above the ego's v_max (40 m/s): the cap is v_max
    ego.speed = 40.0
    assert env.action(index["FASTER"]) == index["IDLE"]
    before = env.interventions  # three of the actions above were changed
    _, _, _, _, info = env.step(index["FASTER"])
    assert before == 3 and info["shield"] is True and env.interventions == 4
    env.close()


def test_continuous_actions_on_a_hand_made_state():
    env = _shielded({"action": {"type": "ContinuousAction"}})
    env.reset(seed=0)
    ego = env.unwrapped.vehicle
    ego.reference_speed, ego.speed = 21.0, 20.0
    # policy_frequency 1 Hz: at most +1 m/s^2, i.e. (1 + 5) / 10 * 2 - 1 = 0.2 of [-1, 1]
    out = env.action(np.array([1.0, 0.3], dtype=np.float32))
    assert out[0] == pytest.approx(0.2, abs=1e-6) and out[1] == pytest.approx(0.3)
    ego.speed = 24.0  # 3 m/s above: brake at 3 m/s^2 at least, -0.6
    assert env.action(np.array([0.0, 0.0], dtype=np.float32))[0] == pytest.approx(-0.6,
                                                                                   abs=1e-6)
    assert env.action(np.array([-1.0, 0.0], dtype=np.float32))[0] == pytest.approx(-1.0)
    env.close()


def test_refuses_without_cap_mode_and_unsupported_actions():
    with pytest.raises(ValueError, match="cap mode"):
        SpeedShield(MomentumSpeedControl(MassAssignment(gym.make("highway-fast-v0")),
                                         ego="advice"))
    with pytest.raises(ValueError, match="--shield needs the ego in cap mode"):
        EnvOptions(shield=True, ego_mode="advice")
    with pytest.raises(ValueError, match="DiscreteAction"):
        _shielded({"action": {"type": "DiscreteAction"}})


def _max_excess(env: gym.Env, episodes: int) -> float:
    """Largest speed - (v* in force during the step) after any step of random episodes."""
    worst = -np.inf
    for episode in range(episodes):
        _, info = env.reset(seed=episode)
        env.action_space.seed(episode)
        agents = info["momentum"]["agents"]
        cap = min(agents["reference_speed"][0], env.unwrapped.vehicle.v_max)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            agents = info["momentum"]["agents"]
            worst = max(worst, float(agents["speed"][0] - cap))
            cap = min(agents["reference_speed"][0], env.unwrapped.vehicle.v_max)
            done = terminated or truncated
    return worst


@pytest.fixture
def stock_idm_constants(monkeypatch):
    """highway-env's own IDM constants on ``IDMVehicle``: ``intersection-v0``, built earlier in
    the same process by another test, leaves COMFORT_ACC_MAX at 6 m/s^2, the traffic of these
    episodes changes, and the largest excess becomes 0.59 m/s (the bound is measured on
    stock traffic; docs/guide/learning-agents.md)."""
    from highway_env.vehicle.behavior import IDMVehicle

    from momentum_highway.envs.vehicle import IDM_CONSTANTS

    for name, value in IDM_CONSTANTS.items():
        monkeypatch.setattr(IDMVehicle, name, value)


def _random_episodes(episodes: int) -> None:
    unshielded = make_env(EnvOptions(config=SHORT, ego_mode="advice"))
    # The check can fail: advised only, the random ego does drive above its v*.
    assert _max_excess(unshielded, episodes) > TOL
    assert _max_excess(_shielded(SHORT), episodes) <= TOL


def test_shielded_random_ego_stays_under_v_star(stock_idm_constants):
    _random_episodes(20)


@pytest.mark.slow
def test_shielded_random_ego_stays_under_v_star_100_episodes(stock_idm_constants):
    _random_episodes(100)
