"""The study pipeline: a summary from exactly the command's runs, written once; one set of
settings per folder; the highway-env frame only on the highway engine or on request.

Real runs of the batch engine through the command line (small: 2-4 runs of 120-300 s). What
the code does to files is observed through Python's audit hooks (``open`` and ``os.rename``,
which ``os.replace`` raises) and what it calls through a profile hook: nothing is replaced.
"""

from __future__ import annotations

import contextlib
import csv
import json
import sys
from pathlib import Path

import pytest

from momentum_highway.cli import main
from momentum_highway.experiments.combined import run_combined_study
from momentum_highway.experiments.pipeline import SettingsMismatch
from momentum_highway.experiments.runfiles import read_record, read_series, run_files

BASE = ("combined", "--engine", "batch", "--jobs", "1", "--scenarios", "A,B",
        "--duration", "150", "--no-frame")

# Audit hooks cannot be removed: one hook for the module, recording only inside _watch().
_EVENTS: list[tuple[str, str]] | None = None


def _hook(event: str, args: tuple) -> None:
    if _EVENTS is not None and event in ("open", "os.rename"):
        target = args[1] if event == "os.rename" else args[0]
        if isinstance(target, (str, Path)):
            _EVENTS.append((event, str(target)))


sys.addaudithook(_hook)


@contextlib.contextmanager
def _watch():
    global _EVENTS
    events: list[tuple[str, str]] = []
    _EVENTS = events
    try:
        yield events
    finally:
        _EVENTS = None


def _summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())


def test_rerun_with_fewer_runs_summarises_exactly_its_runs(tmp_path, capsys):
    folder, fresh = tmp_path / "D", tmp_path / "fresh"
    assert main([*BASE, "--runs", "4", "--out", str(folder)]) == 0
    four = _summary(folder)
    assert main([*BASE, "--runs", "2", "--out", str(folder)]) == 0
    assert main([*BASE, "--runs", "2", "--out", str(fresh)]) == 0
    rerun, new = _summary(folder), _summary(fresh)
    assert (rerun["n_skipped"], new["n_skipped"]) == (4, 0)  # the rerun resumed, not redid
    # Every number: run counts, per-scenario means and intervals, the safety finding.
    for key in ("n_ok", "n_failed", "runs_requested", "scenarios", "safety_finding"):
        assert rerun[key] == new[key], key
    assert [e["runs"] for e in rerun["scenarios"].values()] == [2, 2]
    assert rerun["safety_finding"] is not None
    # The comparison can tell: the folder's 4 runs (still there) give another finding.
    assert (folder / "runs" / "A" / "run_00003.json").exists()
    assert four["safety_finding"] != rerun["safety_finding"]
    with open(folder / "runs.csv", newline="") as fh:
        rows = [(r["scenario"], r["run"]) for r in csv.DictReader(fh)]
    assert rows == [("A", "0"), ("A", "1"), ("B", "0"), ("B", "1")]


def test_summary_is_written_once_and_each_run_read_once(tmp_path, capsys):
    folder = tmp_path / "D"
    summary = str(folder / "summary.json")
    with _watch() as fresh_events:
        assert main([*BASE, "--runs", "2", "--out", str(folder)]) == 0
    with _watch() as resume_events:
        assert main([*BASE, "--runs", "2", "--out", str(folder)]) == 0
    for events in (fresh_events, resume_events):
        assert [e for e in events if e == ("os.rename", summary)] == [("os.rename", summary)]
    # A fresh run's JSON is opened once, by the resume check that finds nothing; it is not
    # read back after it is written (the temp file it is written to has another name).
    for scenario in ("A", "B"):
        for run in (0, 1):
            json_path, npz_path = map(str, run_files(folder, scenario, run))
            assert fresh_events.count(("open", json_path)) == 1
            # Its series are read by one read_series call: as many opens as one call makes.
            record = read_record(json_path)
            with _watch() as one_read:
                read_series(folder, record)
            per_read = one_read.count(("open", npz_path))
            assert per_read >= 1
            assert fresh_events.count(("open", npz_path)) == per_read, (scenario, run)


def test_rerun_with_other_settings_is_refused_in_one_line(tmp_path, capsys):
    folder = tmp_path / "D"
    assert main([*BASE, "--runs", "2", "--out", str(folder)]) == 0
    before = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    capsys.readouterr()
    other = [("--duration", "250", "duration=150.0"), ("--engine", "gate", "engine='batch'"),
             ("--seed", "7", "seed=0"), ("--param", "v_min_kmh=50", "overrides=")]
    for flag, value, named in other:
        argv = [*BASE, "--runs", "1", "--out", str(folder)]
        if flag in argv:
            argv[argv.index(flag) + 1] = value
        else:
            argv[1:1] = [flag, value]
        assert main(argv) == 2, flag
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
        assert named in err[0] and str(folder) in err[0], err[0]
    after = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    assert after == before  # nothing run, nothing written
    with pytest.raises(SettingsMismatch, match="duration"):
        run_combined_study(folder, "C", runs=1, duration=250.0, engine="batch", jobs=1,
                           progress=False, render_frame=False)


def _constructions(fn) -> tuple[int, list[tuple[str, float]]]:
    """Calls of highway-env's ``AbstractEnv.__init__`` and of ``resolve_gate_setup`` (its
    scenario and duration) while ``fn`` runs, seen by a profile hook."""
    from highway_env.envs.common.abstract import AbstractEnv

    from momentum_highway.scenarios import resolve_gate_setup

    env_init, resolve = AbstractEnv.__init__.__code__, resolve_gate_setup.__code__
    envs, setups = [0], []

    def profile(frame, event, arg):
        if event == "call":
            if frame.f_code is env_init:
                envs[0] += 1
            elif frame.f_code is resolve:
                setups.append((frame.f_locals["scenario"], frame.f_locals["duration"]))

    sys.setprofile(profile)
    try:
        fn()
    finally:
        sys.setprofile(None)
    return envs[0], setups


def test_batch_engine_draws_no_highway_frame_unless_asked(tmp_path, capsys):
    folder = tmp_path / "D"
    # A duration no other test uses: the setups of this study are not resolved before.
    argv = ["combined", "--engine", "batch", "--jobs", "1", "--scenarios", "A,B", "--runs", "1",
            "--duration", "137", "--out", str(folder)]
    envs, setups = _constructions(lambda: main(argv))
    assert envs == 0
    assert not (folder / "gate_frame.png").exists()
    assert "gate_frame.png" not in _summary(folder)["figures"]
    # The setup of each scenario is resolved once in the study.
    assert sorted(s for s in setups if s[1] == 137.0) == [("A", 137.0), ("B", 137.0)]
    # The probe sees an env being built (so the 0 above is a real observation).
    import gymnasium as gym

    envs, _ = _constructions(lambda: gym.make("highway-v0").close())
    assert envs == 1
    # On request the frame is drawn.
    run_combined_study(folder, "A,B", runs=1, duration=137.0, engine="batch", jobs=1,
                       progress=False, render_frame="always")
    assert (folder / "gate_frame.png").stat().st_size > 0
    assert "gate_frame.png" in _summary(folder)["figures"]
