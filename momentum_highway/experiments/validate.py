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
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from momentum_highway._validation import split_list
from momentum_highway.engines import check_engine, get_engine
from momentum_highway.experiments.compare import paired_difference
from momentum_highway.experiments.gate_study import parse_scenarios
from momentum_highway.experiments.runner import load_records, write_json_atomic
from momentum_highway.experiments.summaries import mean_ci95, ok_records
from momentum_highway.physics import class_names
from momentum_highway.scenarios import GATE_STUDIES, resolve_gate_setup

__all__ = ["COMBINED_CLAIMS", "METRICS", "combined_claims", "parse_engines", "render_markdown",
           "report_section", "run_validate_engines", "validation_table"]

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


def parse_engines(value: str | Sequence[str]) -> list[str]:
    """``"highway,batch"`` -> checked engine names (at least two, none twice)."""
    text = value if isinstance(value, str) else ",".join(map(str, value))
    names = split_list("--engines", text)
    for n in names:
        check_engine(n)
    if len(names) < 2:
        raise ValueError(f"--engines needs at least two engines, comma separated (got {value!r})")
    return names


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
                     scenarios: Sequence[str]) -> dict[str, Any]:
    """Per scenario and metric: each engine's mean and 95 % CI, and each engine's paired
    difference to the reference (the first engine), ratio and noise verdict."""
    ref = engines[0]
    recs = {e: _with_derived(records[e]) for e in engines}
    traffic = {e: bool(get_engine(e).traffic) for e in engines}
    table: dict[str, Any] = {}
    for name in scenarios:
        rows = {}
        for key, label, unit in METRICS[study]:
            row: dict[str, Any] = {"label": label, "unit": unit, "engines": {}, "vs_reference": {}}
            for e in engines:
                vals = _by_run(recs[e], name, key)
                if key in _TRAFFIC_KEYS and not traffic[e]:
                    vals = {}
                mean, ci = mean_ci95(list(vals.values()))
                row["engines"][e] = {"mean": mean, "ci95": ci, "runs": len(vals)}
            ref_vals = _by_run(recs[ref], name, key)
            ref_seeds = _seeds(recs[ref], name)
            for e in engines[1:]:
                if key in _TRAFFIC_KEYS and not (traffic[e] and traffic[ref]):
                    row["vs_reference"][e] = None
                    continue
                seeds = _seeds(recs[e], name)
                pairs = {r for r in set(seeds) & set(ref_seeds) if seeds[r] == ref_seeds[r]}
                diff = paired_difference(_by_run(recs[e], name, key), ref_vals, pairs)
                a, b = diff["mean_a"], diff["mean_b"]
                diff["ratio"] = a / b if a is not None and b not in (None, 0.0) else None
                row["vs_reference"][e] = diff
            rows[key] = row
        table[name] = rows
    return table


def _criteria(study: str, engines: Sequence[str], table: Mapping[str, Any],
              scenarios: Sequence[str]) -> dict[str, Any]:
    """The agreement criteria of the engine issue, per compared engine."""
    out: dict[str, Any] = {}
    ref = engines[0]
    for e in engines[1:]:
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
        both_traffic = get_engine(e).traffic and get_engine(ref).traffic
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
        out[e] = {"checks": checks, "passed": sum(c["passed"] for c in checks),
                  "total": len(checks)}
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


def combined_claims(engines: Sequence[str], table: Mapping[str, Any]) -> dict[str, Any]:
    """Per engine with traffic and per risk, the verdict on each qualitative claim."""
    out: dict[str, Any] = {}
    for e in engines:
        if not get_engine(e).traffic:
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


