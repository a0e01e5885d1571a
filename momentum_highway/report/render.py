"""``report.md``: our numbers beside the paper's claims, with a plain verdict for each.

Why a generated report: it is rebuilt from the result folders alone (``build_report``), without
re-simulating, so the verdicts always describe the results on disk. The claims and their tests
live in ``claims``; this module lays them out with the tables and figures.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from momentum_highway import catalogue
from momentum_highway.metrics import THRESHOLD_TOLERANCE
from momentum_highway.report.claims import DISAGREES, PARTLY, VERDICTS, evaluate_claims
from momentum_highway.report.format import fci, fnum, fpct
from momentum_highway.report.validation import report_section
from momentum_highway.resultio import atomic_write
from momentum_highway.statistics import paired_difference
from momentum_highway.units import to_kmh

__all__ = ["build_report"]

_TOLERANCE_TEXT = (f"{THRESHOLD_TOLERANCE * 1e3:g} mm/s ({to_kmh(THRESHOLD_TOLERANCE):g} km/h, "
                   "`metrics.THRESHOLD_TOLERANCE`)")
"""The one tolerance of every comparison with a dv threshold, as the report states it."""


def _load(path: Path) -> dict[str, Any] | None:
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (FileNotFoundError, json.JSONDecodeError):
        return None


# --------------------------------------------------------------------------------------------
# Markdown
# --------------------------------------------------------------------------------------------


def _figs(base: Path, sub: str, summary: Mapping[str, Any] | None, names: Sequence[str] = ()
          ) -> list[str]:
    files = list(names) or list((summary or {}).get("figures", []))
    lines = []
    for f in files:
        if (base / sub / f).exists():
            lines.append(f"![{sub}/{f}]({sub}/{f})")
    return lines


def _by_route(entry: Mapping[str, Any]) -> str:
    by = entry.get("crashed_vehicles_by_route") or {}
    return " / ".join(str(by.get(k, "n/a")) for k in ("main", "alt", "approach"))


def _access_table(acc: Mapping[str, Any]) -> list[str]:
    rows = [f"| scenario | runs | demand [veh/min] | {_col('admitted_flow_veh_per_min')} | mean error "
            "[veh/min] | admitted/requested I / II / III | composition I / II / III | "
            "entry queue max | crashes (on main) | crashed vehicles main / alt / approach |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for n, e in acc.get("scenarios", {}).items():
        if not e.get("runs"):
            rows.append(f"| {n} | 0 | | | | | | | | |")
            continue
        share = " / ".join(fpct(v) for v in e["admitted_share"].values())
        comp = " / ".join(fpct(v) for v in e["composition"].values())
        rows.append(f"| {n} | {e['runs']} | {fnum(e['demand_veh_per_min'], '.1f')} | "
                    f"{fnum(e['admitted_flow_veh_per_min'])} | {fnum(e['mean_error_veh_per_min'])}"
                    f" | {share} | {comp} | {e['entry_queue_max']} | {e['crashes']} "
                    f"({e['crashes_on_main']}) | {_by_route(e)} |")
    return rows


def _combined_table(comb: Mapping[str, Any]) -> list[str]:
    rows = [f"| scenario | control | runs | {_col('admitted_flow_veh_per_min')} | composition "
            f"I / II / III | {_col('risk_self')} (95 % CI) | {_col('risk_other')} (95 % CI) | "
            f"{_col('travel_time_s')} | vehicles on road | crashes (on main) | crashed vehicles "
            "main / alt / approach | entry queue max |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for n, e in comb.get("scenarios", {}).items():
        mode = "+".join([x for x, on in (("access", e.get("access_control")),
                                         ("speed", e.get("speed_control"))) if on]) or "none"
        if e.get("reduced_demand"):
            mode += ", demand = r"
        if not e.get("runs"):
            rows.append(f"| {n} | {mode} | 0 | | | | | | | | | |")
            continue
        comp = " / ".join(fpct(v) for v in e["composition"].values())
        rows.append(
            f"| {n} | {mode} | {e['runs']} | {fnum(e['admitted_flow_veh_per_min'], '.1f')} | "
            f"{comp} | {fnum(e['risk_self'], '.3f')}{fci(e.get('risk_self_ci95'))} | "
            f"{fnum(e['risk_other'], '.3f')}{fci(e.get('risk_other_ci95'))} | "
            f"{fnum(e['travel_time_s'], '.1f')} | {fnum(e['mean_vehicles_on_road'], '.1f')} | "
            f"{e['crashes']} ({e['crashes_on_main']}) | {_by_route(e)} | "
            f"{e['entry_queue_max']} |")
    return rows


def _stat(entry: Mapping[str, Any] | None, fmt: str = ".3g") -> str:
    if not entry or entry.get("mean") is None:
        return "n/a"
    return f"{fnum(entry['mean'], fmt)}{fci(entry.get('ci95'), fmt)}"


_SAFETY_COLUMNS = ("conflicts_per_veh_h", "drac_conflicts_per_veh_h", "tet_s_per_veh_h",
                   "tit_s2_per_veh_h", "max_drac", "min_ttc_s")
"""The safety measures of the report's tables, all vehicles and per class (catalogue keys)."""
_SAFETY_CLASS_COLUMNS = ("conflicts_per_veh_h", "tet_s_per_veh_h", "max_drac",
                         "inj_self_s_per_veh_h", "inj_other_s_per_veh_h",
                         "inj_received_s_per_veh_h")


