"""``evaluate`` and ``train`` refuse what they cannot run before the first episode or step:
one line naming the flag or key and what is allowed, exit code 2, nothing in ``--out``; an
episode that fails later stops the command in one line, unless ``--keep-going``; our envs'
observation configs (issue 25)."""

from __future__ import annotations

import json
import sys
import warnings

import gymnasium as gym
import pytest

from momentum_highway.cli import main

SHORT = '{"duration": 5, "vehicles_count": 8}'

POLICIES = '''
import numpy as np

def ninety_nine(obs):
    return 99

def nan(obs):
    return float("nan")

def array(obs):
    return np.array([1, 2])

def raises(obs):
    raise RuntimeError("my policy broke")

def none(obs):
    return None

def one_point_seven(obs):
    return 1.7

def two_args(obs, other):
    return 1

def idle(obs):
    return 1

class Policy:
    pass

STEPS = [0]

def breaks_at_step_3(obs):
    STEPS[0] += 1
    if STEPS[0] % 5 == 4:
        raise RuntimeError("broke at step 3")
    return 1

def accelerate_too_much(obs):
    return np.array([5.0, 0.0])
'''


@pytest.fixture(scope="module")
def policies(tmp_path_factory):
    folder = tmp_path_factory.mktemp("policies")
    (folder / "issue25_policies.py").write_text(POLICIES)
    sys.path.insert(0, str(folder))
    yield folder
    sys.path.remove(str(folder))
    sys.modules.pop("issue25_policies", None)


