"""The paper's claims, each turned into an explicit test on the studies' summaries.

Why explicit tests: the paper's statements are qualitative ("close to zero", "about 1/3",
"drastically"), so each becomes a stated test with stated tolerances, and the verdict (agrees /
partly / disagrees / not tested) is printed beside the numbers and the test, so a reader can
disagree with the test but not be misled by it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from momentum_highway.metrics import THRESHOLD_TOLERANCE
from momentum_highway.report.format import fci, fnum, fpct
from momentum_highway.statistics import wilson_interval

__all__ = [
    "AGREES",
    "DISAGREES",
    "DRASTIC",
    "NEARLY_ALL",
    "NEAR_ZERO_ERROR_FRACTION_OF_R",
    "NOT_TESTED",
    "PARTLY",
    "RISK_NOTE",
    "THIRD_RANGE",
    "TT_TOLERANCE",
    "VERDICTS",
    "Claim",
    "evaluate_claims",
    "predicted_admission_shares",
]

AGREES, PARTLY, DISAGREES, NOT_TESTED = "agrees", "partly agrees", "disagrees", "not tested"
VERDICTS: tuple[str, ...] = (AGREES, PARTLY, DISAGREES, NOT_TESTED)

NEAR_ZERO_ERROR_FRACTION_OF_R = 0.10  # |mean error| <= 10 % of r counts as "near zero"
"""Tolerances of the tests (stated in the report next to every verdict)."""
NEARLY_ALL = 0.90  # admitted / requested >= 90 % counts as "nearly all"
THIRD_RANGE = (0.2, 0.5)  # "about 1/3"
DRASTIC = 0.2  # risk ratio <= 0.2 counts as "drastic"
TT_TOLERANCE = 0.02  # a travel time "grows" only if it is > 2 % above A's
RISK_NOTE = (f" (risk: a step counts only where dv exceeds its threshold by more than "
             f"{THRESHOLD_TOLERANCE * 1e3:g} mm/s, metrics.THRESHOLD_TOLERANCE)")
"""How every risk number of the claims compares dv with its threshold (metrics.exceeds)."""


@dataclass
class Claim:
    """One claim of the paper, our numbers for it, the test applied and the verdict.

    Parameters
    ----------
    key : str
        The claim's short name.
    section : str
        Where the paper makes it.
    paper : str
        The claim, in the paper's words.
    ours : str
        Our numbers for it.
    test : str
        The test applied.
    verdict : str
        ``agrees``, ``partly agrees``, ``disagrees`` or ``not tested``.
    """

    key: str
    section: str
    paper: str
    ours: str
    test: str
    verdict: str


def predicted_admission_shares(logistics: Sequence[Any], demand_per_class: Sequence[float],
                               reference: float) -> tuple[float, list[float]] | None:
    """Steady state the gate should reach: the pi where sum_c d_c p_c(pi) = r, and p_c there.

    Why: it is the number the controller is designed to converge to, independent of the
    simulator; comparing it with the measured shares separates controller behaviour from
    traffic effects.

    Parameters
    ----------
    logistics : sequence of LogisticAdmission
        One admission function per class.
    demand_per_class : sequence of float
        Demand of each class, veh/min.
    reference : float
        The reference admitted flow r, veh/min.

    Returns
    -------
    tuple or None
        ``(pi, [p_c])`` by bisection over pi in [-50, 50]; None when r is unreachable there
        (demand too low or too high at any pi).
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
    test = (f"admitted/requested >= {NEARLY_ALL:.0%} in every class, or short of it by no more "
            "than the sampling noise (the 95 % Wilson interval of the pooled counts reaches "
            f"{NEARLY_ALL:.0%}), and mean error > 0")
    if a is None:
        claims.append(Claim("access_A", sec, paper, "scenario A not run", test, NOT_TESTED))
    else:
        shares = a["admitted_share"]
        counts = [(a.get("admitted", {}).get(k), a.get("requested", {}).get(k)) for k in shares]
        bounds = [wilson_interval(k, n) for k, n in counts if k is not None and n]
        vals = [v for v in shares.values() if v is not None]
        all_ok = bool(vals) and (min(vals) >= NEARLY_ALL or (
            len(bounds) == len(vals) and min(hi for _, hi in bounds) >= NEARLY_ALL))
        err = a.get("mean_error_veh_per_min")
        pos = err is not None and err > 0
        verdict = AGREES if all_ok and pos else PARTLY if all_ok or pos else DISAGREES
        ours = ("admitted/requested " + ", ".join(
            f"{k} {fpct(v)}" + (f" [{fpct(lo)}, {fpct(hi)}]" if (lo, hi) != (None, None) else "")
            for (k, v), (lo, hi) in zip(shares.items(), [wilson_interval(*c) for c in counts],
                                        strict=True))
                + f"; mean error {fnum(err)} veh/min (flow {fnum(a['admitted_flow_veh_per_min'])}"
                f" of r = {fnum(a['reference_veh_per_min'], 'g')} veh/min)")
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
            parts.append(f"{n}: mean error {fnum(err)} veh/min, admitted flow "
                         f"{fnum(e['admitted_flow_veh_per_min'])} veh/min")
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
                            "B admitted/requested " + ", ".join(f"{k} {fpct(v)}"
                                                                for k, v in s.items()),
                            test, AGREES if ok else DISAGREES))

    paper = "Scenario C: light vehicles are admitted far more often than heavy ones " \
            "(about 60 % of class I vs about 10 % of class III)."
    test = ("the paper's 60 % / 10 % can be read as admitted/requested per class or as the "
            "class's share of the admitted flow (its Figs. 8-10 plot 'access share', and in A "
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
        ours = "; ".join(f"{label}: " + ", ".join(f"{k} {fpct(v)}" for k, v in r.items())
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
                     f"{fnum(c.get('pi_mean'))}, sd {fnum(c.get('pi_std'))}) give "
                     + ", ".join(f"{k} {fpct(v)}" for k, v in model.items())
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
    return f"pi = {pi:.2f}, " + ", ".join(f"{k} {fpct(v)}" for k, v in zip(demand, p,
                                                                        strict=True))


def _risk_text(entry: Mapping[str, Any] | None, name: str) -> str:
    if entry is None:
        return f"{name}: not run"
    return (f"{name}: self {fnum(entry['risk_self'], '.3f')}{fci(entry.get('risk_self_ci95'))}, "
            f"other {fnum(entry['risk_other'], '.3f')}{fci(entry.get('risk_other_ci95'))}")


def _overlap(a: Sequence[float] | None, b: Sequence[float] | None) -> bool:
    return bool(a and b and a[0] <= b[1] and b[0] <= a[1])


def _tie(x: Mapping[str, Any], y: Mapping[str, Any]) -> bool:
    """Both risks' 95 % intervals of two scenarios overlap (False without intervals)."""
    return (_overlap(x.get("risk_self_ci95"), y.get("risk_self_ci95"))
            and _overlap(x.get("risk_other_ci95"), y.get("risk_other_ci95")))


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
        ours = (f"{num}/A risk ratio: total {fnum(r_tot, '.3f')}, self {fnum(r_self, '.3f')}, "
                f"other {fnum(r_other, '.3f')} ({_risk_text(e['A'], 'A')}; "
                f"{_risk_text(e[num], num)}; m/s·s per vehicle)")
        claims.append(Claim(key, sec, paper, ours, test + RISK_NOTE, judge(r_tot)))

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
    test = ("D has the lowest total risk of the scenarios run (self and other both lowest: "
            "agrees; total only: partly); if another scenario is lower but its 95 % intervals "
            "of risk to self and to others both overlap D's, the two tie within the Monte "
            "Carlo noise: partly" + RISK_NOTE)
    run = {n: v for n, v in e.items() if v is not None}
    if e["D"] is None or len(run) < 2:
        claims.append(Claim("combined_D_best", sec, paper, "D (or any other) not run", test,
                            NOT_TESTED))
    else:
        best_total = min(run, key=lambda n: risk[n])
        best_self = min(run, key=lambda n: run[n]["risk_self"])
        best_other = min(run, key=lambda n: run[n]["risk_other"])
        ours = (f"lowest total risk: {best_total} ({fnum(risk[best_total], '.3f')}); lowest self: "
                f"{best_self}; lowest other: {best_other}. "
                + "; ".join(_risk_text(run[n], n) for n in run))
        if best_total == "D":
            verdict = AGREES if best_self == "D" and best_other == "D" else PARTLY
        elif "D" in (best_self, best_other) or _tie(run["D"], run[best_total]):
            verdict = PARTLY
            if _tie(run["D"], run[best_total]):
                ours += f". D and {best_total} tie within the 95 % intervals"
        else:
            verdict = DISAGREES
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
        ours = "; ".join(f"{n}: {fnum(e[n]['travel_time_s'], '.1f')} s"
                         f"{fci(e[n].get('travel_time_s_ci95'), '.1f')}"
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
                "comparison is not like for like: partly)" + RISK_NOTE)
        if e[x] is None or e[y] is None:
            claims.append(Claim(key, sec, paper, f"{x} or {y} not run", test, NOT_TESTED))
            continue
        fx, fy = e[x]["admitted_flow_veh_per_min"], e[y]["admitted_flow_veh_per_min"]
        same = fx is not None and fy is not None and abs(fx - fy) <= 0.15 * max(fx, fy)
        lower = risk[x] is not None and risk[y] is not None and risk[x] < risk[y]
        ours = (f"{_risk_text(e[x], x)}; {_risk_text(e[y], y)}; ratio {x}/{y} total "
                f"{fnum(_ratio(risk[x], risk[y]), '.3f')}; admitted flow {x} {fnum(fx, '.1f')}, "
                f"{y} {fnum(fy, '.1f')} veh/min")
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
        ours = "; ".join(f"{x} {fnum(e[x]['travel_time_s'], '.1f')} s vs {y} "
                         f"{fnum(e[y]['travel_time_s'], '.1f')} s" for x, y in pairs)
        verdict = AGREES if all(oks) and len(pairs) == 2 else PARTLY if any(oks) else DISAGREES
        claims.append(Claim("combined_tt_CD_vs_EF", sec, paper, ours, test, verdict))
    return claims


def evaluate_claims(access: Mapping[str, Any] | None,
                    combined: Mapping[str, Any] | None) -> list[Claim]:
    """Every claim of the paper's access and combined studies, tested on our summaries.

    Parameters
    ----------
    access : mapping or None
        The access study's ``summary.json`` (None: its claims are not tested).
    combined : mapping or None
        The combined study's ``summary.json`` (None: its claims are not tested).

    Returns
    -------
    list of Claim
        The access claims, then the combined ones.
    """
    return _access_claims(access) + _combined_claims(combined)
