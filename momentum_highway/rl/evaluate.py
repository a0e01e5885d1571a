"""``momentum-highway evaluate``: any policy on any highway-env task, judged with the field's
safety measures and our injury-weighted exposure.

Each episode is one run of `momentum_highway.experiments.runner.run_experiment`: its seed
comes from the root seed and the episode index only (``derive_seed(seed, "episodes", k)``), so
two policies evaluated with the same ``--seed`` see the same traffic in episode k (kinds,
compliance and the task's own draws all come from that seed) and their per-episode numbers
can be paired ([`paired_differences`][momentum_highway.rl.evaluate.paired_differences]); and the numbers do not depend on ``--jobs``. Every
episode lands in ``OUT/runs/episodes/run_<k>.json`` as soon as it ends, so a rerun resumes.

Per episode (``runs.csv``), SI units:

* ``ego_crashed`` (0/1), ``other_collisions`` (collisions among the other vehicles: the
  vehicles that crashed in a frame, not counting the ego's partner, in pairs, rounded up);
* ``time_s`` (simulated), ``distance_m`` (integral of the ego's speed), ``mean_speed_mps``,
  ``return`` (the sum of the task's rewards, with the risk term if set), ``steps``;
* ``ego_inj_self_s``, ``ego_inj_other_s``: the ego's injury-weighted exposure
  ([`momentum_highway.safety`][momentum_highway.safety]: the time integral of P(MAIS3+), NHTSA frontal curve for
  itself, rear-end curve for the vehicle it would strike), s;
* ``ego_ttc_conflicts``, ``ego_tet_s``, ``ego_tit_s2``, ``ego_min_ttc_s``: the ego as
  follower (``TTC*`` = 3 s; min TTC empty if it never closed on a leader);
* ``behind_ttc_conflicts``, ``behind_min_ttc_s``: the vehicles following the ego (conflict
  events with the ego as leader); their min TTC is that of their conflict events, so it is
  empty when none came under ``TTC*``;
* ``max_speed_above_vstar_mps``: the largest amount by which the ego's speed after a
  simulation frame exceeded the cap min(``v*``, v_max) in force during the frame (``v*`` dropping at
  a control tick below the ego's speed counts); ``max_rise_above_vstar_mps``: the same over
  the frames in which the ego sped up, i.e. how far above its cap its own driving took it
  (under ``ego_mode="cap"`` at most 0, up to rounding); ``shield_interventions``.

``summary.json`` pools the episodes with 95 % intervals: the Wilson interval for the share of
episodes in which the ego crashed (ego collisions per episode; ``ego_crashed`` is 0 or 1),
a t interval for the other per-episode means, a percentile bootstrap over episodes (2000
resamples, fixed generator) for rates per distance or per hour driven (collisions per 100 km,
injury exposure per hour; with no collision at all, the exact Poisson interval).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway import catalogue
from momentum_highway.experiments.runner import (
    RunResult,
    RunTask,
    derive_seed,
    load_records,
    make_tasks,
    run_experiment,
    write_json_atomic,
    write_manifest,
    write_runs_csv,
)
from momentum_highway.rl.envs import EnvOptions, is_momentum_env, make_env
from momentum_highway.rl.policies import PolicySpec, load_policy
from momentum_highway.rl.shield import ego_cap
from momentum_highway.statistics import (
    POISSON_ZERO_UPPER_975,
    bootstrap_ratio,
    mean_ci95,
    paired_difference,
    wilson_interval,
)

__all__ = ["EPISODE_SCENARIO", "FIGURE_PANELS", "POISSON_ZERO_UPPER_975", "STUDY",
           "EpisodeFailed", "check_evaluation", "evaluate", "load_baseline",
           "paired_differences", "plot_arms", "run_episode", "summarise_episodes"]

STUDY = "evaluate"
"""The study name written into an evaluation's ``manifest.json``."""
EPISODE_SCENARIO = "episodes"
"""The one scenario name of the episode tasks: the seeds of episode k depend on it."""
BOOTSTRAP_RESAMPLES = 2000


