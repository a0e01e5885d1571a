"""The robustness sweep: paired seeds, summaries from real runs, findings, CLI errors."""

from __future__ import annotations

import json

import pytest

from momentum_highway.cli import main
from momentum_highway.experiments.robustness import (
    SWEEPS,
    find_crossing,
    point_name,
    point_scenario,
    run_robustness,
    sweep_tasks,
)
from momentum_highway.experiments.runner import derive_seed


def test_find_crossing_interpolates_linearly():
    assert find_crossing([0.0, 1.0], [0.1, 0.3], 0.2) == pytest.approx(0.5)
    assert find_crossing([1.0, 0.5, 0.0], [1.0, 0.9, 0.0], 0.8) == pytest.approx(
        0.5 - 0.5 * (0.9 - 0.8) / 0.9)
    assert find_crossing([0.0, 1.0], [0.1, 0.15], 0.2) is None
    assert find_crossing([0.0, 1.0, 2.0], [0.1, None, 0.3], 0.2) == pytest.approx(1.0)


def test_every_point_runs_with_the_base_scenarios_seeds():
    tasks = sweep_tasks("combined", "D", {"compliance": (1.0, 0.5), "mass_noise": (0.1,)}, 2,
                        200.0, 7, "highway")
    assert [t.scenario for t in tasks] == ["ideal", "ideal", "compliance=0.5",
                                           "compliance=0.5", "mass_noise=0.1", "mass_noise=0.1"]
    assert {t.seed for t in tasks if t.run == 1} == {derive_seed(7, "D", 1)}
    assert tasks[2].config["overrides"] == {"compliance": 0.5}
    assert tasks[0].config["overrides"] == {}  # the preset itself
    assert point_name("advice_delay_s", 2.0) == "advice_delay_s=2"


def test_the_ideal_value_of_every_option_is_one_point_run_once():
    """compliance=1, advice_delay_s=0, message_loss=0, ... are the same run: 19 points of the
    full sweep's 23 values, and each option's curve starts at that one point."""
    full = sweep_tasks("combined", "D", SWEEPS, 1, 200.0, 0, "batch")
    assert len(full) == sum(len(v) for v in SWEEPS.values()) - (len(SWEEPS) - 1)
    assert [t.scenario for t in full].count("ideal") == 1
    assert point_scenario("compliance", 1.0) == point_scenario("mass_noise", 0.0) == "ideal"
    assert point_scenario("compliance", 0.75) == "compliance=0.75"
    with pytest.raises(ValueError, match="compliance"):
        point_scenario("compliance", 1.5)


def test_misreport_sweep_admits_more_heavy_vehicles(tmp_path):
    # The batch engine: the gate and its classes are the same as in highway-env, in seconds.
    doc = run_robustness(tmp_path, sweeps={"mass_misreport": (0.0, 1.0)}, runs=2,
                         duration=300.0, jobs=2, progress=False, engine="batch")
    honest, lying = doc["sweeps"]["mass_misreport"]
    assert honest["runs"] == lying["runs"] == 2
    # HGVs declaring 0.1 x their mass are classed II at the gate, so more of them get in.
    assert lying["composition"]["III"] > 1.5 * honest["composition"]["III"]
    assert "doubles" in doc["findings"]["mass_misreport"]
    assert (tmp_path / "robustness.png").exists()
    assert json.loads((tmp_path / "summary.json").read_text())["base_scenario"] == "D"


def test_cli_refuses_unknown_option(tmp_path, capsys):
    assert main(["robustness", "--options", "bribery", "--out", str(tmp_path)]) == 2
    assert "--options" in capsys.readouterr().err


def test_misreport_finding_without_honest_heavy_vehicles_says_undefined():
    from momentum_highway.experiments.robustness import robustness_findings

    rows = [{"value": v, "risk_self": 1.0, "risk_other": 0.0, "travel_time_s": 30.0,
             "composition": {"I": 0.5, "II": 0.5 - h, "III": h}} for v, h in ((0.0, 0.0),
                                                                            (1.0, 0.2))]
    text = robustness_findings({"mass_misreport": rows})["mass_misreport"]
    assert "undefined" in text and "0.0%" in text and "20.0%" in text
