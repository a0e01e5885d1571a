"""Render the gallery: one short animated GIF per environment, headless, and its page.

    python scripts/render_gallery.py                          # every scene -> docs/gallery/
    python scripts/render_gallery.py --only intersection-v0   # one scene
    python scripts/render_gallery.py --out /tmp/g --no-page   # elsewhere, without the page

Our three registered envs and a handful of stock highway-env tasks under our wrappers
(``MassAssignment``, ``MomentumAccessGate``, ``MomentumSpeedControl``), rendered off-screen
(``SDL_VIDEODRIVER=dummy``, ``render_mode="rgb_array"``) through
:class:`momentum_highway.video.RecordFrames`: every simulation frame, strided to ``FPS``,
then downscaled to at most ``WIDTH`` pixels wide. ``docs/gallery.md`` is written from the
same table, with each scene's config, so the page shows exactly what made each GIF.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "gallery"
PAGE = ROOT / "docs" / "gallery.md"
FPS = 8.0  # GIF frames per simulated second
WIDTH = 480  # px, the widest a GIF gets (unless its scene says otherwise)


@dataclass(frozen=True)
class Scene:
    env_id: str
    what: str
    config: dict = field(default_factory=dict)
    #: wrappers, outermost last, with their keyword arguments; empty for our own envs
    wrappers: tuple[tuple[str, dict], ...] = ()
    warmup: float = 0.0  # simulated s before recording starts
    record: float = 4.0  # simulated s recorded
    action: int | None = 1  # the agent's action every step (1: IDLE); None: zeros (continuous)
    width: int = WIDTH  # px, the widest this GIF gets


WRAPPED = (("MassAssignment", {}), ("MomentumAccessGate", {}),
           ("MomentumSpeedControl", {"ego": "cap"}))

SCENES: tuple[Scene, ...] = (
    Scene("momentum-overtake-v0",
          "The paper's overtake case: a 2.5 t car (blue) closes on a 60 km/h HGV (purple) "
          "under momentum speed control, slows to v* and passes.",
          {"leader": "hgv", "follower": "car", "duration": 60},
          warmup=20.0, record=5.0, width=720),
    Scene("momentum-access-v0",
          "The access study's gate network, scenario C: the gate admits each vehicle with its "
          "momentum class's probability; refused vehicles take the alternative road.",
          {"scenario": "C", "duration": 200},
          warmup=60.0, record=5.0),
    Scene("momentum-combined-v0",
          "The combined study, scenario D (access and speed control) on the 800 m three-lane "
          "protected road.",
          {"scenario": "D", "duration": 200},
          warmup=60.0, record=5.0),
    Scene("highway-fast-v0",
          "Stock highway-fast-v0 with masses (orange motorcycles, blue cars, purple HGVs), the "
          "gate at spawn and v* as every vehicle's target speed; the agent (green) is capped.",
          {"vehicles_count": 20, "duration": 20}, WRAPPED, record=5.0),
    Scene("merge-v0", "Stock merge-v0 under the three wrappers.", {"duration": 20}, WRAPPED,
          record=5.0),
    Scene("roundabout-v0", "Stock roundabout-v0 under the three wrappers.",
          {"duration": 20}, WRAPPED, record=4.0, width=300),
    Scene("intersection-v0",
          "Stock intersection-v0 with the access gate where the task spawns its vehicles.",
          {"duration": 20, "spawn_probability": 0.8}, WRAPPED, record=5.0, width=320),
    Scene("racetrack-v0", "Stock racetrack-v0 (continuous steering) under the three wrappers.",
          {"duration": 20, "other_vehicles": 3}, WRAPPED, record=4.0, action=None,
          width=300),
)


def scene(env_id: str) -> Scene:
    for s in SCENES:
        if s.env_id == env_id:
            return s
    raise SystemExit(f"--only must be one of {[s.env_id for s in SCENES]} (got {env_id!r})")


def make_env(s: Scene):
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the stock tasks)

    import momentum_highway  # noqa: F401  (registers ours)
    from momentum_highway.envs import wrappers

    env = gym.make(s.env_id, render_mode="rgb_array", config=dict(s.config))
    for name, kwargs in s.wrappers:
        env = getattr(wrappers, name)(env, **kwargs)
    return env


def render(s: Scene, out_dir: Path, seed: int = 0) -> Path:
    """Run scene ``s`` and write ``out_dir/<env_id>.gif``; returns the path."""
    import imageio.v2 as imageio
    import numpy as np
    from PIL import Image

    from momentum_highway.video import RecordFrames, read_video

    env = make_env(s)
    env.reset(seed=seed)
    base = env.unwrapped
    act = (s.action if s.action is not None
           else np.zeros(env.action_space.shape, env.action_space.dtype))
    step_s = 1.0 / base.config["policy_frequency"]
    t = 0.0
    while t < s.warmup - 1e-9:  # no recording yet
        env.step(act)
        t += step_s
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "raw.gif"
        rec = RecordFrames(env, raw, gif_fps=FPS)
        t = 0.0
        while t < s.record - 1e-9:
            *_, terminated, truncated, _ = rec.step(act)
            t += step_s
            if terminated or truncated:
                break
        rec.close()
        frames = read_video(raw)
    h, w = frames.shape[1:3]
    scale = min(1.0, s.width / w)
    size = (max(2, round(w * scale)), max(2, round(h * scale)))
    small = [np.asarray(Image.fromarray(f).resize(size, Image.LANCZOS)) for f in frames]
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{s.env_id}.gif"
    imageio.mimsave(path, small, format="GIF", duration=1000.0 / FPS, loop=0)
    return path


def code_of(s: Scene) -> str:
    """The Python that builds the scene's env (run by tests/test_docs.py, shown beside its GIF)."""
    config = ", ".join(f"{json.dumps(k)}: {json.dumps(v) if isinstance(v, str) else repr(v)}"
                       for k, v in s.config.items())
    lines = [f'env = gym.make("{s.env_id}", render_mode="rgb_array",',
             f"               config={{{config}}})"]
    for name, kwargs in s.wrappers:
        args = "".join(f", {k}={v!r}" for k, v in kwargs.items())
        lines.append(f"env = {name}(env{args})")
    frames = int(gym_frequency(s))
    stride = max(1, int(round(frames / FPS)))
    every = "every frame" if stride == 1 else f"every {stride}nd frame"
    lines += ["obs, info = env.reset(seed=0)",
              f"# {s.warmup:g} s unrecorded, {s.record:g} s recorded ({every} of {frames}/s), "
              f"{s.width} px wide",
              "env.close()"]
    return "\n".join(lines)


