"""No process of ours outlives the main one: SIGKILL, SIGTERM or Ctrl-C, every worker is gone.

Each test starts a real experiment in a subprocess (its own session, like a shell job), waits
until its workers compute, sends the signal for real, and checks with psutil that no process
it started is alive 5 s later. SIGINT goes to the whole process group, as Ctrl-C in a terminal
does; SIGTERM and SIGKILL to the main process only, as ``kill`` does.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

psutil = pytest.importorskip("psutil")

from momentum_highway.experiments.runfiles import read_record  # noqa: E402
from momentum_highway.outdir import lock_holder  # noqa: E402
from momentum_highway.resultio import FileDigest  # noqa: E402

#: What "no orphans" means here: every process of ours gone this soon after the signal.
DEADLINE_S = 5.0
SIGNALS = ["SIGKILL", "SIGTERM", "SIGINT"]


def _default_signals() -> None:
    # A job a shell starts has SIGINT and SIGTERM at their default actions. A test runner
    # started in the background may ignore them, and an ignored disposition is inherited
    # across exec (our CLI then rightly leaves it alone): reset them, as a shell would.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)


def _start(cmd: list[str], err: Path, env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(err, "w"),
                            start_new_session=True, env={**os.environ, **(env or {})},
                            preexec_fn=_default_signals)


def _named(proc: psutil.Process, name: str) -> list[psutil.Process]:
    out = []
    for child in proc.children(recursive=True):
        try:
            if child.name() == name and child.status() != psutil.STATUS_ZOMBIE:
                out.append(child)
        except psutil.Error:
            pass
    return out


def _wait_until(predicate, timeout: float, what: str) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"{what} not seen within {timeout} s")


def _signal(proc: subprocess.Popen, name: str) -> None:
    sig = getattr(signal, name)
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)  # Ctrl-C: the terminal signals the whole foreground group
    else:
        proc.send_signal(sig)


def _running(p: psutil.Process) -> bool:
    try:
        return p.is_running() and p.status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


def _survivors(procs: list[psutil.Process], t0: float) -> tuple[list[str], float]:
    """What is still alive at t0 + DEADLINE_S (polling), and when the last one went."""
    alive = list(procs)
    while alive and time.time() - t0 < DEADLINE_S:
        alive = [p for p in alive if _running(p)]
        time.sleep(0.02)
    described = []
    for p in alive:
        try:
            described.append(f"{p.pid} ({p.name()}, parent {p.ppid()}: "
                             f"{' '.join(p.cmdline())[:120]})")
        except psutil.Error:
            pass
    return described, time.time() - t0


def _kill_all(procs: list[psutil.Process]) -> None:
    for p in procs:  # only what this test started, by pid
        try:
            p.kill()
        except psutil.Error:
            pass


def _check_interrupt_message(name: str, rc: int, err: str, out: Path) -> None:
    if name == "SIGKILL":
        assert rc == -signal.SIGKILL
        return
    assert rc == 128 + getattr(signal, name), err
    assert "Traceback" not in err, err
    lines = [line for line in err.replace("\r", "\n").splitlines()
             if line.strip() and "run/s]" not in line]  # the progress bar's own lines
    assert lines == [f"momentum-highway access: interrupted by {name}; finished runs stay "
                     f"in {out}, rerun the same command to resume"], err


@pytest.mark.parametrize("name", SIGNALS)
def test_no_pool_worker_outlives_the_main_process(name, tmp_path):
    out = tmp_path / "study"
    err = tmp_path / "stderr.txt"
    # Three scenarios of 1000 gate-level runs each, two workers: long enough (about 12 s
    # whole) that the signal lands mid-study even on a loaded machine. 200 runs took 5 s once
    # storing a run got cheaper, and a starved poll could then see the study end first.
    cmd = [sys.executable, "-m", "momentum_highway.cli", "access", "--engine", "gate",
           "--scenarios", "A,B,C", "--runs", "1000", "--duration", "1000", "--jobs", "2",
           "--no-frame", "--out", str(out)]
    proc = _start(cmd, err)
    main = psutil.Process(proc.pid)
    workers: list[psutil.Process] = []
    try:
        _wait_until(lambda: len(_named(main, "python")) >= 2, 120, "two worker processes")
        workers = _named(main, "python")
        # Until the first scenario has landed, so finished runs exist when the signal comes.
        _wait_until(lambda: any(out.glob("runs/*/run_*.json")) or proc.poll() is not None,
                    300, "a finished run")
        workers = list({w.pid: w for w in workers + _named(main, "python")}.values())
        t0 = time.time()
        _signal(proc, name)
        rc = proc.wait(timeout=30)
        alive, gone_after = _survivors(workers, t0)
        assert not alive, f"{len(alive)} worker(s) alive {DEADLINE_S} s after {name}: {alive}"
        print(f"{name}: main ended after {time.time() - t0:.2f} s, last worker "
              f"{gone_after:.2f} s")
    finally:
        _kill_all(workers)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    _check_interrupt_message(name, rc, err.read_text(), out)
    # Every run that finished is whole: its record, and the .npz its digest describes.
    finished = sorted(out.glob("runs/*/run_*.json"))
    assert finished
    for path in finished:
        record = read_record(path)
        assert record is not None and record["status"] == "ok", path
        npz = path.with_suffix(".npz")
        assert FileDigest.of_file(npz) == FileDigest.from_json(record["npz"]), npz
    if name != "SIGKILL":
        # SIGKILL may land inside an atomic write: its temp file stays (as after a power
        # cut), never a half-written result; the runs above are whole either way.
        assert not list(out.rglob("*.tmp"))
    assert lock_holder(out) is None


@pytest.mark.slow
@pytest.mark.parametrize("name", SIGNALS)
def test_no_sumo_process_outlives_the_main_process(name, tmp_path):
    """SUMO over TraCI: a ``sumo`` child per worker, each gone with its worker."""
    pytest.importorskip("traci")
    out = tmp_path / "study"
    err = tmp_path / "stderr.txt"
    cmd = [sys.executable, "-m", "momentum_highway.cli", "combined", "--engine", "sumo",
           "--scenarios", "A,B", "--runs", "2", "--duration", "1200", "--jobs", "2",
           "--no-frame", "--out", str(out)]
    proc = _start(cmd, err, env={"MOMENTUM_SUMO_TRACI": "1"})
    main = psutil.Process(proc.pid)
    ours: list[psutil.Process] = []
    try:
        _wait_until(lambda: len(_named(main, "sumo")) >= 2, 300, "two sumo processes")
        # At once: a SUMO still loading has not accepted its TraCI connection yet, the case
        # where it would otherwise wait for its dead client forever.
        ours = _named(main, "sumo") + _named(main, "python")
        t0 = time.time()
        _signal(proc, name)
        proc.wait(timeout=30)
        alive, gone_after = _survivors(ours, t0)
        assert not alive, f"{len(alive)} process(es) alive {DEADLINE_S} s after {name}: {alive}"
        print(f"{name}: last of {len(ours)} (sumo + workers) gone after {gone_after:.2f} s")
    finally:
        _kill_all(ours)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "Traceback" not in err.read_text()


DASK_SCRIPT = """
import sys
from momentum_highway.experiments._selftest import sleepy_run
from momentum_highway.experiments.runner import make_tasks, run_experiment
if __name__ == "__main__":
    tasks = make_tasks("toy", {"A": {"n": 4, "sleep_s": 120}}, 4, 0, "none")
    try:
        run_experiment(tasks, sleepy_run, sys.argv[1], jobs=2, executor="dask", progress=False)
    except KeyboardInterrupt:
        sys.exit(130)
"""


@pytest.mark.slow
@pytest.mark.parametrize("name", SIGNALS)
def test_no_dask_local_cluster_worker_outlives_the_main_process(name, tmp_path):
    pytest.importorskip("distributed")
    script = tmp_path / "dask_study.py"
    script.write_text(DASK_SCRIPT)
    proc = _start([sys.executable, str(script), str(tmp_path / "out")], tmp_path / "err.txt")
    main = psutil.Process(proc.pid)
    ours: list[psutil.Process] = []
    try:
        # Two workers plus the resource tracker of their start method.
        _wait_until(lambda: len(_named(main, "python")) >= 3, 120, "the cluster's workers")
        time.sleep(8.0)  # until the workers have joined and run their tasks
        ours = _named(main, "python")
        t0 = time.time()
        _signal(proc, name)
        proc.wait(timeout=30)
        alive, gone_after = _survivors(ours, t0)
        assert not alive, f"{len(alive)} process(es) alive {DEADLINE_S} s after {name}: {alive}"
        print(f"{name}: last of {len(ours)} processes gone after {gone_after:.2f} s")
    finally:
        _kill_all(ours)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
