"""The console script, run through its entry function."""

import json

import pytest

from momentum_highway.cli import main
from momentum_highway.video import read_video


def test_overtake_command_writes_video_plot_and_summary(tmp_path):
    out = tmp_path / "ot"
    assert main(["overtake", "--leader", "hgv", "--follower", "car", "--duration", "8",
                 "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["leader"] == "hgv" and summary["follower"] == "car"
    assert summary["speed_control"] is True
    assert summary["expected_reference_kmh"] == pytest.approx(86.09, abs=0.01)
    assert (out / "overtake_hgv_car.png").stat().st_size > 10_000
    frames = read_video(out / "overtake_hgv_car.mp4")
    assert frames.shape[0] == 1 + 8 * 15  # reset frame + 15 Hz for 8 s


def test_overtake_gif_and_no_speed_control(tmp_path):
    gif = tmp_path / "scene.gif"
    assert main(["overtake", "--leader", "stranded", "--follower", "motorcycle",
                 "--no-speed-control", "--duration", "4", "--video", str(gif),
                 "--out", str(tmp_path)]) == 0
    assert read_video(gif).shape[0] > 1
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["speed_control"] is False


def test_curves_command(tmp_path):
    assert main(["curves", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["mais3_1pct_rear_kmh"] == pytest.approx(30.86, abs=0.05)
    assert (tmp_path / "injury_frontal.png").exists()


def test_unknown_leader_is_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["overtake", "--leader", "bus", "--out", "x"])
    assert exc.value.code == 2
    assert "invalid choice: 'bus'" in capsys.readouterr().err
