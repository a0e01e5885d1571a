"""The files of one finished run: where they live, how they are read, and whether to trust them.

A run is ``runs/<scenario>/run_NNNNN.json`` (its record, written last) and, if it recorded time
series, ``run_NNNNN.npz`` beside it; the record holds the ``.npz``'s size and CRC32
(``"npz"``, written before the record). Nothing is trusted on its name alone: on resume
`check_run` reads both files of every finished run and says whether the run is done,
missing, failed, made with other inputs, or damaged (and why, naming the file), and
`read_series` refuses a damaged ``.npz`` with `DamagedRunError` instead of a
``zipfile.BadZipFile`` deep inside a summary.

Why size + CRC32 and not opening the zip: a stat catches truncation without reading, and the
CRC reads each byte once at memory speed without inflating anything, so checking the 3600
runs of the paper's size takes seconds; a record written before the digest existed is checked
the slow way (every zip member inflated and its CRC checked).

A record is checked like any input (`value_problem`): its numbers must be finite and
within `MAX_MAGNITUDE`, those that cannot be negative by their name (times ``*_s``,
risks ``risk_*``, counts, distances ``*_m``, masses ``*_kg``, shares) must not be, and a
number-named scalar (a unit suffix, a risk, a count) must be a number. A record edited to hold
``NaN``, ``1e308``, ``"abc"`` or a negative time is damaged: redone on resume, with the file
named, and never summarised.
"""

from __future__ import annotations

import json
import math
import os
import re
import zipfile
import zlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway.experiments.tasks import RunTask, check_scenario_name
from momentum_highway.resultio import (
    FileDigest,
    bytes_damage,
    decode_npz,
    file_damage,
    npz_damage,
    to_jsonable,
)

__all__ = ["MAX_MAGNITUDE", "DamagedRunError", "RunCheck", "check_run", "check_scenario_name",
           "read_record", "read_series", "record_damage", "run_files", "value_problem"]

MAX_MAGNITUDE = 1e12
"""The largest magnitude a run's number may have: far beyond any time, distance, risk or count
of a run, far below where arithmetic on it overflows or prints 300 digits."""

# By name, the scalars that are numbers (a unit suffix, a risk, a count) and those of them
# that cannot be negative. Names outside both may hold text, booleans or None.
_UNITS = r"(_s|_kmh|_mps|_m|_kg|_veh_per_min|_per_hour|_kg_mps)$"
_NONNEGATIVE_NAMES = re.compile(
    r"(_s$|_m$|_kg$|^risk_|^n_|^time_|^tet_|^conflicts|^crashes|^requested_|^admitted_|"
    r"^composition_|_share|^steps$|collisions$|interventions$|^entry_queue|^minutes_)")
_NUMBER_NAMES = re.compile(rf"({_UNITS}|{_NONNEGATIVE_NAMES.pattern})")


class DamagedRunError(ValueError):
    """A run's result file is damaged; the message names the file and how to redo the run."""


def run_files(out_dir: str | os.PathLike[str], scenario: str, run: int) -> tuple[Path, Path]:
    """Paths ``(json, npz)`` of one run's result files under ``out_dir``.

    Parameters
    ----------
    out_dir : str or os.PathLike
        The result folder.
    scenario : str
        The run's scenario (a folder name: ``check_scenario_name``).
    run : int
        The run's index.

    Returns
    -------
    tuple of pathlib.Path
        ``out_dir/runs/<scenario>/run_<run:05d>.json`` and ``.npz``.

    Raises
    ------
    ValueError
        For a scenario name that cannot be a folder.

    Examples
    --------
    >>> [p.as_posix() for p in run_files("out", "A", 3)]
    ['out/runs/A/run_00003.json', 'out/runs/A/run_00003.npz']
    """
    base = Path(out_dir) / "runs" / check_scenario_name(scenario) / f"run_{int(run):05d}"
    return base.with_suffix(".json"), base.with_suffix(".npz")


def _load_json(path: Path) -> tuple[Any, str | None]:
    """(content, None), or (None, why not): "missing" or what is wrong with the file."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except (FileNotFoundError, NotADirectoryError):
        return None, "missing"
    except OSError as exc:
        return None, f"unreadable ({exc.strerror or exc})"
    try:
        return json.loads(data.decode("utf-8")), None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        return None, f"not valid JSON, truncated or corrupt ({exc})"


def read_record(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The run record at ``path``, or None if it is missing or not a readable record."""
    content, _ = _load_json(Path(path))
    return content if isinstance(content, dict) else None


@dataclass(frozen=True)
class RunCheck:
    """What `check_run` found for one task.

    ``state``: ``"done"`` (``record`` is the finished run), ``"missing"`` (never finished),
    ``"failed"`` (recorded an error), ``"changed"`` (made with another seed, config, engine or
    study) or ``"damaged"`` (``path`` is the bad file and ``reason`` says what is wrong).
    Every state but done means the run is (re)done.
    """

    state: str
    record: dict[str, Any] | None = None
    path: Path | None = None
    reason: str | None = None

    def warning(self) -> str:
        """One line for the user about a damaged run."""
        return f"warning: {self.path}: {self.reason}; the run is done again"


