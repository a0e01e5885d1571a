"""``momentum-highway sweep``: a grid of preset overrides on the access or combined study.

``--param dv_self_max_kmh=15,23.19,30 --param reference_veh_per_min=6,12,18`` runs every
combination (the cartesian product, 9 points) on the chosen scenarios, and writes one
summary per point, the grid's ``summary.json`` and a figure of each headline metric over the
grid (lines for one parameter, heatmaps for two, small multiples of heatmaps for more).

Why it is built this way:

* **Parameters in the units people write.** Keys are those of
  [`USER_OVERRIDES`][momentum_highway.scenarios.USER_OVERRIDES] (km/h, veh/min, m, shares), converted
  to preset terms by [`user_overrides`][momentum_highway.scenarios.user_overrides] - the one place that
  conversion lives - and every value is checked before any run starts, naming the parameter.
* **Common random numbers across the grid.** Run r of scenario S has the same seed at every
  point (the seed of run r of S in the plain study), so all points see the same demand and
  gate draws and a difference between points is the parameters' effect, not another sample.
  A point whose values equal the preset's reproduces the plain study run for run.
* **One experiment.** All points' runs go to the runner together (local processes or a Dask
  cluster with ``scheduler``), each written as it finishes; a rerun of the same command
  skips every finished run and only runs what is missing.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from momentum_highway import catalogue
from momentum_highway._validation import check_positive_int, split_list
from momentum_highway.actuation import SPEED_ACTUATIONS
from momentum_highway.catalogue import entry_value
from momentum_highway.engines import check_engine, get_engine
from momentum_highway.experiments.gate_study import (
    GateStudy,
    check_run_memory,
    check_task_count,
    gate_settings,
    gate_setup,
    gate_task_config,
    one_run_per_process,
    parse_scenarios,
    run_gate_batch,
    run_gate_task,
)
from momentum_highway.experiments.pipeline import StudyPipeline
from momentum_highway.experiments.tasks import RunTask, derive_seed
from momentum_highway.physics import class_names
from momentum_highway.resultio import write_json_atomic
from momentum_highway.scenarios import (
    GATE_STUDIES,
    LANE_CHANGE_MODELS,
    USER_OVERRIDES,
    resolve_gate_setup,
    user_overrides,
)

__all__ = ["HEADLINE_METRICS", "SweepPoint", "metric_value", "parse_overrides", "parse_param",
           "point_label", "run_sweep", "sweep_points", "sweep_settings"]

HEADLINE_METRICS: Mapping[str, tuple[str, ...]] = catalogue.HEADLINES
"""Headline metrics of each study, as plotted; ``composition``/``admitted_share`` are per class
(one panel per class). The catalogue's ``HEADLINES``."""
_PER_CLASS = ("composition", "admitted_share")
_BOOL_KEYS = ("access_control", "speed_control")
_WORD_KEYS: Mapping[str, tuple[str, ...]] = {"speed_actuation": SPEED_ACTUATIONS,
                                            "lane_change_model": LANE_CHANGE_MODELS}
"""Keys whose values are words, and the words each allows."""
_INT_KEYS = ("approach_lanes", "main_lanes")
_TRUE = ("true", "yes", "on", "1")
_FALSE = ("false", "no", "off", "0")


def _study(name: str) -> GateStudy:
    from momentum_highway.experiments.access import ACCESS_STUDY
    from momentum_highway.experiments.combined import COMBINED_STUDY

    studies = {"access": ACCESS_STUDY, "combined": COMBINED_STUDY}
    if name not in studies:
        raise ValueError(f"--study must be one of {', '.join(studies)} (got {name!r})")
    return studies[name]


