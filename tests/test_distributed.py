"""Runs on an existing Dask cluster (``--scheduler``): a real LocalCluster of worker processes.

The cluster stands in for remote machines: its address is all the client gets, and the
results must be the same, bit for bit, as a local run of the same seeds.
"""

from __future__ import annotations

import json
import socket
import sys

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from momentum_highway.cli import main  # noqa: E402
from momentum_highway.experiments import executors  # noqa: E402
from momentum_highway.experiments.access import run_access_study  # noqa: E402
from momentum_highway.experiments.combined import run_combined_study  # noqa: E402
from momentum_highway.experiments.runner import (  # noqa: E402
    ExecutorUnavailable,
    connect_scheduler,
    load_records,
    run_files,
)

# Fields that legitimately differ between two executions of the same runs.
VOLATILE = {"wall_time_s", "finished_utc", "n_skipped"}


@pytest.fixture(scope="module")
def cluster():
    # One thread per worker, as the README asks of SUMO users: one simulation per process.
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as lc:
        yield lc


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _assert_same_folders(a, b):
    """Same run records, same npz arrays (exactly, NaN where NaN), same summary numbers."""
    ra, rb = load_records(a), load_records(b)
    assert ra and len(ra) == len(rb)
    assert all(r["status"] == "ok" for r in ra + rb)
    assert _strip(ra) == _strip(rb)
    for rec in ra:
        na = np.load(run_files(a, rec["scenario"], rec["run"])[1])
        nb = np.load(run_files(b, rec["scenario"], rec["run"])[1])
        assert sorted(na.files) == sorted(nb.files) == sorted(rec["series"])
        for key in na.files:
            assert na[key].dtype == nb[key].dtype, key
            np.testing.assert_array_equal(na[key], nb[key], err_msg=key)
    sa = json.loads((a / "summary.json").read_text())
    sb = json.loads((b / "summary.json").read_text())
    assert _strip(sa["scenarios"]) == _strip(sb["scenarios"])


def test_access_study_on_the_cluster_equals_a_local_run(cluster, tmp_path):
    # The gate engine batches runs (batch_size > 1): the batches go to the cluster as such.
    kw = dict(scenarios="A,C", runs=4, duration=300.0, seed=3, engine="gate",
              progress=False, render_frame=False)
    local = run_access_study(tmp_path / "local", jobs=1, **kw)
    remote = run_access_study(tmp_path / "dask", scheduler=cluster.scheduler_address, **kw)
    assert remote["n_ok"] == local["n_ok"] == 8
    _assert_same_folders(tmp_path / "local", tmp_path / "dask")


@pytest.mark.slow  # the access study on the cluster checks the same equality in seconds
def test_combined_highway_runs_on_the_cluster_equal_local_processes(cluster, tmp_path):
    kw = dict(scenarios="D", runs=2, duration=100.0, warmup=0.0, seed=1, engine="highway",
              progress=False, render_frame=False)
    run_combined_study(tmp_path / "local", jobs=2, **kw)
    remote = run_combined_study(tmp_path / "dask", scheduler=cluster.scheduler_address, **kw)
    assert remote["n_ok"] == 2 and remote["scenarios"]["D"]["vehicles_completed"] > 0
    _assert_same_folders(tmp_path / "local", tmp_path / "dask")


def test_cluster_run_resumes_only_the_missing_run(cluster, tmp_path):
    kw = dict(scenarios="B", runs=3, duration=200.0, engine="gate", progress=False,
              render_frame=False, scheduler=cluster.scheduler_address)
    first = run_access_study(tmp_path, **kw)
    assert (first["n_ok"], first["n_skipped"]) == (3, 0)
    paths = [run_files(tmp_path, "B", r)[0] for r in range(3)]
    mtimes = [p.stat().st_mtime_ns for p in paths]
    paths[1].unlink()
    again = run_access_study(tmp_path, **kw)
    assert (again["n_ok"], again["n_skipped"]) == (3, 2)
    assert paths[1].exists()
    assert [paths[0].stat().st_mtime_ns, paths[2].stat().st_mtime_ns] == [mtimes[0], mtimes[2]]
    assert _strip(again["scenarios"]) == _strip(first["scenarios"])


def test_cli_scheduler_gives_the_local_numbers(cluster, tmp_path):
    args = ["access", "--engine", "gate", "--scenarios", "C", "--runs", "3", "--duration",
            "200", "--no-frame", "--seed", "5"]
    assert main([*args, "--jobs", "1", "--out", str(tmp_path / "local")]) == 0
    assert main([*args, "--scheduler", cluster.scheduler_address,
                 "--out", str(tmp_path / "dask")]) == 0
    _assert_same_folders(tmp_path / "local", tmp_path / "dask")


def test_cli_refuses_jobs_with_scheduler(cluster, tmp_path, capsys):
    assert main(["access", "--engine", "gate", "--jobs", "2", "--scheduler",
                 cluster.scheduler_address, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--jobs" in err and "--scheduler" in err


def test_unreachable_scheduler_is_a_clear_early_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(executors, "SCHEDULER_TIMEOUT_S", 1.0)  # nothing listens: fail in 1 s
    address = f"tcp://127.0.0.1:{_free_port()}"
    with pytest.raises(ExecutorUnavailable) as exc:
        run_access_study(tmp_path / "api", "A", runs=1, duration=200.0, engine="gate",
                         progress=False, render_frame=False, scheduler=address)
    assert "--scheduler" in str(exc.value) and address in str(exc.value)
    assert not list((tmp_path / "api").rglob("*.json"))  # nothing ran, nothing written
    assert main(["combined", "--scenarios", "A", "--runs", "1", "--duration", "150",
                 "--scheduler", address, "--out", str(tmp_path / "cli")]) == 2
    err = capsys.readouterr().err
    assert "--scheduler" in err and address in err and "dask scheduler" in err
    with pytest.raises(ValueError, match="scheduler"):
        connect_scheduler("  ")


def test_missing_dask_names_the_dist_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(ExecutorUnavailable, match=r"dist\b.*extra|\[dist\]"):
        connect_scheduler("tcp://127.0.0.1:8786")


def test_one_run_per_process_engines_refuse_multithreaded_workers(cluster):
    connect_scheduler(cluster.scheduler_address, one_run_per_process=True).close()
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True,
                                  dashboard_address=":0") as wide:
        with pytest.raises(ExecutorUnavailable, match="--nthreads 1"):
            connect_scheduler(wide.scheduler_address, one_run_per_process=True)
