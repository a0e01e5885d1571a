"""``validation.md`` and the lines ``report.md`` shows of a ``validate-engines`` run.

The numbers come in as values (the validation table, its criteria and claims, as
``experiments.validate`` computes and stores them in ``validation.json``); this module only
lays them out, so the report can be rebuilt from ``validation.json`` alone.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from momentum_highway.report.claims import TT_TOLERANCE

__all__ = ["MATRIX_METRICS", "PAPER_SETTING", "actuation_groups", "claims_overview",
           "render_validation_markdown", "report_section"]

MATRIX_METRICS: tuple[str, ...] = ("risk_self", "risk_other", "travel_time_s",
                                   "lane_changes_per_vehicle")
"""The numbers the matrix shows per variant, in its order."""


def _fmt(x: float | None, digits: int = 3) -> str:
    if x is None:
        return "–"
    return f"{x:.{digits}g}" if abs(x) < 1e4 else f"{x:.3e}"


def _fmt_ci(mean, ci) -> str:
    if mean is None:
        return "–"
    return _fmt(mean) + (f" [{_fmt(ci[0])}, {_fmt(ci[1])}]" if ci else "")



def actuation_groups(engines: Sequence[str], engine_of: Mapping[str, str]
                     ) -> dict[str, list[str]]:
    """The variant labels grouped by speed actuation, in their order.

    Parameters
    ----------
    engines : sequence of str
        Variant labels: engine names, or ``engine:actuation``.
    engine_of : mapping
        Label -> engine name.

    Returns
    -------
    dict
        Actuation (``''`` for plain engine labels) -> its labels.
    """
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


def render_validation_markdown(
        study: str, engines: Sequence[str], table: Mapping[str, Any],
        criteria: Mapping[str, Any], runs: int, duration: float | None, *,
        claims: Mapping[str, Any] | None = None,
        travel_time_claims: Mapping[str, Any] | None = None,
        engine_of: Mapping[str, str] | None = None,
        reference_of: Mapping[str, str] | None = None,
        baseline_of: Mapping[str, str] | None = None,
        overrides: Mapping[str, Any] | None = None) -> str:
    """``validation.md``: the matrix, the engine gaps, the claims and every scenario's table.

    Parameters
    ----------
    study, engines, table, criteria, runs, duration
        The validation's study, variant labels, table (``validate.validation_table``),
        agreement criteria, runs per scenario and run length (s; None: the study's own).
    claims, travel_time_claims : mapping, optional
        The verdicts per variant on the paper's qualitative claims and on claim 8 (travel
        times); none: the claims' sections are left out.
    engine_of, reference_of, baseline_of : mapping, optional
        Label -> engine, -> the label it is compared with, -> its engine under the first
        actuation (defaults as in ``validate.validation_table``).
    overrides : mapping, optional
        The preset terms every run had, stated in the header.

    Returns
    -------
    str
        The markdown text.
    """
    engine_of = dict(engine_of or {e: e for e in engines})
    reference_of = dict(reference_of or {e: engines[0] for e in engines[1:]})
    groups = actuation_groups(engines, engine_of)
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
    claims = dict(claims or {})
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
        tt = dict(travel_time_claims or {})
        if tt:
            pairs = list(next(iter(tt.values())))
            lines += ["**Claim 8: speed control does not lengthen travel times** (relative "
                      f"change of the travel time on main; holds: at most "
                      f"{TT_TOLERANCE:.0%} longer or the intervals overlap)", "",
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


PAPER_SETTING = "sumo-krauss:hold"
"""The paper's own setting: SUMO's Krauss and LC2013 with the speed commanded by setSpeed."""


def claims_overview(result: Mapping[str, Any], key: str = "risk_self") -> list[str]:
    """Per claim, in words: holds in every variant; or where it holds (by actuation and by
    engine) and where not; and the verdict in the paper's own setting, if it was run.

    Parameters
    ----------
    result : mapping
        A validation's result (``validation.json``,
        [`run_validate_engines`][momentum_highway.experiments.validate.run_validate_engines]).
    key : str, default "risk_self"
        The risk whose claims are told (``risk_self`` or ``risk_other``).

    Returns
    -------
    list of str
        Markdown lines; empty without claims.
    """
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
    actuations), the claims per variant, the travel-time claim, the agreement checks.

    Parameters
    ----------
    result : mapping
        A validation's result (``validation.json``).
    link : str
        Relative path of its ``validation.md``, linked from the text.

    Returns
    -------
    list of str
        Markdown lines.
    """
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
