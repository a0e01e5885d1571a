"""One study pipeline: run -> ``runs.csv`` -> summary (once) -> figures -> manifest.

Every study driver (the gate studies, ``sweep``, ``robustness``) hands this its tasks, its run
function, its summariser and its figure makers; the steps and their guarantees are then the
same for all of them:

* **The summary counts exactly the runs of the command.** The summariser sees the records of
  the command's tasks (fresh or resumed), never a reload of whatever else the folder holds,
  so a rerun with ``--runs 2`` into a folder of 4 runs summarises runs 0-1 - every number of
  it, findings included.
* **``summary.json`` is written once**, after the figures (it lists them); the manifest last.
* **A run's JSON is never read back after it is written**, and its series are read once per
  command: the summariser may leave what it pooled from the series in
  `StudyRuns.derived` for the figure makers.
* **One folder, one set of settings.** Before any run starts, every finished run in the folder
  and the folder's manifest are compared with the command's settings (engine, study, seed,
  duration, overrides, ...; not the number of runs or which scenarios). A difference is
  refused with one line naming the setting and the folder (`SettingsMismatch`, a
  ValueError: exit code 2 on the command line), so runs of two settings never mix in a
  folder. Why refuse rather than keep apart: the folder layout (``runs/<scenario>/``) is
  what reports, resumes and users read; a second layout keyed by settings would make every
  reader choose, and a user who wants both settings wants two folders anyway.
"""

from __future__ import annotations

import importlib
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from momentum_highway.experiments.manifest import write_manifest
from momentum_highway.experiments.records import ExperimentResult, write_runs_csv
from momentum_highway.experiments.runfiles import read_record
from momentum_highway.experiments.runner import RunFn, run_experiment
from momentum_highway.experiments.tasks import RunTask
from momentum_highway.resultio import to_jsonable, write_json_atomic

__all__ = ["SettingsMismatch", "StudyPipeline", "StudyRuns", "check_folder_settings"]


class SettingsMismatch(ValueError):
    """The folder holds finished runs made with other settings; the message names the
    setting that differs and the folder."""


@dataclass
class StudyRuns:
    """The runs of one command, as its summariser and figure makers see them."""

    out: Path
    tasks: list[RunTask]
    result: ExperimentResult
    #: What the summariser pooled from the runs' series, for the figure makers (so each
    #: run's series is read once per command).
    derived: dict[str, Any] = field(default_factory=dict)

    @property
    def records(self) -> list[dict[str, Any]]:
        """One record per task of the command, in task order (nothing else in the folder)."""
        return self.result.records


SettingsOf = Callable[[Mapping[str, Any]], Mapping[str, Any]]
"""``settings_of(record)``: the settings a run was made with, from its record (or a task's
fields in record form); two runs may share a folder only if these are equal."""
Summariser = Callable[[StudyRuns], dict[str, Any]]
FigureMaker = Callable[[StudyRuns, Mapping[str, Any]], Iterable[Path]]


def _as_record(task: RunTask) -> dict[str, Any]:
    return {"study": task.study, "scenario": task.scenario, "run": task.run, "seed": task.seed,
            "engine": task.engine, "config": task.config}


def _differs(found: Mapping[str, Any], wanted: Mapping[str, Any]) -> str | None:
    for key, value in wanted.items():
        if to_jsonable(found.get(key)) != to_jsonable(value):
            return f"{key}={found.get(key)!r} (this command: {key}={value!r})"
    return None


