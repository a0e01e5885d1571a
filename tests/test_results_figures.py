"""The results pages' figures: drawn by momentum_highway.plots.results, written by
scripts/render_results.py from a reproduce folder, committed small under docs/results/."""

from __future__ import annotations

import json
import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from momentum_highway.plots.figure import new_figure, save_figure
from momentum_highway.plots.results import compact_png, plot_claims_grid, plot_engine_risk

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
COMMAND = "python scripts/render_results.py OUT_DIR"
sys.path.insert(0, str(ROOT / "scripts"))

ENGINES = ["highway:target", "sumo:cap"]


def _validation() -> dict:
    cell = {"mean": 1.0, "ci95": [-0.5, 2.5], "runs": 3}
    table = {s: {k: {"label": k, "unit": "m/s·s", "engines": {e: dict(cell) for e in ENGINES}}
                 for k in ("risk_self", "risk_other")} for s in "ABCDEF"}
    claims = {e: {"risk_self": {"D beats F": "holds", "D is lowest": "tie"},
                  "risk_other": {"D beats F": "tie (reversed)", "D is lowest": "fails"}}
              for e in ENGINES}
    return {"study": "combined", "engines": ENGINES, "reference": "highway:target",
            "runs": 3, "duration": 600.0,
            "engine_of": {"highway:target": "highway", "sumo:cap": "sumo"},
            "scenarios": table, "claims": claims,
            "travel_time_claims": {e: {"B vs A": {"change": 0.1, "verdict": "fails"}}
                                   for e in ENGINES}}


def _png(path: Path, dpi: int = 60) -> Path:
    fig = new_figure((4, 3))
    fig.subplots().imshow(np.random.default_rng(0).random((200, 200, 3)))
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, path, dpi=dpi)


def test_plots_write_pngs(tmp_path):
    v = _validation()
    risk = plot_engine_risk(v["scenarios"], ENGINES, tmp_path / "risk.png",
                            engine_of=v["engine_of"], title="t")
    grid = plot_claims_grid(v["claims"], ENGINES, tmp_path / "grid.png",
                            travel_time_claims=v["travel_time_claims"], title="t")
    for path in (risk, grid):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_compact_png_keeps_a_large_figure_under_the_limit(tmp_path):
    big = _png(tmp_path / "big.png", dpi=300)
    assert big.stat().st_size > 150_000
    out = compact_png(big, tmp_path / "docs" / "small.png", max_bytes=150_000)
    assert out.stat().st_size <= 150_000


def test_script_writes_figures_and_blocks_from_a_reproduce_folder(tmp_path):
    import render_results

    out = tmp_path / "run"
    for name in ("probability_functions", "arrival_rates", "control_error",
                 "access_share_A", "access_share_B", "access_share_C"):
        _png(out / "access_gate" / f"{name}.png")
    for name in ("class_mix", "risk_exceedance", "travel_times"):
        _png(out / "combined" / f"{name}.png")
    (out / "engines").mkdir()
    (out / "engines" / "validation.json").write_text(json.dumps(_validation()))
    (out / "reproduce.json").write_text(json.dumps({"size": "quick", "seed": 0}))
    docs = tmp_path / "docs"
    (docs / "results").mkdir(parents=True)
    for page in ("reproduction.md", "engines.md", "sumo.md"):
        shutil.copy(RESULTS / page, docs / "results" / page)
    assert render_results.main([str(out), "--docs", str(docs)]) == 0
    figures = {p.name for p in (docs / "results" / "figures").glob("*.png")}
    assert {"access_share_C.png", "combined_class_mix.png", "engines_risk.png",
            "engines_claims.png", "sumo_risk.png"} <= figures
    page = (docs / "results" / "reproduction.md").read_text()
    claims = page.split("<!-- render_results: begin claims -->")[1].split("<!-- render_results")[0]
    assert claims.count("**not tested**") == 11  # no summaries in this folder
    assert "(figures/access_share_C.png)" in page and "--size quick" in page
    assert "(figures/sumo_risk.png)" in (docs / "results" / "sumo.md").read_text()


def test_script_refuses_a_missing_folder(tmp_path):
    import render_results

    assert render_results.main([str(tmp_path / "nowhere"), "--docs", str(tmp_path)]) == 2


@pytest.mark.parametrize("page", ["reproduction.md", "engines.md", "sumo.md"])
def test_committed_figures_exist_are_small_and_say_their_command(page):
    text = (RESULTS / page).read_text()
    images = re.findall(r"\]\((figures/[^)]+\.png)\)", text)
    assert images, f"{page}: no figure"
    for image in images:
        path = RESULTS / image
        assert path.is_file() and path.stat().st_size < 150_000, image
    assert COMMAND in text


def test_every_paper_figure_of_the_studies_has_ours_beside_it():
    text = (RESULTS / "reproduction.md").read_text()
    for n in (5, 6, 7, 8, 9, 10):
        assert f"### The paper's Fig. {n}" in text
    for a, b in ((12, 15), (13, 16), (14, 17)):
        assert f"### The paper's Figs. {a} and {b}" in text
    block = text.split("<!-- render_results: begin claims -->")[1].split("<!-- render_results")[0]
    assert len(re.findall(r"^\| \d+ \|", block, re.M)) == 11
