"""``momentum-highway`` command line: one subcommand per study or figure."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def _print_summary(summary: dict) -> None:
    print(json.dumps(summary, indent=2, default=str))


def cmd_curves(args: argparse.Namespace) -> int:
    from momentum_highway.plots_injury import injury_curves_figures

    result = injury_curves_figures(args.out)
    print(f"wrote {', '.join(result['figures'])} and {Path(args.out) / 'summary.json'}")
    print(f"1 % MAIS3+: frontal {result['mais3_1pct_frontal_kmh']:.2f} km/h, "
          f"rear {result['mais3_1pct_rear_kmh']:.2f} km/h")
    return 0


def cmd_overtake(args: argparse.Namespace) -> int:
    from momentum_highway.experiments.overtake import run_grid, run_overtake
    from momentum_highway.experiments.runner import write_json_atomic
    from momentum_highway.plots import plot_overtake, plot_overtake_grid

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    speed_control = not args.no_speed_control
    config = {"duration": args.duration} if args.duration else None
    t0 = time.perf_counter()
    if args.all:
        video_dir = out / "videos" if args.videos else None
        results = run_grid(speed_control, video_dir=video_dir, seed=args.seed, config=config)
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
                          seed=args.seed, config=config)
    fig = plot_overtake(result["trace"], result["summary"],
                        out / f"overtake_{args.leader}_{args.follower}.png")
    summary = dict(result["summary"], figures=[fig.name],
                   wall_time_s=time.perf_counter() - t0)
    write_json_atomic(summary, out / "summary.json")
    _print_summary(summary)
    print(f"wrote {fig}" + (f", {result['summary']['video']}" if video else "")
          + f" and {out / 'summary.json'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="momentum-highway",
        description="Momentum-based access and speed control on highway-env "
                    "(Wieberneit et al., arXiv 2509.12944).",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("curves", help="NHTSA injury curves and their 1 %% MAIS3+ thresholds")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_curves)

    p = sub.add_parser("overtake", help="overtake scene(s) of the speed-control case study")
    p.add_argument("--leader", default="hgv", choices=["hgv", "motorcycle", "stranded"])
    p.add_argument("--follower", default="car", choices=["motorcycle", "car", "hgv"])
    p.add_argument("--no-speed-control", action="store_true",
                   help="drive at the speed limit (the uncontrolled baseline)")
    p.add_argument("--all", action="store_true", help="the 3 x 3 grid and the paper's figure")
    p.add_argument("--videos", action="store_true", help="with --all: one mp4 per scene")
    p.add_argument("--video", type=Path, default=None,
                   help="video path (.mp4 H.264, or .gif); default OUT/overtake_L_F.mp4")
    p.add_argument("--no-video", action="store_true", help="skip rendering")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_overtake)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        # Bad input is the user's to fix: say what and where, without a traceback.
        print(f"momentum-highway {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
