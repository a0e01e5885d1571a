"""Bad input stops early, with a message that names the parameter and its allowed range.

Everything here runs for real: the CLI through its entry function, the envs through
``gym.make``, the presets and the experiment API as a user calls them. Nothing is mocked,
and no episode runs for more than a few simulated seconds.
"""

from __future__ import annotations

import gymnasium as gym
import pytest

import momentum_highway  # noqa: F401  (registers the envs)
from momentum_highway.cli import main
from momentum_highway.experiments.access import run_access_study
from momentum_highway.scenarios import (
    ACCESS_SCENARIOS,
    GATE_OVERRIDES,
    OVERTAKE_PRESET,
    resolve_gate_setup,
)
from momentum_highway.vehicles import OVERTAKE_FOLLOWERS

OVERTAKE = "momentum-overtake-v0"
ACCESS = "momentum-access-v0"
COMBINED = "momentum-combined-v0"
ALL_IDS = (OVERTAKE, ACCESS, COMBINED)
GATE_IDS = (ACCESS, COMBINED)
# One short run on the traffic-free engine: should a check be missing, the run stays fast.
QUICK = ("--runs", "1", "--duration", "150", "--jobs", "1", "--engine", "gate", "--no-frame")


# --- helpers -------------------------------------------------------------------------------

def _make_and_reset(env_id: str, config: dict) -> None:
    """gym.make + reset(seed=0); the env is closed whatever happens."""
    env = None
    try:
        env = gym.make(env_id, config=config)
        env.reset(seed=0)
    finally:
        if env is not None:
            env.close()