def _parse_value(key: str, text: str) -> float | int | bool | str:
    """One value of ``--param key=...`` from its text, by the key's type."""
    word = text.strip()
    if key in _BOOL_KEYS:
        if word.lower() in _TRUE:
            return True
        if word.lower() in _FALSE:
            return False
        raise ValueError(f"--param {key}: {word!r} is not a flag; use true or false")
    if key == "gate_position" and word.lower() == "spawn":
        return "spawn"
    if key in _WORD_KEYS:
        if word not in _WORD_KEYS[key]:
            raise ValueError(f"--param {key}: {word!r} is not one of "
                             f"{', '.join(_WORD_KEYS[key])}")
        return word
    try:
        number = float(word)
    except ValueError:
        raise ValueError(f"--param {key}: {word!r} is not a number") from None
    if not math.isfinite(number):
        raise ValueError(f"--param {key}: {word!r} is not a finite number")
    if key in _INT_KEYS:
        if number != int(number):
            raise ValueError(f"--param {key}: {word!r} is not a whole number")
        return int(number)
    return number


def parse_param(text: str) -> tuple[str, list[Any]]:
    """``"dv_self_max_kmh=15,23.19,30"`` -> ``("dv_self_max_kmh", [15.0, 23.19, 30.0])``.

    Values are parsed by the key's kind: a flag (``true``/``false``, ``yes``/``no``, ...), a
    word (``speed_actuation``, ``lane_change_model``, ``gate_position=spawn``), a whole
    number (the lane counts) or a finite float; ranges are checked later.

    Parameters
    ----------
    text : str
        ``KEY=v1,v2,...``, KEY one of [`USER_OVERRIDES`][momentum_highway.scenarios.USER_OVERRIDES].

    Returns
    -------
    tuple
        ``(key, values)``.

    Raises
    ------
    ValueError
        Naming the parameter (and the allowed keys for an unknown one), for a missing ``=``,
        an unknown key, no value, a value of the wrong kind, or a value listed twice.

    Examples
    --------
    >>> parse_param("dv_self_max_kmh=15,23.19,30")
    ('dv_self_max_kmh', [15.0, 23.19, 30.0])
    """
    allowed = ", ".join(USER_OVERRIDES)
    if not isinstance(text, str) or "=" not in text:
        raise ValueError(f"--param must be KEY=v1,v2,... (got {text!r}); keys: {allowed}")
    key, _, values = text.partition("=")
    key = key.strip()
    if key not in USER_OVERRIDES:
        raise ValueError(f"--param: unknown parameter {key!r}; allowed: {allowed}")
    if not values.strip():
        raise ValueError(f"--param {key}: no value given (KEY=v1,v2,...)")
    items = split_list(f"--param {key}", values)
    parsed = [_parse_value(key, v) for v in items]
    if len({(type(v), v) for v in parsed}) != len(parsed):
        raise ValueError(f"--param {key}: a value is listed twice in {values!r}")
    return key, parsed


def parse_overrides(items: Sequence[str] | None) -> dict[str, Any]:
    """``--param KEY=VALUE`` items of the study commands as preset terms in SI units.

    Parameters
    ----------
    items : sequence of str or None
        ``["speed_actuation=cap", "v_min_kmh=60"]``: one value per key, each key once.

    Returns
    -------
    dict of str to object
        Keys of [`GATE_OVERRIDES`][momentum_highway.scenarios.GATE_OVERRIDES], SI units
        ([`user_overrides`][momentum_highway.scenarios.user_overrides]).

    Raises
    ------
    ValueError
        As [`parse_param`][momentum_highway.experiments.sweep.parse_param], and for more than
        one value or a key given twice.

    Examples
    --------
    >>> parse_overrides(["speed_actuation=cap", "v_min_kmh=36"])
    {'speed_actuation': 'cap', 'v_min': 10.0}
    """
    values: dict[str, Any] = {}
    for text in items or []:
        key, parsed = parse_param(text)
        if len(parsed) != 1:
            raise ValueError(f"--param {key}: give one value here (got {len(parsed)}); a grid "
                             "of values is what the sweep command runs")
        if key in values:
            raise ValueError(f"--param {key} is given twice")
        values[key] = parsed[0]
    return user_overrides(values)


def _fmt(value: Any) -> str:
    # Short and exact: "15", "23.19", "0.1"; repr only where %g would round a value off.
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        short = f"{value:g}"
        return short if float(short) == value else repr(value)
    return str(value)


