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



def test_ctrl_c_while_a_run_is_written_stays_a_ctrl_c(tmp_path):
    """A Ctrl-C that lands while a run's files are written is an interrupt, never an error.

    A real SIGINT, sent by a timer thread at a random moment inside the write, hundreds of
    times. Before: one landing while zipfile opened a member came out as zipfile's
    ValueError ("Can't close the ZIP file while there is an open writing handle"), which the
    runner recorded as a failed run, and the experiment went on; one landing as the temp
    file was created left it behind.
    """
    import os
    import random
    import threading

    import numpy as np

    from momentum_highway.resultio import FileDigest, write_json_atomic, write_npz_checked

    rng = np.random.default_rng(0)
    # Like a run's series: many small members, so many moments inside zipfile's bookkeeping.
    series = {f"s{i}": rng.normal(size=500) for i in range(80)}
    t0 = time.perf_counter()
    write_npz_checked(series, tmp_path / "timing.npz", durable=False)
    write_s = time.perf_counter() - t0
    pick = random.Random(1)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    interrupted = 0
    try:
        for trial in range(300):
            folder = tmp_path / f"t{trial}"
            folder.mkdir()
            timer = threading.Timer(pick.uniform(0.0, 1.2 * write_s), os.kill,
                                    (os.getpid(), signal.SIGINT))
            try:
                timer.start()
                digest = write_npz_checked(series, folder / "run.npz", durable=False)
                write_json_atomic({"npz": digest.to_json()}, folder / "run.json",
                                  durable=False)
                timer.join()  # a signal sent after the write still lands in this try
                time.sleep(0.001)
            except KeyboardInterrupt:
                interrupted += 1
                timer.join()
            left = sorted(p.name for p in folder.iterdir())
            assert not [n for n in left if n.endswith(".tmp")], left
            if "run.json" in left:  # complete: the npz its record describes
                record = json.loads((folder / "run.json").read_text())
                assert FileDigest.of_file(folder / "run.npz") == \
                    FileDigest.from_json(record["npz"])
    finally:
        signal.signal(signal.SIGINT, previous)
    assert interrupted == 300  # every signal surfaced as the interrupt it is


def test_deferred_interrupts_deliver_the_first_signal_on_leaving():
    import os

    from momentum_highway.interrupts import (
        Terminated,
        deferred_interrupts,
        termination_as_interrupt,
    )

    with termination_as_interrupt():
        reached_end = False
        try:
            with deferred_interrupts():
                os.kill(os.getpid(), signal.SIGTERM)
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.01)  # both arrive here, and wait
                reached_end = True
        except Terminated as exc:  # the first one, SIGTERM, acts on leaving
            assert exc.signum == signal.SIGTERM
        else:
            raise AssertionError("the deferred SIGTERM never acted")
        assert reached_end
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
