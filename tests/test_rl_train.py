"""``train``: a real tiny Stable-Baselines3 training, its evaluation, evaluate on the saved
model, and a training killed (SIGKILL) after a checkpoint then resumed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("stable_baselines3")

from momentum_highway.cli import main  # noqa: E402

SHORT = '{"duration": 5, "vehicles_count": 8}'
CLI = [sys.executable, "-m", "momentum_highway.cli"]


def _train_args(out, timesteps: int, *extra: str) -> list[str]:
    return ["train", "--timesteps", str(timesteps), "--checkpoint-every", "100",
            "--eval-episodes", "2", "--config", SHORT, "--out", str(out), *extra]


def test_train_then_evaluate(tmp_path):
    out = tmp_path / "dqn"
    assert main(_train_args(out, 200, "--shield")) == 0
    assert (out / "model.zip").is_file()
    trained = json.loads((out / "train_summary.json").read_text())
    assert trained["trained_steps"] == 200
    inner = json.loads((out / "evaluation" / "summary.json").read_text())
    assert inner["episodes"] == 2
    # The saved model, judged again by evaluate: the same numbers (same seed, same options).
    assert main(["evaluate", "--policy", f"sb3:dqn:{out / 'model.zip'}", "--episodes", "2",
                 "--config", SHORT, "--shield", "--out", str(tmp_path / "again")]) == 0
    again = json.loads((tmp_path / "again" / "summary.json").read_text())
    for key in ("return_per_episode", "mean_speed", "ego_injury_self_per_hour"):
        assert again[key] == inner[key]
    # The same folder with other settings is refused, in one line.
    assert main(_train_args(out, 300)) == 2


def test_ppo_tiny(tmp_path):
    assert main(["train", "--algo", "ppo", "--timesteps", "64", "--eval-episodes", "1",
                 "--config", SHORT, "--risk-weight", "0.1", "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "train_summary.json").read_text())["trained_steps"] >= 64


def _kill_after_checkpoint(argv, out, at_least: int, before: int) -> int:
    """Run argv in a process, SIGKILL it once checkpoint.json names >= at_least steps."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    steps = 0
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                steps = json.loads((out / "checkpoint.json").read_text())["steps"]
            except (OSError, ValueError, KeyError):
                steps = 0
            if steps >= at_least:
                break
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert at_least <= steps < before, "the training ended before it could be killed mid-way"
    assert not (out / "model.zip").exists()
    return steps


def _same_model(algo: str, a, b) -> None:
    import torch
    from stable_baselines3 import DQN, PPO

    cls = {"dqn": DQN, "ppo": PPO}[algo]
    ma, mb = cls.load(a, device="cpu"), cls.load(b, device="cpu")
    sa, sb = ma.policy.state_dict(), mb.policy.state_dict()
    assert sa.keys() == sb.keys()
    for key in sa:  # bit for bit: weights, and (below) the optimiser's moments
        assert torch.equal(sa[key], sb[key]), key
    oa, ob = ma.policy.optimizer.state_dict(), mb.policy.optimizer.state_dict()
    for k, st in oa["state"].items():
        for name, value in st.items():
            assert torch.equal(torch.as_tensor(value), torch.as_tensor(ob["state"][k][name]))
    assert ma.num_timesteps == mb.num_timesteps


@pytest.mark.slow
def test_dqn_resumed_after_sigkill_is_the_uninterrupted_model(tmp_path):
    """Replay buffer, optimiser, exploration schedule, the envs mid-episode and every
    generator restored: the killed and resumed training gives the same model, bit for bit,
    and the same evaluation, as the uninterrupted one."""
    out, whole = tmp_path / "run", tmp_path / "whole"
    steps = _kill_after_checkpoint([*CLI, *_train_args(out, 300)], out, 100, 300)
    done = subprocess.run([*CLI, *_train_args(out, 300)], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"resuming from the checkpoint at {steps} steps" in done.stderr
    assert main(_train_args(whole, 300)) == 0
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["resumed_from"] == steps and summary["trained_steps"] == 300
    assert json.loads((out / "checkpoint.json").read_text())["steps"] == 300
    _same_model("dqn", out / "model.zip", whole / "model.zip")
    a, b = (json.loads((d / "evaluation" / "summary.json").read_text()) for d in (out, whole))
    for key in ("return_per_episode", "mean_speed", "ego_collisions_per_episode"):
        assert a[key] == b[key]


PPO_SCRIPT = """
import sys
from momentum_highway.rl.envs import EnvOptions
from momentum_highway.rl.train import default_hyperparameters, train
params = dict(default_hyperparameters("ppo", 96, 1), n_steps=32, batch_size=32, n_epochs=1)
train(sys.argv[1], EnvOptions(config={"duration": 5, "vehicles_count": 8}), algo="ppo",
      timesteps=96, checkpoint_every=32, eval_episodes=1, progress=False,
      hyperparameters=params)
"""


@pytest.mark.slow
def test_ppo_resumed_after_sigkill_is_the_uninterrupted_model(tmp_path):
    """PPO checkpoints at rollout boundaries (32 steps here): killed after one, resumed, it
    gives the uninterrupted model bit for bit (torch's generator drives its actions)."""
    script = tmp_path / "ppo_train.py"
    script.write_text(PPO_SCRIPT)
    out, whole = tmp_path / "run", tmp_path / "whole"
    steps = _kill_after_checkpoint([sys.executable, str(script), str(out)], out, 32, 96)
    assert steps % 32 == 0  # rollout boundaries only
    for folder in (out, whole):
        done = subprocess.run([sys.executable, str(script), str(folder)], capture_output=True,
                              text=True, timeout=600)
        assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads((out / "train_summary.json").read_text())["resumed_from"] == steps
    _same_model("ppo", out / "model.zip", whole / "model.zip")
