"""The overtake case study on the real env (paper Sec. III-C, Fig. 11)."""

import numpy as np
import pytest

from momentum_highway.experiments.overtake import expected_reference_speed, run_overtake
from momentum_highway.scenarios import DV_OTHER_MAX_PAPER, DV_SELF_MAX_PAPER
from momentum_highway.units import kmh, to_kmh

TRANSIENT = 12.0  # s after the leader enters the radius: IDM needs this to settle on v*


def settled(trace, summary):
    return (trace["t"] > summary["t_notice_s"] + TRANSIENT) & (trace["gap"] > 0)


def test_car_behind_hgv_slows_to_60_plus_26_and_overtakes():
    res = run_overtake("hgv", "car", speed_control=True)
    tr, s = res["trace"], res["summary"]
    # r = min(22500/20000 * 23.19, 22500/2500 * 30.86) = 26.09 km/h above the HGV's 60.
    assert s["expected_reference_kmh"] == pytest.approx(86.09, abs=0.01)
    assert s["speed_at_notice_kmh"] == pytest.approx(130.0, abs=0.5)
    assert s["speed_alongside_kmh"] == pytest.approx(86.09, abs=1.0)
    assert s["overtaken"] and not s["crashed"]
    window = settled(tr, s)
    assert window.sum() > 100
    assert to_kmh(tr["dv_self"][window].max()) <= 23.19 + 0.1
    assert to_kmh(tr["dv_other"][window].max()) <= 30.86
    # Once past the leader the car is free again and returns to the limit.
    assert to_kmh(tr["speed"][-1]) == pytest.approx(130.0, abs=0.5)


def test_without_speed_control_the_car_arrives_at_130():
    res = run_overtake("hgv", "car", speed_control=False)
    s = res["summary"]
    assert s["speed_alongside_kmh"] == pytest.approx(130.0, abs=1.0)
    # dv_self = 20000/22500 * 70 km/h = 62.2 km/h, far over the threshold.
    assert s["max_dv_self_kmh"] == pytest.approx(62.2, abs=0.3)
    assert s["risk_self"] > 0 and s["overtaken"]


def test_stranded_car_floors_the_reference_at_60_and_the_threshold_is_exceeded():
    res = run_overtake("stranded", "car", speed_control=True)
    tr, s = res["trace"], res["summary"]
    window = settled(tr, s)
    np.testing.assert_allclose(to_kmh(tr["reference_speed"][window]), 60.0, atol=1e-6)
    # At 60 km/h onto a standing car of equal mass: dv = 30 km/h each; self > 23.19.
    assert to_kmh(tr["dv_self"][window]).min() == pytest.approx(30.0, abs=0.2)
    assert s["time_dv_self_over_s"] > 5
    assert s["overtaken"]


@pytest.mark.parametrize("leader,follower,expected", [
    ("hgv", "motorcycle", 60 + 20300 / 20000 * 23.19),
    ("motorcycle", "hgv", 60 + 20300 / 20000 * 30.86),
    ("motorcycle", "car", 60 + 2800 / 2500 * 30.86),
])
def test_reference_speed_of_each_pair(leader, follower, expected):
    cfg = {"dv_self_max": DV_SELF_MAX_PAPER, "dv_other_max": DV_OTHER_MAX_PAPER,
           "v_max": kmh(130), "v_min": kmh(60)}
    assert to_kmh(expected_reference_speed(leader, follower, cfg)) == pytest.approx(expected)


def test_hgv_behind_motorcycle_is_bound_by_risk_to_the_other():
    res = run_overtake("motorcycle", "hgv", speed_control=True)
    tr, s = res["trace"], res["summary"]
    window = settled(tr, s)
    # The motorcycle's exposure sits at its threshold; the HGV's own is tiny.
    assert to_kmh(tr["dv_other"][window]).max() == pytest.approx(30.86, abs=0.15)
    assert to_kmh(tr["dv_self"][window]).max() < 1.0
