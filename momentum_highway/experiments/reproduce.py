"""``momentum-highway reproduce``: every study of the paper, then ``report.md``.

Why two sizes: ``paper`` is what the paper ran (1000 runs x 1000 s per access scenario,
100 runs x 3600 s per combined scenario) on the batch engine, and beyond it the robustness
sweep and every speed actuation at the combined study's size, and the engine matrix; ``quick``
is a few short runs of the paper's studies on the highway-env engine itself that still show
every effect the paper claims (with wide intervals), and the robustness sweep at 10 runs x
600 s per point on the batch engine. Each stage's wall time is written to ``reproduce.json``
(``stages.<name>.wall_time_s``). Before a ``paper`` run the expected wall time is printed
from a short calibration run, so nobody starts a day-long job by accident. Every study resumes
through the runner: rerunning the same command after an interruption only runs what is missing.
"""

from __future__ import annotations

import copy
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from momentum_highway.engines import check_engine, get_engine
from momentum_highway.experiments.runner import write_json_atomic
from momentum_highway.scenarios import ACCESS_SCENARIOS, COMBINED_SCENARIOS, resolve_gate_setup

__all__ = ["DEFAULT_ENGINE", "SIZES", "estimate_wall_time", "reproduce"]

_KRAUSS_ACTS: Mapping[str, list[str]] = {"sumo-krauss": ["cap", "hold"]}
"""Krauss's desired speed is its speed bound (no free-road approach as in the IDM), so its
``target`` is ``cap`` by construction (engines.sumo_actuation): the matrix runs it once."""

SIZES: Mapping[str, Mapping[str, Any]] = {
    "quick": {
        "access": {"scenarios": ["A", "B", "C"], "runs": 6, "duration": 400.0},
        "combined": {"scenarios": list("ABCDEF"), "runs": 3, "duration": 600.0},
        # The gate-level engine runs the access study at the paper's size in seconds: the
        # baseline of how much of each access number is the controller and how much traffic.
        "access_gate": {"scenarios": ["A", "B", "C"], "runs": ACCESS_SCENARIOS["A"].paper_runs,
                        "duration": ACCESS_SCENARIOS["A"].duration},
        # Every robustness option swept on combined D (paired seeds), beyond the paper, on the
        # batch engine (unless --engine is given), where it takes a minute or two; on the
        # highway engine 2 runs per point took 629 s.
        "robustness": {"runs": 10, "duration": 600.0, "engine": "batch"},
        # The combined study again on the other engines (those installed) and under every
        # speed actuation (the matrix), paired with the size's own combined runs: do the
        # paper's conclusions hold in every simulator, and which depend on the actuation?
        # (The size's highway runs take part with their own actuation, target; the other
        # engines run every actuation, in seconds per run.)
        "engines": {"engines": ["highway", "batch", "sumo", "sumo-krauss"], "runs": 3,
                    "actuations": ["target", "cap", "hold"],
                    "actuations_of": {"sumo": ["target", "cap"], **_KRAUSS_ACTS}},
        "overtake": True,
        "curves": True,
    },
    "paper": {
        "access": {"scenarios": ["A", "B", "C"], "runs": ACCESS_SCENARIOS["A"].paper_runs,
                   "duration": ACCESS_SCENARIOS["A"].duration},
        "combined": {"scenarios": list("ABCDEF"), "runs": COMBINED_SCENARIOS["A"].paper_runs,
                     "duration": COMBINED_SCENARIOS["A"].duration},
        "access_gate": {"scenarios": ["A", "B", "C"], "runs": ACCESS_SCENARIOS["A"].paper_runs,
                        "duration": ACCESS_SCENARIOS["A"].duration},
        # Beyond the paper, at the combined study's own size (100 runs x 3600 s per point,
        # paired with its seeds): with the compiled batch frame the whole sweep takes about
        # as long as the combined study did before it.
        "robustness": {"runs": COMBINED_SCENARIOS["A"].paper_runs,
                       "duration": COMBINED_SCENARIOS["A"].duration, "engine": "batch"},
        # The combined study under every speed actuation at its full size on the batch
        # engine (its ``target`` runs are the study's own): which conclusions depend on how
        # v* acts, with the study's intervals.
        "actuations": {"engine": "batch", "actuations": ["target", "cap", "hold"]},
        # The engine matrix at 6 runs x 600 s per variant, for the same budget (SUMO's IDM at
        # 0.2 s steps costs about 15 s per simulated hour; six short runs give tighter
        # intervals than three long ones at that cost). ``validate-engines`` gives the 6 x
        # 1800 s matrix at which issue 15's agreement criteria were measured. SUMO's IDM runs
        # target and cap (the actuations the engines disagreed under); hold, the authors'
        # setting, runs where they ran it, on Krauss.
        "engines": {"engines": ["batch", "sumo", "sumo-krauss"], "runs": 6, "duration": 600.0,
                    "actuations": ["target", "cap", "hold"],
                    "actuations_of": {"sumo": ["target", "cap"], **_KRAUSS_ACTS}},
        "overtake": True,
        "curves": True,
    },
}
"""The sizes of ``reproduce``: ``size -> study -> settings`` (scenarios, runs, duration in s),
``quick`` for a check and ``paper`` for the paper's numbers of runs.
"""

