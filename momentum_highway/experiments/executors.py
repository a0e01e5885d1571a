"""Executors of the runner: where runs are computed (this process, a pool, a Dask cluster).

Whatever the executor, workers only compute and send each run's result back; this process
writes the files ([`records`][momentum_highway.experiments.records]) as results arrive.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from momentum_highway.experiments.records import error_info, store_run, write_error_record
from momentum_highway.experiments.tasks import RunResult, RunTask
from momentum_highway.memory import release_free_memory
from momentum_highway.resultio import EncodedNpz, sync_filesystem
from momentum_highway.workers import (
    bind_to_parent,
    stop_local_cluster,
    stop_pool,
    watch_parent,
)

__all__ = ["EXECUTORS", "SCHEDULER_TIMEOUT_S", "ExecutorUnavailable", "connect_scheduler"]

EXECUTORS = ("process", "dask")
"""The ``executor`` values `run_experiment` takes."""

@dataclass(frozen=True)
class _Failure:
    """A run function's exception as plain data: what a worker sends back instead of raising.

    Why not the exception itself: a custom exception may not survive pickling to the client,
    and its traceback (a string here) is what the run's JSON records anyway.
    """

    error: dict[str, str]


_Outcome = tuple[Any, float]
"""One run's outcome as computed by a worker: (result or failure, wall seconds)."""


def compute_unit(unit: Sequence[RunTask], fn: Any, batched: bool) -> list[_Outcome]:
    """Run one unit (a task, or a batch of one scenario) and return its outcomes; no files.

    Runs in the worker (a local process, a Dask worker, or this process with ``jobs=1``); the
    client writes the files, so workers need no access to the result folder. Exceptions of the
    run function are returned as `_Failure`; a failure of a whole batch is returned for
    every task in it, and each run's wall time is its share of the batch's.
    """
    release_free_memory()  # what the unit before left behind (its results are sent)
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
        results = [_Failure(error_info(exc))] * len(unit)
    results = [_Failure(error_info(r)) if isinstance(r, BaseException) else _encoded(r)
               for r in results]
    wall = (time.perf_counter() - t0) / max(len(unit), 1)
    return [(r, wall) for r in results]


def _encoded(result: Any) -> Any:
    """A run's series as the bytes of its ``.npz``, encoded where the run was computed.

    Deflate is most of the cost of storing a run: done here, it is spread over the workers
    instead of queued in the one process that writes the files, and the result sent back is
    the compressed file. Series that cannot be encoded (an object array) fail their run, as
    they would when written.
    """
    if not isinstance(result, RunResult) or not result.series \
            or isinstance(result.series, EncodedNpz):
        return result
    try:
        return dataclasses.replace(result, series=EncodedNpz.of(result.series))
    except Exception as exc:
        return _Failure(error_info(exc))


def store_unit(unit: Sequence[RunTask], outcomes: Sequence[_Outcome], root: Path
                ) -> list[dict[str, Any]]:
    """Write the files of every run of a unit (the one place results are written); return
    the records written.

    A batch skips the per-file fsync and syncs once at the end instead.
    """
    if len(outcomes) != len(unit):
        raise RuntimeError(f"worker returned {len(outcomes)} outcomes for {len(unit)} tasks")
    durable = len(unit) == 1
    records = []
    for task, (result, wall) in zip(unit, outcomes, strict=True):
        if isinstance(result, _Failure):
            records.append(write_error_record(task, root, result.error, wall))
        else:
            records.append(store_run(task, result, root, wall, durable=durable))
    if not durable:
        sync_filesystem(root)
    return records


Keep = Callable[[list[dict[str, Any]]], None]
"""Takes the records of a unit just written (the runner keeps them: no file is read back)."""


def batches(tasks: Sequence[RunTask], size: int) -> list[list[RunTask]]:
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


def default_jobs() -> int:
    # The cores this process may use (respects taskset / cgroup cpusets), else all cores.
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def progress_bar(total: int, initial: int, desc: str | None, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="run", disable=not enabled)


class ExecutorUnavailable(RuntimeError):
    """The Dask executor cannot be used: dask missing, scheduler unreachable, no fit workers.

    Raised before any run starts, naming ``--scheduler`` and the address (or the ``dist``
    extra), so a typo in an address costs seconds, not a night of queued work.
    """


SCHEDULER_TIMEOUT_S = 10.0
"""Seconds to wait for a scheduler to answer, and for its first worker to appear."""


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


