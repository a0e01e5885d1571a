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


@pytest.mark.parametrize("command", ["access", "overtake"])
def test_cli_negative_seed(command, tmp_path, capsys):
    # Refused by argparse, naming the flag (not the internal root_seed), exit status 2.
    args = QUICK if command == "access" else ["--no-video"]
    err = _cli_usage_error([command, *args, "--seed", "-1", "--out", str(tmp_path)], capsys)
    assert "argument --seed: must be an integer >= 0 (got -1)" in err
    assert "root_seed" not in err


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


# --- issue 14: frequencies, memory, unknown keys, conflicting flags, lists, controllers ------
# Each case crashed (ZeroDivisionError, MemoryError, AttributeError, ...) or was silently
# accepted on main 1cabc9f; now each is one ValueError line naming the parameter.

def _one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert "\n" not in msg.strip(), msg
    return msg


@pytest.mark.parametrize("env_id", ALL_IDS)
@pytest.mark.parametrize("config, name", [
    ({"simulation_frequency": 0}, "simulation_frequency"),
    ({"simulation_frequency": "15"}, "simulation_frequency"),
    ({"policy_frequency": 0}, "policy_frequency"),
    ({"simulation_frequency": 1, "policy_frequency": 5}, "policy_frequency"),  # time stood still
    ({"simulation_frequency": 15, "policy_frequency": 2}, "policy_frequency"),  # 7/15 s steps
    ({"control_period": True}, "control_period"),
    ({"control_period": float("nan")}, "control_period"),
])
def test_env_frequencies_refused(env_id, config, name):
    with pytest.raises(ValueError, match=name) as exc:
        _make_and_reset(env_id, config)
    _one_line(exc)


@pytest.mark.parametrize("env_id, key, value", [
    (OVERTAKE, "agent", "yes"), (ACCESS, "overlay", "no"), (COMBINED, "fast_neighbours", 0),
    (OVERTAKE, "show_trajectories", "no"), (ACCESS, "crash_removal_delay", "abc"),
    (COMBINED, "crash_removal_delay", -1), (OVERTAKE, "screen_width", 0),
    (ACCESS, "scaling", 0), (OVERTAKE, "lane_change_min_acc_gain", float("nan")),
    (OVERTAKE, "lanes", 10**6), (ACCESS, "main_lanes", 10**6), (COMBINED, "approach_lanes", 10**6),
    (OVERTAKE, "road_length", 10), (OVERTAKE, "leader", ["hgv"]), (ACCESS, "scenario", ""),
    (COMBINED, "dv_other_max", [1, 2]), (ACCESS, "duration", 0.3), (COMBINED, "duration", 10.5),
    (OVERTAKE, "duration", 0.5),
])
def test_env_values_that_crashed_or_passed(env_id, key, value):
    with pytest.raises(ValueError, match=key) as exc:
        _make_and_reset(env_id, {key: value})
    _one_line(exc)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_env_memory_is_estimated_and_refused_before_allocating(env_id):
    # main 1cabc9f: MemoryError "Unable to allocate 931. GiB" at reset (gate envs).
    with pytest.raises(ValueError, match="duration") as exc:
        _make_and_reset(env_id, {"duration": 1e12})
    msg = _one_line(exc)
    assert "GiB" in msg and "fits" in msg


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_env_unknown_key_warns_with_the_closest_known_key(env_id):
    from momentum_highway import UnknownConfigKeyWarning

    with pytest.warns(UnknownConfigKeyWarning, match="did you mean 'speed_control'"):
        env = gym.make(env_id, config={"speed_controll": False, "duration": 5})
    try:
        with pytest.warns(UnknownConfigKeyWarning, match="'dv_self_maxx'.*'dv_self_max'"):
            env.reset(seed=0, options={"config": {"dv_self_maxx": 1.0}})
    finally:
        env.close()


def test_env_known_keys_do_not_warn(recwarn):
    _make_and_reset(COMBINED, {"scenario": "B", "duration": 5, "radius": 200.0})
    assert not [w for w in recwarn if "unknown key" in str(w.message)]


