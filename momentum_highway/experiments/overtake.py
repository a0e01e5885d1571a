"""The overtake case study (paper Sec. III-C): one scene, or the 3 x 3 grid."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from momentum_highway.physics import closing_speed_cap
from momentum_highway.units import to_kmh
from momentum_highway.vehicles import OVERTAKE_FOLLOWERS, OVERTAKE_LEADERS

LEADERS = ("hgv", "motorcycle", "stranded")
FOLLOWERS = ("motorcycle", "car", "hgv")


def expected_reference_speed(leader: str, follower: str, config: dict) -> float:
    """v* of the paper's formula for this pair (m/s): the plateau the follower should hold."""
    lead_kind, lead_speed = OVERTAKE_LEADERS[leader]
    f_kind = OVERTAKE_FOLLOWERS[follower]
    cap = closing_speed_cap(f_kind.mass, lead_kind.mass, config["dv_self_max"],
                            config["dv_other_max"])
    v_max = min(f_kind.v_max, config["v_max"])
    return float(max(config["v_min"], min(v_max, lead_speed + cap)))


def run_overtake(leader: str = "hgv", follower: str = "car", speed_control: bool = True, *,
                 video: str | Path | None = None, seed: int = 0,
                 config: dict | None = None) -> dict:
    """Run one overtake scene; returns ``{"trace": arrays, "summary": numbers}``.

    With ``video`` set, every simulation frame is rendered off-screen into that file.
    """
    from momentum_highway.video import RecordFrames

    cfg = {"leader": leader, "follower": follower, "speed_control": bool(speed_control)}
    cfg.update(config or {})
    env = gym.make("momentum-overtake-v0", config=cfg,
                   render_mode="rgb_array" if video else None)
    if video:
        env = RecordFrames(env, video)
    env.reset(seed=seed)
    base = env.unwrapped
    done = False
    info: dict = {}
    while not done:
        _, _, terminated, truncated, info = env.step(0)
        done = terminated or truncated
    video_path = env.close() if video else None
    trace = base.trace_arrays()
    summary = summarise_trace(trace, base.config, leader, follower)
    summary.update({
        "speed_control": bool(speed_control),
        "overtaken": bool(info.get("overtaken", False)),
        "crashed": bool(info.get("crashed", False)),
        "risk_self": base.tracker.records[base.follower.vid].risk_self,
        "risk_other": base.tracker.records[base.follower.vid].risk_other,
        "video": str(video_path) if video_path else None,
    })
    return {"trace": trace, "summary": summary}


def summarise_trace(trace: dict, config: dict, leader: str, follower: str) -> dict:
    t, v, gap = trace["t"], trace["speed"], trace["gap"]
    ds, do = trace["dv_self"], trace["dv_other"]
    in_range = (gap > 0) & (gap <= config["radius"])
    alongside = (gap > 0.0) & (gap < 50.0)  # the last 50 m before passing the leader
    t_notice = float(t[in_range][0]) if in_range.any() else None
    passed = gap < -20.0
    return {
        "leader": leader,
        "follower": follower,
        "expected_reference_kmh": to_kmh(expected_reference_speed(leader, follower, config)),
        "speed_at_notice_kmh": float(to_kmh(v[in_range][0])) if in_range.any() else None,
        "speed_alongside_kmh": float(to_kmh(np.mean(v[alongside]))) if alongside.any() else None,
        "min_speed_kmh": float(to_kmh(v.min())),
        "max_dv_self_kmh": float(to_kmh(ds.max())),
        "max_dv_other_kmh": float(to_kmh(do.max())),
        "time_dv_self_over_s": float(np.sum(ds > config["dv_self_max"]) * (t[1] - t[0])),
        "time_dv_other_over_s": float(np.sum(do > config["dv_other_max"]) * (t[1] - t[0])),
        "t_notice_s": t_notice,
        "t_passed_s": float(t[passed][0]) if passed.any() else None,
        "dv_self_max_kmh": to_kmh(config["dv_self_max"]),
        "dv_other_max_kmh": to_kmh(config["dv_other_max"]),
    }


def run_grid(speed_control: bool = True, *, video_dir: str | Path | None = None,
             seed: int = 0, config: dict | None = None) -> dict[tuple[str, str], dict]:
    """All 3 leaders x 3 followers; keys are (leader, follower)."""
    from tqdm.auto import tqdm

    results = {}
    pairs = [(lead, fol) for lead in LEADERS for fol in FOLLOWERS]
    for lead, fol in tqdm(pairs, desc="overtake grid", unit="scene"):
        video = None
        if video_dir is not None:
            video = Path(video_dir) / f"overtake_{lead}_{fol}.mp4"
        results[(lead, fol)] = run_overtake(lead, fol, speed_control, video=video, seed=seed,
                                            config=config)
    return results
