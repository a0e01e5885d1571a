"""``MomentumSpeedControl(speed_actuation=...)``: how a compliant vehicle follows v*, against
speed traces derived by hand, and in traffic on a stock highway-env task."""

from __future__ import annotations

import gymnasium as gym
import highway_env  # noqa: F401  (registers the stock ids)
import numpy as np
import pytest

from momentum_highway.envs.wrappers import MassAssignment, MomentumSpeedControl
from momentum_highway.envs.wrappers.speed import comfort_limits
from momentum_highway.vehicles import CAR, HGV, MOTORCYCLE, equal_fleet

HZ = 5  # simulation frequency (highway-fast-v0's); one policy step per frame below
DT = 1.0 / HZ
# highway-env's IDM (behavior.IDMVehicle): a = A (1 - (v / v0)^DELTA), clipped at +-ACC_MAX,
# with A = COMFORT_ACC_MAX = 3, b = -COMFORT_ACC_MIN = 5, ACC_MAX = 6 m/s^2, DELTA = 4. They are
# set on the vehicle: intersection-v0 rewrites the class's values when it builds a scene, and
# highway-v0 draws each vehicle's DELTA.
A, B, ACC_MAX, DELTA = 3.0, 5.0, 6.0, 4.0


def lone_vehicle(mode: str, speed: float, v_ref: float, own_target: float):
    """highway-v0 with one lane and one IDM car 500 m ahead of the agent (a free road: nothing
    ahead of it), driving ``speed`` with its own target ``own_target`` and v* = ``v_ref``."""
    env = MomentumSpeedControl(
        MassAssignment(gym.make("highway-v0", config={
            "lanes_count": 1, "vehicles_count": 1, "simulation_frequency": HZ,
            "policy_frequency": HZ, "duration": 100}),
            fleet=equal_fleet((CAR,))),
        period=1e6, speed_actuation=mode)  # one control tick (at reset); v* is set below
    env.reset(seed=0)
    base = env.unwrapped
    car = next(v for v in base.road.vehicles if v is not base.vehicle)
    car.position[0] = base.vehicle.position[0] + 500.0
    car.on_state_update()
    car.speed, car.target_speed, car.reference_speed = speed, own_target, v_ref
    car.COMFORT_ACC_MAX, car.COMFORT_ACC_MIN, car.ACC_MAX, car.DELTA = A, -B, ACC_MAX, DELTA
    # What the layer does after every frame (so also before the first one): the speed policy
    # writes min(own target, v*) into the target speed (target, cap) or leaves it (hold).
    env.layer.speed.hold(base.road.vehicles, [v is base.vehicle for v in base.road.vehicles])
    return env, car


def trace(mode: str, speed: float, v_ref: float, own_target: float, frames: int) -> np.ndarray:
    env, car = lone_vehicle(mode, speed, v_ref, own_target)
    speeds = [car.speed]
    for _ in range(frames):
        env.step(0)  # the agent slows down (SLOWER); it is 500 m behind
        speeds.append(car.speed)
    env.close()
    return np.array(speeds)


def idm_free_road(v: float, v0: float) -> float:
    return float(np.clip(A * (1.0 - (v / v0) ** DELTA), -ACC_MAX, ACC_MAX))


def expected(v: float, frames: int, accel) -> np.ndarray:
    """Explicit Euler, as highway-env's kinematics: v += a(v) dt each frame."""
    out = [v]
    for _ in range(frames):
        v += accel(v) * DT
        out.append(v)
    return np.array(out)


def test_target_decelerates_by_the_idm_free_road_term_only():
    # v* = 20 becomes the IDM's desired speed: a = 3 (1 - (v / 20)^4). At 30 m/s that is
    # 3 (1 - 5.0625) = -12.2, clipped at -6: first frame 30 - 6 * 0.2 = 28.8 m/s. The term
    # fades near 20 (at 21 m/s: 3 (1 - 1.2155) = -0.65 m/s^2): by the recurrence 24.29 m/s
    # after 1 s, 21.89 after 2 s, 20.92 after 3 s; it never reaches 20 in finite time.
    got = trace("target", 30.0, 20.0, 30.0, 3 * HZ)
    want = expected(30.0, 3 * HZ, lambda v: idm_free_road(v, 20.0))
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert got[1] == pytest.approx(28.8)
    assert got[[HZ, 2 * HZ, 3 * HZ]] == pytest.approx([24.288, 21.886, 20.921], abs=1e-3)
    assert (got > 20.0).all()


def test_cap_brakes_at_least_at_b_until_v_star_and_stays_there():
    # a = min(a_idm, max((20 - v) / dt, -5)) with the IDM aiming at 20 as under target. The
    # IDM term is the harder one while 3 (1 - (v/20)^4) < -5, i.e. above 20 (8/3)^(1/4) =
    # 25.56 m/s: 30 -> 28.8 -> 27.6 -> 26.4 -> 25.2 at its clipped -6 (at 26.4: 3 (1 - 3.04)
    # = -6.1); then the bound, exactly 5 m/s^2 (1 m/s per frame): 24.2, 23.2, 22.2, 21.2,
    # 20.2; the last frame needs only (20 - 20.2) / 0.2 = -1 m/s^2 and lands on 20 at frame
    # 10 (2 s), where both terms are 0 from then on.
    got = trace("cap", 30.0, 20.0, 30.0, 3 * HZ)
    want = expected(30.0, 3 * HZ, lambda v: min(idm_free_road(v, 20.0), max((20.0 - v) / DT, -B)))
    np.testing.assert_allclose(got, want, atol=1e-9)
    np.testing.assert_allclose(got[:11], [30, 28.8, 27.6, 26.4, 25.2, 24.2, 23.2, 22.2, 21.2,
                                          20.2, 20.0], atol=1e-9)
    np.testing.assert_allclose(got[10:], 20.0, atol=1e-9)