def point_label(params: Mapping[str, Any]) -> str:
    """Folder-safe name of a grid point, e.g. ``dv_self_max_kmh=15,reference_veh_per_min=6``.

    Parameters
    ----------
    params : mapping of str to object
        The point's values, user keys, in the grid's order.

    Returns
    -------
    str
        ``key=value`` pairs joined by commas; a float as ``%g`` where that is exact, else its
        ``repr``; flags as ``true``/``false``.

    Examples
    --------
    >>> point_label({"dv_self_max_kmh": 15.0, "speed_control": False})
    'dv_self_max_kmh=15,speed_control=false'
    """
    return ",".join(f"{k}={_fmt(v)}" for k, v in params.items())


@dataclass(frozen=True)
class SweepPoint:
    """One grid point: the user's values, their preset terms (SI), and its folder name.

    Parameters
    ----------
    params : dict of str to object
        The user's values (keys of [`USER_OVERRIDES`][momentum_highway.scenarios.USER_OVERRIDES]).
    overrides : dict of str to object
        The same as preset terms, SI units.
    """

    params: dict[str, Any]
    overrides: dict[str, Any]

    @property
    def label(self) -> str:
        """The point's folder name (see
        [`point_label`][momentum_highway.experiments.sweep.point_label])."""
        return point_label(self.params)


def sweep_points(study: str, params: Mapping[str, Sequence[Any]], scenarios: Sequence[str],
                 duration: float | None = None, warmup: float | None = None
                 ) -> list[SweepPoint]:
    """The cartesian product of ``params`` (in their order), every point checked now.

    Each value is first checked on its own, so an out-of-range one is reported with its
    parameter's name; then every combination, on every scenario.

    Parameters
    ----------
    study : str
        ``"access"`` or ``"combined"``.
    params : mapping of str to sequence
        User key -> its values.
    scenarios : sequence of str
        The scenarios each point runs.
    duration : float, optional
        Length of a run, s; default the presets'.
    warmup : float, optional
        Warm-up, s; default the presets'.

    Returns
    -------
    list of SweepPoint
        One per combination, the first parameter varying slowest.

    Raises
    ------
    ValueError
        Without parameters, for a parameter without values or with one listed twice, or for
        a value or combination that a scenario refuses (the message names it).
    """
    if not params:
        raise ValueError(f"give at least one --param KEY=v1,v2,...; keys: "
                         f"{', '.join(USER_OVERRIDES)}")
    for key, values in params.items():
        if not values:
            raise ValueError(f"--param {key}: no value given")
        if len({(type(v), v) for v in values}) != len(values):
            raise ValueError(f"--param {key}: a value is listed twice in {list(values)!r}")
        for value in values:
            si: dict[str, Any] = {}
            try:
                si = user_overrides({key: value})
                for name in scenarios:
                    resolve_gate_setup(study, name, si, duration, warmup)
            except ValueError as exc:
                # Name the value as written; a speed's range is said in km/h too.
                raise ValueError(f"--param {key}={_fmt(value)}: {exc}") from None
    points = []
    for combo in itertools.product(*params.values()):
        values = dict(zip(params, combo, strict=True))
        si = user_overrides(values)
        for name in scenarios:
            try:
                gate_setup(study, name, si, duration, warmup)
            except ValueError as exc:
                raise ValueError(f"sweep point {point_label(values)} on scenario {name}: "
                                 f"{exc}") from None
        points.append(SweepPoint(values, si))
    return points


def sweep_settings(record: Mapping[str, Any]) -> dict[str, Any]:
    """The settings a sweep run was made with; a folder holds one sweep's settings.

    The point's overrides are not among them: they are named by the run's folder, so another
    grid only adds points.

    Parameters
    ----------
    record : mapping
        A run's record (or a task in record form).

    Returns
    -------
    dict
        ``study``, ``engine``, ``duration`` and ``warmup``.
    """
    return {k: v for k, v in gate_settings(record).items() if k != "overrides"}


def _run_name(scenario: str, point: SweepPoint) -> str:
    return f"{scenario}@{point.label}"


