"""The access case study (paper Sec. II-D): its summary, figures and notes.

Everything a gate study shares (tasks in preset terms, engines, the runner, summary and
manifest) is in `momentum_highway.experiments.gate_study`; numbers of one run come from
its series through `momentum_highway.experiments.summaries.gate_scalars`. With access
control off the controller is not stepped and pi/yhat/e are NaN: every average is NaN-aware
and an all-NaN average becomes ``None`` in JSON, never a fake zero.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway.experiments.gate_study import (
    GateStudy,
    preset_logistics,
    run_gate_study,
)
from momentum_highway.experiments.summaries import (
    aggregate_series,
    crash_summary,
    mean_of,
    ok_records,
    pooled_classes,
    ratio,
    std_of,
)
from momentum_highway.scenarios import ACCESS_SCENARIOS

__all__ = ["ACCESS_NOTES", "ACCESS_STUDY", "access_figures", "access_pools", "model_shares",
           "run_access_study", "summarise_access"]


def summarise_access(out: Path | None, records: Sequence[Mapping[str, Any]],
                     scenarios: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Headline numbers per scenario, from the runs' scalars.

    Shares pool the counts of all runs (sum admitted / sum requested), which stays defined
    when a short low-demand run has no request of some class; flows and errors are means of
    the per-run values; crashes are totals over the runs, never hidden.

    Parameters
    ----------
    out : pathlib.Path or None
        The study's result folder. Not read: the numbers come from the records' scalars
        alone; the parameter is kept so the signature matches
        [`summarise_combined`][momentum_highway.experiments.combined.summarise_combined]'s
        (which reads its ``out_dir`` for travel times when none are given); the study passes
        None.
    records : sequence of mapping
        The run records of the study (any status; failed runs are counted as such).
    scenarios : sequence of str
        The scenarios to summarise, keys of
        [`ACCESS_SCENARIOS`][momentum_highway.scenarios.ACCESS_SCENARIOS].

    Returns
    -------
    dict of str to dict
        Per scenario: ``runs``, ``runs_failed``, the nominal demand and the reference
        (veh/min); with runs also the measured demand and flows (veh/min), the control error,
        per class ``admitted_share``, ``composition``, ``requested``, ``admitted`` and
        ``model_admitted_share``, pi's mean and spread, the entry queue's maximum, the
        crashes, ``risk_self``, ``risk_other`` (m/s * s) and ``travel_time_s`` (s). The
        meaning of each is in [`ACCESS_NOTES`][momentum_highway.experiments.access.ACCESS_NOTES].

    Raises
    ------
    KeyError
        For a scenario that is not a preset of the access study.
    """
    summary: dict[str, dict[str, Any]] = {}
    for name in scenarios:
        runs = ok_records(records, name)
        preset = ACCESS_SCENARIOS[name]
        entry: dict[str, Any] = {
            "runs": len(runs),
            "runs_failed": sum(1 for r in records
                               if r.get("scenario") == name and r.get("status") != "ok"),
            "demand_nominal_veh_per_min": preset.demand_veh_per_min,
            "reference_veh_per_min": preset.access.reference_veh_per_min,
        }
        if not runs:
            summary[name] = entry
            continue
        names, req, adm = pooled_classes(runs)
        minutes = sum(float(r["scalars"]["minutes_analysed"]) for r in runs)
        entry.update({
            "duration_s": runs[0]["scalars"]["duration_s"],
            "warmup_s": runs[0]["scalars"]["warmup_s"],
            "demand_veh_per_min": float(req.sum() / minutes) if minutes else None,
            "arrivals_veh_per_min": mean_of(runs, "arrivals_veh_per_min"),
            "demand_per_class_veh_per_min": {n: float(req[c] / minutes) if minutes else None
                                             for c, n in enumerate(names)},
            "admitted_flow_veh_per_min": mean_of(runs, "admitted_flow_veh_per_min"),
            "mean_error_veh_per_min": mean_of(runs, "mean_error_veh_per_min"),
            "mean_error_std_over_runs": std_of(runs, "mean_error_veh_per_min"),
            "admitted_share": {n: ratio(adm[c], req[c]) for c, n in enumerate(names)},
            "composition": {n: ratio(adm[c], adm.sum()) for c, n in enumerate(names)},
            "requested": {n: int(req[c]) for c, n in enumerate(names)},
            "admitted": {n: int(adm[c]) for c, n in enumerate(names)},
            "model_admitted_share": model_shares(runs, names, req),
            "pi_mean": mean_of(runs, "pi_mean"),
            "pi_std": mean_of(runs, "pi_std"),
            "entry_queue_max": max(int(r["scalars"]["entry_queue_max"]) for r in runs),
            **crash_summary(runs),
            "risk_self": mean_of(runs, "risk_self"),
            "risk_other": mean_of(runs, "risk_other"),
            "travel_time_s": mean_of(runs, "travel_time_s"),
        })
        summary[name] = entry
    return summary