def _col(key: str) -> str:
    """A table column's heading: the catalogue's label and unit."""
    return catalogue.axis_label(key, symbol=False)


def _safety_tables(comb: Mapping[str, Any]) -> list[str]:
    """The surrogate safety measures of the combined study, per scenario and per class."""
    scen = {n: e for n, e in comb.get("scenarios", {}).items() if e.get("safety")}
    if not scen:
        return []
    rows = ["| scenario | veh-h per run | " + " | ".join(_col(k) for k in _SAFETY_COLUMNS)
            + f" | network {_col('conflicts_per_veh_h')} |",
            "|---|---|---|---|---|---|---|---|---|"]
    for n, e in scen.items():
        s = e["safety"]
        rows.append(f"| {n} | {fnum(s.get('vehicle_hours_per_run'), '.2f')} | "
                    + " | ".join(_stat(s[k]) for k in _SAFETY_COLUMNS)
                    + f" | {_stat(s['net']['conflicts_per_veh_h'])} |")
    classes = list(next(iter(scen.values()))["safety"]["per_class"])
    rows += ["", "Per class (the follower's; received: the leader's), injury-weighted exposure "
             "in s of P(MAIS3+) per vehicle-hour, max DRAC in m/s²:", "",
             "| scenario | class | " + " | ".join(_col(k) for k in _SAFETY_CLASS_COLUMNS)
             + " |", "|---|---|" + "---|" * len(_SAFETY_CLASS_COLUMNS)]
    for n, e in scen.items():
        for c in classes:
            s = e["safety"]["per_class"][c]
            rows.append(f"| {n} | {c} | "
                        + " | ".join(_stat(s[k]) for k in _SAFETY_CLASS_COLUMNS) + " |")
    return rows


