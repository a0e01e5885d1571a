"""Write docs/envs/ (one page per environment) from the code, so the pages cannot drift from it.

    python scripts/gen_env_pages.py            # rewrite docs/envs/*.md
    python scripts/gen_env_pages.py --check    # exit 1 if a committed page differs

Every value on the pages comes from the code: the default configs from ``Env.default_config()``
(and, for the gate envs, what their ``None`` keys resolve to in each scenario preset), the
spaces from a real ``gym.make(...)``, the ``info`` keys from a real ``reset`` and ``step``, the
wrapped stock tasks' ``info["momentum"]`` from a real wrapped run, the GIFs and their configs
from ``scripts/render_gallery.py``. What is written here by hand is the meaning and unit of each
key (a key without one stops the script: document it here).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "envs"
GALLERY = ROOT / "docs" / "gallery"
KMH = 3.6

#: Meaning and unit of every config key of our envs: key -> (unit, meaning).
CONFIG_DOCS: dict[str, tuple[str, str]] = {
    # highway-env's own keys
    "observation": ("", "highway-env's observation config: a dict with a `type`"),
    "action": ("", "highway-env's action config: a dict with a `type` (used with `agent`)"),
    "simulation_frequency": ("Hz", "simulation frames per simulated second"),
    "policy_frequency": ("Hz", "agent steps (`env.step`) per simulated second"),
    "other_vehicles_type": ("", "highway-env's class for other vehicles (ours place "
                                "`MomentumVehicle`s, which carry mass and kind)"),
    "screen_width": ("px", "width of a rendered frame"),
    "screen_height": ("px", "height of a rendered frame"),
    "centering_position": ("", "where the view centre sits in the frame, as fractions "
                               "[x, y] of its width and height"),
    "scaling": ("px/m", "zoom of the rendered frame"),
    "show_trajectories": ("", "draw the vehicles' past positions"),
    "render_agent": ("", "draw the agent's vehicle (highway-env)"),
    "offscreen_rendering": ("", "highway-env's off-screen switch; `None`: from "
                                "`render_mode` (our viewers render off-screen anyway)"),
    "manual_control": ("", "drive the agent with the keyboard (needs a window)"),
    "real_time_rendering": ("", "slow rendering down to simulated time (needs a window)"),
    "neighbour_vehicles_connected_lanes": ("", "look for leaders across lane ends (highway-env "
                                              ">= 1.12): a vehicle at the end of a lane sees "
                                              "the one just past it"),
    # every momentum env
    "speed_control": ("", "momentum speed control on the controlled road: each vehicle is "
                          "given the reference speed v* every `control_period`"),
    "speed_actuation": ("", "how v* acts on a vehicle: `\"target\"` (its desired speed), "
                            "`\"cap\"` (a hard upper bound) or `\"hold\"` (a commanded speed)"),
    "dv_self_max": ("m/s", "threshold of the speed change a vehicle may suffer in a collision "
                           "(23.19 km/h in the paper)"),
    "dv_other_max": ("m/s", "threshold of the speed change a vehicle may inflict (30.86 km/h "
                            "in the paper)"),
    "radius": ("m", "how far ahead a vehicle looks for the slower vehicles that set its v*"),
    "control_period": ("s", "period of the controllers (v*, the gate) and of the exposure"),
    "v_min": ("m/s", "floor of v* on the controlled road (the road's minimum speed)"),
    "duration": ("s", "episode length in simulated time (truncation)"),
    "agent": ("", "`True`: the tracked vehicle follows the agent's actions and v* only "
                  "advises it; `False`: every vehicle is IDM/MOBIL and the action is ignored"),
    "overlay": ("", "draw the text overlay (speeds, v*, dv) on rendered frames"),
    "crash_removal_delay": ("s", "how long a crashed vehicle stays before it is cleared"),
    "fast_neighbours": ("", "lane-membership cache for the neighbour search; `False`: "
                            "highway-env's own search"),
    "safety_measures": ("", "stream the surrogate safety measures (TTC, DRAC, TET, TIT) "
                            "every frame"),
    "trajectories": ("", "record a per-vehicle, per-frame trajectory table"),
    # overtake
    "leader": ("", "the slow vehicle ahead: `\"hgv\"` or `\"motorcycle\"` at 60 km/h, or "
                   "`\"stranded\"` (a standing car)"),
    "follower": ("", "the fast vehicle behind: `\"motorcycle\"`, `\"car\"` or `\"hgv\"`"),
    "v_max": ("m/s", "the road's speed limit, the follower's free speed"),
    "lanes": ("", "lanes of the highway, 2 to 16"),
    "road_length": ("m", "length of the highway"),
    "approach_time": ("s", "time at full speed before the leader enters the radius (sets "
                           "the initial gap)"),
    "follower_lane": ("", "`\"left\"`: the follower starts in the passing lane; `\"right\"`: "
                          "behind the leader"),
    "lane_change_min_acc_gain": ("m/s²", "MOBIL's incentive threshold of the follower "
                                         "(highway-env's default: 0.2)"),
    "initial_gap": ("m", "follower behind leader at the start; `None`: from `approach_time`"),
    # gate envs
    "scenario": ("", "the scenario preset (A-C access, A-F combined); `None`: the env's "
                     "default"),
    "gate_position": ("m", "where the gate stands, before the split; or `\"spawn\"` (at "
                           "arrival)"),
    "access_control": ("", "the ergodic access gate on: vehicles are admitted to main with "
                           "their class's probability, refused ones take alt"),
    "arrival_probability": ("1/period", "probability of one arrival per control period "
                                        "(all classes together)"),
    "approach_lanes": ("", "lanes of the approach road"),
    "main_lanes": ("", "lanes of the protected road (main)"),
    "reference_veh_per_min": ("veh/min", "the gate's reference flow r on main"),
    "compliance": ("", "share of vehicles that follow v*, in [0, 1]"),
    "advice_delay_s": ("s", "delay of v* (a multiple of `control_period`)"),
    "message_loss": ("", "probability a vehicle's state report is lost, in [0, 1)"),
    "mass_misreport": ("", "share of the heaviest kinds that declare a lighter mass"),
    "mass_misreport_factor": ("", "declared / true mass of those, in (0, 1]"),
    "mass_noise": ("", "relative sigma of the masses the controllers see"),
    "lane_change_model": ("", "`\"native\"` or `\"matched\"` (MOBIL and SUMO's LC2013 "
                              "tuned to change lanes alike)"),
    "mobil_politeness": ("", "MOBIL's politeness"),
    "mobil_min_acc_gain": ("m/s²", "MOBIL's incentive threshold"),
    "mobil_max_braking_imposed": ("m/s²", "MOBIL's limit on the braking imposed on others"),
    "mobil_lane_change_delay": ("s", "MOBIL's time between lane-change decisions"),
    "lc_strategic": ("", "SUMO LC2013 `lcStrategic` (SUMO engines only)"),
    "lc_cooperative": ("", "SUMO LC2013 `lcCooperative` (SUMO engines only)"),
    "lc_speed_gain": ("", "SUMO LC2013 `lcSpeedGain` (SUMO engines only)"),
    "lc_keep_right": ("", "SUMO LC2013 `lcKeepRight` (SUMO engines only)"),
    "lc_overtake_right": ("", "SUMO LC2013 `lcOvertakeRight` (SUMO engines only)"),
    "lc_speed_gain_right": ("", "SUMO LC2013 `lcSpeedGainRight` (SUMO engines only)"),
    "lc_lookahead_left": ("", "SUMO LC2013 `lcLookaheadLeft` (SUMO engines only)"),
    "lc_assertive": ("", "SUMO LC2013 `lcAssertive` (SUMO engines only)"),
    "lc_sigma": ("", "SUMO LC2013 `lcSigma` (SUMO engines only)"),
}

#: The ``info`` keys of our envs: key -> (unit, meaning).
INFO_DOCS: dict[str, tuple[str, str]] = {
    "time": ("s", "simulated time since reset"),
    "crashes": ("", "collisions since reset"),
    "crashes_controlled": ("", "collisions on the controlled road since reset"),
    "step_risk": ("m/s·s", "risk accrued in this step (the exposure above the thresholds)"),
    "speed": ("m/s", "the follower's speed"),
    "reference_speed": ("m/s", "the follower's v* (its advice under `\"agent\": True`)"),
    "dv_self": ("m/s", "speed change the follower would suffer striking the vehicle ahead"),
    "dv_other": ("m/s", "speed change it would inflict"),
    "overtaken": ("", "the follower has passed the leader"),
    "crashed": ("", "the follower has crashed"),
    "queue": ("", "arrivals waiting at the network entry"),
    "vehicles": ("", "vehicles on the road"),
    "pi": ("", "the access controller's output π (the next decisions use it)"),
    "yhat": ("veh/min", "the filtered admitted flow ŷ"),
}

#: ``info["momentum"]`` of the wrappers (documented in envs/wrappers/layer.py).
MOMENTUM_DOCS: dict[str, tuple[str, str]] = {
    "time": ("s", "simulated time since reset"),
    "ego_index": ("", "row of highway-env's first controlled vehicle in `vehicles`, -1 if none"),
    "requested": ("", "with a gate: class name -> vehicles that asked, since reset"),
    "admitted": ("", "with a gate: class name -> vehicles admitted"),
    "refused": ("", "with a gate: class name -> vehicles refused (never created)"),
    "pi": ("", "with a gate: the controller output the next decision uses"),
    "vehicles": ("table", "one row per vehicle on the road, columns below"),
    "agents": ("table", "one row per controlled vehicle, columns below"),
}
COLUMN_DOCS: dict[str, tuple[str, str]] = {
    "id": ("", "unique within the episode"),
    "row": ("", "its row in `vehicles`, -1 if not on the road"),
    "kind": ("", "`motorcycle`, `car`, `hgv`, ..."),
    "mass": ("kg", "the kind's mass"),
    "speed": ("m/s", "speed now"),
    "reference_speed": ("m/s", "v* of the last control tick (NaN before the first)"),
    "target_speed": ("m/s", "the IDM's or agent's target speed (NaN without one)"),
    "dv_self": ("m/s", "speed change it would suffer striking the vehicle ahead, now"),
    "dv_other": ("m/s", "speed change it would inflict, now"),
    "risk_self": ("m/s·s", "exposure above dv_self_max since it appeared"),
    "risk_other": ("m/s·s", "exposure above dv_other_max since it appeared"),
    "ego": ("", "a controlled vehicle"),
    "compliant": ("", "it follows v*"),
    "road": ("", "integer code of its highway-env edge"),
    "position": ("m", "along its lane"),
    "ttc": ("s", "time to collision with the vehicle ahead (inf: not closing)"),
    "injury_self": ("s", "time integral of P(MAIS3+) it would suffer (NHTSA frontal curve)"),
    "injury_other": ("s", "time integral of P(MAIS3+) it would inflict (rear-end curve)"),
}

#: What the gate envs' ``None`` keys resolve to: key -> getter on a ``GateSetup``.
SETUP_OF = {
    "scenario": lambda s: s.scenario,
    "gate_position": lambda s: s.gate_position,
    "access_control": lambda s: s.access_control,
    "speed_control": lambda s: s.speed_control,
    "arrival_probability": lambda s: s.arrival_probability,
    "approach_lanes": lambda s: s.network.approach_lanes,
    "main_lanes": lambda s: s.network.main_lanes,
    "dv_self_max": lambda s: s.speed.dv_self_max,
    "dv_other_max": lambda s: s.speed.dv_other_max,
    "radius": lambda s: s.speed.radius,
    "v_min": lambda s: s.v_min,
    "reference_veh_per_min": lambda s: s.access.reference_veh_per_min,
    "compliance": lambda s: s.robustness.compliance,
    "advice_delay_s": lambda s: s.robustness.advice_delay_s,
    "message_loss": lambda s: s.robustness.message_loss,
    "mass_misreport": lambda s: s.robustness.mass_misreport,
    "mass_misreport_factor": lambda s: s.robustness.mass_misreport_factor,
    "mass_noise": lambda s: s.robustness.mass_noise,
    "speed_actuation": lambda s: s.speed_actuation,
    "lane_change_model": lambda s: s.lane_change.model,
    "duration": lambda s: s.duration,
}

#: Per env: what it is, and what the gate and speed control change there (by hand).
ABOUT = {
    "momentum-overtake-v0": (
        "OvertakeEnv", "overtake",
        "The paper's overtake case study (Sec. III-C, its Fig. 11): a fast follower "
        "(motorcycle, car or HGV) closes on a slow leader (a 60 km/h HGV or motorcycle, or a "
        "stranded car) on a two-lane 130 km/h highway with a 60 km/h minimum speed, and "
        "overtakes it. The follower starts far enough behind to be at 130 km/h when the leader "
        "enters the 300 m radius.",
        "- **Speed control** (`speed_control`, on by default): every `control_period` the "
        "follower gets v*, the highest speed at which a collision with the slower vehicles "
        "within `radius` would keep both speed changes below `dv_self_max` and `dv_other_max`; "
        "`speed_actuation` says how v* acts. Off, the follower keeps 130 km/h; `info` still "
        "reports its `dv_self`, `dv_other` and `step_risk`.\n"
        "- **The gate**: none in this scene (one follower, one leader).\n"
        "- **`\"agent\": True`**: the follower is highway-env's action-driven vehicle, the "
        "`observation` and `action` configs apply and v* only advises "
        "(`info[\"reference_speed\"]`)."),
    "momentum-access-v0": (
        "AccessEnv", "access",
        "The access study (Sec. II-D): vehicles arrive on a two-lane approach, an ergodic "
        "access gate admits each to the protected road (main) with its momentum class's "
        "logistic probability, and refused vehicles take the alternative road (alt). Scenarios "
        "A-C are low, medium and high demand (1, 6 and 11 vehicles per class per minute).",
        "- **The gate** (`access_control`, on in every access scenario): each control period "
        "the controller compares the filtered admitted flow ŷ with the reference r and moves "
        "π; a vehicle reaching the gate is admitted with its class's probability p(π) "
        "(`info[\"pi\"]`, `info[\"yhat\"]`, and the observation).\n"
        "- **Speed control** (`speed_control`): off in the access study (the paper leaves "
        "speeds to the drivers); set it `True` and v* acts on main as in the combined study."),
    "momentum-combined-v0": (
        "CombinedEnv", "combined",
        "The combined study (Sec. IV): the same gate network with an 800 m three-lane "
        "130 km/h protected road and a fleet with 10 % slow HGVs. Scenarios A-F switch access "
        "control and speed control on and off (E and F: A and B with the demand cut to r).",
        "- **The gate** (`access_control`: C and D): as on `momentum-access-v0`, with the "
        "combined study's class boundaries and logistic functions; it halves the flow on main "
        "(r = 12 of 24 veh/min) and admits light vehicles more often.\n"
        "- **Speed control** (`speed_control`: B, D and F): every vehicle on main gets v* each "
        "control period; `speed_actuation` says how it acts, the robustness keys "
        "(`compliance`, `advice_delay_s`, ...) how far the vehicles follow it."),
}


def fmt(value) -> str:
    """A config value as the page shows it (speeds in m/s get km/h beside them elsewhere)."""
    if isinstance(value, float):
        if math.isinf(value) or math.isnan(value):
            return repr(value)
        return f"{value:.6g}"
    if isinstance(value, str):
        return json.dumps(value)
    if value is None:
        return "None"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)}: {fmt(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(fmt(v) for v in value) + "]"
    return repr(value)


def with_unit(value, unit: str) -> str:
    text = f"`{fmt(value)}`"
    if unit == "m/s" and isinstance(value, (int, float)) and not isinstance(value, bool):
        text += f" ({value * KMH:.4g} km/h)"
    return text


def doc_of(table: dict, key: str, where: str) -> tuple[str, str]:
    if key not in table:
        raise SystemExit(f"scripts/gen_env_pages.py: {where} key {key!r} has no meaning and "
                         "unit: add it to the script")
    return table[key]


def md(text: str) -> str:
    """``text`` with ``v*`` outside code spans escaped (it must not start italics)."""
    parts = text.split("`")
    return "`".join(p if i % 2 else p.replace("v*", "v\\*") for i, p in enumerate(parts))


def _cell(text: str) -> str:
    return md(text).replace("|", "\\|")


def make(env_id: str, config: dict | None = None):
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the stock tasks)

    import momentum_highway  # noqa: F401  (registers ours)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return gym.make(env_id, config=config or None)


def spaces_section(env, obs_note: str, act_note: str) -> list[str]:
    return ["## Spaces", "",
            "From `gym.make(...)` with the default config:", "",
            "```text",
            f"env.observation_space = {env.observation_space}",
            f"env.action_space      = {env.action_space}",
            "```", "", obs_note, "", act_note, ""]


def info_section(info: dict) -> list[str]:
    lines = ["## `info`", "",
             "What `reset` and `step` return in `info` (from a real step):", "",
             "| key | unit | meaning |", "|---|---|---|"]
    for key in info:
        unit, meaning = doc_of(INFO_DOCS, key, "info")
        lines.append(f"| `{key}` | {unit} | {_cell(meaning)} |")
    lines += ["", "`info[\"momentum\"]` is the wrappers' ([wrapped stock tasks]"
              "(stock-tasks.md#infomomentum)); our envs report the same quantities in the keys "
              "above, and the wrappers refuse to wrap them (they already carry masses).", ""]
    return lines


def gallery_scene(env_id: str):
    sys.path.insert(0, str(ROOT / "scripts"))
    import render_gallery

    return next((s for s in render_gallery.SCENES if s.env_id == env_id), None), render_gallery


def gif_lines(env_id: str, prefix: str = "../gallery/") -> list[str]:
    scene, gallery = gallery_scene(env_id)
    if scene is None or not (GALLERY / f"{env_id}.gif").is_file():
        return []
    return [f"![{env_id}]({prefix}{env_id}.gif)", "", f"*{md(scene.what)} Rendered by "
            "`python scripts/render_gallery.py`:*", "", "```text", gallery.code_of(scene),
            "```", ""]


def env_page(env_id: str) -> str:
    from momentum_highway.envs import ENTRY_POINTS
    from momentum_highway.scenarios import GATE_STUDIES, LANE_CHANGE_PARAMS, resolve_gate_setup

    _, study, what, controls = ABOUT[env_id]
    module, _, cls = ENTRY_POINTS[env_id].partition(":")
    env_cls = getattr(__import__(module, fromlist=[cls]), cls)
    config = env_cls.default_config()
    env = make(env_id)
    _, info0 = env.reset(seed=0)
    *_, info = env.step(0)
    gate = study != "overtake"
    lines = [f"# {env_id}", "",
             "<!-- Generated by scripts/gen_env_pages.py from the code; do not edit by hand. "
             "tests/test_env_pages.py checks it. -->", "",
             *gif_lines(env_id),
             md(what), "",
             "## Usage", "",
             "```python",
             "import gymnasium as gym",
             "",
             "import momentum_highway  # noqa: F401  (registers the envs)",
             "",
             f'env = gym.make("{env_id}", render_mode="rgb_array")',
             "obs, info = env.reset(seed=0)",
             "obs, reward, terminated, truncated, info = env.step(0)",
             "print(obs.shape, info[\"time\"])",
             "```", "",
             f"Class: `{ENTRY_POINTS[env_id].replace(':', '.')}`. Any key below can be passed "
             "in `config={...}` (SI units); an unknown key warns with the closest known one.", "",
             "## What the gate and speed control change here", "", md(controls), ""]
    lines += ["## Default configuration", "",
              f"`{cls}.default_config()`, every key"]
    if gate:
        default = env_cls.default_scenario
        setup = resolve_gate_setup(study, default, {}, None, warmup=0.0)
        lines[-1] += (f". `None` means *from the scenario preset*; beside it, what it "
                      f"resolves to in the default scenario, {default}")
    head = ["| key | default | unit | meaning |", "|---|---|---|---|"]
    lines[-1] += ":"
    lines += ["", *head]
    for key, value in config.items():
        unit, meaning = doc_of(CONFIG_DOCS, key, "config")
        row = f"| `{key}` | {with_unit(value, unit)}"
        if gate and value is None and key in SETUP_OF:
            row += f" ({default}: {with_unit(SETUP_OF[key](setup), unit)})"
        elif gate and value is None and key in LANE_CHANGE_PARAMS:
            row += " (the engine's own)"
        lines.append(row + f" | {unit} | {_cell(meaning)} |")
    lines.append("")
    if gate:
        lines += ["## Scenarios", "",
                  "What each preset sets (`config={\"scenario\": ...}`; the other keys as "
                  "above):", "",
                  "| scenario | access control | speed control | arrival probability "
                  "(per s) | demand (veh/min) | r (veh/min) | duration (s) |",
                  "|---|---|---|---|---|---|---|"]
        for name in GATE_STUDIES[study]:
            s = resolve_gate_setup(study, name, {}, None, warmup=0.0)
            lines.append(f"| {name} | {s.access_control} | {s.speed_control} | "
                         f"{s.arrival_probability:.4g} | {s.arrival_probability * 60:.4g} | "
                         f"{s.access.reference_veh_per_min:g} | {s.duration:g} |")
        lines.append("")
        obs_note = ("The observation is `\"MomentumGate\"`, the gate's state: π, ŷ (veh/min), "
                    "the error e = r - ŷ (veh/min), the entry queue, then the vehicles on main "
                    "per momentum class (I, II, III). Of highway-env's observations these envs "
                    "take `\"GrayscaleObservation\"` and `\"AttributesObservation\"` (no ego "
                    "vehicle here); the vehicle-centred ones are refused at construction.")
        act_note = ("The action space is highway-env's `DiscreteMetaAction`; the action is "
                    "ignored (every vehicle is IDM/MOBIL behind the gate, `agent` must stay "
                    "`False`).")
    else:
        obs_cfg = config["observation"]
        features = list(env.unwrapped.observation_type.features)
        obs_note = (f"The observation is highway-env's `\"{obs_cfg['type']}\"` of the "
                    f"follower: {obs_cfg.get('vehicles_count')} rows (the follower, then the "
                    f"nearest vehicle), features {', '.join(f'`{f}`' for f in features)}, "
                    "relative and normalised. Every highway-env observation type is accepted "
                    "(`\"TimeToCollision\"` only with `\"agent\": True`).")
        actions = env.unwrapped.action_type.actions
        act_note = ("The action space is highway-env's `DiscreteMetaAction`: "
                    + ", ".join(f"{k} `{v}`" for k, v in actions.items())
                    + ". It drives the follower only with `\"agent\": True`; otherwise the "
                    "follower is IDM/MOBIL and the action is ignored.")
    lines += spaces_section(env, obs_note, act_note)
    lines += info_section({**info0, **info})
    env.close()
    return "\n".join(lines)


STOCK = ("highway-v0", "highway-fast-v0", "merge-v0", "roundabout-v0", "intersection-v0",
         "racetrack-v0")
WRAPPER_LINE = ("env = MomentumSpeedControl(MomentumAccessGate(MassAssignment(env)), "
                "ego=\"cap\")")


def wrap(env):
    from momentum_highway.envs.wrappers import (
        MassAssignment,
        MomentumAccessGate,
        MomentumSpeedControl,
    )

    return MomentumSpeedControl(MomentumAccessGate(MassAssignment(env)), ego="cap")


def stock_page() -> str:
    lines = ["# Wrapped stock tasks", "",
             "<!-- Generated by scripts/gen_env_pages.py from the code; do not edit by hand. "
             "tests/test_env_pages.py checks it. -->", "",
             "Every task highway-env registers takes the three wrappers of "
             "`momentum_highway.envs.wrappers`, in any order: `MassAssignment` (kinds and "
             "masses from a fleet), `MomentumAccessGate` (refuses vehicles where the task "
             "spawns them) and `MomentumSpeedControl` (v* as the target speed of compliant "
             "vehicles). `tests/test_registry_conformance.py` runs every registered id through "
             "`check_env` wrapped, in a vector env and for determinism; `tests/test_wrappers.py` "
             "tests the tasks below one by one. How to use them: "
             "[Any highway-env task](../guide/highway-env.md#the-wrappers).", "",
             "```python",
             "import gymnasium as gym",
             "import highway_env  # noqa: F401  (registers the stock tasks)",
             "",
             "from momentum_highway.envs.wrappers import (",
             "    MassAssignment,",
             "    MomentumAccessGate,",
             "    MomentumSpeedControl,",
             ")",
             "",
             "env = gym.make(\"highway-fast-v0\", render_mode=\"rgb_array\")",
             WRAPPER_LINE,
             "obs, info = env.reset(seed=0)",
             "obs, reward, terminated, truncated, info = env.step(1)  # IDLE",
             "print(info[\"momentum\"][\"vehicles\"][\"mass\"])",
             "```", "",
             "## The tasks", "",
             "Spaces from `gym.make(id)` wrapped as above (the wrappers keep the task's "
             "spaces); the animations are `python scripts/render_gallery.py`'s.", "",
             "| task | animation | observation space | action space | tested by |",
             "|---|---|---|---|---|"]
    import re

    tested = re.search(r"STOCK_IDS = \[(.*?)\]", (ROOT / "tests" / "test_wrappers.py").read_text())
    one_by_one = set(re.findall(r'"([^"]+)"', tested.group(1))) if tested else set()
    info = None
    for env_id in STOCK:
        env = wrap(make(env_id))
        _, reset_info = env.reset(seed=0)
        info = info or reset_info
        gif = (f"![{env_id}](../gallery/{env_id}.gif){{ width=\"240\" }}"
               if (GALLERY / f"{env_id}.gif").is_file() else "–")
        tests = ("`test_wrappers.py`, " if env_id in one_by_one else "") + "the registry's"
        lines.append(f"| `{env_id}` | {gif} | `{env.observation_space}` | "
                     f"`{env.action_space}` | {tests} |")
        env.close()
    lines += ["", "The multi-agent tasks (`intersection-multi-agent-v0`, `-v1`) take them too, "
              "with one row per agent in `info[\"momentum\"][\"agents\"]` "
              "(`tests/test_wrappers_multi_agent.py`).", ""]
    m = info["momentum"]
    lines += ["## `info[\"momentum\"]`", "",
              "Every wrapped task adds `info[\"momentum\"]` (SI units; from a real reset of "
              "`highway-fast-v0` wrapped as above; the full description is the module "
              "docstring of `momentum_highway.envs.wrappers.layer`):", "",
              "| key | unit | meaning |", "|---|---|---|"]
    for key in m:
        unit, meaning = doc_of(MOMENTUM_DOCS, key, "info[\"momentum\"]")
        lines.append(f"| `{key}` | {unit} | {_cell(meaning)} |")
    for table in ("vehicles", "agents"):
        lines += ["", f"Columns of `info[\"momentum\"][\"{table}\"]` (a `VehicleTable`; "
                  "`.to_frame()` gives a DataFrame):", "",
                  "| column | unit | meaning |", "|---|---|---|"]
        for col in m[table].columns:
            unit, meaning = doc_of(COLUMN_DOCS, col, f"{table} column")
            lines.append(f"| `{col}` | {unit} | {_cell(meaning)} |")
    lines += ["", "## What the gate and speed control change here", "",
              "- **The gate** (`MomentumAccessGate`): each vehicle the task creates, at reset "
              "and during the episode, is classified by its maximum momentum and admitted "
              "with its class's logistic probability; a refused vehicle is never created "
              "(`requested`, `admitted`, `refused`, `pi`).",
              "- **Speed control** (`MomentumSpeedControl`): every `period` (1 s) the "
              "compliant vehicles get v* as their target speed (`speed_actuation`: `target`, "
              "`cap`, `hold`); the agent follows it under `ego=\"cap\"`, is only advised under "
              "`ego=\"advice\"`, and is left alone under `ego=\"none\"`. Without it the "
              "exposure is still measured (`dv_self`, `risk_self`, ...).",
              "- **`MassAssignment`** alone gives every vehicle a kind, a mass and its kind's "
              "size and colour; the other two need it.", ""]
    return md("\n".join(lines))


def index_page() -> str:
    lines = ["# Environments", "",
             "<!-- Generated by scripts/gen_env_pages.py from the code; do not edit by hand. -->",
             "", "One page per environment, as highway-env's docs have them: the animation, the "
             "`gym.make` line, the full default config with units, the spaces and `info`. "
             "Regenerated by `python scripts/gen_env_pages.py`.", "",
             "| id | page | what |", "|---|---|---|"]
    for env_id, (_, _, what, _) in ABOUT.items():
        lines.append(f"| `{env_id}` | [{env_id}]({env_id}.md) | {what.split(': ')[0]} |")
    lines.append("| stock highway-env tasks | [Wrapped stock tasks](stock-tasks.md) | "
                 "highway-v0, merge-v0, roundabout-v0, intersection-v0, racetrack-v0, ... under "
                 "the momentum wrappers |")
    return "\n".join(lines) + "\n"


def render() -> dict[str, str]:
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    pages = {f"{env_id}.md": env_page(env_id) + "\n" for env_id in ABOUT}
    pages["stock-tasks.md"] = stock_page() + "\n"
    pages["index.md"] = index_page()
    return pages


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="do not write; exit 1 if a page is out of date")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    pages = render()
    if args.check:
        stale = [n for n, text in pages.items()
                 if not (OUT / n).is_file() or (OUT / n).read_text() != text]
        if stale:
            print(f"docs/envs/ is out of date ({', '.join(stale)}): run "
                  "python scripts/gen_env_pages.py", file=sys.stderr)
            return 1
        return 0
    OUT.mkdir(parents=True, exist_ok=True)
    for name, text in pages.items():
        (OUT / name).write_text(text)
        print(f"wrote docs/envs/{name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
