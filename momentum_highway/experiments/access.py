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
    """
    out: dict[str, dict[str, Any]] = {}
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
            out[name] = entry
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
        out[name] = entry
    return out


def model_shares(runs: Sequence[Mapping[str, Any]], names: Sequence[str],
                  req: np.ndarray) -> dict[str, float | None] | None:
    """Pooled admissions the logistic functions predict at the realised pi, per request."""
    if not all(f"model_admitted_{n}" in r["scalars"] for r in runs for n in names):
        return None
    return {n: ratio(sum(float(r["scalars"][f"model_admitted_{n}"]) for r in runs), req[c])
            for c, n in enumerate(names)}


def access_pools(out: Path, records: Sequence[Mapping[str, Any]], names: Sequence[str]
                 ) -> dict[str, dict[str, np.ndarray]]:
    """Per-tick means over the runs of each scenario that ran (the series the figures need),
    read once per command."""
    agg = {n: aggregate_series(out, records, n) for n in names}
    return {n: a for n, a in agg.items() if a is not None}


def access_figures(out: Path, records: Sequence[Mapping[str, Any]], names: Sequence[str],
                   per_scenario: Mapping[str, Any],
                   pooled: Mapping[str, Mapping[str, np.ndarray]] | None = None) -> list[Path]:
    """Arrival rates, control error, access shares per scenario, the logistic functions.

    ``pooled``: [`access_pools`][momentum_highway.experiments.access.access_pools] of the runs, if already read.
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
    """Run (or resume) the access study into ``out``; see `run_gate_study`."""
    return run_gate_study(ACCESS_STUDY, out, scenarios, runs=runs, duration=duration,
                          jobs=jobs, seed=seed, engine=engine, progress=progress,
                          render_frame=render_frame, **kwargs)
