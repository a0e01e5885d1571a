"""``momentum-highway validate-engines``: engines side by side on the same presets and seeds.

Each engine runs the study into ``OUT/<engine>/`` (a normal, resumable study folder); run r
of a scenario has the same seed in every engine, so the gate process gives it the same
arrivals and the same coin per vehicle (common random numbers). Every number is then compared
with the first engine's (the reference) run by run: the paired difference variant -
reference and its 95 % t interval ([`paired_difference`][momentum_highway.statistics.paired_difference]). A difference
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

This module runs the studies and computes the table, criteria and claims; the markdown
(`momentum_highway.report.validation`) and the figure
(`momentum_highway.plots.validation`) lay out those values, and their names stay
importable from here.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from momentum_highway import catalogue
from momentum_highway._validation import split_list
from momentum_highway.actuation import SPEED_ACTUATIONS
from momentum_highway.engines import check_engine, get_engine
from momentum_highway.experiments.gate_study import parse_scenarios
from momentum_highway.experiments.runner import load_records, write_json_atomic
from momentum_highway.experiments.summaries import ok_records
from momentum_highway.physics import class_names
from momentum_highway.plots.validation import plot_validation
from momentum_highway.report.claims import TT_TOLERANCE
from momentum_highway.report.validation import (
    MATRIX_METRICS,
    PAPER_SETTING,
    claims_overview,
    render_validation_markdown,
    report_section,
)
from momentum_highway.scenarios import GATE_STUDIES, resolve_gate_setup
from momentum_highway.statistics import mean_ci95, paired_difference

__all__ = ["COMBINED_CLAIMS", "MATRIX_METRICS", "METRICS", "combined_claims",
           "parse_actuations", "parse_engines", "PAPER_SETTING", "claims_overview",
           "plot_validation", "render_markdown", "report_section", "run_validate_engines",
           "validation_table", "variant_label"]

_TRAFFIC = [(m.key, m.label, m.unit) for m in catalogue.family("traffic")]
"""(scalar key, label, unit) of the numbers only an engine with traffic has (the catalogue's
``traffic`` family); the gate numbers (admitted flow, shares and composition per class) are
added per study by metrics_for."""


def _gate_metrics(n_classes: int) -> list[tuple[str, str, str]]:
    """The catalogue's ``gate`` family, a measure kept only per class once per class."""
    out = []
    for m in catalogue.family("gate"):
        keys = [f"{m.key}_{n}" for n in class_names(n_classes)] if not m.pooled else [m.key]
        out += [(k, catalogue.label_of(k), m.unit) for k in keys]
    return out


def metrics_for(study: str) -> list[tuple[str, str, str]]:
    """The compared metrics of a study: gate numbers first, then traffic numbers."""
    first = next(iter(GATE_STUDIES[study]))
    n = len(resolve_gate_setup(study, first).access.class_boundaries) + 1
    return _gate_metrics(n) + _TRAFFIC


METRICS = {study: metrics_for(study) for study in GATE_STUDIES}
_TRAFFIC_KEYS = {k for k, _, _ in _TRAFFIC}


def parse_engines(value: str | Sequence[str], minimum: int = 2) -> list[str]:
    """``"highway,batch"`` -> checked engine names (at least ``minimum``, none twice).

    Parameters
    ----------
    value : str or sequence of str
        A comma list or a list of engine names.
    minimum : int, default 2
        The fewest engines accepted.

    Returns
    -------
    list of str

    Raises
    ------
    ValueError
        For an unknown engine, an empty item or one listed twice, or fewer than ``minimum``.
    """
    text = value if isinstance(value, str) else ",".join(map(str, value))
    names = split_list("--engines", text)
    for n in names:
        check_engine(n)
    if len(names) < minimum:
        need = "at least two engines" if minimum == 2 else f"at least {minimum} engine"
        raise ValueError(f"--engines needs {need}, comma separated (got {value!r})")
    return names