DEFAULT_ENGINE: Mapping[str, str] = {"quick": "highway", "paper": "batch"}
"""The engine of each size when none is given: the paper's run counts take minutes on the batch
engine and about 12 hours on the highway engine (same model; see validate-engines)."""

_CALIBRATION_S = 200.0


def _cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _calibrate(seed: int, engine: str) -> dict[str, float]:
    """Wall seconds per simulated run-second of a dense and a light scenario of each study.

    An engine that steps runs together is timed on one full batch (its cost per run falls
    with the batch), others on one run.
    """
    eng = get_engine(engine)
    batch = max(1, int(eng.batch_size))
    rates = {}
    for study, name in (("access", "C"), ("access", "A"), ("combined", "A"), ("combined", "D")):
        setup = resolve_gate_setup(study, name, duration=_CALIBRATION_S, warmup=0.0)
        t0 = time.perf_counter()
        eng.run_gate_batch([setup] * batch, [seed + k for k in range(batch)])
        rates[f"{study}/{name}"] = (time.perf_counter() - t0) / _CALIBRATION_S / batch
    return rates


def estimate_wall_time(sizes: Mapping[str, Any], jobs: int | None,
                       rates: Mapping[str, float]) -> dict[str, float]:
    """Expected wall seconds per study: simulated seconds x calibrated rate / parallel workers.

    Scenarios are matched to the calibration run they resemble in traffic density: access A
    to access A, B and C to C; combined A and B (full demand on the road) to A, the others
    (about r on the road) to D. The first 200 s of a run include filling the road, so the
    estimate leans low for long runs; it is a planning figure, not a promise.

    Parameters
    ----------
    sizes : mapping
        A size's plan (as in [`SIZES`][momentum_highway.experiments.reproduce.SIZES]); its
        ``access`` and ``combined`` entries (``scenarios``, ``runs``, ``duration`` in s) are
        estimated, the other studies are not.
    jobs : int or None
        Worker processes asked for (None: the cores available); at most the cores count.
    rates : mapping of str to float
        Calibrated wall seconds per simulated run-second, keys ``access/A``, ``access/C``,
        ``combined/A``, ``combined/D``.

    Returns
    -------
    dict of str to float
        Wall seconds of ``access`` and ``combined`` (those planned) and their ``total``.

    Examples
    --------
    >>> plan = {"access": {"scenarios": ["A", "C"], "runs": 10, "duration": 100.0}}
    >>> rates = {"access/A": 0.001, "access/C": 0.002}
    >>> estimate_wall_time(plan, 1, rates)
    {'access': 3.0, 'total': 3.0}
    """
    workers = max(1, min(jobs or _cores(), _cores()))
    out = {}
    acc = sizes.get("access")
    if acc:
        sim = sum(acc["runs"] * acc["duration"] * rates["access/" + ("A" if n == "A" else "C")]
                  for n in acc["scenarios"])
        out["access"] = sim / workers
    comb = sizes.get("combined")
    if comb:
        sim = sum(comb["runs"] * comb["duration"]
                  * rates["combined/" + ("A" if n in ("A", "B") else "D")]
                  for n in comb["scenarios"])
        out["combined"] = sim / workers
    out["total"] = sum(out.values())
    return out


