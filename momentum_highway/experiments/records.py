"""Run records: how one run's files are written, and the tables made from the records.

Every result file is written here, from the client process only (workers compute, the client
writes): the ``.npz`` first, the JSON record last (its presence marks a complete run), each
atomically. `store_run` returns the record it wrote, so a study never reads a run's JSON
straight back after writing it.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import os
import sys
import traceback
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway.experiments.runfiles import (
    DamagedRunError,
    read_record,
    read_series,
    record_damage,
    run_files,
)
from momentum_highway.experiments.tasks import RunResult, RunTask, Scalar
from momentum_highway.resultio import (
    EncodedNpz,
    ResultWriteError,
    atomic_write,
    to_jsonable,
    write_json_atomic,
    write_npz_checked,
)

__all__ = ["CSV_BASE_COLUMNS", "ExperimentResult", "flatten_record", "load_records",
           "write_runs_csv"]

CSV_BASE_COLUMNS: tuple[str, ...] = ("study", "scenario", "run", "seed", "status", "wall_time_s")
"""Leading columns of ``runs.csv``; the run's scalars follow (sorted), then ``error``."""
_CSV_TAIL_COLUMNS: tuple[str, ...] = ("error",)
_RESERVED_SCALARS = frozenset(CSV_BASE_COLUMNS + _CSV_TAIL_COLUMNS)


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def task_fields(task: RunTask) -> dict[str, Any]:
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


def error_info(exc: BaseException, tb: str | None = None) -> dict[str, str]:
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


def write_error_record(task: RunTask, out_dir: Path, error: dict[str, str], wall: float
                 ) -> dict[str, Any]:
    """Record a failed run; return its record as written."""
    json_path, npz_path = run_files(out_dir, task.scenario, task.run)
    _unlink(npz_path)  # a stale .npz from an earlier run must not be mistaken
    record = {
        **task_fields(task),
        "status": "error",
        "wall_time_s": wall,
        "finished_utc": utc_now(),
        "config": task.config,
        "scalars": {},
        "series": [],
        "error": error,
    }
    record = to_jsonable(record)  # what a reader of the file gets (NaN is null, tuples lists)
    write_json_atomic(record, json_path)
    return record


def store_run(task: RunTask, result: Any, root: Path, wall: float, durable: bool = True
           ) -> dict[str, Any]:
    """Write one run's files (npz first, JSON last); a bad result is recorded as an error.

    Returns the record as written (JSON-normalised), so the caller keeps it instead of
    reading the file back.
    """
    json_path, npz_path = run_files(root, task.scenario, task.run)
    try:
        if isinstance(result, BaseException):
            raise result
        if isinstance(result, Mapping):  # a bare dict of scalars is accepted too
            result = RunResult(scalars=dict(result))
        if not isinstance(result, RunResult):
            raise TypeError(f"run function must return RunResult, got {type(result).__name__}")
        scalars = _clean_scalars(result.scalars)
        series = result.series
        if isinstance(series, EncodedNpz):  # encoded by the worker (executors)
            names = sorted(series.names)
        else:
            series = dict(series or {})
            names = sorted(series)
        if names:
            digest = write_npz_checked(series, npz_path, durable=durable).to_json()
        else:
            digest = None
            _unlink(npz_path)
    except ResultWriteError:
        raise  # the folder cannot take files: no other run can be stored either
    except Exception as exc:
        tb = "".join(traceback.format_exception(exc))
        return write_error_record(task, root, error_info(exc, tb), wall)
    record = {
        **task_fields(task),
        "status": "ok",
        "wall_time_s": wall,
        "finished_utc": utc_now(),
        "config": task.config,
        "scalars": scalars,
        "series": names,
        "npz": digest,  # size and CRC32: resume trusts the .npz only if it still matches
        "error": None,
    }
    record = to_jsonable(record)
    problem = record_damage(record)  # what a reader would refuse is not written as a result
    if problem is not None:
        _unlink(npz_path)
        return write_error_record(task, root, error_info(ValueError(
            f"the run returned {problem}")), wall)
    write_json_atomic(record, json_path, durable=durable)  # last: marks the run complete
    return record



