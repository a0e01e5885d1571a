"""Engine-agnostic Monte Carlo runner: seeded tasks, worker processes, resumable results.

An experiment is a list of :class:`RunTask` (scenario x run index), each executed by a
user-supplied run function ``run_fn(task) -> RunResult``. The runner knows nothing about
simulators: the run function decides which engine to use from ``task.engine`` and
``task.config``.

Why it is built this way:

* **Reproducibility independent of parallelism.** Every task carries its own seed, derived from
  the root seed and the pair (scenario name, run index) only. A run draws its randomness from
  that seed alone, so the numbers are the same whatever ``jobs``, whatever order the workers
  finish in, and whatever the number of runs requested (run 3 of scenario "B" gets the same
  seed in a 5-run and a 50-run experiment, so a small experiment is a prefix of a big one).
* **Crash safety and resume.** Each finished run is written at once to
  ``out_dir/runs/<scenario>/run_<run:05d>.json`` (plus ``.npz`` for time series), atomically
  (temp file in the same folder + ``os.replace``), and the JSON is written last, so its
  presence marks a complete run; it records the size and CRC32 of its ``.npz``. Rerunning the
  same command skips runs already done with the same seed, config and engine whose files are
  intact (:func:`~momentum_highway.experiments.runfiles.check_run`); failed runs are retried,
  and a damaged run (a truncated or corrupt file, a missing ``.npz``) is done again with one
  warning line naming the file. A file that cannot be written (disk full, a read-only
  folder) stops the experiment with :class:`~momentum_highway.resultio.ResultWriteError`
  naming it; every run finished before stays.
* **No orphans.** Local worker processes die with this process however it ends (SIGKILL
  included; :mod:`momentum_highway.workers`), and an interrupted experiment
  (KeyboardInterrupt, or SIGTERM turned into one by :mod:`momentum_highway.interrupts`)
  kills its running workers instead of waiting for them.
* **Failure isolation.** An exception in one run is recorded in that run's JSON (type,
  message, traceback) with ``status: "error"``; the other runs go on.
* **Workers compute, the client writes.** Local processes, a LocalCluster or a remote Dask
  cluster (``scheduler=ADDRESS``) only run the simulation and send its result back; this
  process writes every file, through one code path, as results arrive. Workers therefore need
  no shared file system, and the executor changes nothing but where the numbers are computed.

Run functions must be picklable, i.e. defined at module level in an importable module (not in
a notebook cell or as a lambda), because worker processes import them by name. Scripts that use
``jobs > 1`` should guard their entry point with ``if __name__ == "__main__":``.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import csv
import datetime as _dt
import io
import multiprocessing
import os
import platform
import subprocess
import sys
import time
import traceback
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway.experiments.runfiles import (
    DamagedRunError,
    check_run,
    check_scenario_name,
    read_record,
    read_series,
    run_files,
)
from momentum_highway.resultio import (
    ResultWriteError,
    atomic_write,
    to_jsonable,
    write_json_atomic,
    write_npz_atomic,
    write_npz_checked,
)
from momentum_highway.workers import (
    bind_to_parent,
    stop_local_cluster,
    stop_pool,
    watch_parent,
)

__all__ = [
    "CSV_BASE_COLUMNS",
    "BatchRunFn",
    "DamagedRunError",
    "ExecutorUnavailable",
    "ExperimentResult",
    "RunFn",
    "RunResult",
    "ResultWriteError",
    "RunTask",
    "SCHEDULER_TIMEOUT_S",
    "connect_scheduler",
    "derive_seed",
    "flatten_record",
    "load_records",
    "make_tasks",
    "run_experiment",
    "run_files",
    "to_jsonable",
    "write_json_atomic",
    "write_manifest",
    "write_npz_atomic",
    "write_runs_csv",
]

Scalar = float | int | str | bool | None

#: Leading columns of ``runs.csv``; the run's scalars follow (sorted), then ``error``.
CSV_BASE_COLUMNS: tuple[str, ...] = ("study", "scenario", "run", "seed", "status", "wall_time_s")
_CSV_TAIL_COLUMNS: tuple[str, ...] = ("error",)
_RESERVED_SCALARS = frozenset(CSV_BASE_COLUMNS + _CSV_TAIL_COLUMNS)

_EXECUTORS = ("process", "dask")

# Versions reported in manifest.json (distribution names for importlib.metadata).
_MANIFEST_PACKAGES = (
    "numpy",
    "gymnasium",
    "highway-env",
    "matplotlib",
    "tqdm",
    "pandas",
    "dask",
    "distributed",
    "eclipse-sumo",
)


# --------------------------------------------------------------------------------------------
# Tasks and results
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunTask:
    """One Monte Carlo run: everything a worker needs, and nothing else.

    ``config`` is the full, JSON-normalised scenario config of the run (tuples are lists,
    NaN is None), so what the run function sees is exactly what is stored beside its result.
    """

    study: str
    scenario: str
    run: int
    seed: int
    config: dict[str, Any]
    engine: str


@dataclass
class RunResult:
    """What a run function returns.

    ``scalars`` become one row of ``runs.csv`` (values: float, int, str, bool or None; numpy
    scalars are accepted and converted). ``series`` are per-run time series saved in the run's
    ``.npz``; leave it empty to write no ``.npz`` at all.
    """

    scalars: dict[str, Scalar] = field(default_factory=dict)
    series: dict[str, np.ndarray] = field(default_factory=dict)


RunFn = Callable[[RunTask], RunResult]
#: Runs several tasks of one scenario at once; returns one result (or exception) per task.
BatchRunFn = Callable[[Sequence[RunTask]], Sequence["RunResult | BaseException"]]


def derive_seed(root_seed: int, scenario: str, run: int) -> int:
    """Seed of run ``run`` of ``scenario``: a function of these three values only.

    ``SeedSequence(root_seed, spawn_key=(crc32(scenario), run)).generate_state(1)[0]``. CRC32
    (not Python's ``hash``, which is salted per process) keeps it stable across processes,
    machines and Python versions; using the run index as spawn key keeps it independent of
    how many runs or scenarios an experiment asks for.
    """
    if isinstance(root_seed, bool) or not isinstance(root_seed, (int, np.integer)):
        raise TypeError(f"root_seed must be an int, got {type(root_seed).__name__}")
    if root_seed < 0:
        raise ValueError(f"root_seed must be >= 0, got {root_seed}")
    if isinstance(run, bool) or not isinstance(run, (int, np.integer)) or run < 0:
        raise ValueError(f"run must be an int >= 0, got {run!r}")
    key = zlib.crc32(check_scenario_name(scenario).encode("utf-8"))
    seq = np.random.SeedSequence(int(root_seed), spawn_key=(key, int(run)))
    return int(seq.generate_state(1)[0])


def make_tasks(
    study: str,
    scenarios: Mapping[str, Mapping[str, Any]],
    runs: int | Iterable[int],
    root_seed: int,
    engine: str,
) -> list[RunTask]:
    """Tasks for every (scenario, run), scenario-major, with seeds from :func:`derive_seed`.

    ``runs`` is a count (runs 0 .. runs-1) or an explicit iterable of run indices (to add runs
    100-199 to an experiment later, say). Each task gets its own JSON-normalised deep copy of
    its scenario's config, so a run function that mutates its config cannot affect other runs.
    """
    if isinstance(runs, (int, np.integer)) and not isinstance(runs, bool):
        if runs < 0:
            raise ValueError(f"runs must be >= 0, got {runs}")
        run_ids = list(range(int(runs)))
    else:
        run_ids = [int(r) for r in runs]
        if len(set(run_ids)) != len(run_ids):
            raise ValueError("run indices must be unique")
    tasks = []
    for name, config in scenarios.items():
        check_scenario_name(name)
        if not isinstance(config, Mapping):
            raise TypeError(f"config of scenario {name!r} must be a mapping")
        for run in run_ids:
            tasks.append(
                RunTask(
                    study=str(study),
                    scenario=name,
                    run=run,
                    seed=derive_seed(root_seed, name, run),
                    config=to_jsonable(dict(config)),
                    engine=str(engine),
                )
            )
    return tasks


# --------------------------------------------------------------------------------------------
# JSON / NPZ helpers
# --------------------------------------------------------------------------------------------


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _task_fields(task: RunTask) -> dict[str, Any]:
    return {
        "study": task.study,
        "scenario": task.scenario,
        "run": task.run,
        "seed": task.seed,
        "engine": task.engine,
    }


def _clean_scalars(scalars: Mapping[str, Any]) -> dict[str, Scalar]:
    out: dict[str, Scalar] = {}
    for key, value in scalars.items():
        if not isinstance(key, str) or not key:
            raise TypeError(f"scalar names must be non-empty strings, got {key!r}")
        if key in _RESERVED_SCALARS:
            raise ValueError(f"scalar name {key!r} is reserved for a runs.csv column")
        if isinstance(value, np.ndarray) and value.ndim == 0:
            value = value[()]
        if isinstance(value, np.generic):
            value = value.item()
        if value is not None and not isinstance(value, (bool, int, float, str)):
            raise TypeError(
                f"scalar {key!r} must be float, int, str, bool or None, got {type(value).__name__}"
            )
        out[key] = value
    return out


def _error_info(exc: BaseException, tb: str | None = None) -> dict[str, str]:
    return {
        "type": type(exc).__qualname__,
        "message": str(exc),
        "traceback": tb if tb is not None else "".join(traceback.format_exception(exc)),
    }


def _unlink(path: Path) -> None:
    try:
        path.unlink(missing_ok=True)
    except OSError as exc:
        raise ResultWriteError(exc.errno, exc.strerror or str(exc), str(path)) from exc


def _write_error(task: RunTask, out_dir: Path, error: dict[str, str], wall: float) -> None:
    json_path, npz_path = run_files(out_dir, task.scenario, task.run)
    _unlink(npz_path)  # a stale .npz from an earlier run must not be mistaken
    record = {
        **_task_fields(task),
        "status": "error",
        "wall_time_s": wall,
        "finished_utc": _utc_now(),
        "config": task.config,
        "scalars": {},
        "series": [],
        "error": error,
    }
    write_json_atomic(record, json_path)


def _store(task: RunTask, result: Any, root: Path, wall: float, durable: bool = True) -> str:
    """Write one run's files (npz first, JSON last); a bad result is recorded as an error."""
    json_path, npz_path = run_files(root, task.scenario, task.run)
    try:
        if isinstance(result, BaseException):
            raise result
        if isinstance(result, Mapping):  # a bare dict of scalars is accepted too
            result = RunResult(scalars=dict(result))
        if not isinstance(result, RunResult):
            raise TypeError(f"run function must return RunResult, got {type(result).__name__}")
        scalars = _clean_scalars(result.scalars)
        series = dict(result.series or {})
        if series:
            digest = write_npz_checked(series, npz_path, durable=durable).to_json()
        else:
            digest = None
            _unlink(npz_path)
    except ResultWriteError:
        raise  # the folder cannot take files: no other run can be stored either
    except Exception as exc:
        tb = "".join(traceback.format_exception(exc))
        _write_error(task, root, _error_info(exc, tb), wall)
        return "error"
    record = {
        **_task_fields(task),
        "status": "ok",
        "wall_time_s": wall,
        "finished_utc": _utc_now(),
        "config": task.config,
        "scalars": scalars,
        "series": sorted(series),
        "npz": digest,  # size and CRC32: resume trusts the .npz only if it still matches
        "error": None,
    }
    write_json_atomic(record, json_path, durable=durable)  # last: marks the run complete
    return "ok"


@dataclass(frozen=True)
class _Failure:
    """A run function's exception as plain data: what a worker sends back instead of raising.

    Why not the exception itself: a custom exception may not survive pickling to the client,
    and its traceback (a string here) is what the run's JSON records anyway.
    """

    error: dict[str, str]


#: One run's outcome as computed by a worker: (result or failure, wall seconds).
_Outcome = tuple[Any, float]


def _compute_unit(unit: Sequence[RunTask], fn: Any, batched: bool) -> list[_Outcome]:
    """Run one unit (a task, or a batch of one scenario) and return its outcomes; no files.

    Runs in the worker (a local process, a Dask worker, or this process with ``jobs=1``); the
    client writes the files, so workers need no access to the result folder. Exceptions of the
    run function are returned as :class:`_Failure`; a failure of a whole batch is returned for
    every task in it, and each run's wall time is its share of the batch's.
    """
    t0 = time.perf_counter()
    results: list[Any]
    try:
        if batched:
            results = list(fn(list(unit)))
            if len(results) != len(unit):
                raise RuntimeError(f"batch run function returned {len(results)} results for "
                                   f"{len(unit)} tasks")
        else:
            results = [fn(unit[0])]
    except Exception as exc:
        results = [_Failure(_error_info(exc))] * len(unit)
    results = [_Failure(_error_info(r)) if isinstance(r, BaseException) else r
               for r in results]
    wall = (time.perf_counter() - t0) / max(len(unit), 1)
    return [(r, wall) for r in results]


def _store_unit(unit: Sequence[RunTask], outcomes: Sequence[_Outcome], root: Path) -> list[str]:
    """Write the files of every run of a unit (the one place results are written).

    A batch skips the per-file fsync and syncs once at the end instead.
    """
    if len(outcomes) != len(unit):
        raise RuntimeError(f"worker returned {len(outcomes)} outcomes for {len(unit)} tasks")
    durable = len(unit) == 1
    status = []
    for task, (result, wall) in zip(unit, outcomes, strict=True):
        if isinstance(result, _Failure):
            _write_error(task, root, result.error, wall)
            status.append("error")
        else:
            status.append(_store(task, result, root, wall, durable=durable))
    if not durable:
        os.sync()
    return status


def _batches(tasks: Sequence[RunTask], size: int) -> list[list[RunTask]]:
    """Consecutive tasks of one (study, scenario, engine), at most ``size`` per batch."""
    out: list[list[RunTask]] = []
    for task in tasks:
        last = out[-1] if out else None
        if (last and len(last) < size and (last[0].study, last[0].scenario, last[0].engine)
                == (task.study, task.scenario, task.engine)):
            last.append(task)
        else:
            out.append([task])
    return out


# --------------------------------------------------------------------------------------------
# Records, tables
# --------------------------------------------------------------------------------------------


def flatten_record(record: Mapping[str, Any]) -> dict[str, Any]:
    """One tidy row of a run record: the base columns, then its scalars, then ``error``."""
    row: dict[str, Any] = {col: record.get(col) for col in CSV_BASE_COLUMNS}
    scalars = record.get("scalars")
    if isinstance(scalars, Mapping):
        row.update(scalars)
    else:  # already a flat row
        row.update({k: v for k, v in record.items() if k not in row and k not in ("error",)})
    error = record.get("error")
    if isinstance(error, Mapping):
        error = f"{error.get('type', 'Error')}: {error.get('message', '')}"
    row["error"] = error
    return row


def write_runs_csv(records: Iterable[Mapping[str, Any]], path: str | os.PathLike[str]) -> Path:
    """Write the tidy per-run table (one row per run and scenario) atomically; return path.

    Columns: ``study, scenario, run, seed, status, wall_time_s``, every scalar name over all
    records (sorted), then ``error`` (empty when the run succeeded). Missing values and None
    are empty cells, which pandas reads as NaN. Uses the csv module so that writing results
    needs no pandas.
    """
    rows = [flatten_record(r) for r in records]
    fixed = set(CSV_BASE_COLUMNS) | set(_CSV_TAIL_COLUMNS)
    extra = sorted({k for row in rows for k in row if k not in fixed})
    columns = list(CSV_BASE_COLUMNS) + extra + list(_CSV_TAIL_COLUMNS)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, restval="", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if v is None else v) for k, v in row.items()})
    data = buf.getvalue().encode("utf-8")
    path = Path(path)
    atomic_write(path, lambda fh: fh.write(data))
    return path