class EpisodeMonitor:
    """Per simulation frame: the ego's distance, crashes of the ego and of the others, and
    the ego's speed against the cap min(``v*``, v_max) in force during the frame (the one set
    before the frame: a control tick at the frame's end only acts on the next)."""

    def __init__(self, env) -> None:
        from momentum_highway.envs.wrappers.hooks import scene_hooks

        self.base = env.unwrapped
        self.dt = 1.0 / self.base.config["simulation_frequency"]
        hooks = scene_hooks(env)
        hooks.before_frame.append(self.before_frame)
        hooks.frame.append(self.on_frame)
        self.begin()

    def before_frame(self) -> None:
        ego = self.base.vehicle
        self._cap_speed = None if ego is None else (ego_cap(ego), float(ego.speed))

    def begin(self) -> None:
        self.time = 0.0
        self.distance = 0.0
        self.ego_crashed = False
        self.other_collisions = 0
        self._crashed: list = []  # vehicles seen crashed (kept alive: no id reuse)
        self._cap_speed: tuple[float, float] | None = None
        self.max_above_cap = -math.inf
        self.max_rise_above_cap = -math.inf

    def on_frame(self) -> None:
        base = self.base
        ego = base.vehicle
        self.time += self.dt
        if ego is not None:
            self.distance += max(float(ego.speed), 0.0) * self.dt
        if ego is not None and self._cap_speed is not None and math.isfinite(self._cap_speed[0]):
            cap, speed_before = self._cap_speed
            excess = float(ego.speed) - cap
            self.max_above_cap = max(self.max_above_cap, excess)
            if float(ego.speed) > speed_before:
                self.max_rise_above_cap = max(self.max_rise_above_cap, excess)
        agents = list(base.controlled_vehicles)
        new = [v for v in base.road.vehicles if v.crashed
               and not any(v is c for c in self._crashed)]
        if not new:
            return
        self._crashed.extend(new)
        new_others = [v for v in new if not any(v is a for a in agents)]
        if ego is not None and any(v is ego for v in new) and new_others:
            # The ego's partner: the other vehicle that crashed with it, the nearest.
            partner = min(new_others, key=lambda v: float(np.linalg.norm(v.position
                                                                        - ego.position)))
            new_others = [v for v in new_others if v is not partner]
        if ego is not None and ego.crashed:
            self.ego_crashed = True
        self.other_collisions += math.ceil(len(new_others) / 2)


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _safety_source(env) -> tuple[Any, int]:
    """The episode's SafetyAccumulator and the ego's id in it."""
    base = env.unwrapped
    if is_momentum_env(base.spec.id if base.spec is not None else ""):
        return base.safety, int(base.vehicle.vid)
    from momentum_highway.envs.wrappers.layer import momentum_layer

    return momentum_layer(env).safety, int(base.vehicle.momentum_id)


def _ego_safety(safety, ego_id: int) -> dict[str, Any]:
    table = safety.vehicle_table()
    rows = np.flatnonzero(table["id"] == ego_id)
    zones = safety.zones
    out: dict[str, Any] = {}
    if rows.size:
        r = int(rows[0])

        def total(stat: str) -> float:
            return float(sum(table[f"{stat}_{z}"][r] for z in zones))

        min_ttc = min(float(table[f"min_ttc_s_{z}"][r]) for z in zones)
        out.update(ego_inj_self_s=total("inj_self_s"), ego_inj_other_s=total("inj_other_s"),
                   ego_tet_s=total("tet_s"), ego_tit_s2=total("tit_s2"),
                   ego_ttc_conflicts=int(total("conflicts")),
                   ego_min_ttc_s=min_ttc if math.isfinite(min_ttc) else None)
    events = safety.events()
    behind = (events["leader"] == ego_id) & events["ttc_conflict"]
    out["behind_ttc_conflicts"] = int(behind.sum())
    out["behind_min_ttc_s"] = float(events["min_ttc_s"][behind].min()) if behind.any() else None
    return out