def _overtake_table(ov: Mapping[str, Any]) -> list[str]:
    rows = ["| leader / follower | v* of the formula [km/h] | speed alongside [km/h] | "
            "max dv self [km/h] | max dv other [km/h] | dv self over / at cap [s] | "
            "dv other over / at cap [s] | min TTC follower / leader [s] | overtaken | crashed |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for key, s in ov.get("scenes", {}).items():
        rows.append(f"| {key} | {fnum(s.get('expected_reference_kmh'), '.1f')} | "
                    f"{fnum(s.get('speed_alongside_kmh'), '.1f')} | "
                    f"{fnum(s.get('max_dv_self_kmh'), '.1f')} | "
                    f"{fnum(s.get('max_dv_other_kmh'), '.1f')} | "
                    f"{fnum(s.get('time_dv_self_over_s'), '.1f')} / "
                    f"{fnum(s.get('time_dv_self_at_cap_s'), '.1f')} | "
                    f"{fnum(s.get('time_dv_other_over_s'), '.1f')} / "
                    f"{fnum(s.get('time_dv_other_at_cap_s'), '.1f')} | "
                    f"{fnum(s.get('min_ttc_follower_s'), '.1f')} / "
                    f"{fnum(s.get('min_ttc_leader_s'), '.1f')} | {s.get('overtaken')} | "
                    f"{s.get('crashed')} |")
    return rows


ENGINE_COMPARISON_KEYS: tuple[str, ...] = (
    "admitted_share_I", "admitted_share_II", "admitted_share_III",
    "composition_I", "composition_II", "composition_III",
    "admitted_flow_veh_per_min", "mean_error_veh_per_min",
)
"""Per-run numbers of the access study compared between the highway and the gate engine."""


def _ok_runs(folder: Path) -> dict[tuple[str, int], dict[str, str]]:
    """(scenario, run) -> row of the successful runs in a study folder's ``runs.csv``.

    Why ``runs.csv``: it is the folder's published per-run table, written with its summary
    from the same runs, so the report reads results the way a user's own analysis would and
    needs nothing of the experiments layer.
    """
    try:
        with open(folder / "runs.csv", encoding="utf-8", newline="") as fh:
            rows = list(csv.DictReader(fh))
    except FileNotFoundError:
        return {}
    return {(row["scenario"], int(row["run"])): row for row in rows
            if row.get("status") == "ok" and row.get("run", "").isdigit()}


def _number(text: str | None) -> float | None:
    try:
        return float(text) if text not in (None, "") else None
    except ValueError:
        return None


def engine_comparison(traffic_dir: Path, gate_dir: Path) -> dict[str, dict[str, Any]] | None:
    """Paired differences traffic engine - gate engine of the access study's per-run numbers.

    From the ``runs.csv`` of both folders; runs are paired by index where both carry the same
    seed. Each entry is [`momentum_highway.statistics.paired_difference`][momentum_highway.statistics.paired_difference] with the gate
    engine as ``a`` (the baseline) and the traffic engine as ``b``.
    """
    traffic, gate = _ok_runs(Path(traffic_dir)), _ok_runs(Path(gate_dir))
    if not traffic or not gate:
        return None
    out: dict[str, dict[str, Any]] = {}
    for name in sorted({s for s, _ in traffic} & {s for s, _ in gate}):
        t = {r: row for (s, r), row in traffic.items() if s == name}
        g = {r: row for (s, r), row in gate.items() if s == name}
        same_seed = {r for r in set(t) & set(g) if t[r]["seed"] == g[r]["seed"]}
        out[name] = {key: paired_difference({r: _number(row.get(key)) for r, row in g.items()},
                                            {r: _number(row.get(key)) for r, row in t.items()},
                                            same_seed)
                     for key in ENGINE_COMPARISON_KEYS}
    return out


def _engine_table(cmp: Mapping[str, Mapping[str, Any]], engine: str = "highway") -> list[str]:
    rows = [f"| scenario | number | {engine} (runs) | gate (runs) | paired difference "
            "[95 % CI] (pairs) | within noise |", "|---|---|---|---|---|---|"]
    for name, entry in cmp.items():
        for key, d in entry.items():
            share = key.startswith(("admitted_share", "composition"))
            val = fpct if share else fnum
            diff = (f"{fnum(100 * d['difference'], '+.1f')} pt" if share and d["difference"]
                    is not None else fnum(d["difference"], "+.2f"))
            ci = d["difference_ci95"]
            ci_text = "" if ci is None else (
                f" [{fnum(100 * ci[0], '+.1f')}, {fnum(100 * ci[1], '+.1f')}]" if share
                else fci(ci, "+.2f"))
            noise = {True: "yes", False: "**no**", None: "n/a"}[d["within_noise"]]
            if ci is not None and ci[0] == ci[1] == 0.0:
                noise = "identical"  # same decisions run by run (common random numbers)
            # b is the traffic engine, a the gate engine (engine_comparison).
            rows.append(f"| {name} | {key} | {val(d['mean_b'])} ({d['runs_b']}) | "
                        f"{val(d['mean_a'])} ({d['runs_a']}) | {diff}{ci_text} ({d['pairs']}) "
                        f"| {noise} |")
    return rows


_ENGINE_WORDS = {
    "highway": "**highway-env** engine (IDM/MOBIL vehicles)",
    "batch": "**batch** engine (highway-env's IDM/MOBIL model, runs stepped together as "
             "arrays; `validate-engines` compares it with the highway-env engine)",
    "sumo": "**SUMO** engine (SUMO's IDM with highway-env's parameters)",
    "sumo-krauss": "**SUMO** engine (SUMO's default Krauss car following, as the paper)",
}
"""How the report names the engine its numbers come from."""


def build_report(out_dir: str | os.PathLike) -> Path:
    """Write ``out_dir/report.md`` from the result folders found under ``out_dir``.

    Reads ``access/``, ``combined/``, ``overtake/`` and ``curves/`` ``summary.json`` (any may be
    missing: its claims are then "not tested") and ``reproduce.json`` (sizes and wall times).
    Figures are embedded by relative path, so the folder can be moved or published as is.

    Parameters
    ----------
    out_dir : str or os.PathLike
        The folder of a reproduction (``momentum-highway reproduce --out``).

    Returns
    -------
    pathlib.Path
        ``out_dir/report.md``.
    """
    base = Path(out_dir)
    acc = _load(base / "access" / "summary.json")
    comb = _load(base / "combined" / "summary.json")
    ov = _load(base / "overtake" / "summary.json")
    curves = _load(base / "curves" / "summary.json")
    meta = _load(base / "reproduce.json") or {}
    claims = evaluate_claims(acc, comb)
    engine = (comb or acc or {}).get("engine") or meta.get("engine") or "highway"

    lines = ["# Reproduction report: momentum-based access and speed control",
             "",
             "Paper: Wieberneit, Crisostomi, Griggs, Shorten, *Momentum-Based Access and Speed "
             "Control for Improved Safety in Heterogeneous Road Networks* (arXiv 2509.12944). "
             "The paper simulates with SUMO; these numbers come from the "
             f"{_ENGINE_WORDS.get(engine, f'**{engine}** engine')} of `momentum-highway`, so "
             "agreement is expected in shape, not to the decimal.",
             ""]
    if meta:
        lines += [f"Size: **{meta.get('size', '?')}**, root seed {meta.get('seed', '?')}, "
                  f"{meta.get('jobs', '?')} worker process(es), total wall time "
                  f"{fnum(meta.get('wall_time_s'), '.0f')} s.", ""]
        sizes = meta.get("sizes", {})
        for study in ("access", "combined"):
            s = sizes.get(study)
            if s:
                lines.append(f"- {study}: scenarios {','.join(s['scenarios'])}, {s['runs']} "
                             f"runs x {fnum(s['duration'], '.0f')} s each")
        lines.append("")

    counts = {v: sum(c.verdict == v for c in claims) for v in VERDICTS}
    lines += ["## Verdicts at a glance", "",
              ", ".join(f"{n} {v}" for v, n in counts.items()), "",
              "| # | claim (paper) | verdict |", "|---|---|---|"]
    for i, c in enumerate(claims, 1):
        lines.append(f"| {i} | {c.paper} | **{c.verdict}** |")
    lines.append("")

    differ = [(i, c) for i, c in enumerate(claims, 1) if c.verdict in (PARTLY, DISAGREES)]
    if differ:
        lines += ["## Where we differ from the paper", ""]
        for i, c in differ:
            lines.append(f"- **{i}** ({c.verdict}): {c.ours}")
        lines.append("")

    lines += ["## Claims in detail", ""]
    section = None
    for i, c in enumerate(claims, 1):
        if c.section != section:
            section = c.section
            lines += [f"### {section}", ""]
        lines += [f"**{i}. {c.paper}**", "",
                  f"- ours: {c.ours}",
                  f"- test: {c.test}",
                  f"- verdict: **{c.verdict}**", ""]

    if acc:
        lines += ["## Access study: numbers", "",
                  "Flows, errors and shares after the "
                  f"{fnum(next(iter(acc['scenarios'].values())).get('warmup_s'), '.0f')} s "
                  "warm-up; admitted/requested and composition pool the counts of all runs; "
                  "demand is measured at the gate. Crashes: every collision highway-env "
                  "reports (summed over runs).", ""]
        lines += _access_table(acc) + [""]
        lines += _figs(base, "access", acc) + [""]
    gate = _load(base / "access_gate" / "summary.json")
    if gate:
        lines += ["## Access study: traffic engine beside the gate-level engine", "",
                  "The gate-level engine (`--engine gate`) runs the same gate process, demand "
                  "and coins (common random numbers) without traffic: each request reaches the "
                  "gate after its free-flow time on the approach. Its numbers are what the "
                  "controller alone gives; a difference to the highway engine is what traffic "
                  "adds (queueing at the entry, vehicles reaching the gate bunched or in another "
                  "order). Differences are paired run by run over the runs both engines ran "
                  "with the same seed.", ""]
        lines += _access_table(gate) + [""]
        cmp = engine_comparison(base / "access", base / "access_gate") if acc else None
        if cmp:
            lines += _engine_table(cmp, engine) + [""]
    if comb:
        lines += ["## Combined study: numbers", "",
                  "Risk: mean over vehicles that drove on the restricted road of the time "
                  "integral of max(0, dv - threshold) (m/s·s), a step counting only when dv "
                  f"exceeds its threshold by more than {_TOLERANCE_TEXT}, averaged over runs, "
                  "95 % t "
                  "interval over runs (none with one run). Travel time: vehicles that completed "
                  "the restricted road without crashing.", ""]
        lines += _combined_table(comb) + [""]
        safety = _safety_tables(comb)
        if safety:
            lines += ["### Surrogate safety measures and injury-weighted exposure", "",
                      "The field's measures (`momentum_highway.safety`: FHWA SSAM, SUMO's SSM "
                      "device, Minderhoud & Bovy 2001), on the protected road, between each "
                      "vehicle and the one ahead of it on its lane (and on its target lane "
                      "while changing lanes): conflicts (TTC < 3 s; DRAC > 3 m/s²) and TET/TIT "
                      "per vehicle-hour driven there, the largest DRAC and the smallest TTC "
                      "of a run, and the time integral of P(MAIS3+) of the NHTSA curves at "
                      "the speed change a collision with the vehicle ahead would cause, per "
                      "vehicle-hour. Mean over runs, 95 % t interval; n/a: undefined "
                      "(min TTC: nobody ever closed on a vehicle ahead).", ""]
            lines += safety + [""]
            finding = (comb.get("safety_finding") or {}).get("text")
            if finding:
                lines += [f"**Finding.** {finding}", ""]
        lines += _figs(base, "combined", comb) + [""]
    engines = _load(base / "engines" / "validation.json")
    if engines:
        lines += ["## The combined study in every engine and speed actuation"
                  if engines.get("actuations") else "## The combined study in every engine", ""]
        lines += report_section(engines, "engines/validation.md")
    actuations = _load(base / "actuations" / "validation.json")
    if actuations:
        lines += ["## The combined study under every speed actuation, at its full size", ""]
        lines += report_section(actuations, "actuations/validation.md")
    rob = _load(base / "robustness" / "summary.json")
    if rob:
        rob_engine = str(rob.get("engine", "highway"))
        lines += ["## Robustness: where the paper stops", "",
                  f"Each option swept on {rob.get('study')} scenario {rob.get('base_scenario')} "
                  f"({rob.get('runs_per_point')} runs per point on the "
                  f"{_ENGINE_WORDS.get(rob_engine, f'**{rob_engine}** engine')}, "
                  "every point with the base "
                  "scenario's seeds, so the sweep is paired); everything else at the paper's "
                  "values.", ""]
        for option, text in rob.get("findings", {}).items():
            lines.append(f"- **{option}**: {text}")
        lines.append("")
        lines += _figs(base, "robustness", rob) + [""]
    if ov:
        lines += ["## Overtake case study (Sec. III-C)", "",
                  "Over: dv above its threshold by more than "
                  f"{_TOLERANCE_TEXT}; at cap: within it (a follower held at v* sits at "
                  "its cap, not over it). "
                  "Min TTC: to the vehicle ahead on the same (or target) lane; n/a: it never "
                  "closed on one (the follower overtakes from the other lane, and the leader "
                  "has a vehicle ahead only once the follower cuts in ahead of it).", ""]
        lines += _overtake_table(ov) + [""]
        lines += _figs(base, "overtake", ov) + [""]
    if curves:
        lines += ["## Injury curves (Figs. 1-2)", "",
                  f"1 % MAIS3+ thresholds from the NHTSA curves: frontal "
                  f"{fnum(curves.get('mais3_1pct_frontal_kmh'))} km/h (the paper states "
                  f"{fnum(curves.get('paper_dv_self_max_kmh'))} km/h), rear-end "
                  f"{fnum(curves.get('mais3_1pct_rear_kmh'))} km/h (paper "
                  f"{fnum(curves.get('paper_dv_other_max_kmh'))} km/h). The studies use the "
                  "paper's stated values.", ""]
        lines += _figs(base, "curves", curves, ["injury_frontal.png", "injury_rear.png"]) + [""]

    lines += ["## Caveats", "",
              "- Engine: highway-env's IDM/MOBIL model (the highway and batch engines), not "
              "SUMO's Krauss model; lane changes, gaps and braking differ, and so does how "
              "often fast vehicles close on slow ones (the SUMO engines, when installed, run "
              "the combined study beside it: section 'The combined study in every engine').",
              "- The approach has two lanes (one IDM lane at 50 km/h carries only ~21 veh/min, "
              "less than the demand); the entry queue is reported, never capped silently.",
              "- Combined-study class boundaries are 1.5e4 / 3e5 kg m/s (the authors' code), "
              "not the 1e4 / 3.3e5 of Sec. II (a 300 kg motorcycle at 130 km/h would be "
              "class II).",
              "- Crashes are every collision the engine reports (highway-env's, or the batch "
              "engine's overlapping bodies); the paper reports none. "
              "A crashed vehicle is cleared after a few seconds; its risk counts, its travel "
              "time does not. The tables split crashed vehicles by their route: those on "
              "'alt' are refused vehicles, outside the protected road.",
              "- Small sizes (quick) give wide intervals: read the verdicts of close "
              "comparisons with the CIs beside them.", ""]
    path = base / "report.md"
    data = "\n".join(lines).encode("utf-8")
    atomic_write(path, lambda fh: fh.write(data))  # a reader never sees half a report
    return path
