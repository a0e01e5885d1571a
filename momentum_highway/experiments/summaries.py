"""Numbers of gate-study runs, from the result contract only (per-run series and scalars).

Shared by the access and combined studies and by every engine's output: nothing here knows a
simulator. An undefined number is None (JSON null), never a fake zero.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway.experiments.runfiles import read_series
from momentum_highway.physics import class_names

# The intervals live in the statistics module; re-exported here, where studies and docs
# have always imported them from.
from momentum_highway.statistics import mean_ci95, t_quantile_975, wilson_interval

__all__ = [
    "aggregate_series",
    "crash_summary",
    "gate_scalars",
    "load_run_series",
    "mean_ci95",
    "mean_of",
    "nanmean",
    "ok_records",
    "pooled_classes",
    "ratio",
    "safety_scalars",
    "std_of",
    "sum_of",
    "t_quantile_975",
    "wilson_interval",
]


def nanmean(x: np.ndarray) -> float | None:
    x = np.asarray(x, dtype=float)
    finite = np.isfinite(x)
    return float(x[finite].mean()) if finite.any() else None


def ratio(num: float, den: float) -> float | None:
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
        "requests_veh_per_min": ratio(req.sum(), minutes),
        "arrivals_veh_per_min": ratio(np.asarray(series["arrivals"])[after].sum(), minutes)
        if "arrivals" in series else None,
        "admitted_flow_veh_per_min": ratio(total_adm, minutes),
        "mean_error_veh_per_min": nanmean(np.asarray(series["e"])[after]),
        "mean_yhat_veh_per_min": nanmean(np.asarray(series["yhat"])[after]),
        "entry_queue_max": int(np.max(series["queue"])) if np.size(series["queue"]) else 0,
        "mean_vehicles_on_road": nanmean(np.asarray(series["on_main"])[after].sum(axis=1)),
    }
    for c, name in enumerate(names):
        out[f"requested_{name}"] = int(req[c])
        out[f"admitted_{name}"] = int(adm[c])
        out[f"admitted_share_{name}"] = ratio(adm[c], req[c])
        out[f"composition_{name}"] = ratio(adm[c], total_adm)
    pi = np.asarray(series["pi"], dtype=float)
    out["pi_mean"] = nanmean(pi[after])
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
    out["risk_self"] = float(rs[on].mean()) if on.any() else None
    out["risk_other"] = float(ro[on].mean()) if on.any() else None
    out["travel_time_s"] = float(tt[completed].mean()) if completed.any() else None
    # Engines that count lane changes (engines.base.OPTIONAL_VEHICLE_KEYS); None otherwise.
    if "veh_lane_changes" in series:
        lc = np.asarray(series["veh_lane_changes"], dtype=float)
        out["lane_changes_per_vehicle"] = float(lc[completed].mean()) if completed.any() else None
    else:
        out["lane_changes_per_vehicle"] = None
    for c, name in enumerate(names):
        sel = on & (cls == c)
        done = completed & (cls == c)
        out[f"risk_self_{name}"] = float(rs[sel].mean()) if sel.any() else None
        out[f"risk_other_{name}"] = float(ro[sel].mean()) if sel.any() else None
        out[f"travel_time_s_{name}"] = float(tt[done].mean()) if done.any() else None
    out.update(safety_scalars(series, names))
    return out


_SSM_RATES = {"conflicts": "conflicts_per_veh_h", "drac_conflicts": "drac_conflicts_per_veh_h",
              "conflicts_as_leader": "conflicts_as_leader_per_veh_h",
              "tet_s": "tet_s_per_veh_h", "tit_s2": "tit_s2_per_veh_h",
              "inj_self_s": "inj_self_s_per_veh_h", "inj_other_s": "inj_other_s_per_veh_h",
              "inj_received_s": "inj_received_s_per_veh_h"}
"""Per-vehicle-hour safety totals of `safety_scalars` (stat column -> scalar stem)."""


def safety_scalars(series: Mapping[str, np.ndarray], names: Sequence[str]) -> dict[str, Any]:
    """Surrogate safety measures of one run (``ssm_*``), from its ``ssm_veh_*`` series.

    On the protected road (zone ``main``): totals of `_SSM_RATES` per vehicle-hour
    driven there, ``ssm_max_drac`` (m/s^2) and ``ssm_min_ttc_s`` over its vehicles, and the
    same per momentum class (``_<class>``, the class of the follower, or of the leader for
    ``conflicts_as_leader`` and ``inj_received``). ``ssm_net_*``: the whole network. Empty
    when the engine computes no safety measures; None where a number is undefined (no
    vehicle-hours; no vehicle ahead for DRAC; never closing for the minimum TTC).
    """
    if "ssm_veh_id" not in series:
        return {}
    ids = np.asarray(series["ssm_veh_id"])
    zones = sorted({k[len("ssm_veh_time_s_"):] for k in series if k.startswith("ssm_veh_time_s_")})
    vid = np.asarray(series["veh_vid"])
    order = np.argsort(vid)
    pos = np.searchsorted(vid[order], ids)
    known = (pos < vid.size) & (vid[order][np.minimum(pos, max(vid.size - 1, 0))] == ids) \
        if vid.size else np.zeros(ids.size, bool)
    cls = np.full(ids.size, -1)
    cls[known] = np.asarray(series["veh_class"])[order][pos[known]]

    def col(stat: str, zone_set: Sequence[str]) -> np.ndarray:
        return sum(np.asarray(series[f"ssm_veh_{stat}_{z}"], float) for z in zone_set)

    def extreme(stat: str, zone_set: Sequence[str], fn) -> np.ndarray:
        return fn(np.stack([np.asarray(series[f"ssm_veh_{stat}_{z}"], float)
                            for z in zone_set]), axis=0)

    out: dict[str, Any] = {}
    for prefix, zone_set in (("ssm_", ["main"]), ("ssm_net_", zones)):
        if not set(zone_set) <= set(zones):
            continue
        hours = col("time_s", zone_set) / 3600.0
        with warnings.catch_warnings():  # all-NaN: a vehicle never there (NaN stays NaN)
            warnings.simplefilter("ignore", RuntimeWarning)
            drac = extreme("max_drac", zone_set, np.nanmax)
            ttc = extreme("min_ttc_s", zone_set, np.nanmin)
        groups = [("", np.ones(ids.size, bool))]
        if prefix == "ssm_":
            groups += [(f"_{n}", cls == c) for c, n in enumerate(names)]
        for suffix, sel in groups:
            h = float(hours[sel].sum())
            out[f"{prefix}vehicle_hours{suffix}"] = h
            for stat, stem in _SSM_RATES.items():
                out[f"{prefix}{stem}{suffix}"] = (float(col(stat, zone_set)[sel].sum()) / h
                                                 if h > 0 else None)
            d = drac[sel][np.isfinite(drac[sel])]
            out[f"{prefix}max_drac{suffix}"] = float(d.max()) if d.size else None
            m = ttc[sel][np.isfinite(ttc[sel])]
            out[f"{prefix}min_ttc_s{suffix}"] = float(m.min()) if m.size else None
    return out


def load_run_series(out_dir: str | Path, record: Mapping[str, Any],
                    keys: Iterable[str] | None = None) -> dict[str, np.ndarray]:
    """The ``.npz`` series of one run record (empty dict if it stored none); ``keys``: only
    those series.

    A damaged file raises `DamagedRunError`
    naming it (a ValueError: the command line prints it as one line).
    """
    return read_series(out_dir, record, keys)


def ok_records(records: Iterable[Mapping[str, Any]], scenario: str) -> list[Mapping[str, Any]]:
    return [r for r in records if r.get("scenario") == scenario and r.get("status") == "ok"]




_AGGREGATED = ("t", "period", "requests", "admitted", "on_main", "e")
"""The series `aggregate_series` reads of each run."""


def aggregate_series(out_dir: str | Path, records: Sequence[Mapping[str, Any]],
                     scenario: str) -> dict[str, np.ndarray] | None:
    """Means over the runs of ``scenario`` per control tick (runs cut to the shortest).

    ``requests``/``admitted``/``on_main`` (ticks x classes) are means; ``e_mean``/``e_std``
    are NaN-aware mean and standard deviation over runs (NaN where no run had a value).
    Streams run by run, so the paper's 1000 runs need no more memory than one.
    """
    runs = ok_records(records, scenario)
    if not runs:
        return None
    acc: dict[str, np.ndarray] = {}
    n_t = None
    period = 1.0
    for r in runs:
        s = load_run_series(out_dir, r, _AGGREGATED)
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




def mean_of(runs: Sequence[Mapping[str, Any]], key: str) -> float | None:
    vals = [r["scalars"].get(key) for r in runs]
    vals = [float(v) for v in vals if v is not None and math.isfinite(float(v))]
    return float(np.mean(vals)) if vals else None


def sum_of(runs: Sequence[Mapping[str, Any]], key: str) -> int:
    return int(sum(int(r["scalars"].get(key) or 0) for r in runs))


def pooled_classes(runs: Sequence[Mapping[str, Any]]) -> tuple[list[str], np.ndarray, np.ndarray]:
    names = [n for n in class_names(10) if f"requested_{n}" in runs[0]["scalars"]]
    req = np.array([sum_of(runs, f"requested_{n}") for n in names], float)
    adm = np.array([sum_of(runs, f"admitted_{n}") for n in names], float)
    return names, req, adm




def crash_summary(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Crashes summed over runs (every collision highway-env reports), and where they were."""
    return {
        "crashes": sum_of(runs, "crashes"),
        "crashes_on_main": sum_of(runs, "crashes_on_main"),
        "crashes_per_run": sum_of(runs, "crashes") / len(runs),
        "crashed_vehicles_by_route": {route: sum_of(runs, f"crashed_vehicles_{route}")
                                      for route in ("main", "alt", "approach")},
    }


def std_of(runs: Sequence[Mapping[str, Any]], key: str) -> float | None:
    vals = [r["scalars"].get(key) for r in runs]
    vals = [float(v) for v in vals if v is not None]
    return float(np.std(vals, ddof=1)) if len(vals) > 1 else None