@pytest.fixture(scope="module")
def dqn_model(tmp_path_factory):
    """A tiny DQN model file on highway-fast-v0 with its default Kinematics observation."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import DQN

    from momentum_highway.rl.envs import EnvOptions, make_env

    path = tmp_path_factory.mktemp("model") / "dqn.zip"
    env = make_env(EnvOptions(config=json.loads(SHORT)))
    model = DQN("MlpPolicy", env, learning_starts=8, buffer_size=100, seed=0, device="cpu")
    model.learn(16)
    model.save(path)
    env.close()
    return path


def _refused(capsys, out, argv, *needles):
    """main(argv) exits 2 with one line holding every needle, and leaves no --out."""
    code = main([*argv, "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert "\n" not in err, err
    for needle in needles:
        assert needle in err, err
    assert "_positive_int" not in err and "Traceback" not in err
    assert not out.exists(), list(out.iterdir())
    return err


def _evaluate(*extra):
    return ["evaluate", "--episodes", "2", "--config", SHORT, *extra]


@pytest.mark.parametrize(("target", "needles"), [
    ("ninety_nine", ("returned 99, out of range", "[0, 4]", "IDLE")),
    ("nan", ("returned nan", "not a whole number")),
    ("array", ("array of shape (2,)", "Discrete(5)")),
    ("raises", ("raised on the first observation", "my policy broke")),
    ("none", ("returned None",)),
    ("one_point_seven", ("returned 1.7", "not a whole number")),
    ("two_args", ("cannot be called with one observation",)),
    ("Policy", ("is a class",)),
])
def test_callable_policies_checked_on_the_first_observation(policies, tmp_path, capsys,
                                                            target, needles):
    _refused(capsys, tmp_path / "o", _evaluate("--policy", f"issue25_policies:{target}"),
             "--policy", *needles)


@pytest.mark.parametrize("spec", ["os:system", "json:dumps", "builtins:print"])
def test_standard_library_functions_are_not_policies(tmp_path, capsys, spec):
    _refused(capsys, tmp_path / "o", _evaluate("--policy", spec), "--policy",
             "standard library")


def test_continuous_action_out_of_range(policies, tmp_path, capsys):
    cfg = '{"duration": 5, "vehicles_count": 8, "action": {"type": "ContinuousAction"}}'
    _refused(capsys, tmp_path / "o", ["evaluate", "--episodes", "1", "--config", cfg,
                                      "--policy", "issue25_policies:accelerate_too_much"],
             "--policy", "outside the action space's range")


def test_models_checked_against_spec_file_and_env(dqn_model, tmp_path, capsys):
    _refused(capsys, tmp_path / "a", _evaluate("--policy", f"sb3:ppo:{dqn_model}"),
             "--policy", "holds a DQN model", f"sb3:dqn:{dqn_model}")
    bad = tmp_path / "corrupt.zip"
    bad.write_bytes(dqn_model.read_bytes()[:300])
    _refused(capsys, tmp_path / "b", _evaluate("--policy", f"sb3:dqn:{bad}"),
             "--policy", "not a Stable-Baselines3 model file")
    grid = '{"duration": 5, "observation": {"type": "OccupancyGrid"}}'
    _refused(capsys, tmp_path / "c", ["evaluate", "--episodes", "1", "--config", grid,
                                      "--policy", f"sb3:dqn:{dqn_model}"],
             "--policy", "trained on observations", "(5, 5)", "(4, 11, 11)")


@pytest.mark.parametrize(("argv", "needles"), [
    (["--config", '{"duration": "abc"}'], ("'duration'", "finite number", '"abc"')),
    (["--config", '{"policy_frequency": 0}'], ("'policy_frequency'", "(0, simulation_frequency",
                                               "Hz")),
    (["--config", '{"policy_frequency": 100}'], ("'policy_frequency'",)),
    (["--config", '{"lanes_count": 0}'], ("'lanes_count'", "integer >= 1")),
    (["--config", '{"lanes_count": 2.5}'], ("'lanes_count'", "integer >= 1")),
    (["--config", '{"durration": 5}'], ("'durration'", "did you mean 'duration'")),
    (["--config", '{"observation": {"type": "Nope"}}'], ("'observation'", "Kinematics")),
    (["--env", "CartPole-v1"], ("--env CartPole-v1 is not a highway-env task",)),
    (["--env", "momentum-access-v0"], ("--env momentum-access-v0 has no ego vehicle",)),
    (["--env", "momentum-combined-v0"], ("--env momentum-combined-v0 has no ego vehicle",)),
    (["--env", "parking-v0", "--policy", "idm"], ("--policy idm", "parking-v0")),
    (["--env", "momentum-overtake-v0", "--config", '{"observation": {"type": "MomentumGate"}}'],
     ("observation 'type' must be one of", "gate envs")),
    (["--episodes", "1000000000"], ("--episodes 1000000000", "GiB", "episodes fit")),
])
def test_evaluate_refusals(tmp_path, capsys, argv, needles):
    if "--policy" not in argv:
        argv = [*argv, "--policy", "random"]
    if "--config" not in argv:
        argv = ["--config", '{"duration": 3}', *argv]
    episodes = [] if "--episodes" in argv else ["--episodes", "1"]
    _refused(capsys, tmp_path / "o", ["evaluate", *episodes, *argv], *needles)


@pytest.mark.parametrize(("flag", "value", "needle"), [
    ("--compliance", "1.5", "in [0, 1]"), ("--compliance", "abc", "in [0, 1]"),
    ("--risk-weight", "-1", "in [0, inf)"), ("--shield-tolerance", "nan", "in [0, inf)"),
])
def test_evaluate_float_flags_name_their_range(tmp_path, capsys, flag, value, needle):
    out = tmp_path / "o"
    with pytest.raises(SystemExit) as stop:
        main(["evaluate", "--episodes", "1", flag, value, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert stop.value.code == 2 and f"argument {flag}: must be a number {needle}" in err
    assert repr(value) in err and not out.exists()


def test_help_names_only_envs_it_supports():
    from momentum_highway.cli import build_parser

    sub = build_parser()._subparsers._group_actions[0].choices["evaluate"]
    text = next(a.help for a in sub._actions if a.dest == "env")
    assert "momentum-overtake-v0" in text and "gate envs have no ego" in text
    assert "one of ours" not in text


@pytest.mark.parametrize(("env_id", "config"), [
    pytest.param("lane-keeping-v0", '{"simulation_frequency": 10}', marks=pytest.mark.slow),
    ("momentum-overtake-v0", '{"duration": 2}')])
def test_envs_the_help_names_run(tmp_path, env_id, config):
    # lane-keeping-v0 takes no render_mode argument, and has no duration (200 steps)
    code = main(["evaluate", "--env", env_id, "--policy", "random", "--episodes", "1",
                 "--config", config, "--out", str(tmp_path / "o")])
    assert code == 0
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["episodes"] == 1


def test_grayscale_observation_from_json_lists(tmp_path):
    cfg = {"duration": 2, "vehicles_count": 5, "observation": {
        "type": "GrayscaleObservation", "observation_shape": [64, 32], "stack_size": 2,
        "weights": [0.2989, 0.587, 0.114]}}
    assert main(["evaluate", "--policy", "random", "--episodes", "1", "--config",
                 json.dumps(cfg), "--out", str(tmp_path / "o")]) == 0


def test_a_failing_episode_stops_the_command_and_keep_going_counts_it(policies, tmp_path,
                                                                     capsys):
    argv = ["evaluate", "--episodes", "3", "--config", '{"duration": 5}', "--policy",
            "issue25_policies:breaks_at_step_3"]
    # Steps 1-3 of the probe pass; the first episode breaks at its 4th call.
    sys.modules.pop("issue25_policies", None)
    code = main([*argv, "--out", str(tmp_path / "a")])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert code == 1
    assert "episode 0" in err and "issue25_policies:breaks_at_step_3" in err \
        and "broke at step 3" in err
    assert not (tmp_path / "a" / "summary.json").exists()
    assert not (tmp_path / "a" / "evaluation.png").exists()
    sys.modules.pop("issue25_policies", None)
    code = main([*argv, "--keep-going", "--out", str(tmp_path / "b")])
    captured = capsys.readouterr()
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert code == 1 and summary["n_failed"] >= 1
    assert summary["n_failed"] + summary["episodes"] == 3
    assert any("broke at step 3" in reason for reason in summary["failures"])
    assert f"{summary['n_failed']} of 3 episodes failed" in captured.err


def test_evaluate_seed_beyond_64_bits_is_fine(tmp_path):
    assert main(["evaluate", "--policy", "random", "--episodes", "1", "--config",
                 '{"duration": 2}', "--seed", str(2**70), "--out", str(tmp_path / "o")]) == 0


# --------------------------------------------------------------------------------------------
# train
# --------------------------------------------------------------------------------------------


def _train(*extra):
    return ["train", "--timesteps", "64", "--eval-episodes", "1", "--config", SHORT, *extra]


@pytest.mark.parametrize(("argv", "needles"), [
    (["--seed", str(2**70)], ("--seed must be an integer in [0, 4294967295]",)),
    (["--n-envs", "10000"], ("--n-envs must be an integer in [1, 64]",)),
    (["--env", "parking-v0"], ("--algo dqn needs discrete actions", "parking-v0",
                               "--algo ppo")),
    (["--config", '{"duration": "abc"}'], ("'duration'", "finite number")),
    (["--env", "CartPole-v1"], ("is not a highway-env task",)),
    (["--env", "momentum-access-v0"], ("has no ego vehicle",)),
    (["--eval-episodes", "1000000000"], ("--eval-episodes 1000000000", "GiB")),
])
def test_train_refusals_leave_nothing(tmp_path, capsys, argv, needles):
    pytest.importorskip("stable_baselines3")
    base = _train()
    if "--config" in argv:
        base = [a for a in base if a not in ("--config", SHORT)]
    _refused(capsys, tmp_path / "o", [*base, *argv], *needles)


@pytest.mark.slow
def test_train_after_a_refusal_and_after_a_left_train_json(tmp_path, capsys):
    """A corrected rerun is not refused as "other settings": the refused start wrote
    nothing, and a train.json alone (what the old code left) is taken as new."""
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "o"
    _refused(capsys, out, _train("--seed", str(2**70)), "--seed")
    out.mkdir()
    (out / "train.json").write_text('{"seed": 1180591620717411303424}')
    assert main([*_train(), "--out", str(out)]) == 0
    assert json.loads((out / "train.json").read_text())["seed"] == 0


# --------------------------------------------------------------------------------------------
# Our envs' observations
# --------------------------------------------------------------------------------------------


def _make(env_id, **config):
    import momentum_highway  # noqa: F401

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make(env_id, config={"duration": 3, **config})
        env.reset(seed=1)
        env.step(env.action_space.sample())
        return env


@pytest.mark.parametrize("env_id", ["momentum-access-v0", "momentum-combined-v0"])
@pytest.mark.parametrize("kind", ["Kinematics", "OccupancyGrid", "TimeToCollision"])
def test_gate_envs_refuse_vehicle_observations_in_one_line(env_id, kind):
    with pytest.raises(ValueError, match=r"observation 'type' must be one of MomentumGate, "
                                         r"GrayscaleObservation") as info:
        _make(env_id, observation={"type": kind})
    assert "\n" not in str(info.value) and env_id in str(info.value)


@pytest.mark.parametrize("env_id", ["momentum-access-v0", "momentum-combined-v0"])
def test_gate_envs_refuse_an_agent_and_take_scene_observations(env_id):
    with pytest.raises(ValueError, match="agent must be False"):
        _make(env_id, agent=True)
    env = _make(env_id, observation={"type": "GrayscaleObservation",
                                     "observation_shape": [48, 24], "stack_size": 2,
                                     "weights": [0.3, 0.6, 0.1]})
    assert env.observation_space.shape == (2, 48, 24)
    assert _make(env_id).observation_space.shape == (7,)


@pytest.mark.parametrize("agent", [False, True])
@pytest.mark.parametrize("kind", ["Kinematics", "OccupancyGrid", "TimeToCollision"])
def test_overtake_takes_highway_observations(agent, kind):
    if kind == "TimeToCollision" and not agent:
        with pytest.raises(ValueError, match="set \"agent\": true"):
            _make("momentum-overtake-v0", agent=agent, observation={"type": kind})
        return
    env = _make("momentum-overtake-v0", agent=agent, observation={"type": kind})
    obs, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize("argv", [
    ["evaluate", "--policy", "random", "--episodes", "1e9"],
    ["train", "--timesteps", "1e12"],
])
def test_number_flags_are_named_without_internal_names(tmp_path, capsys, argv):
    with pytest.raises(SystemExit) as info:
        main([*argv, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert info.value.code == 2 and argv[-2] in err and "_positive_int" not in err
    assert not (tmp_path / "o").exists()
