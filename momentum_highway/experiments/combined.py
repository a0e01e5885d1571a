"""The combined access + speed control study (paper Sec. IV, scenarios A-F).

Why the statistics are done this way:

* **Risk is per vehicle, then per run, then across runs.** Within a run the engine gives the
  mean, over the vehicles that drove on the restricted road, of the time integral of
  max(0, dv - threshold) (m/s*s) - the paper's R_i / R_j. Across runs the per-run means are
  averaged and their 95 % confidence interval is the t interval over runs (runs are the
  independent replications; vehicles within a run are not independent). One run gives no
  interval: ``None``, not a zero-width one.
* **Travel time from vehicles that completed the road.** Vehicles still on the road at the
  end and vehicles that crashed are left out, so a crash cleared half-way does not pass for
  a fast trip.
* **Crashes are counted, never hidden.** Every collision the engine reports is summed, and
  those on the restricted road separately.

The driver shared with the access study is `momentum_highway.experiments.gate_study`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway import catalogue
from momentum_highway.experiments.gate_study import (
    GateStudy,
    preset_logistics,
    run_gate_study,
)
from momentum_highway.experiments.summaries import (
    crash_summary,
    load_run_series,
    mean_ci95,
    mean_of,
    ok_records,
    pooled_classes,
    ratio,
    sum_of,
)
from momentum_highway.physics import class_names
from momentum_highway.scenarios import COMBINED_SCENARIOS
from momentum_highway.statistics import welch_difference

__all__ = ["COMBINED_NOTES", "COMBINED_STUDY", "SAFETY_COMPARISONS", "SAFETY_MEASURES",
           "combined_figures", "run_combined_study", "safety_finding", "safety_summary",
           "summarise_combined", "travel_times_by_class", "travel_times_of"]

SAFETY_MEASURES: Mapping[str, tuple[str, bool]] = {
    m.key: (m.unit, m.higher_is_worse) for m in catalogue.family("safety")}
"""Surrogate safety measures in the summary (``momentum_highway.safety``), on the protected
road, name -> (unit, higher is worse). Per-run scalars are ``ssm_<name>[_<class>]``. A view of
the catalogue's ``safety`` family: a new measure is a row there."""

SAFETY_COMPARISONS: tuple[tuple[str, str, str], ...] = (
    ("B", "A", "speed control"), ("C", "A", "access control"),
    ("D", "A", "both controls"), ("F", "E", "speed control at reduced demand"),
)
"""The comparisons the safety finding makes: (treated, baseline, what the treatment adds)."""


def safety_summary(runs: Sequence[Mapping[str, Any]], names: Sequence[str]
                   ) -> dict[str, Any] | None:
    """Mean and 95 % t interval over runs of every safety measure.

    Every [`SAFETY_MEASURES`][momentum_highway.experiments.combined.SAFETY_MEASURES] entry, for
    all vehicles on the protected road and per class (the follower's class); ``net``:
    the whole network.

    Parameters
    ----------
    runs : sequence of mapping
        Successful run records of one scenario.
    names : sequence of str
        The classes' names (``"I"``, ``"II"``, ...).

    Returns
    -------
    dict or None
        ``vehicle_hours_per_run``, one ``{mean, ci95, runs}`` per measure (lower bound
        clipped at 0), ``per_class`` and ``net``; None when the runs carry no safety
        measures (e.g. the gate-level engine).
    """
    if not runs or "ssm_vehicle_hours" not in runs[0]["scalars"]:
        return None

    def stat(key: str) -> dict[str, Any]:
        vals = [r["scalars"].get(key) for r in runs]
        mean, ci = mean_ci95(vals, nonnegative=True)
        return {"mean": mean, "ci95": ci, "runs": sum(v is not None for v in vals)}

    return {
        "vehicle_hours_per_run": mean_of(runs, "ssm_vehicle_hours"),
        **{m: stat(f"ssm_{m}") for m in SAFETY_MEASURES},
        "per_class": {n: {"vehicle_hours_per_run": mean_of(runs, f"ssm_vehicle_hours_{n}"),
                          **{m: stat(f"ssm_{m}_{n}") for m in SAFETY_MEASURES}}
                      for n in names},
        "net": {m: stat(f"ssm_net_{m}") for m in ("conflicts_per_veh_h", "tet_s_per_veh_h",
                                                  "tit_s2_per_veh_h", "max_drac")},
    }


