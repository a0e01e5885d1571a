"""Tests of the NHTSA injury curves (momentum_highway.injury) and their figures."""

from __future__ import annotations

import dataclasses
import json
import math

import matplotlib.image as mpimg
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from momentum_highway.experiments.curves import run_curves
from momentum_highway.injury import (
    LEVELS,
    NHTSA_FRONTAL,
    NHTSA_REAR,
    InjuryCurve,
    derived_thresholds,
    nhtsa_curve,
    paper_thresholds,
    threshold_table_kmh,
)
from momentum_highway.units import KMH, MPH, kmh, to_kmh

# An independent copy of DESIGN.md's table: level -> (b0, b1 per mph).
DESIGN_FRONTAL = {
    "MAIS1+": (-1.4930, 0.0854),
    "MAIS2+": (-4.9429, 0.1425),
    "MAIS3+": (-6.9774, 0.1620),
    "MAIS4+": (-8.4254, 0.1586),
    "MAIS5+": (-8.8355, 0.1566),
    "fatal": (-9.0422, 0.1571),
}
DESIGN_REAR = {
    "MAIS1+": (-1.8199, 0.0671),
    "MAIS2+": (-6.1818, 0.1482),
    "MAIS3+": (-8.0329, 0.1793),
    "MAIS4+": (-11.8787, 0.2210),
    "MAIS5+": (-12.1944, 0.2276),
    "fatal": (-12.1982, 0.2255),
}
ALL_CURVES = [*NHTSA_FRONTAL.values(), *NHTSA_REAR.values()]
CURVE_IDS = [c.name for c in ALL_CURVES]


def _by_hand_threshold_kmh(b0: float, b1: float, p: float = 0.01) -> float:
    dv_mph = (math.log(p / (1 - p)) - b0) / b1
    return dv_mph * 1.609344


def test_coefficients_match_design_table():
    for table, curves, kind in ((DESIGN_FRONTAL, NHTSA_FRONTAL, "frontal"),
                                (DESIGN_REAR, NHTSA_REAR, "rear")):
        assert tuple(curves) == LEVELS
        for lvl, (b0, b1) in table.items():
            c = curves[lvl]
            assert (c.b0, c.b1, c.kind, c.level) == (b0, b1, kind, lvl)
            assert nhtsa_curve(kind, lvl) is c
    assert NHTSA_REAR["MAIS1+"].dv_valid_max == pytest.approx(85 * KMH)
    others = [c for c in ALL_CURVES if c is not NHTSA_REAR["MAIS1+"]]
    assert all(c.dv_valid_max is None for c in others)


def test_mappings_and_curves_are_read_only():
    with pytest.raises(TypeError):
        NHTSA_FRONTAL["MAIS3+"] = NHTSA_REAR["MAIS3+"]  # type: ignore[index]
    with pytest.raises(dataclasses.FrozenInstanceError):
        NHTSA_FRONTAL["MAIS3+"].b0 = 0.0  # type: ignore[misc]


def test_rear_mais3_1pct_is_paper_dv_other_max():
    dv = NHTSA_REAR["MAIS3+"].threshold(0.01)
    assert to_kmh(dv) == pytest.approx(30.86, abs=0.05)
    assert to_kmh(dv) == pytest.approx(_by_hand_threshold_kmh(-8.0329, 0.1793), abs=1e-9)


def test_frontal_mais3_1pct_is_about_23_7_not_23_19():
    dv_kmh = to_kmh(NHTSA_FRONTAL["MAIS3+"].threshold(0.01))
    by_hand = _by_hand_threshold_kmh(-6.9774, 0.1620)
    assert dv_kmh == pytest.approx(by_hand, abs=1e-9)
    assert dv_kmh == pytest.approx(23.7, abs=0.05)
    assert abs(dv_kmh - 23.19) > 0.4  # the documented discrepancy with the paper