def load_records(out_dir: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Every run record stored under ``out_dir/runs``, sorted by (scenario, run).

    Lets reports and figures be rebuilt from a result folder without rerunning anything. A
    file that is not a readable run record is left out with one warning line naming it
    (rerunning the command that wrote the folder redoes that run).
    """
    runs_dir = Path(out_dir) / "runs"
    records = []
    for path in sorted(runs_dir.glob("*/run_*.json")):
        record = read_record(path)
        if record is None or not isinstance(record.get("scenario"), str) \
                or isinstance(record.get("run"), bool) or not isinstance(record.get("run"), int):
            print(f"warning: {path}: not a readable run record; left out", file=sys.stderr)
            continue
        records.append(record)
    records.sort(key=lambda r: (r["scenario"], r["run"]))
    return records


@dataclass
class ExperimentResult:
    """Outcome of :func:`run_experiment`.

    ``records`` holds one dict per task, in task order, as loaded from the run JSON files (so
    skipped and freshly run tasks look the same).
    """

    out_dir: Path
    records: list[dict[str, Any]]
    n_ok: int
    n_failed: int
    n_skipped: int
    wall_time: float
    #: Runs found damaged on resume and done again: (the bad file, what was wrong with it).
    damaged: list[tuple[Path, str]] = field(default_factory=list)

    @property
    def n_ran(self) -> int:
        """Tasks executed by this call (the rest were skipped as already done)."""
        return len(self.records) - self.n_skipped

    def frame_rows(self) -> list[dict[str, Any]]:
        """Flat rows (the ``runs.csv`` columns): ``pandas.DataFrame(result.frame_rows())``."""
        return [flatten_record(r) for r in self.records]

    def ok_records(self) -> list[dict[str, Any]]:
        """Only the records of successful runs."""
        return [r for r in self.records if r.get("status") == "ok"]

    def load_series(self, scenario: str, run: int) -> dict[str, np.ndarray]:
        """Time series of one run (empty dict if the run stored none).

        Raises KeyError if the run has no successful record in this folder, and
        :class:`DamagedRunError` if its ``.npz`` is damaged.
        """
        record = read_record(run_files(self.out_dir, scenario, run)[0])
        if record is None or record.get("status") != "ok":
            raise KeyError(f"no successful run {run} of scenario {scenario!r} in {self.out_dir}")
        return read_series(self.out_dir, record)

    def write_csv(self, path: str | os.PathLike[str] | None = None) -> Path:
        """Write ``runs.csv`` (default: ``out_dir/runs.csv``)."""
        return write_runs_csv(self.records, path or self.out_dir / "runs.csv")


# --------------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------------


def _default_jobs() -> int:
    # The cores this process may use (respects taskset / cgroup cpusets), else all cores.
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _progress_bar(total: int, initial: int, desc: str | None, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="run", disable=not enabled)


class ExecutorUnavailable(RuntimeError):
    """The Dask executor cannot be used: dask missing, scheduler unreachable, no fit workers.

    Raised before any run starts, naming ``--scheduler`` and the address (or the ``dist``
    extra), so a typo in an address costs seconds, not a night of queued work.
    """


#: Seconds to wait for a scheduler to answer, and for its first worker to appear.
SCHEDULER_TIMEOUT_S = 10.0


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError as exc:
        raise ExecutorUnavailable(
            "running on Dask (--scheduler, or executor='dask') needs dask.distributed: "
            "pip install 'momentum-highway[dist]' (the dist extra)"
        ) from exc
    return distributed


def _worker_package_version() -> str | None:
    # Runs on each worker (by reference, so it also proves the worker imports the package).
    import momentum_highway

    return getattr(momentum_highway, "__version__", None)


def connect_scheduler(address: str, timeout: float | None = None,
                      one_run_per_process: bool = False) -> Any:
    """A ``distributed.Client`` connected to the scheduler at ``address``, checked for use.

    Checks, each with an :class:`ExecutorUnavailable` naming ``--scheduler`` and the address:
    the scheduler answers within ``timeout`` s (None: ``SCHEDULER_TIMEOUT_S``); at least one
    worker joins within ``timeout`` s; every worker imports this package at the same version as the client (workers import
    run functions by name, and a different version would give different numbers). With
    ``one_run_per_process`` (engines such as SUMO that hold one simulation per process),
    every worker must have a single thread. The caller closes the client.
    """
    if not isinstance(address, str) or not address.strip():
        raise ValueError(f"--scheduler must be a scheduler address such as "
                         f"tcp://host:8786, got {address!r}")
    distributed = _import_distributed()
    import momentum_highway

    address = address.strip()
    timeout = SCHEDULER_TIMEOUT_S if timeout is None else float(timeout)
    try:
        client = distributed.Client(address, timeout=timeout, set_as_default=False)
    except Exception as exc:  # OSError/TimeoutError mostly; a non-scheduler may answer oddly
        raise ExecutorUnavailable(
            f"--scheduler {address}: no Dask scheduler answered within {timeout:g} s "
            f"({type(exc).__name__}: {exc}). Start one with `dask scheduler` and pass the "
            "address it prints (tcp://HOST:8786)") from exc
    try:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except Exception as exc:
            raise ExecutorUnavailable(
                f"--scheduler {address}: the scheduler has no worker after {timeout:g} s; "
                f"start workers with `dask worker {address} --nthreads 1`") from exc
        try:
            versions = client.run(_worker_package_version)
        except Exception as exc:
            raise ExecutorUnavailable(
                f"--scheduler {address}: the workers cannot import momentum_highway "
                f"({type(exc).__name__}: {exc}); install the same version on every worker "
                "machine") from exc
        mine = getattr(momentum_highway, "__version__", None)
        other = {w: v for w, v in versions.items() if v != mine}
        if other:
            raise ExecutorUnavailable(
                f"--scheduler {address}: workers run momentum_highway {sorted(set(other.values()))}"
                f", this client {mine}; install the same version everywhere")
        threads = {w: info.get("nthreads", 1)
                   for w, info in client.scheduler_info()["workers"].items()}
        if one_run_per_process and any(n > 1 for n in threads.values()):
            raise ExecutorUnavailable(
                f"--scheduler {address}: this engine runs one simulation per process, but "
                f"workers have up to {max(threads.values())} threads; start them with "
                f"`dask worker {address} --nthreads 1`")
    except BaseException:
        client.close()
        raise
    return client


def run_experiment(
    tasks: Sequence[RunTask],
    run_fn: RunFn,
    out_dir: str | os.PathLike[str],
    jobs: int | None = None,
    progress: bool = True,
    executor: str = "process",
    desc: str | None = None,
    *,
    mp_context: str | None = None,
    batch_fn: BatchRunFn | None = None,
    batch_size: int = 1,
    scheduler: str | None = None,
    one_run_per_process: bool = False,
) -> ExperimentResult:
    """Run every task not already done, writing each run's files as soon as it finishes.

    Parameters
    ----------
    tasks: from :func:`make_tasks`; (scenario, run) pairs must be unique.
    run_fn: module-level function ``run_fn(task) -> RunResult`` (picklable: workers import it).
    out_dir: result folder; per-run files go to ``out_dir/runs/<scenario>/``.
    jobs: local worker processes (None: the cores available). ``jobs=1`` with the process
        executor runs in this process, without a pool: tracebacks and debuggers work as usual.
        Ignored with ``scheduler`` (the cluster has its own workers).
    progress: show a tqdm bar over runs (skipped runs count as done from the start).
    executor: ``"process"`` (concurrent.futures) or ``"dask"`` (a dask.distributed
        LocalCluster of ``jobs`` single-threaded worker processes; needs the ``dist`` extra).
    desc: progress bar label (default: the study name).
    mp_context: multiprocessing start method for the process pool ("fork", "spawn",
        "forkserver"; None: the platform default).
    batch_fn, batch_size: with ``batch_size > 1`` and a module-level ``batch_fn(tasks)``,
        pending runs of one scenario go to workers ``batch_size`` at a time (an engine that
        steps many runs together); each run's files are still written on their own, and a
        run's result must not depend on the batch it ran in.
    scheduler: address of a running Dask scheduler (``tcp://host:8786``): the units go to
        that cluster instead (see :func:`connect_scheduler` for the checks made first).
    one_run_per_process: the engine holds one simulation per process (SUMO): refuse cluster
        workers with more than one thread.

    Whatever the executor, workers only compute: each returns its runs' results to this
    process, which writes them (npz first, JSON last, atomically) as they arrive, so workers
    need no shared file system and an interrupted experiment keeps every run that landed.
    A task is skipped when its JSON exists with status "ok" and the same seed, config, engine
    and study, and its ``.npz`` (if it recorded series) matches the size and CRC32 in the JSON;
    errors are retried, and a damaged run is done again with one line on stderr naming the
    file (listed in ``ExperimentResult.damaged``). A file that cannot be written raises
    :class:`ResultWriteError` at once (the runs written before stay). Results do not depend on
    ``jobs``, ``executor`` or ``scheduler``, since each run uses only its own seed.
    """
    if executor not in _EXECUTORS:
        raise ValueError(f"executor must be one of {_EXECUTORS}, got {executor!r}")
    if jobs is None:
        jobs = _default_jobs()
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise ValueError(f"jobs must be an int >= 1 or None, got {jobs!r}")
    jobs = int(jobs)
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise ValueError(f"scheduler must be a Dask scheduler address such as "
                         f"tcp://host:8786, got {scheduler!r}")
    tasks = list(tasks)
    seen: set[tuple[str, int]] = set()
    for task in tasks:
        if not isinstance(task, RunTask):
            raise TypeError(f"tasks must be RunTask, got {type(task).__name__}")
        key = (check_scenario_name(task.scenario), task.run)
        if key in seen:
            raise ValueError(f"duplicate task: scenario {task.scenario!r}, run {task.run}")
        seen.add(key)

    root = Path(out_dir)
    root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    pending, damaged = _pending_tasks(tasks, root)
    n_skipped = len(tasks) - len(pending)
    if desc is None and tasks:
        desc = tasks[0].study

    if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) \
            or batch_size < 1:
        raise ValueError(f"batch_size must be an int >= 1, got {batch_size!r}")
    batched = batch_fn is not None and batch_size > 1
    units = _batches(pending, int(batch_size)) if batched else [[t] for t in pending]
    fn: Any = batch_fn if batched else run_fn

    if units:
        bar = lambda: _progress_bar(len(tasks), n_skipped, desc, progress)  # noqa: E731
        if scheduler is not None or executor == "dask":
            _run_dask(units, fn, batched, root, jobs, bar, scheduler, one_run_per_process)
        elif jobs == 1 or len(units) == 1:
            with bar() as pbar:
                for unit in units:
                    _store_unit(unit, _compute_unit(unit, fn, batched), root)
                    pbar.update(len(unit))
        else:
            _run_pool(units, fn, batched, root, jobs, bar, mp_context)

    records = []
    for task in tasks:
        record = read_record(run_files(root, task.scenario, task.run)[0])
        if record is None:  # should not happen: every task ends with a JSON file
            record = {
                **_task_fields(task),
                "status": "error",
                "wall_time_s": None,
                "config": task.config,
                "scalars": {},
                "series": [],
                "error": {"type": "MissingResult", "message": "no result file", "traceback": ""},
            }
        records.append(record)
    n_ok = sum(r.get("status") == "ok" for r in records)
    return ExperimentResult(
        out_dir=root,
        records=records,
        n_ok=n_ok,
        n_failed=len(records) - n_ok,
        n_skipped=n_skipped,
        wall_time=time.perf_counter() - t0,
        damaged=damaged,
    )


#: Damaged runs named one per line on resume; beyond this many, one line counts the rest.
MAX_DAMAGE_LINES = 20


def _pending_tasks(tasks: Sequence[RunTask], root: Path
                   ) -> tuple[list[RunTask], list[tuple[Path, str]]]:
    """Tasks still to run, and the damaged runs among them (each named on stderr).

    Why print here, not warn: the runner is what a long command shows its user, and a damaged
    file must be seen (one line each), not filtered by a warnings configuration.
    """
    pending: list[RunTask] = []
    damaged: list[tuple[Path, str]] = []
    n_changed = 0
    for task in tasks:
        check = check_run(task, root)
        if check.state == "done":
            continue
        pending.append(task)
        if check.state == "changed":
            n_changed += 1
        elif check.state == "damaged":
            damaged.append((check.path, check.reason))
            if len(damaged) <= MAX_DAMAGE_LINES:
                print(check.warning(), file=sys.stderr)
    if len(damaged) > MAX_DAMAGE_LINES:
        print(f"warning: {len(damaged) - MAX_DAMAGE_LINES} more damaged run(s) under "
              f"{root / 'runs'}; they are done again", file=sys.stderr)
    if n_changed:
        print(f"note: {n_changed} run(s) under {root / 'runs'} were made with another seed, "
              "config, engine or study and are done again", file=sys.stderr)
    return pending, damaged


def _run_pool(units, fn, batched, root, jobs, bar, mp_context) -> None:
    ctx = multiprocessing.get_context(mp_context) if mp_context else None
    pool = cf.ProcessPoolExecutor(max_workers=min(jobs, len(units)), mp_context=ctx,
                                  initializer=bind_to_parent, initargs=(os.getpid(),))
    try:
        # Submit before creating the bar: with the fork start method the workers then start
        # before tqdm's refresh thread (when this is the process's first bar).
        futures = {pool.submit(_compute_unit, u, fn, batched): u for u in units}
        with bar() as pbar:
            for fut in cf.as_completed(futures):
                unit = futures.pop(fut)  # drop the reference: results are not kept in memory
                _collect(fut.result, unit, root)
                pbar.update(len(unit))
    except BaseException:
        # Interrupted, or the folder cannot take files: what is running would be lost anyway.
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def _collect(get_result: Callable[[], Any], unit: list[RunTask], root: Path) -> None:
    """Write what a worker returned; record an infrastructure failure against its tasks.

    Exceptions of run functions come back as data (:class:`_Failure`); an exception here is
    the infrastructure's (a worker killed, a result that cannot be unpickled). It is recorded
    against the unit's tasks so the experiment goes on and a rerun retries them.
    """
    try:
        outcomes = get_result()
    except Exception as exc:
        for task in unit:
            _write_error(task, root, _error_info(exc), float("nan"))
        return
    _store_unit(unit, outcomes, root)


def _run_dask(units, fn, batched, root, jobs, bar, scheduler, one_run_per_process) -> None:
    distributed = _import_distributed()
    with contextlib.ExitStack() as stack:
        cluster = None
        if scheduler is None:
            cluster = stack.enter_context(distributed.LocalCluster(
                n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None))
            client = stack.enter_context(distributed.Client(cluster, set_as_default=False))
            # Our own worker processes: they die with this one (a remote cluster's are not ours).
            client.run(watch_parent, os.getpid())
        else:
            client = stack.enter_context(
                connect_scheduler(scheduler, one_run_per_process=one_run_per_process))
        # pure=False: two units with equal arguments (a rerun from another client) must not
        # be merged by the scheduler into one task.
        futures = {client.submit(_compute_unit, u, fn, batched, pure=False): u for u in units}
        try:
            with bar() as pbar:
                for fut in distributed.as_completed(list(futures), loop=client.loop):
                    unit = futures.pop(fut)
                    _collect(fut.result, unit, root)
                    fut.release()  # the worker may drop the result now
                    pbar.update(len(unit))
        except BaseException:
            # Interrupted: take the remaining work back off a shared cluster, and stop our
            # own workers now rather than after their running tasks.
            client.cancel(list(futures))
            if cluster is not None:
                stop_local_cluster(cluster)
            raise


# --------------------------------------------------------------------------------------------
# Manifest
# --------------------------------------------------------------------------------------------


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _git_commit() -> str | None:
    # Only for a source checkout (editable install); an installed copy in site-packages may
    # sit inside some unrelated repository whose commit would be misleading.
    here = Path(__file__).resolve().parent
    if "site-packages" in here.parts:
        return None
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return None
    commit = out.stdout.strip()
    return commit if out.returncode == 0 and commit else None


def write_manifest(
    out_dir: str | os.PathLike[str],
    *,
    study: str,
    engine: str,
    config: Any,
    root_seed: int,
    tasks: Sequence[RunTask],
    wall_time: float,
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``out_dir/manifest.json``: everything needed to reproduce and audit the folder.

    Holds the full config, the root seed and every task's seed, Python and platform, versions
    of momentum_highway and its main dependencies (null when not installed), the engine, the
    wall time, the command line, the git commit of the package (when it is a checkout) and a
    UTC timestamp. ``extra`` adds top-level keys (it may not overwrite the standard ones).
    """
    import momentum_highway

    seeds: dict[str, dict[str, int]] = {}
    for task in tasks:
        seeds.setdefault(task.scenario, {})[str(task.run)] = task.seed
    packages = {"momentum_highway": getattr(momentum_highway, "__version__", None)}
    packages.update({name: _version(name) for name in _MANIFEST_PACKAGES})
    manifest: dict[str, Any] = {
        "study": study,
        "engine": engine,
        "root_seed": root_seed,
        "n_tasks": len(tasks),
        "scenarios": sorted(seeds),
        "config": config,
        "seeds": seeds,
        "seed_derivation": (
            "SeedSequence(root_seed, spawn_key=(zlib.crc32(scenario.encode()), run))"
            ".generate_state(1)[0]"
        ),
        "wall_time_s": wall_time,
        "python": sys.version,
        "platform": {
            "system": platform.system(),
            "release": platform.release(),
            "machine": platform.machine(),
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
        },
        "packages": packages,
        "git_commit": _git_commit(),
        "command": list(sys.argv),
        "created_utc": _utc_now(),
    }
    for key, value in (extra or {}).items():
        if key in manifest:
            raise ValueError(f"extra key {key!r} would overwrite a standard manifest key")
        manifest[key] = value
    return write_json_atomic(manifest, Path(out_dir) / "manifest.json")