def _welch(treated: Sequence[float], base: Sequence[float]) -> tuple[float, list[float]] | None:
    """Difference of means (treated - base) and its Welch 95 % interval; None below 2 + 2."""
    return welch_difference(base, treated)


def safety_finding(records: Sequence[Mapping[str, Any]], scenarios: Sequence[str]
                   ) -> dict[str, Any] | None:
    """Does speed or access control make a classic conflict measure worse, and for which class?

    For each comparison of [`SAFETY_COMPARISONS`][momentum_highway.experiments.combined.SAFETY_COMPARISONS] whose two scenarios ran, the difference
    of each measure (all vehicles and per class) with its Welch 95 % interval over runs (the
    scenarios have their own seeds, so runs are not paired). "worse" means the interval lies
    wholly on the worse side (above 0, below 0 for the minimum TTC), "better" the reverse.

    Parameters
    ----------
    records : sequence of mapping
        The run records of the study (only successful ones count).
    scenarios : sequence of str
        The scenarios that ran.

    Returns
    -------
    dict or None
        ``{"comparisons": {"B-A": {what, measures, worse, better}, ...}, "text": one
        paragraph}``; None without a compared pair of scenarios carrying safety measures.
    """
    by = {n: ok_records(records, n) for n in scenarios}
    if not any(by.get(t) and by.get(b) and "ssm_vehicle_hours" in by[t][0]["scalars"]
               for t, b, _ in SAFETY_COMPARISONS):
        return None
    names = [n for n in class_names(10)
             if any(f"ssm_vehicle_hours_{n}" in r["scalars"] for rs in by.values() for r in rs)]
    comparisons: dict[str, Any] = {}
    sentences = []
    for treated, base, what in SAFETY_COMPARISONS:
        if not by.get(treated) or not by.get(base):
            continue
        worse, better, rows = [], [], {}
        better_groups: dict[str, list[str]] = {}
        for m, (unit, higher_worse) in SAFETY_MEASURES.items():
            for group in ("all", *names):
                key = f"ssm_{m}" if group == "all" else f"ssm_{m}_{group}"
                d = _welch([r["scalars"].get(key) for r in by[treated]],
                           [r["scalars"].get(key) for r in by[base]])
                if d is None:
                    continue
                diff, (lo, hi) = d
                sign = 1.0 if higher_worse else -1.0
                verdict = ("worse" if sign * lo > 0 and sign * hi > 0 else
                           "better" if sign * lo < 0 and sign * hi < 0 else "no clear change")
                rows[f"{m}/{group}"] = {"difference": diff, "ci95": [lo, hi],
                                        "verdict": verdict}
                label = f"{m} ({'all' if group == 'all' else 'class ' + group}: "
                label += f"{diff:+.3g} [{lo:+.3g}, {hi:+.3g}] {unit})"
                if verdict == "worse":
                    worse.append(label)
                elif verdict == "better":
                    better.append(label)
                    better_groups.setdefault(m, []).append(group)
        comparisons[f"{treated}-{base}"] = {"what": what, "measures": rows,
                                            "worse": worse, "better": better}
        text = f"{what} ({treated} vs {base}): "
        text += ("worse in " + "; ".join(worse)) if worse else "worse in no measure"
        # What gets worse is the answer, in full; what gets better, by measure and class
        # (every number is in "comparisons").
        text += ((", better in " + "; ".join(f"{m} ({', '.join(g)})"
                                             for m, g in better_groups.items()))
                 if better else ", better in none")
        sentences.append(text + ".")
    any_worse = [k for k, c in comparisons.items() if c["worse"]]
    head = ("No control makes any surrogate safety or injury-weighted measure worse beyond "
            "its 95 % interval, for any class. " if not any_worse else
            "A control makes a measure worse beyond its 95 % interval in "
            + ", ".join(any_worse) + ". ")
    return {"comparisons": comparisons, "text": head + " ".join(sentences)}


