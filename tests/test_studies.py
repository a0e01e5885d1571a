"""Tests of the access and combined studies, ``reproduce`` and the report, on small real runs.

The runs are real highway-env episodes, only short: a tiny access study (A and C, 2 runs x
200 s) and a tiny combined study (A and C, 1 run x 120 s) are run once per session into one
folder laid out like a ``reproduce`` output, so the reproduce/report test resumes them instead
of simulating again (which is itself the resume test across entry points).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from momentum_highway.cli import main
from momentum_highway.engines import check_engine
from momentum_highway.experiments.access import run_access_study
from momentum_highway.experiments.combined import run_combined_study
from momentum_highway.experiments.gate_study import parse_scenarios, preset_logistics
from momentum_highway.experiments.reproduce import SIZES, estimate_wall_time, reproduce
from momentum_highway.experiments.runner import load_records
from momentum_highway.experiments.summaries import gate_scalars, mean_ci95, t_quantile_975
from momentum_highway.plots import moving_average
from momentum_highway.report import AGREES, evaluate_claims, predicted_admission_shares

ACCESS_ARGS = {"scenarios": ["A", "C"], "runs": 2, "duration": 200.0}
COMBINED_ARGS = {"scenarios": ["A", "C"], "runs": 1, "duration": 120.0}
VOLATILE = ("wall_time_s", "finished_utc")


@pytest.fixture(scope="session")
def base(tmp_path_factory):
    return tmp_path_factory.mktemp("repro")


@pytest.fixture(scope="session")
def access_summary(base):
    return run_access_study(base / "access", ACCESS_ARGS["scenarios"], runs=ACCESS_ARGS["runs"],
                            duration=ACCESS_ARGS["duration"], jobs=2, seed=0, progress=False)


@pytest.fixture(scope="session")
def combined_cli(base):
    out = base / "combined"
    rc = main(["combined", "--scenarios", ",".join(COMBINED_ARGS["scenarios"]), "--runs",
               str(COMBINED_ARGS["runs"]), "--duration", str(COMBINED_ARGS["duration"]),
               "--jobs", "2", "--seed", "0", "--out", str(out)])
    assert rc == 0
    with open(out / "summary.json", encoding="utf-8") as fh:
        return json.load(fh)


def _stable(records):
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in records]


# ---------------------------------------------------------------- access study


def test_access_summary_keys_and_files(access_summary, base):
    out = base / "access"
    for name in ("summary.json", "runs.csv", "manifest.json"):
        assert (out / name).exists()
    for fig in ("arrival_rates.png", "control_error.png", "access_share_A.png",
                "access_share_C.png", "probability_functions.png", "gate_frame.png"):
        assert fig in access_summary["figures"]
        assert (out / fig).stat().st_size > 1000
    assert len(list((out / "runs").glob("*/run_*.npz"))) == 4
    for name in ("A", "C"):
        e = access_summary["scenarios"][name]
        for key in ("demand_veh_per_min", "reference_veh_per_min", "admitted_flow_veh_per_min",
                    "mean_error_veh_per_min", "admitted_share", "composition",
                    "entry_queue_max", "crashes", "crashes_on_main"):
            assert key in e, key
        assert set(e["admitted_share"]) == {"I", "II", "III"}
        assert e["runs"] == 2
        assert e["reference_veh_per_min"] == 9.0
        comp = [v for v in e["composition"].values() if v is not None]
        assert math.isclose(sum(comp), 1.0)


def test_access_meaning(access_summary):
    a, c = access_summary["scenarios"]["A"], access_summary["scenarios"]["C"]
    # A: demand 3 veh/min << r = 9: (nearly) every request is admitted, the error stays > 0.
    assert sum(a["admitted"].values()) >= 0.85 * sum(a["requested"].values())
    assert a["mean_error_veh_per_min"] > 3.0
    assert a["admitted_flow_veh_per_min"] == pytest.approx(a["demand_veh_per_min"], rel=0.2)
    # C: demand 33 veh/min >> r: the gate holds the flow near r and prefers light vehicles.
    assert abs(c["mean_error_veh_per_min"]) < 2.0
    assert c["admitted_share"]["I"] > 2 * c["admitted_share"]["III"]
    assert c["demand_veh_per_min"] > 25.0


def test_access_resume_skips_everything(access_summary, base):
    out = base / "access"
    before = {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/run_*.json")}
    again = run_access_study(out, ACCESS_ARGS["scenarios"], runs=ACCESS_ARGS["runs"],
                             duration=ACCESS_ARGS["duration"], jobs=2, seed=0, progress=False,
                             render_frame=False)
    assert again["n_skipped"] == 4 and again["n_ok"] == 4
    assert {p: p.stat().st_mtime_ns for p in before} == before
    assert again["scenarios"] == access_summary["scenarios"]


def test_gate_scalars_recomputed_from_npz(access_summary, base):
    records = load_records(base / "access")
    rec = records[0]
    with np.load(base / "access" / "runs" / rec["scenario"] / "run_00000.npz") as data:
        series = {k: data[k] for k in data.files}
    again = gate_scalars(series, rec["config"]["warmup"],
                         preset_logistics("access", rec["scenario"]))
    for key, value in rec["scalars"].items():
        if isinstance(value, float):
            assert again[key] == pytest.approx(value), key
        else:
            assert again[key] == value, key


# ---------------------------------------------------------------- combined study


def test_combined_summary_keys_and_ci(combined_cli, base):
    out = base / "combined"
    for fig in ("class_mix.png", "risk_exceedance.png", "travel_times.png"):
        assert fig in combined_cli["figures"]
        assert (out / fig).exists()
    for name in ("A", "C"):
        e = combined_cli["scenarios"][name]
        for key in ("risk_self", "risk_other", "risk_self_ci95", "risk_other_ci95",
                    "travel_time_s", "admitted_per_class", "mean_vehicles_on_road", "crashes",
                    "crashes_on_main", "entry_queue_max"):
            assert key in e, key
        assert e["runs"] == 1
        assert e["risk_self_ci95"] is None and e["risk_other_ci95"] is None
        assert e["risk_self"] >= 0 and e["risk_other"] >= 0
        assert 10.0 < e["travel_time_s"] < 120.0  # 800 m at 60-130 km/h
        assert e["crashes_on_main"] <= e["crashes"]
    # Access control off in A: the controller is not stepped, so no error is reported.
    assert combined_cli["scenarios"]["A"]["mean_error_veh_per_min"] is None
    assert combined_cli["scenarios"]["C"]["mean_error_veh_per_min"] is not None
    assert combined_cli["scenarios"]["A"]["access_control"] is False


def test_combined_same_numbers_with_one_and_two_jobs(combined_cli, base, tmp_path):
    serial = run_combined_study(tmp_path / "serial", COMBINED_ARGS["scenarios"],
                                runs=COMBINED_ARGS["runs"], duration=COMBINED_ARGS["duration"],
                                jobs=1, seed=0, progress=False, render_frame=False)
    assert _stable(load_records(tmp_path / "serial")) == _stable(load_records(base / "combined"))
    assert serial["scenarios"] == combined_cli["scenarios"]


# ---------------------------------------------------------------- reproduce and report


def test_reproduce_report_mentions_every_claim(access_summary, combined_cli, base):
    sizes = {"access": dict(ACCESS_ARGS, render_frame=False),
             "combined": dict(COMBINED_ARGS, render_frame=False),
             "access_gate": dict(ACCESS_ARGS, runs=40),
             "robustness": {"runs": 1, "duration": 150.0, "options": ["mass_misreport"]},
             # The matrix without SUMO's IDM (0.2 s steps): Krauss (1 s steps) stands in.
             "engines": {"engines": ["highway", "batch", "sumo-krauss"]},
             # Every actuation at the combined study's own size (the paper size's plan), on
             # the batch engine: the highway runs are not its own, so it runs target too.
             "actuations": {"engine": "batch", "actuations": ["target", "cap"]},
             "overtake": False}
    meta = reproduce(base, sizes=sizes, jobs=2, progress=False)
    acc = json.loads((base / "access" / "summary.json").read_text())
    comb = json.loads((base / "combined" / "summary.json").read_text())
    assert acc["n_skipped"] == 4 and comb["n_skipped"] == 2  # resumed, nothing re-simulated
    report = (base / "report.md").read_text()
    assert meta["report"] == str(base / "report.md")
    claims = evaluate_claims(acc, comb)
    assert len(claims) == 11
    for c in claims:
        assert c.paper in report
    for phrase in ("all requests are approved", "close to zero", "60 %", "1/3",
                   "drastically", "most effective", "Travel times", "than E", "than without (F)"):
        assert phrase in report
    # The combined study again on the other engines and speed actuations (the matrix),
    # paired with the highway runs, which take part under their own actuation only.
    engines = json.loads((base / "engines" / "validation.json").read_text())
    assert engines["reference"] == "highway:target"
    assert "batch:cap" in engines["engines"] and "highway:cap" not in engines["engines"]
    # Under cap the first engine that runs it (batch) is the reference of the others.
    assert "batch:cap" not in engines["reference_of"]
    assert all(engines["reference_of"][f"{e}:cap"] == "batch:cap"
               for e in ("sumo", "sumo-krauss") if f"{e}:cap" in engines["engines"])
    assert engines["folders"]["highway:target"] == "../combined"  # reused, not re-simulated
    # Krauss's target is its cap by construction: run once, as cap.
    assert "sumo-krauss:target" not in engines["engines"]
    assert "## The combined study in every engine and speed actuation" in report
    acts = json.loads((base / "actuations" / "validation.json").read_text())
    assert acts["engines"] == ["batch:target", "batch:cap"]
    assert acts["runs"] == COMBINED_ARGS["runs"]
    assert acts["duration"] == COMBINED_ARGS["duration"]
    assert "## The combined study under every speed actuation, at its full size" in report
    assert "](access/control_error.png)" in report
    assert "](combined/risk_exceedance.png)" in report
    assert "](curves/injury_frontal.png)" in report
    # The gate-level engine beside the highway engine, paired over the runs both have.
    assert "traffic engine beside the gate-level engine" in report
    assert "## Robustness: where the paper stops" in report
    # The size's sweep engine (batch) unless --engine is given: the highway engine ran the rest.
    assert "runs per point on the **batch** engine" in report
    assert json.loads((base / "robustness" / "summary.json").read_text())["engine"] == "batch"
    assert "- **mass_misreport**: heavy vehicles (class III) make up" in report
    assert "](robustness/robustness.png)" in report
    assert "| C | admitted_share_I |" in report and "(2) |" in report
    verdict = {c.key: c.verdict for c in claims}
    # 2 runs x 100 s after the warm-up hold about 3 requests of each class in A: one refusal
    # moves a share below 90 %; the quick reproduction (slow test) checks the full claim.
    assert verdict["access_A"] in (AGREES, "partly agrees")
    assert verdict["combined_speed_drastic"] == "not tested"  # B was not run
    assert (base / "reproduce.json").exists()


# ---------------------------------------------------------------- small pieces


def test_cli_rejects_unknown_engine_and_scenario(tmp_path, capsys):
    assert main(["access", "--engine", "nosuch", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "engine must be one of" in err and "highway" in err and "'nosuch'" in err
    assert main(["combined", "--scenarios", "A,Z", "--out", str(tmp_path)]) == 2
    assert "unknown scenario" in capsys.readouterr().err
    with pytest.raises(ValueError):
        check_engine("fast")
    assert parse_scenarios("a, c", "ABC") == ["A", "C"]


def test_mean_ci95():
    assert mean_ci95([]) == (None, None)
    assert mean_ci95([2.0]) == (2.0, None)
    mean, ci = mean_ci95([1.0, 2.0, 3.0])
    half = 4.3027 * 1.0 / math.sqrt(3)
    assert mean == 2.0 and ci == pytest.approx([2.0 - half, 2.0 + half])
    assert mean_ci95([0.0, 0.0, 3.0], nonnegative=True)[1][0] == 0.0
    # The expansion continues the table smoothly and tends to the normal quantile.
    assert t_quantile_975(31) == pytest.approx(2.0395, abs=2e-4)
    assert t_quantile_975(1000) == pytest.approx(1.9623, abs=2e-4)


def test_moving_average_is_trailing_and_nan_aware():
    x = np.array([1.0, 1.0, np.nan, 4.0, 4.0])
    assert moving_average(x, 2) == pytest.approx([1.0, 1.0, 1.0, 4.0, 4.0])
    assert moving_average(np.arange(4.0), 10) == pytest.approx([0.0, 0.5, 1.0, 1.5])


def test_predicted_shares_match_paper_scale():
    from momentum_highway.controllers.access import LogisticAdmission
    from momentum_highway.scenarios import ACCESS_SCENARIOS

    logistics = [LogisticAdmission.from_params(p)
                 for p in ACCESS_SCENARIOS["C"].access.logistics]
    pi, p = predicted_admission_shares(logistics, [11.0, 11.0, 11.0], 9.0)
    assert sum(11.0 * q for q in p) == pytest.approx(9.0)
    assert p[0] > 0.55 and p[2] < 0.1  # the paper's "~60 % light vs ~10 % heavy"
    assert predicted_admission_shares(logistics, [1.0, 1.0, 1.0], 9.0) is None  # scenario A


def test_estimate_wall_time_scales_with_size():
    rates = {"access/A": 0.01, "access/C": 0.03, "combined/A": 0.04, "combined/D": 0.02}
    quick = estimate_wall_time(SIZES["quick"], 1, rates)
    paper = estimate_wall_time(SIZES["paper"], 1, rates)
    assert quick["access"] == pytest.approx(6 * 400 * (0.01 + 0.03 + 0.03))
    assert paper["total"] > 100 * quick["total"]


@pytest.mark.slow
def test_quick_reproduce_agrees_with_the_robust_claims(tmp_path):
    reproduce(tmp_path, size="quick", progress=False)
    acc = json.loads((tmp_path / "access" / "summary.json").read_text())
    comb = json.loads((tmp_path / "combined" / "summary.json").read_text())
    verdict = {c.key: c.verdict for c in evaluate_claims(acc, comb)}
    for key in ("access_A", "access_BC_tracking", "access_C_light_vs_heavy",
                "combined_speed_drastic", "combined_access_third", "combined_C_vs_E"):
        assert verdict[key] == AGREES, key
    # D has the lowest total risk; B and D tie on the (tiny) risk to others within noise.
    assert verdict["combined_D_best"] in (AGREES, "partly agrees")


def test_wilson_interval_hand_values():
    from momentum_highway.experiments.summaries import wilson_interval

    z2 = 1.959963984540054**2
    # All-or-nothing samples have the closed forms z^2 / (n + z^2) and n / (n + z^2).
    assert wilson_interval(0, 10) == pytest.approx((0.0, z2 / (10 + z2)))
    assert wilson_interval(10, 10) == pytest.approx((10 / (10 + z2), 1.0))
    lo, hi = wilson_interval(26, 30)
    assert lo < 26 / 30 < hi and hi > 0.9  # 26 of 30 is not evidence against "90 %"
    assert wilson_interval(None, 0) == (None, None)


def test_fpct_reads_missing_values_as_fnum_does():
    """NaN (and inf) are "n/a" in a percentage as in a number, never "nan %"."""
    from momentum_highway.report.format import fnum, fpct

    for missing in (None, math.nan, np.float64("nan"), math.inf, -math.inf):
        assert fpct(missing) == fnum(missing) == "n/a", missing
    assert fpct(0.125) == "12.5 %" and fpct(np.float64(0.5)) == "50.0 %"


def test_summarise_access_does_not_read_out(tmp_path):
    """``out`` is kept for the signature only: the summary is the records' alone."""
    from momentum_highway.experiments.access import summarise_access

    record = {"scenario": "A", "status": "failed"}
    summary = summarise_access(None, [record], ["A"])
    assert summary == summarise_access(tmp_path / "absent", [record], ["A"])
    assert summary["A"]["runs"] == 0 and summary["A"]["runs_failed"] == 1


def test_paper_size_sweeps_at_the_combined_study_size():
    # The robustness sweep and the actuation matrix of the paper size run 100 x 3600 s per
    # point, as the combined study does (issue 23: the compiled batch frame pays for it).
    paper = SIZES["paper"]
    comb = paper["combined"]
    assert (paper["robustness"]["runs"], paper["robustness"]["duration"]) == (
        comb["runs"], comb["duration"]) == (100, 3600.0)
    assert paper["robustness"]["engine"] == paper["actuations"]["engine"] == "batch"
    assert paper["actuations"]["actuations"] == ["target", "cap", "hold"]