def run_episode(task: RunTask) -> RunResult:
    """One seeded episode of ``task.config``: the task function of an evaluation.

    Parameters
    ----------
    task : RunTask
        The episode's task: ``task.config`` holds ``env`` (an
        [`EnvOptions`][momentum_highway.rl.envs.EnvOptions] as JSON) and ``policy`` (a
        [`PolicySpec`][momentum_highway.rl.policies.PolicySpec] as JSON); ``task.seed``
        seeds the env's reset and its action space.

    Returns
    -------
    RunResult
        The episode's scalars (the columns of ``runs.csv`` above), SI units.
    """
    options = EnvOptions.from_json(task.config["env"])
    spec = PolicySpec.from_json(task.config["policy"])
    env = make_env(options, idm_ego=spec.kind == "idm")
    try:
        monitor = EpisodeMonitor(env)
        policy = load_policy(spec, env)
        obs, _info = env.reset(seed=task.seed)
        env.action_space.seed(task.seed)
        monitor.begin()
        base = env.unwrapped
        total_reward, steps = 0.0, 0
        interventions, done = 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            total_reward += float(np.sum(reward))
            steps += 1
            interventions += int(bool(info.get("shield", False)))
            done = bool(terminated or truncated)
        safety, ego_id = _safety_source(env)
        ego = base.vehicle
        scalars: dict[str, Any] = {
            "policy": spec.label,
            "env": options.env_id,
            "ego_kind": str(getattr(ego, "kind", "")),
            "ego_mass_kg": float(getattr(ego, "mass", math.nan)),
            "steps": steps,
            "time_s": monitor.time,
            "distance_m": monitor.distance,
            "mean_speed_mps": monitor.distance / monitor.time if monitor.time > 0 else None,
            "return": total_reward,
            "ego_crashed": int(monitor.ego_crashed or bool(ego.crashed)),
            "other_collisions": monitor.other_collisions,
            "max_speed_above_vstar_mps": _finite_or_none(monitor.max_above_cap),
            "max_rise_above_vstar_mps": _finite_or_none(monitor.max_rise_above_cap),
            "shield_interventions": interventions,
        }
        scalars.update(_ego_safety(safety, ego_id))
        return RunResult(scalars=scalars)
    finally:
        env.close()


# --------------------------------------------------------------------------------------------
# Summaries
# --------------------------------------------------------------------------------------------