def test_hold_commands_v_star_down_at_b():
    # Own target 30 (kept: hold does not lower it), so the IDM asks for 3 (1 - (v/30)^4) >= 0;
    # the command min(that, clip((20 - v) / dt, -5, 3)) is -5 every frame: 30 - n m/s after
    # n frames of 0.2 s, exactly 20 at n = 10 (2 s), and 0 from then on (the IDM's positive
    # term is cut at (20 - 20) / dt = 0).
    env, car = lone_vehicle("hold", 30.0, 20.0, 30.0)
    speeds = [car.speed]
    for _ in range(3 * HZ):
        env.step(0)
        speeds.append(car.speed)
        assert car.target_speed == 30.0  # hold never lowers the vehicle's own target
    n = np.arange(3 * HZ + 1)
    np.testing.assert_allclose(speeds, np.maximum(30.0 - n, 20.0), atol=1e-9)


def test_hold_accelerates_at_the_idms_own_rate_up_to_v_star():
    # 15 m/s, v* = 20, own target 30: the command is min(3 (1 - (v/30)^4), clip((20 - v) / dt,
    # -5, 3)); at 15 m/s that is min(3 (1 - 1/16), 3) = 2.8125 m/s^2 (15.5625 m/s after one
    # frame), the IDM's own (own target) term, never above 3, until the bound lands on 20 at
    # frame 10 (2 s; 19.796 m/s the frame before). Under target the IDM aims at 20 itself:
    # 3 (1 - (15/20)^4) = 2.05 m/s^2 at first, fading to 0 near 20: 19.41 m/s after 4 s.
    hold = trace("hold", 15.0, 20.0, 30.0, 4 * HZ)
    target = trace("target", 15.0, 20.0, 30.0, 4 * HZ)
    want = expected(15.0, 4 * HZ, lambda v: min(idm_free_road(v, 30.0),
                                                 float(np.clip((20.0 - v) / DT, -B, A))))
    np.testing.assert_allclose(hold, want, atol=1e-9)
    assert (hold[1] - hold[0]) / DT == pytest.approx(2.8125)
    assert (target[1] - target[0]) / DT == pytest.approx(3 * (1 - 0.75**4))
    np.testing.assert_allclose(target, expected(15.0, 4 * HZ, lambda v: idm_free_road(v, 20.0)),
                               atol=1e-9)
    assert hold[1] == pytest.approx(15.5625) and hold[9] == pytest.approx(19.796, abs=1e-3)
    assert int(np.argmax(hold >= 20.0 - 1e-9)) == 10 and hold[-1] == pytest.approx(20.0)
    assert target[-1] == pytest.approx(19.410, abs=1e-3)
    assert np.all(hold[1:] >= target[1:])


def test_modes_in_traffic():
    # highway-fast-v0 with motorcycles and 30 km/h trucks: v* binds for many vehicles. Above
    # its v*, a compliant vehicle under cap and hold never brakes less than b in a step (it
    # is at v* or decelerating at least at b); under target it may (the IDM's gentle approach).
    # Hold leaves the task's own target speeds alone; target and cap lower them to v*.
    crawler = HGV.with_(name="crawler", v_max=30 / 3.6)
    fleet = equal_fleet((MOTORCYCLE, crawler, CAR))
    slack = {}
    for mode in ("target", "cap", "hold"):
        env = MomentumSpeedControl(MassAssignment(gym.make("highway-fast-v0", config={
            "vehicles_count": 25, "policy_frequency": 5}), fleet=fleet), speed_actuation=mode)
        env.reset(seed=3)
        base = env.unwrapped
        traffic = [v for v in base.road.vehicles if v is not base.vehicle]
        own = {id(v): v.target_speed for v in traffic}
        worst = 0.0
        for _ in range(10):
            before = {id(v): (v.speed, v.reference_speed) for v in traffic}
            env.step(1)
            dt = 1.0 / base.config["simulation_frequency"]
            frames = base.config["simulation_frequency"] // base.config["policy_frequency"]
            for v in traffic:
                if not v.compliant or v.crashed or id(v) not in before:
                    continue
                v0, ref = before[id(v)]
                if ref == v.reference_speed:  # no control tick inside this step
                    # Above max(ref, v0 - b t), the vehicle braked less than b while above v*.
                    # b is its class's (5 for IDMVehicle, 3 once an intersection-v0 in this
                    # process has rewritten the class's COMFORT_ACC_MIN).
                    b = comfort_limits(v)[0]
                    worst = max(worst, v.speed - max(ref, v0 - b * frames * dt))
                if mode == "hold":
                    assert v.target_speed == own[id(v)]
                else:
                    assert v.target_speed <= v.reference_speed + 1e-9
        slack[mode] = worst
        env.close()
    assert slack["cap"] < 1e-9 and slack["hold"] < 1e-9
    assert slack["target"] > 0.1


def test_bad_speed_actuation_is_refused():
    with pytest.raises(ValueError, match=r"speed_actuation must be one of \['cap', 'hold', "
                                         r"'target'\] \(got 'setSpeed'\)"):
        MomentumSpeedControl(MassAssignment(gym.make("highway-fast-v0")),
                             speed_actuation="setSpeed")
