"""Engine-agnostic Monte Carlo runner: seeded tasks, worker processes, resumable results.

An experiment is a list of `RunTask` (scenario x run index), each executed by a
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
  intact (`check_run`); failed runs are retried,
  and a damaged run (a truncated or corrupt file, a missing ``.npz``) is done again with one
  warning line naming the file. A file that cannot be written (disk full, a read-only
  folder) stops the experiment with `ResultWriteError`
  naming it; every run finished before stays.
* **No orphans.** Local worker processes die with this process however it ends (SIGKILL
  included; `momentum_highway.workers`), and an interrupted experiment
  (KeyboardInterrupt, or SIGTERM turned into one by `momentum_highway.interrupts`)
  kills its running workers instead of waiting for them.
* **Failure isolation.** An exception in one run is recorded in that run's JSON (type,
  message, traceback) with ``status: "error"``; the other runs go on.
* **Workers compute, the client writes.** Local processes, a LocalCluster or a remote Dask
  cluster (``scheduler=ADDRESS``) only run the simulation and send its result back; this
  process writes every file, through one code path, as results arrive. Workers therefore need
  no shared file system, and the executor changes nothing but where the numbers are computed.

Where each part lives (this module keeps `run_experiment` and re-exports the rest):
`tasks` (tasks, results, seeds),
[`records`][momentum_highway.experiments.records] (writing a run's files, records, ``runs.csv``),
`executors` (this process, a pool, Dask) and
`manifest`. A study's steps after the runs are
`pipeline`'s.

Run functions must be picklable, i.e. defined at module level in an importable module (not in
a notebook cell or as a lambda), because worker processes import them by name. Scripts that use
``jobs > 1`` should guard their entry point with ``if __name__ == "__main__":``.
"""
from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

# The runner's public names stay importable from here (docs, tests and studies import them):
# each lives in the module of its own section - tasks, records, executors, manifest.
from momentum_highway.experiments.executors import (
    EXECUTORS,
    SCHEDULER_TIMEOUT_S,
    ExecutorUnavailable,
    batches,
    compute_unit,
    connect_scheduler,
    default_jobs,
    progress_bar,
    run_dask,
    run_pool,
    store_unit,
)
from momentum_highway.experiments.manifest import write_manifest
from momentum_highway.experiments.records import (
    CSV_BASE_COLUMNS,
    ExperimentResult,
    flatten_record,
    load_records,
    task_fields,
    write_runs_csv,
)
from momentum_highway.experiments.runfiles import (
    DamagedRunError,
    check_run,
    check_scenario_name,
    run_files,
)
from momentum_highway.experiments.tasks import (
    BatchRunFn,
    RunFn,
    RunResult,
    RunTask,
    Scalar,
    derive_seed,
    make_tasks,
)
from momentum_highway.resultio import (
    ResultWriteError,
    to_jsonable,
    write_json_atomic,
    write_npz_atomic,
)

