"""Speed actuation (``speed_actuation`` = target, cap, hold): one physics in every engine.

The formulas of ``momentum_highway.actuation`` against hand-computed values, then the speed
trace of one vehicle whose v* drops while it is faster, in each engine, against the trace
derived by hand: the overtake scene's car at 130 km/h (36.11 m/s) that notices a 60 km/h HGV
gets v* = 60/3.6 + (2500 + 20000) / 20000 x 23.19/3.6 = 16.667 + 7.247 = 23.914 m/s, and it
drives in the passing lane, so the IDM sees no vehicle ahead: its acceleration is the free-road
term a_free = 3 (1 - (v / v0)^4) (highway-env: COMFORT_ACC_MAX 3, DELTA 4), clipped at
highway-env's ACC_MAX of 6 m/s^2. Hence, by hand:

* target (v0 = v*): a = max(a_free(v; v*), -6); -6 while v > 3^(1/4) v* = 31.47 m/s, then ever
  gentler: the car is still above v* seconds later;
* cap: a = min(max(a_free, -6), max((v* - v) / dt, -5)): -6, then a_free down to -5 (at
  v = (8/3)^(1/4) v* = 30.56 m/s), then -5 (IDM COMFORT_ACC_MIN) until it reaches v* exactly,
  2.4 s after the notice, and never above it again;
* hold (v0 = the car's own 36.11 m/s, so a_free = 0 at the start): a = min(0, max((v* - v) /
  dt, -5)) = -5 from the first frame until v*, (36.11 - 23.91) / 5 = 2.44 s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from momentum_highway.actuation import (
    SPEED_ACTUATIONS,
    actuated_acceleration,
    desired_speed,
)
from momentum_highway.engines import get_engine
from momentum_highway.engines.sumo import SumoEngine
from momentum_highway.scenarios import OVERTAKE_PRESET, resolve_gate_setup
from momentum_highway.units import kmh

V_STAR = kmh(60) + 22500 / 20000 * kmh(23.19)  # 23.914 m/s
V_CAR = kmh(130)


def test_formulas_against_hand_values():
    # A vehicle at 30 m/s whose v* is 20 m/s, 0.2 s frames; its IDM asks for -0.65 m/s^2.
    kw = {"decel_limit": 5.0, "accel_limit": 3.0}
    assert actuated_acceleration("target", -0.65, 30.0, 20.0, 0.2, **kw) == -0.65
    assert actuated_acceleration("cap", -0.65, 30.0, 20.0, 0.2, **kw) == -5.0
    assert actuated_acceleration("cap", -6.0, 30.0, 20.0, 0.2, **kw) == -6.0  # model harder
    # 0.5 m/s above v*: the bound reaches v* exactly in one frame, -2.5 m/s^2.
    assert actuated_acceleration("cap", -0.65, 20.5, 20.0, 0.2, **kw) == pytest.approx(-2.5)
    assert actuated_acceleration("hold", 0.0, 30.0, 20.0, 0.2, **kw) == -5.0
    # Below v*: cap never lets the model overshoot it; hold pushes up at most a_max.
    assert actuated_acceleration("cap", 2.0, 19.9, 20.0, 0.2, **kw) == pytest.approx(0.5)
    assert actuated_acceleration("hold", 2.0, 15.0, 20.0, 0.2, **kw) == 2.0
    assert actuated_acceleration("hold", 4.0, 15.0, 20.0, 0.2, **kw) == 3.0
    # No advice: the model's own acceleration in every mode; arrays broadcast.
    for mode in SPEED_ACTUATIONS:
        assert actuated_acceleration(mode, 1.5, 30.0, math.nan, 0.2, **kw) == 1.5
    out = actuated_acceleration("cap", np.array([[-0.65, 1.0]]), np.array([[30.0, 10.0]]),
                                np.array([[20.0, np.nan]]), 0.2, **kw)
    np.testing.assert_allclose(out, [[-5.0, 1.0]])
    np.testing.assert_allclose(desired_speed("cap", [36.0, 36.0], [20.0, np.nan]), [20, 36])
    np.testing.assert_allclose(desired_speed("hold", [36.0, 36.0], [20.0, np.nan]), [36, 36])


@pytest.mark.parametrize("bad", ["Cap", "capped", 1, ""])
def test_unknown_actuation_is_refused(bad):
    with pytest.raises(ValueError, match="speed_actuation must be one of"):
        actuated_acceleration(bad, 0.0, 1.0, 1.0, 0.2, decel_limit=5, accel_limit=3)
    with pytest.raises(ValueError, match="speed_actuation"):
        resolve_gate_setup("combined", "B", {"speed_actuation": bad})
    with pytest.raises(ValueError, match="speed_actuation"):
        OVERTAKE_PRESET.with_(speed_actuation=bad)


def _free(v, v0):
    return max(3.0 * (1.0 - (v / v0) ** 4), -6.0)


def _expected(mode: str, v: float, dt: float) -> float:
    if mode == "target":
        return _free(v, V_STAR)
    if mode == "cap":
        return min(_free(v, V_STAR), max((V_STAR - v) / dt, -5.0))
    return min(_free(v, V_CAR), max((V_STAR - v) / dt, -5.0), 3.0)


def _after_notice(ep):
    """(dt, speed, acceleration of each step) from the tick at which v* drops to V_STAR."""
    t, v, ref = (np.asarray(ep.trace[k], float) for k in ("t", "speed", "reference_speed"))
    k = int(np.argmax(ref < V_CAR - 1.0))
    assert ref[k] == pytest.approx(V_STAR, abs=2e-3)
    dt = float(np.median(np.diff(t)))
    return dt, v[k:], np.diff(v[k:]) / dt


def _check_trace(mode: str, dt: float, v: np.ndarray, acc: np.ndarray, seconds: float,
                 atol: float) -> None:
    n = int(round(seconds / dt))
    expected = np.array([_expected(mode, vi, dt) for vi in v[:n]])
    np.testing.assert_allclose(acc[:n], expected, atol=atol)
    if mode == "target":  # gentle: still 0.4 m/s or more above v* 4 s after the notice
        assert v[int(round(4.0 / dt))] > V_STAR + 0.4
    else:  # at v* within 2.5 s, never above it again (while it stays behind the HGV)
        np.testing.assert_array_less(v[int(round(2.6 / dt)):n] - V_STAR, 1e-6)


@pytest.mark.parametrize("mode", SPEED_ACTUATIONS)
def test_highway_engine_trace(mode):
    ep = get_engine("highway").run_overtake(
        OVERTAKE_PRESET.with_(speed_actuation=mode, duration=14.0), seed=0)
    dt, v, acc = _after_notice(ep)
    assert dt == pytest.approx(1 / 15)
    # highway-env integrates the speed exactly as commanded: to round-off.
    _check_trace(mode, dt, v, acc, 6.0, atol=1e-6)
    if mode == "hold":
        # -5 m/s^2 for every whole frame between the speed at the notice and v*: 2.4 s
        n_brake = int(np.sum(np.isclose(acc[:60], -5.0)))
        assert n_brake == int((v[0] - V_STAR) / (5.0 * dt)) >= 35


@pytest.mark.parametrize("mode", SPEED_ACTUATIONS)
def test_sumo_idm_trace(mode):
    pytest.importorskip("libsumo")
    ep = SumoEngine("idm").run_overtake(
        OVERTAKE_PRESET.with_(speed_actuation=mode, duration=14.0), seed=0)
    dt, v, acc = _after_notice(ep)
    assert dt == pytest.approx(0.2)
    # SUMO's own IDM (cap, hold below v*) integrates in sub-steps: a few cm/s^2 apart from
    # highway-env's one Euler step; the bounds and the target drive are exact.
    _check_trace(mode, dt, v, acc, 6.0, atol=0.1)


def test_sumo_krauss_target_is_its_cap_and_hold_is_exact():
    pytest.importorskip("libsumo")
    eng = SumoEngine("krauss")
    runs = {m: eng.run_overtake(OVERTAKE_PRESET.with_(speed_actuation=m, duration=14.0),
                                seed=0) for m in SPEED_ACTUATIONS}
    # Krauss has no free-road term: its desired speed is a bound, so target is cap.
    np.testing.assert_array_equal(runs["target"].trace["speed"], runs["cap"].trace["speed"])
    dt, v, acc = _after_notice(runs["hold"])
    # Commanded to v*, within the passenger car's decel (SUMO default 4.5 m/s^2), then held.
    assert acc[0] == pytest.approx(-4.5, abs=1e-6) or v[1] == pytest.approx(V_STAR, abs=1e-6)
    np.testing.assert_allclose(v[4:10], V_STAR, atol=1e-6)


@pytest.mark.parametrize("mode", SPEED_ACTUATIONS)
def test_batch_engine_trace(mode):
    """A car alone on main in a batch run (white box: the batch engine has no overtake scene)."""
    from momentum_highway.engines import batch

    setup = resolve_gate_setup("combined", "B", {"speed_actuation": mode}, duration=200.0)
    run = batch._BatchRun(setup, [0], slots=4)
    car = [k.name for k in setup.fleet.kinds].index("car")
    a = run.a
    run.valid[0, 0] = True
    for key, value in {"kind": car, "s": setup.network.approach_length + 50.0, "y": 0.0,
                       "v": V_CAR, "lane": 0, "tlane": 0, "route": batch.MAIN, "timer": 0.0,
                       "vid": 0, "t_enter": 0.0, "compliant": 1.0, "lat_v": 0.0}.items():
        a[key][0, 0] = value
    a["vref"][0, 0] = V_STAR
    a["v0"][0, 0] = float(desired_speed(mode, V_CAR, V_STAR))
    speeds = [V_CAR]
    for _ in range(int(6.0 / run.dt) + 1):
        run._move(run.p, run.dt)
        speeds.append(float(a["v"][0, 0]))
    v = np.array(speeds)
    _check_trace(mode, run.dt, v, np.diff(v) / run.dt, 6.0, atol=1e-9)
