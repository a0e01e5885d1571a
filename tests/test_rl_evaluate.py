"""``evaluate``: policy specs, the four policy kinds, determinism whatever --jobs, resume,
paired seeds, and every family of highway-env tasks."""

from __future__ import annotations

import csv
import json

import pytest

from momentum_highway.cli import main
from momentum_highway.rl.envs import EnvOptions
from momentum_highway.rl.evaluate import evaluate, paired_differences
from momentum_highway.rl.policies import parse_policy

SHORT = '{"duration": 5, "vehicles_count": 10}'
NOT_COMPARED = {"wall_time_s"}


def _rows(folder) -> list[dict]:
    with open(folder / "runs.csv", newline="") as fh:
        return [{k: v for k, v in row.items() if k not in NOT_COMPARED}
                for row in csv.DictReader(fh)]


@pytest.mark.parametrize(("spec", "message"), [
    ("", "must be one of idm, random"),
    ("bogus", "must be one of idm, random"),
    ("sb3:xyz:model.zip", "unknown algorithm 'xyz'"),
    ("sb3:dqn", "sb3:ALGO:PATH"),
    ("sb3:dqn:/no/such/model.zip", "no model file"),
    ("no_such_module_xyz:act", "cannot import module"),
    ("json:no_such_function", "has no 'no_such_function'"),
    ("json:__doc__", "is not callable"),
])
def test_bad_policy_specs(spec, message):
    with pytest.raises(ValueError, match=message):
        parse_policy(spec)


