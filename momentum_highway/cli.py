"""``momentum-highway`` command line: one subcommand per study or figure."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def _print_overtake(summary: dict) -> None:
    """A few lines a person reads; every key is in summary.json (docs/guide/studies.md)."""
    def kmh(key: str) -> str:
        value = summary.get(key)
        return "n/a" if value is None else f"{value:.1f} km/h"

    def secs(key: str) -> str:
        value = summary.get(key)
        return "n/a" if value is None else f"{value:.1f} s"

    def yes(key: str) -> str:
        return "yes" if summary.get(key) else "no"

    control = "on" if summary.get("speed_control") else "off"
    print(f"overtake {summary['leader']} ahead, {summary['follower']} behind (speed control "
          f"{control}, {summary.get('engine')} engine): overtaken {yes('overtaken')}, "
          f"crashed {yes('crashed')}")
    print(f"  speed: v* expected {kmh('expected_reference_kmh')}, at notice "
          f"{kmh('speed_at_notice_kmh')}, alongside {kmh('speed_alongside_kmh')}, minimum "
          f"{kmh('min_speed_kmh')}")
    for who in ("self", "other"):
        print(f"  dv_{who}: peak {kmh(f'max_dv_{who}_kmh')} against a threshold of "
              f"{kmh(f'dv_{who}_max_kmh')}, over it {secs(f'time_dv_{who}_over_s')}, "
              f"at it {secs(f'time_dv_{who}_at_cap_s')}; risk_{who} "
              f"{summary.get(f'risk_{who}', 0.0):.2f} m/s * s")


def cmd_curves(args: argparse.Namespace) -> int:
    from momentum_highway.experiments.curves import run_curves

    result = run_curves(args.out)
    print(f"wrote {', '.join(result['figures'])} and {Path(args.out) / 'summary.json'}")
    print(f"1 % MAIS3+: frontal {result['mais3_1pct_frontal_kmh']:.2f} km/h, "
          f"rear {result['mais3_1pct_rear_kmh']:.2f} km/h")
    return 0


def cmd_overtake(args: argparse.Namespace) -> int:
    from momentum_highway.experiments.overtake import run_grid, run_overtake
    from momentum_highway.experiments.runner import write_json_atomic
    from momentum_highway.plots import plot_overtake, plot_overtake_grid

    _check_overtake_args(args)
    out = Path(args.out)
    speed_control = not args.no_speed_control
    config = {"duration": args.duration} if args.duration is not None else None
    t0 = time.perf_counter()
    if args.all:
        video_dir = out / "videos" if args.videos else None
        results = run_grid(speed_control, video_dir=video_dir, seed=args.seed, config=config,
                           engine=args.engine, out=out, jobs=args.jobs,
                           scheduler=args.scheduler,
                           trajectories_dir=out / "trajectories" if args.trajectories else None)
        fig = plot_overtake_grid(results, out / "overtake_grid.png")
        summary = {f"{lead}/{fol}": r["summary"] for (lead, fol), r in results.items()}
        write_json_atomic({"scenes": summary, "figures": [fig.name],
                           "wall_time_s": time.perf_counter() - t0}, out / "summary.json")
        print(f"wrote {fig} and {out / 'summary.json'}")
        return 0
    video = args.video
    if video is None and not args.no_video:
        video = out / f"overtake_{args.leader}_{args.follower}.mp4"
    result = run_overtake(args.leader, args.follower, speed_control, video=video,
                          seed=args.seed, config=config, engine=args.engine,
                          trajectories=(out / f"trajectories_{args.leader}_{args.follower}.npz"
                                        if args.trajectories else None))
    fig = plot_overtake(result["trace"], result["summary"],
                        out / f"overtake_{args.leader}_{args.follower}.png")
    summary = dict(result["summary"], figures=[fig.name],
                   wall_time_s=time.perf_counter() - t0)
    write_json_atomic(summary, out / "summary.json")
    _print_overtake(summary)
    print(f"wrote {fig}" + (f", {result['summary']['video']}" if video else "")
          + f" and {out / 'summary.json'}")
    return 0


def _check_overtake_args(args: argparse.Namespace) -> None:
    """Refuse flags that contradict each other or do nothing here; fill in the defaults."""
    def given(*flags: str) -> list[str]:
        return [f for f in flags if getattr(args, f.lstrip("-").replace("-", "_"))
                not in (None, False)]

    if args.all:
        ignored = given("--leader", "--follower", "--video")
        if ignored:
            raise ValueError(f"{' and '.join(ignored)} pick one scene; --all runs all nine "
                             "(videos of the grid: --videos)")
    else:
        ignored = given("--videos", "--jobs")
        if ignored:
            raise ValueError(f"{' and '.join(ignored)} only apply with --all (one scene "
                             "runs here: --video PATH for its video)")
    conflict = given("--video", "--videos")
    if conflict and args.no_video:
        raise ValueError(f"{conflict[0]} and --no-video conflict: give one of the two")
    args.leader = args.leader or "hgv"
    args.follower = args.follower or "car"
    args.jobs = args.jobs or 1


def _print_where(out: Path, summary: dict) -> None:
    files = ["summary.json", "runs.csv", "manifest.json", *summary.get("figures", [])]
    print(f"outputs in {out}: " + ", ".join(files) + f", per-run files under {out / 'runs'}")


def cmd_access(args: argparse.Namespace) -> int:
    from momentum_highway.experiments.access import run_access_study

    summary = run_access_study(args.out, args.scenarios, runs=args.runs, duration=args.duration,
                               jobs=args.jobs, seed=args.seed, engine=args.engine,
                               scheduler=args.scheduler, overrides=_overrides(args),
                               render_frame=not args.no_frame,
                               trajectories=args.trajectories)
    for name, e in summary["scenarios"].items():
        if not e.get("runs"):
            print(f"{name}: no successful run")
            continue
        share = ", ".join(f"{k} {v:.0%}" if v is not None else f"{k} n/a"
                          for k, v in e["admitted_share"].items())
        comp = ", ".join(f"{k} {v:.0%}" if v is not None else f"{k} n/a"
                         for k, v in e["composition"].items())
        err = e["mean_error_veh_per_min"]
        print(f"{name}: demand {e['demand_veh_per_min']:.1f} veh/min, admitted "
              f"{e['admitted_flow_veh_per_min']:.2f} veh/min (r = "
              f"{e['reference_veh_per_min']:g}), mean error "
              f"{'n/a' if err is None else f'{err:.2f}'} veh/min, admitted/requested {share}, "
              f"composition {comp}, "
              f"queue max {e['entry_queue_max']}, crashes {e['crashes']}")
    _print_where(Path(args.out), summary)
    return 0 if summary["n_failed"] == 0 else 1


def cmd_combined(args: argparse.Namespace) -> int:
    from momentum_highway.experiments.combined import run_combined_study

    summary = run_combined_study(args.out, args.scenarios, runs=args.runs,
                                 duration=args.duration, jobs=args.jobs, seed=args.seed,
                                 scheduler=args.scheduler, overrides=_overrides(args),
                                 engine=args.engine, render_frame=not args.no_frame,
                                 trajectories=args.trajectories)
    for name, e in summary["scenarios"].items():
        if not e.get("runs"):
            print(f"{name}: no successful run")
            continue
        tt = e["travel_time_s"]
        rs, ro = e["risk_self"], e["risk_other"]
        print(f"{name}: admitted {e['admitted_flow_veh_per_min']:.1f} veh/min, risk self "
              f"{'n/a' if rs is None else f'{rs:.3f}'}, other "
              f"{'n/a' if ro is None else f'{ro:.3f}'} m/s*s, travel time "
              f"{'n/a' if tt is None else f'{tt:.1f}'} s, crashes {e['crashes']} "
              f"({e['crashes_on_main']} on main)")
    _print_where(Path(args.out), summary)
    return 0 if summary["n_failed"] == 0 else 1


def cmd_robustness(args: argparse.Namespace) -> int:
    from momentum_highway._validation import split_list
    from momentum_highway.experiments.gate_study import parse_scenarios
    from momentum_highway.experiments.robustness import SWEEPS, run_robustness

    # An empty item or an option twice is refused, not dropped or swept twice.
    options = None if args.options is None else split_list("--options", args.options)
    unknown = sorted(set(options or []) - set(SWEEPS))
    if unknown:
        raise ValueError(f"--options: unknown {unknown}; allowed: {','.join(SWEEPS)}")
    base = parse_scenarios(args.scenario, "ABCDEF")
    if len(base) != 1:
        raise ValueError("--scenario takes one combined scenario (default D)")
    sweeps = None if options is None else {o: SWEEPS[o] for o in options}
    doc = run_robustness(args.out, args.study, base[0], sweeps, runs=args.runs,
                         duration=args.duration, jobs=args.jobs, seed=args.seed,
                         engine=args.engine, scheduler=args.scheduler)
    for option, text in doc["findings"].items():
        print(f"{option}: {text}")
    print(f"outputs in {args.out}: summary.json, runs.csv, manifest.json, "
          + ", ".join(doc["figures"]))
    return 0 if doc["n_failed"] == 0 else 1


def cmd_sweep(args: argparse.Namespace) -> int:
    from momentum_highway.experiments.sweep import parse_param, run_sweep

    params: dict[str, list] = {}
    for text in args.param:
        key, values = parse_param(text)
        if key in params:
            raise ValueError(f"--param {key} is given twice; list its values once: "
                             f"{key}=v1,v2,...")
        params[key] = values
    doc = run_sweep(args.out, args.study, params, args.scenarios, runs=args.runs,
                    duration=args.duration, jobs=args.jobs, seed=args.seed,
                    engine=args.engine, scheduler=args.scheduler)
    for point in doc["points"]:
        for name, entry in point["scenarios"].items():
            numbers = ", ".join(
                f"{m} {'n/a' if entry.get(m) is None else format(entry[m], '.3g')}"
                for m in ("risk_self", "risk_other", "travel_time_s",
                          "admitted_flow_veh_per_min") if m in entry)
            print(f"{point['label']} {name}: {entry.get('runs', 0)} run(s), {numbers}")
    print(f"{doc['n_points']} points, {doc['n_ran']} run(s) done now, {doc['n_skipped']} "
          f"already there, {doc['n_failed']} failed")
    print(f"outputs in {args.out}: summary.json, runs.csv, manifest.json, "
          + ", ".join(doc["figures"]) + ", points/<point>/summary.json")
    return 0 if doc["n_failed"] == 0 else 1


def cmd_reproduce(args: argparse.Namespace) -> int:
    from momentum_highway.experiments.reproduce import reproduce

    t0 = time.perf_counter()
    meta = reproduce(args.out, size=args.size, jobs=args.jobs, seed=args.seed,
                     scheduler=args.scheduler,
                     engine=args.engine)
    print(f"reproduce ({args.size}) done in {time.perf_counter() - t0:.0f} s")
    print(f"report: {meta['report']}")
    print(f"figures in {args.out}: " + ", ".join(meta["figures"]))
    return 0


def _overrides(args: argparse.Namespace) -> dict:
    from momentum_highway.experiments.sweep import parse_overrides

    return parse_overrides(args.param)


def cmd_validate_engines(args: argparse.Namespace) -> int:
    from momentum_highway.experiments.validate import run_validate_engines

    reuse = {}
    for item in args.reuse or []:
        engine, sep, folder = item.partition("=")
        if not sep or not engine or not folder:
            raise ValueError(f"--reuse takes VARIANT=FOLDER (got {item!r})")
        if not (Path(folder) / "manifest.json").is_file():
            raise ValueError(f"--reuse {item}: {folder} is not a finished study folder "
                             "(no manifest.json)")
        from momentum_highway.outdir import lock_holder

        holder = lock_holder(folder)
        if holder is not None and holder.pid != os.getpid():  # a rerun is rewriting it
            raise ValueError(f"--reuse {item}: {folder} is being written by "
                             f"{holder.describe()}; wait for it to end")
        reuse[engine.strip()] = Path(folder)
    result = run_validate_engines(args.out, args.engines, args.study, args.scenarios,
                                  runs=args.runs, duration=args.duration, jobs=args.jobs,
                                  seed=args.seed, scheduler=args.scheduler, reuse=reuse,
                                  actuations=args.actuations, overrides=_overrides(args))
    for engine, crit in result["criteria"].items():
        print(f"{engine} against {crit['reference']}: {crit['passed']} of {crit['total']} "
              "agreement checks pass")
        for c in crit["checks"]:
            if not c["passed"]:
                print(f"  FAIL scenario {c['scenario']}: {c['check']} ({c['value']})")
    print(f"wrote {Path(args.out) / 'validation.md'}, validation.json, validation.png and one "
          f"study folder per engine in {args.out}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from momentum_highway.report import build_report

    print(f"wrote {build_report(args.out)}")
    return 0


def _env_options(args: argparse.Namespace):
    from momentum_highway.rl.envs import EnvOptions

    try:
        config = json.loads(args.config) if args.config else {}
    except ValueError as exc:
        raise ValueError(f"--config must be a JSON object of the task's config keys, e.g. "
                         f"'{{\"duration\": 20}}' ({exc})") from None
    ego_mode = args.ego_mode or ("cap" if args.shield else "advice")
    return EnvOptions(env_id=args.env, config=config, fleet=args.fleet, ego_kind=args.ego_kind,
                      ego_mode=ego_mode, compliance=args.compliance,
                      speed_actuation=args.speed_actuation, gate=args.gate,
                      risk_weight=args.risk_weight, shield=args.shield,
                      shield_tolerance=args.shield_tolerance)


def _print_evaluation(summary: dict) -> None:
    def fmt(key: str, scale: float = 1.0) -> str:
        entry = summary.get(key) or {}
        value, ci = entry.get("value"), entry.get("ci95")
        if value is None:
            return "n/a"
        text = f"{value * scale:.3g}"
        return text + (f" [{ci[0] * scale:.3g}, {ci[1] * scale:.3g}]" if ci else "")

    print(f"{summary['policy']} on {summary['env']}: {summary.get('episodes', 0)} episodes, "
          f"ego collisions/episode {fmt('ego_collisions_per_episode')}, per 100 km "
          f"{fmt('ego_collisions_per_100km')}, injury exposure self "
          f"{fmt('ego_injury_self_per_hour')} s/h, others {fmt('ego_injury_other_per_hour')} "
          f"s/h, mean speed {fmt('mean_speed', 3.6)} km/h, return "
          f"{fmt('return_per_episode')}")


def _print_pairing(paired: dict) -> None:
    def fmt(key: str, scale: float = 1.0) -> str:
        entry = paired.get(key) or {}
        value, ci = entry.get("mean_difference"), entry.get("ci95")
        if value is None:
            return "n/a"
        return f"{value * scale:+.3g}" + (f" [{ci[0] * scale:+.3g}, {ci[1] * scale:+.3g}]"
                                          if ci else "")

    print(f"paired with {paired['policy']} ({paired['folder']}), {paired['pairs']} episodes, "
          f"this - that: collisions/episode {fmt('ego_crashed')}, injury exposure self "
          f"{fmt('ego_inj_self_s')} s/episode, others {fmt('ego_inj_other_s')} s/episode, "
          f"mean speed {fmt('mean_speed_mps', 3.6)} km/h, return {fmt('return')}")


def _print_failures(summary: dict) -> None:
    """With --keep-going: how many episodes failed, and why (one line)."""
    if summary.get("n_failed"):
        why = "; ".join(f"{n} x {reason}" for reason, n in summary["failures"].items())
        print(f"{summary['n_failed']} of {summary['n_failed'] + summary.get('episodes', 0)} "
              f"episodes failed and are not in the numbers above: {why}", file=sys.stderr)


def cmd_evaluate(args: argparse.Namespace) -> int:
    from momentum_highway.rl.evaluate import EpisodeFailed, evaluate
    from momentum_highway.rl.policies import parse_policy

    spec = parse_policy(args.policy)
    options = _env_options(args)
    try:
        summary = evaluate(args.out, options, spec, episodes=args.episodes, seed=args.seed,
                           jobs=args.jobs or 1, paired_with=args.paired_with,
                           keep_going=args.keep_going)
    except EpisodeFailed as exc:
        print(f"momentum-highway evaluate: error: {exc}", file=sys.stderr)
        return 1
    _print_evaluation(summary)
    _print_failures(summary)
    if "paired_with" in summary:
        _print_pairing(summary["paired_with"])
    print(f"outputs in {args.out}: summary.json, runs.csv, manifest.json, evaluation.png, "
          f"per-episode files under {Path(args.out) / 'runs'}")
    return 0 if summary["n_failed"] == 0 else 1


def cmd_train(args: argparse.Namespace) -> int:
    from momentum_highway.rl.evaluate import EpisodeFailed
    from momentum_highway.rl.train import train

    options = _env_options(args)
    try:
        summary = train(args.out, options, algo=args.algo, timesteps=args.timesteps,
                        seed=args.seed, n_envs=args.n_envs, jobs=args.jobs or 1,
                        checkpoint_every=args.checkpoint_every,
                        eval_episodes=args.eval_episodes, eval_seed=args.eval_seed,
                        keep_going=args.keep_going)
    except EpisodeFailed as exc:
        print(f"momentum-highway train: error: the evaluation of the model: {exc}",
              file=sys.stderr)
        return 1
    print(f"trained {summary['algo']} for {summary['trained_steps']} steps in "
          f"{summary['train_wall_time_s']:.0f} s"
          + (f" (resumed from {summary['resumed_from']})" if summary["resumed_from"] else ""))
    import json as _json

    evaluation = _json.loads((Path(args.out) / "evaluation" / "summary.json").read_text())
    _print_evaluation(evaluation)
    _print_failures(evaluation)
    print(f"outputs in {args.out}: model.zip, train.json, train_summary.json, checkpoints/, "
          "evaluation/")
    return 0 if not evaluation.get("n_failed") else 1


def _add_keep_going_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--keep-going", action="store_true",
                   help="an episode that fails does not stop the evaluation: the others run, "
                        "and the summary counts the failed ones and says why (exit code 1)")


def _add_env_args(p: argparse.ArgumentParser) -> None:
    """The task and our wrappers on it (evaluate and train)."""
    # Light modules only: building the parser must not import highway-env (1 s, 80 MB).
    from momentum_highway.actuation import EGO_MODES, SPEED_ACTUATIONS
    from momentum_highway.vehicles import FLEETS

    p.add_argument("--env", default="highway-fast-v0",
                   help="a highway-env task id (highway-v0, merge-v0, intersection-v0, "
                        "parking-v0, ...) or momentum-overtake-v0 (default highway-fast-v0); "
                        "the gate envs have no ego vehicle to drive")
    p.add_argument("--config", default=None, metavar="JSON",
                   help="the task's config overrides as a JSON object, e.g. "
                        "'{\"duration\": 20}'")
    p.add_argument("--fleet", default="combined", choices=sorted(FLEETS),
                   help="the kinds the vehicles are drawn from (default combined: the combined "
                        "study's motorcycles, cars, HGVs, slow HGVs)")
    p.add_argument("--ego-kind", default="car",
                   help="the ego's kind: car, hgv, motorcycle, ... or fleet (default car)")
    p.add_argument("--ego-mode", default=None, choices=list(EGO_MODES),
                   help="v* for the ego: advice (reported; default), cap (its speed capped at "
                        "v*; --shield implies it), none")
    p.add_argument("--compliance", type=_fraction, default=0.0,
                   help="share of the other vehicles that follow v*, in [0, 1] (default 0: "
                        "highway-env's traffic as it is, with masses)")
    p.add_argument("--speed-actuation", default="target", choices=list(SPEED_ACTUATIONS),
                   help="how compliant vehicles follow v* (default target)")
    p.add_argument("--gate", action="store_true",
                   help="the access gate where the task creates vehicles")
    p.add_argument("--shield", action="store_true",
                   help="the speed shield: the ego's actions cannot take it above v*")
    p.add_argument("--shield-tolerance", type=_nonnegative_float, default=0.5,
                   help="m/s above v* before the shield brakes (default 0.5)")
    p.add_argument("--risk-weight", type=_nonnegative_float, default=0.0,
                   help="reward minus W x the ego's risk of the step (m/s * s), W >= 0 "
                        "(default 0: the task's reward)")


# argparse types of the numeric flags. Every refusal is an ArgumentTypeError, so argparse
# names the flag ("argument --runs: ...") and the message gives the allowed range; a plain
# ValueError would show the function's name instead ("invalid _positive_int value").
def _int_at_least(text: str, low: int) -> int:
    try:
        value = int(text, 10)
    except ValueError:
        hint = ""
        try:
            as_float = float(text)
        except ValueError:
            as_float = None
        if as_float is not None and as_float == as_float and abs(as_float) != float("inf") \
                and as_float.is_integer():
            hint = f"; write {int(as_float)} in digits"
        raise argparse.ArgumentTypeError(
            f"must be an integer >= {low} (got {text!r}{hint})") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"must be an integer >= {low} (got {text})")
    return value


def _positive_int(text: str) -> int:
    return _int_at_least(text, 1)


def _nonnegative_int(text: str) -> int:
    return _int_at_least(text, 0)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be a finite number > 0 (got {text!r})") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0 (got {text})")
    return value


def _float_in(text: str, low: float, high: float) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not low <= value <= high:  # NaN fails too
        top = "inf)" if high == float("inf") else f"{high:g}]"
        raise argparse.ArgumentTypeError(f"must be a number in [{low:g}, {top} (got {text!r})")
    return value


def _fraction(text: str) -> float:
    return _float_in(text, 0.0, 1.0)


def _nonnegative_float(text: str) -> float:
    return _float_in(text, 0.0, float("inf"))


def _add_engine_arg(p: argparse.ArgumentParser) -> None:
    from momentum_highway.engines import engine_names

    p.add_argument("--engine", default="highway",
                   help=f"simulator engine: {', '.join(engine_names())} (default highway)")


def _add_scheduler_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on this Dask cluster (tcp://host:8786) instead of local "
                        "processes; results come back here and are written in --out")


def _add_run_args(p: argparse.ArgumentParser) -> None:
    """--jobs, --scheduler, --seed and --engine: what every Monte Carlo command takes."""
    p.add_argument("--jobs", type=_positive_int, default=None,
                   help="local worker processes (default: all available cores)")
    _add_scheduler_arg(p)
    p.add_argument("--seed", type=_nonnegative_int, default=0, help="root seed (default 0)")
    _add_engine_arg(p)


def _add_trajectories_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trajectories", action="store_true",
                   help="also write each run's per-vehicle, per-step trajectory table "
                        "(.npz of columns; momentum_highway.trajectories.load_trajectories) "
                        "under OUT/trajectories; off by default to keep Monte Carlo runs light")


def _add_study_args(p: argparse.ArgumentParser, scenarios: str, runs: int,
                    duration: float) -> None:
    p.add_argument("--scenarios", default=scenarios,
                   help=f"comma list of scenarios (default {scenarios})")
    p.add_argument("--runs", type=_positive_int, default=runs,
                   help=f"Monte Carlo runs per scenario (default {runs})")
    p.add_argument("--duration", type=_positive_float, default=None,
                   help=f"simulated seconds per run (default: the paper's {duration:g})")
    _add_run_args(p)
    p.add_argument("--no-frame", action="store_true",
                   help="skip the rendered network frame (drawn on the highway engine only)")
    _add_trajectories_arg(p)
    _add_param_arg(p)
    p.add_argument("--out", required=True, help="output folder (reruns resume in it)")


def _add_param_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--param", action="append", default=None, metavar="KEY=VALUE",
                   help="a preset override in user units, repeatable (the keys of sweep "
                        "--param, e.g. speed_actuation=cap, lane_change_model=matched, "
                        "v_min_kmh=60)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="momentum-highway",
        description="Momentum-based access and speed control on highway-env "
                    "(Wieberneit et al., arXiv 2509.12944).",
    )
    from momentum_highway import __version__

    parser.add_argument("--version", action="version",
                        version=f"momentum-highway {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("curves", help="NHTSA injury curves and their 1 %% MAIS3+ thresholds")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_curves)

    p = sub.add_parser("overtake", help="overtake scene(s) of the speed-control case study")
    # None: not given (hgv / car for one scene; --all refuses them, it runs all nine).
    p.add_argument("--leader", default=None, choices=["hgv", "motorcycle", "stranded"],
                   help="the slow vehicle ahead (default hgv)")
    p.add_argument("--follower", default=None, choices=["motorcycle", "car", "hgv"],
                   help="the vehicle that overtakes (default car)")
    p.add_argument("--no-speed-control", action="store_true",
                   help="drive at the speed limit (the uncontrolled baseline)")
    p.add_argument("--all", action="store_true", help="the 3 x 3 grid and the paper's figure")
    p.add_argument("--videos", action="store_true", help="with --all: one mp4 per scene")
    p.add_argument("--video", type=Path, default=None,
                   help="video path (.mp4 H.264, or .gif); default OUT/overtake_L_F.mp4")
    p.add_argument("--no-video", action="store_true", help="skip rendering")
    _add_trajectories_arg(p)
    p.add_argument("--duration", type=_positive_float, default=None,
                   help="simulated seconds (default: the preset's)")
    p.add_argument("--seed", type=_nonnegative_int, default=0)
    p.add_argument("--jobs", type=_positive_int, default=None,
                   help="with --all: worker processes (default 1)")
    _add_scheduler_arg(p)
    _add_engine_arg(p)
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_overtake)

    p = sub.add_parser("access", help="access-control case study (paper Sec. II-D), "
                       "scenarios A-C; paper size: --runs 1000 --duration 1000")
    _add_study_args(p, "A,B,C", 10, 1000.0)
    p.set_defaults(func=cmd_access)

    p = sub.add_parser("combined", help="combined access + speed control study (paper "
                       "Sec. IV), scenarios A-F; paper size: --runs 100 --duration 3600")
    _add_study_args(p, "A,B,C,D,E,F", 5, 3600.0)
    p.set_defaults(func=cmd_combined)

    p = sub.add_parser("robustness", help="sweep compliance, advice delay, message loss, mass "
                       "misreport and mass noise on one combined scenario, paired seeds")
    p.add_argument("--study", default="combined", choices=["combined"])
    p.add_argument("--scenario", default="D", help="the base scenario (default D: both controls)")
    p.add_argument("--options", default=None,
                   help="comma list of options to sweep (default: all)")
    p.add_argument("--runs", type=_positive_int, default=3,
                   help="runs per sweep point (default 3)")
    p.add_argument("--duration", type=_positive_float, default=600.0,
                   help="simulated seconds per run (default 600)")
    _add_run_args(p)
    p.add_argument("--out", required=True, help="output folder (reruns resume in it)")
    p.set_defaults(func=cmd_robustness)

    p = sub.add_parser("validate-engines",
                       help="engines side by side on the same presets and seeds (paired)")
    p.add_argument("--engines", default="highway,batch",
                   help="comma list; the first is the reference (default highway,batch)")
    p.add_argument("--study", default="combined", choices=["access", "combined"])
    p.add_argument("--scenarios", default=None, help="comma list (default: all of the study)")
    p.add_argument("--runs", type=_positive_int, default=10, help="runs per scenario (default 10)")
    p.add_argument("--duration", type=_positive_float, default=None,
                   help="simulated seconds per run (default: the paper's)")
    p.add_argument("--jobs", type=_positive_int, default=None,
                   help="local worker processes (default: all available cores)")
    _add_scheduler_arg(p)
    p.add_argument("--seed", type=_nonnegative_int, default=0, help="root seed (default 0)")
    p.add_argument("--actuations", default=None, metavar="LIST",
                   help="the matrix: run every engine once per speed actuation (comma list "
                        "of target, cap, hold) into OUT/<engine>/<actuation>; one engine is "
                        "then enough")
    _add_param_arg(p)
    p.add_argument("--reuse", action="append", metavar="VARIANT=FOLDER",
                   help="compare against this finished study folder of a variant (ENGINE, or "
                        "ENGINE:ACTUATION with --actuations; same study, root seed and "
                        "duration) instead of running it again; repeatable")
    p.add_argument("--out", required=True, help="output folder (reruns resume in it)")
    p.set_defaults(func=cmd_validate_engines)

    p = sub.add_parser("sweep", help="a grid of preset overrides (--param KEY=v1,v2 ...) on the "
                       "access or combined study, with a figure of each headline metric")
    p.add_argument("--study", default="combined", choices=["combined", "access"])
    p.add_argument("--param", action="append", required=True, metavar="KEY=v1,v2,...",
                   help="a swept parameter in the units written (e.g. dv_self_max_kmh=15,30 "
                        "or reference_veh_per_min=6,12,18); repeat for a grid")
    p.add_argument("--scenarios", default=None,
                   help="comma list of the study's scenarios (default: all)")
    p.add_argument("--runs", type=_positive_int, default=3,
                   help="runs per scenario and grid point (default 3)")
    p.add_argument("--duration", type=_positive_float, default=None,
                   help="simulated seconds per run (default: the preset's)")
    _add_run_args(p)
    p.add_argument("--out", required=True, help="output folder (reruns resume in it)")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("reproduce", help="every study, then report.md beside the paper's claims")
    p.add_argument("--size", default="quick", choices=["quick", "paper"],
                   help="quick: short runs on the highway engine, the robustness sweep on the "
                        "batch engine (about 2 minutes on 2 idle cores); paper: the paper's run "
                        "counts on the batch engine (prints the expected time first)")
    _add_run_args(p)
    # None: the size's engine (highway for quick, the batch engine for paper).
    p.set_defaults(engine=None)
    p.add_argument("--out", required=True, help="output folder (reruns resume in it)")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("report", help="rebuild report.md of a reproduce folder from its results")
    p.add_argument("--out", required=True, help="the reproduce output folder")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("evaluate", help="any policy (idm, random, a Stable-Baselines3 model, "
                       "a function) on any highway-env task: collisions, injury exposure, "
                       "TTC measures, speed and return with 95 %% intervals")
    p.add_argument("--policy", required=True,
                   help="idm, random, sb3:ALGO:PATH (a saved Stable-Baselines3 model) or "
                        "module:callable (a function from observation to action)")
    _add_env_args(p)
    p.add_argument("--episodes", type=_positive_int, default=20,
                   help="seeded episodes (default 20); episode k has the same traffic for "
                        "every policy evaluated with the same --seed")
    p.add_argument("--seed", type=_nonnegative_int, default=0, help="root seed (default 0)")
    p.add_argument("--jobs", type=_positive_int, default=None,
                   help="worker processes (default 1); the numbers do not depend on it")
    p.add_argument("--out", required=True, help="output folder (reruns resume in it)")
    p.add_argument("--paired-with", default=None, metavar="DIR",
                   help="the --out folder of an earlier evaluate on the same --env and --seed: "
                        "also report the per-episode differences to it, with 95 %% intervals")
    _add_keep_going_arg(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("train", help="train a Stable-Baselines3 agent (dqn, ppo) with the "
                       "wrappers, optionally shielded or with the risk reward; checkpointed, "
                       "resumable, evaluated at the end (needs the rl extra)")
    p.add_argument("--algo", default="dqn", choices=["dqn", "ppo"],
                   help="the algorithm (default dqn, highway-env's quickstart settings)")
    _add_env_args(p)
    p.add_argument("--timesteps", type=_positive_int, default=20_000,
                   help="training steps (default 20000)")
    p.add_argument("--seed", type=_nonnegative_int, default=0,
                   help="training seed (default 0)")
    p.add_argument("--n-envs", type=_positive_int, default=1,
                   help="vectorised envs (default 1)")
    p.add_argument("--jobs", type=_positive_int, default=None,
                   help="1: DummyVecEnv in this process (default); more: SubprocVecEnv, one "
                        "process per env")
    p.add_argument("--checkpoint-every", type=_positive_int, default=None,
                   help="steps between checkpoints (default a tenth of --timesteps, >= 100)")
    p.add_argument("--eval-episodes", type=_positive_int, default=20,
                   help="episodes of the evaluation of the final model (default 20)")
    p.add_argument("--eval-seed", type=_nonnegative_int, default=0,
                   help="root seed of the evaluation (default 0: the traffic evaluate "
                        "--seed 0 sees)")
    p.add_argument("--out", required=True, help="output folder (a rerun resumes the training)")
    _add_keep_going_arg(p)
    p.set_defaults(func=cmd_train)
    return parser


_REPORT_INPUTS = ("access/summary.json", "combined/summary.json", "overtake/summary.json",
                  "curves/summary.json", "reproduce.json")
"""What `report` reads in its folder; with none of them there is nothing to report on."""
_RESUMABLE = frozenset({"access", "combined", "robustness", "sweep", "reproduce",
                        "validate-engines", "overtake", "evaluate", "train"})
"""Commands whose finished runs stay in --out and are resumed by the same command."""


def _resumable(args: argparse.Namespace) -> bool:
    # A single overtake scene is one run, not a resumable set of them.
    return args.command in _RESUMABLE and (args.command != "overtake" or args.all)


def _prepare_out(args: argparse.Namespace, argv: list[str] | None):
    """The --out folder as a context: checked, created if missing, locked while we write.

    Removed again on exit if this command created it and wrote nothing into it (a refusal
    after parsing leaves nothing behind). ``report`` only reads the folder's studies: it needs
    an existing folder with at least one, takes no lock (it may look at a folder that another
    command is still filling, and says so), and writes its report.md atomically.
    """
    import shlex

    from momentum_highway.outdir import OutDir, OutDirError, lock_holder

    command = shlex.join(["momentum-highway", *(sys.argv[1:] if argv is None else argv)])
    if args.command != "report":
        kind = "overtake --all" if args.command == "overtake" and args.all else args.command
        return OutDir(args.out, command=command, kind=kind)
    out = OutDir(args.out, command=command, lock=False, create=False)
    if not out.path.is_dir():
        raise OutDirError(f"--out {args.out}: no such folder")
    present = [name for name in _REPORT_INPUTS if (out.path / name).is_file()]
    if not present:
        raise OutDirError(f"--out {args.out} holds no study to report on (none of "
                          f"{', '.join(_REPORT_INPUTS)}); run `momentum-highway reproduce "
                          f"--out {args.out}` first")
    for name in present:  # a damaged summary must not pass for a study that was not run
        try:
            ok = isinstance(json.loads((out.path / name).read_text(encoding="utf-8")), dict)
        except (OSError, ValueError):
            ok = False
        if not ok:
            raise OutDirError(f"--out {args.out}: {name} is damaged (not a JSON object); "
                              "rerun the command that wrote it")
    holder = lock_holder(out.path)
    if holder is not None:
        print(f"momentum-highway report: note: {args.out} is still being written by "
              f"{holder.describe()}; the report covers what is finished so far",
              file=sys.stderr)
    return out


def _os_error_line(exc: OSError, args: argparse.Namespace) -> str:
    from momentum_highway.resultio import ResultWriteError

    # OSError's own text is "[Errno 28] No space left on device: 'path'"; say it plainly.
    if isinstance(exc, ResultWriteError) or not exc.strerror:
        line = str(exc)
    else:
        line = f"{exc.filename}: {exc.strerror}" if exc.filename else exc.strerror
    if _resumable(args):
        line += (f"; the runs finished so far stay in {args.out} (rerun the same command to "
                 "resume)")
    return line


def _check_scheduler(args: argparse.Namespace) -> None:
    """Fail in seconds, before any local stage, if --scheduler cannot be used as given."""
    address = getattr(args, "scheduler", None)
    if address is None:
        return
    if args.command == "overtake":
        if not args.all:
            raise ValueError("--scheduler needs --all (a single overtake scene runs here)")
    elif getattr(args, "jobs", None) is not None:
        raise ValueError("--jobs sets local worker processes; with --scheduler the cluster's "
                         "workers run the tasks (give one of the two)")
    from momentum_highway.experiments.runner import connect_scheduler

    connect_scheduler(address).close()


def main(argv: list[str] | None = None) -> int:
    from momentum_highway.engines import EngineUnavailable
    from momentum_highway.experiments.runner import ExecutorUnavailable
    from momentum_highway.interrupts import (
        interrupt_exit_code,
        interrupt_signal_name,
        termination_as_interrupt,
    )

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        # SIGTERM unwinds like Ctrl-C, so the lock, the workers and the files are left in order.
        with termination_as_interrupt(), _prepare_out(args, argv):
            _check_scheduler(args)
            return int(args.func(args) or 0)
    except (ValueError, EngineUnavailable, ExecutorUnavailable) as exc:
        # Bad input is the user's to fix: say what and where, without a traceback.
        print(f"momentum-highway {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        # A file that cannot be written (disk full, read-only folder): which, and why.
        print(f"momentum-highway {args.command}: error: {_os_error_line(exc, args)}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (interrupts.Terminated)
        kept = (f"; finished runs stay in {args.out}, rerun the same command to resume"
                if _resumable(args) else "")
        print(f"momentum-highway {args.command}: interrupted by {interrupt_signal_name(exc)}"
              f"{kept}", file=sys.stderr)
        return interrupt_exit_code(exc)


if __name__ == "__main__":
    sys.exit(main())
