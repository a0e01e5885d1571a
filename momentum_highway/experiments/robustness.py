"""``momentum-highway robustness``: the scheme where the paper stops.

Each robustness option (``scenarios.Robustness``: compliance, advice delay, message loss, mass
misreport, mass noise) is swept over a range on one scenario of the combined study (D, both
controls, by default), everything else at the paper's values.

Why the sweep is paired: every point of every sweep runs with the seeds of the base scenario
(run r has the seed of run r of D), so all points see the same demand, the same gate coins and
the same per-vehicle draws (a vehicle compliant at 0.5 is compliant at 0.75 too). Differences
along a sweep are then the option's effect, not another sample of traffic.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from momentum_highway._validation import check_positive_int
from momentum_highway.engines import check_engine, get_engine
from momentum_highway.experiments.gate_study import (
    check_run_memory,
    check_task_count,
    gate_settings,
    gate_task_config,
    one_run_per_process,
    run_gate_batch,
    run_gate_task,
)
from momentum_highway.experiments.pipeline import StudyPipeline, StudyRuns
from momentum_highway.experiments.summaries import mean_ci95, ok_records, ratio, sum_of
from momentum_highway.experiments.tasks import RunTask, derive_seed
from momentum_highway.physics import class_names
from momentum_highway.scenarios import Robustness

__all__ = ["IDEAL_POINT", "SWEEPS", "find_crossing", "point_scenario", "robustness_findings",
           "robustness_settings", "run_robustness", "summarise_sweeps"]

SWEEPS: Mapping[str, tuple[float, ...]] = {
    "compliance": (1.0, 0.75, 0.5, 0.25, 0.0),
    "advice_delay_s": (0.0, 1.0, 2.0, 4.0, 8.0),
    "message_loss": (0.0, 0.2, 0.5, 0.8),
    "mass_misreport": (0.0, 0.25, 0.5, 0.75, 1.0),
    "mass_noise": (0.0, 0.1, 0.3, 0.5),
}
"""Option -> values swept (SI units). The first value of each is the paper's ideal case."""

_METRICS = ("risk_self", "risk_other", "travel_time_s")


def point_name(option: str, value: float) -> str:
    """Folder-safe name of a sweep point, e.g. ``compliance=0.5``."""
    return f"{option}={value:g}"


IDEAL_POINT = "ideal"
"""The sweep point at which every option has its ideal value (the paper's case): one point, run
once and shared by every option's curve, not once per option."""


def point_scenario(option: str, value: float) -> str:
    """The scenario (folder) a sweep point runs as.

    Parameters
    ----------
    option : str
        A field of [`Robustness`][momentum_highway.scenarios.Robustness] (a key of
        [`SWEEPS`][momentum_highway.experiments.robustness.SWEEPS]).
    value : float
        Its value, SI units.

    Returns
    -------
    str
        [`IDEAL_POINT`][momentum_highway.experiments.robustness.IDEAL_POINT] where ``value``
        is the option's ideal value, else ``"<option>=<value>"`` (``%g``).

    Raises
    ------
    TypeError
        For an option that is not a field of ``Robustness``.
    ValueError
        For a value out of the option's range.

    Examples
    --------
    >>> point_scenario("compliance", 1.0), point_scenario("compliance", 0.5)
    ('ideal', 'compliance=0.5')
    """
    ideal = Robustness(**{option: float(value)}) == Robustness()
    return IDEAL_POINT if ideal else point_name(option, value)


