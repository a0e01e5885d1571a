"""Tests of the momentum speed controller (paper Sec. III-B) and its set S_i.

v_i* = max(v_min_i, min(v_max_i, min_{j in S_i} (v_j + r_ij))), with S_i the vehicles on the
same road (any lane: the controller only sees longitudinal positions), ahead of i by
0 < x_j - x_i <= radius, and not faster than i (v_j <= v_i).

Most hand examples use round SI thresholds dv_self_max = 6 m/s, dv_other_max = 9 m/s so the
caps are easy to check: r_ij = min((m_i+m_j)/m_j * 6, (m_i+m_j)/m_i * 9).
"""

from __future__ import annotations

import numpy as np
import pytest

from momentum_highway.controllers import MomentumSpeedController, ahead_set
from momentum_highway.physics import closing_speed_cap
from momentum_highway.scenarios import SpeedControlConfig
from momentum_highway.units import kmh, to_kmh

DV_S, DV_O = 6.0, 9.0


@pytest.fixture
def ctrl() -> MomentumSpeedController:
    return MomentumSpeedController(DV_S, DV_O, radius=300.0)


def _pair(ctrl, gap, v_lead, *, road=(0, 0), v_follow=30.0, m=(2000.0, 20000.0), v_max=40.0):
    """v* of a follower at x=0 and a leader ``gap`` m ahead."""
    return ctrl.reference_speeds([0.0, gap], list(road), [v_follow, v_lead], list(m), v_max)


# Car (2000 kg) behind an HGV (20000 kg): r = min(22000/20000*6, 22000/2000*9) = min(6.6, 99).
R_CAR_HGV = 6.6


def test_single_slower_leader_caps_follower(ctrl):
    v = _pair(ctrl, 100.0, 10.0)
    assert v[0] == pytest.approx(10.0 + R_CAR_HGV)
    assert v[1] == pytest.approx(40.0)  # nobody ahead of the leader


def test_radius_299_counts_301_ignored(ctrl):
    assert _pair(ctrl, 299.0, 10.0)[0] == pytest.approx(16.6)
    assert _pair(ctrl, 300.0, 10.0)[0] == pytest.approx(16.6)  # 0 < gap <= radius
    assert _pair(ctrl, 301.0, 10.0)[0] == pytest.approx(40.0)


def test_radius_is_a_parameter():
    c = MomentumSpeedController(DV_S, DV_O, radius=100.0)
    assert _pair(c, 99.0, 10.0)[0] == pytest.approx(16.6)
    assert _pair(c, 101.0, 10.0)[0] == pytest.approx(40.0)


def test_faster_vehicle_ahead_ignored(ctrl):
    assert _pair(ctrl, 100.0, 30.5)[0] == pytest.approx(40.0)


def test_equal_speed_vehicle_ahead_counts(ctrl):
    # "not faster": v_j == v_i is in S_i and caps i at v_j + r = 36.6 < 40.
    assert _pair(ctrl, 100.0, 30.0)[0] == pytest.approx(30.0 + R_CAR_HGV)


def test_vehicle_behind_or_alongside_ignored(ctrl):
    # Slower HGV 100 m behind, or at the same position (e.g. in the next lane).
    assert _pair(ctrl, -100.0, 10.0)[0] == pytest.approx(40.0)
    assert _pair(ctrl, 0.0, 10.0)[0] == pytest.approx(40.0)


def test_other_road_ignored(ctrl):
    assert _pair(ctrl, 100.0, 10.0, road=(0, 1))[0] == pytest.approx(40.0)
    assert _pair(ctrl, 100.0, 10.0, road=("main", "alt"))[0] == pytest.approx(40.0)
    assert _pair(ctrl, 100.0, 10.0, road=("main", "main"))[0] == pytest.approx(16.6)