def sweep_tasks(study: str, points: Sequence[SweepPoint], scenarios: Sequence[str], runs: int,
                duration: float | None, warmup: float | None, seed: int, engine: str
                ) -> list[RunTask]:
    """Point-major tasks; run r of scenario S has the seed of run r of S at every point."""
    tasks = []
    for point in points:
        for name in scenarios:
            config = gate_task_config(study, name, duration, warmup, point.overrides)
            for run in range(runs):
                tasks.append(RunTask(study=study, scenario=_run_name(name, point), run=run,
                                     seed=derive_seed(seed, name, run), config=config,
                                     engine=engine))
    return tasks


def _point_summary(gs: GateStudy, records: Sequence[Mapping[str, Any]], point: SweepPoint,
                   scenarios: Sequence[str], duration: float | None, warmup: float | None
                   ) -> dict[str, Any]:
    # The study's own summary of this point's runs, under their scenario names. Without the
    # folder (None) per-class travel-time pools are skipped: the runs of a point live under
    # their point's name, not the scenario's.
    mine = {_run_name(n, point): n for n in scenarios}
    renamed = [{**r, "scenario": mine[r["scenario"]]} for r in records
               if r.get("scenario") in mine]
    per_scenario = gs.summarise(renamed, scenarios, None)
    for name, entry in per_scenario.items():
        # The study reads these from the preset; at a sweep point they are the point's.
        setup = gate_setup(gs.name, name, point.overrides, duration, warmup)
        facts = {"reference_veh_per_min": setup.access.reference_veh_per_min,
                 "demand_nominal_veh_per_min": 60.0 * setup.arrival_probability / setup.period,
                 "arrival_probability": setup.arrival_probability,
                 "speed_control": setup.speed_control,
                 "access_control": setup.access_control}
        entry.update({k: v for k, v in facts.items() if k in entry})
    return {"label": point.label, "params": dict(point.params),
            "overrides": dict(point.overrides), "scenarios": per_scenario}


def metric_value(entry: Mapping[str, Any], metric: str) -> float | None:
    """A headline number of a scenario entry: ``risk_self`` or a class's ``composition_II``.

    Parameters
    ----------
    entry : mapping
        One scenario's entry of a point's summary.
    metric : str
        A measure's key, with a class suffix for a per-class one.

    Returns
    -------
    float or None
        [`entry_value`][momentum_highway.catalogue.entry_value] of the entry.
    """
    return entry_value(entry, metric)


def _metrics(study: str, points: Sequence[Mapping[str, Any]]) -> tuple[list[str], list[str]]:
    """The plotted metrics (per-class ones expanded) and those no run gave a number for."""
    n_classes = max((len(e.get("composition") or {}) for p in points
                     for e in p["scenarios"].values()), default=0)
    names: list[str] = []
    for metric in HEADLINE_METRICS[study]:
        if metric in _PER_CLASS:
            names += [f"{metric}_{c}" for c in class_names(n_classes)] if n_classes else []
        else:
            names.append(metric)
    have = [m for m in names if any(metric_value(e, m) is not None for p in points
                                    for e in p["scenarios"].values())]
    return have, [m for m in names if m not in have]