def travel_times_by_class(out_dir: str | Path, records: Sequence[Mapping[str, Any]],
                          scenario: str) -> dict[str, np.ndarray]:
    """Travel times (s) of vehicles that completed the restricted road, pooled over runs.

    Vehicles still on the road at the end and vehicles that crashed are left out.

    Parameters
    ----------
    out_dir : str or pathlib.Path
        The study's folder (the runs' series are read from ``runs/``).
    records : sequence of mapping
        The run records of the study.
    scenario : str
        The scenario.

    Returns
    -------
    dict of str to numpy.ndarray
        Class name -> the travel times, s (empty without series).
    """
    chunks: dict[int, list[np.ndarray]] = {}
    n_classes = 0
    for r in ok_records(records, scenario):
        s = load_run_series(out_dir, r, ("requests", "veh_travel_time_s", "veh_t_enter_main",
                                          "veh_crashed", "veh_class"))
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


def travel_times_of(out_dir: str | Path, records: Sequence[Mapping[str, Any]],
                    scenarios: Sequence[str]) -> dict[str, dict[str, np.ndarray]]:
    """[`travel_times_by_class`][momentum_highway.experiments.combined.travel_times_by_class] of every scenario: what the study pools from the runs'
    series (read once per command, for the summary and the figure).

    Parameters
    ----------
    out_dir : str or pathlib.Path
        The study's folder.
    records : sequence of mapping
        The run records of the study.
    scenarios : sequence of str
        The scenarios.

    Returns
    -------
    dict of str to dict of str to numpy.ndarray
        Scenario -> class name -> travel times, s.
    """
    return {n: travel_times_by_class(out_dir, records, n) for n in scenarios}