def parse_actuations(value: str | Sequence[str] | None) -> list[str] | None:
    """``"target,cap,hold"`` -> checked speed actuations (None: the study's own setting).

    Parameters
    ----------
    value : str or sequence of str or None
        A comma list or a list of modes of
        [`SPEED_ACTUATIONS`][momentum_highway.actuation.SPEED_ACTUATIONS].

    Returns
    -------
    list of str or None

    Raises
    ------
    ValueError
        For an unknown actuation, an empty item or one listed twice.
    """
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
    """``batch`` (the study's own actuation) or ``batch:cap``.

    Parameters
    ----------
    engine : str
        The engine's name.
    actuation : str or None
        The speed actuation; None: the study's own.

    Returns
    -------
    str
    """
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

    Runs are paired where both carry the same seed.

    Parameters
    ----------
    study : str
        ``"access"`` or ``"combined"`` (its metrics).
    engines : sequence of str
        The variants' labels (engine names, or ``engine:actuation``).
    records : mapping of str to sequence of mapping
        Label -> the run records of that variant.
    scenarios : sequence of str
        The scenarios compared.
    engine_of : mapping of str to str, optional
        Label -> engine (default: the label itself); traffic metrics of an engine without
        traffic are left empty.
    reference_of : mapping of str to str, optional
        Label -> the label it is compared with (default: every other label with the first).
    baseline_of : mapping of str to str, optional
        Label -> a second label to compare with (``vs_baseline``: its engine under the first
        actuation).

    Returns
    -------
    dict
        ``{scenario: {metric: {label, unit, engines: {label: {mean, ci95, runs}},
        vs_reference, vs_baseline}}}``; a comparison holds ``mean_a`` (the variant),
        ``mean_b`` (its partner), the runs, ``pairs``, ``difference`` (variant - partner)
        with its ``difference_ci95``, ``within_noise`` and ``ratio`` (None without traffic
        on both sides).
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
        # b - a with the partner as a: the difference is variant - partner, as stored ever
        # since; validation.json keeps "a" for the variant and "b" for its partner.
        d = paired_difference(_by_run(recs[other], name, key), _by_run(recs[e], name, key),
                              pairs)
        a, b = d["mean_b"], d["mean_a"]
        return {"mean_a": a, "mean_b": b, "runs_a": d["runs_b"], "runs_b": d["runs_a"],
                "pairs": d["pairs"], "difference": d["difference"],
                "difference_ci95": d["difference_ci95"], "within_noise": d["within_noise"],
                "ratio": a / b if a is not None and b not in (None, 0.0) else None}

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


COMBINED_CLAIMS: tuple[tuple[str, str, str], ...] = (
    ("access control alone cuts risk (C < A)", "C", "A"),
    ("speed control alone cuts risk (B < A)", "B", "A"),
    ("speed control cuts it more than access control (B < C)", "B", "C"),
    ("both controls beat access control alone (D < C)", "D", "C"),
    ("C beats E (access control beats cutting the demand)", "C", "E"),
    ("D beats F", "D", "F"),
)
"""The combined study's qualitative claims (paper Sec. IV-C): (name, lower, higher) of risk. "D
is lowest" is checked against every other scenario."""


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
    """Per variant with traffic and per risk, the verdict on each qualitative claim.

    Parameters
    ----------
    engines : sequence of str
        The variants' labels.
    table : mapping
        [`validation_table`][momentum_highway.experiments.validate.validation_table]'s result.
    engine_of : mapping of str to str, optional
        Label -> engine (default: the label itself).

    Returns
    -------
    dict
        ``{label: {"risk_self" | "risk_other": {claim: verdict}}}``, the claims of
        ``COMBINED_CLAIMS`` and "D is lowest"; a verdict is ``holds``, ``tie``,
        ``tie (reversed)``, ``fails`` or ``n/a``.
    """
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


TRAVEL_TIME_PAIRS: tuple[tuple[str, str], ...] = (("B", "A"), ("D", "C"), ("F", "E"))
"""The paper's claim 8 (Sec. IV-C): speed control does not lengthen travel times on the
protected road; (controlled scenario, its uncontrolled twin) and the tolerance, as in
``report.claims`` (a travel time "grows" only if it is more than 2 % longer)."""
TRAVEL_TIME_TOLERANCE = TT_TOLERANCE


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