def test_bad_policy_is_one_line_on_the_command_line(tmp_path, capsys):
    assert main(["evaluate", "--policy", "sb3:xyz:m.zip", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--policy" in err and "unknown algorithm" in err
    assert not (tmp_path / "o").exists()  # refused before anything was written


def test_bad_options_name_the_parameter(tmp_path, capsys):
    for argv, flag in ((["--env", "highway-vv0"], "--env"),
                       (["--compliance", "1.5"], "--compliance"),
                       (["--fleet", "big"], "--fleet"),
                       (["--config", "{bad"], "--config"),
                       (["--ego-kind", "tank"], "--ego-kind")):
        # argparse refuses --fleet and --compliance itself (exit 2 through SystemExit)
        with pytest.raises(SystemExit) if flag in ("--fleet", "--compliance") else _no_raise():
            code = main(["evaluate", "--policy", "idm", *argv, "--out", str(tmp_path / "o")])
            assert code == 2
        assert flag in capsys.readouterr().err


class _no_raise:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_same_seed_same_numbers_whatever_jobs(tmp_path):
    args = ["evaluate", "--policy", "random", "--episodes", "3", "--config", SHORT]
    assert main([*args, "--jobs", "1", "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--jobs", "2", "--out", str(tmp_path / "b")]) == 0
    rows = _rows(tmp_path / "a")
    assert rows == _rows(tmp_path / "b") and len(rows) == 3
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    for key in ("ego_collisions_per_episode", "ego_injury_self_per_hour", "mean_speed",
                "return_per_episode"):
        assert summary[key]["value"] is not None
    assert (tmp_path / "a" / "evaluation.png").stat().st_size > 0


def test_policies_see_the_same_traffic_and_resume(tmp_path):
    options = EnvOptions(config=json.loads(SHORT))
    evaluate(tmp_path / "idm", options, parse_policy("idm"), episodes=2, seed=5,
             progress=False)
    first = (tmp_path / "idm" / "runs" / "episodes" / "run_00000.json").stat().st_mtime_ns
    evaluate(tmp_path / "idm", options, parse_policy("idm"), episodes=3, seed=5,
             progress=False)  # a longer rerun keeps the episodes done
    assert (tmp_path / "idm" / "runs" / "episodes" / "run_00000.json").stat().st_mtime_ns \
        == first
    evaluate(tmp_path / "rnd", options, parse_policy("random"), episodes=3, seed=5,
             progress=False)
    idm, rnd = _rows(tmp_path / "idm"), _rows(tmp_path / "rnd")
    assert [r["seed"] for r in idm] == [r["seed"] for r in rnd]
    assert [r["ego_kind"] for r in idm] == [r["ego_kind"] for r in rnd]
    from momentum_highway.experiments.runner import load_records

    paired = paired_differences(load_records(tmp_path / "idm"),
                                load_records(tmp_path / "rnd"))
    assert paired["pairs"] == 3 and paired["return"]["mean_difference"] is not None


def test_paired_with_on_the_command_line(tmp_path, capsys):
    base = ["evaluate", "--episodes", "3", "--config", SHORT, "--seed", "4"]
    assert main([*base, "--policy", "idm", "--out", str(tmp_path / "idm")]) == 0
    assert main([*base, "--policy", "random", "--out", str(tmp_path / "rnd"),
                 "--paired-with", str(tmp_path / "idm")]) == 0
    assert "paired with idm" in capsys.readouterr().out
    paired = json.loads((tmp_path / "rnd" / "summary.json").read_text())["paired_with"]
    idm, rnd = _rows(tmp_path / "idm"), _rows(tmp_path / "rnd")
    by_seed = {r["seed"]: float(r["return"]) for r in idm}
    diffs = [float(r["return"]) - by_seed[r["seed"]] for r in rnd]
    assert paired["pairs"] == 3 and paired["policy"] == "idm"
    assert paired["return"]["mean_difference"] == pytest.approx(sum(diffs) / 3)
    # Another root seed is other traffic: refused in one line naming the flag.
    code = main([*base[:-1], "5", "--policy", "random", "--out", str(tmp_path / "x"),
                 "--paired-with", str(tmp_path / "idm")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "--paired-with" in err and "--seed 4" in err
    assert main([*base, "--policy", "random", "--out", str(tmp_path / "y"),
                 "--paired-with", str(tmp_path / "nothing")]) == 2
    assert "no evaluation there" in capsys.readouterr().err


def test_callable_policy(tmp_path, monkeypatch):
    (tmp_path / "my_policies.py").write_text("def slow_down(obs):\n    return 4  # SLOWER\n\n\n"
                                             "def speed_up(obs):\n    return 3  # FASTER\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    summary = evaluate(tmp_path / "out", EnvOptions(config=json.loads(SHORT)),
                       parse_policy("my_policies:slow_down"), episodes=1, progress=False)
    assert summary["episodes"] == 1 and summary["policy"] == "my_policies:slow_down"
    fast = evaluate(tmp_path / "fast", EnvOptions(config=json.loads(SHORT)),
                    parse_policy("my_policies:speed_up"), episodes=1, progress=False)
    assert summary["mean_speed"]["value"] < fast["mean_speed"]["value"]


TASKS = ["merge-v0", "roundabout-v0", "intersection-v0", "two-way-v0", "u-turn-v0",
         "exit-v0", "lane-keeping-v0", "racetrack-v0", "parking-v0",
         "momentum-overtake-v0"]


@pytest.mark.parametrize("env_id", ["highway-fast-v0",
                                    *[pytest.param(t, marks=pytest.mark.slow) for t in TASKS]])
@pytest.mark.parametrize("policy", ["idm", "random"])
def test_every_task_family(env_id, policy, tmp_path):
    from momentum_highway.rl.checks import env_class

    if policy == "idm" and env_id == "parking-v0":
        pytest.skip("refused: the IDM follows lanes (tests/test_rl_inputs.py)")
    # merge-v0, two-way-v0 and lane-keeping-v0 have no duration key (refused as unknown)
    config = {"duration": 3} if "duration" in env_class(env_id).default_config() else {}
    summary = evaluate(tmp_path, EnvOptions(env_id=env_id, config=config),
                       parse_policy(policy), episodes=1, progress=False)
    assert summary["n_failed"] == 0, summary["failures"]
    assert summary["distance_per_episode"]["value"] is not None