def _damaged(path: Path, reason: str) -> RunCheck:
    return RunCheck("damaged", path=path, reason=reason)


def value_problem(key: str, value: Any) -> str | None:
    """What is wrong with the scalar ``key`` = ``value`` of a run record; None if nothing."""
    if value is None or isinstance(value, str) and not _NUMBER_NAMES.search(key):
        return None
    if isinstance(value, bool):  # a flag, or a count of 0 or 1
        return None
    if not isinstance(value, (int, float)):
        return f"{key} = {value!r} is not a number"
    if not math.isfinite(value):
        return f"{key} = {value!r} is not a finite number"
    if abs(value) > MAX_MAGNITUDE:
        return f"{key} = {value:.3g} is out of range (|value| <= {MAX_MAGNITUDE:g})"
    if value < 0 and _NONNEGATIVE_NAMES.search(key):
        return f"{key} = {value:g} is negative"
    return None


def record_damage(record: Mapping[str, Any]) -> str | None:
    """What makes the numbers of a run record untrustworthy (its wall time, seed, run index
    and scalars, see `value_problem`); None if nothing."""
    for key in ("run", "seed"):
        value = record.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            return f"{key} = {value!r} is not an integer >= 0"
    problem = value_problem("wall_time_s", record.get("wall_time_s"))
    if problem is not None:
        return problem
    scalars = record.get("scalars")
    if isinstance(scalars, Mapping):
        for key, value in scalars.items():
            problem = value_problem(str(key), value)
            if problem is not None:
                return problem
    return None


def _record_problem(record: Mapping[str, Any], scenario: str, run: int) -> str | None:
    """What makes ``record`` not a finished run's record of (scenario, run); None if nothing."""
    if record.get("scenario") != scenario or record.get("run") != run:
        return (f"holds run {record.get('run')!r} of scenario {record.get('scenario')!r}, "
                f"not run {run} of {scenario!r}")
    if record.get("status") not in ("ok", "error"):
        return f"unknown status {record.get('status')!r}"
    if record.get("status") == "ok":
        series = record.get("series")
        if not isinstance(record.get("scalars"), dict) or not isinstance(series, list) \
                or not all(isinstance(s, str) for s in series):
            return "incomplete record (no scalars or series list)"
        if series and "npz" in record and FileDigest.from_json(record["npz"]) is None:
            return f"bad .npz digest {record['npz']!r}"
    return record_damage(record)


def check_run(task: RunTask, out_dir: str | os.PathLike[str]) -> RunCheck:
    """Whether ``task`` already finished in ``out_dir`` with the same inputs, files intact.

    Reads the record (a truncated or corrupt one is damaged, as is one that describes another
    run or lacks its fields), compares the seed, config, engine and study with the task's
    (different: "changed"), and checks the ``.npz`` against the digest in the record (missing,
    truncated or corrupt: damaged, naming the ``.npz``).
    """
    json_path, npz_path = run_files(out_dir, task.scenario, task.run)
    record, problem = _load_json(json_path)
    if problem == "missing":
        return RunCheck("missing")
    if problem is None and not isinstance(record, dict):
        problem = f"holds a JSON {type(record).__name__}, not a run record"
    if problem is None:
        problem = _record_problem(record, task.scenario, task.run)
    if problem is not None:
        return _damaged(json_path, problem)
    if record["status"] == "error":
        return RunCheck("failed", record)
    if (
        record.get("seed") != task.seed
        or record.get("engine") != task.engine
        or record.get("study") != task.study
        # make_tasks normalises configs already; tasks built by hand may need it here
        or (record.get("config") != task.config
            and record.get("config") != to_jsonable(task.config))
    ):
        return RunCheck("changed", record)
    if record["series"]:
        digest = FileDigest.from_json(record.get("npz"))
        damage = (npz_damage(npz_path, record["series"]) if digest is None  # older folders
                  else file_damage(npz_path, digest))
        if damage is not None:
            return _damaged(npz_path, damage)
    return RunCheck("done", record)


def read_series(out_dir: str | os.PathLike[str], record: Mapping[str, Any],
                keys: Iterable[str] | None = None) -> dict[str, np.ndarray]:
    """The ``.npz`` series of one finished run record (empty dict if it stored none).

    ``keys``: only these series (those the run stored; None: all). A summary that needs 6 of
    a run's 72 arrays reads 6: over the paper's 3000 access runs that is a minute saved.

    Checked against the digest in the record first; a damaged file raises
    `DamagedRunError` naming it (rerunning the command that wrote the folder redoes
    that run).
    """
    if not record.get("series"):
        return {}
    _, npz_path = run_files(out_dir, record["scenario"], int(record["run"]))
    digest = FileDigest.from_json(record.get("npz"))
    try:
        data = npz_path.read_bytes()  # once: checked against the digest, then decoded
    except FileNotFoundError:
        damage = "missing"
    except OSError as exc:
        damage = f"unreadable ({exc.strerror or exc})"
    else:
        damage = bytes_damage(data, digest) if digest is not None else None
        if damage is None:
            try:
                return decode_npz(data, keys)
            except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
                damage = f"not a readable .npz ({exc})"
    raise DamagedRunError(f"{npz_path}: {damage}; rerun the command that wrote "
                          f"{Path(out_dir)} to do that run again")
