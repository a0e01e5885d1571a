"""Tests of momentum_highway.physics against the paper's formulas and hand-worked numbers.

Paper Sec. III-A: for a perfectly inelastic 1-D rear-end collision of i (striking) on j (struck)

    dv_i = m_j / (m_i + m_j) |v_i - v_j|,   dv_j = m_i / (m_i + m_j) |v_i - v_j|,
    r_ij = min((m_i + m_j) / m_j * dv_self_max, (m_i + m_j) / m_i * dv_other_max),
    v_i* = max(v_min, min(v_max, v_j + r_ij)).

Paper Sec. II-A: rho_max = m * min(v_vehicle_max, v_road_max); class I is rho <= b0, class II
is b0 < rho <= b1, class III is rho > b1.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from momentum_highway.physics import (
    MomentumClasses,
    closing_speed_cap,
    delta_v,
    max_momentum,
    reference_speed,
)
from momentum_highway.units import kmh, to_kmh

# The paper's thresholds (1 % MAIS3+ for the striking and the struck vehicle).
DV_SELF = kmh(23.19)
DV_OTHER = kmh(30.86)

masses = st.floats(min_value=50.0, max_value=60000.0, allow_nan=False, allow_infinity=False)
speeds = st.floats(min_value=0.0, max_value=80.0, allow_nan=False, allow_infinity=False)
thresholds = st.floats(min_value=0.1, max_value=30.0, allow_nan=False, allow_infinity=False)


# --- delta_v ---------------------------------------------------------------------------------
def test_worked_example_motorcycle_strikes_hgv():
    # 200 kg motorcycle closes on a 20000 kg HGV at 36 km/h = 10 m/s:
    # dv_i = 20000/20200 * 10 = 9.90099 m/s (self), dv_j = 200/20200 * 10 = 0.0990099 m/s.
    dv_i, dv_j = delta_v(200.0, 20000.0, kmh(36.0), 0.0)
    assert dv_i == pytest.approx(9.900990099, rel=1e-9)
    assert dv_j == pytest.approx(0.0990099010, rel=1e-9)
    # The paper rounds these to 9.9 and 0.1 m/s.
    assert round(dv_i, 1) == 9.9
    assert round(dv_j, 1) == 0.1


def test_worked_example_hgv_strikes_motorcycle():
    # Roles swapped: the HGV is i. dv_i = 200/20200 * 10 = 0.099, dv_j = 20000/20200 * 10 = 9.90.
    dv_i, dv_j = delta_v(20000.0, 200.0, kmh(36.0), 0.0)
    assert dv_i == pytest.approx(0.0990099010, rel=1e-9)
    assert dv_j == pytest.approx(9.900990099, rel=1e-9)


def test_worked_example_does_not_depend_on_absolute_speeds():
    # 100 km/h on 64 km/h is the same 36 km/h closing speed.
    assert delta_v(200.0, 20000.0, kmh(100.0), kmh(64.0)) == pytest.approx(
        (9.900990099, 0.0990099010), rel=1e-9
    )


def test_equal_masses_split_closing_speed_in_half():
    assert delta_v(1500.0, 1500.0, 30.0, 18.0) == pytest.approx((6.0, 6.0))


def test_equal_speeds_give_zero():
    assert delta_v(300.0, 20000.0, 25.0, 25.0) == (0.0, 0.0)


@settings(max_examples=200, deadline=None)
@given(masses, masses, speeds, speeds)
def test_momentum_is_conserved(m_i, m_j, v_i, v_j):
    dv_i, dv_j = delta_v(m_i, m_j, v_i, v_j)
    assert m_i * dv_i == pytest.approx(m_j * dv_j, rel=1e-9, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(masses, masses, speeds, speeds)
def test_speed_changes_add_up_to_closing_speed(m_i, m_j, v_i, v_j):
    dv_i, dv_j = delta_v(m_i, m_j, v_i, v_j)
    assert dv_i >= 0.0 and dv_j >= 0.0
    assert dv_i + dv_j == pytest.approx(abs(v_i - v_j), rel=1e-9, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(masses, masses, speeds, speeds)
def test_symmetric_in_closing_speed_and_roles(m_i, m_j, v_i, v_j):
    # Depends on |v_i - v_j| only: swapping the speeds changes nothing ...
    assert delta_v(m_i, m_j, v_i, v_j) == pytest.approx(delta_v(m_i, m_j, v_j, v_i), rel=1e-12)
    # ... and swapping the vehicles swaps the two speed changes.
    dv_i, dv_j = delta_v(m_i, m_j, v_i, v_j)
    assert delta_v(m_j, m_i, v_j, v_i) == pytest.approx((dv_j, dv_i), rel=1e-12)


def test_lighter_vehicle_always_takes_the_larger_change():
    dv_i, dv_j = delta_v(2500.0, 20000.0, 30.0, 20.0)
    # 20000/22500 * 10 = 8.889 to the car, 2500/22500 * 10 = 1.111 to the HGV.
    assert dv_i == pytest.approx(80.0 / 9.0)
    assert dv_j == pytest.approx(10.0 / 9.0)


def test_scalar_in_float_out():
    dv_i, dv_j = delta_v(200, 20000, 10, 0)
    assert type(dv_i) is float and type(dv_j) is float
    assert type(closing_speed_cap(2500, 20000, DV_SELF, DV_OTHER)) is float
    assert type(reference_speed(10.0, 2500, 20000, 0.0, 36.0, DV_SELF, DV_OTHER)) is float
    assert type(max_momentum(300, 40.0, 36.0)) is float


def test_delta_v_broadcasts():
    m_i = np.array([[200.0], [20000.0]])  # (2, 1)
    m_j = np.array([200.0, 2000.0, 20000.0])  # (3,)
    dv_i, dv_j = delta_v(m_i, m_j, 10.0, np.zeros(3))
    assert isinstance(dv_i, np.ndarray) and dv_i.shape == (2, 3) and dv_j.shape == (2, 3)
    # Row 0 column 2 is the worked example; row 1 column 0 its mirror.
    assert dv_i[0, 2] == pytest.approx(9.900990099)
    assert dv_j[1, 0] == pytest.approx(9.900990099)
    assert dv_i[0, 0] == pytest.approx(5.0)
    # Element-wise equal to the scalar call.
    for a in range(2):
        for b in range(3):
            assert (dv_i[a, b], dv_j[a, b]) == pytest.approx(delta_v(m_i[a, 0], m_j[b], 10.0, 0.0))


# --- closing_speed_cap ------------------------------------------------------------------------
def test_cap_car_behind_hgv():
    # (2500 + 20000)/20000 * 23.19 = 26.089 km/h (self binds); /2500 * 30.86 = 277.7 km/h.
    r = closing_speed_cap(2500.0, 20000.0, DV_SELF, DV_OTHER)
    assert to_kmh(r) == pytest.approx(1.125 * 23.19, rel=1e-12)
    assert to_kmh(r) == pytest.approx(26.09, abs=0.005)


def test_cap_motorcycle_behind_hgv():
    # 20300/20000 * 23.19 = 23.538 km/h (self binds); 20300/300 * 30.86 = 2088 km/h.
    r = closing_speed_cap(300.0, 20000.0, DV_SELF, DV_OTHER)
    assert to_kmh(r) == pytest.approx(20300 / 20000 * 23.19, rel=1e-12)
    assert to_kmh(r) == pytest.approx(23.54, abs=0.005)


def test_cap_hgv_behind_motorcycle():
    # 20300/300 * 23.19 = 1569 km/h; 20300/20000 * 30.86 = 31.323 km/h (other binds).
    r = closing_speed_cap(20000.0, 300.0, DV_SELF, DV_OTHER)
    assert to_kmh(r) == pytest.approx(20300 / 20000 * 30.86, rel=1e-12)
    assert to_kmh(r) == pytest.approx(31.32, abs=0.005)


@pytest.mark.parametrize("m", [300.0, 2500.0, 20000.0])
@pytest.mark.parametrize(("s", "o"), [(5.0, 7.0), (7.0, 5.0), (6.0, 6.0)])
def test_cap_equal_masses(m, s, o):
    assert closing_speed_cap(m, m, s, o) == pytest.approx(min(2 * s, 2 * o))


@settings(max_examples=200, deadline=None)
@given(masses, masses, thresholds, thresholds, speeds)
def test_cap_keeps_both_changes_within_thresholds_exactly_at_the_bound(m_i, m_j, s, o, v_j):
    r = closing_speed_cap(m_i, m_j, s, o)
    dv_i, dv_j = delta_v(m_i, m_j, v_j + r, v_j)
    tol = 1e-9
    assert dv_i <= s * (1 + tol) and dv_j <= o * (1 + tol)
    # The bound is tight: one of the two constraints is active.
    assert max(dv_i / s, dv_j / o) == pytest.approx(1.0, rel=1e-9)
    # And a slightly larger closing speed violates it.
    dv_i2, dv_j2 = delta_v(m_i, m_j, v_j + r * (1 + 1e-6), v_j)
    assert dv_i2 > s or dv_j2 > o


def test_cap_broadcasts():
    r = closing_speed_cap(np.array([300.0, 2500.0, 20000.0])[:, None],
                          np.array([300.0, 2500.0, 20000.0]), DV_SELF, DV_OTHER)
    assert r.shape == (3, 3)
    assert to_kmh(r[1, 2]) == pytest.approx(26.08875)
    assert to_kmh(r[0, 2]) == pytest.approx(23.53785)
    assert to_kmh(r[2, 0]) == pytest.approx(31.32290, rel=1e-6)
    assert np.allclose(np.diag(r), 2 * DV_SELF)  # equal masses: min(2 s, 2 o) = 2 s


# --- reference_speed --------------------------------------------------------------------------
def test_reference_speed_car_behind_slow_hgv():
    # 60 km/h + 26.089 km/h = 86.09 km/h, inside [60, 130].
    v = reference_speed(kmh(60), 2500.0, 20000.0, kmh(60), kmh(130), DV_SELF, DV_OTHER)
    assert to_kmh(v) == pytest.approx(60 + 1.125 * 23.19, rel=1e-12)
    assert to_kmh(v) == pytest.approx(86.09, abs=0.005)


def test_reference_speed_stranded_car_floors_at_v_min():
    # Car on a stranded car: r = 2*23.19 = 46.38 km/h < 60 km/h, so the floor binds.
    v = reference_speed(0.0, 2500.0, 2500.0, kmh(60), kmh(130), DV_SELF, DV_OTHER)
    assert to_kmh(v) == pytest.approx(60.0)
    # Without a floor the same vehicle would get the cap itself.
    v0 = reference_speed(0.0, 2500.0, 2500.0, 0.0, kmh(130), DV_SELF, DV_OTHER)
    assert to_kmh(v0) == pytest.approx(2 * 23.19)


def test_reference_speed_capped_at_v_max():
    # HGV behind a 60 km/h motorcycle: 60 + 31.32 = 91.32 km/h; cap it with v_max = 80 km/h.
    v = reference_speed(kmh(60), 20000.0, 300.0, 0.0, kmh(80), DV_SELF, DV_OTHER)
    assert to_kmh(v) == pytest.approx(80.0)
    v = reference_speed(kmh(60), 20000.0, 300.0, 0.0, kmh(130), DV_SELF, DV_OTHER)
    assert to_kmh(v) == pytest.approx(60 + 20300 / 20000 * 30.86)


def test_reference_speed_empty_set_gives_v_max():
    assert reference_speed(np.inf, 2500.0, 1.0, kmh(60), kmh(130), DV_SELF, DV_OTHER) == (
        pytest.approx(kmh(130))
    )


def test_reference_speed_broadcasts():
    v_j = np.array([kmh(60), kmh(60), 0.0, np.inf])
    m_j = np.array([20000.0, 300.0, 2500.0, 1.0])
    v = reference_speed(v_j, 2500.0, m_j, kmh(60), kmh(130), DV_SELF, DV_OTHER)
    assert isinstance(v, np.ndarray) and v.shape == (4,)
    # car behind: HGV 60+26.09; motorcycle 60 + min(2800/300*23.19, 2800/2500*30.86) = 94.56;
    # stranded car -> floor 60; nobody -> 130.
    expected = [60 + 1.125 * 23.19, 60 + 2800 / 2500 * 30.86, 60.0, 130.0]
    assert to_kmh(v) == pytest.approx(expected)


def test_v_max_below_v_min_gives_way_to_v_max_in_both_apis():
    # One rule for physics and controller (the stranded car of the controller): a vehicle is
    # never asked for more than it can do.
    from momentum_highway.controllers import MomentumSpeedController

    assert reference_speed(np.inf, 2500.0, 2500.0, kmh(80), kmh(60), DV_SELF, DV_OTHER) == (
        pytest.approx(kmh(60)))
    ctrl = MomentumSpeedController(DV_SELF, DV_OTHER)
    assert ctrl.reference_speeds([0.0], [0], [10.0], [2500.0], kmh(60), kmh(80)) == (
        pytest.approx([kmh(60)]))
    assert reference_speed(np.inf, 2500.0, 2500.0, 0.0, 0.0, DV_SELF, DV_OTHER) == 0.0


_OK = {"v": 10.0, "v_min": 0.0, "v_max": 30.0}
_BAD = [("v", np.nan), ("v", -np.inf), ("v_min", -1.0), ("v_min", np.nan), ("v_max", -1.0),
        ("v_max", np.inf), ("v_max", "abc"), ("v_min", None)]


@pytest.mark.parametrize(("key", "value"), _BAD, ids=[f"{k}={v}" for k, v in _BAD])
def test_the_controller_refuses_what_physics_refuses_with_the_same_message(key, value):
    from momentum_highway.controllers import MomentumSpeedController

    args = dict(_OK, **{key: value})
    with pytest.raises(ValueError) as physics:
        reference_speed(args["v"], 2500.0, 2500.0, args["v_min"], args["v_max"], DV_SELF,
                        DV_OTHER)
    ctrl = MomentumSpeedController(DV_SELF, DV_OTHER)
    with pytest.raises(ValueError) as controller:
        # The vehicle ahead carries the bad speed, as v_j does for physics.
        ctrl.reference_speeds([0.0, 50.0], [0, 0], [20.0, args["v"]], [2500.0, 2500.0],
                              args["v_max"], args["v_min"])
    # The same words; only the parameter's own name differs (v_j is one vehicle of speed),
    # and v_j may also be inf (no vehicle ahead), which physics says.
    said = str(physics.value).replace("v_j", "speed").split(", got")[0]
    assert said.replace(", or inf for no vehicle ahead", "") == (
        str(controller.value).split(", got")[0])
    assert "\n" not in str(controller.value)


def test_padded_entries_stay_allowed_and_reversing_is_a_speed():
    from momentum_highway.controllers import MomentumSpeedController

    ctrl = MomentumSpeedController(DV_SELF, DV_OTHER)
    valid = np.array([True, False])
    out = ctrl.reference_speeds([0.0, np.nan], [0, 0], [20.0, np.nan], [2500.0, np.nan],
                                [30.0, np.nan], [0.0, -5.0], valid=valid)
    assert out[0] == 30.0
    # A reversing leader (highway-env's vehicles reverse down to -40 m/s): the formula holds.
    r = closing_speed_cap(2500.0, 2500.0, DV_SELF, DV_OTHER)
    assert reference_speed(-2.0, 2500.0, 2500.0, 0.0, 40.0, DV_SELF, DV_OTHER) == (
        pytest.approx(-2.0 + r))


def test_reference_speed_rejects_nan_leader_speed():
    with pytest.raises(ValueError, match="v_j"):
        reference_speed(np.nan, 2500.0, 2500.0, 0.0, kmh(60), DV_SELF, DV_OTHER)


# --- max_momentum and classes ------------------------------------------------------------------
def test_max_momentum_access_fleet():
    # Access study, main road 100 km/h: the motorcycle and the car are limited by the road.
    rho = max_momentum(np.array([200.0, 2000.0, 20000.0]),
                       np.array([kmh(144), kmh(144), kmh(72)]), kmh(100))
    # 200 * 27.78 = 5556, 2000 * 27.78 = 55556, 20000 * 20 = 400000 kg m/s.
    assert rho == pytest.approx([200 * 100 / 3.6, 2000 * 100 / 3.6, 20000 * 72 / 3.6])
    assert rho == pytest.approx([5555.56, 55555.6, 4.0e5], rel=1e-5)


def test_max_momentum_combined_fleet():
    # Combined study, 130 km/h road: motorcycle 300 kg (144 km/h), car 2500 (144), HGV 20000
    # (130) and the slow HGV 20000 (60).
    rho = max_momentum(np.array([300.0, 2500.0, 20000.0, 20000.0]),
                       np.array([kmh(144), kmh(144), kmh(130), kmh(60)]), kmh(130))
    assert rho == pytest.approx([300 * 130 / 3.6, 2500 * 130 / 3.6, 20000 * 130 / 3.6,
                                 20000 * 60 / 3.6])
    assert rho[0] == pytest.approx(1.0833e4, rel=1e-4)
    assert rho[3] == pytest.approx(3.3333e5, rel=1e-4)


def test_max_momentum_uses_the_smaller_limit():
    assert max_momentum(1000.0, 20.0, 30.0) == pytest.approx(20000.0)
    assert max_momentum(1000.0, 30.0, 20.0) == pytest.approx(20000.0)


def test_access_boundaries_classify_access_fleet():
    classes = MomentumClasses((1e4, 3.3e5))
    rho = [200 * 100 / 3.6, 2000 * 100 / 3.6, 20000 * 72 / 3.6]
    out = classes.classify(rho)
    assert out.tolist() == [0, 1, 2]
    assert out.dtype == np.int64
    assert classes.n_classes == 3 and classes.names == ["I", "II", "III"]


def test_combined_motorcycle_class_depends_on_boundaries():
    # DESIGN.md care point: a 300 kg motorcycle at 130 km/h has rho = 1.083e4 > 1e4, so the
    # paper's stated boundaries put it in class II; the combined preset's 1.5e4 puts it in I.
    rho = max_momentum([300.0, 2500.0, 20000.0, 20000.0],
                       [kmh(144), kmh(144), kmh(130), kmh(60)], kmh(130))
    assert MomentumClasses((1e4, 3.3e5)).classify(rho).tolist() == [1, 1, 2, 2]
    assert MomentumClasses((1.5e4, 3e5)).classify(rho).tolist() == [0, 1, 2, 2]


def test_boundary_value_belongs_to_lower_class():
    classes = MomentumClasses((1e4, 3.3e5))
    assert classes.classify(1e4) == 0
    assert classes.classify(np.nextafter(1e4, np.inf)) == 1
    assert classes.classify(3.3e5) == 1
    assert classes.classify(np.nextafter(3.3e5, np.inf)) == 2
    assert classes.classify(0.0) == 0
    assert type(classes.classify(5.0)) is int


def test_classify_shapes():
    classes = MomentumClasses([1.0, 2.0, 3.0])
    out = classes.classify(np.array([[0.5, 1.5], [2.5, 3.5]]))
    assert out.shape == (2, 2) and out.tolist() == [[0, 1], [2, 3]]
    assert classes.names == ["I", "II", "III", "IV"]


# --- errors name the offending parameter --------------------------------------------------------
@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: delta_v(-1.0, 1000.0, 10.0, 0.0), "m_i"),
        (lambda: delta_v(1000.0, 0.0, 10.0, 0.0), "m_j"),
        (lambda: delta_v(1000.0, 1000.0, math.nan, 0.0), "v_i"),
        (lambda: delta_v(1000.0, 1000.0, 10.0, math.inf), "v_j"),
        (lambda: closing_speed_cap(0.0, 1000.0, 1.0, 1.0), "m_i"),
        (lambda: closing_speed_cap(1000.0, -5.0, 1.0, 1.0), "m_j"),
        (lambda: closing_speed_cap(1000.0, 1000.0, 0.0, 1.0), "dv_self_max"),
        (lambda: closing_speed_cap(1000.0, 1000.0, 1.0, -1.0), "dv_other_max"),
        (lambda: max_momentum(-300.0, 30.0, 30.0), "mass"),
        (lambda: max_momentum(0.0, 30.0, 30.0), "mass"),
        (lambda: max_momentum(300.0, math.nan, 30.0), "v_vehicle_max"),
        (lambda: max_momentum(300.0, 30.0, math.nan), "v_road_max"),
        (lambda: MomentumClasses((3.3e5, 1e4)), "boundaries"),
        (lambda: MomentumClasses((1e4, 1e4)), "boundaries"),
        (lambda: MomentumClasses(()), "boundaries"),
        (lambda: MomentumClasses((-1.0, 1e4)), "boundaries"),
        (lambda: MomentumClasses((1e4, 3.3e5)).classify(-1.0), "rho"),
        (lambda: MomentumClasses((1e4, 3.3e5)).classify(math.nan), "rho"),
    ],
)
def test_errors_name_the_parameter(call, name):
    with pytest.raises(ValueError, match=name):
        call()
