"""One tolerance for every comparison of an exposure with its threshold.

A vehicle held at its cap (dv = threshold up to the settling of IDM onto v*) is reported at
the cap, in the summary, the plot, the video overlay, the risk integral and the report; a
real excess (0.1 km/h) still counts everywhere. The headline overtake scene runs for real.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from matplotlib.colors import to_hex

from momentum_highway.cli import main
from momentum_highway.envs.rendering import speed_lines
from momentum_highway.experiments.overtake import summarise_trace
from momentum_highway.metrics import (
    THRESHOLD_TOLERANCE,
    ExposureTracker,
    at_cap,
    exceedance,
    exceeds,
    threshold_status,
)
from momentum_highway.plots.overtake import OVER_COLOR, WITHIN_COLOR, overtake_figure
from momentum_highway.report import build_report
from momentum_highway.scenarios import DV_OTHER_MAX_PAPER, DV_SELF_MAX_PAPER
from momentum_highway.units import kmh

THR = DV_SELF_MAX_PAPER
HELD = kmh(23.19 + 1e-6)  # held at the cap, 1e-6 km/h above it (IDM's settling)
REAL = kmh(23.19 + 0.1)  # a real excess of 0.1 km/h
DT = 1 / 15


def test_tolerance_between_round_off_and_a_real_excess():
    # Far above float round-off of v* + r_ij (3.6e-15 m/s), far below 0.1 km/h.
    assert 1e-12 < THRESHOLD_TOLERANCE < kmh(0.1) / 10
    assert not exceeds(HELD, THR) and at_cap(HELD, THR)
    assert exceeds(REAL, THR) and not at_cap(REAL, THR)
    assert threshold_status(HELD, THR) == "at cap"
    assert threshold_status(REAL, THR) == "over"
    assert threshold_status(THR / 2, THR) == "below"


def test_risk_integral_is_zero_at_the_cap_and_counts_a_real_excess_from_the_threshold():
    held = np.full(100, HELD)
    assert exceedance(held, THR, DT).sum() == 0.0
    real = np.full(100, REAL)
    # Counted from the threshold itself: the tolerance does not shorten a real excess.
    assert exceedance(real, THR, DT).sum() == pytest.approx(100 * (REAL - THR) * DT)
    tracker = ExposureTracker(DV_SELF_MAX_PAPER, DV_OTHER_MAX_PAPER)
    tracker.register(0, "car", 2500, 0, "main")
    tracker.register(1, "car", 2500, 0, "main")
    for _ in range(10):
        tracker.update(0.0, 1.0, [0, 1], [True, True], [HELD, REAL],
                       [kmh(30.86 + 1e-6), 0.0])
    assert tracker.records[0].risk_self == 0.0
    assert tracker.records[0].risk_other == 0.0
    assert tracker.records[1].risk_self == pytest.approx(10 * (REAL - THR))


def _trace(dv_self: float, n: int = 300) -> dict[str, np.ndarray]:
    t = np.arange(n) * DT
    return {"t": t, "speed": np.full(n, kmh(86.09)), "reference_speed": np.full(n, kmh(86.09)),
            "dv_self": np.full(n, dv_self), "dv_other": np.full(n, kmh(2.9)),
            "gap": np.linspace(200, 10, n), "lane": np.zeros(n), "leader_speed": np.full(n, kmh(60))}


PARAMS = {"dv_self_max": DV_SELF_MAX_PAPER, "dv_other_max": DV_OTHER_MAX_PAPER,
          "radius": 300.0, "v_max": kmh(130), "v_min": kmh(60)}


def test_summary_reports_a_held_trace_at_the_cap_and_a_real_excess_over():
    held = summarise_trace(_trace(HELD), PARAMS, "hgv", "car")
    assert held["time_dv_self_over_s"] == 0.0
    assert held["time_dv_self_at_cap_s"] == pytest.approx(300 * DT)
    real = summarise_trace(_trace(REAL), PARAMS, "hgv", "car")
    assert real["time_dv_self_over_s"] == pytest.approx(300 * DT)
    assert real["time_dv_self_at_cap_s"] == 0.0
    assert held["threshold_tolerance_kmh"] == pytest.approx(3.6 * THRESHOLD_TOLERANCE)


def _panel_texts(trace):
    summary = dict(summarise_trace(trace, PARAMS, "hgv", "car"), speed_control=True)
    fig = overtake_figure(trace, summary)
    ax_self = fig.axes[1]
    return [(t.get_text(), to_hex(t.get_color())) for t in ax_self.texts]


def test_plot_labels_a_held_trace_at_cap_not_red():
    (text, color), = _panel_texts(_trace(HELD))
    assert text.startswith("at cap") and "over" not in text
    assert color == to_hex(WITHIN_COLOR)
    (text, color), = _panel_texts(_trace(REAL))
    assert text.startswith("over")
    assert color == to_hex(OVER_COLOR)


class _Vehicle:
    kind, mass, speed, reference_speed = "car", 2500.0, kmh(86.09), kmh(86.09)

    def __init__(self, dv_self: float):
        self.dv_self, self.dv_other = dv_self, kmh(2.9)


def test_video_overlay_says_at_cap_in_green_and_over_in_red():
    ok, bad = (20, 120, 20), (200, 20, 20)
    text, color = speed_lines(_Vehicle(HELD), DV_SELF_MAX_PAPER, DV_OTHER_MAX_PAPER)[2]
    assert "at cap" in text and color == ok
    text, color = speed_lines(_Vehicle(REAL), DV_SELF_MAX_PAPER, DV_OTHER_MAX_PAPER)[2]
    assert "over" in text and color == bad
    assert "23.290" in text  # enough digits to show the excess


def test_report_states_the_tolerance_and_the_time_at_the_cap(tmp_path):
    scene = dict(summarise_trace(_trace(HELD), PARAMS, "hgv", "car"), overtaken=True,
                 crashed=False)
    (tmp_path / "overtake").mkdir()
    (tmp_path / "overtake" / "summary.json").write_text(json.dumps({"scenes": {"hgv/car": scene}}))
    text = build_report(tmp_path).read_text()
    assert "1 mm/s (0.0036 km/h" in text
    row = next(line for line in text.splitlines() if line.startswith("| hgv/car"))
    assert "| 0.0 / 20.0 |" in row  # dv self: never over, 20 s at the cap


def test_headline_overtake_counts_only_the_real_deceleration(tmp_path, capsys):
    """``overtake --leader hgv --follower car``: over only while decelerating after notice."""
    out = tmp_path / "ot"
    assert main(["overtake", "--leader", "hgv", "--follower", "car", "--no-video",
                 "--duration", "50", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    # On main 1cabc9f: 38.73 s, of which 21.5 s a car held at v* within 1 mm/s of the cap.
    assert s["t_notice_s"] == pytest.approx(5.0)
    assert s["time_dv_self_over_s"] == pytest.approx(17.2, abs=0.1)
    assert s["time_dv_self_at_cap_s"] == pytest.approx(21.5, abs=0.2)
    assert s["time_dv_other_over_s"] == 0.0
    assert s["risk_self"] == pytest.approx(23.04, abs=0.01)
