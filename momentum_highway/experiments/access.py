"""The access case study (paper Sec. II-D) and the run machinery shared with the combined study.

Why this module is shaped the way it is:

* **One run function per study, picklable.** :func:`run_access` (and
  :func:`momentum_highway.experiments.combined.run_combined`) take a
  :class:`~momentum_highway.experiments.runner.RunTask` and return a
  :class:`~momentum_highway.experiments.runner.RunResult`, so the engine-agnostic runner does
  the seeding, the worker processes, the atomic files and the resume; nothing of that is
  re-implemented here.
* **Engines behind one interface.** ``task.engine`` picks the simulator. Only ``"highway"``
  (highway-env, the registered gymnasium envs) exists now; :func:`check_engine` refuses any
  other name with a clear message, and a new engine only has to produce the same series.
* **Scalars are recomputable from the series.** A run stores its per-tick history and its
  per-vehicle table in the ``.npz``; :func:`gate_scalars` turns those arrays into the run's
  scalars, so a result folder can be re-analysed without re-simulating.
* **Warm-up excluded, NaN handled.** Flow, error and admission shares are averaged over
  t >= warm-up (100 s by default, the paper's "steady state after approximately 100 s"). With
  access control off the controller is not stepped and pi/yhat/e are NaN: every average is
  NaN-aware and an all-NaN average becomes ``None`` in JSON, never a fake zero.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway.experiments.runner import (
    RunResult,
    RunTask,
    make_tasks,
    run_experiment,
    run_files,
    write_json_atomic,
    write_manifest,
    write_runs_csv,
)
from momentum_highway.scenarios import ACCESS_SCENARIOS, COMBINED_SCENARIOS

__all__ = [
    "ENGINES",
    "GateEpisode",
    "access_tasks",
    "aggregate_series",
    "check_engine",
    "class_names",
    "gate_scalars",
    "gate_task_config",
    "load_run_series",
    "parse_scenarios",
    "preset_logistics",
    "render_gate_frame",
    "run_access",
    "run_access_study",
    "run_gate_episode",
    "summarise_access",
]

#: Engines that can run the gate studies. Add new ones here and dispatch in ``_episode``.
ENGINES: tuple[str, ...] = ("highway",)

#: gymnasium ids of the highway engine, per study.
ENV_IDS: Mapping[str, str] = {"access": "momentum-access-v0", "combined": "momentum-combined-v0"}

_ROMAN = ("I", "II", "III", "IV", "V", "VI", "VII", "VIII", "IX", "X")

#: Per-tick history keys every engine must provide (see GateEnv.history_arrays).
HISTORY_KEYS: tuple[str, ...] = (
    "t", "requests", "admitted", "queue", "on_main", "on_approach", "on_alt",
    "pi", "yhat", "e", "y", "risk_self", "risk_other",
)


def class_names(n: int) -> list[str]:
    """Roman names of the momentum classes, I first (the paper's naming)."""
    return [_ROMAN[k] if k < len(_ROMAN) else str(k + 1) for k in range(int(n))]


def check_engine(engine: str) -> str:
    """Return ``engine`` if a gate study can run on it, else raise ValueError saying which can."""
    if engine not in ENGINES:
        raise ValueError(
            f"unknown engine {engine!r}; available: {', '.join(ENGINES)} "
            "(highway-env). Other engines plug in behind the same run-function interface."
        )
    return engine


def parse_scenarios(value: str | Sequence[str] | None, allowed: Iterable[str]) -> list[str]:
    """``"A,B,C"`` (or a list) -> ``["A", "B", "C"]``, checked against ``allowed``; None: all.

    Why: the CLI takes a comma list, and a typo must fail before hours of simulation, not after.
    """
    allowed = list(allowed)
    if value is None:
        return allowed
    items = value.split(",") if isinstance(value, str) else list(value)
    names = [s.strip().upper() for s in items if s.strip()]
    if not names:
        raise ValueError(f"no scenario given; allowed: {','.join(allowed)}")
    bad = [n for n in names if n not in allowed]
    if bad:
        raise ValueError(f"unknown scenario(s) {','.join(bad)}; allowed: {','.join(allowed)}")
    if len(set(names)) != len(names):
        raise ValueError(f"scenario listed twice in {value!r}")
    return names


def gate_task_config(study: str, scenario: str, duration: float, warmup: float,
                     env_overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The config a run task carries: the env config, plus what the analysis needs (warm-up).

    Kept apart from the env config so that analysis-only keys never reach ``gym.make``.
    """
    if study not in ENV_IDS:
        raise ValueError(f"unknown study {study!r}; allowed: {sorted(ENV_IDS)}")
    duration = float(duration)
    warmup = float(warmup)
    if not math.isfinite(duration) or duration <= 0:
        raise ValueError(f"duration must be > 0 s (got {duration})")
    if not 0 <= warmup < duration:
        raise ValueError(f"warm-up ({warmup} s) must be >= 0 and shorter than the duration "
                         f"({duration} s)")
    env = {"scenario": scenario, "duration": duration}
    env.update(dict(env_overrides or {}))
    return {"study": study, "env_id": ENV_IDS[study], "env": env, "warmup": warmup}


# --------------------------------------------------------------------------------------------
# One episode
# --------------------------------------------------------------------------------------------


@dataclass
class GateEpisode:
    """What one run of a gate env produced, engine-independent."""

    history: dict[str, np.ndarray]
    vehicles: dict[str, np.ndarray]
    crashes: int
    crashes_on_main: int
    tracker: dict[str, Any]
    period: float

    def series(self) -> dict[str, np.ndarray]:
        """Arrays for the run's ``.npz``: the history, then the vehicle table as ``veh_*``."""
        out = {k: np.asarray(v) for k, v in self.history.items()}
        out.update({f"veh_{k}": np.asarray(v) for k, v in self.vehicles.items()})
        out["crash_counts"] = np.array([self.crashes, self.crashes_on_main], dtype=np.int64)
        out["period"] = np.array(self.period)
        return out


def _vehicle_arrays(table: list[dict]) -> dict[str, np.ndarray]:
    def num(key: str) -> np.ndarray:
        return np.array([np.nan if r[key] is None else float(r[key]) for r in table], dtype=float)

    return {
        "vid": np.array([int(r["vid"]) for r in table], dtype=np.int64),
        "kind": np.array([str(r["kind"]) for r in table], dtype=str),
        "mass": num("mass"),
        "class": np.array([int(r["class"]) for r in table], dtype=np.int64),
        "route": np.array([str(r["route"]) for r in table], dtype=str),
        "t_enter_main": num("t_enter_main"),
        "t_exit_main": num("t_exit_main"),
        "travel_time_s": num("travel_time_s"),
        "risk_self": num("risk_self"),
        "risk_other": num("risk_other"),
        "crashed": np.array([bool(r["crashed"]) for r in table], dtype=bool),
    }


def run_gate_episode(env_id: str, env_config: Mapping[str, Any], seed: int) -> GateEpisode:
    """Build the env from ``env_config``, reset with ``seed``, step action 0 until truncated.

    Also notes which vehicles crashed (the env clears crashed vehicles after a delay and counts
    their exit like any other), so travel times can be taken from vehicles that really
    completed the road.
    """
    import gymnasium as gym

    import momentum_highway  # noqa: F401  (registers the env ids in a fresh worker)

    env = gym.make(env_id, config=dict(env_config))
    try:
        env.reset(seed=int(seed))
        base = env.unwrapped
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(0)
            done = bool(terminated or truncated)
        history = base.history_arrays()
        missing = [k for k in HISTORY_KEYS if k not in history]
        if missing:
            raise RuntimeError(f"{env_id} history lacks {missing}")
        return GateEpisode(
            history={k: np.asarray(history[k]) for k in HISTORY_KEYS},
            vehicles=_vehicle_arrays(base.vehicle_table()),
            crashes=int(base.crashes),
            crashes_on_main=int(base.crashes_controlled),
            tracker=dict(base.tracker.summary()),
            period=float(base.config["control_period"]),
        )
    finally:
        env.close()


def _episode(task: RunTask) -> GateEpisode:
    check_engine(task.engine)
    cfg = task.config
    # Only the highway engine exists; another engine would dispatch here on task.engine.
    return run_gate_episode(cfg["env_id"], cfg["env"], task.seed)


# --------------------------------------------------------------------------------------------
# Scalars of one run (from its series)
# --------------------------------------------------------------------------------------------


def _nanmean(x: np.ndarray) -> float | None:
    x = np.asarray(x, dtype=float)
    finite = np.isfinite(x)
    return float(x[finite].mean()) if finite.any() else None


def _ratio(num: float, den: float) -> float | None:
    return float(num) / float(den) if den > 0 else None


def gate_scalars(series: Mapping[str, np.ndarray], warmup: float,
                 logistics: Sequence[Any] | None = None) -> dict[str, Any]:
    """The scalars of one run, computed only from its series (so they can be recomputed).

    Flows (veh/min), admission shares and the error are over ticks with t >= ``warmup``;
    risks follow the env's tracker (mean over every vehicle that drove on the protected road,
    the paper's definition); travel time is the mean over vehicles that completed the
    protected road without crashing; the entry queue maximum is over the whole run.

    With ``logistics`` (the gate's LogisticAdmission per class) and access control on, also
    ``model_admitted_<class>``: the admissions the logistic functions predict for this run's
    requests at the pi the gate actually used (pi of the previous tick). It tells whether a
    gap to the paper comes from the gate (model != measured) or from the pi it settles at.
    """
    t = np.asarray(series["t"], dtype=float)
    period = float(series["period"]) if "period" in series else 1.0
    after = t >= float(warmup) - 1e-9
    n_ticks = int(after.sum())
    minutes = n_ticks * period / 60.0
    req = np.asarray(series["requests"])[after].sum(axis=0)
    adm = np.asarray(series["admitted"])[after].sum(axis=0)
    names = class_names(req.size)
    total_adm = float(adm.sum())
    out: dict[str, Any] = {
        "duration_s": float(t[-1]) if t.size else 0.0,
        "warmup_s": float(warmup),
        "minutes_analysed": minutes,
        "requests_veh_per_min": _ratio(req.sum(), minutes),
        "admitted_flow_veh_per_min": _ratio(total_adm, minutes),
        "mean_error_veh_per_min": _nanmean(np.asarray(series["e"])[after]),
        "mean_yhat_veh_per_min": _nanmean(np.asarray(series["yhat"])[after]),
        "entry_queue_max": int(np.max(series["queue"])) if np.size(series["queue"]) else 0,
        "mean_vehicles_on_road": _nanmean(np.asarray(series["on_main"])[after].sum(axis=1)),
    }
    for c, name in enumerate(names):
        out[f"requested_{name}"] = int(req[c])
        out[f"admitted_{name}"] = int(adm[c])
        out[f"admitted_share_{name}"] = _ratio(adm[c], req[c])
        out[f"composition_{name}"] = _ratio(adm[c], total_adm)
    pi = np.asarray(series["pi"], dtype=float)
    out["pi_mean"] = _nanmean(pi[after])
    finite_pi = pi[after][np.isfinite(pi[after])]
    out["pi_std"] = float(finite_pi.std()) if finite_pi.size > 1 else None
    if logistics is not None and pi.size and np.all(np.isfinite(pi)):
        pi_used = np.concatenate([[0.0], pi[:-1]])[after]  # the gate admits with pi[k-1]
        r_after = np.asarray(series["requests"], dtype=float)[after]
        for c, name in enumerate(names):
            p = np.asarray(logistics[c].probability(pi_used), dtype=float)
            out[f"model_admitted_{name}"] = float(np.sum(r_after[:, c] * p))
    crashes = np.asarray(series.get("crash_counts", [0, 0]))
    out["crashes"] = int(crashes[0])
    out["crashes_on_main"] = int(crashes[1])
    crashed = np.asarray(series["veh_crashed"], dtype=bool)
    routes = np.asarray(series["veh_route"]).astype(str)
    for route in ("main", "alt", "approach"):
        out[f"crashed_vehicles_{route}"] = int(np.sum(crashed & (routes == route)))

    # Per-vehicle quantities: vehicles that entered the protected road.
    t_enter = np.asarray(series["veh_t_enter_main"], dtype=float)
    cls = np.asarray(series["veh_class"])
    on = np.isfinite(t_enter)
    rs = np.asarray(series["veh_risk_self"], dtype=float)
    ro = np.asarray(series["veh_risk_other"], dtype=float)
    tt = np.asarray(series["veh_travel_time_s"], dtype=float)
    completed = on & np.isfinite(tt) & ~np.asarray(series["veh_crashed"], dtype=bool)
    out["vehicles_on_road"] = int(on.sum())
    out["vehicles_completed"] = int(completed.sum())
    out["risk_self"] = float(rs[on].mean()) if on.any() else 0.0
    out["risk_other"] = float(ro[on].mean()) if on.any() else 0.0
    out["travel_time_s"] = float(tt[completed].mean()) if completed.any() else None
    for c, name in enumerate(names):
        sel = on & (cls == c)
        done = completed & (cls == c)
        out[f"risk_self_{name}"] = float(rs[sel].mean()) if sel.any() else None
        out[f"risk_other_{name}"] = float(ro[sel].mean()) if sel.any() else None
        out[f"travel_time_s_{name}"] = float(tt[done].mean()) if done.any() else None
    return out


def preset_logistics(study: str, scenario: str) -> list[Any]:
    """The LogisticAdmission of every class of a study's preset (for model checks and plots)."""
    from momentum_highway.controllers.access import LogisticAdmission

    table = ACCESS_SCENARIOS if study == "access" else COMBINED_SCENARIOS
    return [LogisticAdmission.from_params(p) for p in table[scenario].access.logistics]


def run_access(task: RunTask) -> RunResult:
    """Run function of the access study: one episode of ``momentum-access-v0``."""
    episode = _episode(task)
    series = episode.series()
    logistics = preset_logistics("access", task.config["env"]["scenario"])
    return RunResult(scalars=gate_scalars(series, task.config["warmup"], logistics),
                     series=series)


# --------------------------------------------------------------------------------------------
# Across runs
# --------------------------------------------------------------------------------------------


def load_run_series(out_dir: str | Path, record: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The ``.npz`` series of one run record (empty dict if it stored none)."""
    if not record.get("series"):
        return {}
    _, npz = run_files(out_dir, record["scenario"], int(record["run"]))
    with np.load(npz, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def _ok(records: Iterable[Mapping[str, Any]], scenario: str) -> list[Mapping[str, Any]]:
    return [r for r in records if r.get("scenario") == scenario and r.get("status") == "ok"]


def aggregate_series(out_dir: str | Path, records: Sequence[Mapping[str, Any]],
                     scenario: str) -> dict[str, np.ndarray] | None:
    """Means over the runs of ``scenario`` per control tick (runs cut to the shortest).

    ``requests``/``admitted``/``on_main`` (ticks x classes) are means; ``e_mean``/``e_std``
    are NaN-aware mean and standard deviation over runs (NaN where no run had a value).
    Streams run by run, so the paper's 1000 runs need no more memory than one.
    """
    runs = _ok(records, scenario)
    if not runs:
        return None
    acc: dict[str, np.ndarray] = {}
    n_t = None
    period = 1.0
    for r in runs:
        s = load_run_series(out_dir, r)
        if not s:
            continue
        period = float(s.get("period", period))
        length = len(s["t"])
        if n_t is None:
            n_t = length
            acc = {"t": np.asarray(s["t"], float), "n": np.zeros(1)}
            for k in ("requests", "admitted", "on_main"):
                acc[k] = np.zeros(np.shape(s[k]), float)
            for k in ("e_sum", "e_sq", "e_n"):
                acc[k] = np.zeros(length, float)
        if length < n_t:
            n_t = length
            acc = {k: (v[:n_t] if v.shape[0] > 1 else v) for k, v in acc.items()}
        for k in ("requests", "admitted", "on_main"):
            acc[k] += np.asarray(s[k], float)[:n_t]
        e = np.asarray(s["e"], float)[:n_t]
        fin = np.isfinite(e)
        acc["e_sum"] += np.where(fin, e, 0.0)
        acc["e_sq"] += np.where(fin, e * e, 0.0)
        acc["e_n"] += fin
        acc["n"] += 1
    if n_t is None:
        return None
    n = float(acc["n"][0])
    with np.errstate(invalid="ignore", divide="ignore"):
        e_mean = np.where(acc["e_n"] > 0, acc["e_sum"] / acc["e_n"], np.nan)
        var = np.where(acc["e_n"] > 0, acc["e_sq"] / acc["e_n"] - e_mean**2, np.nan)
    return {
        "t": acc["t"][:n_t],
        "requests": acc["requests"] / n,
        "admitted": acc["admitted"] / n,
        "on_main": acc["on_main"] / n,
        "e_mean": e_mean,
        "e_std": np.sqrt(np.maximum(var, 0.0)),
        "n_runs": np.array(n),
        "period": np.array(period),
    }


def _mean_of(runs: Sequence[Mapping[str, Any]], key: str) -> float | None:
    vals = [r["scalars"].get(key) for r in runs]
    vals = [float(v) for v in vals if v is not None and math.isfinite(float(v))]
    return float(np.mean(vals)) if vals else None


def _sum_of(runs: Sequence[Mapping[str, Any]], key: str) -> int:
    return int(sum(int(r["scalars"].get(key) or 0) for r in runs))


def _pooled_classes(runs: Sequence[Mapping[str, Any]]) -> tuple[list[str], np.ndarray, np.ndarray]:
    names: list[str] = []
    for c in range(len(_ROMAN)):
        if f"requested_{_ROMAN[c]}" in runs[0]["scalars"]:
            names.append(_ROMAN[c])
    req = np.array([_sum_of(runs, f"requested_{n}") for n in names], float)
    adm = np.array([_sum_of(runs, f"admitted_{n}") for n in names], float)
    return names, req, adm


def summarise_access(records: Sequence[Mapping[str, Any]],
                     scenarios: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Headline numbers per scenario, from the runs' scalars.

    Shares pool the counts of all runs (sum admitted / sum requested), which stays defined
    when a short low-demand run has no request of some class; flows and errors are means of
    the per-run values; crashes are totals over the runs, never hidden.
    """
    out: dict[str, dict[str, Any]] = {}
    for name in scenarios:
        runs = _ok(records, name)
        preset = ACCESS_SCENARIOS[name]
        entry: dict[str, Any] = {
            "runs": len(runs),
            "runs_failed": sum(1 for r in records
                               if r.get("scenario") == name and r.get("status") != "ok"),
            "demand_nominal_veh_per_min": preset.demand_veh_per_min,
            "reference_veh_per_min": preset.access.reference_veh_per_min,
        }
        if not runs:
            out[name] = entry
            continue
        names, req, adm = _pooled_classes(runs)
        minutes = sum(float(r["scalars"]["minutes_analysed"]) for r in runs)
        entry.update({
            "duration_s": runs[0]["scalars"]["duration_s"],
            "warmup_s": runs[0]["scalars"]["warmup_s"],
            "demand_veh_per_min": float(req.sum() / minutes) if minutes else None,
            "demand_per_class_veh_per_min": {n: float(req[c] / minutes) if minutes else None
                                             for c, n in enumerate(names)},
            "admitted_flow_veh_per_min": _mean_of(runs, "admitted_flow_veh_per_min"),
            "mean_error_veh_per_min": _mean_of(runs, "mean_error_veh_per_min"),
            "mean_error_std_over_runs": _std_of(runs, "mean_error_veh_per_min"),
            "admitted_share": {n: _ratio(adm[c], req[c]) for c, n in enumerate(names)},
            "composition": {n: _ratio(adm[c], adm.sum()) for c, n in enumerate(names)},
            "requested": {n: int(req[c]) for c, n in enumerate(names)},
            "admitted": {n: int(adm[c]) for c, n in enumerate(names)},
            "model_admitted_share": _model_shares(runs, names, req),
            "pi_mean": _mean_of(runs, "pi_mean"),
            "pi_std": _mean_of(runs, "pi_std"),
            "entry_queue_max": max(int(r["scalars"]["entry_queue_max"]) for r in runs),
            **crash_summary(runs),
            "risk_self": _mean_of(runs, "risk_self"),
            "risk_other": _mean_of(runs, "risk_other"),
            "travel_time_s": _mean_of(runs, "travel_time_s"),
        })
        out[name] = entry
    return out


def _model_shares(runs: Sequence[Mapping[str, Any]], names: Sequence[str],
                  req: np.ndarray) -> dict[str, float | None] | None:
    """Pooled admissions the logistic functions predict at the realised pi, per request."""
    if not all(f"model_admitted_{n}" in r["scalars"] for r in runs for n in names):
        return None
    return {n: _ratio(sum(float(r["scalars"][f"model_admitted_{n}"]) for r in runs), req[c])
            for c, n in enumerate(names)}


def crash_summary(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Crashes summed over runs (every collision highway-env reports), and where they were."""
    return {
        "crashes": _sum_of(runs, "crashes"),
        "crashes_on_main": _sum_of(runs, "crashes_on_main"),
        "crashes_per_run": _sum_of(runs, "crashes") / len(runs),
        "crashed_vehicles_by_route": {route: _sum_of(runs, f"crashed_vehicles_{route}")
                                      for route in ("main", "alt", "approach")},
    }


def _std_of(runs: Sequence[Mapping[str, Any]], key: str) -> float | None:
    vals = [r["scalars"].get(key) for r in runs]
    vals = [float(v) for v in vals if v is not None]
    return float(np.std(vals, ddof=1)) if len(vals) > 1 else None


# --------------------------------------------------------------------------------------------
# The study
# --------------------------------------------------------------------------------------------


def access_tasks(scenarios: Sequence[str], runs: int, duration: float | None, seed: int,
                 engine: str = "highway", warmup: float | None = None) -> list[RunTask]:
    """Tasks of the access study; ``duration``/``warmup`` None: the presets' (1000 s, 100 s)."""
    check_engine(engine)
    configs = {}
    for name in parse_scenarios(list(scenarios), ACCESS_SCENARIOS):
        preset = ACCESS_SCENARIOS[name]
        configs[name] = gate_task_config(
            "access", name, preset.duration if duration is None else duration,
            preset.warmup if warmup is None else warmup)
    return make_tasks("access", configs, runs, seed, engine)


def render_gate_frame(study: str, scenario: str, path: str | Path, seed: int = 0,
                      at_s: float = 60.0) -> Path:
    """Render the gate network after ``at_s`` s of simulation and save it as a PNG.

    The env draws itself (vehicles coloured by kind, the gate line, the controller overlay);
    this only steps it and writes the image. Why a still: it shows what the numbers are about.
    """
    import gymnasium as gym

    import momentum_highway  # noqa: F401
    from momentum_highway.plots_studies import save_rgb_png

    env = gym.make(ENV_IDS[study], config={"scenario": scenario, "duration": at_s + 5.0},
                   render_mode="rgb_array")
    try:
        env.reset(seed=int(seed))
        for _ in range(int(round(at_s))):
            env.step(0)
        frame = env.render()
    finally:
        env.close()
    return save_rgb_png(np.asarray(frame), path)


def write_study_summary(out: Path, *, study: str, engine: str, runs: int, seed: int,
                        tasks: Sequence[RunTask], result, per_scenario: Mapping[str, Any],
                        figures: Sequence[Path], notes: Mapping[str, str],
                        t0: float) -> dict[str, Any]:
    """The closing step every study shares: ``summary.json`` and ``manifest.json``."""
    wall = time.perf_counter() - t0
    summary = {
        "study": study,
        "engine": engine,
        "runs_requested": int(runs),
        "root_seed": int(seed),
        "n_ok": result.n_ok,
        "n_failed": result.n_failed,
        "n_skipped": result.n_skipped,
        "scenarios": dict(per_scenario),
        "figures": [p.name for p in figures],
        "notes": dict(notes),
        "wall_time_s": wall,
    }
    write_json_atomic(summary, out / "summary.json")
    write_manifest(out, study=study, engine=engine,
                   config={t.scenario: t.config for t in tasks}, root_seed=seed, tasks=tasks,
                   wall_time=wall, extra={"runs_requested": int(runs)})
    return summary


def run_access_study(out: str | Path, scenarios: Sequence[str] | str | None = None,
                     runs: int = 10, duration: float | None = None, jobs: int | None = None,
                     seed: int = 0, engine: str = "highway", progress: bool = True,
                     render_frame: bool = True) -> dict[str, Any]:
    """Run (or resume) the access study into ``out`` and write its figures and summary.

    Writes ``runs/`` (per-run JSON + npz), ``runs.csv``, ``manifest.json``, ``summary.json``
    and the PNG figures; returns the summary (with ``"figures"``, the PNG names).
    """
    from momentum_highway import plots_studies as ps

    out = Path(out)
    names = parse_scenarios(scenarios, ACCESS_SCENARIOS)
    tasks = access_tasks(names, runs, duration, seed, engine)
    t0 = time.perf_counter()
    result = run_experiment(tasks, run_access, out, jobs=jobs, progress=progress,
                            desc="access study")
    records = result.records
    write_runs_csv(records, out / "runs.csv")
    per_scenario = summarise_access(records, names)

    figures: list[Path] = []
    agg = {n: aggregate_series(out, records, n) for n in names}
    agg = {n: a for n, a in agg.items() if a is not None}
    reference = ACCESS_SCENARIOS[names[0]].access.reference_veh_per_min
    if agg:
        figures.append(ps.plot_arrival_rates(agg, out / "arrival_rates.png"))
        figures.append(ps.plot_control_error(agg, out / "control_error.png", reference))
        for n, a in agg.items():
            figures.append(ps.plot_access_share(a, n, out / f"access_share_{n}.png"))
    logistics = preset_logistics("access", names[0])
    figures.append(ps.plot_probability_functions(logistics, out / "probability_functions.png",
                                                 title="Access study: admission probabilities"))
    if render_frame:
        frame_scenario = "C" if "C" in names else names[-1]
        figures.append(render_gate_frame("access", frame_scenario, out / "gate_frame.png",
                                         seed=tasks[0].seed if tasks else seed))
    notes = {
        "warmup": "flows, errors and shares use ticks with t >= warm-up only",
        "admitted_share": "admitted / requested per class, counts pooled over runs",
        "composition": "share of each class in the admitted flow, pooled over runs",
        "demand_veh_per_min": "requests measured at the gate after the warm-up",
        "crashes": "every collision highway-env reports, summed over runs; "
                   "crashed_vehicles_by_route: crashed vehicles by their route",
        "model_admitted_share": "admissions the logistic functions predict for the "
                                "requests at the pi the gate actually used, per request",
    }
    return write_study_summary(out, study="access", engine=engine, runs=runs, seed=seed,
                               tasks=tasks, result=result, per_scenario=per_scenario,
                               figures=figures, notes=notes, t0=t0)