def test_paper_and_derived_thresholds():
    paper = paper_thresholds()
    assert to_kmh(paper["dv_self_max"]) == pytest.approx(23.19)
    assert to_kmh(paper["dv_other_max"]) == pytest.approx(30.86)
    derived = derived_thresholds()
    assert set(derived) == set(paper)
    assert to_kmh(derived["dv_self_max"]) == pytest.approx(23.67, abs=0.01)
    assert to_kmh(derived["dv_other_max"]) == pytest.approx(30.86, abs=0.01)
    fatal = derived_thresholds(p=0.05, level="fatal")
    assert fatal["dv_self_max"] == pytest.approx(NHTSA_FRONTAL["fatal"].threshold(0.05))
    with pytest.raises(ValueError, match="level"):
        derived_thresholds(level="MAIS6+")
    with pytest.raises(ValueError, match="dv = 0"):
        derived_thresholds(level="MAIS1+")


@pytest.mark.parametrize("curve", ALL_CURVES, ids=CURVE_IDS)
def test_probability_at_rest_is_logistic_of_b0(curve: InjuryCurve):
    assert curve.probability(0.0) == pytest.approx(1 / (1 + math.exp(-curve.b0)), rel=1e-12)


@pytest.mark.parametrize("curve", ALL_CURVES, ids=CURVE_IDS)
def test_probability_matches_report_formula_in_mph(curve: InjuryCurve):
    dv_mph = np.array([5.0, 20.0, 40.0])
    expected = 1 / (1 + np.exp(-(curve.b0 + curve.b1 * dv_mph)))
    np.testing.assert_allclose(curve.probability(dv_mph * MPH), expected, rtol=1e-12)


@pytest.mark.parametrize("curve", ALL_CURVES, ids=CURVE_IDS)
def test_probability_strictly_increasing_in_dv(curve: InjuryCurve):
    top = curve.dv_valid_max if curve.dv_valid_max is not None else kmh(200.0)
    p = curve.probability(np.linspace(0.0, top, 500))
    assert np.all(np.isfinite(p))
    assert np.all(np.diff(p) > 0)
    assert np.all((p > 0) & (p < 1))


def test_scalar_returns_float_and_arrays_broadcast():
    c = NHTSA_FRONTAL["MAIS3+"]
    assert type(c.probability(10.0)) is float
    assert type(c.probability(np.float64(10.0))) is float
    grid = np.arange(12.0).reshape(3, 4)
    out = c.probability(grid)
    assert isinstance(out, np.ndarray) and out.shape == (3, 4)
    assert out[1, 2] == pytest.approx(c.probability(6.0))
    assert c.probability([1.0, 2.0]).shape == (2,)


def test_no_overflow_warning_for_large_dv():
    with np.errstate(over="raise", divide="raise", invalid="raise"):  # underflow to 0 is fine
        p = NHTSA_FRONTAL["fatal"].probability(np.array([0.0, 1e4, 1e6]))
    assert p[-1] == 1.0


def test_rear_mais1_is_nan_beyond_85_kmh():
    c = NHTSA_REAR["MAIS1+"]
    assert math.isfinite(c.probability(kmh(85.0)))
    assert math.isnan(c.probability(kmh(85.01)))
    p = c.probability(kmh(np.array([10.0, 84.9, 85.0, 86.0, 120.0])))
    assert np.all(np.isfinite(p[:3])) and np.all(np.isnan(p[3:]))
    # The unlimited curves stay finite up there.
    assert math.isfinite(NHTSA_REAR["MAIS2+"].probability(kmh(120.0)))


def test_threshold_beyond_validity_limit_raises():
    c = NHTSA_REAR["MAIS1+"]
    p85 = c.probability(kmh(85.0))
    assert to_kmh(c.threshold(p85 * 0.999)) < 85.0
    with pytest.raises(ValueError, match="validity"):
        c.threshold(0.9)


@pytest.mark.parametrize("bad", [-1.0, -1e-9, math.nan, math.inf])
def test_bad_dv_raises_naming_dv(bad: float):
    with pytest.raises(ValueError, match=r"\bdv\b"):
        NHTSA_FRONTAL["MAIS3+"].probability(bad)
    with pytest.raises(ValueError, match=r"\bdv\b"):
        NHTSA_FRONTAL["MAIS3+"].probability(np.array([1.0, bad]))


@pytest.mark.parametrize("bad", [0.0, 1.0, -0.1, 1.5, math.nan])
def test_bad_p_raises_naming_p(bad: float):
    with pytest.raises(ValueError, match=r"\bp\b"):
        NHTSA_REAR["MAIS3+"].threshold(bad)


