"""The overtake case study (paper Sec. III-C): one scene, or the 3 x 3 grid.

A scene is an [`OvertakeScenario`][momentum_highway.scenarios.OvertakeScenario] (the preset with a leader,
a follower and overrides in SI units) run by an engine behind the contract; the grid goes
through the Monte Carlo runner like the other studies (one task per scene, written
atomically, resumable, in worker processes).
"""

from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway._validation import as_positive, as_scalar, check_bool, check_choice
from momentum_highway.engines import OvertakeEpisode, check_engine, get_engine
from momentum_highway.envs.overtake import OvertakeEnv, check_trace_memory
from momentum_highway.experiments.runner import (
    RunResult,
    RunTask,
    make_tasks,
    run_experiment,
)
from momentum_highway.metrics import THRESHOLD_TOLERANCE, threshold_times
from momentum_highway.physics import closing_speed_cap
from momentum_highway.scenarios import OVERTAKE_PRESET, OvertakeScenario
from momentum_highway.units import to_kmh
from momentum_highway.vehicles import OVERTAKE_FOLLOWERS, OVERTAKE_LEADERS

__all__ = ["FOLLOWERS", "LEADERS", "SAFETY_KEYS", "expected_reference_speed", "overtake_scenario",
           "run_grid", "run_overtake", "run_overtake_task", "summarise_episode"]

SAFETY_KEYS = tuple(f"{stat}_{role}{unit}" for role in ("follower", "leader")
                    for stat, unit in (("min_ttc", "_s"), ("max_drac", ""), ("tet", "_s"),
                                       ("conflicts", "")))
"""Surrogate safety measures of a scene's summary, per role (``OvertakeEnv.safety_summary``)."""

LEADERS = ("hgv", "motorcycle", "stranded")
"""The overtake study's leaders, in the order of the paper's figure."""
FOLLOWERS = ("motorcycle", "car", "hgv")
"""The overtake study's followers, lightest first."""
_SPEED_KEYS = ("dv_self_max", "dv_other_max", "radius")
_SCENE_KEYS = ("duration", "v_max", "v_min", "road_length")


def overtake_scenario(leader: str = "hgv", follower: str = "car", speed_control: bool = True,
                      overrides: Mapping[str, Any] | None = None) -> OvertakeScenario:
    """The overtake preset for one pair, with overrides.

    Parameters
    ----------
    leader : str, default "hgv"
        A key of [`OVERTAKE_LEADERS`][momentum_highway.vehicles.OVERTAKE_LEADERS].
    follower : str, default "car"
        A key of [`OVERTAKE_FOLLOWERS`][momentum_highway.vehicles.OVERTAKE_FOLLOWERS].
    speed_control : bool, default True
        Whether the momentum speed controller advises the follower.
    overrides : mapping of str to float, optional
        SI units: ``duration`` (s), ``v_max``, ``v_min`` (m/s), ``road_length`` (m),
        ``dv_self_max``, ``dv_other_max`` (m/s), ``radius`` (m); a None value is ignored.

    Returns
    -------
    OvertakeScenario
        [`OVERTAKE_PRESET`][momentum_highway.scenarios.OVERTAKE_PRESET] with the pair and
        the overrides.

    Raises
    ------
    ValueError
        For an unknown leader, follower or override, a value that is not > 0 (``v_min``:
        checked by the scenario and the env), a duration shorter than one control period, or
        a trace that would not fit in memory.

    Examples
    --------
    >>> overtake_scenario("stranded", "motorcycle", overrides={"duration": 40.0}).duration
    40.0
    """
    check_choice("leader", leader, OVERTAKE_LEADERS)
    check_choice("follower", follower, OVERTAKE_FOLLOWERS)
    overrides = {k: v for k, v in dict(overrides or {}).items() if v is not None}
    unknown = sorted(set(overrides) - set(_SPEED_KEYS) - set(_SCENE_KEYS))
    if unknown:
        raise ValueError(f"unknown overtake override(s) {unknown}; allowed: "
                         f"{list(_SCENE_KEYS + _SPEED_KEYS)}")
    for key, value in overrides.items():
        if key != "v_min":  # the only number that may be zero; the env checks its range
            as_positive(key, value)
    speed = OVERTAKE_PRESET.speed.with_(**{k: as_scalar(k, overrides[k]) for k in _SPEED_KEYS
                                           if k in overrides})
    scene = {k: as_scalar(k, overrides[k]) for k in _SCENE_KEYS if k in overrides}
    duration = scene.get("duration", OVERTAKE_PRESET.duration)
    # One control period at least: v* is set once per period, the summary needs a sample.
    if duration < speed.period:
        raise ValueError(f"duration must be at least one control period ({speed.period:g} s) "
                         f"(got {duration:g} s)")
    check_trace_memory(duration, OvertakeEnv.default_config()["simulation_frequency"])
    return dataclasses.replace(OVERTAKE_PRESET, leader=leader, follower=follower,
                               speed_control=check_bool("speed_control", speed_control),
                               speed=speed, **scene)