def render_markdown(study: str, engines: Sequence[str], table: Mapping[str, Any],
                    criteria: Mapping[str, Any], runs: int, duration: float | None) -> str:
    ref = engines[0]
    lines = [f"# Engines side by side: {study} study", "",
             f"Engines {', '.join(engines)} (reference: {ref}); {runs} runs per scenario"
             + (f" of {duration:g} s" if duration else "") + ", paired by seed (common random "
             "numbers). Cells: mean [95 % CI]; difference: engine − reference, paired, with its "
             "95 % t interval; **outside noise** where that interval excludes 0.", ""]
    for name, rows in table.items():
        lines += [f"## Scenario {name}", ""]
        head = ["metric", *engines]
        for e in engines[1:]:
            head += [f"{e} − {ref} [95 % CI]", f"{e} / {ref}"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for row in rows.values():
            label = row["label"] + (f" ({row['unit']})" if row["unit"] else "")
            cells = [label] + [_fmt_ci(row["engines"][e]["mean"], row["engines"][e]["ci95"])
                               for e in engines]
            for e in engines[1:]:
                d = row["vs_reference"].get(e)
                if not d or d["difference"] is None:
                    cells += ["– (not modelled)" if d is None else "–", "–"]
                    continue
                verdict = "" if d["within_noise"] is not False else " **outside noise**"
                cells += [_fmt_ci(d["difference"], d["difference_ci95"]) + verdict,
                          _fmt(d["ratio"])]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    claims = combined_claims(engines, table) if study == "combined" else {}
    if claims:
        lines += ["## The paper's qualitative claims, per engine", "",
                  "holds: the means are ordered as the claim says and their 95 % intervals do "
                  "not overlap; tie: ordered so, but the intervals overlap; tie (reversed): "
                  "the other way round within overlapping intervals; fails: the other way "
                  "round, intervals apart.", ""]
        for key in ("risk_self", "risk_other"):
            texts = list(next(iter(claims.values()))[key])
            lines += [f"**{key}**", "", "| claim | " + " | ".join(claims) + " |",
                      "|" + "---|" * (len(claims) + 1)]
            for text in texts:
                lines.append(f"| {text} | " + " | ".join(claims[e][key].get(text, "n/a")
                                                        for e in claims) + " |")
            lines.append("")
    lines += ["## Agreement criteria", ""]
    for e, crit in criteria.items():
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


def report_section(result: Mapping[str, Any], link: str) -> list[str]:
    """The lines ``report.md`` shows of a validation: claims per engine, agreement checks."""
    engines, ref = result["engines"], result["reference"]
    lines = [f"Engines {', '.join(engines)} on the {result['study']} study, "
             f"{result['runs']} runs per scenario"
             + (f" of {result['duration']:g} s" if result.get("duration") else "")
             + f", paired by seed with the reference ({ref}); the full side-by-side table with "
             f"95 % intervals is in [{link}]({link}).", ""]
    claims = result.get("claims") or {}
    if claims:
        names = list(claims)
        lines += ["| claim (risk to self) | " + " | ".join(names) + " |",
                  "|" + "---|" * (len(names) + 1)]
        for text in next(iter(claims.values()))["risk_self"]:
            lines.append(f"| {text} | " + " | ".join(
                claims[e]["risk_self"].get(text, "n/a") for e in names) + " |")
        lines.append("")
    for e, crit in (result.get("criteria") or {}).items():
        failed = [c for c in crit["checks"] if not c["passed"]]
        lines.append(f"- {e} against {ref}: {crit['passed']} of {crit['total']} agreement "
                     "checks pass" + (": " + "; ".join(
                         f"{c['scenario']} {c['check']} ({_fmt(c['value']) if not isinstance(c['value'], dict) else c['value']})"
                         for c in failed) if failed else "") + ".")
    lines.append("")
    return lines


def plot_validation(study: str, engines: Sequence[str], table: Mapping[str, Any],
                    path: Path) -> Path:
    """Per headline metric, each engine's mean and 95 % CI per scenario, side by side."""
    from momentum_highway.plots import new_figure, save_figure

    keys = (["admitted_share_I", "admitted_share_II", "admitted_share_III", "travel_time_s"]
            if study == "access" else
            ["risk_self", "risk_other", "travel_time_s", "lane_changes_per_vehicle"])
    scenarios = list(table)
    fig = new_figure(figsize=(3.6 * len(keys), 3.4))
    axes = fig.subplots(1, len(keys))
    width = 0.8 / len(engines)
    for ax, key in zip(axes, keys, strict=True):
        row0 = table[scenarios[0]][key]
        for j, e in enumerate(engines):
            xs, ys, lo, hi = [], [], [], []
            for i, name in enumerate(scenarios):
                cell = table[name][key]["engines"][e]
                if cell["mean"] is None:
                    continue
                xs.append(i - 0.4 + width * (j + 0.5))
                ys.append(cell["mean"])
                ci = cell["ci95"] or [cell["mean"], cell["mean"]]
                lo.append(cell["mean"] - ci[0])
                hi.append(ci[1] - cell["mean"])
            ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o", capsize=3, label=e)
        ax.set_xticks(range(len(scenarios)), scenarios)
        ax.set_title(row0["label"] + (f" ({row0['unit']})" if row0["unit"] else ""), fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{study} study: engines side by side (mean, 95 % CI, paired seeds)")
    return save_figure(fig, path)


def run_validate_engines(out: str | Path, engines: Sequence[str] | str = ("highway", "batch"),
                         study: str = "combined", scenarios: Sequence[str] | str | None = None,
                         runs: int = 10, duration: float | None = None, jobs: int | None = None,
                         seed: int = 0, progress: bool = True, scheduler: str | None = None,
                         reuse: Mapping[str, str | Path] | None = None) -> dict[str, Any]:
    """Run ``study`` on every engine into ``out/<engine>`` and compare them; writes
    ``validation.json``, ``validation.md`` and ``validation.png``; returns the JSON.

    ``reuse``: engine -> a finished study folder of that engine with the same root seed and
    duration (``reproduce`` passes its own study folder); that engine is not run again, all
    its runs count in its means, and the runs with a partner in the other engines are paired.
    """
    from momentum_highway.experiments.access import run_access_study
    from momentum_highway.experiments.combined import run_combined_study

    if study not in GATE_STUDIES:
        raise ValueError(f"study must be one of {sorted(GATE_STUDIES)} (got {study!r})")
    engines = parse_engines(engines)
    unknown = sorted(set(reuse or {}) - set(engines))
    if unknown:
        raise ValueError(f"reuse names engine(s) {unknown} that are not in --engines "
                         f"{','.join(engines)}")
    names = parse_scenarios(scenarios, GATE_STUDIES[study])
    out = Path(out)
    t0 = time.perf_counter()
    run_study = run_access_study if study == "access" else run_combined_study
    walls = {}
    folders = {e: Path((reuse or {}).get(e, out / e)) for e in engines}
    for e in engines:
        if reuse and e in reuse:
            continue
        t_e = time.perf_counter()
        extra = {"scheduler": scheduler} if scheduler else {}
        run_study(folders[e], names, runs=runs, duration=duration, jobs=jobs, seed=seed,
                  engine=e, progress=progress, render_frame=False, **extra)
        walls[e] = time.perf_counter() - t_e
    records = {e: load_records(folders[e]) for e in engines}
    table = validation_table(study, engines, records, names)
    criteria = _criteria(study, engines, table, names)
    claims = combined_claims(engines, table) if study == "combined" else {}
    figure = plot_validation(study, engines, table, out / "validation.png")
    result = {"study": study, "engines": engines, "reference": engines[0], "runs": runs,
              "duration": duration, "root_seed": seed, "scenarios": table,
              "criteria": criteria, "claims": claims, "wall_time_s": walls,
              "folders": {e: os.path.relpath(folders[e], out) for e in engines},
              "figures": [figure.name],
              "total_wall_time_s": time.perf_counter() - t0}
    write_json_atomic(result, out / "validation.json")
    (out / "validation.md").write_text(
        render_markdown(study, engines, table, criteria, runs, duration), encoding="utf-8")
    return result