def _installed(engine: str) -> bool:
    """Whether ``engine`` can run here (its optional extra installed)."""
    from momentum_highway.engines import EngineUnavailable

    try:
        get_engine(engine)
    except EngineUnavailable:
        return False
    return True


def _hms(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h} h {m:02d} min" if h else f"{m} min {s:02d} s"


def reproduce(out: str | os.PathLike, size: str = "quick", jobs: int | None = None,
              seed: int = 0, engine: str | None = None,
              sizes: Mapping[str, Any] | None = None, progress: bool = True,
              calibrate: bool | None = None, scheduler: str | None = None) -> dict[str, Any]:
    """Run the overtake grid, injury curves, access and combined studies, then the report.

    Also, as the size plans them, the access study on the gate-level engine, the robustness
    sweep and the combined study on the other installed engines and speed actuations. Each
    study goes into its own folder under ``out`` and resumes; ``report.md`` comes last.

    Parameters
    ----------
    out : str or os.PathLike
        The folder of the whole reproduction (created).
    size : str, default "quick"
        A key of [`SIZES`][momentum_highway.experiments.reproduce.SIZES]: ``quick`` or
        ``paper``.
    jobs : int, optional
        Local worker processes (None: the cores available).
    seed : int, default 0
        The root seed of every study.
    engine : str, optional
        The engine of every study; default the size's
        ([`DEFAULT_ENGINE`][momentum_highway.experiments.reproduce.DEFAULT_ENGINE]; the
        robustness sweep then keeps its own).
    sizes : mapping, optional
        Overrides parts of the chosen size (e.g. in tests: ``{"access": {"runs": 2,
        "duration": 200, "scenarios": ["A", "C"]}, "overtake": False}``).
    progress : bool, default True
        Show progress bars.
    calibrate : bool, optional
        Measure short runs and print the expected wall time first; default only for
        ``paper``.
    scheduler : str, optional
        A Dask scheduler address; every study's runs go to that cluster (the calibration,
        curves and report stay local).

    Returns
    -------
    dict
        What it also writes to ``out/reproduce.json``: the size, seed, jobs, engine, the plan,
        each stage's wall time, the calibration (if any), ``wall_time_s``, ``report`` and
        ``figures``.

    Raises
    ------
    ValueError
        For an unknown size or engine, or anything a study refuses.
    """
    from momentum_highway.experiments.access import run_access_study
    from momentum_highway.experiments.combined import run_combined_study
    from momentum_highway.report import build_report

    if size not in SIZES:
        raise ValueError(f"unknown size {size!r}; allowed: {', '.join(SIZES)}")
    engine_given = engine is not None
    engine = check_engine(engine or DEFAULT_ENGINE[size])
    plan = copy.deepcopy(dict(SIZES[size]))
    for key, value in (sizes or {}).items():
        if isinstance(value, Mapping) and isinstance(plan.get(key), Mapping):
            plan[key] = {**plan[key], **value}
        else:
            plan[key] = value
    base = Path(out)
    base.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    meta: dict[str, Any] = {"size": size if not sizes else f"{size} (with overrides)",
                            "seed": int(seed), "jobs": jobs or _cores(), "engine": engine,
                            "sizes": plan, "stages": {}}

    if calibrate if calibrate is not None else size == "paper":
        print(f"calibrating ({engine} engine, 4 short runs of 200 s) ...", flush=True)
        rates = _calibrate(seed, engine)
        est = estimate_wall_time(plan, jobs, rates)
        meta["calibration_s_per_sim_s"] = rates
        meta["estimated_wall_time_s"] = est
        print(f"expected wall time with {min(jobs or _cores(), _cores())} worker(s): "
              f"access {_hms(est.get('access', 0))}, combined {_hms(est.get('combined', 0))}, "
              f"total about {_hms(est['total'])}, a low estimate (the first 200 s of a run "
              "are its cheapest); the robustness sweep and the engine matrix come on top and "
              "are not estimated. "
              "Interrupt any time; rerunning the same command resumes.", flush=True)

    def stage(name: str, fn) -> Any:
        t0 = time.perf_counter()
        print(f"== {name} -> {base / name}", flush=True)
        result = fn()
        meta["stages"][name] = {"wall_time_s": time.perf_counter() - t0}
        write_json_atomic(meta, base / "reproduce.json")
        return result

    if plan.get("overtake"):
        stage("overtake", lambda: _overtake(base / "overtake", seed, jobs, progress,
                                            scheduler))
    if plan.get("curves"):
        from momentum_highway.experiments.curves import run_curves

        stage("curves", lambda: run_curves(base / "curves"))
    acc = plan.get("access")
    if acc:
        stage("access", lambda: run_access_study(
            base / "access", acc["scenarios"], runs=int(acc["runs"]),
            duration=float(acc["duration"]), jobs=jobs, seed=seed, engine=engine,
            scheduler=scheduler, progress=progress, render_frame=acc.get("render_frame", True)))
    gate = plan.get("access_gate")
    if gate and engine != "gate":
        stage("access_gate", lambda: run_access_study(
            base / "access_gate", gate["scenarios"], runs=int(gate["runs"]),
            duration=float(gate["duration"]), jobs=jobs, seed=seed, engine="gate",
            scheduler=scheduler, progress=progress, render_frame=False))
    comb = plan.get("combined")
    if comb:
        stage("combined", lambda: run_combined_study(
            base / "combined", comb["scenarios"], runs=int(comb["runs"]),
            duration=float(comb["duration"]), jobs=jobs, seed=seed, engine=engine,
            scheduler=scheduler, progress=progress, render_frame=comb.get("render_frame", True)))
    rob = plan.get("robustness")
    if rob:
        from momentum_highway.experiments.robustness import SWEEPS, run_robustness

        sweeps = {o: SWEEPS[o] for o in rob.get("options", SWEEPS)}
        # The size's own engine for the sweep, unless the caller chose one for everything.
        rob_engine = engine if engine_given else check_engine(rob.get("engine", engine))
        stage("robustness", lambda: run_robustness(
            base / "robustness", sweeps=sweeps, runs=int(rob["runs"]),
            duration=float(rob["duration"]), jobs=jobs, seed=seed, engine=rob_engine,
            scheduler=scheduler, progress=progress))
    acts = plan.get("actuations")
    if acts and comb:
        stage("actuations", lambda: _actuation_matrix(base, engine, acts, comb, jobs, seed,
                                                      progress, scheduler))
    cross = plan.get("engines")
    if cross and comb:
        stage("engines", lambda: _engine_matrix(base, engine, cross, comb, jobs, seed,
                                                progress, scheduler))
    meta["wall_time_s"] = time.perf_counter() - t_start
    write_json_atomic(meta, base / "reproduce.json")
    report = build_report(base)
    meta["report"] = str(report)
    meta["figures"] = sorted(str(p.relative_to(base)) for p in base.rglob("*.png")
                             if "runs" not in p.parts)
    write_json_atomic(meta, base / "reproduce.json")
    return meta


