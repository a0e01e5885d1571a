"""A long experiment never loses finished work: kill it mid-way, rerun, get the same numbers."""

import json
import signal
import subprocess
import sys
import time

ARGS = ["access", "--scenarios", "C", "--runs", "3", "--duration", "110", "--jobs", "1",
        "--no-frame", "--seed", "3"]


def cli(out, *extra):
    return [sys.executable, "-m", "momentum_highway.cli", *ARGS, *extra, "--out", str(out)]


def test_killed_experiment_resumes_to_the_same_result(tmp_path):
    clean = tmp_path / "clean"
    subprocess.run(cli(clean), check=True, capture_output=True, timeout=600)

    out = tmp_path / "interrupted"
    proc = subprocess.Popen(cli(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    runs = out / "runs" / "C"
    deadline = time.time() + 300
    while not list(runs.glob("run_*.json")) and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)  # no chance to clean up, like a power cut
    proc.wait()
    done_before = sorted(p.name for p in runs.glob("run_*.json"))
    assert 1 <= len(done_before) < 3
    mtimes = {p.name: p.stat().st_mtime_ns for p in runs.glob("run_*.json")}

    rerun = subprocess.run(cli(out), check=True, capture_output=True, text=True, timeout=600)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_skipped"] == len(done_before)
    assert summary["n_ok"] == 3, rerun.stdout
    for name in done_before:  # finished runs were not redone
        assert (runs / name).stat().st_mtime_ns == mtimes[name]
    reference = json.loads((clean / "summary.json").read_text())
    assert summary["scenarios"] == reference["scenarios"]