def model_shares(runs: Sequence[Mapping[str, Any]], names: Sequence[str],
                  req: np.ndarray) -> dict[str, float | None] | None:
    """Pooled admissions the logistic functions predict at the realised pi, per request.

    Parameters
    ----------
    runs : sequence of mapping
        Successful run records of one scenario.
    names : sequence of str
        The classes' names (``"I"``, ``"II"``, ...).
    req : numpy.ndarray
        Requests per class, pooled over the runs.

    Returns
    -------
    dict of str to float or None, or None
        Per class: the predicted admissions over the requests (None without requests); None
        when some run lacks its ``model_admitted_<class>`` scalars.
    """
    if not all(f"model_admitted_{n}" in r["scalars"] for r in runs for n in names):
        return None
    return {n: ratio(sum(float(r["scalars"][f"model_admitted_{n}"]) for r in runs), req[c])
            for c, n in enumerate(names)}


def access_pools(out: Path, records: Sequence[Mapping[str, Any]], names: Sequence[str]
                 ) -> dict[str, dict[str, np.ndarray]]:
    """Per-tick means over the runs of each scenario that ran (the series the figures need),
    read once per command.

    Parameters
    ----------
    out : pathlib.Path
        The study's folder (the runs' series are read from ``runs/``).
    records : sequence of mapping
        The run records of the command.
    names : sequence of str
        The scenarios.

    Returns
    -------
    dict of str to dict of str to numpy.ndarray
        Per scenario with at least one successful run: the means of
        ``experiments.summaries.aggregate_series`` (``t``, ``requests``, ``admitted``,
        ``on_main`` and the error's mean and spread, per tick).
    """
    agg = {n: aggregate_series(out, records, n) for n in names}
    return {n: a for n, a in agg.items() if a is not None}


def access_figures(out: Path, records: Sequence[Mapping[str, Any]], names: Sequence[str],
                   per_scenario: Mapping[str, Any],
                   pooled: Mapping[str, Mapping[str, np.ndarray]] | None = None) -> list[Path]:
    """Arrival rates, control error, access shares per scenario, the logistic functions.

    Parameters
    ----------
    out : pathlib.Path
        The study's folder; the PNGs are written into it.
    records : sequence of mapping
        The run records of the command.
    names : sequence of str
        The scenarios (the first gives the reference and the logistic functions).
    per_scenario : mapping
        The per-scenario summary (not read by these figures).
    pooled : mapping, optional
        [`access_pools`][momentum_highway.experiments.access.access_pools] of the runs, if
        already read; else they are read here.

    Returns
    -------
    list of pathlib.Path
        The figures written: ``arrival_rates.png``, ``control_error.png``,
        ``access_share_<scenario>.png`` (with series), ``probability_functions.png``.
    """
    from momentum_highway.plots import studies as ps

    figures: list[Path] = []
    agg = pooled if pooled is not None else access_pools(out, records, names)
    reference = ACCESS_SCENARIOS[names[0]].access.reference_veh_per_min
    if agg:
        figures.append(ps.plot_arrival_rates(agg, out / "arrival_rates.png"))
        figures.append(ps.plot_control_error(agg, out / "control_error.png", reference))
        for n, a in agg.items():
            figures.append(ps.plot_access_share(a, n, out / f"access_share_{n}.png"))
    logistics = preset_logistics("access", names[0])
    figures.append(ps.plot_probability_functions(logistics, out / "probability_functions.png",
                                                 title="Access study: admission probabilities"))
    return figures


