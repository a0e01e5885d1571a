"""The learning-agents study on a tiny size: every arm trained, evaluated on the IDM ego's
episode seeds and paired with it; the same numbers with one job or two; the docs tables."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("stable_baselines3")

from momentum_highway.rl.study import ARMS, main, run_study  # noqa: E402

TINY = {"seeds": 1, "timesteps": 40, "episodes": 2, "config": {"duration": 4}}
NOT_COMPARED = {"wall_time_s", "path"}


def _numbers(doc: dict) -> str:
    def strip(obj):
        if isinstance(obj, dict):
            return {k: strip(v) for k, v in obj.items() if k not in NOT_COMPARED}
        if isinstance(obj, list):
            return [strip(v) for v in obj]
        return obj

    return json.dumps(strip({k: doc[k] for k in ("summaries", "per_seed", "paired_vs_idm")}),
                      sort_keys=True)


@pytest.fixture(scope="module")
def two_jobs(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "two"
    return out, run_study(out, jobs=2, **TINY)


def test_study_arms_pairing_and_table(two_jobs, capsys):
    out, two = two_jobs
    assert set(two["summaries"]) == set(ARMS)
    for arm in ARMS:
        assert two["summaries"][arm]["episodes"] == TINY["episodes"]
        if ARMS[arm] is not None:
            assert two["paired_vs_idm"][arm]["pairs"] == TINY["episodes"]
            assert len(two["per_seed"][arm]) == TINY["seeds"]
            plan = json.loads((out / arm / "seed_0" / "train.json").read_text())
            assert plan["timesteps"] == TINY["timesteps"] and plan["env"]["shield"] == (
                arm == "dqn_shield")
    # The shielded arm's ego never sped up past its v*; the unshielded DQN is only advised.
    assert two["summaries"]["dqn_shield"]["max_rise_above_vstar"]["max"] <= 1e-9
    assert (out / "study.png").stat().st_size > 0
    assert main(["--out", str(out), "--table"]) == 0
    table = capsys.readouterr().out
    assert table.count("| dqn_risk |") == 2 and "| idm | 1 x 2 |" in table
    with pytest.raises(ValueError, match="--jobs must be an integer >= 1"):
        run_study(out.parent / "bad", jobs=0)


@pytest.mark.slow
def test_study_same_numbers_with_one_job(two_jobs, tmp_path):
    one = run_study(tmp_path / "one", jobs=1, **TINY)
    assert _numbers(one) == _numbers(two_jobs[1])