def render_markdown(study: str, engines: Sequence[str], table: Mapping[str, Any],
                    criteria: Mapping[str, Any], runs: int, duration: float | None, *,
                    engine_of: Mapping[str, str] | None = None,
                    reference_of: Mapping[str, str] | None = None,
                    baseline_of: Mapping[str, str] | None = None,
                    overrides: Mapping[str, Any] | None = None) -> str:
    """``validation.md`` of a validation.

    The claims are judged here (they need the engines' capabilities), the text is laid out
    by ``report.validation.render_validation_markdown``.

    Parameters
    ----------
    study : str
        ``"access"`` or ``"combined"``.
    engines : sequence of str
        The variants' labels.
    table : mapping
        [`validation_table`][momentum_highway.experiments.validate.validation_table]'s result.
    criteria : mapping
        The agreement criteria per variant.
    runs : int
        Runs per scenario.
    duration : float or None
        Length of a run, s (None: the presets').
    engine_of : mapping of str to str, optional
        Label -> engine (default: the label itself).
    reference_of : mapping of str to str, optional
        Label -> the label it is compared with.
    baseline_of : mapping of str to str, optional
        Label -> its second comparison.
    overrides : mapping, optional
        The preset terms every run had.

    Returns
    -------
    str
        Markdown.
    """
    engine_of = dict(engine_of or {e: e for e in engines})
    claims = combined_claims(engines, table, engine_of) if study == "combined" else {}
    return render_validation_markdown(
        study, engines, table, criteria, runs, duration, claims=claims,
        travel_time_claims=travel_time_claims(list(claims), table) if claims else {},
        engine_of=engine_of, reference_of=reference_of, baseline_of=baseline_of,
        overrides=overrides)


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
    it is not run again, and its runs ``0 .. runs - 1`` of the scenarios count, paired with
    their partners in the other variants.

    Parameters
    ----------
    out : str or pathlib.Path
        The validation's folder.
    engines : sequence of str or str, default ("highway", "batch")
        Engine names (a comma list or a list); at least two, or one with several
        ``actuations``. The first is the reference.
    study : str, default "combined"
        ``"access"`` or ``"combined"``.
    scenarios : sequence of str or str, optional
        The study's scenarios; None: all.
    runs : int, default 10
        Runs per scenario and variant.
    duration : float, optional
        Length of a run, s; default the presets'.
    jobs : int, optional
        Local worker processes (None: the cores available).
    seed : int, default 0
        The root seed of every variant (runs are paired by seed).
    progress : bool, default True
        Show progress bars.
    scheduler : str, optional
        A Dask scheduler address.
    reuse : mapping of str to str or pathlib.Path, optional
        Variant label -> a finished study folder of it (see above).
    actuations : sequence of str or str, optional
        The speed actuations of the matrix (see above).
    overrides : mapping, optional
        Preset terms applied to every run.
    actuations_of : mapping of str to sequence of str, optional
        Engine -> the actuations it runs (see above).

    Returns
    -------
    dict
        What ``validation.json`` holds: the settings, the variants and their references,
        ``scenarios`` ([`validation_table`][momentum_highway.experiments.validate.validation_table]),
        ``criteria``, ``claims``, ``travel_time_claims``, the folders, figures and wall
        times.

    Raises
    ------
    ValueError
        For an unknown study, engine, actuation or scenario, too few engines, actuations
        given twice (``actuations`` and ``overrides``), ``actuations_of`` that is not a
        subset of the matrix, ``reuse`` of an unknown variant, a bad override, or anything a
        study refuses.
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
    # Exactly the runs of this command: a folder may hold more (an earlier, larger command).
    records = {e: [r for r in load_records(folders[e])
                   if r["scenario"] in names and r["run"] < runs] for e in labels}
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
        render_validation_markdown(study, labels, table, criteria, runs, duration,
                                   claims=claims, travel_time_claims=tt_claims,
                                   overrides=overrides, baseline_of=baseline_of, **kw),
        encoding="utf-8")
    return result