def gym_frequency(s: Scene) -> float:
    """The scene's simulation frames per simulated second."""
    env = make_env(s)
    try:
        return float(env.unwrapped.config["simulation_frequency"])
    finally:
        env.close()


IMPORTS = """import gymnasium as gym
import highway_env  # noqa: F401  (registers the stock tasks)

import momentum_highway  # noqa: F401  (registers ours)
from momentum_highway.envs.wrappers import (MassAssignment, MomentumAccessGate,
                                            MomentumSpeedControl)"""


def write_page(paths: dict[str, Path]) -> None:
    lines = [
        "# Gallery",
        "",
        "<!-- Generated by scripts/render_gallery.py; do not edit by hand. -->",
        "",
        "One short animation per environment: our three registered envs and stock highway-env",
        "tasks under our wrappers, rendered headlessly by `python scripts/render_gallery.py`",
        "and downscaled. A GIF keeps every simulation frame of the envs that simulate 5 frames",
        "per second (`momentum-access-v0`, `momentum-combined-v0`, `highway-fast-v0`) and",
        "every second frame of those that simulate 15 (7.5 per simulated second); each plays",
        f"at {FPS:g} frames per second, so the 5 Hz scenes run {FPS / 5:g} times faster than",
        "real time and the others at about real time.",
        "Vehicles are drawn at their kind's size and colour: orange motorcycles, blue cars,",
        "purple HGVs, the agent in green. How to build these yourself:",
        "[Any highway-env task](guide/highway-env.md). Each environment's default config, spaces",
        "and `info` are on its page under [Environments](envs/index.md).",
        "",
        "Each block below builds the scene's env as the script does; the blocks run in order",
        "(`tests/test_docs.py` runs them), after these imports:",
        "",
        "```python", IMPORTS, "```", "",
    ]
    for s in SCENES:
        if s.env_id not in paths:
            continue
        own = s.env_id.startswith("momentum-")
        link = (f"[the {s.env_id} page](envs/{s.env_id}.md)" if own
                else "[Wrapped stock tasks](envs/stock-tasks.md)")
        lines += [f"## {s.env_id}", "", s.what, "", f"Config, spaces and `info`: {link}.", "",
                  f"![{s.env_id}](gallery/{s.env_id}.gif)", "",
                  "```python", code_of(s), "```", ""]
    PAGE.write_text("\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", action="append", help="an env id (repeatable)")
    parser.add_argument("--out", type=Path, default=OUT, help="folder for the GIFs")
    parser.add_argument("--no-page", action="store_true", help="do not write docs/gallery.md")
    args = parser.parse_args(argv)
    chosen = [scene(e) for e in args.only] if args.only else list(SCENES)
    paths = {}
    for s in chosen:
        path = render(s, args.out)
        paths[s.env_id] = path
        print(f"{path} ({path.stat().st_size / 1024:.0f} KiB)")
    if not args.no_page:
        if args.only:
            paths = {s.env_id: args.out / f"{s.env_id}.gif" for s in SCENES
                     if (args.out / f"{s.env_id}.gif").exists()}
        write_page(paths)
    return 0


if __name__ == "__main__":
    sys.exit(main())
