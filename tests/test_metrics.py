"""Tests of momentum_highway.metrics: exposure over S_i, exceedance, and the per-vehicle tracker.

Exposure (DESIGN.md, the authors' code): dv_self_i = max_{j in S_i} m_j/(m_i+m_j) max(0, v_i-v_j),
dv_other_i = max_{j in S_i} m_i/(m_i+m_j) max(0, v_i-v_j); risk is the time integral of
max(0, dv - threshold) over the stay on the controlled road; summaries average over vehicles
that drove on it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from momentum_highway.metrics import ExposureTracker, exceedance, exposure

# i: car 2000 kg at x=0, 30 m/s; j: HGV 20000 kg at 100 m, 20 m/s; k: moto 200 kg at 200 m, 25 m/s.
X = [0.0, 100.0, 200.0]
V = [30.0, 20.0, 25.0]
M = [2000.0, 20000.0, 200.0]


def test_exposure_hand_example():
    # S_i = {j, k}: on j, closing 10: self 20000/22000*10 = 9.0909, other 2000/22000*10 = 0.9091
    #               on k, closing 5:  self 200/2200*5 = 0.4545,     other 2000/2200*5 = 4.5455
    # The worst of each is taken separately: self from j, other from k.
    # S_j = {} (k is faster), S_k = {} (nobody ahead).
    dv_self, dv_other = exposure(X, [0, 0, 0], V, M)
    assert dv_self == pytest.approx([100.0 / 11.0, 0.0, 0.0])
    assert dv_other == pytest.approx([50.0 / 11.0, 0.0, 0.0])


def test_exposure_respects_radius():
    # With a 150 m radius only j is in S_i.
    dv_self, dv_other = exposure(X, [0, 0, 0], V, M, radius=150.0)
    assert dv_self == pytest.approx([100.0 / 11.0, 0.0, 0.0])
    assert dv_other == pytest.approx([10.0 / 11.0, 0.0, 0.0])


def test_exposure_zero_when_set_empty():
    # Alone; on different roads; everybody ahead faster; everybody farther than 300 m.
    assert exposure([0.0], [0], [30.0], [1000.0]) == (pytest.approx([0.0]), pytest.approx([0.0]))
    for x, road, v in [
        (X, [0, 1, 2], V),
        (X, [0, 0, 0], [10.0, 20.0, 25.0]),
        ([0.0, 400.0, 800.0], [0, 0, 0], V),
    ]:
        dv_self, dv_other = exposure(x, road, v, M)
        assert np.all(dv_self == 0.0) and np.all(dv_other == 0.0)


def test_exposure_equal_speed_in_set_gives_zero():
    dv_self, dv_other = exposure([0.0, 50.0], [0, 0], [20.0, 20.0], [300.0, 20000.0])
    assert dv_self.tolist() == [0.0, 0.0] and dv_other.tolist() == [0.0, 0.0]


def test_exposure_worked_example():
    # 200 kg motorcycle 50 m behind a 20000 kg HGV, closing at 10 m/s.
    dv_self, dv_other = exposure([0.0, 50.0], [0, 0], [30.0, 20.0], [200.0, 20000.0])
    assert dv_self[0] == pytest.approx(9.900990099)
    assert dv_other[0] == pytest.approx(0.0990099010)
    # Roles swapped.
    dv_self, dv_other = exposure([0.0, 50.0], [0, 0], [30.0, 20.0], [20000.0, 200.0])
    assert dv_self[0] == pytest.approx(0.0990099010)
    assert dv_other[0] == pytest.approx(9.900990099)


def test_exposure_batch_and_padding():
    # Run 0: the hand example plus a standing padding slot 50 m ahead of i (mass NaN).
    # Run 1: the hand example without k.
    x = np.array([[0.0, 100.0, 200.0, 50.0], [0.0, 100.0, 0.0, 0.0]])
    v = np.array([[30.0, 20.0, 25.0, 0.0], [30.0, 20.0, 0.0, 0.0]])
    m = np.array([[2000.0, 20000.0, 200.0, np.nan], [2000.0, 20000.0, np.nan, np.nan]])
    valid = np.array([[True, True, True, False], [True, True, False, False]])
    dv_self, dv_other = exposure(x, np.zeros((2, 4)), v, m, valid=valid)
    assert dv_self.shape == (2, 4)
    assert dv_self[0, :3] == pytest.approx([100.0 / 11.0, 0.0, 0.0])
    assert dv_other[0, :3] == pytest.approx([50.0 / 11.0, 0.0, 0.0])
    assert dv_self[1, :2] == pytest.approx([100.0 / 11.0, 0.0])
    assert dv_other[1, :2] == pytest.approx([10.0 / 11.0, 0.0])
    # Padding itself reports zero.
    assert dv_self[0, 3] == 0.0 and dv_other[1, 2:].tolist() == [0.0, 0.0]


def test_exceedance():
    # max(0, dv - 7) * 0.5
    out = exceedance([5.0, 7.0, 10.0], 7.0, 0.5)
    assert out == pytest.approx([0.0, 0.0, 1.5])
    assert exceedance(8.0, 7.0, 1.0) == pytest.approx(1.0)


# --- ExposureTracker -------------------------------------------------------------------------
def _fed_tracker() -> ExposureTracker:
    """Thresholds self 5, other 8. Vehicle 1 and 2 drive on the road, 3 never does."""
    tr = ExposureTracker(dv_self_max=5.0, dv_other_max=8.0)
    tr.register(1, "car", 2000.0, 1, "main")
    tr.register(2, "hgv", 20000.0, 2, "main")
    tr.register(3, "motorcycle", 200.0, 0, "alt")
    ids = [1, 2, 3]
    # t=0, dt=1: only 1 on the road: self +1 (6-5), other +1 (9-8). 2's 9/0 and 3's values
    # must be ignored (not on the road).
    tr.update(0.0, 1.0, ids, [True, False, False], [6.0, 9.0, 100.0], [9.0, 0.0, 100.0])
    # t=1, dt=1: 1: self +0 (4<5), other +2.5 (10.5-8); 2 enters: self +3 (8-5), other +0.
    tr.update(1.0, 1.0, ids, [True, True, False], [4.0, 8.0, 100.0], [10.5, 8.0, 100.0])
    # t=2, dt=0.5: 1: self +1.0 ((7-5)*0.5), other +0; 2: self +0, other +0.5 ((9-8)*0.5).
    tr.update(2.0, 0.5, ids, [True, True, False], [7.0, 5.0, 0.0], [8.0, 9.0, 0.0])
    tr.leave(1, 2.5)
    # t=3, dt=1: 1 has left (off the road, its 50s must not count); 2 at the thresholds: +0.
    tr.update(3.0, 1.0, ids, [False, True, False], [50.0, 5.0, 0.0], [50.0, 8.0, 0.0])
    tr.leave(2, 4.0)
    tr.leave(3, 5.0)  # never entered: no exit time either
    tr.leave(1, 10.0)  # second leave does not move the exit time
    return tr


def test_tracker_risk_integrals():
    r = _fed_tracker().records
    assert r[1].risk_self == pytest.approx(2.0)  # 1 + 0 + 1.0
    assert r[1].risk_other == pytest.approx(3.5)  # 1 + 2.5 + 0
    assert r[2].risk_self == pytest.approx(3.0)  # 3 + 0 + 0
    assert r[2].risk_other == pytest.approx(0.5)  # 0 + 0.5 + 0
    assert r[3].risk_self == 0.0 and r[3].risk_other == 0.0
    # Maxima over on-road steps only.
    assert (r[1].max_dv_self, r[1].max_dv_other) == (7.0, 10.5)
    assert (r[2].max_dv_self, r[2].max_dv_other) == (8.0, 9.0)


def test_tracker_times():
    r = _fed_tracker().records
    assert (r[1].t_enter, r[1].t_exit, r[1].travel_time) == (0.0, 2.5, 2.5)
    assert (r[2].t_enter, r[2].t_exit, r[2].travel_time) == (1.0, 4.0, 3.0)
    assert (r[3].t_enter, r[3].t_exit, r[3].travel_time) == (None, None, None)
    assert (r[1].kind, r[1].mass, r[1].momentum_class, r[1].route) == ("car", 2000.0, 1, "main")


def test_tracker_summary_counts_only_vehicles_that_entered():
    s = _fed_tracker().summary()
    assert s["vehicles_on_road"] == 2
    assert s["risk_self"] == pytest.approx((2.0 + 3.0) / 2)
    assert s["risk_other"] == pytest.approx((3.5 + 0.5) / 2)
    assert s["travel_time_s"] == pytest.approx((2.5 + 3.0) / 2)


def test_tracker_summary_vehicle_still_on_road():
    # A vehicle on the road at the end counts for risk but not for travel time.
    tr = ExposureTracker(5.0, 8.0)
    tr.register(1, "car", 2000.0, 1, "main")
    tr.register(2, "car", 2000.0, 1, "main")
    tr.update(0.0, 1.0, [1, 2], [True, True], [7.0, 5.0], [8.0, 12.0])
    tr.leave(1, 1.0)
    s = tr.summary()
    assert s["vehicles_on_road"] == 2
    assert s["risk_self"] == pytest.approx(1.0)  # (2 + 0) / 2
    assert s["risk_other"] == pytest.approx(2.0)  # (0 + 4) / 2
    assert s["travel_time_s"] == pytest.approx(1.0)


def test_tracker_empty_summary():
    s = ExposureTracker(5.0, 8.0).summary()
    assert s["vehicles_on_road"] == 0
    assert s["risk_self"] == 0.0 and s["risk_other"] == 0.0
    assert math.isnan(s["travel_time_s"])


def test_tracker_with_exposure_arrays():
    # End to end: the hand example for two 1 s steps with thresholds 5 / 4 m/s.
    tr = ExposureTracker(5.0, 4.0)
    for vid in range(3):
        tr.register(vid, "x", M[vid], 0, "main")
    for t in (0.0, 1.0):
        dv_self, dv_other = exposure(X, [0, 0, 0], V, M)
        tr.update(t, 1.0, np.arange(3), np.ones(3, bool), dv_self, dv_other)
    # Vehicle 0: 2 * (100/11 - 5) self, 2 * (50/11 - 4) other.
    assert tr.records[0].risk_self == pytest.approx(2 * (100 / 11 - 5))
    assert tr.records[0].risk_other == pytest.approx(2 * (50 / 11 - 4))
    assert tr.records[1].risk_self == 0.0