@pytest.mark.parametrize("argv, words", [
    (["access", "--runs", "1", "--duration", "100.0001", "--jobs", "1", "--engine", "gate",
      "--no-frame"], ["duration", ">= 101 s", "100.0001"]),
    (["combined", "--runs", "1", "--duration", "150.5", "--jobs", "1", "--engine", "gate",
      "--no-frame"], ["duration", "whole number"]),
    (["access", "--runs", "1", "--duration", "1e12", "--jobs", "1", "--engine", "gate",
      "--no-frame"], ["duration", "GiB"]),
    (["access", "--runs", str(10**9), "--duration", "150", "--jobs", "1", "--engine", "gate",
      "--no-frame"], ["--runs", "GiB"]),
    (["access", "--scenarios", "A,,B", *QUICK], ["scenarios", "empty item"]),
    (["overtake", "--duration", "2", "--no-video", "--video", "x.gif"], ["--video", "--no-video"]),
    (["overtake", "--duration", "2", "--no-video", "--videos"], ["--videos", "--all"]),
    (["overtake", "--all", "--duration", "2", "--leader", "motorcycle"], ["--leader", "--all"]),
    (["overtake", "--all", "--duration", "2", "--video", "x.gif"], ["--video", "--all"]),
    (["overtake", "--duration", "2", "--no-video", "--jobs", "2"], ["--jobs", "--all"]),
    (["overtake", "--all", "--videos", "--no-video", "--duration", "2"], ["--videos", "conflict"]),
    (["overtake", "--duration", "0.5", "--no-video"], ["duration", "control period"]),
    (["overtake", "--duration", "1e12", "--no-video"], ["duration", "GiB"]),
    (["overtake", "--duration", "2", "--no-video", "--trajectories", "--engine", "batch"],
     ["--trajectories", "batch"]),
    (["robustness", "--options", "compliance,compliance", "--runs", "1", "--duration", "150",
      "--jobs", "1", "--engine", "gate"], ["--options", "twice"]),
    (["robustness", "--options", "compliance", "--runs", "1", "--duration", "1e12",
      "--jobs", "1", "--engine", "gate"], ["duration", "GiB"]),
    (["validate-engines", "--engines", "highway,,gate", "--study", "access", "--runs", "1",
      "--duration", "150", "--jobs", "1"], ["--engines", "empty item"]),
    (["sweep", "--study", "access", "--param", "dv_self_max_kmh=15,,30", "--scenarios", "A",
      "--runs", "1", "--duration", "150", "--jobs", "1", "--engine", "gate"],
     ["dv_self_max_kmh", "empty item"]),
    (["sweep", "--study", "combined", "--param", "main_lanes=1000", "--scenarios", "D",
      "--runs", "1", "--duration", "150", "--jobs", "1", "--engine", "gate"],
     ["main_lanes", "16"]),
    (["sweep", "--study", "access", "--scenarios", "A", "--runs", "1", "--duration", "150",
      "--jobs", "1", "--engine", "gate",
      *[a for k in ("radius", "reference_veh_per_min", "v_min_kmh") for a in
        ("--param", f"{k}=" + ",".join(str(1 + i / 100) for i in range(1000)))]],
     ["grid", "GiB"]),
])
def test_cli_refuses_before_any_run(argv, words, tmp_path, capsys):
    out = tmp_path / "out"
    err = _cli_value_error([*argv, "--out", str(out)], capsys)
    for word in words:
        assert word in err, err
    assert not (out / "runs").exists() and not (out / "summary.json").exists()


def _controller(**kw):
    from momentum_highway.controllers.access import ErgodicAccessController
    from momentum_highway.scenarios import ACCESS_CONTROL_PAPER

    ctl = ErgodicAccessController.from_config(ACCESS_CONTROL_PAPER)
    args = {"reference": 9.0, "controller": ctl.controller, "filter": ctl.filter,
            "classes": ctl.classes, "admissions": ctl.admissions, **kw}
    return ErgodicAccessController(**args)


def _batched():
    from momentum_highway.controllers.access import ErgodicAccessController
    from momentum_highway.scenarios import ACCESS_CONTROL_PAPER

    return ErgodicAccessController.from_config(ACCESS_CONTROL_PAPER, 2)


