"""One driver for the gate studies (access and combined): tasks, runs, summary, manifest.

The steps after the tasks (run -> runs.csv -> summary -> figures -> manifest) are the study
pipeline's (`pipeline`), shared with ``sweep`` and
``robustness``.

A study is data (`GateStudy`: its presets, its summary and figures, its notes); the
driver does the rest the same way for both:

* **Tasks in preset terms.** A run's config is ``{"study", "scenario", "overrides" (SI),
  "duration", "warmup"}``, never one engine's config; each engine builds its own model from it
  ([`resolve_gate_setup`][momentum_highway.scenarios.resolve_gate_setup]), so a resumed folder, a manifest
  and a side-by-side table all speak the same terms.
* **Engines by name** through [`momentum_highway.engines`][momentum_highway.engines]; an engine that steps many runs
  at once (``batch_size``) gets them in batches, and each run is still written on its own.
* **Scalars recomputable from the series** (`gate_scalars`), so a result
  folder can be re-analysed without re-simulating.
* **A setup is resolved once** per distinct scenario config in a process
  (`gate_setup`): the checks, the tasks, the runs of this process and the summary
  share it.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway._validation import check_positive_int, split_list
from momentum_highway.engines import Engine, check_engine, get_engine
from momentum_highway.experiments.pipeline import StudyPipeline, StudyRuns
from momentum_highway.experiments.summaries import gate_scalars
from momentum_highway.experiments.tasks import RunResult, RunTask, make_tasks
from momentum_highway.gate_process import check_gate_memory
from momentum_highway.memory import check_memory
from momentum_highway.scenarios import GATE_STUDIES, GateSetup, resolve_gate_setup

__all__ = [
    "TASK_BYTES",
    "GateStudy",
    "check_run_memory",
    "check_task_count",
    "gate_settings",
    "gate_setup",
    "gate_task_config",
    "gate_tasks",
    "one_run_per_process",
    "parse_scenarios",
    "preset_logistics",
    "render_gate_frame",
    "run_gate_batch",
    "run_gate_study",
    "run_gate_task",
    "trajectory_path",
]


def parse_scenarios(value: str | Sequence[str] | None, allowed: Iterable[str]) -> list[str]:
    """``"A,B,C"`` (or a list) -> ``["A", "B", "C"]``, checked against ``allowed``; None: all.

    Why: the CLI takes a comma list, and a typo must fail before hours of simulation, not after.
    """
    allowed = list(allowed)
    if value is None:
        return allowed
    text = value if isinstance(value, str) else ",".join(map(str, value))
    if not text.strip():
        raise ValueError(f"no scenario given; allowed: {','.join(allowed)}")
    # Names are case-insensitive ("a" is A); an empty item or one listed twice is refused.
    names = [s.upper() for s in split_list("scenarios", text, key=str.upper)]
    bad = [n for n in names if n not in allowed]
    if bad:
        raise ValueError(f"unknown scenario(s) {','.join(bad)}; allowed: {','.join(allowed)}")
    return names


TASK_BYTES = 16 * 1024
"""Bytes a run costs the process that runs a study, beyond the run's own arrays: its task (0.45
kB, measured over 1e5 tasks), its record once done (4-15 kB of scalars) and its row of runs.csv;
rounded up."""


def check_task_count(n_tasks: int, what: str) -> None:
    """Refuse a study whose tasks and records alone would not fit, before building them."""
    check_memory(n_tasks * TASK_BYTES, f"{what} = {n_tasks:.3g} runs (their tasks and records)",
                 "fewer runs")


def check_run_memory(configs: Iterable[Mapping[str, Any]], runs: int, engine: str) -> None:
    """Refuse a task config whose per-tick arrays would not fit in one process: as many runs
    at once as the engine steps together (``batch_size``), before any run starts."""
    together = max(1, min(int(runs), int(get_engine(engine).batch_size or 1)))
    for cfg in configs:
        check_gate_memory(_config_setup(cfg), together)


_SETUPS: OrderedDict[str, GateSetup] = OrderedDict()
"""Resolved setups by their inputs; bounded so a long-lived process (a Dask worker serving many
sweeps) does not grow without end."""
_SETUPS_MAX = 4096


def _setup_key(study: str, scenario: str, overrides: Mapping[str, Any] | None,
               duration: float | None, warmup: float | None) -> str:
    # repr for what JSON has no word for: NaN stays NaN (and is refused), never null.
    return json.dumps([study, scenario, dict(overrides or {}), duration, warmup],
                      sort_keys=True, default=repr)


def _remember(key: str, setup: GateSetup) -> None:
    _SETUPS[key] = setup
    _SETUPS.move_to_end(key)
    while len(_SETUPS) > _SETUPS_MAX:
        _SETUPS.popitem(last=False)


def gate_setup(study: str, scenario: str, overrides: Mapping[str, Any] | None = None,
               duration: float | None = None, warmup: float | None = None) -> GateSetup:
    """[`resolve_gate_setup`][momentum_highway.scenarios.resolve_gate_setup], once per distinct input in
    this process. Why: a study checks, builds tasks for, runs and summarises the same
    scenario config; resolving (and validating) it each time was four times per scenario.
    A setup is frozen, so sharing it cannot leak one run's state into another."""
    key = _setup_key(study, scenario, overrides, duration, warmup)
    setup = _SETUPS.get(key)
    if setup is None:
        setup = resolve_gate_setup(study, scenario, overrides, duration, warmup)
    _remember(key, setup)
    return setup