ACCESS_NOTES: Mapping[str, str] = {
        "warmup": "flows, errors and shares use ticks with t >= warm-up only",
        "admitted_share": "admitted / requested per class, counts pooled over runs",
        "composition": "share of each class in the admitted flow, pooled over runs",
        "demand_veh_per_min": "requests measured at the gate after the warm-up",
        "crashes": "every collision the engine reports, summed over runs; "
                   "crashed_vehicles_by_route: crashed vehicles by their route",
        "model_admitted_share": "admissions the logistic functions predict for the "
                                "requests at the pi the gate actually used, per request",
    }
"""What each field of the access study's ``summary.json`` means (written into it as ``notes``)."""


def _summarise(records: Sequence[Mapping[str, Any]], names: Sequence[str], pooled: Any
               ) -> dict[str, dict[str, Any]]:
    return summarise_access(None, records, names)


ACCESS_STUDY = GateStudy(name="access", summarise=_summarise, figures=access_figures,
                         notes=ACCESS_NOTES, frame_scenario="C", pool=access_pools)
"""The access study (paper Sec. II-D) as the gate-study runner runs it: its summary, figures, notes
and pooling.
"""


def run_access_study(out: str | Path, scenarios: Sequence[str] | str | None = None,
                     runs: int = 10, duration: float | None = None, jobs: int | None = None,
                     seed: int = 0, engine: str = "highway", progress: bool = True,
                     render_frame: bool | str = True, **kwargs: Any) -> dict[str, Any]:
    """Run (or resume) the access study (paper Sec. II-D) into ``out``.

    Writes ``runs/`` (per-run JSON and npz), ``runs.csv``, ``manifest.json``,
    ``summary.json`` and the PNG figures. Every number of the summary comes from the runs of
    this call (resumed or fresh); a folder holding runs of other settings is refused.

    Parameters
    ----------
    out : str or pathlib.Path
        The result folder.
    scenarios : sequence of str or str, optional
        Scenarios of [`ACCESS_SCENARIOS`][momentum_highway.scenarios.ACCESS_SCENARIOS]
        (``"A,C"`` or a list, any case); None: all three.
    runs : int, default 10
        Monte Carlo runs per scenario (>= 1); the paper's is 1000.
    duration : float, optional
        Length of a run, s; default the preset's (1000 s).
    jobs : int, optional
        Local worker processes (None: the cores available). Results do not depend on it.
    seed : int, default 0
        The root seed; each run's seed derives from it, the scenario and the run index.
    engine : str, default "highway"
        A registered engine ([`get_engine`][momentum_highway.engines.get_engine]): ``highway``,
        ``gate``, ``batch``, ``sumo``, ...
    progress : bool, default True
        Show a progress bar.
    render_frame : bool or "always", default True
        Draw ``gate_frame.png``, a highway-env frame of the network: with the ``highway``
        engine (True), with any engine (``"always"``), or not (False).
    **kwargs
        The gate-study driver's other options: ``warmup`` (s), ``overrides`` (keys of
        [`GATE_OVERRIDES`][momentum_highway.scenarios.GATE_OVERRIDES], SI units),
        ``executor`` (``"process"`` or ``"dask"``), ``scheduler`` (a Dask scheduler's
        address) and ``trajectories`` (bool: each run also writes its trajectory table under
        ``out/trajectories/``; not with ``scheduler``).

    Returns
    -------
    dict
        The summary written to ``summary.json``: ``study``, ``engine``, the run counts,
        ``scenarios`` (per scenario, the entry of
        [`summarise_access`][momentum_highway.experiments.access.summarise_access]),
        ``figures`` (the PNG names), ``notes`` and ``wall_time_s``.

    Raises
    ------
    ValueError
        For an unknown scenario, engine or override, a value out of range, runs that would
        not fit in memory, or a folder holding runs of other settings (``SettingsMismatch``).
    """
    return run_gate_study(ACCESS_STUDY, out, scenarios, runs=runs, duration=duration,
                          jobs=jobs, seed=seed, engine=engine, progress=progress,
                          render_frame=render_frame, **kwargs)
