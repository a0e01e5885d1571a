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


def test_resumes_after_sigkill(tmp_path):
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([*CLI, *_train_args(out, 500)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    steps = 0
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                steps = json.loads((out / "checkpoint.json").read_text())["steps"]
            except (OSError, ValueError, KeyError):
                steps = 0
            if steps >= 200:
                break
            time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert 200 <= steps < 500, "the training ended before it could be killed mid-way"
    assert not (out / "model.zip").exists()
    done = subprocess.run([*CLI, *_train_args(out, 500)], env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    resumed = json.loads((out / "checkpoint.json").read_text())
    summary = json.loads((out / "train_summary.json").read_text())
    assert f"resuming from the checkpoint at {summary['resumed_from']} steps" in done.stderr
    assert summary["resumed_from"] >= steps and summary["trained_steps"] == 500
    assert resumed["steps"] == 500 and (out / "evaluation" / "summary.json").is_file()
