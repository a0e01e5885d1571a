"""The speed shield: its rules on hand-made states, and on random-policy episodes, frame by
frame, the capped and shielded ego never drives itself above its v* and brakes at least at b
whenever it is above it, whatever IDM constants the process holds."""

from __future__ import annotations

import gymnasium as gym
import highway_env  # noqa: F401  (registers the stock ids)
import numpy as np
import pytest

from momentum_highway.envs.wrappers import MassAssignment, MomentumSpeedControl
from momentum_highway.envs.wrappers.hooks import scene_hooks
from momentum_highway.envs.wrappers.speed import comfort_limits
from momentum_highway.rl.envs import EnvOptions, make_env
from momentum_highway.rl.shield import (
    SpeedShield,
    ego_cap,
    shield_acceleration,
    shield_meta_action,
)

TOL = 0.5
SHORT_FREQUENCY = 5  # highway-fast-v0's simulation frequency (Hz)
SHORT = {"duration": 10, "simulation_frequency": SHORT_FREQUENCY}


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


class FrameLog:
    """Per simulation frame of the ego: its speed before and after the frame, the cap
    min(v*, v_max) in force during it, its braking limit b, and whether it had crashed."""

    def __init__(self, env: gym.Env) -> None:
        self.env, self.rows, self.step_ends = env, [], []
        hooks = scene_hooks(env)
        hooks.before_frame.append(self._before)
        hooks.frame.append(self._after)

    def _before(self) -> None:
        ego = self.env.unwrapped.vehicle
        self._pending = (float(ego.speed), ego_cap(ego), comfort_limits(ego)[0])

    def _after(self) -> None:
        ego = self.env.unwrapped.vehicle
        self.rows.append((*self._pending, float(ego.speed), bool(ego.crashed)))

    def run(self, episodes: int) -> np.ndarray:
        """Random-policy episodes; rows (speed before, cap, b, speed after, crashed)."""
        for episode in range(episodes):
            self.env.reset(seed=episode)
            self.env.action_space.seed(episode)
            done = False
            while not done:
                *_, terminated, truncated, _ = self.env.step(self.env.action_space.sample())
                self.step_ends.append(len(self.rows) - 1)
                done = terminated or truncated
        return np.array(self.rows, dtype=float)


@pytest.fixture(params=["stock", "intersection"])
def idm_constants(request, monkeypatch):
    """highway-env's IDM constants as shipped, and as ``intersection-v0`` leaves them
    process-wide once it has built a scene (COMFORT_ACC_MAX 6, COMFORT_ACC_MIN -3): the
    traffic, and so every v* drop the ego meets, differs; the guarantee must not."""
    from highway_env.vehicle.behavior import IDMVehicle

    from momentum_highway.envs.vehicle import IDM_CONSTANTS

    for name, value in IDM_CONSTANTS.items():
        monkeypatch.setattr(IDMVehicle, name, value)
    if request.param == "intersection":
        monkeypatch.setattr(IDMVehicle, "COMFORT_ACC_MAX", 6.0)
        monkeypatch.setattr(IDMVehicle, "COMFORT_ACC_MIN", -3.0)
    return request.param


def _random_episodes(episodes: int, action: str = "DiscreteMetaAction") -> None:
    config = {**SHORT, "action": {"type": action}}
    # 5 episodes are enough to show it: the ego drives itself above v* within seconds.
    unshielded = FrameLog(make_env(EnvOptions(config=config, ego_mode="advice"))).run(5)
    # The check can fail: advised only, the random ego does drive itself above its v*.
    rose = unshielded[:, 3] > unshielded[:, 0]
    assert (unshielded[rose, 3] - unshielded[rose, 1]).max() > TOL

    log = FrameLog(make_env(EnvOptions(config=config, ego_mode="cap", shield=True)))
    frames = log.run(episodes)
    before, cap, b, after, crashed = frames.T
    live = crashed == 0
    dt = 1.0 / SHORT_FREQUENCY
    # Every frame: the ego ends at most at its cap, or, above it after v* dropped at a tick,
    # at least b * dt slower than it began; it never speeds up past its cap.
    assert np.all(after[live] <= np.maximum(cap[live], before[live] - b[live] * dt) + 1e-9)
    # The cap does drop below the ego at ticks, within a step too: how far above it a step
    # can end depends on the drop and b, not on the shield (docs/guide/learning-agents.md).
    assert (after - cap).max() > TOL


def test_shielded_random_ego_stays_under_v_star(idm_constants):
    _random_episodes(20)


@pytest.mark.parametrize("idm_constants", ["intersection"], indirect=True)
def test_shielded_continuous_ego_stays_under_v_star(idm_constants):
    _random_episodes(10, "ContinuousAction")


@pytest.mark.slow
def test_shielded_random_ego_stays_under_v_star_100_episodes(idm_constants):
    _random_episodes(100)
