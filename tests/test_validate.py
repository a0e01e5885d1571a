"""validate-engines: engines side by side on the same presets and seeds (small real runs)."""

from __future__ import annotations

import json

import imageio.v2 as imageio
import pytest

from momentum_highway.cli import main
from momentum_highway.experiments.validate import METRICS, parse_engines, run_validate_engines


@pytest.fixture(scope="module")
def combined_validation(tmp_path_factory):
    out = tmp_path_factory.mktemp("validate")
    result = run_validate_engines(out, "highway,batch,gate", "combined", "C,D", runs=2,
                                  duration=150.0, jobs=2, progress=False)
    return out, result


def test_writes_table_figure_and_study_folders(combined_validation):
    out, result = combined_validation
    for engine in ("highway", "batch", "gate"):
        assert (out / engine / "summary.json").is_file()
    saved = json.loads((out / "validation.json").read_text())
    assert saved["engines"] == ["highway", "batch", "gate"] and saved["reference"] == "highway"
    assert set(saved["scenarios"]) == {"C", "D"}
    assert set(saved["scenarios"]["D"]) == {k for k, _, _ in METRICS["combined"]}
    image = imageio.imread(out / "validation.png")
    assert image.ndim == 3 and image.std() > 0
    text = (out / "validation.md").read_text()
    assert "## Scenario D" in text and "Agreement criteria" in text


def test_paired_differences_and_noise(combined_validation):
    _, result = combined_validation
    d = result["scenarios"]["D"]
    # Same seeds, same gate process: the batch engine admits exactly what highway-env admits
    # in these runs (the gate's timing is the same in both), so the difference is 0 and within
    # noise; the gate-level engine has no traffic, so no travel times.
    share = d["admitted_share_III"]["vs_reference"]["batch"]
    assert share["pairs"] == 2 and share["within_noise"] is not False
    assert d["travel_time_s"]["vs_reference"]["gate"] is None
    assert d["travel_time_s"]["engines"]["gate"]["mean"] is None
    tt = d["travel_time_s"]["vs_reference"]["batch"]
    assert tt["ratio"] == pytest.approx(1.0, abs=0.05)
    crit = result["criteria"]["batch"]
    assert crit["total"] >= 6
    assert any(c["check"].startswith("same order") for c in crit["checks"])


def test_engine_list_is_checked(tmp_path):
    with pytest.raises(ValueError, match="at least two"):
        parse_engines("highway")
    with pytest.raises(ValueError, match="engine must be one of"):
        parse_engines("highway,warp")
    assert main(["validate-engines", "--engines", "batch,batch", "--out", str(tmp_path)]) == 2


def test_reuse_a_finished_study_folder(combined_validation, tmp_path):
    out, first = combined_validation
    # The highway runs already exist: compare the batch engine with them without rerunning.
    assert main(["validate-engines", "--engines", "highway,batch", "--scenarios", "C,D",
                 "--runs", "2", "--duration", "150", "--jobs", "1",
                 "--reuse", f"highway={out / 'highway'}", "--out", str(tmp_path)]) == 0
    again = json.loads((tmp_path / "validation.json").read_text())
    assert not (tmp_path / "highway").exists()  # not run again
    assert "highway" not in again["wall_time_s"]
    d_new = again["scenarios"]["D"]["risk_self"]["vs_reference"]["batch"]
    d_old = first["scenarios"]["D"]["risk_self"]["vs_reference"]["batch"]
    assert d_new["difference"] == pytest.approx(d_old["difference"])
    assert main(["validate-engines", "--engines", "highway,batch", "--reuse",
                 f"highway={tmp_path / 'nothing'}", "--out", str(tmp_path / "x")]) == 2
    with pytest.raises(ValueError, match="not among the variants"):
        run_validate_engines(tmp_path / "y", "highway,batch", reuse={"sumo": out})


def test_matrix_of_engines_and_actuations(tmp_path):
    pytest.importorskip("libsumo")
    out = tmp_path / "matrix"
    assert main(["validate-engines", "--engines", "batch,sumo", "--actuations", "target,cap",
                 "--scenarios", "A,B", "--runs", "2", "--duration", "200", "--jobs", "2",
                 "--out", str(out)]) == 0
    result = json.loads((out / "validation.json").read_text())
    assert result["engines"] == ["batch:target", "batch:cap", "sumo:target", "sumo:cap"]
    assert result["reference_of"] == {"sumo:target": "batch:target", "sumo:cap": "batch:cap"}
    assert result["baseline_of"] == {"batch:cap": "batch:target", "sumo:cap": "sumo:target"}
    for engine in ("batch", "sumo"):
        for act in ("target", "cap"):
            manifest = json.loads((out / engine / act / "manifest.json").read_text())
            configs = manifest["config"]
            assert all(c["overrides"]["speed_actuation"] == act for c in configs.values())
    a, b = result["scenarios"]["A"], result["scenarios"]["B"]
    for label in ("batch:cap", "sumo:cap"):
        # Without speed control (A) the actuation has nothing to act on: the same runs,
        # number for number; with it (B) the runs differ.
        assert a["risk_self"]["vs_baseline"][label]["difference"] == 0.0
        assert a["travel_time_s"]["vs_baseline"][label]["difference"] == 0.0
        assert b["travel_time_s"]["vs_baseline"][label]["difference"] != 0.0
    text = (out / "validation.md").read_text()
    assert "## The matrix: engine x speed actuation" in text and "Claim 8" in text
    assert "## Scenario B, cap" in text
    assert set(result["travel_time_claims"]) == set(result["engines"])
    # The actuation is the matrix's to set, not --param's as well.
    assert main(["validate-engines", "--engines", "batch", "--actuations", "target,cap",
                 "--param", "speed_actuation=cap", "--out", str(tmp_path / "x")]) == 2
    assert main(["validate-engines", "--engines", "batch", "--actuations", "target,,cap",
                 "--out", str(tmp_path / "y")]) == 2


def test_a_smaller_rerun_compares_exactly_its_own_runs(tmp_path):
    kw = dict(study="access", scenarios="C", duration=120.0, jobs=1, progress=False)
    big = run_validate_engines(tmp_path / "one", "batch,gate", runs=3, **kw)
    small = run_validate_engines(tmp_path / "one", "batch,gate", runs=2, **kw)
    fresh = run_validate_engines(tmp_path / "two", "batch,gate", runs=2, **kw)
    assert small["scenarios"] == fresh["scenarios"]
    assert small["scenarios"] != big["scenarios"]