def expected_reference_speed(leader: str, follower: str, params: Mapping[str, float]) -> float:
    """``v*`` of the paper's formula for this pair (m/s): the plateau the follower should hold.

    Parameters
    ----------
    leader : str
        A key of [`OVERTAKE_LEADERS`][momentum_highway.vehicles.OVERTAKE_LEADERS] (its kind
        and speed).
    follower : str
        A key of [`OVERTAKE_FOLLOWERS`][momentum_highway.vehicles.OVERTAKE_FOLLOWERS].
    params : mapping of str to float
        ``dv_self_max``, ``dv_other_max``, ``v_max`` and ``v_min``, m/s.

    Returns
    -------
    float
        ``max(v_min, min(v_max_follower, leader speed + r_ij))``, m/s
        ([`reference_speed`][momentum_highway.physics.reference_speed]).

    Raises
    ------
    KeyError
        For an unknown leader or follower, or a missing parameter.

    Examples
    --------
    >>> from momentum_highway.scenarios import OVERTAKE_PRESET as p
    >>> from momentum_highway.units import to_kmh
    >>> v = expected_reference_speed("hgv", "car", {"dv_self_max": p.speed.dv_self_max,
    ...     "dv_other_max": p.speed.dv_other_max, "v_max": p.v_max, "v_min": p.v_min})
    >>> round(to_kmh(v), 1)
    86.1
    """
    lead_kind, lead_speed = OVERTAKE_LEADERS[leader]
    f_kind = OVERTAKE_FOLLOWERS[follower]
    cap = closing_speed_cap(f_kind.mass, lead_kind.mass, params["dv_self_max"],
                            params["dv_other_max"])
    v_max = min(f_kind.v_max, params["v_max"])
    return float(max(params["v_min"], min(v_max, lead_speed + cap)))


def summarise_trace(trace: Mapping[str, np.ndarray], params: Mapping[str, float], leader: str,
                    follower: str) -> dict[str, Any]:
    t, v, gap = trace["t"], trace["speed"], trace["gap"]
    ds, do = trace["dv_self"], trace["dv_other"]
    in_range = (gap > 0) & (gap <= params["radius"])
    alongside = (gap > 0.0) & (gap < 50.0)  # the last 50 m before passing the leader
    t_notice = float(t[in_range][0]) if in_range.any() else None
    passed = gap < -20.0
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    self_over, self_cap = threshold_times(ds, params["dv_self_max"], dt)
    other_over, other_cap = threshold_times(do, params["dv_other_max"], dt)
    return {
        "leader": leader,
        "follower": follower,
        "expected_reference_kmh": to_kmh(expected_reference_speed(leader, follower, params)),
        "speed_at_notice_kmh": float(to_kmh(v[in_range][0])) if in_range.any() else None,
        "speed_alongside_kmh": float(to_kmh(np.mean(v[alongside]))) if alongside.any() else None,
        "min_speed_kmh": float(to_kmh(v.min())),
        "max_dv_self_kmh": float(to_kmh(ds.max())),
        "max_dv_other_kmh": float(to_kmh(do.max())),
        # Over: beyond the threshold by more than THRESHOLD_TOLERANCE; at cap: within it.
        "time_dv_self_over_s": self_over,
        "time_dv_other_over_s": other_over,
        "time_dv_self_at_cap_s": self_cap,
        "time_dv_other_at_cap_s": other_cap,
        "threshold_tolerance_kmh": to_kmh(THRESHOLD_TOLERANCE),
        "t_notice_s": t_notice,
        "t_passed_s": float(t[passed][0]) if passed.any() else None,
        "dv_self_max_kmh": to_kmh(params["dv_self_max"]),
        "dv_other_max_kmh": to_kmh(params["dv_other_max"]),
    }


