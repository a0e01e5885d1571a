"""The one statistics module: hand values of every interval, and the one sign."""

from __future__ import annotations

import math

import numpy as np
import pytest

from momentum_highway import statistics as st


def test_t_quantile_against_known_values():
    # Student's t table: t_{0.975, 1} = 12.706, t_{0.975, 4} = 2.776, t_{0.975, 30} = 2.042.
    assert st.t_quantile_975(1) == pytest.approx(12.7062, abs=1e-4)
    assert st.t_quantile_975(4) == pytest.approx(2.7764, abs=1e-4)
    assert st.t_quantile_975(30) == pytest.approx(2.0423, abs=1e-4)
    # Past the table, the expansion: t_{0.975, 60} = 2.0003, t_{0.975, 120} = 1.9799, and the
    # normal quantile in the limit.
    assert st.t_quantile_975(60) == pytest.approx(2.0003, abs=1e-4)
    assert st.t_quantile_975(120) == pytest.approx(1.9799, abs=1e-4)
    assert st.t_quantile_975(10**7) == pytest.approx(st.Z_975, abs=1e-6)
    with pytest.raises(ValueError, match="df must be >= 1"):
        st.t_quantile_975(0)


def test_mean_ci95_by_hand():
    # 1, 2, 3: mean 2, sd 1, half width t_{0.975, 2} / sqrt(3) = 4.3027 / 1.7321.
    mean, ci = st.mean_ci95([1.0, None, 2.0, 3.0, math.nan])
    half = 4.3027 / math.sqrt(3)
    assert mean == 2.0 and ci == pytest.approx([2.0 - half, 2.0 + half], abs=1e-4)
    assert st.mean_ci95([]) == (None, None)
    assert st.mean_ci95([5.0]) == (5.0, None)
    assert st.mean_ci95([0.0, 0.0, 3.0], nonnegative=True)[1][0] == 0.0


def test_wilson_interval_by_hand():
    # k = 8 of n = 10, z = 1.96: centre (0.8 + 1.9208/10) / 1.38416 = 0.71673, half width
    # 1.96 * sqrt(0.016 + 0.0009604) / 1.38416 = 0.18440: [0.4902, 0.9433].
    lo, hi = st.wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    z2 = st.Z_975**2
    assert st.wilson_interval(0, 10) == pytest.approx((0.0, z2 / (10 + z2)))
    assert st.wilson_interval(10, 10)[1] == 1.0
    assert st.wilson_interval(None, 5) == (None, None) == st.wilson_interval(3, 0)


def test_paired_difference_is_b_minus_a():
    # a = baseline, b = compared: b is 1 higher in every pair, so the change from a to b is +1.
    d = st.paired_difference({0: 1.0, 1: 2.0, 2: 4.0}, {0: 2.0, 1: 3.0, 2: 5.0, 3: 100.0})
    assert d["difference"] == pytest.approx(1.0) and d["pairs"] == 3
    assert d["difference_ci95"] == pytest.approx([1.0, 1.0]) and d["within_noise"] is False
    assert d["mean_a"] == pytest.approx(7 / 3) and d["mean_b"] == pytest.approx(27.5)
    assert (d["runs_a"], d["runs_b"]) == (3, 4)
    # Differences -1 and +1: mean 0, the interval holds 0.
    d = st.paired_difference({0: 1.0, 1: 3.0}, {0: 0.0, 1: 4.0})
    assert d["difference"] == 0.0 and d["within_noise"] is True
    # Only the given pairs, and only where both sides have a number, count.
    d = st.paired_difference({0: 1.0, 1: 1.0, 2: 1.0}, {0: 3.0, 1: None, 2: 9.0}, pairs=[0, 1])
    assert d["pairs"] == 1 and d["difference"] == 2.0 and d["within_noise"] is None


def test_welch_difference_is_b_minus_a_by_hand():
    # a = 1, 2, 3 (var 1), b = 4, 6, 8 (var 4): diff 4, se = sqrt(1/3 + 4/3) = 1.2910,
    # df = (5/3)^2 / ((1/9 + 16/9) / 2) = 2.94 -> 2, half = 4.3027 * 1.2910.
    diff, ci = st.welch_difference([1.0, 2.0, 3.0], [4.0, 6.0, 8.0])
    half = 4.3027 * math.sqrt(5 / 3)
    assert diff == 4.0 and ci == pytest.approx([4.0 - half, 4.0 + half], abs=1e-3)
    assert st.welch_difference([1.0], [2.0, 3.0]) is None
    assert st.welch_difference([1.0, 1.0], [2.0, 2.0]) == (1.0, [1.0, 1.0])


def test_bootstrap_ratio():
    num, den = np.array([1.0, 0.0, 2.0, 1.0]), np.array([10.0, 10.0, 10.0, 10.0])
    value, (lo, hi) = st.bootstrap_ratio(num, den, 100.0)
    assert value == pytest.approx(10.0) and 0.0 <= lo < value < hi <= 20.0
    assert st.bootstrap_ratio(num, den, 100.0) == st.bootstrap_ratio(num, den, 100.0)
    # No event at all: the exact Poisson bound, 3.689 / 40 per unit of den.
    assert st.bootstrap_ratio(np.zeros(4), den, 1.0, events=True) == (
        0.0, [0.0, pytest.approx(3.6889 / 40, abs=1e-4)])
    assert st.bootstrap_ratio(np.array([]), np.array([]), 1.0) == (None, None)


def test_old_import_locations_are_the_same_functions():
    from momentum_highway.experiments import compare, summaries
    from momentum_highway.rl import evaluate

    assert summaries.mean_ci95 is st.mean_ci95
    assert summaries.wilson_interval is st.wilson_interval
    assert summaries.t_quantile_975 is st.t_quantile_975
    assert compare.paired_difference is st.paired_difference
    assert evaluate.POISSON_ZERO_UPPER_975 == st.POISSON_ZERO_UPPER_975


def test_every_paired_number_keeps_its_meaning():
    from momentum_highway.experiments.compare import compare_runs
    from momentum_highway.rl.evaluate import paired_differences

    def rec(run, seed, value):
        return {"scenario": "A", "run": run, "seed": seed, "status": "ok",
                "scalars": {"x": value, "return": value}}

    base = [rec(0, 10, 1.0), rec(1, 11, 2.0)]
    other = [rec(0, 10, 4.0), rec(1, 11, 5.0), rec(2, 99, 0.0)]
    # compare_runs(a, b): b - a over the runs with the same seed.
    d = compare_runs(base, other, ["A"], ["x"])["A"]["x"]
    assert d["difference"] == 3.0 and d["pairs"] == 2
    # evaluate: paired_differences(that, this) is this - that, as `--paired-with` prints it.
    p = paired_differences(base, other, keys=("return",))
    assert p["pairs"] == 2 and p["return"]["mean_difference"] == 3.0
