"""The --out folder: refused by name when unusable, locked while in use, nothing left behind.

Real folders, real locks, real processes: a second command is started while the first holds
the folder, a killed holder leaves a stale lock behind, an immutable folder is made with
``chattr +i`` (or read-only permissions where that is not allowed), a full disk is a small
tmpfs.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from momentum_highway.cli import main
from momentum_highway.outdir import LOCK_NAME, OutDir, OutDirBusy, OutDirError, lock_holder

# One short study on the traffic-free engine (well under a second of simulation).
GATE = ("--engine", "gate", "--scenarios", "A", "--duration", "200", "--no-frame")


def _cli_error(argv: list[str], capsys) -> str:
    """Run the CLI on ``argv``: exit code 2, one line on stderr, no traceback."""
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, f"exit code {code} for {argv}; stderr: {err!r}"
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _run_cli(*args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "momentum_highway.cli", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            **kwargs)


def _wait_for_lock(folder: Path, pid: int, timeout: float = 60.0) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        holder = lock_holder(folder)
        if holder is not None and holder.pid == pid:
            return
        time.sleep(0.05)
    raise AssertionError(f"no lock of pid {pid} on {folder} after {timeout} s")


# --- the folder ----------------------------------------------------------------------------

@pytest.mark.parametrize("value", ["", "   "])
def test_empty_path_is_refused(value):
    with pytest.raises(OutDirError, match="empty path"):
        OutDir(value, command="t")


def test_a_created_folder_left_empty_is_removed_and_an_old_one_kept(tmp_path):
    new = tmp_path / "a" / "b" / "c"
    with OutDir(new, command="t") as out:
        assert (new / LOCK_NAME).is_file() and out.path == new
        (new / "sub" / "deeper").mkdir(parents=True)  # empty folders only: nothing written
    assert not (tmp_path / "a").exists()
    old = tmp_path / "old"
    old.mkdir()
    with OutDir(old, command="t"):
        pass
    assert old.is_dir() and list(old.iterdir()) == []
    with OutDir(new, command="t"):
        (new / "result.txt").write_text("1\n")
    assert (new / "result.txt").read_text() == "1\n" and not (new / LOCK_NAME).exists()


def test_a_second_holder_is_refused_with_the_first_ones_pid(tmp_path):
    with OutDir(tmp_path, command="momentum-highway access --out X"):
        with pytest.raises(OutDirBusy) as info:
            OutDir(tmp_path, command="other").__enter__()
        assert str(info.value) == (
            f"--out {tmp_path} is in use by another command (pid {os.getpid()}: "
            "momentum-highway access --out X); wait for it to end or choose another folder")
        with pytest.raises(OutDirBusy, match=f"is inside {tmp_path}, which is in use"):
            OutDir(tmp_path / "inner", command="other").__enter__()
        assert not (tmp_path / "inner").exists()  # refused: nothing left behind
    with OutDir(tmp_path / "inner", command="inner"):
        with pytest.raises(OutDirBusy, match=f"contains {tmp_path / 'inner'}, which is in use"):
            OutDir(tmp_path, command="outer").__enter__()
    with OutDir(tmp_path, command="free again"):
        pass


def test_a_stale_lock_file_does_not_block(tmp_path):
    # What a killed command leaves: the file, with a pid that no longer runs, and no lock.
    (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": 999999, "command": "dead"}))
    assert lock_holder(tmp_path) is None
    with OutDir(tmp_path, command="alive"):
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
    assert not (tmp_path / LOCK_NAME).exists()


def test_a_forked_child_does_not_keep_the_lock(tmp_path):
    # Pool workers are forked while the lock is held; they must not hold it after us.
    with OutDir(tmp_path, command="parent"):
        pid = os.fork()
        if pid == 0:  # the child outlives the parent's hold for a moment
            time.sleep(3)
            os._exit(0)
    try:
        with OutDir(tmp_path, command="next"):
            pass
    finally:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)


# --- the command line ----------------------------------------------------------------------

SUBCOMMANDS = {
    "curves": [],
    "overtake": ["--duration", "2", "--no-video"],
    "access": ["--runs", "1", *GATE],
    "combined": ["--runs", "1", "--duration", "200", "--no-frame"],
    "robustness": ["--runs", "1", "--duration", "200"],
    "sweep": ["--param", "dv_self_max_kmh=15", "--runs", "1", "--duration", "200"],
    "reproduce": [],
    "validate-engines": ["--runs", "1", "--duration", "200"],
    "report": [],
}


@pytest.mark.parametrize("command", sorted(SUBCOMMANDS))
def test_every_command_refuses_an_empty_out(command, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # where an empty path would write
    line = _cli_error([command, *SUBCOMMANDS[command], "--out", ""], capsys)
    assert "--out '': empty path" in line
    assert list(tmp_path.iterdir()) == []


# curves takes no value to refuse, and report creates no folder (tested below).
@pytest.mark.parametrize("command", sorted(set(SUBCOMMANDS) - {"curves", "report"}))
def test_a_refusal_after_parsing_leaves_no_folder(command, tmp_path, capsys):
    # An unknown engine passes argparse and is refused by the command itself.
    bad = ["--engines", "highway,nope"] if command == "validate-engines" else ["--engine", "nope"]
    out = tmp_path / "new" / "out"
    _cli_error([command, *SUBCOMMANDS[command], *bad, "--out", str(out)], capsys)
    assert list(tmp_path.iterdir()) == []


def test_report_needs_a_folder_with_a_study(tmp_path, capsys):
    line = _cli_error(["report", "--out", str(tmp_path / "missing")], capsys)
    assert line.endswith(f"--out {tmp_path / 'missing'}: no such folder")
    assert not (tmp_path / "missing").exists()
    line = _cli_error(["report", "--out", str(tmp_path)], capsys)
    assert f"--out {tmp_path} holds no study to report on" in line
    assert "access/summary.json" in line
    assert list(tmp_path.iterdir()) == []


def _make_unwritable(folder: Path) -> None:
    """chattr +i (immutable, even for root); read-only permissions where that is refused."""
    if subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode == 0:
        return
    if os.geteuid() == 0:
        pytest.skip("cannot make a folder unwritable here (no chattr, running as root)")
    folder.chmod(0o555)


def _make_writable(folder: Path) -> None:
    subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
    folder.chmod(0o755)


def test_an_unwritable_out_is_refused_in_one_line(tmp_path, capsys):
    out = tmp_path / "frozen"
    out.mkdir()
    _make_unwritable(out)
    try:
        line = _cli_error(["access", "--runs", "1", *GATE, "--out", str(out)], capsys)
        assert f"--out {out}: cannot write there (" in line
        assert list(out.iterdir()) == []
    finally:
        _make_writable(out)


def _finished_runs(out: Path, runs: int) -> Path:
    """The runs ``access --runs RUNS`` with GATE would have finished (without its figures)."""
    from momentum_highway.experiments.gate_study import gate_tasks, run_gate_batch, run_gate_task
    from momentum_highway.experiments.runner import run_experiment

    tasks = gate_tasks("access", ["A"], runs, 200.0, 0, "gate")
    assert run_experiment(tasks, run_gate_task, out, jobs=1, progress=False,
                          batch_fn=run_gate_batch, batch_size=250).n_ok == runs
    return out / "runs" / "A"


def test_a_folder_that_becomes_unwritable_keeps_every_finished_run(tmp_path, capsys):
    out = tmp_path / "study"
    runs = _finished_runs(out, 2)
    before = {p.name: p.stat().st_mtime_ns for p in runs.iterdir()}
    _make_unwritable(runs)
    try:
        line = _cli_error(["access", "--runs", "3", *GATE, "--out", str(out)], capsys)
    finally:
        _make_writable(runs)
    assert f"cannot write {runs / 'run_00002.npz'}: " in line
    assert f"the runs finished so far stay in {out}" in line
    assert {p.name: p.stat().st_mtime_ns for p in runs.iterdir()} == before
    assert not (out / LOCK_NAME).exists()


def test_a_full_disk_names_the_file_and_keeps_every_finished_run(tmp_path, capsys):
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(disk)],
                             capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        out = disk / "study"
        runs = _finished_runs(out, 2)
        before = {p.name: p.stat().st_mtime_ns for p in runs.iterdir()}
        st = os.statvfs(disk)
        with open(disk / "filler", "wb") as fh:  # leave room for the lock, not for a run
            fh.write(b"\0" * max(0, st.f_bavail * st.f_frsize - 8192))
        line = _cli_error(["access", "--runs", "3", *GATE, "--out", str(out)], capsys)
        assert f"cannot write {runs / 'run_00002.npz'}: No space left on device" in line
        assert {p.name: p.stat().st_mtime_ns for p in runs.iterdir()} == before
        assert not [p for p in out.rglob("*.tmp")]
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)


def test_two_commands_into_one_out_the_second_is_refused(tmp_path, capsys):
    out = tmp_path / "shared"
    args = ["access", "--engine", "gate", "--scenarios", "A,B,C", "--runs", "250",
            "--duration", "3000", "--no-frame", "--jobs", "1", "--out", str(out)]
    first = _run_cli(*args)
    try:
        _wait_for_lock(out, first.pid)
        t0 = time.perf_counter()
        line = _cli_error(args, capsys)
        assert time.perf_counter() - t0 < 10  # refused at once, nothing computed
        assert f"--out {out} is in use by another command (pid {first.pid}: " \
               f"momentum-highway access" in line
        # A stale lock: the holder killed outright must not block the next command.
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=30)
        assert lock_holder(out) is None
        with OutDir(out, command="next"):
            pass
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()


@pytest.mark.parametrize("value, words", [("a\0b", "cannot hold a NUL character"),
                                          ("x" * 300, "File name too long")])
def test_a_path_that_cannot_exist_is_refused_by_name(value, words, tmp_path, monkeypatch,
                                                     capsys):
    monkeypatch.chdir(tmp_path)
    line = _cli_error(["access", "--runs", "1", *GATE, "--out", value], capsys)
    assert "--out " in line and words in line
    assert list(tmp_path.iterdir()) == []


@pytest.fixture
def curves_study(tmp_path) -> Path:
    """A folder `report` can read: a reproduce folder whose studies have not run yet."""
    base = tmp_path / "reproduced"
    base.mkdir()
    (base / "reproduce.json").write_text(json.dumps({"size": "quick", "seed": 0}))
    return base


def test_report_refuses_a_damaged_summary(curves_study, capsys):
    summary = curves_study / "curves" / "summary.json"
    summary.parent.mkdir()
    summary.write_text('{"mais3_1pct_frontal_kmh": 2')  # truncated
    line = _cli_error(["report", "--out", str(curves_study)], capsys)
    assert line.endswith(f"--out {curves_study}: curves/summary.json is damaged (not a JSON "
                         "object); rerun the command that wrote it")
    assert not (curves_study / "report.md").exists()


def test_report_on_a_folder_in_use_says_so_and_reports(curves_study, capsys):
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from momentum_highway.outdir import OutDir; "
         "OutDir(sys.argv[1], command='momentum-highway reproduce').__enter__(); "
         "time.sleep(120)", str(curves_study)])
    try:
        _wait_for_lock(curves_study, holder.pid)
        assert main(["report", "--out", str(curves_study)]) == 0
        err = capsys.readouterr().err
        assert err == (f"momentum-highway report: note: {curves_study} is still being written "
                       f"by pid {holder.pid}: momentum-highway reproduce; the report covers "
                       "what is finished so far\n")
        assert (curves_study / "report.md").is_file()
        # validate-engines must not read a study folder that is being rewritten.
        (curves_study / "manifest.json").write_text("{}")
        line = _cli_error(["validate-engines", "--engines", "highway,batch", "--reuse",
                           f"batch={curves_study}", "--runs", "1", "--duration", "200",
                           "--out", str(curves_study.parent / "val")], capsys)
        assert f"--reuse batch={curves_study}: {curves_study} is being written by pid " \
               f"{holder.pid}" in line
        assert not (curves_study.parent / "val").exists()
    finally:
        holder.kill()
        holder.wait()


def test_report_into_an_unwritable_folder_names_report_md(curves_study, capsys):
    _make_unwritable(curves_study)
    try:
        line = _cli_error(["report", "--out", str(curves_study)], capsys)
    finally:
        _make_writable(curves_study)
    assert line.endswith(f"cannot write {curves_study / 'report.md'}: Operation not permitted") \
        or "Permission denied" in line
    assert not list(curves_study.glob(".*.tmp"))


def test_a_link_to_a_missing_folder_is_refused_by_name(tmp_path, capsys):
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "gone" / "away")
    line = _cli_error(["access", "--runs", "1", *GATE, "--out", str(link)], capsys)
    assert line.endswith(f"--out {link}: {link} is a link to {tmp_path / 'gone' / 'away'}, "
                         "which does not exist")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link"]


# --- one kind of study per folder ----------------------------------------------------------

def _files(folder: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_a_command_never_writes_into_another_kind_of_study(tmp_path, capsys):
    access = tmp_path / "access"
    assert main(["access", "--runs", "1", *GATE, "--out", str(access)]) == 0
    assert json.loads((access / ".kind.json").read_text())["kind"] == "access"
    before = _files(access)
    capsys.readouterr()
    for argv, kind in ((["overtake", "--no-video", "--duration", "20"], "overtake"),
                       (["overtake", "--all", "--duration", "20"], "overtake --all"),
                       (["curves"], "curves"),
                       (["combined", "--runs", "1", *GATE], "combined")):
        line = _cli_error([*argv, "--out", str(access)], capsys)
        assert line == (f"momentum-highway {argv[0]}: error: --out {access} holds a study of "
                        f"`momentum-highway access`; `momentum-highway {kind}` would "
                        "overwrite it: choose another --out")
    assert _files(access) == before  # its summary.json above all
    # The same kind resumes there.
    assert main(["access", "--runs", "1", *GATE, "--out", str(access)]) == 0


def test_folders_from_before_the_kind_record_are_recognised(tmp_path, capsys):
    from momentum_highway.outdir import folder_kind

    access = tmp_path / "access"
    assert main(["access", "--runs", "1", *GATE, "--out", str(access)]) == 0
    (access / ".kind.json").unlink()  # as written by an older version: its manifest says
    assert folder_kind(access) == "access"
    scene = tmp_path / "scene"
    scene.mkdir()
    (scene / "summary.json").write_text(json.dumps({"leader": "hgv", "follower": "car"}))
    assert folder_kind(scene) == "overtake"
    capsys.readouterr()
    assert "holds a study of `momentum-highway access`" in _cli_error(
        ["curves", "--out", str(access)], capsys)
    assert "holds a study of `momentum-highway overtake`" in _cli_error(
        ["overtake", "--all", "--duration", "20", "--out", str(scene)], capsys)


def test_a_refused_command_leaves_no_kind_record(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    _cli_error(["access", "--runs", "1", *GATE, "--engine", "nope", "--out", str(mine)],
               capsys)
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]