def summarise_episode(episode: OvertakeEpisode, scenario: OvertakeScenario) -> dict[str, Any]:
    """The scene's summary (keys in the README), from the episode alone.

    Parameters
    ----------
    episode : OvertakeEpisode
        What the engine returned
        ([`OvertakeEpisode`][momentum_highway.engines.base.OvertakeEpisode]).
    scenario : OvertakeScenario
        The scene it ran.

    Returns
    -------
    dict
        Speeds in km/h (at notice, alongside, minimum, the expected ``v*``), the largest
        speed changes (km/h) and the time above and at each threshold (s), when the leader
        was noticed and passed (s), ``overtaken``, ``crashed``, ``risk_self`` /
        ``risk_other`` (m/s * s), ``video``, ``engine`` and the surrogate safety measures
        of [`SAFETY_KEYS`][momentum_highway.experiments.overtake.SAFETY_KEYS] (None where the
        engine computes none).
    """
    summary = summarise_trace(episode.trace, episode.params, scenario.leader, scenario.follower)
    summary.update({
        "speed_control": bool(scenario.speed_control),
        "overtaken": bool(episode.overtaken),
        "crashed": bool(episode.crashed),
        "risk_self": float(episode.risk_self),
        "risk_other": float(episode.risk_other),
        "video": str(episode.video) if episode.video else None,
        "engine": episode.engine,
    })
    # Surrogate safety measures per role (None: the engine computes none, or never closing).
    for key in SAFETY_KEYS:
        summary[key] = episode.extra.get(key)
    return summary


def run_overtake(leader: str = "hgv", follower: str = "car", speed_control: bool = True, *,
                 video: str | Path | None = None, seed: int = 0,
                 config: Mapping[str, Any] | None = None, engine: str = "highway",
                 trajectories: str | Path | None = None) -> dict:
    """Run one overtake scene (paper Sec. III-C).

    Parameters
    ----------
    leader : str, default "hgv"
        A key of [`OVERTAKE_LEADERS`][momentum_highway.vehicles.OVERTAKE_LEADERS].
    follower : str, default "car"
        A key of [`OVERTAKE_FOLLOWERS`][momentum_highway.vehicles.OVERTAKE_FOLLOWERS].
    speed_control : bool, default True
        Whether the momentum speed controller advises the follower.
    video : str or pathlib.Path, optional
        Render every simulation frame off-screen into this file.
    seed : int, default 0
        The scene's seed (>= 0).
    config : mapping of str to float, optional
        Overrides of the preset, SI units (see
        [`overtake_scenario`][momentum_highway.experiments.overtake.overtake_scenario]).
    engine : str, default "highway"
        A registered engine that runs the overtake scene.
    trajectories : str or pathlib.Path, optional
        A ``.npz`` path: the scene's trajectory table is written there.

    Returns
    -------
    dict
        ``{"trace": arrays per simulation frame, "summary":
        [`summarise_episode`][momentum_highway.experiments.overtake.summarise_episode]'s}``.

    Raises
    ------
    ValueError
        For an unknown pair, engine or override, a bad seed, or ``trajectories`` with an
        engine that records none for this scene.
    """
    scenario = overtake_scenario(leader, follower, speed_control, config)
    eng = get_engine(check_engine(engine))
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0 (got {seed!r})")
    if trajectories is not None and not eng.overtake_trajectories:
        # An engine may record the gate studies' trajectories but not the overtake's.
        raise ValueError(f"--trajectories: engine {engine!r} records no overtake trajectories")
    episode = eng.run_overtake(scenario, seed, video=video, trajectories=trajectories)
    return {"trace": episode.trace, "summary": summarise_episode(episode, scenario)}


