"""The combined access + speed control study (paper Sec. IV, scenarios A-F).

Why the statistics are done this way:

* **Risk is per vehicle, then per run, then across runs.** Within a run the env's tracker
  gives the mean, over the vehicles that drove on the restricted road, of the time integral
  of max(0, dv - threshold) (m/s*s) - the paper's R_i / R_j. Across runs the per-run means
  are averaged and their 95 % confidence interval is the t interval over runs (runs are the
  independent replications; vehicles within a run are not independent). One run gives no
  interval: ``None``, not a zero-width one.
* **Travel time from vehicles that completed the road.** Vehicles still on the road at the
  end and vehicles that crashed are left out, so a crash cleared half-way does not pass for
  a fast trip.
* **Crashes are counted, never hidden.** Every collision highway-env reports is summed, and
  those on the restricted road separately.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway.experiments.access import (
    _episode,
    _mean_of,
    _ok,
    _pooled_classes,
    _ratio,
    _sum_of,
    check_engine,
    class_names,
    crash_summary,
    gate_scalars,
    gate_task_config,
    load_run_series,
    parse_scenarios,
    preset_logistics,
    render_gate_frame,
    write_study_summary,
)
from momentum_highway.experiments.runner import (
    RunResult,
    RunTask,
    make_tasks,
    run_experiment,
    write_runs_csv,
)
from momentum_highway.scenarios import COMBINED_SCENARIOS

__all__ = [
    "combined_tasks",
    "mean_ci95",
    "run_combined",
    "run_combined_study",
    "summarise_combined",
    "t_quantile_975",
    "travel_times_by_class",
]

# Two-sided 95 % Student-t quantiles t_{0.975, df} for df = 1 .. 30.
_T975 = (12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281,
         2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860,
         2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423)
_Z975 = 1.959963984540054


def t_quantile_975(df: int) -> float:
    """t_{0.975, df}: a table to df = 30, then the Cornish-Fisher expansion (error < 1e-4).

    Why not scipy: it is not a dependency, and this is the only quantile the studies need.
    """
    if df < 1:
        raise ValueError(f"df must be >= 1 (got {df})")
    if df <= len(_T975):
        return _T975[df - 1]
    z, v = _Z975, float(df)
    return (z + (z**3 + z) / (4 * v) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * v**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * v**3))


def mean_ci95(values: Sequence[float | None], nonnegative: bool = False
              ) -> tuple[float | None, list[float] | None]:
    """Mean and t-based 95 % confidence interval of ``values`` (None entries skipped).

    Returns ``(None, None)`` without values and ``(mean, None)`` with one: one run says nothing
    about the spread between runs. ``nonnegative`` clips the lower bound at 0 for quantities
    that cannot be negative (risks, times), where a negative bound from few runs means nothing.
    """
    vals = np.array([float(v) for v in values if v is not None and math.isfinite(float(v))])
    if vals.size == 0:
        return None, None
    mean = float(vals.mean())
    if vals.size < 2:
        return mean, None
    half = t_quantile_975(vals.size - 1) * float(vals.std(ddof=1)) / math.sqrt(vals.size)
    lo = max(0.0, mean - half) if nonnegative else mean - half
    return mean, [lo, mean + half]


def run_combined(task: RunTask) -> RunResult:
    """Run function of the combined study: one episode of ``momentum-combined-v0``."""
    episode = _episode(task)
    series = episode.series()
    logistics = preset_logistics("combined", task.config["env"]["scenario"])
    return RunResult(scalars=gate_scalars(series, task.config["warmup"], logistics),
                     series=series)


def combined_tasks(scenarios: Sequence[str], runs: int, duration: float | None, seed: int,
                   engine: str = "highway", warmup: float | None = None) -> list[RunTask]:
    """Tasks of the combined study; ``duration``/``warmup`` None: the presets' (3600 s, 100 s)."""
    check_engine(engine)
    configs = {}
    for name in parse_scenarios(list(scenarios), COMBINED_SCENARIOS):
        preset = COMBINED_SCENARIOS[name]
        configs[name] = gate_task_config(
            "combined", name, preset.duration if duration is None else duration,
            preset.warmup if warmup is None else warmup)
    return make_tasks("combined", configs, runs, seed, engine)