def check_scheduler_address(address: str) -> None:
    """Refuse, in one line naming ``--scheduler``, an address no scheduler can have.

    Parsed as ``distributed`` parses it, before a ``Client`` is made: a client that fails on
    a malformed address ("notaurl": no port) is left half-built, and its ``__del__`` then
    waits 20 s and prints a traceback after the command's own message.
    """
    from distributed.comm.addressing import parse_address, parse_host_port

    example = "give one such as tcp://host:8786"
    try:
        scheme, location = parse_address(address)
        if scheme not in ("tcp", "tls", "ws", "wss"):
            return  # inproc://, ucx://, ...: distributed's own checks apply
        host, port = parse_host_port(location)
    except (ValueError, TypeError) as exc:
        why = "the port must be a number" if "invalid literal" in str(exc) else str(exc)
        raise ValueError(f"--scheduler {address}: not a scheduler address ({why}); "
                         f"{example}") from None
    if not host:
        raise ValueError(f"--scheduler {address}: not a scheduler address (no host); {example}")
    if not 1 <= int(port) <= 65535:
        raise ValueError(f"--scheduler {address}: the port must be in [1, 65535] (got {port}); "
                         f"{example}")


def connect_scheduler(address: str, timeout: float | None = None,
                      one_run_per_process: bool = False) -> Any:
    """A ``distributed.Client`` connected to the scheduler at ``address``, checked for use.

    Checks, each with an `ExecutorUnavailable` naming ``--scheduler`` and the address:
    the scheduler answers within ``timeout`` s (None: ``SCHEDULER_TIMEOUT_S``); at least one
    worker joins within ``timeout`` s; every worker imports this package at the same version as the client (workers import
    run functions by name, and a different version would give different numbers). With
    ``one_run_per_process`` (engines such as SUMO that hold one simulation per process),
    every worker must have a single thread. The caller closes the client.

    Parameters
    ----------
    address : str
        The scheduler's address, e.g. ``tcp://host:8786``.
    timeout : float, optional
        Seconds to wait for the scheduler and for a worker; None: ``SCHEDULER_TIMEOUT_S``.
    one_run_per_process : bool, default False
        Require single-threaded workers.

    Returns
    -------
    distributed.Client

    Raises
    ------
    ValueError
        For an empty or malformed address.
    ExecutorUnavailable
        When dask is missing, or a check above fails.
    """
    if not isinstance(address, str) or not address.strip():
        raise ValueError(f"--scheduler must be a scheduler address such as "
                         f"tcp://host:8786, got {address!r}")
    distributed = _import_distributed()
    import momentum_highway

    address = address.strip()
    check_scheduler_address(address)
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


def run_pool(units, fn, batched, root, jobs, bar, mp_context, keep: Keep,
             started: Callable[[], None] | None = None) -> None:
    ctx = multiprocessing.get_context(mp_context) if mp_context else None
    pool = cf.ProcessPoolExecutor(max_workers=min(jobs, len(units)), mp_context=ctx,
                                  initializer=bind_to_parent, initargs=(os.getpid(),))
    try:
        # Submit before creating the bar: with the fork start method the workers then start
        # before tqdm's refresh thread (when this is the process's first bar).
        futures = {pool.submit(compute_unit, u, fn, batched): u for u in units}
        if started is not None:  # after the submits: the workers are forked by now
            started()
        with bar() as pbar:
            for fut in cf.as_completed(futures):
                unit = futures.pop(fut)  # drop the reference: results are not kept in memory
                keep(_collect(fut.result, unit, root))
                del fut  # the last reference to the unit's results, written now
                release_free_memory()
                pbar.update(len(unit))
    except BaseException:
        # Interrupted, or the folder cannot take files: what is running would be lost anyway.
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def _collect(get_result: Callable[[], Any], unit: list[RunTask], root: Path
             ) -> list[dict[str, Any]]:
    """Write what a worker returned; record an infrastructure failure against its tasks.

    Exceptions of run functions come back as data (`_Failure`); an exception here is
    the infrastructure's (a worker killed, a result that cannot be unpickled). It is recorded
    against the unit's tasks so the experiment goes on and a rerun retries them.
    """
    try:
        outcomes = get_result()
    except Exception as exc:
        return [write_error_record(task, root, error_info(exc), float("nan")) for task in unit]
    return store_unit(unit, outcomes, root)


def run_dask(units, fn, batched, root, jobs, bar, scheduler, one_run_per_process,
             keep: Keep, started: Callable[[], None] | None = None) -> None:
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
        futures = {client.submit(compute_unit, u, fn, batched, pure=False): u for u in units}
        if started is not None:
            started()
        try:
            with bar() as pbar:
                for fut in distributed.as_completed(list(futures), loop=client.loop):
                    unit = futures.pop(fut)
                    keep(_collect(fut.result, unit, root))
                    fut.release()  # the worker may drop the result now
                    del fut
                    release_free_memory()
                    pbar.update(len(unit))
        except BaseException:
            # Interrupted: take the remaining work back off a shared cluster, and stop our
            # own workers now rather than after their running tasks.
            client.cancel(list(futures))
            if cluster is not None:
                stop_local_cluster(cluster)
            raise