def run_sweep(out: str | Path, study: str, params: Mapping[str, Sequence[Any]],
              scenarios: Sequence[str] | str | None = None, runs: int = 3,
              duration: float | None = None, warmup: float | None = None,
              jobs: int | None = None, seed: int = 0, engine: str = "highway",
              progress: bool = True, scheduler: str | None = None) -> dict[str, Any]:
    """Run (or resume) the grid ``params`` (user keys -> values) of ``study`` into ``out``.

    Writes ``runs/<scenario>@<point>/`` (per-run JSON + npz), ``points/<point>/summary.json``,
    ``runs.csv``, ``manifest.json``, ``summary.json`` (every point) and ``sweep.png``.
    Run r of scenario S has the same seed at every point (common random numbers).

    Parameters
    ----------
    out : str or pathlib.Path
        The result folder.
    study : str
        ``"access"`` or ``"combined"``.
    params : mapping of str to sequence
        User key (of [`USER_OVERRIDES`][momentum_highway.scenarios.USER_OVERRIDES]: km/h,
        veh/min, m, shares) -> its values; every combination is a point.
    scenarios : sequence of str or str, optional
        The study's scenarios to run at every point; None: all.
    runs : int, default 3
        Runs per scenario and point (>= 1).
    duration : float, optional
        Length of a run, s; default the presets'.
    warmup : float, optional
        Warm-up, s; default the presets'.
    jobs : int, optional
        Local worker processes (None: the cores available).
    seed : int, default 0
        The root seed.
    engine : str, default "highway"
        A registered engine.
    progress : bool, default True
        Show a progress bar.
    scheduler : str, optional
        A Dask scheduler address (None: local processes).

    Returns
    -------
    dict
        The grid summary written to ``summary.json``: the settings, the run counts,
        ``metrics`` (plotted) and ``metrics_without_data``, ``points`` (per point its
        ``label``, ``params``, ``overrides`` and the study's per-scenario summary) and
        ``notes``.

    Raises
    ------
    ValueError
        For an unknown study, engine, scenario or parameter, a value out of range, a grid
        whose tasks or runs would not fit in memory, or a folder holding runs of other
        settings.
    """
    from momentum_highway.plots.sweep import plot_sweep

    gs = _study(study)
    check_engine(engine)
    check_positive_int("runs", runs)
    out = Path(out)
    names = parse_scenarios(scenarios, GATE_STUDIES[study])
    params = {k: list(v) for k, v in params.items()}
    unknown = sorted(set(params) - set(USER_OVERRIDES))
    if unknown:
        raise ValueError(f"--param: unknown parameter(s) {unknown}; allowed: "
                         f"{', '.join(USER_OVERRIDES)}")
    # Count before enumerating: a grid of 1e9 points would take hours just to list.
    n_points = math.prod(len(v) for v in params.values())
    check_task_count(n_points * len(names) * runs,
                     f"the grid ({n_points:.3g} points) x {len(names)} scenario(s) x --runs {runs}")
    points = sweep_points(study, params, names, duration, warmup)
    tasks = sweep_tasks(study, points, names, runs, duration, warmup, seed, engine)
    check_run_memory((t.config for t in tasks if t.run == 0), runs, engine)
    eng = get_engine(engine)
    pipeline = StudyPipeline(
        out, tasks, run_gate_task, study=f"sweep/{study}", engine=engine, root_seed=seed,
        settings_of=sweep_settings, manifest_extra={"params": params, "runs_requested": int(runs)},
        jobs=jobs, progress=progress, desc=f"sweep {study} ({engine}, {len(points)} points)",
        batch_fn=run_gate_batch, batch_size=eng.batch_size, scheduler=scheduler,
        one_run_per_process=one_run_per_process(eng))
    result = pipeline.run().result
    summaries = []
    for point in points:
        entry = _point_summary(gs, result.records, point, names, duration, warmup)
        write_json_atomic({"study": study, "engine": engine, "runs_requested": runs,
                           "root_seed": seed, **entry},
                          out / "points" / point.label / "summary.json")
        summaries.append(entry)
    metrics, empty = _metrics(study, summaries)
    doc: dict[str, Any] = {
        "study": study, "engine": engine, "engine_traffic": bool(eng.traffic),
        "params": params, "scenarios": names, "runs_per_point": int(runs),
        "duration_s": duration, "warmup_s": warmup, "root_seed": int(seed),
        "n_points": len(points), "n_tasks": len(tasks), "n_ok": result.n_ok,
        "n_failed": result.n_failed, "n_skipped": result.n_skipped, "n_ran": result.n_ran,
        "metrics": metrics, "metrics_without_data": empty, "points": summaries,
        "notes": {
            "pairing": "run r of scenario S has the same seed at every point (common random "
                       "numbers): differences between points are the parameters' effect",
            "params": "in the units written (USER_OVERRIDES); 'overrides' are the preset "
                      "terms (SI) each point ran with",
            **dict(gs.notes)},
    }
    figure = plot_sweep(doc, out / "sweep.png")
    return pipeline.finish(doc, [figure])  # summary.json (once), then manifest.json