def test_min_over_several_slower_vehicles(ctrl):
    # i: car 2000 kg at x=0, 35 m/s. Ahead:
    #   j1 HGV 20000 kg at 100 m, 20 m/s: r = min(22000/20000*6, 22000/2000*9) = 6.6  -> 26.6
    #   j2 moto 200 kg at 200 m, 15 m/s:  r = min(2200/200*6, 2200/2000*9) = 9.9    -> 24.9
    #   j3 car 2000 kg at 280 m, 20 m/s:  r = min(2*6, 2*9) = 12                    -> 32.0
    # v_i* = min(40, 26.6, 24.9, 32.0) = 24.9 (the motorcycle binds, through dv_other).
    # j1 (20 m/s) sees j2 (15 <= 20, gap 100): r = min(20200/200*6, 20200/20000*9) = 9.09
    #   -> 24.09, and j3 (20 <= 20, gap 180): r = min(22000/2000*6, 22000/20000*9) = 9.9
    #   -> 29.9; so v* = min(25, 24.09) = 24.09.
    # j2 (15 m/s): j3 at 20 m/s is faster -> ignored -> v_max 30. j3: nobody ahead -> 33.
    x = [0.0, 100.0, 200.0, 280.0]
    v = [35.0, 20.0, 15.0, 20.0]
    m = [2000.0, 20000.0, 200.0, 2000.0]
    v_max = np.array([40.0, 25.0, 30.0, 33.0])
    out = ctrl.reference_speeds(x, [0, 0, 0, 0], v, m, v_max)
    assert out == pytest.approx([24.9, 24.09, 30.0, 33.0])
    # Take the motorcycle out: the HGV binds for i, j1 is only bound by j3 (29.9 > 25).
    keep = [0, 1, 3]
    out = ctrl.reference_speeds(np.take(x, keep), [0, 0, 0], np.take(v, keep),
                                np.take(m, keep), v_max[keep])
    assert out == pytest.approx([26.6, 25.0, 33.0])


def test_order_of_vehicles_does_not_matter(ctrl):
    x = np.array([0.0, 100.0, 200.0, 280.0])
    v = np.array([35.0, 20.0, 15.0, 20.0])
    m = np.array([2000.0, 20000.0, 200.0, 2000.0])
    v_max = np.array([40.0, 25.0, 30.0, 33.0])
    perm = np.array([2, 0, 3, 1])
    out = ctrl.reference_speeds(x[perm], np.zeros(4), v[perm], m[perm], v_max[perm])
    assert out == pytest.approx(np.array([24.9, 24.09, 30.0, 33.0])[perm])


def test_v_min_floor_and_v_max_cap_per_vehicle(ctrl):
    x = [0.0, 100.0, 200.0, 280.0]
    v = [35.0, 20.0, 15.0, 20.0]
    m = [2000.0, 20000.0, 200.0, 2000.0]
    v_max = [40.0, 25.0, 30.0, 33.0]
    # Floor only the first vehicle (24.9 -> 26); the others keep their values.
    out = ctrl.reference_speeds(x, [0] * 4, v, m, v_max, v_min=[26.0, 0.0, 0.0, 0.0])
    assert out == pytest.approx([26.0, 24.09, 30.0, 33.0])
    # A scalar floor applies to everybody that is below it.
    out = ctrl.reference_speeds(x, [0] * 4, v, m, v_max, v_min=24.5)
    assert out == pytest.approx([24.9, 24.5, 30.0, 33.0])
    # A tighter per-vehicle v_max wins over the momentum cap.
    out = ctrl.reference_speeds(x, [0] * 4, v, m, [20.0, 25.0, 12.0, 33.0])
    assert out == pytest.approx([20.0, 24.09, 12.0, 33.0])


def test_paper_overtake_numbers():
    # Paper thresholds; follower at 130 km/h 200 m behind a 60 km/h leader; v in [60, 130].
    ctrl = MomentumSpeedController(kmh(23.19), kmh(30.86))
    cases = {
        # (follower mass, leader mass, leader speed km/h): v* km/h
        (2500.0, 20000.0, 60.0): 60 + 22500 / 20000 * 23.19,  # 86.09
        (300.0, 20000.0, 60.0): 60 + 20300 / 20000 * 23.19,  # 83.54
        (20000.0, 300.0, 60.0): 60 + 20300 / 20000 * 30.86,  # 91.32
        (2500.0, 2500.0, 0.0): 60.0,  # stranded car: 46.38 < floor 60
    }
    for (m_i, m_j, v_j), expected in cases.items():
        out = ctrl.reference_speeds([0.0, 200.0], [0, 0], [kmh(130), kmh(v_j)], [m_i, m_j],
                                    [kmh(130), kmh(max(v_j, 60.0))], kmh(60))
        assert to_kmh(out[0]) == pytest.approx(expected, rel=1e-12)