def flatten_record(record: Mapping[str, Any]) -> dict[str, Any]:
    """One tidy row of a run record: the base columns, then its scalars, then ``error``.

    Parameters
    ----------
    record : mapping
        A run record (as in its JSON file), or a row already flat.

    Returns
    -------
    dict
        [`CSV_BASE_COLUMNS`][momentum_highway.experiments.records.CSV_BASE_COLUMNS] (None
        where missing), the scalars, and ``error`` as ``"Type: message"`` (None when the run
        succeeded).

    Examples
    --------
    >>> row = flatten_record({"study": "access", "scenario": "A", "run": 0, "seed": 1,
    ...                       "status": "ok", "scalars": {"risk_self": 0.5}, "error": None})
    >>> row["risk_self"], row["error"], row["wall_time_s"]
    (0.5, None, None)
    """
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

    Parameters
    ----------
    records : iterable of mapping
        Run records ([`load_records`][momentum_highway.experiments.records.load_records], or
        an [`ExperimentResult`][momentum_highway.experiments.records.ExperimentResult]'s).
    path : str or os.PathLike
        The CSV file to write (replaced atomically).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ResultWriteError
        An OSError, when the file cannot be written.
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
    file that is not a readable run record, or whose numbers cannot be trusted (non-finite,
    out of range, negative times or counts: ``runfiles.record_damage``), is left out with one
    warning line naming it (rerunning the command that wrote the folder redoes that run).

    Parameters
    ----------
    out_dir : str or os.PathLike
        A result folder (the ``--out`` of a study, sweep or evaluation).

    Returns
    -------
    list of dict
        The records as in their JSON files, failed runs included (``status`` says which);
        empty when the folder has no ``runs/``.
    """
    runs_dir = Path(out_dir) / "runs"
    records = []
    for path in sorted(runs_dir.glob("*/run_*.json")):
        record = read_record(path)
        if record is None or not isinstance(record.get("scenario"), str) \
                or isinstance(record.get("run"), bool) or not isinstance(record.get("run"), int):
            print(f"warning: {path}: not a readable run record; left out", file=sys.stderr)
            continue
        problem = record_damage(record)
        if problem is not None:
            print(f"warning: {path}: damaged ({problem}); left out", file=sys.stderr)
            continue
        records.append(record)
    records.sort(key=lambda r: (r["scenario"], r["run"]))
    return records


@dataclass
class ExperimentResult:
    """Outcome of ``experiments.runner.run_experiment``.

    ``records`` holds one dict per task, in task order, exactly as in its run's JSON file
    (read once on resume for a skipped run, kept as written for a fresh one), so skipped and
    freshly run tasks look the same.

    Parameters
    ----------
    out_dir : pathlib.Path
        The result folder.
    records : list of dict
        One record per task, in task order.
    n_ok : int
        Tasks whose run succeeded (run now or skipped as done).
    n_failed : int
        Tasks whose run failed.
    n_skipped : int
        Tasks skipped as already done.
    wall_time : float
        The call's wall time, s.
    damaged : list of tuple, default []
        Runs found damaged on resume and done again: (the bad file, what was wrong with it).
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

        Parameters
        ----------
        scenario : str
            The run's scenario (its folder under ``runs/``).
        run : int
            The run's index.

        Returns
        -------
        dict of str to numpy.ndarray

        Raises
        ------
        KeyError
            When the run has no successful record in this folder.
        DamagedRunError
            A ValueError, when its record or ``.npz`` is damaged.
        """
        path = run_files(self.out_dir, scenario, run)[0]
        record = read_record(path)
        if record is None or record.get("status") != "ok":
            raise KeyError(f"no successful run {run} of scenario {scenario!r} in {self.out_dir}")
        problem = record_damage(record)
        if problem is not None:
            raise DamagedRunError(f"{path}: damaged ({problem}); rerun the command that wrote "
                                  f"{self.out_dir} to do that run again")
        return read_series(self.out_dir, record)

    def write_csv(self, path: str | os.PathLike[str] | None = None) -> Path:
        """Write ``runs.csv``.

        See [`write_runs_csv`][momentum_highway.experiments.records.write_runs_csv].

        Parameters
        ----------
        path : str or os.PathLike, optional
            The file; default ``out_dir/runs.csv``.

        Returns
        -------
        pathlib.Path
            The file written.
        """
        return write_runs_csv(self.records, path or self.out_dir / "runs.csv")

