"""``momentum-highway sweep``: real grids, real runs, the figure, resume and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from momentum_highway.cli import main
from momentum_highway.experiments.access import run_access_study
from momentum_highway.experiments.runner import load_records, run_files
from momentum_highway.experiments.sweep import (
    metric_value,
    parse_param,
    point_label,
    run_sweep,
)
from momentum_highway.scenarios import USER_OVERRIDES, resolve_gate_setup, user_overrides
from momentum_highway.units import kmh

GRID = {"reference_veh_per_min": [6.0, 12.0], "arrival_probability": [0.1, 0.3]}


def _png(path):
    import matplotlib.image as mpimg

    image = mpimg.imread(path)  # decodes the whole file, or raises
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
    return image


def _point(doc, **params):
    return next(p for p in doc["points"] if p["params"] == params)


def test_access_grid_summary_figure_and_resume(tmp_path):
    kw = dict(scenarios="C", runs=3, duration=200.0, engine="gate", progress=False)
    doc = run_sweep(tmp_path, "access", GRID, **kw)
    assert (doc["n_points"], doc["n_ok"], doc["n_ran"], doc["n_failed"]) == (4, 12, 12, 0)
    assert {point_label(p["params"]) for p in doc["points"]} == {
        "reference_veh_per_min=6,arrival_probability=0.1",
        "reference_veh_per_min=6,arrival_probability=0.3",
        "reference_veh_per_min=12,arrival_probability=0.1",
        "reference_veh_per_min=12,arrival_probability=0.3"}
    for point in doc["points"]:
        entry = point["scenarios"]["C"]
        assert entry["runs"] == 3
        assert entry["reference_veh_per_min"] == point["params"]["reference_veh_per_min"]
        assert entry["demand_nominal_veh_per_min"] == pytest.approx(
            60 * point["params"]["arrival_probability"])
        on_disk = json.loads((tmp_path / "points" / point["label"] / "summary.json").read_text())
        assert on_disk["scenarios"] == point["scenarios"]
    # The gate admits more with a higher reference when demand exceeds it (18 veh/min) ...
    high = [_point(doc, reference_veh_per_min=r, arrival_probability=0.3)["scenarios"]["C"]
            ["admitted_flow_veh_per_min"] for r in (6.0, 12.0)]
    assert high[1] > high[0] * 1.4
    # ... and with the demand below both references, admits nearly all of class I.
    low = _point(doc, reference_veh_per_min=12.0, arrival_probability=0.1)["scenarios"]["C"]
    assert low["admitted_share"]["I"] > 0.9
    # No traffic in the gate engine: travel time and risk have no value and are not drawn.
    assert set(doc["metrics_without_data"]) == {"risk_self", "risk_other", "travel_time_s"}
    assert "composition_III" in doc["metrics"] and "admitted_share_I" in doc["metrics"]
    assert doc["figures"] == ["sweep.png"]
    _png(tmp_path / "sweep.png")

    # Interrupted sweep: one run of one point lost. The rerun redoes that run only.
    label = "reference_veh_per_min=12,arrival_probability=0.3"
    lost, _ = run_files(tmp_path, f"C@{label}", 1)
    kept = [p for p in (tmp_path / "runs").rglob("run_*.json") if p != lost]
    mtimes = {p: p.stat().st_mtime_ns for p in kept}
    before = json.loads(lost.read_text())
    lost.unlink()
    again = run_sweep(tmp_path, "access", GRID, **kw)
    assert (again["n_ran"], again["n_skipped"], again["n_ok"]) == (1, 11, 12)
    assert all(p.stat().st_mtime_ns == mtimes[p] for p in kept)
    assert json.loads(lost.read_text())["scalars"] == before["scalars"]
    assert [p["scenarios"] for p in again["points"]] == [p["scenarios"] for p in doc["points"]]
    assert run_sweep(tmp_path, "access", GRID, **kw)["n_ran"] == 0


def test_point_at_the_preset_values_is_the_plain_study(tmp_path):
    # Common random numbers: run r of scenario S has the plain study's seed at every point.
    kw = dict(runs=2, duration=200.0, engine="gate", progress=False)
    doc = run_sweep(tmp_path / "sweep", "access", {"reference_veh_per_min": [9.0, 4.0]},
                    scenarios="A,C", **kw)
    plain = run_access_study(tmp_path / "plain", "A,C", render_frame=False, **kw)
    point = _point(doc, reference_veh_per_min=9.0)  # the access preset's r
    for name in ("A", "C"):
        for key in ("admitted_share", "composition", "admitted_flow_veh_per_min",
                    "requested", "admitted"):
            assert point["scenarios"][name][key] == plain["scenarios"][name][key], key
    sweep_recs = {(r["scenario"], r["run"]): r for r in load_records(tmp_path / "sweep")}
    for rec in load_records(tmp_path / "plain"):
        twin = sweep_recs[(f"{rec['scenario']}@reference_veh_per_min=9", rec["run"])]
        assert twin["seed"] == rec["seed"] and twin["scalars"] == rec["scalars"]
        other = sweep_recs[(f"{rec['scenario']}@reference_veh_per_min=4", rec["run"])]
        assert other["seed"] == rec["seed"]  # same draws, another reference


def test_three_parameters_make_small_multiples(tmp_path):
    grid = {**GRID, "compliance": [1.0, 0.5]}
    doc = run_sweep(tmp_path, "access", grid, scenarios="B", runs=1, duration=150.0,
                    engine="gate", progress=False)
    assert doc["n_points"] == 8 and doc["n_ok"] == 8
    assert {tuple(p["params"].values()) for p in doc["points"]} == {
        (r, a, c) for r in (6.0, 12.0) for a in (0.1, 0.3) for c in (1.0, 0.5)}
    wide = _png(tmp_path / "sweep.png")
    one = run_sweep(tmp_path / "one", "access", {"arrival_probability": [0.1, 0.2, 0.3]},
                    scenarios="B", runs=1, duration=150.0, engine="gate", progress=False)
    assert one["n_points"] == 3
    lines = _png(tmp_path / "one" / "sweep.png")
    assert wide.shape[0] > lines.shape[0] / 2  # two rows of heatmaps, not an empty canvas


@pytest.mark.slow
def test_cli_sweep_combined_highway_one_parameter(tmp_path, capsys):
    # One tiny highway point pair: the speed-control threshold changes scenario D's traffic.
    out = tmp_path / "cli"
    assert main(["sweep", "--study", "combined", "--param", "dv_self_max_kmh=15,30",
                 "--scenarios", "D", "--runs", "1", "--duration", "150", "--jobs", "2",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "dv_self_max_kmh=15 D: 1 run(s)" in text and "2 points, 2 run(s) done now" in text
    doc = json.loads((out / "summary.json").read_text())
    assert doc["study"] == "combined" and doc["engine"] == "highway"
    for point in doc["points"]:
        entry = point["scenarios"]["D"]
        assert point["overrides"]["dv_self_max"] == pytest.approx(
            kmh(point["params"]["dv_self_max_kmh"]))
        for metric in ("risk_self", "risk_other", "travel_time_s"):
            assert metric_value(entry, metric) is not None, metric
    assert {"risk_self", "risk_other", "travel_time_s"} <= set(doc["metrics"])
    _png(out / "sweep.png")
    # Both points ran with the same seed; only the threshold differs.
    records = load_records(out)
    assert len({r["seed"] for r in records}) == 1
    assert records[0]["config"]["overrides"] != records[1]["config"]["overrides"]
    assert main(["sweep", "--study", "combined", "--param", "dv_self_max_kmh=15,30",
                 "--scenarios", "D", "--runs", "1", "--duration", "150",
                 "--out", str(out)]) == 0
    assert "0 run(s) done now, 2 already there" in capsys.readouterr().out


def test_cli_sweep_access_gate_and_rerun(tmp_path, capsys):
    args = ["sweep", "--study", "access", "--engine", "gate", "--param",
            "reference_veh_per_min=6,12", "--scenarios", "C", "--runs", "2", "--duration",
            "200", "--out", str(tmp_path)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "reference_veh_per_min=12 C: 2 run(s)" in text
    assert "2 points, 4 run(s) done now, 0 already there, 0 failed" in text
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert [p["label"] for p in doc["points"]] == ["reference_veh_per_min=6",
                                                   "reference_veh_per_min=12"]
    _png(tmp_path / "sweep.png")
    assert main(args) == 0
    assert "0 run(s) done now, 4 already there" in capsys.readouterr().out


# ------------------------------------------------------------------ input


def test_parse_param_types():
    assert parse_param("dv_self_max_kmh=15,23.19,30") == ("dv_self_max_kmh", [15.0, 23.19, 30.0])
    assert parse_param("main_lanes=2,3") == ("main_lanes", [2, 3])
    assert parse_param("speed_control=true,off") == ("speed_control", [True, False])
    assert parse_param("gate_position=spawn,30") == ("gate_position", ["spawn", 30.0])


@pytest.mark.parametrize("text, words", [
    ("dv_self_max=4", ["unknown parameter 'dv_self_max'", "dv_self_max_kmh",
                       "reference_veh_per_min"]),
    ("reference_veh_per_min", ["KEY=v1,v2"]),
    ("reference_veh_per_min=", ["reference_veh_per_min", "no value"]),
    ("reference_veh_per_min=6,six", ["reference_veh_per_min", "'six' is not a number"]),
    ("main_lanes=1.5", ["main_lanes", "whole number"]),
    ("speed_control=maybe", ["speed_control", "true or false"]),
    ("compliance=0.5,0.5", ["compliance", "twice"]),
    ("radius=nan", ["radius", "finite"]),
])
def test_parse_param_refuses_bad_input(text, words):
    with pytest.raises(ValueError) as exc:
        parse_param(text)
    for word in words:
        assert word in str(exc.value)


@pytest.mark.parametrize("grid, words", [
    ({"dv_self_max_kmh": [15.0, -3.0]}, ["dv_self_max_kmh=-3", "> 0"]),
    ({"compliance": [1.5]}, ["compliance=1.5", "[0.0, 1.0]"]),
    ({"reference_veh_per_min": [0.0]}, ["reference_veh_per_min=0", "> 0"]),
    ({"bogus": [1.0]}, ["bogus", "allowed", "dv_self_max_kmh"]),
    ({}, ["--param"]),
])
def test_run_sweep_refuses_bad_values_before_running(tmp_path, grid, words):
    with pytest.raises(ValueError) as exc:
        run_sweep(tmp_path, "access", grid, scenarios="A", runs=1, duration=150.0,
                  engine="gate", progress=False)
    for word in words:
        assert word in str(exc.value)
    assert not (tmp_path / "runs").exists()


def test_cli_sweep_bad_input_is_exit_2(tmp_path, capsys):
    assert main(["sweep", "--study", "access", "--param", "reference_veh_per_min=6",
                 "--param", "reference_veh_per_min=9", "--engine", "gate",
                 "--out", str(tmp_path)]) == 2
    assert "given twice" in capsys.readouterr().err
    assert main(["sweep", "--study", "access", "--param", "wind_kmh=3", "--engine", "gate",
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "wind_kmh" in err and "reference_veh_per_min" in err
    with pytest.raises(SystemExit):
        main(["sweep", "--study", "overtake", "--param", "radius=3", "--out", str(tmp_path)])


def test_user_overrides_convert_units_once():
    assert set(USER_OVERRIDES) >= {"dv_self_max_kmh", "reference_veh_per_min"}
    si = user_overrides({"dv_self_max_kmh": 36.0, "v_min_kmh": 18.0,
                         "reference_veh_per_min": 6.0})
    assert si == {"dv_self_max": pytest.approx(10.0), "v_min": pytest.approx(5.0),
                  "reference_veh_per_min": 6.0}
    setup = resolve_gate_setup("combined", "D", si)
    assert setup.access.reference_veh_per_min == 6.0
    assert setup.speed.dv_self_max == pytest.approx(10.0)
    with pytest.raises(ValueError, match="unknown parameter"):
        user_overrides({"dv_self_max": 10.0})
    assert np.isclose(kmh(1.0), 1 / 3.6)


def test_one_scenario_on_two_parameters_wraps_its_panels(tmp_path):
    # One row of heatmaps per metric would be a strip many times wider than tall; three
    # panels to a row keep it a figure that reads on a page.
    doc = run_sweep(tmp_path, "access", GRID, scenarios="B", runs=1, duration=150.0,
                    engine="gate", progress=False)
    drawn = len(doc["metrics"])
    assert drawn > 3
    image = _png(tmp_path / "sweep.png")
    height, width = image.shape[:2]
    assert width / height < 2.0, (drawn, image.shape)  # unwrapped: about 8