def _api_cases():
    import numpy as np

    from momentum_highway.controllers.access import (
        LogisticAdmission,
        LTIController,
        MovingAverageFilter,
    )
    from momentum_highway.controllers.speed import MomentumSpeedController, ahead_set
    from momentum_highway.experiments.robustness import sweep_tasks as robustness_tasks
    from momentum_highway.experiments.sweep import sweep_points
    from momentum_highway.metrics import ExposureTracker, exceedance, exposure
    from momentum_highway.physics import MomentumClasses, class_names, reference_speed
    from momentum_highway.scenarios import (
        AccessControlConfig,
        CombinedScenario,
        LogisticParams,
        OvertakeScenario,
        SpeedControlConfig,
    )
    from momentum_highway.trajectories import TrajectoryRecorder

    rng = np.random.default_rng(0)
    speed = MomentumSpeedController(6.44, 8.57)
    ok = ([0.0, 10.0], [0, 0], [30.0, 20.0], [1.0, 1.0], [36.0, 36.0])
    return [
        ("admissions", lambda: _controller(admissions=[0.5, 0.5, 0.5])),
        ("admissions", lambda: _controller(admissions=None)),
        ("classes", lambda: _controller(classes=[1e4, 1e5])),
        ("controller", lambda: _controller(controller=object())),
        ("filter", lambda: _controller(filter=3)),
        ("rng", lambda: _controller().step(np.array([1e3]), 42)),
        ("rng", lambda: _batched().step([[1e3], [1e3]], [1, 2])),
        ("run_index", lambda: _batched().step([1e3], rng, run_index=5)),
        ("run_index", lambda: _batched().step([1e3], rng, run_index="0")),
        ("valid", lambda: _batched().step_batch(np.ones((2, 1)), np.full((2, 1), 0.5),
                                                np.full((2, 1), 0.1))),
        ("rng_uniforms", lambda: _batched().step_batch(np.ones((2, 1)), np.ones((2, 1), bool),
                                                       np.full((2, 1), np.nan))),
        ("rho_max", lambda: _batched().step_batch([["a"], ["b"]], np.ones((2, 1), bool),
                                                  np.full((2, 1), 0.1))),
        ("lam", lambda: LogisticAdmission(0.1, 0.1, [1, 2], 0)),
        ("delta_l", lambda: LogisticAdmission([0.1, 0.2], 0.1, 1, 0)),
        ("params", lambda: LogisticAdmission.from_params(42)),
        ("pi", lambda: LogisticAdmission(0.1, 0.1, 1, 0).probability("abc")),
        ("batch_shape", lambda: LTIController([1], [1, -0.5], batch_shape=2.5)),
        ("GiB", lambda: LTIController([1, 2, 3], [1, -0.5], batch_shape=(10**6, 10**6))),
        ("window", lambda: MovingAverageFilter(10**10)),
        ("dv_self_max", lambda: MomentumSpeedController([1, 2], 1)),
        ("cfg", lambda: MomentumSpeedController.from_config({})),
        ("position, road, speed, mass", lambda: speed.reference_speeds(
            [0, 10, 20], [0, 0], [30, 20, 10], [1, 1, 1], [36, 36, 36])),
        ("vehicle axis", lambda: speed.reference_speeds(0.0, 0, 30.0, 1.0, 36.0)),
        ("road", lambda: speed.reference_speeds(ok[0], [0, np.nan], *ok[2:])),
        ("v_max", lambda: speed.reference_speeds(*ok[:4], [36.0, 36.0, 36.0])),
        ("in_set", lambda: speed.reference_speeds(*ok, in_set=np.ones((3, 3), bool))),
        ("radius", lambda: ahead_set([0, 10], [0, 0], [30, 20], "x")),
        ("radius", lambda: exposure(*ok[:4], radius=float("nan"))),
        ("dt", lambda: exceedance([1.0], 0.5, float("nan"))),
        ("registered", lambda: ExposureTracker(1.0, 1.0).update(0, 1, [5], [True], [1], [1])),
        ("v_j", lambda: reference_speed(float("-inf"), 1, 1, 0, 30, 6, 8)),
        ("v_j", lambda: reference_speed("abc", 1, 1, 0, 30, 6, 8)),
        ("boundaries", lambda: MomentumClasses([[1, 2], [3, 4]])),
        ("n", lambda: class_names(-1)),
        ("delta_l", lambda: LogisticParams(float("nan"), 0.1, 1.0, 0.0)),
        ("beta", lambda: AccessControlConfig(reference_veh_per_min=9.0, beta=1.0)),
        ("filter_window", lambda: AccessControlConfig(reference_veh_per_min=9.0,
                                                      filter_window=0)),
        ("dv_self_max", lambda: SpeedControlConfig(dv_self_max=[1, 2])),
        ("duration", lambda: OvertakeScenario(duration=-1)),
        ("lanes", lambda: OvertakeScenario(lanes=1)),
        ("duration", lambda: CombinedScenario("X", True, True, duration=-5)),
        ("ids", lambda: TrajectoryRecorder().record(0.0, "abc", "a", 1, "r", 0, 1, 1, 0, 0)),
        ("compliance", lambda: robustness_tasks("combined", "D", {"compliance": []}, 1, 150.0,
                                                0, "gate")),
        ("compliance", lambda: robustness_tasks("combined", "D", {"compliance": [0.5, 0.5]}, 1,
                                                150.0, 0, "gate")),
        ("radius", lambda: sweep_points("access", {"radius": [200.0, 200.0]}, ["A"])),
    ]


@pytest.mark.parametrize("k", range(len(_api_cases())))
def test_controllers_and_physics_refuse_bad_input_with_one_line(k):
    name, call = _api_cases()[k]
    with pytest.raises(ValueError, match=name) as exc:
        call()
    _one_line(exc)