def travel_times_by_class(out_dir: str | Path, records: Sequence[Mapping[str, Any]],
                          scenario: str) -> dict[str, np.ndarray]:
    """Travel times (s) of vehicles that completed the restricted road, pooled over runs."""
    chunks: dict[int, list[np.ndarray]] = {}
    n_classes = 0
    for r in _ok(records, scenario):
        s = load_run_series(out_dir, r)
        if not s:
            continue
        n_classes = max(n_classes, np.shape(s["requests"])[1])
        tt = np.asarray(s["veh_travel_time_s"], float)
        done = (np.isfinite(np.asarray(s["veh_t_enter_main"], float)) & np.isfinite(tt)
                & ~np.asarray(s["veh_crashed"], bool))
        cls = np.asarray(s["veh_class"])
        for c in range(n_classes):
            chunks.setdefault(c, []).append(tt[done & (cls == c)])
    names = class_names(n_classes)
    return {names[c]: np.concatenate(chunks.get(c, [np.empty(0)])) for c in range(n_classes)}


def summarise_combined(records: Sequence[Mapping[str, Any]], scenarios: Sequence[str],
                       travel_times: Mapping[str, Mapping[str, np.ndarray]] | None = None,
                       ) -> dict[str, dict[str, Any]]:
    """Headline numbers per scenario (keys documented in the module docstring and README)."""
    out: dict[str, dict[str, Any]] = {}
    for name in scenarios:
        preset = COMBINED_SCENARIOS[name]
        runs = _ok(records, name)
        entry: dict[str, Any] = {
            "runs": len(runs),
            "runs_failed": sum(1 for r in records
                               if r.get("scenario") == name and r.get("status") != "ok"),
            "speed_control": preset.speed_control,
            "access_control": preset.access_control,
            "arrival_probability": preset.arrival_probability,
            "reduced_demand": preset.arrival_probability < COMBINED_SCENARIOS["A"].arrival_probability,
            "demand_nominal_veh_per_min": 60.0 * preset.arrival_probability,
            "reference_veh_per_min": preset.access.reference_veh_per_min,
        }
        if not runs:
            out[name] = entry
            continue
        names, req, adm = _pooled_classes(runs)
        minutes = sum(float(r["scalars"]["minutes_analysed"]) for r in runs)
        risk_self, risk_self_ci = mean_ci95([r["scalars"]["risk_self"] for r in runs], True)
        risk_other, risk_other_ci = mean_ci95([r["scalars"]["risk_other"] for r in runs], True)
        tt, tt_ci = mean_ci95([r["scalars"].get("travel_time_s") for r in runs], True)
        entry.update({
            "duration_s": runs[0]["scalars"]["duration_s"],
            "warmup_s": runs[0]["scalars"]["warmup_s"],
            "demand_veh_per_min": float(req.sum() / minutes) if minutes else None,
            "admitted_flow_veh_per_min": _mean_of(runs, "admitted_flow_veh_per_min"),
            "admitted_per_class": {n: float(adm[c] / minutes) if minutes else None
                                   for c, n in enumerate(names)},
            "composition": {n: _ratio(adm[c], adm.sum()) for c, n in enumerate(names)},
            "admitted_share": {n: _ratio(adm[c], req[c]) for c, n in enumerate(names)},
            "mean_error_veh_per_min": _mean_of(runs, "mean_error_veh_per_min"),
            "risk_self": risk_self,
            "risk_self_ci95": risk_self_ci,
            "risk_other": risk_other,
            "risk_other_ci95": risk_other_ci,
            "risk_self_per_class": {n: _mean_of(runs, f"risk_self_{n}") for n in names},
            "risk_other_per_class": {n: _mean_of(runs, f"risk_other_{n}") for n in names},
            "travel_time_s": tt,
            "travel_time_s_ci95": tt_ci,
            "mean_vehicles_on_road": _mean_of(runs, "mean_vehicles_on_road"),
            "vehicles_on_road_per_run": _mean_of(runs, "vehicles_on_road"),
            "vehicles_completed": _sum_of(runs, "vehicles_completed"),
            **crash_summary(runs),
            "entry_queue_max": max(int(r["scalars"]["entry_queue_max"]) for r in runs),
        })
        if travel_times is not None and name in travel_times:
            per_class = travel_times[name]
            entry["travel_time_s_per_class"] = {
                c: float(np.mean(v)) if np.size(v) else None for c, v in per_class.items()}
            pooled = np.concatenate([np.asarray(v, float) for v in per_class.values()]
                                    or [np.empty(0)])
            entry["travel_time_median_s"] = float(np.median(pooled)) if pooled.size else None
        out[name] = entry
    return out