def _values(runs: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    vals = [r["scalars"].get(key) for r in runs]
    return np.array([math.nan if v is None else float(v) for v in vals], dtype=float)


def _bootstrap_ratio(num: np.ndarray, den: np.ndarray, scale: float, events: bool = False
                     ) -> tuple[float | None, list[float] | None]:
    """scale x sum(num) / sum(den) with its bootstrap over episodes (exact Poisson interval
    for events none of which happened): [`momentum_highway.statistics.bootstrap_ratio`][momentum_highway.statistics.bootstrap_ratio]."""
    return bootstrap_ratio(num, den, scale, events=events, resamples=BOOTSTRAP_RESAMPLES)


def _unit(key: str) -> str:
    """The stored unit of a summary entry, with what it covers (the catalogue's note)."""
    row = catalogue.measure(key)
    return f"{row.unit} ({row.note})" if row.note else row.unit


def _entry(key: str, value, interval) -> dict[str, Any]:
    return {"value": value, "ci95": interval, "unit": _unit(key)}


def _largest(runs: Sequence[Mapping[str, Any]], key: str, entry: str) -> dict[str, Any]:
    values = _values(runs, key)
    return {"max": float(np.nanmax(values)) if np.isfinite(values).any() else None,
            "unit": _unit(entry)}


def summarise_episodes(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The pooled measures of successful episode records, each ``{value, ci95, unit}``.

    Parameters
    ----------
    runs : sequence of mapping
        Episode records with status ``ok`` (each with its ``scalars``).

    Returns
    -------
    dict
        ``episodes``, ``hours_driven``, ``km_driven``, then one entry per measure of the
        ``episode`` family of [`catalogue`][momentum_highway.catalogue] (``{value, ci95,
        unit}``; ``{min, median, unit}`` for the TTC minima, ``{max, unit}`` for the speeds
        above ``v*``); just ``{"episodes": 0}`` without episodes.
    """
    if not runs:
        return {"episodes": 0}
    dist = _values(runs, "distance_m")
    hours = _values(runs, "time_s") / 3600.0

    def mean(entry: str, key: str, nonneg: bool = True) -> dict[str, Any]:
        return _entry(entry, *mean_ci95([None if math.isnan(v) else v
                                         for v in _values(runs, key)], nonnegative=nonneg))

    def per_hour(entry: str, key: str) -> dict[str, Any]:
        return _entry(entry, *_bootstrap_ratio(np.nan_to_num(_values(runs, key)), hours, 1.0))

    def extremes(entry: str, values: np.ndarray, *stats: str) -> dict[str, Any]:
        fns = {"min": np.nanmin, "median": np.nanmedian}
        some = np.isfinite(values).any()
        return {**{s: float(fns[s](values)) if some else None for s in stats},
                "unit": _unit(entry)}

    crashed = _values(runs, "ego_crashed")
    ttc = _values(runs, "ego_min_ttc_s")
    behind = _values(runs, "behind_min_ttc_s")
    return {
        "episodes": len(runs),
        "hours_driven": float(hours.sum()),
        "km_driven": float(dist.sum() / 1000.0),
        # ego_crashed is 0/1 per episode: a proportion, with its Wilson interval (a t
        # interval collapses to [0, 0] when no episode crashed).
        "ego_collisions_per_episode": _entry("ego_collisions_per_episode", float(crashed.mean()),
                                             list(wilson_interval(int(crashed.sum()),
                                                                  crashed.size))),
        "ego_collisions_per_100km": _entry("ego_collisions_per_100km", *_bootstrap_ratio(
            crashed, dist, 1e5, events=True)),
        "other_collisions_per_episode": mean("other_collisions_per_episode", "other_collisions"),
        "ego_injury_self_per_hour": per_hour("ego_injury_self_per_hour", "ego_inj_self_s"),
        "ego_injury_other_per_hour": per_hour("ego_injury_other_per_hour", "ego_inj_other_s"),
        "ego_ttc_conflicts_per_episode": mean("ego_ttc_conflicts_per_episode",
                                              "ego_ttc_conflicts"),
        "ego_tet_per_episode": mean("ego_tet_per_episode", "ego_tet_s"),
        "ego_min_ttc": extremes("ego_min_ttc", ttc, "min", "median"),
        "behind_ttc_conflicts_per_episode": mean("behind_ttc_conflicts_per_episode",
                                                 "behind_ttc_conflicts"),
        "behind_min_ttc": extremes("behind_min_ttc", behind, "min"),
        "mean_speed": mean("mean_speed", "mean_speed_mps"),
        "distance_per_episode": mean("distance_per_episode", "distance_m"),
        "return_per_episode": mean("return_per_episode", "return", nonneg=False),
        "max_speed_above_vstar": _largest(runs, "max_speed_above_vstar_mps",
                                          "max_speed_above_vstar"),
        "max_rise_above_vstar": _largest(runs, "max_rise_above_vstar_mps",
                                         "max_rise_above_vstar"),
        "shield_interventions_per_episode": mean("shield_interventions_per_episode",
                                                 "shield_interventions"),
    }


def load_baseline(folder: str | Path, env_id: str, seed: int
                  ) -> tuple[str, list[dict[str, Any]]]:
    """The policy label and successful episodes of the evaluation in ``folder``.

    Parameters
    ----------
    folder : str or pathlib.Path
        The ``--out`` folder of an earlier [`evaluate`][momentum_highway.rl.evaluate.evaluate].
    env_id : str
        The env of the evaluation to pair with it.
    seed : int
        Its root seed.

    Returns
    -------
    tuple
        ``(policy label, episode records with status ok)``.

    Raises
    ------
    ValueError
        When ``folder`` holds no readable ``summary.json``, or its evaluation ran on another
        env or root seed (the episodes would not pair).
    """
    import json

    path = Path(folder) / "summary.json"
    try:
        other = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        raise ValueError(f"--paired-with {folder}: no evaluation there (no readable "
                         "summary.json); give the --out folder of an earlier evaluate") from None
    if other.get("env") != env_id or other.get("root_seed") != seed:
        raise ValueError(f"--paired-with {folder} was evaluated on {other.get('env')} with "
                         f"--seed {other.get('root_seed')}; pairing needs the same --env and "
                         f"--seed (here {env_id}, --seed {seed})")
    runs = [r for r in load_records(folder) if r.get("status") == "ok"]
    return str(other.get("policy")), runs


def paired_differences(runs_a: Sequence[Mapping[str, Any]], runs_b: Sequence[Mapping[str, Any]],
                       keys: Sequence[str] = ("ego_crashed", "ego_inj_self_s",
                                              "ego_inj_other_s", "mean_speed_mps", "return")
                       ) -> dict[str, Any]:
    """Mean and 95 % t interval of b - a (the change from evaluation a to evaluation b).

    Over the episodes both evaluated with the same seed, per key of the episodes' scalars:
    [`paired_difference`][momentum_highway.statistics.paired_difference]'s ``difference`` and
    its interval (episodes where either side has no number do not count).

    Parameters
    ----------
    runs_a : sequence of mapping
        The baseline's episode records (each with ``seed`` and ``scalars``).
    runs_b : sequence of mapping
        The compared evaluation's episode records.
    keys : sequence of str, optional
        Scalars to compare; default ``ego_crashed``, ``ego_inj_self_s`` (s),
        ``ego_inj_other_s`` (s), ``mean_speed_mps`` (m/s) and ``return``.

    Returns
    -------
    dict
        ``pairs`` (the number of seeds both have), then per key ``{"mean_difference": float
        or None, "ci95": [low, high] or None}``, in the key's unit.

    Examples
    --------
    >>> a = [{"seed": s, "scalars": {"return": r}} for s, r in ((1, 10.0), (2, 12.0), (3, 11.0))]
    >>> b = [{"seed": s, "scalars": {"return": r}} for s, r in ((1, 11.0), (2, 13.5), (3, 11.5))]
    >>> d = paired_differences(a, b, keys=("return",))
    >>> d["pairs"], d["return"]["mean_difference"]
    (3, 1.0)
    """
    a_by_seed = {r["seed"]: r for r in runs_a}
    b_by_seed = {r["seed"]: r for r in runs_b}
    seeds = [s for s in b_by_seed if s in a_by_seed]
    out: dict[str, Any] = {"pairs": len(seeds)}
    for key in keys:
        d = paired_difference({s: a_by_seed[s]["scalars"].get(key) for s in seeds},
                              {s: b_by_seed[s]["scalars"].get(key) for s in seeds})
        out[key] = {"mean_difference": d["difference"], "ci95": d["difference_ci95"]}
    return out


FIGURE_PANELS: tuple[tuple[str, str, float], ...] = tuple(
    (key, catalogue.axis_label(key), catalogue.measure(key).scale)
    for key in ("ego_collisions_per_episode", "ego_collisions_per_100km",
                "ego_injury_self_per_hour", "ego_injury_other_per_hour", "mean_speed",
                "return_per_episode"))
"""The panels of the figure: summary key, axis label, scale from the summary's unit (the
catalogue's label, displayed unit and scale)."""


def plot_arms(summaries: Mapping[str, Mapping[str, Any]], path: str | Path,
              per_model: Mapping[str, Sequence[Mapping[str, Any]]] | None = None):
    """Plot the arms of a comparison, one panel per measure.

    The panels are [`FIGURE_PANELS`][momentum_highway.rl.evaluate.FIGURE_PANELS]: one
    point with its 95 % interval per arm (policy), and beside it, hollow, the value of each
    model of the arm in ``per_model`` (its training seeds: the spread the pooled interval
    does not show).

    Parameters
    ----------
    summaries : mapping of str to mapping
        Arm name -> its summary ([`evaluate`][momentum_highway.rl.evaluate.evaluate]'s, or
        pooled over models), in the order of the x axis.
    path : str or pathlib.Path
        Where the figure is written (its suffix picks the format).
    per_model : mapping of str to sequence of mapping, optional
        Arm name -> the summaries of its models; shown where an arm has more than one.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summaries)
    fig, axes = plt.subplots(2, 3, figsize=(11, 5.5), constrained_layout=True)
    for ax, (key, label, scale) in zip(axes.ravel(), FIGURE_PANELS, strict=True):
        for i, name in enumerate(names):
            entry = summaries[name].get(key) or {}
            value, ci = entry.get("value"), entry.get("ci95")
            if value is None:
                continue
            value = value * scale
            err = None if ci is None else [[value - ci[0] * scale], [ci[1] * scale - value]]
            line = ax.errorbar([i], [value], yerr=err, fmt="o", capsize=4)
            models = [(m.get(key) or {}).get("value") for m in (per_model or {}).get(name, ())]
            models = [v * scale for v in models if v is not None]
            if len(models) > 1:
                ax.scatter(i + 0.15 + 0.06 * np.arange(len(models)), models, s=18,
                           facecolors="none", edgecolors=line[0].get_color(), linewidths=1)
        ax.set_xticks(range(len(names)), names, rotation=20, ha="right", fontsize=8)
        ax.set_title(label, fontsize=9)
        ax.grid(alpha=0.3)
    if per_model and any(len(v) > 1 for v in per_model.values()):
        fig.suptitle("pooled episodes with 95 % interval; hollow: each training seed",
                     fontsize=9)
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


class EpisodeFailed(RuntimeError):
    """An episode failed after the checks passed: which, under which policy, and why."""


def _failure_line(record: Mapping[str, Any], label: str, out: Path) -> str:
    error = record.get("error") or {}
    reason = " ".join(str(error.get("message") or "").split()) or "(no message)"
    kind = error.get("type")
    if kind and kind not in ("ValueError", "ActionError") and not reason.startswith(kind):
        reason = f"{kind}: {reason}"
    return (f"episode {record.get('run')} (seed {record.get('seed')}) of --policy {label} "
            f"failed: {reason}")


def check_evaluation(options: EnvOptions, policy: PolicySpec, *, episodes: int, seed: int,
                     jobs: int | None = 1, paired_with: str | Path | None = None):
    """Everything ``evaluate`` can check before its first episode.

    What [`evaluate`][momentum_highway.rl.evaluate.evaluate] checks first: the numbers,
    the memory of the episodes, the task and its config, the baseline, the model, and one
    real start of episode 0 with the policy's first action (``rl.checks``,
    ``rl.preflight``).

    Parameters
    ----------
    options : EnvOptions
        The task and its wrappers.
    policy : PolicySpec
        Who drives the ego.
    episodes : int
        Number of episodes (>= 1).
    seed : int
        The root seed (>= 0).
    jobs : int or None, default 1
        Worker processes (>= 1); None is not checked.
    paired_with : str or pathlib.Path, optional
        The folder of a baseline evaluation
        ([`load_baseline`][momentum_highway.rl.evaluate.load_baseline]).

    Returns
    -------
    tuple or None
        The baseline's ``(policy label, episode records)``, or None without ``paired_with``.

    Raises
    ------
    ValueError
        One line naming the flag or key and its range, for anything that would fail.
    """
    from momentum_highway.rl import checks, preflight

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"--episodes must be an integer >= 1 (got {episodes!r})")
    checks.check_seed("--seed", seed)
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ValueError(f"--jobs must be an integer >= 1 (got {jobs!r})")
    checks.check_episode_memory(episodes)
    checks.check_task(options.env_id, policy.kind)
    checks.check_config(options.env_id, options.config)
    baseline = None if paired_with is None else load_baseline(paired_with, options.env_id, seed)
    preflight.probe(options, policy, derive_seed(seed, EPISODE_SCENARIO, 0))
    return baseline


def evaluate(out: str | Path, options: EnvOptions, policy: PolicySpec, *, episodes: int = 20,
             seed: int = 0, jobs: int | None = 1, progress: bool = True,
             paired_with: str | Path | None = None, keep_going: bool = False
             ) -> dict[str, Any]:
    """Evaluate ``policy`` for ``episodes`` seeded episodes; write ``summary.json``,
    ``runs.csv``, ``manifest.json`` and ``evaluation.png`` into ``out``; return the summary.

    Everything that can be checked is checked first ([`check_evaluation`][momentum_highway.rl.evaluate.check_evaluation]). Episodes already in ``out`` with the same seed, env and policy are kept
    (resume). An episode that fails stops the evaluation with [`EpisodeFailed`][momentum_highway.rl.evaluate.EpisodeFailed] (the
    episode, the policy, the reason; the episodes finished stay for a rerun) and nothing is
    summarised; with ``keep_going`` the other episodes run and the summary counts the failed
    ones (``n_failed``, ``failed_episodes``, ``failures``: reason -> count).

    Parameters
    ----------
    out : str or pathlib.Path
        The result folder (created; episodes already there are resumed).
    options : EnvOptions
        The task and its wrappers ([`EnvOptions`][momentum_highway.rl.envs.EnvOptions]).
    policy : PolicySpec
        Who drives the ego ([`parse_policy`][momentum_highway.rl.policies.parse_policy]).
    episodes : int, default 20
        Number of episodes (>= 1).
    seed : int, default 0
        The root seed (>= 0): episode k's seed is ``derive_seed(seed, "episodes", k)``.
    jobs : int or None, default 1
        Worker processes (>= 1; None: one). The numbers do not depend on it.
    progress : bool, default True
        Show a progress bar.
    paired_with : str or pathlib.Path, optional
        The folder of another evaluation on the same env with the same seed;
        ``summary["paired_with"]`` then holds the per-episode differences this - that
        ([`paired_differences`][momentum_highway.rl.evaluate.paired_differences]).
    keep_going : bool, default False
        Run and summarise the other episodes when one fails.

    Returns
    -------
    dict
        The summary written to ``summary.json``: ``env``, ``policy``, ``options``,
        ``root_seed``, the failures, the pooled measures of
        [`summarise_episodes`][momentum_highway.rl.evaluate.summarise_episodes], ``figures``
        and ``wall_time_s``.

    Raises
    ------
    ValueError
        For anything [`check_evaluation`][momentum_highway.rl.evaluate.check_evaluation]
        refuses.
    EpisodeFailed
        When an episode fails and ``keep_going`` is False.
    """
    baseline = check_evaluation(options, policy, episodes=episodes, seed=seed, jobs=jobs,
                                paired_with=paired_with)
    from tqdm.auto import tqdm

    out = Path(out)
    t0 = time.perf_counter()
    config = {"env": options.to_json(), "policy": policy.to_json()}
    # Episodes in chunks, their tasks made as they come: the first starts at once whatever
    # --episodes, and a failure stops the evaluation within a chunk.
    width = 1 if (jobs or 1) == 1 else 2 * int(jobs)
    tasks: list[RunTask] = []
    records: list[dict[str, Any]] = []
    failed: list[dict[str, Any]] = []
    with tqdm(total=episodes, desc=f"evaluate {policy.label}", unit="episode",
              disable=not progress) as bar:
        for start in range(0, episodes, width):
            chunk = make_tasks(STUDY, {EPISODE_SCENARIO: config},
                               range(start, min(start + width, episodes)), seed,
                               engine="highway")
            result = run_experiment(chunk, run_episode, out, jobs=min(jobs or 1, len(chunk)),
                                    progress=False)
            tasks.extend(chunk)
            records.extend(result.records)
            bar.update(len(chunk))
            failed.extend(r for r in result.records if r.get("status") != "ok")
            if failed and not keep_going:
                raise EpisodeFailed(
                    f"{_failure_line(failed[0], policy.label, out)}; the episodes finished "
                    f"stay in {out} (rerun the same command to retry, or add --keep-going to "
                    "summarise the others)")
    write_runs_csv(records, out / "runs.csv")
    ok = [r for r in records if r.get("status") == "ok"]
    reasons: dict[str, int] = {}
    for r in failed:
        line = _failure_line(r, policy.label, out).split(" failed: ", 1)[-1]
        reasons[line] = reasons.get(line, 0) + 1
    summary = {
        "env": options.env_id,
        "policy": policy.label,
        "options": options.to_json(),
        "root_seed": seed,
        "n_failed": len(failed),
        "failed_episodes": [r.get("run") for r in failed],
        "failures": reasons,
        **summarise_episodes(ok),
    }
    if baseline is not None:
        label, runs = baseline
        summary["paired_with"] = {"folder": str(paired_with), "policy": label,
                                  **paired_differences(runs, ok)}
    figure = plot_arms({policy.label: summary}, out / "evaluation.png")
    summary["figures"] = [figure.name]
    summary["wall_time_s"] = time.perf_counter() - t0
    write_json_atomic(summary, out / "summary.json")
    write_manifest(out, study=STUDY, engine="highway", config=config, root_seed=seed,
                   tasks=tasks, wall_time=summary["wall_time_s"])
    return summary