def check_folder_settings(out: Path, tasks: Sequence[RunTask], *, study: str, root_seed: int,
                          settings_of: SettingsOf) -> dict[str, Any]:
    """The command's settings, after checking that nothing in ``out`` was made with others.

    Compared: the folder's ``manifest.json`` (study, root seed, settings of the last command
    that finished there) and every finished run under ``out/runs`` (its settings, and its
    seed where the command has the same run). Unreadable or failed runs are not compared:
    the runner redoes those of the command anyway. Raises `SettingsMismatch`.
    """
    if not tasks:
        return {}
    settings = dict(settings_of(_as_record(tasks[0])))
    for task in tasks[1:]:  # a driver bug, not a user's: every task must agree
        if _differs(settings_of(_as_record(task)), settings) is not None:
            raise ValueError(f"tasks of one study disagree on their settings: {task.scenario}")

    def refuse(what: str) -> SettingsMismatch:
        return SettingsMismatch(f"--out {out} holds finished runs made with {what}; give the "
                                "same settings to resume there, or another --out")

    manifest = read_record(out / "manifest.json")
    if manifest is not None:
        if manifest.get("study") != study:
            raise refuse(f"study={manifest.get('study')!r} (this command: study={study!r})")
        if manifest.get("root_seed") != root_seed:
            raise refuse(f"seed={manifest.get('root_seed')!r} (this command: seed={root_seed!r})")
        if isinstance(manifest.get("settings"), Mapping):
            what = _differs(manifest["settings"], settings)
            if what is not None:
                raise refuse(what)
    seeds = {(t.scenario, t.run): t.seed for t in tasks}
    for path in sorted((out / "runs").glob("*/run_*.json")):
        record = read_record(path)
        if record is None or record.get("status") != "ok":
            continue
        what = _differs(settings_of(record), settings)
        seed = seeds.get((record.get("scenario"), record.get("run")))
        if what is None and seed is not None and record.get("seed") != seed:
            what = f"another root seed (run {record.get('run')} of {record.get('scenario')})"
        if what is not None:
            raise refuse(what)
    return settings


def _load_plotting_code() -> None:
    """Import the figures' code (matplotlib: about a second) on a background thread while the
    workers compute, instead of after the runs, when the figures are all that is left."""
    threading.Thread(target=importlib.import_module, args=("momentum_highway.plots",),
                     name="load-plotting-code", daemon=True).start()


class StudyPipeline:
    """Run a study's tasks into ``out`` and write its tables, summary, figures and manifest.

    ``pipeline.execute(summarise, figures)`` does every step; a driver that draws its
    figures itself calls `run`, then `finish` with the summary and figure paths.
    ``run_options`` go to `run_experiment`
    (``jobs``, ``progress``, ``desc``, ``executor``, ``batch_fn``, ``batch_size``,
    ``scheduler``, ``one_run_per_process``).
    """

    def __init__(self, out: str | Path, tasks: Sequence[RunTask], run_fn: RunFn, *,
                 study: str, engine: str, root_seed: int, settings_of: SettingsOf,
                 manifest_extra: Mapping[str, Any] | None = None,
                 **run_options: Any) -> None:
        self.out = Path(out)
        self.tasks = list(tasks)
        self.run_fn = run_fn
        self.study = study
        self.engine = engine
        self.root_seed = int(root_seed)
        self.settings_of = settings_of
        self.manifest_extra = dict(manifest_extra or {})
        self.run_options = run_options
        self._t0: float | None = None
        self._settings: dict[str, Any] = {}
        self._finished = False

    def run(self) -> StudyRuns:
        """Check the folder's settings, run (or resume) the tasks, write ``runs.csv``."""
        self._settings = check_folder_settings(self.out, self.tasks, study=self.study,
                                               root_seed=self.root_seed,
                                               settings_of=self.settings_of)
        self._t0 = time.perf_counter()
        options = {"on_started": _load_plotting_code, **self.run_options}
        result = run_experiment(self.tasks, self.run_fn, self.out, **options)
        write_runs_csv(result.records, self.out / "runs.csv")
        return StudyRuns(self.out, self.tasks, result)

    def finish(self, summary: dict[str, Any], figures: Iterable[Path]) -> dict[str, Any]:
        """Write ``summary.json`` (once, with the figures' names and the wall time), then
        ``manifest.json``; return the summary."""
        if self._t0 is None or self._finished:
            raise RuntimeError("finish() comes once, after run()")
        self._finished = True
        wall = time.perf_counter() - self._t0
        summary["figures"] = [Path(p).name for p in figures]
        summary["wall_time_s"] = wall
        write_json_atomic(summary, self.out / "summary.json")
        write_manifest(self.out, study=self.study, engine=self.engine,
                       config={t.scenario: t.config for t in self.tasks},
                       root_seed=self.root_seed, tasks=self.tasks, wall_time=wall,
                       extra={**self.manifest_extra, "settings": self._settings})
        return summary

    def execute(self, summarise: Summariser, figures: Sequence[FigureMaker] = ()
                ) -> dict[str, Any]:
        """run -> runs.csv -> summary -> figures -> summary.json -> manifest.json."""
        runs = self.run()
        summary = summarise(runs)
        paths = [Path(p) for make in figures for p in make(runs, summary)]
        return self.finish(summary, paths)