__all__ = [
    "CSV_BASE_COLUMNS",
    "MAX_DAMAGE_LINES",
    "BatchRunFn",
    "DamagedRunError",
    "ExecutorUnavailable",
    "ExperimentResult",
    "RunFn",
    "RunResult",
    "ResultWriteError",
    "RunTask",
    "SCHEDULER_TIMEOUT_S",
    "Scalar",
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
    on_started: Callable[[], None] | None = None,
) -> ExperimentResult:
    """Run every task not already done, writing each run's files as soon as it finishes.

    Whatever the executor, workers only compute: each returns its runs' results to this
    process, which writes them (npz first, JSON last, atomically) as they arrive, so workers
    need no shared file system and an interrupted experiment keeps every run that landed.
    A task is skipped when its JSON exists with status "ok" and the same seed, config, engine
    and study, and its ``.npz`` (if it recorded series) matches the size and CRC32 in the JSON;
    errors are retried, and a damaged run is done again with one line on stderr naming the
    file (listed in ``ExperimentResult.damaged``). A file that cannot be written raises
    `ResultWriteError` at once (the runs written before stay). Results do not depend on
    ``jobs``, ``executor`` or ``scheduler``, since each run uses only its own seed.

    Parameters
    ----------
    tasks : sequence of RunTask
        From `make_tasks`; (scenario, run) pairs must be unique.
    run_fn : callable
        Module-level function ``run_fn(task) -> RunResult`` (picklable: workers import it).
    out_dir : str or os.PathLike
        The result folder (created); per-run files go to ``out_dir/runs/<scenario>/``.
    jobs : int, optional
        Local worker processes (None: the cores available). ``jobs=1`` with the process
        executor runs in this process, without a pool: tracebacks and debuggers work as
        usual. Ignored with ``scheduler`` (the cluster has its own workers).
    progress : bool, default True
        Show a tqdm bar over runs (skipped runs count as done from the start).
    executor : str, default "process"
        ``"process"`` (concurrent.futures) or ``"dask"`` (a dask.distributed LocalCluster of
        ``jobs`` single-threaded worker processes; needs the ``dist`` extra).
    desc : str, optional
        Progress bar label (default: the study name).
    mp_context : str, optional
        Multiprocessing start method for the process pool (``"fork"``, ``"spawn"``,
        ``"forkserver"``; None: the platform default).
    batch_fn : callable, optional
        A module-level ``batch_fn(tasks) -> list of RunResult``: with ``batch_size > 1``,
        pending runs of one scenario go to workers ``batch_size`` at a time (an engine that
        steps many runs together); each run's files are still written on their own, and a
        run's result must not depend on the batch it ran in.
    batch_size : int, default 1
        Runs per batch (>= 1).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``): the units go to that
        cluster instead (see `connect_scheduler` for the checks made first).
    one_run_per_process : bool, default False
        The engine holds one simulation per process (SUMO): refuse cluster workers with more
        than one thread.
    on_started : callable, optional
        Called once in this process when the workers (a pool or a cluster) have every unit,
        or before the first unit when this process computes them, to prepare what comes
        after the runs meanwhile (a study loads its plotting code on a thread). Not called
        when no run is left to do.

    Returns
    -------
    ExperimentResult
        One record per task, in task order, and the counts.

    Raises
    ------
    ValueError
        For an unknown executor, a bad ``jobs``, ``batch_size`` or ``scheduler``, a duplicate
        task, or a bad scenario name.
    TypeError
        For a task that is not a ``RunTask``.
    ResultWriteError
        When a result file cannot be written.
    ExecutorUnavailable
        When the Dask executor or scheduler cannot be used.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    if jobs is None:
        jobs = default_jobs()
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
    pending, damaged, done = _pending_tasks(tasks, root)
    n_skipped = len(tasks) - len(pending)
    if desc is None and tasks:
        desc = tasks[0].study

    if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) \
            or batch_size < 1:
        raise ValueError(f"batch_size must be an int >= 1, got {batch_size!r}")
    batched = batch_fn is not None and batch_size > 1
    units = batches(pending, int(batch_size)) if batched else [[t] for t in pending]
    fn: Any = batch_fn if batched else run_fn

    # The records written by this call, kept as written: a run's JSON is not read back.
    written: dict[tuple[str, int], dict[str, Any]] = {}

    def keep(records: list[dict[str, Any]]) -> None:
        written.update(((r["scenario"], r["run"]), r) for r in records)

    if units:
        bar = lambda: progress_bar(len(tasks), n_skipped, desc, progress)  # noqa: E731
        if scheduler is not None or executor == "dask":
            run_dask(units, fn, batched, root, jobs, bar, scheduler, one_run_per_process, keep,
                     on_started)
        elif jobs == 1 or len(units) == 1:
            if on_started is not None:  # the kernels release the GIL part of the time
                on_started()
            with bar() as pbar:
                for unit in units:
                    keep(store_unit(unit, compute_unit(unit, fn, batched), root))
                    pbar.update(len(unit))  # (the next unit trims what this one left)
        else:
            run_pool(units, fn, batched, root, jobs, bar, mp_context, keep, on_started)

    records = []
    for task in tasks:
        key = (task.scenario, task.run)
        record = written.get(key) or done.get(key)
        if record is None:  # should not happen: every task ends with a record
            record = {
                **task_fields(task),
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


MAX_DAMAGE_LINES = 20
"""Damaged runs named one per line on resume; beyond this many, one line counts the rest."""


def _pending_tasks(tasks: Sequence[RunTask], root: Path
                   ) -> tuple[list[RunTask], list[tuple[Path, str]],
                              dict[tuple[str, int], dict[str, Any]]]:
    """Tasks still to run, the damaged runs among them (each named on stderr), and the
    records of the runs already done (read once here, with their files checked).

    Why print here, not warn: the runner is what a long command shows its user, and a damaged
    file must be seen (one line each), not filtered by a warnings configuration.
    """
    pending: list[RunTask] = []
    damaged: list[tuple[Path, str]] = []
    done: dict[tuple[str, int], dict[str, Any]] = {}
    n_changed = 0
    for task in tasks:
        check = check_run(task, root)
        if check.state == "done":
            done[(task.scenario, task.run)] = check.record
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
    return pending, damaged, done