@pytest.mark.parametrize("bad", [0.0, 1.0, -0.1, 1.5, math.nan])
def test_threshold_table_refuses_p_outside_0_1(bad: float):
    """Not a table of None for every curve: one line naming p and its range."""
    with pytest.raises(ValueError, match=r"^p must be in \(0\.0, 1\.0\)"):
        threshold_table_kmh(bad)


def test_threshold_table_keeps_none_outside_a_curves_domain():
    table = threshold_table_kmh(0.01)
    assert table["frontal"]["MAIS1+"] is None and table["rear"]["MAIS1+"] is None
    assert table["rear"]["MAIS3+"] == pytest.approx(30.86, abs=0.01)


def test_threshold_below_rest_risk_raises():
    # Both MAIS1+ curves exceed 1 % at dv = 0, so no 1 % threshold exists.
    for c in (NHTSA_FRONTAL["MAIS1+"], NHTSA_REAR["MAIS1+"]):
        with pytest.raises(ValueError, match="dv = 0"):
            c.threshold(0.01)


def test_invalid_curve_parameters_raise():
    with pytest.raises(ValueError, match="kind"):
        InjuryCurve("MAIS3+", "side", -7.0, 0.16)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="b1"):
        InjuryCurve("MAIS3+", "frontal", -7.0, 0.0)
    with pytest.raises(ValueError, match="b0"):
        InjuryCurve("MAIS3+", "frontal", math.nan, 0.16)
    with pytest.raises(ValueError, match="dv_valid_max"):
        InjuryCurve("MAIS3+", "frontal", -7.0, 0.16, dv_valid_max=-1.0)


@settings(max_examples=300, deadline=None)
@given(curve=st.sampled_from(ALL_CURVES), u=st.floats(1e-6, 1 - 1e-6))
def test_threshold_probability_round_trip(curve: InjuryCurve, u: float):
    # Map u onto the probabilities the curve actually reaches on its valid domain.
    lo = curve.probability(0.0)
    hi = curve.probability(curve.dv_valid_max) if curve.dv_valid_max is not None else 1.0
    p = lo + u * (hi - lo)
    if not 0.0 < p < 1.0:
        return
    dv = curve.threshold(p)
    assert dv >= 0.0
    assert curve.probability(dv) == pytest.approx(p, rel=1e-9)


@settings(max_examples=200, deadline=None)
@given(curve=st.sampled_from(ALL_CURVES), dv_kmh=st.floats(0.5, 84.9))
def test_probability_threshold_round_trip(curve: InjuryCurve, dv_kmh: float):
    dv = kmh(dv_kmh)
    assert curve.threshold(curve.probability(dv)) == pytest.approx(dv, rel=1e-7)


def test_run_curves(tmp_path):
    out = tmp_path / "injury"
    result = run_curves(out, dpi=60)
    files = sorted(p.name for p in out.iterdir())
    assert files == ["injury_frontal.png", "injury_rear.png", "summary.json"]  # no temp files
    assert sorted(result["figures"]) == sorted(str(out / f) for f in files[:2])
    for path in result["figures"]:
        img = mpimg.imread(path)
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
        rgb = img[..., :3].reshape(-1, 3)
        assert rgb.std() > 0.05  # not blank
        assert len(np.unique((rgb * 255).astype(np.uint8), axis=0)) > 20  # several line colours

    summary = json.loads((out / "summary.json").read_text())
    assert {k: v for k, v in result.items() if k != "figures"} == summary
    assert summary["mais3_1pct_rear_kmh"] == pytest.approx(30.86, abs=0.05)
    assert summary["mais3_1pct_frontal_kmh"] == pytest.approx(23.67, abs=0.01)
    assert summary["paper_dv_self_max_kmh"] == 23.19
    assert summary["paper_dv_other_max_kmh"] == 30.86
    table = summary["thresholds_kmh"]
    assert set(table) == {"frontal", "rear"}
    for kind in table:
        assert list(table[kind]) == list(LEVELS)
        assert table[kind]["MAIS1+"] is None  # > 1 % already at dv = 0
    assert table["rear"]["MAIS3+"] == summary["mais3_1pct_rear_kmh"]
    assert table["frontal"]["fatal"] == pytest.approx(
        _by_hand_threshold_kmh(-9.0422, 0.1571), abs=1e-9)