def _assert_refused(env_id: str, config: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        _make_and_reset(env_id, config)


def _cli_value_error(argv: list[str], capsys) -> str:
    """Run the CLI on ``argv``; it must return 2 with a one-line error and no traceback."""
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, f"exit code {code} for {argv}; stderr: {err!r}"
    assert f"momentum-highway {argv[0]}: error:" in err
    assert "Traceback" not in err
    return err


def _cli_usage_error(argv: list[str], capsys) -> str:
    """Run the CLI on ``argv``; argparse must refuse it with exit status 2."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2, f"exit code {exc.value.code} for {argv}; stderr: {err!r}"
    assert "Traceback" not in err
    return err


# --- CLI -----------------------------------------------------------------------------------

@pytest.mark.parametrize("value", ["-5", "0"])
def test_cli_overtake_duration_must_be_positive(value, tmp_path, capsys):
    out = tmp_path / "ot"
    err = _cli_usage_error(["overtake", "--duration", value, "--out", str(out)], capsys)
    assert "--duration" in err
    assert "> 0" in err
    assert not (out / "summary.json").exists()


def test_cli_access_runs_zero(tmp_path, capsys):
    err = _cli_usage_error(["access", "--runs", "0", "--out", str(tmp_path)], capsys)
    assert "--runs" in err
    assert ">= 1" in err
    assert not (tmp_path / "summary.json").exists()


def test_cli_combined_runs_negative(capsys):
    err = _cli_usage_error(["combined", "--runs", "-1"], capsys)
    assert "--runs" in err
    assert ">= 1" in err


def test_cli_access_jobs_zero(tmp_path, capsys):
    err = _cli_usage_error(["access", "--jobs", "0", "--out", str(tmp_path)], capsys)
    assert "--jobs" in err
    assert ">= 1" in err


def test_cli_out_that_cannot_be_created(tmp_path, capsys):
    blocker = tmp_path / "file.txt"
    blocker.write_text("a regular file, not a folder\n")
    err = _cli_value_error(["access", *QUICK, "--out", str(blocker / "sub")], capsys)
    assert "--out" in err
    assert "cannot be created" in err
    assert blocker.read_text() == "a regular file, not a folder\n"


def test_cli_out_is_a_file(tmp_path, capsys):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    err = _cli_value_error(["access", *QUICK, "--out", str(blocker)], capsys)
    assert "--out" in err
    assert blocker.read_text() == "x"


def test_cli_unknown_engine(tmp_path, capsys):
    err = _cli_value_error(["access", "--runs", "1", "--duration", "150", "--jobs", "1",
                            "--no-frame", "--engine", "nope", "--out", str(tmp_path)], capsys)
    assert "engine" in err
    assert "'nope'" in err
    assert "highway" in err and "gate" in err  # the allowed engines are listed
    assert not (tmp_path / "runs").exists()


def test_cli_overtake_unknown_engine(tmp_path, capsys):
    err = _cli_value_error(["overtake", "--engine", "nope", "--duration", "2", "--no-video",
                            "--out", str(tmp_path)], capsys)
    assert "engine" in err
    assert "highway" in err
    assert not (tmp_path / "summary.json").exists()


def test_cli_combined_unknown_scenario(tmp_path, capsys):
    err = _cli_value_error(["combined", "--scenarios", "A,Z", *QUICK, "--out", str(tmp_path)],
                           capsys)
    assert "scenario" in err
    assert "Z" in err
    assert "A,B,C,D,E,F" in err  # the allowed names
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("value, words", [("D", ["D", "A,B,C"]), ("", ["no scenario", "A,B,C"]),
                                          ("A,A", ["twice"])])
def test_cli_access_bad_scenarios(value, words, tmp_path, capsys):
    err = _cli_value_error(["access", "--scenarios", value, *QUICK, "--out", str(tmp_path)],
                           capsys)
    assert "scenario" in err
    for word in words:
        assert word in err
    assert not (tmp_path / "runs").exists()


def test_cli_duration_shorter_than_the_warmup(tmp_path, capsys):
    # The studies analyse after a 100 s warm-up: a shorter run is refused up front.
    err = _cli_value_error(["access", "--runs", "1", "--duration", "50", "--jobs", "1",
                            "--engine", "gate", "--no-frame", "--out", str(tmp_path)], capsys)
    assert "duration" in err
    assert "100" in err
    assert not (tmp_path / "runs").exists()


def test_cli_negative_seed(tmp_path, capsys):
    err = _cli_value_error(["access", *QUICK, "--seed", "-1", "--out", str(tmp_path)], capsys)
    assert "seed" in err
    assert ">= 0" in err


@pytest.mark.parametrize("flag, value", [("--duration", "abc"), ("--duration", "inf"),
                                         ("--runs", "1.5"), ("--jobs", "-2")])
def test_cli_study_flags_type_errors(flag, value, tmp_path, capsys):
    err = _cli_usage_error(["combined", flag, value, "--out", str(tmp_path)], capsys)
    assert flag in err


def test_cli_overtake_video_extension(tmp_path, capsys):
    err = _cli_value_error(["overtake", "--duration", "1", "--video", str(tmp_path / "v.avi"),
                            "--out", str(tmp_path)], capsys)
    assert "video" in err
    assert ".mp4" in err and ".gif" in err


# --- env configs -----------------------------------------------------------------------------

@pytest.mark.parametrize("duration", [0, -1])
@pytest.mark.parametrize("env_id", ALL_IDS)
def test_env_duration_must_be_positive(env_id, duration):
    _assert_refused(env_id, {"duration": duration}, "duration")


def test_overtake_initial_gap_negative():
    _assert_refused(OVERTAKE, {"initial_gap": -10}, "initial_gap")


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_env_speed_control_must_be_bool(env_id):
    _assert_refused(env_id, {"speed_control": "yes"}, "speed_control")


@pytest.mark.parametrize("env_id", GATE_IDS)
def test_gate_access_control_must_be_bool(env_id):
    _assert_refused(env_id, {"access_control": "no"}, "access_control")


@pytest.mark.parametrize("env_id", GATE_IDS)
def test_gate_arrival_probability_in_unit_interval(env_id):
    _assert_refused(env_id, {"arrival_probability": 1.5}, "arrival_probability")


@pytest.mark.parametrize("env_id", GATE_IDS)
@pytest.mark.parametrize("gate", [500, "middle", -1])
def test_gate_position_refused(env_id, gate):
    _assert_refused(env_id, {"gate_position": gate}, "gate_position")


@pytest.mark.parametrize("env_id", GATE_IDS)
def test_gate_approach_lanes_at_least_one(env_id):
    _assert_refused(env_id, {"approach_lanes": 0}, "approach_lanes")


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_env_dv_self_max_must_be_positive(env_id):
    _assert_refused(env_id, {"dv_self_max": -1}, "dv_self_max")


@pytest.mark.parametrize("env_id", GATE_IDS)
def test_gate_unknown_scenario(env_id):
    with pytest.raises(ValueError, match="scenario") as exc:
        _make_and_reset(env_id, {"scenario": "Z"})
    assert "'Z'" in str(exc.value)
    assert "'A'" in str(exc.value)  # the allowed names are listed


@pytest.mark.parametrize("key, value", [("leader", "bus"), ("follower", "bicycle")])
def test_overtake_unknown_vehicle(key, value):
    with pytest.raises(ValueError, match=key) as exc:
        _make_and_reset(OVERTAKE, {key: value})
    assert repr(value) in str(exc.value)


def test_error_message_names_allowed_range():
    with pytest.raises(ValueError, match=r"arrival_probability must be in \[0\.0, 1\.0\]"):
        _make_and_reset(ACCESS, {"arrival_probability": 1.5})
    with pytest.raises(ValueError, match=r"duration must be > 0"):
        _make_and_reset(COMBINED, {"duration": -1})


@pytest.mark.parametrize("env_id, key, value", [
    (OVERTAKE, "duration", "abc"),
    (ACCESS, "duration", "abc"),
    (ACCESS, "arrival_probability", "half"),
    (COMBINED, "approach_lanes", "two"),
    (COMBINED, "dv_self_max", "x"),
    (OVERTAKE, "radius", "far"),
])
def test_env_non_numeric_value_names_the_parameter(env_id, key, value):
    _assert_refused(env_id, {key: value}, key)


@pytest.mark.parametrize("env_id", GATE_IDS)
def test_gate_position_bool_refused(env_id):
    # True is not a distance: it must not silently mean a gate 1 m before the split.
    _assert_refused(env_id, {"gate_position": True}, "gate_position")


@pytest.mark.parametrize("env_id, key, value", [
    (OVERTAKE, "duration", float("nan")),
    (ACCESS, "duration", float("inf")),
    (COMBINED, "approach_lanes", 1.5),
    (ACCESS, "main_lanes", 0),
    (ACCESS, "arrival_probability", -0.1),
    (COMBINED, "v_min", -1),
    (OVERTAKE, "v_min", 50),
    (OVERTAKE, "lanes", 1),
    (OVERTAKE, "follower_lane", "middle"),
    (OVERTAKE, "initial_gap", 1e6),
    (OVERTAKE, "speed_control", None),
    (COMBINED, "access_control", 0),
])
def test_env_more_bad_values(env_id, key, value):
    _assert_refused(env_id, {key: value}, key)


# --- reconfigure through reset ---------------------------------------------------------------

def test_combined_reconfigure_through_reset():
    env = gym.make(COMBINED, config={"scenario": "B", "duration": 20})
    try:
        env.reset(seed=0)
        u = env.unwrapped
        assert u.speed_enabled is True and u.access_enabled is False  # B: speed only
        for _ in range(3):
            env.step(0)

        env.reset(seed=0, options={"config": {"scenario": "A"}})
        u = env.unwrapped
        assert u.config["scenario"] == "A"
        assert u.speed_enabled is False
        assert u.access_enabled is False
        assert u.duration == 20.0
        # Resolved values are never written back into config.
        assert u.config["speed_control"] is None
        assert u.config["access_control"] is None
        assert u.config["arrival_probability"] is None
        assert u.config["duration"] == 20  # the user's value, still as given
        for _ in range(3):
            _, _, terminated, truncated, info = env.step(0)
            assert not terminated and not truncated
        assert info["time"] == pytest.approx(3.0)

        env.reset(seed=0, options={"config": {"scenario": "D"}})
        u = env.unwrapped
        assert u.speed_enabled is True
        assert u.access_enabled is True
        assert u.access is not None
        assert u.config["speed_control"] is None
        assert u.config["access_control"] is None
        for _ in range(3):
            env.step(0)
        assert u.time == pytest.approx(3.0)
    finally:
        env.close()


def test_gate_default_duration_never_written_into_config():
    env = gym.make(COMBINED, config={"scenario": "A"})
    try:
        env.reset(seed=0)
        assert env.unwrapped.config["duration"] is None
        assert env.unwrapped.config["speed_control"] is None
        assert env.unwrapped.duration == 3600.0  # the preset's
    finally:
        env.close()


def test_reconfigure_to_bad_value_through_reset_is_refused():
    env = gym.make(COMBINED, config={"scenario": "A", "duration": 5})
    try:
        env.reset(seed=0)
        with pytest.raises(ValueError, match="scenario"):
            env.reset(seed=0, options={"config": {"scenario": "Q"}})
    finally:
        env.close()


def test_overtake_reconfigure_follower_through_reset():
    env = gym.make(OVERTAKE, config={"duration": 3})
    try:
        env.reset(seed=0)
        assert env.unwrapped.follower.kind == OVERTAKE_FOLLOWERS["car"].name
        env.reset(seed=0, options={"config": {"follower": "motorcycle"}})
        assert env.unwrapped.follower.kind == OVERTAKE_FOLLOWERS["motorcycle"].name
        assert env.unwrapped.follower.mass == pytest.approx(OVERTAKE_FOLLOWERS["motorcycle"].mass)
        for _ in range(2):
            env.step(0)
    finally:
        env.close()


# --- presets as the only source of numbers --------------------------------------------------

def test_overtake_defaults_are_the_preset():
    env = gym.make(OVERTAKE)
    try:
        cfg = env.unwrapped.config
        assert cfg["duration"] == OVERTAKE_PRESET.duration
        assert cfg["v_max"] == OVERTAKE_PRESET.v_max
        assert cfg["v_min"] == OVERTAKE_PRESET.v_min
        assert cfg["dv_self_max"] == OVERTAKE_PRESET.speed.dv_self_max
        assert cfg["radius"] == OVERTAKE_PRESET.speed.radius
        env.reset(seed=0)
        u = env.unwrapped
        assert u.duration == OVERTAKE_PRESET.duration
        assert u.v_max == OVERTAKE_PRESET.v_max
        assert u.v_min == OVERTAKE_PRESET.v_min
        assert u.dv_self_max == OVERTAKE_PRESET.speed.dv_self_max
        assert u.dv_other_max == OVERTAKE_PRESET.speed.dv_other_max
        assert u.radius == OVERTAKE_PRESET.speed.radius
        assert u.speed_enabled is OVERTAKE_PRESET.speed_control
    finally:
        env.close()


def test_access_defaults_are_the_preset():
    preset = ACCESS_SCENARIOS["C"]
    net = preset.network
    env = gym.make(ACCESS)
    try:
        env.reset(seed=0)
        u = env.unwrapped
        assert u.arrival_probability == preset.arrival_probability
        assert u.gate_x == net.approach_length - net.gate_to_split
        assert u.duration == preset.duration
        assert u.access_enabled is preset.access_control
        assert u.speed_enabled is preset.speed_control
        assert u.network_cfg.approach_lanes == net.approach_lanes
    finally:
        env.close()


def test_access_override_is_used_not_the_preset():
    env = gym.make(ACCESS, config={"scenario": "A", "gate_position": 50.0,
                                   "arrival_probability": 0.25, "duration": 4})
    try:
        env.reset(seed=0)
        u = env.unwrapped
        assert u.arrival_probability == 0.25
        assert u.gate_x == ACCESS_SCENARIOS["A"].network.approach_length - 50.0
        for _ in range(2):
            env.step(0)
    finally:
        env.close()


# --- resolve_gate_setup ----------------------------------------------------------------------

def test_resolve_gate_setup_unknown_override_names_allowed_keys():
    with pytest.raises(ValueError, match="unknown override") as exc:
        resolve_gate_setup("access", "A", {"gate_positon": 10.0})
    msg = str(exc.value)
    assert "gate_positon" in msg
    for key in GATE_OVERRIDES:
        assert key in msg


@pytest.mark.parametrize("warmup", [10.0, 20.0])
def test_resolve_gate_setup_warmup_must_be_below_duration(warmup):
    with pytest.raises(ValueError, match="warmup") as exc:
        resolve_gate_setup("access", "A", duration=10.0, warmup=warmup)
    assert "duration" in str(exc.value)


def test_resolve_gate_setup_negative_warmup():
    with pytest.raises(ValueError, match="warmup"):
        resolve_gate_setup("combined", "A", duration=10.0, warmup=-1.0)


@pytest.mark.parametrize("duration", [0.0, -5.0])
def test_resolve_gate_setup_duration_positive(duration):
    with pytest.raises(ValueError, match="duration"):
        resolve_gate_setup("access", "A", duration=duration, warmup=0.0)


def test_resolve_gate_setup_unknown_study_and_scenario():
    with pytest.raises(ValueError, match="study"):
        resolve_gate_setup("nope", "A")
    with pytest.raises(ValueError, match="scenario"):
        resolve_gate_setup("access", "F")


# --- experiment API --------------------------------------------------------------------------

@pytest.mark.parametrize("runs", [0, -3])
def test_run_access_study_runs_must_be_positive(runs, tmp_path):
    with pytest.raises(ValueError, match="runs"):
        run_access_study(tmp_path, ["A"], runs=runs, duration=2.0, jobs=1, progress=False,
                         render_frame=False)
    assert not (tmp_path / "runs").exists()
    assert not (tmp_path / "summary.json").exists()


def test_run_access_study_unknown_engine(tmp_path):
    with pytest.raises(ValueError, match="engine"):
        run_access_study(tmp_path, ["A"], runs=1, duration=2.0, jobs=1, engine="nope",
                         progress=False, render_frame=False)
    assert not (tmp_path / "summary.json").exists()


def test_run_access_study_non_numeric_duration(tmp_path):
    with pytest.raises(ValueError, match="duration"):
        run_access_study(tmp_path, ["A"], runs=1, duration="abc", jobs=1, engine="gate",
                         progress=False, render_frame=False)
    assert not (tmp_path / "summary.json").exists()