def sweep_tasks(study: str, base: str, sweeps: Mapping[str, Sequence[float]], runs: int,
                duration: float | None, seed: int, engine: str) -> list[RunTask]:
    """One task per (sweep point, run), every point with the seeds of ``base``; the options'
    ideal values are one point, [`IDEAL_POINT`][momentum_highway.experiments.robustness.IDEAL_POINT]."""
    check_engine(engine)
    check_positive_int("runs", runs)
    for option, values in sweeps.items():
        if not values or len(set(values)) != len(values):
            raise ValueError(f"sweep {option}: give its values once each, at least one (got "
                             f"{list(values)!r})")
    points: dict[str, dict[str, float]] = {}
    for option, values in sweeps.items():
        for value in values:
            name = point_scenario(option, value)
            points.setdefault(name, {} if name == IDEAL_POINT else {option: value})
    check_task_count(runs * len(points), f"--runs {runs} x {len(points)} sweep points")
    tasks = []
    for name, overrides in points.items():
        config = gate_task_config(study, base, duration, None, overrides)
        check_run_memory([config], runs, engine)
        for run in range(runs):
            tasks.append(RunTask(study=study, scenario=name, run=run,
                                 seed=derive_seed(seed, base, run), config=config,
                                 engine=engine))
    return tasks


def robustness_settings(record: Mapping[str, Any]) -> dict[str, Any]:
    """The settings a robustness run was made with (one set per folder).

    The gate-study settings and the base scenario, but not the point's option value, which
    its folder names.

    Parameters
    ----------
    record : mapping
        A run's record (or a task in record form).

    Returns
    -------
    dict
        ``study``, ``engine``, ``duration``, ``warmup`` and ``base scenario``.
    """
    settings = {k: v for k, v in gate_settings(record).items() if k != "overrides"}
    settings["base scenario"] = (record.get("config") or {}).get("scenario")
    return settings


def summarise_sweeps(records: Sequence[Mapping[str, Any]],
                     sweeps: Mapping[str, Sequence[float]]) -> dict[str, list[dict[str, Any]]]:
    """Per option, one entry per value: risks and travel time with 95 % CIs over runs, and the
    composition of the admitted flow (counts pooled over runs).

    Parameters
    ----------
    records : sequence of mapping
        The run records of the command (only successful ones count).
    sweeps : mapping of str to sequence of float
        Option -> the values swept.

    Returns
    -------
    dict of str to list of dict
        Per option, per value: ``value``, ``runs``, ``risk_self``, ``risk_other`` (m/s * s)
        and ``travel_time_s`` (s), each with its ``_ci95`` (lower bound clipped at 0), and
        ``composition`` (class -> share of the admitted flow).
    """
    out: dict[str, list[dict[str, Any]]] = {}
    for option, values in sweeps.items():
        rows = []
        for value in values:
            runs = ok_records(records, point_scenario(option, value))
            entry: dict[str, Any] = {"value": float(value), "runs": len(runs)}
            for key in _METRICS:
                mean, ci = mean_ci95([r["scalars"].get(key) for r in runs], nonnegative=True)
                entry[key], entry[f"{key}_ci95"] = mean, ci
            names = [n for n in class_names(10) if runs and f"admitted_{n}" in runs[0]["scalars"]]
            admitted = {n: sum_of(runs, f"admitted_{n}") for n in names}
            total = sum(admitted.values())
            entry["composition"] = {n: ratio(a, total) for n, a in admitted.items()}
            rows.append(entry)
        out[option] = rows
    return out


def find_crossing(xs: Sequence[float], ys: Sequence[float | None], level: float
                  ) -> float | None:
    """The first x (linear interpolation) at which ys reaches ``level``; None if it never does.

    Parameters
    ----------
    xs : sequence of float
        The x values, in sweep order.
    ys : sequence of float or None
        One y per x; points where y is None are left out.
    level : float
        The level to reach.

    Returns
    -------
    float or None
        The x of the first segment that reaches ``level``.

    Raises
    ------
    ValueError
        When ``xs`` and ``ys`` differ in length.

    Examples
    --------
    >>> find_crossing([0.0, 1.0, 2.0], [0.0, None, 4.0], 1.0)
    0.5
    """
    pts = [(float(x), float(y)) for x, y in zip(xs, ys, strict=True) if y is not None]
    for (x0, y0), (x1, y1) in zip(pts, pts[1:], strict=False):
        if (y0 - level) * (y1 - level) <= 0 and y0 != y1:
            return x0 + (level - y0) * (x1 - x0) / (y1 - y0)
        if y0 == level:
            return x0
    return None