def _engine_matrix(base: Path, engine: str, cross: Mapping[str, Any], comb: Mapping[str, Any],
                   jobs: int | None, seed: int, progress: bool,
                   scheduler: str | None) -> dict[str, Any] | None:
    """The combined study on every installed engine x speed actuation (``engines/``).

    The first engine listed (the size's engine first if it is listed) is the reference.
    When the size's engine is in the matrix and the matrix has the study's duration (no
    ``duration`` of its own), its first actuation is the size's own combined runs (the
    studies' default actuation, ``target``); if it is in ``full_size`` its other actuations
    run at the study's size too (``engines/<engine>/<actuation>``, reused, so their claims
    have the study's intervals), else it takes part with that one actuation only. Every other
    variant runs ``runs`` runs of ``duration`` (default: the study's); ``actuations_of``
    limits an engine to some actuations. All are paired by seed.
    """
    from momentum_highway.actuation import DEFAULT_SPEED_ACTUATION
    from momentum_highway.experiments.combined import run_combined_study
    from momentum_highway.experiments.validate import run_validate_engines, variant_label

    listed = [e for e in cross["engines"] if _installed(e)]
    engines = [engine, *(e for e in listed if e != engine)] if engine in listed else listed
    actuations = list(cross.get("actuations") or [DEFAULT_SPEED_ACTUATION])
    if not engines or (len(engines) < 2 and len(actuations) < 2):
        return None
    if actuations[0] != DEFAULT_SPEED_ACTUATION:
        raise ValueError(f"the matrix's first actuation must be the studies' own "
                         f"({DEFAULT_SPEED_ACTUATION!r}), got {actuations[0]!r}")
    out = base / "engines"
    duration = float(cross.get("duration", comb["duration"]))
    # The size's own runs take part only if they have the matrix's duration.
    own = engine in listed and duration == float(comb["duration"])
    full_size = cross.get("full_size", ()) if own else ()
    reuse = {}
    if own:
        reuse[variant_label(engine, actuations[0])] = base / "combined"
    for act in actuations[1:] if engine in full_size else []:
        if engine in listed:
            folder = out / engine / act
            run_combined_study(folder, comb["scenarios"], runs=int(comb["runs"]),
                               duration=float(comb["duration"]), jobs=jobs, seed=seed,
                               engine=engine, scheduler=scheduler, progress=progress,
                               render_frame=False, overrides={"speed_actuation": act})
            reuse[variant_label(engine, act)] = folder
    only = {e: [a for a in acts if a in actuations]
            for e, acts in cross.get("actuations_of", {}).items() if e in listed}
    only = {e: acts for e, acts in only.items() if acts}
    if own and engine not in full_size:
        only[engine] = actuations[:1]
    return run_validate_engines(
        out, engines, "combined", comb["scenarios"],
        runs=int(cross["runs"]) if not own else min(int(cross["runs"]), int(comb["runs"])),
        duration=duration,
        jobs=jobs, seed=seed, progress=progress, scheduler=scheduler, reuse=reuse,
        actuations=actuations, actuations_of=only)