def test_from_config_uses_paper_defaults():
    c = MomentumSpeedController.from_config(SpeedControlConfig())
    assert c.dv_self_max == pytest.approx(kmh(23.19))
    assert c.dv_other_max == pytest.approx(kmh(30.86))
    assert c.radius == 300.0 and c.period == 1.0


def test_closing_caps_match_physics(ctrl):
    m = np.array([300.0, 2500.0, 20000.0])
    caps = ctrl.closing_caps(m)
    assert caps.shape == (3, 3)
    for i in range(3):
        for j in range(3):
            assert caps[i, j] == pytest.approx(closing_speed_cap(m[i], m[j], DV_S, DV_O))


# --- ahead_set -------------------------------------------------------------------------------
def test_ahead_set_matrix():
    # [i, j] is True when j is in S_i.
    x = [0.0, 100.0, 350.0, 50.0]
    road = [0, 0, 0, 1]
    v = [30.0, 20.0, 10.0, 5.0]
    s = ahead_set(x, road, v, 300.0)
    expected = np.array([
        [False, True, False, False],  # 2 is 350 m ahead (> 300); 3 is on road 1
        [False, False, True, False],  # 2 is 250 m ahead and slower
        [False, False, False, False],  # nobody ahead
        [False, False, False, False],  # alone on road 1
    ])
    assert s.dtype == bool
    np.testing.assert_array_equal(s, expected)


def test_ahead_set_valid_mask_and_batch():
    x = np.array([[0.0, 100.0, 50.0], [0.0, 10.0, 20.0]])
    v = np.array([[30.0, 20.0, 0.0], [30.0, 20.0, 10.0]])
    s = ahead_set(x, np.zeros((2, 3)), v, 300.0, valid=[[True, True, False], [True, True, True]])
    assert s.shape == (2, 3, 3)
    np.testing.assert_array_equal(s[0], [[False, True, False], [False] * 3, [False] * 3])
    np.testing.assert_array_equal(
        s[1], [[False, True, True], [False, False, True], [False] * 3]
    )


# --- batch axis and padding ------------------------------------------------------------------
def _brute_force(x, road, v, m, v_max, v_min, radius):
    """Independent loop implementation of the paper's formula."""
    out = np.empty(len(x))
    for i in range(len(x)):
        bound = np.inf
        for j in range(len(x)):
            gap = x[j] - x[i]
            if road[j] == road[i] and 0 < gap <= radius and v[j] <= v[i]:
                bound = min(bound, v[j] + closing_speed_cap(m[i], m[j], DV_S, DV_O))
        out[i] = max(v_min[i], min(v_max[i], bound))
    return out


def _random_runs(rng, runs, n):
    x = rng.uniform(0.0, 800.0, (runs, n))
    road = rng.integers(0, 2, (runs, n))
    v = rng.uniform(0.0, 36.0, (runs, n))
    m = rng.choice([200.0, 300.0, 2000.0, 2500.0, 20000.0], (runs, n))
    v_max = rng.choice([kmh(60), kmh(100), kmh(130)], (runs, n))
    v_min = rng.choice([0.0, kmh(30)], (runs, n))
    valid = rng.random((runs, n)) < 0.7
    return x, road, v, m, v_max, v_min, valid


def test_unbatched_matches_brute_force(ctrl):
    rng = np.random.default_rng(1)
    for _ in range(20):
        x, road, v, m, v_max, v_min, _ = (a[0] for a in _random_runs(rng, 1, 12))
        out = ctrl.reference_speeds(x, road, v, m, v_max, v_min)
        assert out == pytest.approx(_brute_force(x, road, v, m, v_max, v_min, 300.0))


def test_batch_equals_per_run_and_padding_is_inert(ctrl):
    rng = np.random.default_rng(7)
    runs, n = 6, 15
    x, road, v, m, v_max, v_min, valid = _random_runs(rng, runs, n)
    # Padding: placeholders that would bind hard if they counted: standing, heavy-ish, on
    # road 0, spread over the whole road; mass NaN is allowed for padding.
    x = np.where(valid, x, rng.uniform(0.0, 800.0, (runs, n)))
    v = np.where(valid, v, 0.0)
    road = np.where(valid, road, 0)
    m = np.where(valid, m, np.nan)
    out = ctrl.reference_speeds(x, road, v, m, v_max, v_min, valid=valid)
    assert out.shape == (runs, n)
    for r in range(runs):
        k = valid[r]
        single = ctrl.reference_speeds(x[r, k], road[r, k], v[r, k], m[r, k], v_max[r, k],
                                       v_min[r, k])
        assert out[r, k] == pytest.approx(single)
        assert single == pytest.approx(
            _brute_force(x[r, k], road[r, k], v[r, k], m[r, k], v_max[r, k], v_min[r, k], 300.0)
        )