def run_combined_study(out: str | Path, scenarios: Sequence[str] | str | None = None,
                       runs: int = 5, duration: float | None = None, jobs: int | None = None,
                       seed: int = 0, engine: str = "highway", progress: bool = True,
                       render_frame: bool = True) -> dict[str, Any]:
    """Run (or resume) the combined study into ``out`` and write its figures and summary.

    Writes ``runs/`` (per-run JSON + npz), ``runs.csv``, ``manifest.json``, ``summary.json``
    and the PNG figures; returns the summary (with ``"figures"``, the PNG names).
    """
    from momentum_highway import plots_studies as ps

    out = Path(out)
    names = parse_scenarios(scenarios, COMBINED_SCENARIOS)
    tasks = combined_tasks(names, runs, duration, seed, engine)
    t0 = time.perf_counter()
    result = run_experiment(tasks, run_combined, out, jobs=jobs, progress=progress,
                            desc="combined study")
    records = result.records
    write_runs_csv(records, out / "runs.csv")
    times = {n: travel_times_by_class(out, records, n) for n in names}
    per_scenario = summarise_combined(records, names, times)

    reference = COMBINED_SCENARIOS[names[0]].access.reference_veh_per_min
    figures = [
        ps.plot_class_mix(per_scenario, out / "class_mix.png", reference),
        ps.plot_risk(per_scenario, out / "risk_exceedance.png"),
        ps.plot_travel_times(times, out / "travel_times.png"),
        ps.plot_probability_functions(
            preset_logistics("combined", "D"), out / "probability_functions.png",
            title="Combined study: admission probabilities"),
    ]
    if render_frame:
        frame_scenario = "D" if "D" in names else names[-1]
        figures.append(render_gate_frame("combined", frame_scenario, out / "gate_frame.png",
                                         seed=tasks[0].seed if tasks else seed))
    notes = {
        "risk": "mean over vehicles that drove on the restricted road of the time integral "
                "of max(0, dv - threshold), m/s*s; averaged over runs, t-based 95 % CI "
                "over runs, lower bound clipped at 0 (null with one run)",
        "travel_time_s": "mean over runs of the per-run mean over vehicles that completed "
                         "the restricted road without crashing",
        "admitted_per_class": "admitted veh/min per class after the warm-up, pooled",
        "mean_vehicles_on_road": "time-average number of vehicles on the restricted road "
                                 "after the warm-up",
        "crashes": "every collision highway-env reports, summed over runs; crashes_on_main "
                   "those on the restricted road",
        "mean_error_veh_per_min": "null where access control is off (controller not "
                                  "stepped)",
    }
    return write_study_summary(out, study="combined", engine=engine, runs=runs, seed=seed,
                               tasks=tasks, result=result, per_scenario=per_scenario,
                               figures=figures, notes=notes, t0=t0)