def _actuation_matrix(base: Path, engine: str, acts: Mapping[str, Any],
                      comb: Mapping[str, Any], jobs: int | None, seed: int, progress: bool,
                      scheduler: str | None) -> dict[str, Any]:
    """The combined study at its own size under every speed actuation (``actuations/``).

    One engine (``acts["engine"]``, default the size's), every actuation of
    ``acts["actuations"]`` (the first must be the studies' own, ``target``), the combined
    study's scenarios, runs and duration, paired by seed; when the engine is the size's,
    its first actuation is the size's own combined runs (reused, not run again).
    """
    from momentum_highway.actuation import DEFAULT_SPEED_ACTUATION
    from momentum_highway.experiments.validate import run_validate_engines, variant_label

    eng = check_engine(acts.get("engine", engine))
    actuations = list(acts["actuations"])
    if actuations[0] != DEFAULT_SPEED_ACTUATION:
        raise ValueError(f"actuations must start with the studies' own "
                         f"({DEFAULT_SPEED_ACTUATION!r}), got {actuations[0]!r}")
    reuse = {variant_label(eng, actuations[0]): base / "combined"} if eng == engine else {}
    return run_validate_engines(
        base / "actuations", [eng], "combined", comb["scenarios"], runs=int(comb["runs"]),
        duration=float(comb["duration"]), jobs=jobs, seed=seed, progress=progress,
        scheduler=scheduler, reuse=reuse, actuations=actuations)


def _overtake(out: Path, seed: int, jobs: int | None, progress: bool,
              scheduler: str | None = None) -> dict[str, Any]:
    """The 3 x 3 overtake grid with speed control and the paper's Fig. 11 (as ``overtake --all``)."""
    from momentum_highway.experiments.overtake import run_grid
    from momentum_highway.plots import plot_overtake_grid

    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = run_grid(True, seed=seed, out=out, jobs=jobs, progress=progress,
                       scheduler=scheduler)
    fig = plot_overtake_grid(results, out / "overtake_grid.png")
    summary = {"scenes": {f"{lead}/{fol}": r["summary"] for (lead, fol), r in results.items()},
               "figures": [fig.name], "wall_time_s": time.perf_counter() - t0}
    write_json_atomic(summary, out / "summary.json")
    return summary
