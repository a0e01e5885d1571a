"""Access-control building blocks (paper Sec. II) against hand-derived values and closed loops."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from momentum_highway.controllers.access import (
    ErgodicAccessController,
    FIRFilter,
    LagController,
    LogisticAdmission,
    LTIController,
    MovingAverageFilter,
)
from momentum_highway.physics import MomentumClasses
from momentum_highway.scenarios import AccessControlConfig, LogisticParams

# rho_max values of the access study's three vehicle kinds as the test brief gives them
# (200 kg and 2 t at 27.78 m/s = 100 km/h, 20 t at 20 m/s = 72 km/h): one per class I, II, III.
RHO_CLASSES = np.array([200 * 27.78, 2000 * 27.78, 20000 * 20.0])
PAPER_CFG = AccessControlConfig(reference_veh_per_min=9.0)


def _lag_reference(e, alpha, beta, kappa):
    """pi[k] = beta pi[k-1] + kappa (e[k] - alpha e[k-1]), zero initial conditions."""
    out, pi_prev, e_prev = [], 0.0, 0.0
    for ek in e:
        pi_prev = beta * pi_prev + kappa * (ek - alpha * e_prev)
        e_prev = ek
        out.append(pi_prev)
    return np.array(out)


def _direct_form_1(b, a, x):
    """Textbook direct form I: a0 y[k] = sum b_i x[k-i] - sum_{i>=1} a_i y[k-i]."""
    y = np.zeros(len(x))
    for k in range(len(x)):
        acc = sum(b[i] * x[k - i] for i in range(len(b)) if k - i >= 0)
        acc -= sum(a[i] * y[k - i] for i in range(1, len(a)) if k - i >= 0)
        y[k] = acc / a[0]
    return y


# --------------------------------------------------------------------------- LTI / lag
def test_lag_recurrence_hand_values():
    lag = LagController(alpha=0.9, beta=0.99, kappa=1.0)
    got = [lag.step(e) for e in [1.0, 0.0, 0.0, 2.0]]
    # pi0 = 1; pi1 = .99*1 + (0 - .9*1) = .09; pi2 = .99*.09 = .0891; pi3 = .99*.0891 + 2
    np.testing.assert_allclose(got, [1.0, 0.09, 0.0891, 2.088209], rtol=0, atol=1e-12)
    assert all(isinstance(v, float) for v in got)


def test_lag_equals_lti_and_reference_on_random_input():
    rng = np.random.default_rng(0)
    e = rng.normal(size=200)
    lag = LagController(0.9, 0.99, 2.5)
    lti = LTIController([2.5, -2.5 * 0.9], [1.0, -0.99])
    a = np.array([lag.step(v) for v in e])
    b = np.array([lti.step(v) for v in e])
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a, _lag_reference(e, 0.9, 0.99, 2.5), rtol=1e-12, atol=1e-12)


def test_lti_general_order_normalises_by_a0():
    b, a = [0.5, 0.2, -0.1, 0.05], [2.0, -0.6, 0.08]  # poles |p| = 0.2 (complex pair)
    x = np.random.default_rng(1).normal(size=100)
    ctrl = LTIController(b, a)
    got = np.array([ctrl.step(v) for v in x])
    np.testing.assert_allclose(got, _direct_form_1(b, a, x), rtol=1e-10, atol=1e-12)
    assert ctrl.a[0] == 1.0
    ctrl.reset()
    np.testing.assert_allclose([ctrl.step(v) for v in x[:5]], got[:5], atol=1e-15)


def test_lti_batch_keeps_independent_state_per_run():
    rng = np.random.default_rng(2)
    e = rng.normal(size=(50, 3))
    batched = LagController(0.9, 0.99, 1.0, batch_shape=(3,))
    out = np.array([batched.step(row) for row in e])
    for j in range(3):
        np.testing.assert_allclose(out[:, j], _lag_reference(e[:, j], 0.9, 0.99, 1.0), atol=1e-12)
    with pytest.raises(ValueError, match="batch_shape"):
        batched.step(np.zeros(4))
    with pytest.raises(ValueError, match="e must be finite"):
        batched.step([0.0, np.nan, 0.0])


@pytest.mark.parametrize("beta", [1.0, 1.2, -1.0, -3.0])
def test_lag_refuses_unstable_or_integrating_pole(beta):
    with pytest.raises(ValueError, match=r"beta must satisfy \|beta\| < 1"):
        LagController(0.9, beta, 1.0)


def test_lag_beta_one_message_mentions_pi_pole():
    with pytest.raises(ValueError, match="PI pole at z = 1"):
        LagController(0.9, 1.0, 1.0)


@pytest.mark.parametrize(
    ("a", "bad"),
    [([1.0, -2.5, 1.0], "2"), ([1.0, -1.0], "1"), ([1.0, 0.0, 1.0], "1"), ([0.5, -1.0], "2")],
)
def test_lti_refuses_poles_on_or_outside_unit_circle(a, bad):
    with pytest.raises(
        ValueError, match=rf"^a: .*strictly inside the unit circle.*magnitudes {bad}\b"
    ):
        LTIController([1.0], a)


def test_lti_coefficient_validation():
    with pytest.raises(ValueError, match=r"a\[0\] must be nonzero"):
        LTIController([1.0], [0.0, 0.5])
    with pytest.raises(ValueError, match="b must be a non-empty"):
        LTIController([], [1.0])
    with pytest.raises(ValueError, match="a must be finite"):
        LTIController([1.0], [1.0, np.nan])
    # FIR-like controller (a = [1]) and poles at zero are fine.
    assert LTIController([1.0, 2.0], [1.0]).step(1.0) == 1.0
    LTIController([1.0], [1.0, 0.0, 0.0])


# --------------------------------------------------------------------------- filters
def test_fir_impulse_and_step_response():
    f = FIRFilter([1.0, 2.0, 3.0])
    assert [f.step(x) for x in [1, 0, 0, 0]] == [1.0, 2.0, 3.0, 0.0]
    f.reset()
    assert [f.step(x) for x in [1, 1, 1, 1]] == [1.0, 3.0, 6.0, 6.0]


def test_moving_average_hand_values_veh_per_min():
    f = MovingAverageFilter(window=20)
    assert [f.step(y) for y in [1, 0, 1]] == [3.0, 3.0, 6.0]
    f.reset()
    out = [f.step(1) for _ in range(25)]
    assert out[:3] == [3.0, 6.0, 9.0]
    assert out[19:] == [60.0] * 6  # full window: one vehicle per second = 60 veh/min
    g = MovingAverageFilter(window=4, scale=1.0)
    np.testing.assert_allclose([g.step(y) for y in [4, 0, 0, 0, 0]], [1, 1, 1, 1, 0])


def test_moving_average_batched():
    f = MovingAverageFilter(window=2, batch_shape=(2,), scale=2.0)
    np.testing.assert_array_equal(f.step([1, 0]), [1.0, 0.0])
    np.testing.assert_array_equal(f.step([1, 1]), [2.0, 1.0])
    np.testing.assert_array_equal(f.step([0, 0]), [1.0, 1.0])


@pytest.mark.parametrize("window", [0, -3, 2.5, 20.0, True, "20", None])
def test_moving_average_window_validation(window):
    with pytest.raises(ValueError, match="window must be an int >= 1"):
        MovingAverageFilter(window=window)


def test_moving_average_accepts_numpy_int_and_rejects_bad_scale():
    assert MovingAverageFilter(np.int64(5)).window == 5
    with pytest.raises(ValueError, match="scale"):
        MovingAverageFilter(5, scale=0.0)


# --------------------------------------------------------------------------- logistic
def test_logistic_midpoint_limits_and_monotone():
    adm = LogisticAdmission(0.05, 0.9, 1.0, 3.0)
    assert adm.probability(3.0) == pytest.approx(0.05 + 0.45)
    assert adm.probability(3.0 + math.log(3.0)) == pytest.approx(0.05 + 0.9 * 0.75)
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        big = adm.probability([-1e300, -1e6, -800.0, 800.0, 1e6, 1e300, np.inf, -np.inf])
    np.testing.assert_allclose(big, [0.05, 0.05, 0.05, 0.95, 0.95, 0.95, 0.95, 0.05], atol=1e-15)
    pis = np.linspace(-20, 20, 101)
    p = adm.probability(pis)
    assert p.shape == (101,) and np.all(np.diff(p) > 0)
    assert np.all((p >= 0.05) & (p <= 0.95))
    assert adm.probability(np.zeros((2, 3))).shape == (2, 3)
    assert adm.bounds == (0.05, pytest.approx(0.95))


def test_logistic_steep_large_pi_does_not_overflow():
    adm = LogisticAdmission(0.0, 1.0, 1e3, 0.0)
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        assert adm.probability(1e307) == 1.0
        assert adm.probability(-1e307) == 0.0


def test_logistic_from_params_and_full_range():
    adm = LogisticAdmission.from_params(LogisticParams(0.3, 0.69, 1.0, 0.0))
    assert adm.probability(0.0) == pytest.approx(0.3 + 0.345)
    LogisticAdmission(0.0, 1.0, 1.0, 0.0)  # exactly [0, 1] is allowed
    LogisticAdmission(0.1, 0.9, 1.0, 0.0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"delta_l": 0.2, "delta_u": 0.9}, r"delta_l \+ delta_u must be <= 1.*\[delta_l, delta_l"),
        ({"delta_l": -0.1}, r"delta_l must be in \[0.0, 1.0\]"),
        ({"delta_u": -0.5}, r"delta_u must be in \[0.0, 1.0\]"),
        ({"delta_u": 1.5}, r"delta_u must be in \[0.0, 1.0\]"),
        ({"lam": 0.0}, r"lam must be > 0"),
        ({"lam": -1.0}, r"lam must be > 0"),
        ({"lam": np.inf}, r"lam must be finite"),
        ({"pi0": np.nan}, r"pi0 must be finite"),
    ],
)
def test_logistic_validation(kwargs, match):
    args = {"delta_l": 0.05, "delta_u": 0.9, "lam": 1.0, "pi0": 0.0} | kwargs
    with pytest.raises(ValueError, match=match):
        LogisticAdmission(**args)


def test_logistic_rejects_nan_pi():
    with pytest.raises(ValueError, match="pi must not be NaN"):
        LogisticAdmission(0.05, 0.9, 1.0, 0.0).probability([0.0, np.nan])


# --------------------------------------------------------------------------- gate controller
def _arrivals(n_steps, p_arrival, seed):
    """Bernoulli(p) arrival per 1 s step, class equiprobable; list of 0/1-length rho arrays."""
    g = np.random.default_rng(seed)
    come = g.random(n_steps) < p_arrival
    cls = g.integers(0, 3, n_steps)
    return [RHO_CLASSES[[c]] if a else RHO_CLASSES[:0] for a, c in zip(come, cls, strict=True)]


def _run(arrivals, seed):
    ctrl = ErgodicAccessController.from_config(PAPER_CFG)
    rng = np.random.default_rng(seed)
    for rho in arrivals:
        ctrl.step(rho, rng)
    return ctrl


def test_from_config_builds_paper_blocks():
    ctrl = ErgodicAccessController.from_config(PAPER_CFG)
    assert isinstance(ctrl.controller, LagController)
    assert (ctrl.controller.alpha, ctrl.controller.beta, ctrl.controller.kappa) == (0.9, 0.99, 1.0)
    assert isinstance(ctrl.filter, MovingAverageFilter) and ctrl.filter.window == 20
    assert ctrl.filter.scale == 60.0
    assert ctrl.classes.classify(RHO_CLASSES).tolist() == [0, 1, 2]
    assert ctrl.classes.classify([1e4, 3.3e5]).tolist() == [0, 1]  # boundary -> lower class
    p0 = ctrl.probabilities(0.0)
    np.testing.assert_allclose(
        p0, [0.05 + 0.9 / (1 + math.exp(-3)), 0.5, 0.05 + 0.9 / (1 + math.exp(3))]
    )
    assert ctrl.probabilities(np.zeros((4, 2))).shape == (4, 2, 3)
    slow = ErgodicAccessController.from_config(PAPER_CFG.with_(period=0.5))
    assert slow.filter.scale == 120.0  # yhat stays in veh/min with 0.5 s steps


def test_step_semantics_hand_derived():
    """Step k admits with the pi of step k-1 (0 at k = 0); then y, yhat, e, pi update."""
    ctrl = ErgodicAccessController.from_config(PAPER_CFG)
    p_i0 = 0.05 + 0.9 / (1 + math.exp(-3.0))  # 0.9073 at pi = 0
    p_iii0 = 0.05 + 0.9 / (1 + math.exp(3.0))  # 0.0927 at pi = 0
    # step 0: class I with u just under p_I(0) -> in; class III with u just over p_III(0) -> out
    adm = ctrl.step_batch(RHO_CLASSES[[0, 2]], [True, True], [p_i0 - 1e-9, p_iii0 + 1e-9])
    assert adm.tolist() == [True, False]
    # y = 1, yhat = 60/20 * 1 = 3, e = 9 - 3 = 6, pi = kappa e = 6
    assert ctrl.y.tolist() == [1.0] and ctrl.yhat.tolist() == [3.0]
    assert ctrl.e.tolist() == [6.0] and ctrl.pi.tolist() == [6.0]
    assert ctrl.current_pi == 6.0
    # step 1: nobody arrives. yhat = 3, e = 6, pi = .99*6 + (6 - .9*6) = 6.54
    assert ctrl.step_batch(np.empty(0), np.empty(0, bool), np.empty(0)).shape == (0,)
    np.testing.assert_allclose(ctrl.pi, [6.0, 6.54])
    # step 2: a truck is judged with p_III(6.54) = .05 + .9 / (1 + exp(-3.54))
    p = 0.05 + 0.9 / (1 + math.exp(-3.54))
    np.testing.assert_allclose(ctrl.probabilities(ctrl.current_pi)[2], p)
    assert ctrl.step_batch(RHO_CLASSES[[2]], [True], [p - 1e-9]).tolist() == [True]
    assert ctrl.requested_per_class.tolist() == [[1, 0, 1], [0, 0, 0], [0, 0, 1]]
    assert ctrl.admitted_per_class.tolist() == [[1, 0, 0], [0, 0, 0], [0, 0, 1]]
    np.testing.assert_allclose(ctrl.yhat, [3.0, 3.0, 6.0])
    np.testing.assert_allclose(ctrl.e, [6.0, 6.0, 3.0])
    # pi2 = .99 * 6.54 + (3 - .9 * 6)
    np.testing.assert_allclose(ctrl.pi[-1], 0.99 * 6.54 + 3 - 5.4)
    ctrl.reset()
    assert ctrl.y.shape == (0,) and ctrl.current_pi == 0.0
    assert ctrl.requested_per_class.shape == (0, 3)


def test_step_draws_one_uniform_per_vehicle_in_order():
    ctrl = ErgodicAccessController.from_config(PAPER_CFG)
    rng = np.random.default_rng(7)
    rho = RHO_CLASSES[[0, 1, 2, 0]]
    got = ctrl.step(rho, rng)
    u = np.random.default_rng(7).random(4)
    assert got.tolist() == (u < ctrl.probabilities(0.0)[[0, 1, 2, 0]]).tolist()
    # an empty step draws nothing
    before = rng.bit_generator.state
    assert ctrl.step([], rng).shape == (0,)
    assert rng.bit_generator.state == before


def test_high_demand_tracks_reference_and_prioritises_light_vehicles():
    """Scenario C: 11 veh per class per min (Bernoulli 0.55 per s) -> 33 veh/min ask, r = 9."""
    ctrl = _run(_arrivals(3000, 0.55, seed=11), seed=12)
    flow = ctrl.y[100:].mean() * 60.0
    assert abs(flow - 9.0) < 1.0
    assert abs(ctrl.yhat[100:].mean() - 9.0) < 1.0
    share = ctrl.admitted_per_class[100:].sum(0) / ctrl.requested_per_class[100:].sum(0)
    assert share[0] > share[1] > share[2]
    assert share[0] > 3 * share[2]
    assert share[2] < 0.2
    assert abs(ctrl.requested_per_class[100:].sum() / 2900 * 60 - 33) < 2


def test_high_demand_batch_mean_tracks_reference():
    n_runs, n_steps = 32, 1000
    g = np.random.default_rng(5)
    come = g.random((n_steps, n_runs)) < 0.55
    rho = RHO_CLASSES[g.integers(0, 3, (n_steps, n_runs))]
    u = g.random((n_steps, n_runs))
    ctrl = ErgodicAccessController.from_config(PAPER_CFG, batch_shape=(n_runs,))
    for k in range(n_steps):
        ctrl.step_batch(rho[k][:, None], come[k][:, None], u[k][:, None])
    assert ctrl.y.shape == (n_steps, n_runs)
    assert ctrl.admitted_per_class.shape == (n_steps, n_runs, 3)
    assert abs(ctrl.y[100:].mean() * 60 - 9.0) < 1.0
    # the mean error of the ensemble settles near zero (the lag has DC gain 10, so small bias)
    assert abs(ctrl.e[100:].mean()) < 1.0
    share = ctrl.admitted_per_class[100:].sum((0, 1)) / ctrl.requested_per_class[100:].sum((0, 1))
    assert share[0] > 0.35 and share[2] < 0.2


def test_low_demand_admits_nearly_all_and_error_stays_positive():
    """Scenario A: 1 veh per class per min -> the gate cannot reach r = 9; p saturates."""
    ctrl = _run(_arrivals(3000, 0.05, seed=21), seed=22)
    req = ctrl.requested_per_class[100:].sum()
    adm = ctrl.admitted_per_class[100:].sum()
    assert adm / req > 0.9  # the logistic ceiling is delta_l + delta_u = 0.95
    assert ctrl.e[100:].mean() > 0
    # ~3 veh/min ask and at most 95 % get in, so e = 9 - yhat averages about 9 - 2.85
    assert ctrl.e[100:].mean() > 5.0
    assert np.mean(ctrl.e[100:] > 0) > 0.8  # 3+ admissions in 20 s are rare
    assert ctrl.pi[-1] > 20  # pi climbs until every class sits at its ceiling


def test_same_seed_same_history_and_different_seed_differs():
    arr = _arrivals(400, 0.55, seed=1)
    a, b, c = _run(arr, 3), _run(arr, 3), _run(arr, 4)
    for name in ("e", "pi", "y", "yhat", "requested_per_class", "admitted_per_class"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.y, c.y)
    np.testing.assert_array_equal(a.requested_per_class, c.requested_per_class)


def _padded_batch(n_runs, n_steps, seed):
    """Up to 2 arrivals per run and step, with per-run Generators for the admission draws."""
    g = np.random.default_rng(seed)
    counts = g.integers(0, 3, (n_steps, n_runs))
    rho = RHO_CLASSES[g.integers(0, 3, (n_steps, n_runs, 2))]
    valid = np.arange(2)[None, None, :] < counts[..., None]
    rho = np.where(valid, rho, np.nan)  # padding may hold garbage
    return rho, valid


def test_batch_equals_separate_unbatched_runs():
    n_runs, n_steps = 4, 300
    rho, valid = _padded_batch(n_runs, n_steps, seed=3)
    seeds = [100 + j for j in range(n_runs)]
    # pre-draw the batch's uniforms exactly as the unbatched step will draw them
    gens = [np.random.default_rng(s) for s in seeds]
    u = np.ones((n_steps, n_runs, 2))
    for k in range(n_steps):
        for j in range(n_runs):
            m = int(valid[k, j].sum())
            u[k, j, :m] = gens[j].random(m)
    batched = ErgodicAccessController.from_config(PAPER_CFG, batch_shape=(n_runs,))
    adm_b = np.stack([batched.step_batch(rho[k], valid[k], u[k]) for k in range(n_steps)])
    # the ragged batched step (one Generator per run) draws the same numbers too
    ragged = ErgodicAccessController.from_config(PAPER_CFG, batch_shape=(n_runs,))
    rgens = [np.random.default_rng(s) for s in seeds]
    for k in range(n_steps):
        out = ragged.step([rho[k, j][valid[k, j]] for j in range(n_runs)], rgens)
        for j in range(n_runs):
            assert out[j].tolist() == adm_b[k, j][valid[k, j]].tolist()
    for j in range(n_runs):
        single = ErgodicAccessController.from_config(PAPER_CFG)
        rng = np.random.default_rng(seeds[j])
        for k in range(n_steps):
            got = single.step(rho[k, j][valid[k, j]], rng)
            assert got.tolist() == adm_b[k, j][valid[k, j]].tolist()
        for name in ("e", "pi", "y", "yhat"):
            np.testing.assert_array_equal(getattr(single, name), getattr(batched, name)[:, j])
            np.testing.assert_array_equal(getattr(single, name), getattr(ragged, name)[:, j])
        np.testing.assert_array_equal(
            single.admitted_per_class, batched.admitted_per_class[:, j]
        )


def test_run_index_advances_one_run_of_a_batch():
    arrivals = [_arrivals(60, 0.55, seed=s) for s in (1, 2)]
    shared = ErgodicAccessController.from_config(PAPER_CFG, batch_shape=(2,))
    rngs = [np.random.default_rng(10), np.random.default_rng(20)]
    for k in range(60):  # run 0 ahead of run 1 by up to one step
        shared.step(arrivals[0][k], rngs[0], run_index=0)
        if k < 59:
            shared.step(arrivals[1][k], rngs[1], run_index=1)
    with pytest.raises(ValueError, match="different numbers of steps"):
        _ = shared.y
    shared.step(arrivals[1][59], rngs[1], run_index=1)
    for j, seed in enumerate((10, 20)):
        alone = _run(arrivals[j], seed)
        np.testing.assert_array_equal(shared.pi[:, j], alone.pi)
        np.testing.assert_array_equal(shared.run_history(j)["y"], alone.y)


def test_two_dimensional_batch_shape():
    ctrl = ErgodicAccessController.from_config(PAPER_CFG, batch_shape=(2, 3))
    rho = np.full((2, 3, 1), RHO_CLASSES[0])
    for _ in range(5):
        ctrl.step_batch(rho, np.ones((2, 3, 1), bool), np.zeros((2, 3, 1)))
    assert ctrl.y.shape == (5, 2, 3) and np.all(ctrl.y == 1)
    assert ctrl.requested_per_class.shape == (5, 2, 3, 3)
    assert np.all(ctrl.yhat[-1] == 15.0)


def test_gate_controller_validation():
    classes = MomentumClasses([1e4, 3.3e5])
    adm = [LogisticAdmission(0.05, 0.9, 1.0, p) for p in (-3, 0, 3)]
    lag, ma = LagController(0.9, 0.99, 1.0), MovingAverageFilter(20)
    for bad in (0.0, -9.0, np.nan, np.inf):
        with pytest.raises(ValueError, match="reference"):
            ErgodicAccessController(bad, lag, ma, classes, adm)
    with pytest.raises(ValueError, match="one LogisticAdmission per momentum class"):
        ErgodicAccessController(9.0, lag, ma, classes, adm[:2])
    with pytest.raises(ValueError, match="controller.batch_shape"):
        ErgodicAccessController(9.0, lag, ma, classes, adm, batch_shape=(3,))
    ctrl = ErgodicAccessController(9.0, lag, ma, classes, adm)
    with pytest.raises(ValueError, match="valid must have shape"):
        ctrl.step_batch(np.zeros(3), np.ones(2, bool), np.zeros(3))
    with pytest.raises(ValueError, match="rho_max must have shape"):
        ctrl.step_batch(np.zeros((1, 3)), np.ones((1, 3), bool), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="rho_max must be finite and >= 0"):
        ctrl.step_batch([-1.0], [True], [0.5])
    with pytest.raises(ValueError, match="rho_max must be finite"):
        ctrl.step([np.nan], np.random.default_rng(0))
    with pytest.raises(ValueError, match="run_index must be None"):
        ctrl.step([], np.random.default_rng(0), run_index=0)
    batched = ErgodicAccessController.from_config(PAPER_CFG, batch_shape=(2,))
    with pytest.raises(ValueError, match="one array per run"):
        batched.step([[1.0]], np.random.default_rng(0))
