"""``report.md``: our numbers beside the paper's claims, with a plain verdict for each.

Why a generated report: the paper's statements are qualitative ("close to zero", "about 1/3",
"drastically"), so each is turned into an explicit, stated test on the summaries the studies
wrote, and the verdict (agrees / partly / disagrees / not tested) is printed beside the
numbers and the test, so a reader can disagree with the test but not be misled by it. The
report is rebuilt from the result folders alone (``build_report``), without re-simulating.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Claim", "build_report", "evaluate_claims", "predicted_admission_shares"]

AGREES, PARTLY, DISAGREES, NOT_TESTED = "agrees", "partly agrees", "disagrees", "not tested"

#: Tolerances of the tests (stated in the report next to every verdict).
NEAR_ZERO_ERROR_FRACTION_OF_R = 0.10  # |mean error| <= 10 % of r counts as "near zero"
NEARLY_ALL = 0.90  # admitted / requested >= 90 % counts as "nearly all"
THIRD_RANGE = (0.2, 0.5)  # "about 1/3"
DRASTIC = 0.2  # risk ratio <= 0.2 counts as "drastic"
TT_TOLERANCE = 0.02  # a travel time "grows" only if it is > 2 % above A's


@dataclass
class Claim:
    """One claim of the paper, our numbers for it, the test applied and the verdict."""

    key: str
    section: str
    paper: str
    ours: str
    test: str
    verdict: str


def _load(path: Path) -> dict[str, Any] | None:
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def _f(x: Any, fmt: str = ".2f") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return format(float(x), fmt)


def _pct(x: Any) -> str:
    return "n/a" if x is None else f"{100 * float(x):.1f} %"


def _ci(ci: Sequence[float] | None, fmt: str = ".3f") -> str:
    return "" if not ci else f" [{_f(ci[0], fmt)}, {_f(ci[1], fmt)}]"


def predicted_admission_shares(logistics: Sequence[Any], demand_per_class: Sequence[float],
                               reference: float) -> tuple[float, list[float]] | None:
    """Steady state the gate should reach: the pi where sum_c d_c p_c(pi) = r, and p_c there.

    Why: it is the number the controller is designed to converge to, independent of the
    simulator; comparing it with the measured shares separates controller behaviour from
    traffic effects. None when r is unreachable (demand too low or too high at any pi).
    """
    d = np.asarray(demand_per_class, float)

    def flow(pi: float) -> float:
        return float(sum(di * adm.probability(pi) for di, adm in zip(d, logistics, strict=True)))

    lo, hi = -50.0, 50.0
    if not flow(lo) <= reference <= flow(hi):
        return None
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if flow(mid) < reference:
            lo = mid
        else:
            hi = mid
    pi = 0.5 * (lo + hi)
    return pi, [float(adm.probability(pi)) for adm in logistics]


# --------------------------------------------------------------------------------------------
# Claims
# --------------------------------------------------------------------------------------------


def _sc(summary: Mapping[str, Any] | None, name: str) -> Mapping[str, Any] | None:
    if not summary:
        return None
    entry = summary.get("scenarios", {}).get(name)
    return entry if entry and entry.get("runs") else None


def _total_risk(entry: Mapping[str, Any] | None) -> float | None:
    if entry is None or entry.get("risk_self") is None or entry.get("risk_other") is None:
        return None
    return float(entry["risk_self"]) + float(entry["risk_other"])


def _ratio(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or b == 0:
        return None
    return a / b


def _access_claims(acc: Mapping[str, Any] | None) -> list[Claim]:
    claims = []
    a, b, c = (_sc(acc, n) for n in "ABC")
    sec = "Access study (Sec. II-D)"

    paper = "Scenario A (low demand): practically all requests are approved, and the error " \
            "stays positive (flow below r: the road is under-used)."
    test = f"admitted/requested >= {NEARLY_ALL:.0%} in every class and mean error > 0"
    if a is None:
        claims.append(Claim("access_A", sec, paper, "scenario A not run", test, NOT_TESTED))
    else:
        shares = a["admitted_share"]
        vals = [v for v in shares.values() if v is not None]
        all_ok = bool(vals) and min(vals) >= NEARLY_ALL
        err = a.get("mean_error_veh_per_min")
        pos = err is not None and err > 0
        verdict = AGREES if all_ok and pos else PARTLY if all_ok or pos else DISAGREES
        ours = ("admitted/requested " + ", ".join(f"{k} {_pct(v)}" for k, v in shares.items())
                + f"; mean error {_f(err)} veh/min (flow {_f(a['admitted_flow_veh_per_min'])}"
                f" of r = {_f(a['reference_veh_per_min'], 'g')} veh/min)")
        claims.append(Claim("access_A", sec, paper, ours, test, verdict))

    paper = "Scenarios B and C: the flow tracks r; the mean error is close to zero."
    tol = NEAR_ZERO_ERROR_FRACTION_OF_R
    test = f"|mean error| <= {tol:.0%} of r after the warm-up, in both B and C"
    got = [(n, e) for n, e in (("B", b), ("C", c)) if e is not None]
    if not got:
        claims.append(Claim("access_BC_tracking", sec, paper, "B and C not run", test,
                            NOT_TESTED))
    else:
        oks, parts = [], []
        for n, e in got:
            err = e.get("mean_error_veh_per_min")
            ok = err is not None and abs(err) <= tol * e["reference_veh_per_min"]
            oks.append(ok)
            parts.append(f"{n}: mean error {_f(err)} veh/min, admitted flow "
                         f"{_f(e['admitted_flow_veh_per_min'])} veh/min")
        verdict = AGREES if all(oks) and len(got) == 2 else PARTLY if any(oks) else DISAGREES
        if len(got) < 2 and all(oks):
            verdict = PARTLY
        claims.append(Claim("access_BC_tracking", sec, paper, "; ".join(parts), test, verdict))

    paper = "Higher demand excludes heavy vehicles first: in B class III is admitted less " \
            "often than class I."
    test = "admitted/requested of class III < class I in scenario B"
    if b is None:
        claims.append(Claim("access_B_heavy_excluded", sec, paper, "scenario B not run", test,
                            NOT_TESTED))
    else:
        s = b["admitted_share"]
        ok = None not in (s.get("I"), s.get("III")) and s["III"] < s["I"]
        claims.append(Claim("access_B_heavy_excluded", sec, paper,
                            "B admitted/requested " + ", ".join(f"{k} {_pct(v)}"
                                                                for k, v in s.items()),
                            test, AGREES if ok else DISAGREES))

    paper = "Scenario C: light vehicles are admitted far more often than heavy ones " \
            "(about 60 % of class I vs about 10 % of class III)."
    test = ("the paper's 60 % / 10 % can be read as admitted/requested per class or as the "
            "class's share of the admitted flow (its Figs. 7-9 plot 'access share', and in A "
            "that share is said to mirror the demand mix, which fits the second reading); "
            "qualitative: class I >= 3 x class III in both readings; quantitative: class I "
            "within 10 points of 60 % and class III within 10 points of 10 % in at least one "
            "reading")
    if c is None:
        claims.append(Claim("access_C_light_vs_heavy", sec, paper, "scenario C not run", test,
                            NOT_TESTED))
    else:
        readings = {"admitted/requested": c["admitted_share"],
                    "share of the admitted flow": c["composition"]}
        qual, close = True, []
        for label, r in readings.items():
            s1, s3 = r.get("I"), r.get("III")
            if s1 is None or s3 is None:
                qual = False
                continue
            qual = qual and s1 >= 3 * s3
            if abs(s1 - 0.6) <= 0.1 and abs(s3 - 0.1) <= 0.1:
                close.append(label)
        verdict = AGREES if qual and close else PARTLY if qual else DISAGREES
        ours = "; ".join(f"{label}: " + ", ".join(f"{k} {_pct(v)}" for k, v in r.items())
                         for label, r in readings.items())
        ours += (f" (close to the paper's numbers: {' and '.join(close)})" if close
                 else " (neither reading within 10 points of the paper's numbers)")
        pred = _prediction(c)
        if pred:
            ours += (f"; static steady state of the gate at the measured demand "
                     f"(admitted/requested): {pred}")
        model = c.get("model_admitted_share")
        if model:
            ours += ("; the logistic functions at the pi the gate really used (mean "
                     f"{_f(c.get('pi_mean'))}, sd {_f(c.get('pi_std'))}) give "
                     + ", ".join(f"{k} {_pct(v)}" for k, v in model.items())
                     + " - pi fluctuates around its steady state, and since p_I is concave "
                     "and p_II, p_III convex there, the realised admission rates are flatter "
                     "than the static ones")
        claims.append(Claim("access_C_light_vs_heavy", sec, paper, ours, test, verdict))
    return claims


def _prediction(entry: Mapping[str, Any]) -> str | None:
    from momentum_highway.controllers.access import LogisticAdmission
    from momentum_highway.scenarios import ACCESS_SCENARIOS

    demand = entry.get("demand_per_class_veh_per_min")
    if not demand:
        return None
    logistics = [LogisticAdmission.from_params(p) for p in ACCESS_SCENARIOS["C"].access.logistics]
    res = predicted_admission_shares(logistics, list(demand.values()),
                                     entry["reference_veh_per_min"])
    if res is None:
        return None
    pi, p = res
    return f"pi = {pi:.2f}, " + ", ".join(f"{k} {_pct(v)}" for k, v in zip(demand, p,
                                                                        strict=True))


def _risk_text(entry: Mapping[str, Any] | None, name: str) -> str:
    if entry is None:
        return f"{name}: not run"
    return (f"{name}: self {_f(entry['risk_self'], '.3f')}{_ci(entry.get('risk_self_ci95'))}, "
            f"other {_f(entry['risk_other'], '.3f')}{_ci(entry.get('risk_other_ci95'))}")


def _combined_claims(comb: Mapping[str, Any] | None) -> list[Claim]:
    sec = "Combined study (Sec. IV)"
    e = {n: _sc(comb, n) for n in "ABCDEF"}
    risk = {n: _total_risk(v) for n, v in e.items()}
    claims = []

    def ratio_claim(key: str, num: str, paper: str, judge, test: str) -> None:
        if e["A"] is None or e[num] is None:
            claims.append(Claim(key, sec, paper, f"{num} or A not run", test, NOT_TESTED))
            return
        r_tot = _ratio(risk[num], risk["A"])
        r_self = _ratio(e[num]["risk_self"], e["A"]["risk_self"])
        r_other = _ratio(e[num]["risk_other"], e["A"]["risk_other"])
        ours = (f"{num}/A risk ratio: total {_f(r_tot, '.3f')}, self {_f(r_self, '.3f')}, "
                f"other {_f(r_other, '.3f')} ({_risk_text(e['A'], 'A')}; "
                f"{_risk_text(e[num], num)}; m/s·s per vehicle)")
        claims.append(Claim(key, sec, paper, ours, test, judge(r_tot)))

    lo, hi = THIRD_RANGE
    ratio_claim(
        "combined_access_third", "C",
        "Access control alone (C) reduces the risk to about 1/3 of the uncontrolled case (A).",
        lambda r: NOT_TESTED if r is None else AGREES if lo <= r <= hi
        else PARTLY if r < 1 else DISAGREES,
        f"total risk (self + other) ratio C/A in [{lo}, {hi}]; below 1 but outside: partly")
    ratio_claim(
        "combined_speed_drastic", "B",
        "Speed control alone (B) drastically improves safety.",
        lambda r: NOT_TESTED if r is None else AGREES if r <= DRASTIC
        else PARTLY if r < 0.5 else DISAGREES,
        f"total risk ratio B/A <= {DRASTIC}; below 0.5: partly")

    paper = "Both controls together (D) are the most effective in terms of safety."
    test = "D has the lowest total risk of the scenarios run (self and other both lowest: " \
           "agrees; total only: partly)"
    run = {n: v for n, v in e.items() if v is not None}
    if e["D"] is None or len(run) < 2:
        claims.append(Claim("combined_D_best", sec, paper, "D (or any other) not run", test,
                            NOT_TESTED))
    else:
        best_total = min(run, key=lambda n: risk[n])
        best_self = min(run, key=lambda n: run[n]["risk_self"])
        best_other = min(run, key=lambda n: run[n]["risk_other"])
        ours = (f"lowest total risk: {best_total} ({_f(risk[best_total], '.3f')}); lowest self: "
                f"{best_self}; lowest other: {best_other}. "
                + "; ".join(_risk_text(run[n], n) for n in run))
        if best_total == "D":
            verdict = AGREES if best_self == "D" and best_other == "D" else PARTLY
        else:
            verdict = PARTLY if "D" in (best_self, best_other) else DISAGREES
        claims.append(Claim("combined_D_best", sec, paper, ours, test, verdict))

    paper = "Travel times on the restricted road do not grow with control (they even " \
            "decrease, mostly thanks to access control)."
    test = f"travel time of B, C, D at most {TT_TOLERANCE:.0%} above A's"
    controlled = [n for n in "BCD" if e[n] is not None]
    if e["A"] is None or not controlled:
        claims.append(Claim("combined_travel_time", sec, paper, "A or B-D not run", test,
                            NOT_TESTED))
    else:
        tt_a = e["A"]["travel_time_s"]
        grows = [n for n in controlled if e[n]["travel_time_s"] is not None and tt_a is not None
                 and e[n]["travel_time_s"] > tt_a * (1 + TT_TOLERANCE)]
        ours = "; ".join(f"{n}: {_f(e[n]['travel_time_s'], '.1f')} s"
                         f"{_ci(e[n].get('travel_time_s_ci95'), '.1f')}"
                         for n in ["A", *controlled])
        verdict = AGREES if not grows else PARTLY if len(grows) < len(controlled) else DISAGREES
        if grows:
            ours += f" (grows: {', '.join(grows)})"
        claims.append(Claim("combined_travel_time", sec, paper, ours, test, verdict))

    for key, x, y, paper in (
        ("combined_C_vs_E", "C", "E",
         "Same number of vehicles, different composition: access control alone (C) has a "
         "markedly lower risk than E (demand cut to r, no control)."),
        ("combined_D_vs_F", "D", "F",
         "Same number of vehicles: speed control is more effective with access control (D) "
         "than without (F): D has the lower risk."),
    ):
        test = (f"total risk {x} < {y}; the admitted flows within 15 % of each other (else the "
                "comparison is not like for like: partly)")
        if e[x] is None or e[y] is None:
            claims.append(Claim(key, sec, paper, f"{x} or {y} not run", test, NOT_TESTED))
            continue
        fx, fy = e[x]["admitted_flow_veh_per_min"], e[y]["admitted_flow_veh_per_min"]
        same = fx is not None and fy is not None and abs(fx - fy) <= 0.15 * max(fx, fy)
        lower = risk[x] is not None and risk[y] is not None and risk[x] < risk[y]
        ours = (f"{_risk_text(e[x], x)}; {_risk_text(e[y], y)}; ratio {x}/{y} total "
                f"{_f(_ratio(risk[x], risk[y]), '.3f')}; admitted flow {x} {_f(fx, '.1f')}, "
                f"{y} {_f(fy, '.1f')} veh/min")
        verdict = (AGREES if lower and same else PARTLY if lower else DISAGREES)
        claims.append(Claim(key, sec, paper, ours, test, verdict))

    paper = "With the same number of vehicles, travel times are shorter with access " \
            "control (C, D) than without (E, F)."
    test = "travel time C < E and D < F"
    pairs = [(x, y) for x, y in (("C", "E"), ("D", "F")) if e[x] is not None and e[y] is not None]
    if not pairs:
        claims.append(Claim("combined_tt_CD_vs_EF", sec, paper, "C/E or D/F not run", test,
                            NOT_TESTED))
    else:
        oks = [e[x]["travel_time_s"] is not None and e[y]["travel_time_s"] is not None
               and e[x]["travel_time_s"] < e[y]["travel_time_s"] for x, y in pairs]
        ours = "; ".join(f"{x} {_f(e[x]['travel_time_s'], '.1f')} s vs {y} "
                         f"{_f(e[y]['travel_time_s'], '.1f')} s" for x, y in pairs)
        verdict = AGREES if all(oks) and len(pairs) == 2 else PARTLY if any(oks) else DISAGREES
        claims.append(Claim("combined_tt_CD_vs_EF", sec, paper, ours, test, verdict))
    return claims


def evaluate_claims(access: Mapping[str, Any] | None,
                    combined: Mapping[str, Any] | None) -> list[Claim]:
    """Every claim of the paper's access and combined studies, tested on our summaries."""
    return _access_claims(access) + _combined_claims(combined)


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
    rows = ["| scenario | runs | demand [veh/min] | admitted flow [veh/min] | mean error "
            "[veh/min] | admitted/requested I / II / III | composition I / II / III | "
            "entry queue max | crashes (on main) | crashed vehicles main / alt / approach |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for n, e in acc.get("scenarios", {}).items():
        if not e.get("runs"):
            rows.append(f"| {n} | 0 | | | | | | | | |")
            continue
        share = " / ".join(_pct(v) for v in e["admitted_share"].values())
        comp = " / ".join(_pct(v) for v in e["composition"].values())
        rows.append(f"| {n} | {e['runs']} | {_f(e['demand_veh_per_min'], '.1f')} | "
                    f"{_f(e['admitted_flow_veh_per_min'])} | {_f(e['mean_error_veh_per_min'])}"
                    f" | {share} | {comp} | {e['entry_queue_max']} | {e['crashes']} "
                    f"({e['crashes_on_main']}) | {_by_route(e)} |")
    return rows


def _combined_table(comb: Mapping[str, Any]) -> list[str]:
    rows = ["| scenario | control | runs | admitted flow [veh/min] | composition I / II / III | "
            "risk self [m/s·s] (95 % CI) | risk other [m/s·s] (95 % CI) | travel time [s] | "
            "vehicles on road | crashes (on main) | crashed vehicles main / alt / approach | "
            "entry queue max |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for n, e in comb.get("scenarios", {}).items():
        mode = "+".join([x for x, on in (("access", e.get("access_control")),
                                         ("speed", e.get("speed_control"))) if on]) or "none"
        if e.get("reduced_demand"):
            mode += ", demand = r"
        if not e.get("runs"):
            rows.append(f"| {n} | {mode} | 0 | | | | | | | | | |")
            continue
        comp = " / ".join(_pct(v) for v in e["composition"].values())
        rows.append(
            f"| {n} | {mode} | {e['runs']} | {_f(e['admitted_flow_veh_per_min'], '.1f')} | "
            f"{comp} | {_f(e['risk_self'], '.3f')}{_ci(e.get('risk_self_ci95'))} | "
            f"{_f(e['risk_other'], '.3f')}{_ci(e.get('risk_other_ci95'))} | "
            f"{_f(e['travel_time_s'], '.1f')} | {_f(e['mean_vehicles_on_road'], '.1f')} | "
            f"{e['crashes']} ({e['crashes_on_main']}) | {_by_route(e)} | "
            f"{e['entry_queue_max']} |")
    return rows


def _overtake_table(ov: Mapping[str, Any]) -> list[str]:
    rows = ["| leader / follower | v* of the formula [km/h] | speed alongside [km/h] | "
            "max dv self [km/h] | max dv other [km/h] | overtaken | crashed |",
            "|---|---|---|---|---|---|---|"]
    for key, s in ov.get("scenes", {}).items():
        rows.append(f"| {key} | {_f(s.get('expected_reference_kmh'), '.1f')} | "
                    f"{_f(s.get('speed_alongside_kmh'), '.1f')} | "
                    f"{_f(s.get('max_dv_self_kmh'), '.1f')} | "
                    f"{_f(s.get('max_dv_other_kmh'), '.1f')} | {s.get('overtaken')} | "
                    f"{s.get('crashed')} |")
    return rows


def build_report(out_dir: str | os.PathLike) -> Path:
    """Write ``out_dir/report.md`` from the result folders found under ``out_dir``.

    Reads ``access/``, ``combined/``, ``overtake/`` and ``curves/`` ``summary.json`` (any may be
    missing: its claims are then "not tested") and ``reproduce.json`` (sizes and wall times).
    Figures are embedded by relative path, so the folder can be moved or published as is.
    """
    base = Path(out_dir)
    acc = _load(base / "access" / "summary.json")
    comb = _load(base / "combined" / "summary.json")
    ov = _load(base / "overtake" / "summary.json")
    curves = _load(base / "curves" / "summary.json")
    meta = _load(base / "reproduce.json") or {}
    claims = evaluate_claims(acc, comb)

    lines = ["# Reproduction report: momentum-based access and speed control",
             "",
             "Paper: Wieberneit, Crisostomi, Griggs, Shorten, *Momentum-Based Access and Speed "
             "Control for Improved Safety in Heterogeneous Road Networks* (arXiv 2509.12944). "
             "The paper simulates with SUMO; these numbers come from the **highway-env** engine "
             "of `momentum-highway` (IDM/MOBIL vehicles), so agreement is expected in shape, "
             "not to the decimal.",
             ""]
    if meta:
        lines += [f"Size: **{meta.get('size', '?')}**, root seed {meta.get('seed', '?')}, "
                  f"{meta.get('jobs', '?')} worker process(es), total wall time "
                  f"{_f(meta.get('wall_time_s'), '.0f')} s.", ""]
        sizes = meta.get("sizes", {})
        for study in ("access", "combined"):
            s = sizes.get(study)
            if s:
                lines.append(f"- {study}: scenarios {','.join(s['scenarios'])}, {s['runs']} "
                             f"runs x {_f(s['duration'], '.0f')} s each")
        lines.append("")

    counts = {v: sum(c.verdict == v for c in claims) for v in (AGREES, PARTLY, DISAGREES,
                                                              NOT_TESTED)}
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
                  f"{_f(next(iter(acc['scenarios'].values())).get('warmup_s'), '.0f')} s "
                  "warm-up; admitted/requested and composition pool the counts of all runs; "
                  "demand is measured at the gate. Crashes: every collision highway-env "
                  "reports (summed over runs).", ""]
        lines += _access_table(acc) + [""]
        lines += _figs(base, "access", acc) + [""]
    if comb:
        lines += ["## Combined study: numbers", "",
                  "Risk: mean over vehicles that drove on the restricted road of the time "
                  "integral of max(0, dv - threshold) (m/s·s), averaged over runs, 95 % t "
                  "interval over runs (none with one run). Travel time: vehicles that completed "
                  "the restricted road without crashing.", ""]
        lines += _combined_table(comb) + [""]
        lines += _figs(base, "combined", comb) + [""]
    if ov:
        lines += ["## Overtake case study (Sec. III-C)", ""]
        lines += _overtake_table(ov) + [""]
        lines += _figs(base, "overtake", ov) + [""]
    if curves:
        lines += ["## Injury curves (Figs. 1-2)", "",
                  f"1 % MAIS3+ thresholds from the NHTSA curves: frontal "
                  f"{_f(curves.get('mais3_1pct_frontal_kmh'))} km/h (the paper states "
                  f"{_f(curves.get('paper_dv_self_max_kmh'))} km/h), rear-end "
                  f"{_f(curves.get('mais3_1pct_rear_kmh'))} km/h (paper "
                  f"{_f(curves.get('paper_dv_other_max_kmh'))} km/h). The studies use the "
                  "paper's stated values.", ""]
        lines += _figs(base, "curves", curves, ["injury_frontal.png", "injury_rear.png"]) + [""]

    lines += ["## Caveats", "",
              "- Engine: highway-env's IDM/MOBIL, not SUMO's Krauss model; lane changes, "
              "gaps and braking differ, and so does how often fast vehicles close on slow ones.",
              "- The approach has two lanes (one IDM lane at 50 km/h carries only ~21 veh/min, "
              "less than the demand); the entry queue is reported, never capped silently.",
              "- Combined-study class boundaries are 1.5e4 / 3e5 kg m/s (the authors' code), "
              "not the 1e4 / 3.3e5 of Sec. II (a 300 kg motorcycle at 130 km/h would be "
              "class II).",
              "- Crashes are every collision highway-env reports; the paper reports none. "
              "A crashed vehicle is cleared after a few seconds; its risk counts, its travel "
              "time does not. The tables split crashed vehicles by their route: those on "
              "'alt' are refused vehicles, outside the protected road.",
              "- Small sizes (quick) give wide intervals: read the verdicts of close "
              "comparisons with the CIs beside them.", ""]
    path = base / "report.md"
    # Temp file + rename: a reader never sees half a report.
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text("\n".join(lines), encoding="utf-8")
    os.replace(tmp, path)
    return path