def _total(entry: Mapping[str, Any]) -> float | None:
    if entry.get("risk_self") is None or entry.get("risk_other") is None:
        return None
    return float(entry["risk_self"]) + float(entry["risk_other"])


def robustness_findings(summary: Mapping[str, Sequence[Mapping[str, Any]]],
                        uncontrolled_risk: float | None = None) -> dict[str, str]:
    """One sentence per option, from the sweep's numbers (None-safe).

    The total risk is ``risk_self + risk_other``. For ``mass_misreport`` the sentence gives
    class III's share of the admitted flow and where it doubles; for ``compliance``, with
    ``uncontrolled_risk``, the compliance down to which speed control keeps 80 % of its
    benefit; for the others the worst total risk along the sweep.

    Parameters
    ----------
    summary : mapping of str to sequence of mapping
        [`summarise_sweeps`][momentum_highway.experiments.robustness.summarise_sweeps]'s
        result; each option's first value is taken as its ideal case.
    uncontrolled_risk : float, optional
        Total risk without speed advice (the point ``compliance=0``), m/s * s.

    Returns
    -------
    dict of str to str
        Option -> its sentence.
    """
    def fmt(x: float | None, f: str = ".3f") -> str:
        return "n/a" if x is None else format(x, f)

    findings: dict[str, str] = {}
    for option, rows in summary.items():
        xs = [r["value"] for r in rows]
        totals = [_total(r) for r in rows]
        ideal = totals[0]
        if option == "mass_misreport":
            heavy = [(r["composition"] or {}).get("III") for r in rows]
            x2 = find_crossing(xs, heavy, 2 * heavy[0]) if heavy[0] else None
            doubling = ("undefined (no honest heavy vehicle was admitted in this sample)"
                        if not heavy[0] else fmt(x2, ".2f") if x2 is not None
                        else "none in the range swept")
            factor = Robustness().mass_misreport_factor
            findings[option] = (
                f"heavy vehicles (class III) make up {fmt(heavy[0], '.1%')} of the admitted flow "
                f"when every mass is declared honestly and {fmt(heavy[-1], '.1%')} when all of "
                f"them declare {factor:g} x their mass; their share doubles at a misreporting "
                f"share of {doubling}. "
                f"Total risk goes from {fmt(ideal)} to {fmt(totals[-1])} m/s·s.")
        elif option == "compliance" and uncontrolled_risk is not None and ideal is not None:
            # Benefit of speed control kept at compliance c: (R_uncontrolled - R(c)) /
            # (R_uncontrolled - R(1)); "most" = 80 %.
            gain = uncontrolled_risk - ideal
            kept = [None if t is None or gain <= 0 else (uncontrolled_risk - t) / gain
                    for t in totals]
            c80 = find_crossing(xs, kept, 0.8)
            findings[option] = (
                f"total risk {fmt(ideal)} m/s·s at full compliance, {fmt(totals[-1])} with "
                f"nobody following the advice (access control alone: {fmt(uncontrolled_risk)}); "
                f"speed control keeps 80 % of its benefit down to a compliance of "
                f"{fmt(c80, '.2f') if c80 is not None else 'below the range swept'}.")
        else:
            worst = max((t for t in totals if t is not None), default=None)
            at = xs[totals.index(worst)] if worst is not None else None
            findings[option] = (
                f"total risk {fmt(ideal)} m/s·s in the ideal case; worst {fmt(worst)} at "
                f"{option} = {fmt(at, 'g')} (x{fmt(ratio(worst, ideal) if worst else None, '.1f')})"
                f"; travel time {fmt(rows[0]['travel_time_s'], '.1f')} -> "
                f"{fmt(rows[-1]['travel_time_s'], '.1f')} s.")
    return findings