def test_batch_runs_do_not_interact(ctrl):
    # Run 0 has a lone car; run 1 has a standing HGV 100 m ahead of where run 0's car is.
    x = np.array([[0.0, 100.0], [0.0, 100.0]])
    v = np.array([[30.0, 30.0], [30.0, 0.0]])
    m = np.array([[2000.0, 2000.0], [2000.0, 20000.0]])
    valid = np.array([[True, False], [True, True]])
    out = ctrl.reference_speeds(x, np.zeros((2, 2)), v, m, 40.0, valid=valid)
    assert out[0, 0] == pytest.approx(40.0)
    assert out[1, 0] == pytest.approx(0.0 + R_CAR_HGV)


def test_output_shape_follows_speed(ctrl):
    out = ctrl.reference_speeds([0.0], [0], [20.0], [1000.0], 30.0)
    assert out.shape == (1,) and out[0] == pytest.approx(30.0)


# --- validation ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"dv_self_max": 0.0, "dv_other_max": 9.0}, "dv_self_max"),
        ({"dv_self_max": -1.0, "dv_other_max": 9.0}, "dv_self_max"),
        ({"dv_self_max": 6.0, "dv_other_max": 0.0}, "dv_other_max"),
        ({"dv_self_max": 6.0, "dv_other_max": float("nan")}, "dv_other_max"),
        ({"dv_self_max": 6.0, "dv_other_max": 9.0, "radius": 0.0}, "radius"),
        ({"dv_self_max": 6.0, "dv_other_max": 9.0, "period": -1.0}, "period"),
    ],
)
def test_invalid_parameters_raise(kwargs, name):
    with pytest.raises(ValueError, match=name):
        MomentumSpeedController(**kwargs)


def test_invalid_inputs_raise(ctrl):
    with pytest.raises(ValueError, match="speed"):
        ctrl.reference_speeds([0.0, 1.0], [0, 0], [np.nan, 1.0], [1000.0, 1000.0], 30.0)
    with pytest.raises(ValueError, match="position"):
        ctrl.reference_speeds([0.0, np.inf], [0, 0], [1.0, 1.0], [1000.0, 1000.0], 30.0)
    with pytest.raises(ValueError, match="mass"):
        ctrl.reference_speeds([0.0, 1.0], [0, 0], [1.0, 1.0], [1000.0, 0.0], 30.0)
    with pytest.raises(ValueError, match="v_max"):
        ctrl.reference_speeds([0.0, 1.0], [0, 0], [1.0, 1.0], [1000.0, 1000.0], -1.0)
    with pytest.raises(ValueError, match="v_min"):
        ctrl.reference_speeds([0.0, 1.0], [0, 0], [1.0, 1.0], [1000.0, 1000.0], 30.0, -1.0)


def test_road_minimum_gives_way_to_a_vehicle_maximum():
    """A stranded car (v_max 0) on a 60 km/h-minimum road is not asked to drive 60."""
    ctrl = MomentumSpeedController(1.0, 1.0)
    v_ref = ctrl.reference_speeds([0.0, 10.0], [0, 0], [5.0, 0.0], [2500.0, 2500.0],
                                  [36.0, 0.0], v_min=16.67)
    np.testing.assert_allclose(v_ref, [16.67, 0.0])


def test_nan_padding_is_ignored():
    ctrl = MomentumSpeedController(1.0, 1.0)
    v_ref = ctrl.reference_speeds([[0.0, 100.0, np.nan]], [[0, 0, 0]], [[30.0, 10.0, np.nan]],
                                  [[2500.0, 20000.0, np.nan]], 36.0, valid=[[1, 1, 0]])
    expected = ctrl.reference_speeds([0.0, 100.0], [0, 0], [30.0, 10.0], [2500.0, 20000.0], 36.0)
    np.testing.assert_allclose(v_ref[0, :2], expected)