def _config_setup(cfg: Mapping[str, Any]) -> GateSetup:
    return gate_setup(cfg["study"], cfg["scenario"], cfg["overrides"], cfg["duration"],
                      cfg["warmup"])


def gate_task_config(study: str, scenario: str, duration: float | None = None,
                     warmup: float | None = None,
                     overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """A run's config in preset terms, checked now (so bad input fails before any run)."""
    setup = gate_setup(study, scenario, overrides, duration, warmup)
    config = {"study": study, "scenario": scenario, "overrides": dict(setup.overrides),
              "duration": setup.duration, "warmup": setup.warmup}
    # The runs look the setup up by their config (resolved values): the same setup.
    _remember(_setup_key(study, scenario, config["overrides"], config["duration"],
                         config["warmup"]), setup)
    return config


def gate_settings(record: Mapping[str, Any]) -> dict[str, Any]:
    """The settings a gate-study run was made with (runs of other settings never share a
    folder; `pipeline`). Not the trajectories option:
    it records more of a run, it does not change its numbers."""
    cfg = record.get("config") or {}
    return {"study": record.get("study"), "engine": record.get("engine"),
            "duration": cfg.get("duration"), "warmup": cfg.get("warmup"),
            "overrides": cfg.get("overrides")}


def gate_tasks(study: str, scenarios: Sequence[str] | str | None, runs: int,
               duration: float | None, seed: int, engine: str = "highway",
               warmup: float | None = None, overrides: Mapping[str, Any] | None = None,
               trajectories: str | Path | None = None) -> list[RunTask]:
    """Tasks of a gate study; ``duration``/``warmup`` None: the presets'.

    ``trajectories``: a folder; each run then writes its trajectory table to
    ``<folder>/<scenario>/run_<run>.npz`` ([`momentum_highway.trajectories`][momentum_highway.trajectories]).
    """
    check_engine(engine)
    check_positive_int("runs", runs)
    names = parse_scenarios(scenarios, GATE_STUDIES[study])
    check_task_count(runs * len(names), f"--runs {runs} x {len(names)} scenario(s)")
    configs = {n: gate_task_config(study, n, duration, warmup, overrides) for n in names}
    check_run_memory(configs.values(), runs, engine)
    if trajectories is not None:
        eng = get_engine(engine)
        if not eng.records_trajectories:
            why = " (it simulates no traffic)" if not eng.traffic else ""
            raise ValueError(f"--trajectories: engine {engine!r} records no "
                             f"trajectories{why}")
        for config in configs.values():
            config["trajectories"] = str(trajectories)
    return make_tasks(study, configs, runs, seed, engine)


def trajectory_path(task: RunTask) -> Path | None:
    """Where ``task`` writes its trajectory table, or None if it records none."""
    folder = task.config.get("trajectories")
    if not folder:
        return None
    return Path(folder) / task.scenario / f"run_{task.run:05d}.npz"


def _setup_of(task: RunTask) -> GateSetup:
    return _config_setup(task.config)


def preset_logistics(study: str, scenario: str) -> list[Any]:
    """The LogisticAdmission of every class of a study's preset (for model checks and plots)."""
    from momentum_highway.controllers.access import LogisticAdmission

    setup = gate_setup(study, scenario)
    return [LogisticAdmission.from_params(p) for p in setup.access.logistics]


def _result(setup, episode) -> RunResult:
    from momentum_highway.controllers.access import LogisticAdmission

    series = episode.series()
    logistics = [LogisticAdmission.from_params(p) for p in setup.access.logistics]
    return RunResult(scalars=gate_scalars(series, setup.warmup, logistics), series=series)


def run_gate_task(task: RunTask) -> RunResult:
    """Run function of every gate study: one episode on ``task.engine``."""
    setup = _setup_of(task)
    path = trajectory_path(task)
    engine = get_engine(task.engine)
    if path is None:
        return _result(setup, engine.run_gate(setup, task.seed))
    return _result(setup, engine.run_gate(setup, task.seed, trajectories=path))


def run_gate_batch(tasks: Sequence[RunTask]) -> list[RunResult]:
    """Batch run function: runs of one scenario stepped together by a batching engine."""
    engine = get_engine(tasks[0].engine)
    setups = [_setup_of(t) for t in tasks]
    paths = [trajectory_path(t) for t in tasks]
    if any(p is not None for p in paths):
        episodes = engine.run_gate_batch(setups, [t.seed for t in tasks], trajectories=paths)
    else:
        episodes = engine.run_gate_batch(setups, [t.seed for t in tasks])
    return [_result(s, ep) for s, ep in zip(setups, episodes, strict=True)]


def one_run_per_process(engine: Engine) -> bool:
    """True for an engine that holds one simulation per process (SUMO through libsumo).

    Its declared [`one_run_per_process`][momentum_highway.engines.base.Engine.one_run_per_process]; Dask workers
    for it must then run one thread each (``dask worker ADDRESS --nthreads 1``), which the
    runner checks.
    """
    return engine.one_run_per_process


def render_gate_frame(study: str, scenario: str, path: str | Path, seed: int = 0,
                      at_s: float = 60.0) -> Path:
    """Render the gate network (highway engine) after ``at_s`` s and save it as a PNG.

    The env draws itself (vehicles coloured by kind, the gate line, the controller overlay);
    this only steps it and writes the image. Why a still: it shows what the numbers are about.
    """
    import gymnasium as gym

    import momentum_highway  # noqa: F401
    from momentum_highway.engines.highway import STUDY_ENV_IDS
    from momentum_highway.plots import save_rgb_png

    env = gym.make(STUDY_ENV_IDS[study], config={"scenario": scenario, "duration": at_s + 5.0},
                   render_mode="rgb_array")
    try:
        env.reset(seed=int(seed))
        for _ in range(int(round(at_s))):
            env.step(0)
        frame = env.render()
    finally:
        env.close()
    return save_rgb_png(np.asarray(frame), path)


@dataclass(frozen=True)
class GateStudy:
    """What makes a gate study itself; the driver and the pipeline do everything else.

    ``pool(out, records, names)`` (optional) reads what the study pools from the runs'
    series - once per command - and its value is handed to both
    ``summarise(records, names, pooled)`` (the per-scenario summary) and
    ``figures(out, records, names, per_scenario, pooled)`` (the study's figures, their
    paths). ``findings(records, names)`` (optional) adds top-level keys to the summary,
    computed from the same runs.
    """

    name: str
    summarise: Callable[[Sequence[Mapping[str, Any]], Sequence[str], Any], dict[str, Any]]
    figures: Callable[..., list[Path]]
    notes: Mapping[str, str]
    frame_scenario: str
    pool: Callable[[Path, Sequence[Mapping[str, Any]], Sequence[str]], Any] | None = None
    findings: Callable[[Sequence[Mapping[str, Any]], Sequence[str]], Mapping[str, Any]] | None \
        = None


def _draws_frame(render_frame: bool | str, engine: Engine) -> bool:
    if not (isinstance(render_frame, bool) or render_frame == "always"):
        raise ValueError(f"render_frame must be True, False or 'always' (got {render_frame!r})")
    # The frame is highway-env's picture: another engine would pay a highway-env run for a
    # picture of a simulation it did not run, so only on request.
    return render_frame == "always" or (render_frame is True and engine.name == "highway")


def run_gate_study(study: GateStudy, out: str | Path,
                   scenarios: Sequence[str] | str | None = None, runs: int = 10,
                   duration: float | None = None, jobs: int | None = None, seed: int = 0,
                   engine: str = "highway", progress: bool = True,
                   render_frame: bool | str = True,
                   warmup: float | None = None, overrides: Mapping[str, Any] | None = None,
                   executor: str = "process", scheduler: str | None = None,
                   trajectories: bool = False) -> dict[str, Any]:
    """Run (or resume) ``study`` into ``out`` and write its figures and summary.

    ``trajectories``: each run also writes its per-vehicle trajectory table under
    ``out/trajectories/`` (refused with ``scheduler``: a worker writes to its own disk).

    ``scheduler``: address of a Dask scheduler to run on (see
    `run_experiment`); None: local processes.

    ``render_frame``: ``gate_frame.png``, a highway-env frame of the network, is drawn when
    the engine is ``highway`` (True), with any engine (``"always"``), or not (False).

    Writes ``runs/`` (per-run JSON + npz), ``runs.csv``, ``manifest.json``, ``summary.json``
    and the PNG figures; returns the summary (with ``"figures"``, the PNG names). Every
    number of the summary comes from the runs of this call (resumed or fresh); a folder
    holding runs of other settings is refused (`SettingsMismatch`).

    Parameters
    ----------
    study : GateStudy
        The study (``ACCESS_STUDY`` or ``COMBINED_STUDY``).
    out : str or pathlib.Path
        The result folder.
    scenarios : sequence of str or str, optional
        The study's scenarios (a comma list or a list, any case); None: all.
    runs : int, default 10
        Runs per scenario (>= 1).
    duration : float, optional
        Length of a run, s; default the preset's.
    jobs : int, optional
        Local worker processes (None: the cores available).
    seed : int, default 0
        The root seed.
    engine : str, default "highway"
        A registered engine.
    progress : bool, default True
        Show a progress bar.
    render_frame : bool or "always", default True
        See above.
    warmup : float, optional
        Warm-up, s; default the preset's.
    overrides : mapping, optional
        Keys of ``scenarios.GATE_OVERRIDES``, SI units.
    executor : str, default "process"
        ``"process"`` or ``"dask"``.
    scheduler : str, optional
        See above.
    trajectories : bool, default False
        See above.

    Returns
    -------
    dict
        The summary.

    Raises
    ------
    ValueError
        For a bad scenario, engine, override or value, runs that would not fit in memory,
        ``trajectories`` with ``scheduler``, or a folder of other settings.
    """
    out = Path(out)
    names = parse_scenarios(scenarios, GATE_STUDIES[study.name])
    if trajectories and scheduler is not None:
        raise ValueError("trajectories are written where the run executes: --trajectories "
                         "cannot be combined with --scheduler")
    tasks = gate_tasks(study.name, names, runs, duration, seed, engine, warmup, overrides,
                       trajectories=out / "trajectories" if trajectories else None)
    eng = get_engine(engine)
    draw_frame = _draws_frame(render_frame, eng)
    pipeline = StudyPipeline(
        out, tasks, run_gate_task, study=study.name, engine=engine, root_seed=seed,
        settings_of=gate_settings, manifest_extra={"runs_requested": int(runs)},
        jobs=jobs, progress=progress, desc=f"{study.name} study ({engine})",
        executor=executor, batch_fn=run_gate_batch, batch_size=eng.batch_size,
        scheduler=scheduler, one_run_per_process=one_run_per_process(eng))

    def summarise(done: StudyRuns) -> dict[str, Any]:
        records, result = done.records, done.result
        pooled = study.pool(out, records, names) if study.pool is not None else None
        done.derived["pooled"] = pooled
        per_scenario = study.summarise(records, names, pooled)
        for entry in per_scenario.values():
            entry["engine"] = engine
            entry["engine_traffic"] = bool(eng.traffic)
        summary: dict[str, Any] = {
            "study": study.name, "engine": engine, "runs_requested": int(runs),
            "root_seed": int(seed), "n_ok": result.n_ok, "n_failed": result.n_failed,
            "n_skipped": result.n_skipped, "scenarios": per_scenario, "figures": [],
            "notes": dict(study.notes), "wall_time_s": None,
        }
        if study.findings is not None:
            summary.update(study.findings(records, names))
        return summary

    def figures(done: StudyRuns, summary: Mapping[str, Any]) -> list[Path]:
        return list(study.figures(out, done.records, names, summary["scenarios"],
                                  done.derived.get("pooled")))

    def frame(done: StudyRuns, summary: Mapping[str, Any]) -> list[Path]:
        if not draw_frame:
            return []
        name = study.frame_scenario if study.frame_scenario in names else names[-1]
        return [render_gate_frame(study.name, name, out / "gate_frame.png",
                                  seed=tasks[0].seed if tasks else seed)]

    return pipeline.execute(summarise, [figures, frame])
