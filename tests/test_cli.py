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


# --- messages: the flag, the range, the user's unit; no internal names ----------------------

def _argparse_error(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    return lines[-1]


@pytest.mark.parametrize(("argv", "said"), [
    (["access", "--runs", "1e9"],
     "argument --runs: must be an integer >= 1 (got '1e9'; write 1000000000 in digits)"),
    (["train", "--timesteps", "1e12"],
     "argument --timesteps: must be an integer >= 1 (got '1e12'; write 1000000000000 in "
     "digits)"),
    (["access", "--runs", "abc"], "argument --runs: must be an integer >= 1 (got 'abc')"),
    (["access", "--jobs", "0"], "argument --jobs: must be an integer >= 1 (got 0)"),
    (["access", "--seed", "-1"], "argument --seed: must be an integer >= 0 (got -1)"),
    (["overtake", "--seed", "x"], "argument --seed: must be an integer >= 0 (got 'x')"),
    (["access", "--duration", "abc"],
     "argument --duration: must be a finite number > 0 (got 'abc')"),
])
def test_numeric_flags_name_the_flag_and_the_range(argv, said, tmp_path, capsys):
    line = _argparse_error([*argv, "--out", str(tmp_path / "o")], capsys)
    assert line.endswith(f"error: {said}"), line
    assert "_positive_int" not in line and "_nonnegative_int" not in line


@pytest.mark.parametrize(("param", "said"), [
    ("v_min_kmh=200", "v_min_kmh must be in [0, 100] km/h, up to the main road's speed limit "
                      "(got 200 km/h)"),
    ("dv_self_max_kmh=-5", "dv_self_max_kmh must be > 0 km/h (got -5 km/h)"),
])
def test_param_ranges_are_said_in_the_users_unit(param, said, tmp_path, capsys):
    code = main(["access", "--engine", "gate", "--scenarios", "A", "--runs", "1", "--no-frame",
                 "--param", param, "--out", str(tmp_path / "o")])
    assert code == 2
    assert capsys.readouterr().err.strip() == f"momentum-highway access: error: {said}"


def test_sweep_param_range_is_said_in_km_h(tmp_path, capsys):
    code = main(["sweep", "--engine", "gate", "--scenarios", "A", "--runs", "1",
                 "--duration", "200", "--param", "v_min_kmh=50,200",
                 "--out", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("momentum-highway sweep: error: --param v_min_kmh=200: v_min_kmh "
                          "must be in [0, ") and err.endswith("(got 200 km/h)"), err
    assert "55.5" not in err


@pytest.mark.parametrize(("address", "why"), [
    ("notaurl", "missing port number in address 'notaurl'"),
    ("tcp://host:abc", "the port must be a number"),
    ("tcp://:8786", "no host"),
])
def test_a_malformed_scheduler_address_is_refused_at_once(address, why, tmp_path):
    import subprocess
    import sys
    import time

    pytest.importorskip("distributed")
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "momentum_highway.cli", "access", "--engine",
                           "gate", "--scenarios", "A", "--runs", "1", "--scheduler", address,
                           "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120)
    took = time.monotonic() - t0
    assert proc.returncode == 2
    # One line, no Client.__del__ traceback 20 s later.
    assert proc.stderr.strip().splitlines() == [
        f"momentum-highway access: error: --scheduler {address}: not a scheduler address "
        f"({why}); give one such as tcp://host:8786"], proc.stderr
    assert took < 15, took
    assert not (tmp_path / "o").exists()


def test_overtake_prints_a_short_summary_and_keeps_the_whole_json(tmp_path, capsys):
    out = tmp_path / "ot"
    assert main(["overtake", "--no-video", "--duration", "8", "--out", str(out)]) == 0
    printed = capsys.readouterr().out.strip().splitlines()
    assert len(printed) == 5 and "{" not in "".join(printed), printed
    assert printed[0].startswith("overtake hgv ahead, car behind (speed control on, highway "
                                 "engine)")
    assert "dv_self: peak " in printed[2] and "against a threshold of 23.2 km/h" in printed[2]
    summary = json.loads((out / "summary.json").read_text())
    assert {"max_dv_self_kmh", "dv_self_max_kmh", "risk_self", "figures"} <= set(summary)
    # Every key of the whole summary is documented, the threshold apart from the peak.
    from pathlib import Path

    text = (Path(__file__).parents[1] / "docs" / "guide" / "studies.md").read_text()
    section = text.split("## Overtake summary")[1].split("\n## ")[0]
    assert [key for key in summary if f"`{key}`" not in section] == []
    assert "**peak**" in section and "**thresholds**" in section


# --- packaging -------------------------------------------------------------------------------

def test_version_flag_prints_the_version(capsys):
    import momentum_highway

    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"momentum-highway {momentum_highway.__version__}"


def test_declared_ranges_are_the_checked_ones():
    import re
    import sys
    import types
    from pathlib import Path

    import momentum_highway

    root = Path(__file__).parents[1]
    text = (root / "pyproject.toml").read_text()
    for dist, (low, high) in momentum_highway.TESTED_VERSIONS.items():
        assert re.search(rf'"{dist}>={re.escape(low)},<{re.escape(high)}"', text), dist
    # noxfile's "oldest" session installs exactly those lower bounds.
    sys.modules.setdefault("nox", types.SimpleNamespace(session=lambda **_: (lambda f: f),
                                                        Session=object))
    namespace = {"__file__": str(root / "noxfile.py"), "__name__": "noxfile"}
    exec(compile((root / "noxfile.py").read_text(), "noxfile.py", "exec"), namespace)
    assert namespace["oldest_declared"]() == [
        f"{d}=={low}" for d, (low, _) in momentum_highway.TESTED_VERSIONS.items()]


@pytest.mark.parametrize(("installed", "warned"), [
    ("2.0.0", True), ("1.12.0", True), ("1.9.1", True), ("1.12.2", False), ("1.12.1", False)])
def test_an_untested_highway_env_warns_in_one_line_at_import(installed, warned):
    import subprocess
    import sys

    code = ("import importlib.metadata as m; real = m.version; "
            f"m.version = lambda d: {installed!r} if d == 'highway-env' else real(d); "
            "import momentum_highway")
    proc = subprocess.run([sys.executable, "-W", "default", "-c", code], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if "highway-env" in ln]
    if warned:
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert lines[0].endswith(
            f"UntestedVersionWarning: momentum_highway 0.1.0 is tested with highway-env "
            f">=1.12.1,<2, but highway-env {installed} is installed; its envs and wrappers may "
            "not work (pip install 'highway-env>=1.12.1,<2')")
    else:
        assert lines == []