def run_robustness(out: str | Path, study: str = "combined", base: str = "D",
                   sweeps: Mapping[str, Sequence[float]] | None = None, runs: int = 3,
                   duration: float | None = 600.0, jobs: int | None = None, seed: int = 0,
                   engine: str = "highway", progress: bool = True,
                   scheduler: str | None = None) -> dict[str, Any]:
    """Sweep every option (or those in ``sweeps``) on ``base``; write summary, figure, findings.

    Every point runs with the seeds of ``base`` (paired). The uncontrolled reference for
    compliance (speed control off, same access control) is the point ``compliance=0``; when
    it is not swept, the finding says so. Writes ``runs/``, ``runs.csv``, ``summary.json``,
    ``robustness.png`` and ``manifest.json``.

    Parameters
    ----------
    out : str or pathlib.Path
        The result folder.
    study : str, default "combined"
        The gate study.
    base : str, default "D"
        The scenario every point varies.
    sweeps : mapping of str to sequence of float, optional
        Option -> values (SI units), options of
        [`SWEEPS`][momentum_highway.experiments.robustness.SWEEPS]; default ``SWEEPS``.
    runs : int, default 3
        Runs per point (>= 1).
    duration : float or None, default 600.0
        Length of a run, s; None: the preset's.
    jobs : int, optional
        Local worker processes (None: the cores available).
    seed : int, default 0
        The root seed.
    engine : str, default "highway"
        A registered engine.
    progress : bool, default True
        Show a progress bar.
    scheduler : str, optional
        A Dask scheduler address to run on (None: local processes).

    Returns
    -------
    dict
        The summary written to ``summary.json``: ``sweeps``
        ([`summarise_sweeps`][momentum_highway.experiments.robustness.summarise_sweeps]),
        ``findings``
        ([`robustness_findings`][momentum_highway.experiments.robustness.robustness_findings]),
        ``figures``, the settings and run counts, ``notes``.

    Raises
    ------
    ValueError
        For an unknown option, engine or scenario, values not given once each, a value out of
        range, runs that would not fit in memory, or a folder holding runs of other settings.
    """
    from momentum_highway.plots import plot_robustness

    out = Path(out)
    sweeps = dict(SWEEPS if sweeps is None else sweeps)
    unknown = sorted(set(sweeps) - set(SWEEPS))
    if unknown:
        raise ValueError(f"unknown robustness option(s) {unknown}; allowed: {list(SWEEPS)}")
    tasks = sweep_tasks(study, base, sweeps, runs, duration, seed, engine)
    eng = get_engine(engine)
    pipeline = StudyPipeline(
        out, tasks, run_gate_task, study=f"robustness/{study}", engine=engine, root_seed=seed,
        settings_of=robustness_settings,
        manifest_extra={"base_scenario": base, "sweeps": {k: list(v) for k, v in sweeps.items()}},
        jobs=jobs, progress=progress, desc=f"robustness ({engine})", batch_fn=run_gate_batch,
        batch_size=eng.batch_size, scheduler=scheduler,
        one_run_per_process=one_run_per_process(eng))

    def summarise(done: StudyRuns) -> dict[str, Any]:
        summary = summarise_sweeps(done.records, sweeps)
        no_advice = next((r for r in summary.get("compliance", []) if r["value"] == 0.0), None)
        findings = robustness_findings(summary, _total(no_advice) if no_advice else None)
        return {"study": study, "base_scenario": base, "engine": engine, "runs_per_point": runs,
                "root_seed": seed, "sweeps": summary, "findings": findings, "figures": [],
                "n_ok": done.result.n_ok, "n_failed": done.result.n_failed,
                "wall_time_s": None,
                "notes": {"pairing": f"every point runs with the seeds of scenario {base}",
                          "risk": "mean over runs of the per-run mean exceedance (m/s·s), 95 % "
                                  "t interval over runs",
                          "composition": "admitted counts pooled over runs"}}

    def figures(done: StudyRuns, doc: Mapping[str, Any]) -> list[Path]:
        return [plot_robustness(doc["sweeps"], out / "robustness.png",
                                title=f"{study} scenario {base}: robustness of the scheme")]

    return pipeline.execute(summarise, [figures])