def run_overtake_task(task: RunTask) -> RunResult:
    """Run function of the overtake grid: one scene; the trace is the run's series.

    Parameters
    ----------
    task : RunTask
        Its config holds ``leader``, ``follower``, ``speed_control`` and, where given,
        ``overrides``, ``video``, ``trajectories``.

    Returns
    -------
    RunResult
        The scene's summary as scalars, its trace as series.
    """
    cfg = task.config
    video = cfg.get("video")
    result = run_overtake(cfg["leader"], cfg["follower"], cfg["speed_control"], video=video,
                          seed=task.seed, config=cfg.get("overrides"), engine=task.engine,
                          trajectories=cfg.get("trajectories"))
    return RunResult(scalars=result["summary"], series=result["trace"])


def run_grid(speed_control: bool = True, *, video_dir: str | Path | None = None,
             seed: int = 0, config: Mapping[str, Any] | None = None, engine: str = "highway",
             out: str | Path | None = None, jobs: int | None = 1,
             progress: bool = True, scheduler: str | None = None,
             trajectories_dir: str | Path | None = None) -> dict[tuple[str, str], dict]:
    """All 3 leaders x 3 followers through the runner.

    Parameters
    ----------
    speed_control : bool, default True
        Whether the speed controller advises the followers.
    video_dir : str or pathlib.Path, optional
        A folder: each scene is rendered into ``overtake_<leader>_<follower>.mp4`` there.
    seed : int, default 0
        The root seed.
    config : mapping of str to float, optional
        Overrides of the preset for every scene, SI units (see
        [`overtake_scenario`][momentum_highway.experiments.overtake.overtake_scenario]).
    engine : str, default "highway"
        A registered engine.
    out : str or pathlib.Path, optional
        Keeps the per-scene files (``runs/<leader>_<follower>/``) so a rerun resumes; None
        runs in a temporary folder.
    jobs : int or None, default 1
        Local worker processes (None: the cores available).
    progress : bool, default True
        Show a progress bar.
    scheduler : str, optional
        A Dask scheduler address to run the scenes on (None: local processes); videos and
        trajectories are then refused, since a worker would write them to its own disk.
    trajectories_dir : str or pathlib.Path, optional
        A folder: each scene writes its trajectory table to
        ``overtake_<leader>_<follower>.npz`` there.

    Returns
    -------
    dict
        ``(leader, follower)`` -> ``{"trace": ..., "summary": ...}`` (as
        [`run_overtake`][momentum_highway.experiments.overtake.run_overtake]'s).

    Raises
    ------
    ValueError
        For a bad engine or override, or videos or trajectories with ``scheduler``.
    RuntimeError
        When a scene failed.
    """
    check_engine(engine)
    if scheduler is not None and trajectories_dir is not None:
        raise ValueError("trajectories are written where the scene runs: --trajectories "
                         "cannot be combined with --scheduler")
    if scheduler is not None and video_dir is not None:
        raise ValueError("videos are written where the scene runs: --videos cannot be "
                         "combined with --scheduler (run the videos locally)")
    overrides = dict(config or {})
    configs = {}
    for lead in LEADERS:
        for fol in FOLLOWERS:
            overtake_scenario(lead, fol, speed_control, overrides)  # refuse bad input now
            video = None if video_dir is None else str(Path(video_dir) /
                                                       f"overtake_{lead}_{fol}.mp4")
            configs[f"{lead}_{fol}"] = {"leader": lead, "follower": fol,
                                        "speed_control": bool(speed_control),
                                        "overrides": overrides, "video": video}
            if trajectories_dir is not None:
                configs[f"{lead}_{fol}"]["trajectories"] = str(
                    Path(trajectories_dir) / f"overtake_{lead}_{fol}.npz")
    tasks = make_tasks("overtake", configs, 1, seed, engine)
    with tempfile.TemporaryDirectory(prefix="momentum-overtake-") as tmp:
        root = Path(out) if out is not None else Path(tmp)
        result = run_experiment(tasks, run_overtake_task, root, jobs=jobs, progress=progress,
                                desc="overtake grid", scheduler=scheduler)
        results = {}
        for task, record in zip(tasks, result.records, strict=True):
            if record.get("status") != "ok":
                raise RuntimeError(f"overtake scene {task.scenario} failed: "
                                   f"{record.get('error', {}).get('message')}")
            key = (task.config["leader"], task.config["follower"])
            results[key] = {"trace": result.load_series(task.scenario, task.run),
                            "summary": dict(record["scalars"])}
    return results
