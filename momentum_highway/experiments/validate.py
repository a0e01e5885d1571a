"""``momentum-highway validate-engines``: engines side by side on the same presets and seeds.

Each engine runs the study into ``OUT/<engine>/`` (a normal, resumable study folder); run r
of a scenario has the same seed in every engine, so the gate process gives it the same
arrivals and the same coin per vehicle (common random numbers). Every number is then compared
with the first engine's (the reference) run by run: the paired difference and its 95 % t
interval (:func:`~momentum_highway.experiments.compare.paired_difference`). A difference
whose interval holds 0 is within the Monte Carlo noise; one that does not is a real
difference between the engines' models, and the README says where each comes from.

Besides the noise test, the agreement criteria of the engine issue are checked and written
out: for the access study, admitted shares within noise; for the combined study, risk_self
and risk_other within a factor of 1.5, travel times within 5 %, and the same order of the
scenarios by risk.

**The matrix** (``actuations``): every engine runs the study once per speed actuation
(``momentum_highway.actuation``) into ``OUT/<engine>/<actuation>/``; a variant is labelled
``engine:actuation`` and is compared with the reference engine under the same actuation (the
engines' gap with the actuation held fixed) and with its own engine under the first actuation
(what the actuation does within one engine). A gap that one actuation shows and another
removes is a gap of actuation, demonstrated by the switch.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway._validation import split_list
from momentum_highway.actuation import SPEED_ACTUATIONS
from momentum_highway.engines import check_engine, get_engine
from momentum_highway.experiments.compare import paired_difference
from momentum_highway.experiments.gate_study import parse_scenarios
from momentum_highway.experiments.runner import load_records, write_json_atomic
from momentum_highway.experiments.summaries import mean_ci95, ok_records
from momentum_highway.physics import class_names
from momentum_highway.scenarios import GATE_STUDIES, resolve_gate_setup

__all__ = ["COMBINED_CLAIMS", "METRICS", "combined_claims", "parse_actuations", "parse_engines",
           "PAPER_SETTING", "claims_overview", "render_markdown", "report_section",
           "run_validate_engines", "validation_table", "variant_label"]

#: (scalar key, label, unit) of the numbers only an engine with traffic has; the gate numbers
#: (admitted flow, shares and composition per class) are added per study by metrics_for.
_TRAFFIC = [
    ("travel_time_s", "travel time on main", "s"),
    ("mean_speed_kmh", "space-mean speed on main", "km/h"),
    ("lane_changes_per_vehicle", "lane changes per vehicle on main", ""),
    ("risk_self", "risk to self", "m/s·s"),
    ("risk_other", "risk to others", "m/s·s"),
    ("crashes", "collisions (vehicles)", ""),
]


def _class_metrics(n_classes: int) -> list[tuple[str, str, str]]:
    names = class_names(n_classes)
    return ([(f"admitted_share_{n}", f"admitted share, class {n}", "") for n in names]
            + [(f"composition_{n}", f"composition, class {n}", "") for n in names])


def metrics_for(study: str) -> list[tuple[str, str, str]]:
    """The compared metrics of a study: gate numbers first, then traffic numbers."""
    first = next(iter(GATE_STUDIES[study]))
    n = len(resolve_gate_setup(study, first).access.class_boundaries) + 1
    gate = [("admitted_flow_veh_per_min", "admitted flow", "veh/min"), *_class_metrics(n)]
    return gate + _TRAFFIC


METRICS = {study: metrics_for(study) for study in GATE_STUDIES}
_TRAFFIC_KEYS = {k for k, _, _ in _TRAFFIC}


def parse_engines(value: str | Sequence[str], minimum: int = 2) -> list[str]:
    """``"highway,batch"`` -> checked engine names (at least ``minimum``, none twice)."""
    text = value if isinstance(value, str) else ",".join(map(str, value))
    names = split_list("--engines", text)
    for n in names:
        check_engine(n)
    if len(names) < minimum:
        need = "at least two engines" if minimum == 2 else f"at least {minimum} engine"
        raise ValueError(f"--engines needs {need}, comma separated (got {value!r})")
    return names


def parse_actuations(value: str | Sequence[str] | None) -> list[str] | None:
    """``"target,cap,hold"`` -> checked speed actuations (None: the study's own setting)."""
    if value is None:
        return None
    text = value if isinstance(value, str) else ",".join(map(str, value))
    names = split_list("--actuations", text)
    bad = [n for n in names if n not in SPEED_ACTUATIONS]
    if bad:
        raise ValueError(f"--actuations: unknown actuation(s) {', '.join(bad)}; allowed: "
                         f"{', '.join(SPEED_ACTUATIONS)}")
    return names


def variant_label(engine: str, actuation: str | None) -> str:
    """``batch`` (the study's own actuation) or ``batch:cap``."""
    return engine if actuation is None else f"{engine}:{actuation}"


def _with_derived(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Records with the numbers derived from their scalars (the space-mean speed on main)."""
    lengths: dict[tuple, float] = {}
    out = []
    for rec in records:
        rec = dict(rec)
        scalars = dict(rec.get("scalars") or {})
        cfg = rec.get("config") or {}
        key = (cfg.get("study"), cfg.get("scenario"), repr(sorted((cfg.get("overrides") or {}).items())))
        if key not in lengths and cfg.get("study"):
            setup = resolve_gate_setup(cfg["study"], cfg["scenario"], cfg.get("overrides"))
            lengths[key] = setup.network.main_length
        tt = scalars.get("travel_time_s")
        # Space-mean speed: main's length over the mean travel time (total distance / time).
        scalars["mean_speed_kmh"] = (3.6 * lengths[key] / tt
                                     if tt and key in lengths and math.isfinite(tt) else None)
        rec["scalars"] = scalars
        out.append(rec)
    return out


def _by_run(records, scenario, key) -> dict[int, float | None]:
    return {int(r["run"]): r["scalars"].get(key) for r in ok_records(records, scenario)}


def _seeds(records, scenario) -> dict[int, int]:
    return {int(r["run"]): int(r["seed"]) for r in ok_records(records, scenario)}


def validation_table(study: str, engines: Sequence[str],
                     records: Mapping[str, Sequence[Mapping[str, Any]]],
                     scenarios: Sequence[str], *, engine_of: Mapping[str, str] | None = None,
                     reference_of: Mapping[str, str] | None = None,
                     baseline_of: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Per scenario and metric: each variant's mean and 95 % CI, and its paired difference
    to its reference (``vs_reference``: difference, interval, ratio, noise verdict).

    ``engines``: the variants' labels (engine names, or ``engine:actuation``); ``engine_of``:
    label -> engine (default: the label itself); ``reference_of``: label -> the label it is
    compared with (default: every other label with the first); ``baseline_of``: label ->
    a second label to compare with (``vs_baseline``: its engine under the first actuation).
    """
    engine_of = dict(engine_of or {e: e for e in engines})
    reference_of = dict(reference_of or {e: engines[0] for e in engines[1:]})
    recs = {e: _with_derived(records[e]) for e in engines}
    traffic = {e: bool(get_engine(engine_of[e]).traffic) for e in engines}

    def paired(e: str, other: str, name: str, key: str) -> dict[str, Any] | None:
        if key in _TRAFFIC_KEYS and not (traffic[e] and traffic[other]):
            return None
        seeds, other_seeds = _seeds(recs[e], name), _seeds(recs[other], name)
        pairs = {r for r in set(seeds) & set(other_seeds) if seeds[r] == other_seeds[r]}
        diff = paired_difference(_by_run(recs[e], name, key), _by_run(recs[other], name, key),
                                 pairs)
        a, b = diff["mean_a"], diff["mean_b"]
        diff["ratio"] = a / b if a is not None and b not in (None, 0.0) else None
        return diff

    table: dict[str, Any] = {}
    for name in scenarios:
        rows = {}
        for key, label, unit in METRICS[study]:
            row: dict[str, Any] = {"label": label, "unit": unit, "engines": {},
                                   "vs_reference": {}, "vs_baseline": {}}
            for e in engines:
                vals = _by_run(recs[e], name, key)
                if key in _TRAFFIC_KEYS and not traffic[e]:
                    vals = {}
                mean, ci = mean_ci95(list(vals.values()))
                row["engines"][e] = {"mean": mean, "ci95": ci, "runs": len(vals)}
            for e, other in reference_of.items():
                row["vs_reference"][e] = paired(e, other, name, key)
            for e, other in (baseline_of or {}).items():
                row["vs_baseline"][e] = paired(e, other, name, key)
            rows[key] = row
        table[name] = rows
    return table


def _criteria(study: str, engines: Sequence[str], table: Mapping[str, Any],
              scenarios: Sequence[str], *, engine_of: Mapping[str, str] | None = None,
              reference_of: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The agreement criteria of the engine issue, per compared variant and its reference."""
    out: dict[str, Any] = {}
    engine_of = dict(engine_of or {e: e for e in engines})
    reference_of = dict(reference_of or {e: engines[0] for e in engines[1:]})
    for e, ref in reference_of.items():
        checks: list[dict[str, Any]] = []
        for name in scenarios:
            rows = table[name]
            if study == "access":
                for key, row in rows.items():
                    if key.startswith("admitted_share_") and row["vs_reference"].get(e):
                        d = row["vs_reference"][e]
                        checks.append({"scenario": name, "check": f"{key} within noise",
                                       "passed": d["within_noise"] is not False,
                                       "value": d["difference"], "ci95": d["difference_ci95"]})
            tt = rows["travel_time_s"]["vs_reference"].get(e)
            if tt and tt["ratio"] is not None:
                checks.append({"scenario": name, "check": "travel time within 5 %",
                               "passed": abs(tt["ratio"] - 1.0) <= 0.05, "value": tt["ratio"]})
            if study == "combined":
                for key in ("risk_self", "risk_other"):
                    d = rows[key]["vs_reference"].get(e)
                    if not d:
                        continue
                    ratio = d["ratio"]
                    ok = ratio is not None and 1 / 1.5 <= ratio <= 1.5
                    # A ratio of two numbers that are both ~0 says nothing: then the paired
                    # difference decides.
                    tiny = max(abs(d["mean_a"] or 0.0), abs(d["mean_b"] or 0.0)) < 0.05
                    checks.append({"scenario": name, "check": f"{key} within a factor 1.5",
                                   "passed": bool(ok or (tiny and d["within_noise"] is not False)),
                                   "value": ratio, "note": "both < 0.05 m/s·s" if tiny else None})
        both_traffic = get_engine(engine_of[e]).traffic and get_engine(engine_of[ref]).traffic
        if study == "combined" and len(scenarios) > 1 and both_traffic:
            for key in ("risk_self", "risk_other"):
                order = {eng: sorted(scenarios, key=lambda n, eng=eng: (
                    table[n][key]["engines"][eng]["mean"] or 0.0)) for eng in (ref, e)}
                same = order[ref] == order[e]
                checks.append({"scenario": "all", "check": f"same order of scenarios by {key}",
                               "passed": same, "value": {ref: "<".join(order[ref]),
                                                         e: "<".join(order[e])},
                               "note": None if same else _order_note(table, key, ref, e,
                                                                    order[e])})
        out[e] = {"reference": ref, "checks": checks,
                  "passed": sum(c["passed"] for c in checks), "total": len(checks)}
    return out


#: The combined study's qualitative claims (paper Sec. IV-C): (name, lower, higher) of risk.
#: "D is lowest" is checked against every other scenario.
COMBINED_CLAIMS: tuple[tuple[str, str, str], ...] = (
    ("access control alone cuts risk (C < A)", "C", "A"),
    ("speed control alone cuts risk (B < A)", "B", "A"),
    ("speed control cuts it more than access control (B < C)", "B", "C"),
    ("both controls beat access control alone (D < C)", "D", "C"),
    ("C beats E (access control beats cutting the demand)", "C", "E"),
    ("D beats F", "D", "F"),
)


def _compare(lo: Mapping[str, Any], hi: Mapping[str, Any]) -> str:
    """'holds' if lo's mean is below hi's with disjoint 95 % intervals, 'tie' if below with
    overlapping ones (the runs cannot tell them apart), 'fails' otherwise."""
    if lo["mean"] is None or hi["mean"] is None:
        return "n/a"
    if lo["mean"] >= hi["mean"]:
        overlap = lo["ci95"] and hi["ci95"] and lo["ci95"][0] <= hi["ci95"][1]
        return "tie (reversed)" if overlap else "fails"
    if lo["ci95"] and hi["ci95"] and lo["ci95"][1] >= hi["ci95"][0]:
        return "tie"
    return "holds"


def combined_claims(engines: Sequence[str], table: Mapping[str, Any],
                    engine_of: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Per variant with traffic and per risk, the verdict on each qualitative claim."""
    out: dict[str, Any] = {}
    engine_of = dict(engine_of or {e: e for e in engines})
    for e in engines:
        if not get_engine(engine_of[e]).traffic:
            continue
        per_key = {}
        for key in ("risk_self", "risk_other"):
            cell = {n: table[n][key]["engines"][e] for n in table}
            verdicts = {}
            for text, lo, hi in COMBINED_CLAIMS:
                if lo in cell and hi in cell:
                    verdicts[text] = _compare(cell[lo], cell[hi])
            if "D" in cell and len(cell) > 1:
                others = [_compare(cell["D"], cell[n]) for n in cell if n != "D"]
                verdicts["D is lowest"] = ("holds" if all(v == "holds" for v in others) else
                                           "fails" if "fails" in others else "tie")
            per_key[key] = verdicts
        out[e] = per_key
    return out


def _order_note(table, key, ref, e, order) -> str:
    """Which neighbours in the order swap, and whether the reference can tell them apart."""
    swaps = []
    for lo, hi in zip(order, order[1:], strict=False):
        a, b = table[lo][key]["engines"][ref], table[hi][key]["engines"][ref]
        if (a["mean"] or 0.0) > (b["mean"] or 0.0):
            overlap = (a["ci95"] and b["ci95"] and a["ci95"][0] <= b["ci95"][1])
            swaps.append(f"{lo}/{hi}" + (" (their intervals overlap in the reference)"
                                         if overlap else ""))
    return "swapped: " + ", ".join(swaps) if swaps else "orders differ"


def _fmt(x: float | None, digits: int = 3) -> str:
    if x is None:
        return "–"
    return f"{x:.{digits}g}" if abs(x) < 1e4 else f"{x:.3e}"


def _fmt_ci(mean, ci) -> str:
    if mean is None:
        return "–"
    return _fmt(mean) + (f" [{_fmt(ci[0])}, {_fmt(ci[1])}]" if ci else "")


#: The paper's claim 8 (Sec. IV-C): speed control does not lengthen travel times on the
#: protected road; (controlled scenario, its uncontrolled twin) and the tolerance, as in
#: ``report.claims`` (a travel time "grows" only if it is more than 2 % longer).
TRAVEL_TIME_PAIRS: tuple[tuple[str, str], ...] = (("B", "A"), ("D", "C"), ("F", "E"))
TRAVEL_TIME_TOLERANCE = 0.02


def travel_time_claims(engines: Sequence[str], table: Mapping[str, Any]) -> dict[str, Any]:
    """Per variant, for B vs A, D vs C and F vs E: the relative change of the travel time on
    main and the verdict on "no growth" (``holds``: at most 2 % longer, or intervals overlap;
    ``fails``: longer by more, intervals apart)."""
    out: dict[str, Any] = {}
    for e in engines:
        cells = {}
        for lo, hi in TRAVEL_TIME_PAIRS:
            if lo not in table or hi not in table:
                continue
            a = table[lo]["travel_time_s"]["engines"][e]
            b = table[hi]["travel_time_s"]["engines"][e]
            if a["mean"] is None or b["mean"] is None:
                continue
            change = a["mean"] / b["mean"] - 1.0
            apart = bool(a["ci95"] and b["ci95"] and a["ci95"][0] > b["ci95"][1])
            grows = change > TRAVEL_TIME_TOLERANCE and (apart or not a["ci95"])
            cells[f"{lo} vs {hi}"] = {"change": change, "verdict": "fails" if grows else "holds"}
        if cells:
            out[e] = cells
    return out


def _actuation_groups(engines: Sequence[str], engine_of: Mapping[str, str]) -> dict[str, list[str]]:
    """Labels grouped by actuation ('' for plain engine labels), in their order."""
    groups: dict[str, list[str]] = {}
    for e in engines:
        groups.setdefault(e[len(engine_of[e]) + 1:], []).append(e)
    return groups


def _metric_table(table: Mapping[str, Any], key: str, labels: Sequence[str]) -> list[str]:
    lines = ["| scenario | " + " | ".join(labels) + " |", "|" + "---|" * (len(labels) + 1)]
    for name, rows in table.items():
        lines.append(f"| {name} | " + " | ".join(
            _fmt_ci(rows[key]["engines"][e]["mean"], rows[key]["engines"][e]["ci95"])
            for e in labels) + " |")
    return lines


def _ratio_table(table: Mapping[str, Any], key: str, pairs: Mapping[str, str],
                 where: str) -> list[str]:
    """Rows: scenarios; one column per compared label: ratio to its partner, the paired
    difference's 95 % interval, and whether it is outside the noise."""
    labels = list(pairs)
    lines = ["| scenario | " + " | ".join(f"{e} / {pairs[e]}" for e in labels) + " |",
             "|" + "---|" * (len(labels) + 1)]
    for name, rows in table.items():
        cells = []
        for e in labels:
            d = rows[key][where].get(e)
            if not d or d["difference"] is None:
                cells.append("–")
                continue
            mark = " **outside noise**" if d["within_noise"] is False else ""
            cells.append(f"{_fmt(d['ratio'])} ({_fmt_ci(d['difference'], d['difference_ci95'])})"
                         f"{mark}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


#: The numbers the matrix shows per variant, in its order.
MATRIX_METRICS: tuple[str, ...] = ("risk_self", "risk_other", "travel_time_s",
                                   "lane_changes_per_vehicle")


def render_markdown(study: str, engines: Sequence[str], table: Mapping[str, Any],
                    criteria: Mapping[str, Any], runs: int, duration: float | None, *,
                    engine_of: Mapping[str, str] | None = None,
                    reference_of: Mapping[str, str] | None = None,
                    baseline_of: Mapping[str, str] | None = None,
                    overrides: Mapping[str, Any] | None = None) -> str:
    engine_of = dict(engine_of or {e: e for e in engines})
    reference_of = dict(reference_of or {e: engines[0] for e in engines[1:]})
    groups = _actuation_groups(engines, engine_of)
    matrix = "" not in groups
    lines = [f"# Engines side by side: {study} study", "",
             f"Variants {', '.join(engines)}; {runs} runs per scenario"
             + (f" of {duration:g} s" if duration else "")
             + (f", overrides {dict(overrides)}" if overrides else "")
             + ", paired by seed (common random numbers). Cells: mean [95 % CI]; "
             "difference: variant − its reference, paired, with its 95 % t interval; "
             "**outside noise** where that interval excludes 0.", ""]
    if matrix and study == "combined":
        lines += ["## The matrix: engine x speed actuation", "",
                  "Each engine under each speed actuation (`momentum_highway.actuation`: "
                  "`target`: v* is the car-following model's desired speed; `cap`: also a "
                  "hard bound, reached at the model's deceleration limit; `hold`: the speed "
                  "is commanded to v* each period, as the paper's authors do in SUMO).", ""]
        for key in MATRIX_METRICS:
            row0 = next(iter(table.values()))[key]
            lines += [f"**{row0['label']}" + (f" ({row0['unit']})" if row0["unit"] else "")
                      + "**", "", *_metric_table(table, key, engines), ""]
        if reference_of:
            lines += ["## Engine gaps with the actuation held fixed", "",
                      "Ratio variant / reference (the reference engine under the same "
                      "actuation) and the paired difference [95 % CI]. A gap that is outside "
                      "the noise under one actuation and not under another is the actuation's "
                      "doing: the switch demonstrates the mechanism.", ""]
            for key in MATRIX_METRICS[:3]:
                lines += [f"**{key}**", "", *_ratio_table(table, key, reference_of,
                                                          "vs_reference"), ""]
        if baseline_of:
            lines += ["## What the actuation does within one engine", "",
                      "Ratio to the same engine under the first actuation, paired by seed.", ""]
            for key in MATRIX_METRICS[:3]:
                lines += [f"**{key}**", "", *_ratio_table(table, key, baseline_of,
                                                          "vs_baseline"), ""]
    claims = combined_claims(engines, table, engine_of) if study == "combined" else {}
    if claims:
        lines += ["## The paper's qualitative claims, per " + ("variant" if matrix else "engine"),
                  "", "holds: the means are ordered as the claim says and their 95 % "
                  "intervals do not overlap; tie: ordered so, but the intervals overlap; tie "
                  "(reversed): the other way round within overlapping intervals; fails: the "
                  "other way round, intervals apart.", ""]
        for key in ("risk_self", "risk_other"):
            texts = list(next(iter(claims.values()))[key])
            lines += [f"**{key}**", "", "| claim | " + " | ".join(claims) + " |",
                      "|" + "---|" * (len(claims) + 1)]
            for text in texts:
                lines.append(f"| {text} | " + " | ".join(claims[e][key].get(text, "n/a")
                                                        for e in claims) + " |")
            lines.append("")
        tt = travel_time_claims(list(claims), table)
        if tt:
            pairs = list(next(iter(tt.values())))
            lines += ["**Claim 8: speed control does not lengthen travel times** (relative "
                      f"change of the travel time on main; holds: at most "
                      f"{TRAVEL_TIME_TOLERANCE:.0%} longer or the intervals overlap)", "",
                      "| pair | " + " | ".join(tt) + " |", "|" + "---|" * (len(tt) + 1)]
            for pair in pairs:
                lines.append(f"| {pair} | " + " | ".join(
                    f"{tt[e][pair]['change']:+.1%} ({tt[e][pair]['verdict']})"
                    if pair in tt[e] else "n/a" for e in tt) + " |")
            lines.append("")
    for actuation, labels in groups.items():
        compared = [e for e in labels if e in reference_of]
        for name, rows in table.items():
            title = f"## Scenario {name}" + (f", {actuation}" if actuation else "")
            head = ["metric", *labels]
            for e in compared:
                head += [f"{e} − {reference_of[e]} [95 % CI]", f"{e} / {reference_of[e]}"]
            lines += [title, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            for row in rows.values():
                label = row["label"] + (f" ({row['unit']})" if row["unit"] else "")
                cells = [label] + [_fmt_ci(row["engines"][e]["mean"], row["engines"][e]["ci95"])
                                   for e in labels]
                for e in compared:
                    d = row["vs_reference"].get(e)
                    if not d or d["difference"] is None:
                        cells += ["– (not modelled)" if d is None else "–", "–"]
                        continue
                    verdict = "" if d["within_noise"] is not False else " **outside noise**"
                    cells += [_fmt_ci(d["difference"], d["difference_ci95"]) + verdict,
                              _fmt(d["ratio"])]
                lines.append("| " + " | ".join(cells) + " |")
            lines.append("")
    lines += ["## Agreement criteria", ""]
    for e, crit in criteria.items():
        ref = crit.get("reference", engines[0])
        lines.append(f"**{e} against {ref}: {crit['passed']} of {crit['total']} checks pass.**")
        lines.append("")
        for c in crit["checks"]:
            mark = "pass" if c["passed"] else "FAIL"
            value = c["value"]
            value = (", ".join(f"{k}: {v}" for k, v in value.items()) if isinstance(value, dict)
                     else _fmt(value))
            note = f" ({c['note']})" if c.get("note") else ""
            lines.append(f"- {mark}: scenario {c['scenario']}, {c['check']}: {value}{note}")
        lines.append("")
    return "\n".join(lines)


#: The paper's own setting: SUMO's Krauss and LC2013 with the speed commanded by setSpeed.
PAPER_SETTING = "sumo-krauss:hold"


def claims_overview(result: Mapping[str, Any], key: str = "risk_self") -> list[str]:
    """Per claim, in words: holds in every variant; or where it holds (by actuation and by
    engine) and where not; and the verdict in the paper's own setting, if it was run."""
    claims = result.get("claims") or {}
    if not claims:
        return []
    engine_of = result.get("engine_of") or {e: e for e in claims}
    labels = list(claims)
    acts = result.get("actuations") or []
    lines = []
    for text in next(iter(claims.values()))[key]:
        verdict = {e: claims[e][key].get(text, "n/a") for e in labels}
        held = [e for e in labels if verdict[e] == "holds"]
        if len(held) == len(labels):
            where = "holds in every variant"
        elif not held:
            where = "holds in no variant (" + ", ".join(
                f"{e}: {verdict[e]}" for e in labels) + ")"
        else:
            parts = []
            for act in acts:
                row = [e for e in labels if e.endswith(f":{act}")]
                ok = [e for e in row if verdict[e] == "holds"]
                if len(ok) == len(row):
                    parts.append(f"under {act} in every engine")
                elif ok:
                    parts.append(f"under {act} in " + ", ".join(engine_of[e] for e in ok))
            where = ("depends on the actuation and engine: holds " + "; ".join(parts)
                     if parts else "holds in " + ", ".join(held))
            fails = [e for e in labels if verdict[e] != "holds"]
            where += "; not in " + ", ".join(f"{e} ({verdict[e]})" for e in fails)
        paper = (f" The paper's own setting ({PAPER_SETTING}): {verdict[PAPER_SETTING]}."
                 if PAPER_SETTING in verdict else "")
        lines.append(f"- {text}: {where}.{paper}")
    return lines


def report_section(result: Mapping[str, Any], link: str) -> list[str]:
    """The lines ``report.md`` shows of a validation: the matrix's headline numbers (with
    actuations), the claims per variant, the travel-time claim, the agreement checks."""
    engines = result["engines"]
    lines = [f"Variants {', '.join(engines)} on the {result['study']} study, "
             f"{result['runs']} runs per scenario"
             + (f" of {result['duration']:g} s" if result.get("duration") else "")
             + (f", overrides {result['overrides']}" if result.get("overrides") else "")
             + f", paired by seed with the reference ({result['reference']}); the full "
             f"side-by-side table with 95 % intervals is in [{link}]({link}).", ""]
    table = result.get("scenarios") or {}
    if result.get("actuations") and table and "risk_self" in next(iter(table.values())):
        for key in ("risk_self", "travel_time_s"):
            row0 = next(iter(table.values()))[key]
            lines += [f"{row0['label']} ({row0['unit']}), mean [95 % CI]:", "",
                      *_metric_table(table, key, engines), ""]
    claims = result.get("claims") or {}
    if claims:
        names = list(claims)
        lines += ["| claim (risk to self) | " + " | ".join(names) + " |",
                  "|" + "---|" * (len(names) + 1)]
        for text in next(iter(claims.values()))["risk_self"]:
            lines.append(f"| {text} | " + " | ".join(
                claims[e]["risk_self"].get(text, "n/a") for e in names) + " |")
        tt = result.get("travel_time_claims") or {}
        for pair in (next(iter(tt.values())) if tt else {}):
            lines.append(f"| travel time {pair}: no growth | " + " | ".join(
                f"{tt[e][pair]['verdict']} ({tt[e][pair]['change']:+.1%})"
                if e in tt and pair in tt[e] else "n/a" for e in names) + " |")
        lines.append("")
        if result.get("actuations"):
            lines += ["Which claims (risk to self) hold where:", "", *claims_overview(result),
                      ""]
    for e, crit in (result.get("criteria") or {}).items():
        failed = [c for c in crit["checks"] if not c["passed"]]
        ref = crit.get("reference", result["reference"])
        lines.append(f"- {e} against {ref}: {crit['passed']} of {crit['total']} agreement "
                     "checks pass" + ("; these fail: " + "; ".join(
                         f"{c['scenario']} {c['check']} ({_fmt(c['value']) if not isinstance(c['value'], dict) else c['value']})"
                         for c in failed) if failed else "") + ".")
    lines.append("")
    return lines


def plot_validation(study: str, engines: Sequence[str], table: Mapping[str, Any],
                    path: Path, engine_of: Mapping[str, str] | None = None) -> Path:
    """Per headline metric (rows) and speed actuation (columns, one without actuations),
    each engine's mean and 95 % CI per scenario, side by side."""
    from momentum_highway.plots import new_figure, save_figure

    engine_of = dict(engine_of or {e: e for e in engines})
    keys = (["admitted_share_I", "admitted_share_II", "admitted_share_III", "travel_time_s"]
            if study == "access" else list(MATRIX_METRICS))
    groups = _actuation_groups(engines, engine_of)
    scenarios = list(table)
    matrix = "" not in groups
    shape = (len(keys), len(groups)) if matrix else (1, len(keys))
    fig = new_figure(figsize=(3.6 * shape[1], 3.0 * shape[0] + 0.4))
    axes = np.atleast_2d(fig.subplots(*shape, squeeze=False))
    engine_names = list(dict.fromkeys(engine_of[e] for e in engines))
    for col, (actuation, labels) in enumerate(groups.items()):
        width = 0.8 / len(labels)
        for row, key in enumerate(keys):
            ax = axes[row, col] if matrix else axes[0, row]
            row0 = table[scenarios[0]][key]
            for label in labels:
                j = engine_names.index(engine_of[label])
                xs, ys, lo, hi = [], [], [], []
                for i, name in enumerate(scenarios):
                    cell = table[name][key]["engines"][label]
                    if cell["mean"] is None:
                        continue
                    xs.append(i - 0.4 + width * (labels.index(label) + 0.5))
                    ys.append(cell["mean"])
                    ci = cell["ci95"] or [cell["mean"], cell["mean"]]
                    lo.append(cell["mean"] - ci[0])
                    hi.append(ci[1] - cell["mean"])
                ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o", capsize=3, color=f"C{j}",
                            label=engine_of[label])
            ax.set_xticks(range(len(scenarios)), scenarios)
            title = row0["label"] + (f" ({row0['unit']})" if row0["unit"] else "")
            ax.set_title(title + (f"\n{actuation}" if matrix and row == 0 else ""), fontsize=9)
            if key.startswith("risk") and matrix:
                ax.set_yscale("symlog", linthresh=0.01)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"{study} study: " + ("engine x speed actuation" if matrix else
                                       "engines side by side")
                 + " (mean, 95 % CI, paired seeds)")
    return save_figure(fig, path)


def run_validate_engines(out: str | Path, engines: Sequence[str] | str = ("highway", "batch"),
                         study: str = "combined", scenarios: Sequence[str] | str | None = None,
                         runs: int = 10, duration: float | None = None, jobs: int | None = None,
                         seed: int = 0, progress: bool = True, scheduler: str | None = None,
                         reuse: Mapping[str, str | Path] | None = None,
                         actuations: Sequence[str] | str | None = None,
                         overrides: Mapping[str, Any] | None = None,
                         actuations_of: Mapping[str, Sequence[str]] | None = None
                         ) -> dict[str, Any]:
    """Run ``study`` on every engine into ``out/<engine>`` and compare them; writes
    ``validation.json``, ``validation.md`` and ``validation.png``; returns the JSON.

    ``actuations`` (e.g. ``"target,cap,hold"``): the matrix; every engine runs once per
    speed actuation into ``out/<engine>/<actuation>`` (one engine is then enough).
    ``overrides``: preset terms applied to every run (e.g. ``lane_change_model``); with
    ``actuations`` they may not set ``speed_actuation``. ``actuations_of``: engine -> the
    actuations it runs, for an engine that runs only some (``reproduce`` pairs its highway
    study, run once, with the matrix); each variant's reference is the first engine that
    runs its actuation.

    ``reuse``: variant label (the engine, or ``engine:actuation``) -> a finished study folder
    of it with the same root seed and duration (``reproduce`` passes its own study folder);
    it is not run again, all its runs count in its means, and the runs with a partner in the
    other variants are paired.
    """
    from momentum_highway.experiments.access import run_access_study
    from momentum_highway.experiments.combined import run_combined_study

    if study not in GATE_STUDIES:
        raise ValueError(f"study must be one of {sorted(GATE_STUDIES)} (got {study!r})")
    acts = parse_actuations(actuations)
    engine_list = parse_engines(engines, minimum=1 if acts and len(acts) > 1 else 2)
    overrides = dict(overrides or {})
    if acts and "speed_actuation" in overrides:
        raise ValueError("give the speed actuation either as --actuations or as --param "
                         "speed_actuation, not both")
    limited = {e: parse_actuations(v) for e, v in (actuations_of or {}).items()}
    if limited and not acts:
        raise ValueError("actuations_of needs actuations")
    for e, subset in limited.items():
        if e not in engine_list or not set(subset) <= set(acts):
            raise ValueError(f"actuations_of: {e}: {subset} is not a subset of the "
                             f"actuations {acts} of an engine of {engine_list}")
    variants = [(e, a) for a in (acts or [None]) for e in engine_list
                if a is None or a in limited.get(e, acts)]
    variants.sort(key=lambda v: engine_list.index(v[0]))
    labels = [variant_label(e, a) for e, a in variants]
    engine_of = {variant_label(e, a): e for e, a in variants}
    first_of = {a: next(e for e, b in variants if b == a) for _, a in variants}
    reference_of = {variant_label(e, a): variant_label(first_of[a], a)
                    for e, a in variants if e != first_of[a]}
    baseline_of = ({variant_label(e, a): variant_label(e, acts[0])
                    for e, a in variants if a != acts[0] and (e, acts[0]) in variants}
                   if acts else {})
    unknown = sorted(set(reuse or {}) - set(labels))
    if unknown:
        raise ValueError(f"reuse names {unknown}, which are not among the variants "
                         f"{','.join(labels)}")
    names = parse_scenarios(scenarios, GATE_STUDIES[study])
    for name in names:  # every variant's overrides are checked before any run
        for _, a in variants:
            resolve_gate_setup(study, name, {**overrides, **({"speed_actuation": a} if a
                                                            else {})})
    out = Path(out)
    t0 = time.perf_counter()
    run_study = run_access_study if study == "access" else run_combined_study
    walls = {}
    folders = {variant_label(e, a): Path((reuse or {}).get(variant_label(e, a),
                                                           out / e if a is None else out / e / a))
               for e, a in variants}
    for e, a in variants:
        label = variant_label(e, a)
        if reuse and label in reuse:
            continue
        t_e = time.perf_counter()
        extra = {"scheduler": scheduler} if scheduler else {}
        run_study(folders[label], names, runs=runs, duration=duration, jobs=jobs, seed=seed,
                  engine=e, progress=progress, render_frame=False,
                  overrides={**overrides, **({"speed_actuation": a} if a else {})}, **extra)
        walls[label] = time.perf_counter() - t_e
    records = {e: load_records(folders[e]) for e in labels}
    kw = {"engine_of": engine_of, "reference_of": reference_of}
    table = validation_table(study, labels, records, names, baseline_of=baseline_of, **kw)
    criteria = _criteria(study, labels, table, names, **kw)
    claims = combined_claims(labels, table, engine_of) if study == "combined" else {}
    tt_claims = travel_time_claims(list(claims), table) if claims else {}
    figure = plot_validation(study, labels, table, out / "validation.png", engine_of)
    result = {"study": study, "engines": labels, "reference": labels[0], "runs": runs,
              "duration": duration, "root_seed": seed, "actuations": acts,
              "overrides": overrides, "engine_of": engine_of, "reference_of": reference_of,
              "baseline_of": baseline_of, "scenarios": table, "criteria": criteria,
              "claims": claims, "travel_time_claims": tt_claims, "wall_time_s": walls,
              "folders": {e: os.path.relpath(folders[e], out) for e in labels},
              "figures": [figure.name],
              "total_wall_time_s": time.perf_counter() - t0}
    write_json_atomic(result, out / "validation.json")
    (out / "validation.md").write_text(
        render_markdown(study, labels, table, criteria, runs, duration, overrides=overrides,
                        baseline_of=baseline_of, **kw), encoding="utf-8")
    return result