def summarise_combined(out_dir: Path | None, records: Sequence[Mapping[str, Any]],
                       scenarios: Sequence[str],
                       travel_times: Mapping[str, Mapping[str, np.ndarray]] | None = None
                       ) -> dict[str, dict[str, Any]]:
    """Headline numbers per scenario (keys documented in the module docstring and README).

    Travel times per class are pooled from the runs' series too: ``travel_times`` when
    given ([`travel_times_of`][momentum_highway.experiments.combined.travel_times_of]), else read from ``out_dir`` (the result folder) when
    that is given.

    Parameters
    ----------
    out_dir : pathlib.Path or None
        The study's folder, read for the travel times when ``travel_times`` is None.
    records : sequence of mapping
        The run records of the study (any status; failed runs are counted as such).
    scenarios : sequence of str
        Scenarios of [`COMBINED_SCENARIOS`][momentum_highway.scenarios.COMBINED_SCENARIOS].
    travel_times : mapping, optional
        ``travel_times_of`` of the runs, if already read.

    Returns
    -------
    dict of str to dict
        Per scenario: its preset's settings and, with runs, flows (veh/min), class mix and
        shares, ``risk_self`` / ``risk_other`` (m/s * s) with 95 % intervals and per class,
        ``travel_time_s`` (s) with its interval (and per class, median, with travel times),
        vehicles on the road, crashes, the entry queue's maximum and ``safety``
        ([`safety_summary`][momentum_highway.experiments.combined.safety_summary]). The
        meaning of each is in
        [`COMBINED_NOTES`][momentum_highway.experiments.combined.COMBINED_NOTES].

    Raises
    ------
    KeyError
        For a scenario that is not a preset of the combined study.
    """
    if travel_times is None and out_dir is not None:
        travel_times = travel_times_of(out_dir, records, scenarios)
    out: dict[str, dict[str, Any]] = {}
    for name in scenarios:
        preset = COMBINED_SCENARIOS[name]
        runs = ok_records(records, name)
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
        names, req, adm = pooled_classes(runs)
        minutes = sum(float(r["scalars"]["minutes_analysed"]) for r in runs)
        risk_self, risk_self_ci = mean_ci95([r["scalars"]["risk_self"] for r in runs], True)
        risk_other, risk_other_ci = mean_ci95([r["scalars"]["risk_other"] for r in runs], True)
        tt, tt_ci = mean_ci95([r["scalars"].get("travel_time_s") for r in runs], True)
        entry.update({
            "duration_s": runs[0]["scalars"]["duration_s"],
            "warmup_s": runs[0]["scalars"]["warmup_s"],
            "demand_veh_per_min": float(req.sum() / minutes) if minutes else None,
            "admitted_flow_veh_per_min": mean_of(runs, "admitted_flow_veh_per_min"),
            "admitted_per_class": {n: float(adm[c] / minutes) if minutes else None
                                   for c, n in enumerate(names)},
            "composition": {n: ratio(adm[c], adm.sum()) for c, n in enumerate(names)},
            "admitted_share": {n: ratio(adm[c], req[c]) for c, n in enumerate(names)},
            "mean_error_veh_per_min": mean_of(runs, "mean_error_veh_per_min"),
            "risk_self": risk_self,
            "risk_self_ci95": risk_self_ci,
            "risk_other": risk_other,
            "risk_other_ci95": risk_other_ci,
            "risk_self_per_class": {n: mean_of(runs, f"risk_self_{n}") for n in names},
            "risk_other_per_class": {n: mean_of(runs, f"risk_other_{n}") for n in names},
            "travel_time_s": tt,
            "travel_time_s_ci95": tt_ci,
            "mean_vehicles_on_road": mean_of(runs, "mean_vehicles_on_road"),
            "vehicles_on_road_per_run": mean_of(runs, "vehicles_on_road"),
            "vehicles_completed": sum_of(runs, "vehicles_completed"),
            **crash_summary(runs),
            "entry_queue_max": max(int(r["scalars"]["entry_queue_max"]) for r in runs),
            "safety": safety_summary(runs, names),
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


def combined_figures(out: Path, records: Sequence[Mapping[str, Any]], names: Sequence[str],
                     per_scenario: Mapping[str, Any],
                     travel_times: Mapping[str, Mapping[str, np.ndarray]] | None = None
                     ) -> list[Path]:
    """Class mix, risk exceedance with CIs, travel times per class, the logistic functions.

    Parameters
    ----------
    out : pathlib.Path
        The study's folder; the PNGs are written into it.
    records : sequence of mapping
        The run records of the command.
    names : sequence of str
        The scenarios (the first gives the reference).
    per_scenario : mapping
        The per-scenario summary
        ([`summarise_combined`][momentum_highway.experiments.combined.summarise_combined]).
    travel_times : mapping, optional
        [`travel_times_of`][momentum_highway.experiments.combined.travel_times_of] of the
        runs, if already read; else they are read here.

    Returns
    -------
    list of pathlib.Path
        ``class_mix.png``, ``risk_exceedance.png``, ``travel_times.png``,
        ``probability_functions.png`` and, where the summary has safety measures,
        ``safety_measures.png``.
    """
    from momentum_highway.plots import studies as ps

    times = travel_times if travel_times is not None else travel_times_of(out, records, names)
    reference = COMBINED_SCENARIOS[names[0]].access.reference_veh_per_min
    from momentum_highway.plots.safety import plot_safety

    safety = [plot_safety(per_scenario, out / "safety_measures.png")] if any(
        (e.get("safety") or None) for e in per_scenario.values()) else []
    return [
        ps.plot_class_mix(per_scenario, out / "class_mix.png", reference),
        ps.plot_risk(per_scenario, out / "risk_exceedance.png"),
        ps.plot_travel_times(times, out / "travel_times.png"),
        ps.plot_probability_functions(
            preset_logistics("combined", "D"), out / "probability_functions.png",
            title="Combined study: admission probabilities"),
        *safety,
    ]


COMBINED_NOTES: Mapping[str, str] = {
        "risk": "mean over vehicles that drove on the restricted road of the time integral "
                "of max(0, dv - threshold), m/s*s; averaged over runs, t-based 95 % CI "
                "over runs, lower bound clipped at 0 (null with one run)",
        "travel_time_s": "mean over runs of the per-run mean over vehicles that completed "
                         "the restricted road without crashing",
        "admitted_per_class": "admitted veh/min per class after the warm-up, pooled",
        "mean_vehicles_on_road": "time-average number of vehicles on the restricted road "
                                 "after the warm-up",
        "crashes": "every collision the engine reports, summed over runs; crashes_on_main "
                   "those on the restricted road",
        "mean_error_veh_per_min": "null where access control is off (controller not "
                                  "stepped)",
        "safety": "surrogate safety measures on the restricted road (momentum_highway.safety"
                  "): TTC conflicts (TTC < 3 s) and DRAC conflicts (DRAC > 3 m/s2) per "
                  "vehicle-hour, TET (s) and TIT (s2) per vehicle-hour, max DRAC (m/s2) and "
                  "min TTC (s) per run, injury-weighted exposure (time integral of P(MAIS3+)"
                  ", s per vehicle-hour: self = frontal curve of the striking follower, other "
                  "= rear-end curve of the struck leader, booked on the follower; received = "
                  "the same, booked on the leader); per_class by the follower's class (the "
                  "leader's for received and conflicts_as_leader); mean and t 95 % CI over "
                  "runs; null where undefined",
    }
"""What each field of the combined study's ``summary.json`` means (written into it as ``notes``)."""


def _summarise(records: Sequence[Mapping[str, Any]], names: Sequence[str],
               travel_times: Mapping[str, Mapping[str, np.ndarray]] | None
               ) -> dict[str, dict[str, Any]]:
    return summarise_combined(None, records, names, travel_times=travel_times)


def _findings(records: Sequence[Mapping[str, Any]], names: Sequence[str]) -> dict[str, Any]:
    return {"safety_finding": safety_finding(records, names)}


COMBINED_STUDY = GateStudy(name="combined", summarise=_summarise, figures=combined_figures,
                           notes=COMBINED_NOTES, frame_scenario="D", pool=travel_times_of,
                           findings=_findings)
"""The combined study (paper Sec. IV) as the gate-study runner runs it: its summary, figures,
notes, pooling and findings.
"""


def run_combined_study(out: str | Path, scenarios: Sequence[str] | str | None = None,
                       runs: int = 5, duration: float | None = None, jobs: int | None = None,
                       seed: int = 0, engine: str = "highway", progress: bool = True,
                       render_frame: bool | str = True, **kwargs: Any) -> dict[str, Any]:
    """Run (or resume) the combined study (paper Sec. IV) into ``out``.

    Writes what [`run_access_study`][momentum_highway.experiments.access.run_access_study]
    writes. Besides the gate-study summary, ``summary.json`` carries ``safety_finding``
    ([`safety_finding`][momentum_highway.experiments.combined.safety_finding]: does a control make a conflict measure worse, for which class),
    computed from the same runs as every other number of the summary.

    Parameters
    ----------
    out : str or pathlib.Path
        The result folder.
    scenarios : sequence of str or str, optional
        Scenarios of [`COMBINED_SCENARIOS`][momentum_highway.scenarios.COMBINED_SCENARIOS]
        (``"A,D"`` or a list, any case); None: all six.
    runs : int, default 5
        Monte Carlo runs per scenario (>= 1); the paper's is 100.
    duration : float, optional
        Length of a run, s; default the preset's (3600 s).
    jobs : int, optional
        Local worker processes (None: the cores available). Results do not depend on it.
    seed : int, default 0
        The root seed.
    engine : str, default "highway"
        A registered engine ([`get_engine`][momentum_highway.engines.get_engine]).
    progress : bool, default True
        Show a progress bar.
    render_frame : bool or "always", default True
        Draw ``gate_frame.png`` with the ``highway`` engine (True), any engine
        (``"always"``), or not (False).
    **kwargs
        ``warmup``, ``overrides``, ``executor``, ``scheduler``, ``trajectories``: as
        [`run_access_study`][momentum_highway.experiments.access.run_access_study]'s.

    Returns
    -------
    dict
        The summary written to ``summary.json`` (``scenarios``: per scenario,
        [`summarise_combined`][momentum_highway.experiments.combined.summarise_combined]'s
        entry; ``safety_finding``; ``figures``; ...).

    Raises
    ------
    ValueError
        As [`run_access_study`][momentum_highway.experiments.access.run_access_study]'s.
    """
    return run_gate_study(COMBINED_STUDY, out, scenarios, runs=runs, duration=duration,
                          jobs=jobs, seed=seed, engine=engine, progress=progress,
                          render_frame=render_frame, **kwargs)
