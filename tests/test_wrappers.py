"""The momentum wrappers on real stock highway-env tasks (no mocks, a few simulated seconds)."""

from __future__ import annotations

import copy

import gymnasium as gym
import highway_env  # noqa: F401  (registers the stock ids)
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import momentum_highway  # noqa: F401
from momentum_highway.envs.wrappers import (
    MassAssignment,
    MomentumAccessGate,
    MomentumSpeedControl,
)
from momentum_highway.metrics import exposure
from momentum_highway.physics import delta_v
from momentum_highway.scenarios import COMBINED_ACCESS, AccessControlConfig, LogisticParams
from momentum_highway.units import kmh
from momentum_highway.vehicles import CAR, HGV, MOTORCYCLE, equal_fleet

STOCK_IDS = ["highway-v0", "highway-fast-v0", "merge-v0", "roundabout-v0", "intersection-v0"]
# A truck limited to 30 km/h: a motorcycle behind it gets v* = 8.3 + 6.5 m/s, well below the
# 21-24 m/s highway-env gives its vehicles, so the momentum cap binds.
CRAWLER = HGV.with_(name="crawler", v_max=kmh(30))
CAPPING_FLEET = equal_fleet((MOTORCYCLE, CRAWLER), name="capping")
# Admit every class I vehicle (motorcycles), refuse every other one.
MOTORCYCLES_ONLY = AccessControlConfig(
    reference_veh_per_min=12.0, class_boundaries=COMBINED_ACCESS.class_boundaries,
    logistics=(LogisticParams(1.0, 0.0, 1.0, 0.0), LogisticParams(0.0, 0.0, 1.0, 0.0),
               LogisticParams(0.0, 0.0, 1.0, 0.0)))


def _all_wrappers(env_id: str, **config):
    env = gym.make(env_id, config=config or None)
    return MomentumSpeedControl(MomentumAccessGate(MassAssignment(env)), compliance=0.8)


def _run(env, steps: int, seed: int = 0) -> list[dict]:
    """Infos of reset and of up to ``steps`` steps (idle action)."""
    _, info = env.reset(seed=seed)
    infos = [info]
    for _ in range(steps):
        *_, terminated, truncated, info = env.step(1)
        infos.append(info)
        if terminated or truncated:
            break
    return infos


@pytest.mark.parametrize("env_id", STOCK_IDS)
def test_every_stock_task_runs_wrapped(env_id):
    env = _all_wrappers(env_id)
    infos = _run(env, 3, seed=1)
    base = env.unwrapped
    m = infos[-1]["momentum"]
    table = m["vehicles"]
    assert len(table) == len(table["mass"]) == len(base.road.vehicles) > 0
    assert all(v.mass > 0 and v.kind for v in base.road.vehicles)
    assert m["ego_index"] >= 0 and table["ego"][m["ego_index"]]
    assert table["kind"][m["ego_index"]] == "car"  # the default ego kind
    # Simulated time: one policy step is 1 s whatever the simulation frequency.
    assert m["time"] == pytest.approx(len(infos) - 1)
    assert set(m["refused"]) == {"I", "II", "III"}
    env.close()


@pytest.mark.parametrize("env_id", ["highway-fast-v0", "intersection-v0"])
def test_check_env_wrapped_and_unwrapped(env_id):
    env = _all_wrappers(env_id, duration=5)
    check_env(env.unwrapped, skip_render_check=True)  # the hooks keep the base env sound
    check_env(env)  # the wrapped env, rebuilt from its spec (wrappers included) for render modes
    env.close()


def test_spec_rebuilds_the_wrappers():
    env = MomentumSpeedControl(MassAssignment(gym.make("highway-fast-v0"), seed=4),
                               compliance=0.3, ego="cap")
    again = env.spec.make()
    assert isinstance(again, MomentumSpeedControl) and isinstance(again.env, MassAssignment)
    assert again.policy.compliance == 0.3 and again.policy.ego == "cap"
    assert again.env.kinds.fleet == env.env.kinds.fleet


def test_later_spawns_get_masses_and_seeds_repeat():
    def episode(seed: int):
        env = MassAssignment(gym.make("intersection-v0",
                                      config={"spawn_probability": 1.0, "duration": 8}))
        _, info = env.reset(seed=seed)
        initial = {id(v) for v in env.unwrapped.road.vehicles}
        later, kinds = [], []
        for _ in range(8):
            *_, info = env.step(1)
            later += [v for v in env.unwrapped.road.vehicles if id(v) not in initial]
            initial |= {id(v) for v in env.unwrapped.road.vehicles}
        kinds = list(info["momentum"]["vehicles"]["kind"])
        return later, kinds, info["momentum"]["vehicles"]["mass"]

    later, kinds, masses = episode(7)
    assert later, "intersection-v0 spawned nothing in 8 s"
    fleet_kinds = {k.name: k for k in MassAssignment(gym.make("intersection-v0")).kinds.fleet.kinds}
    for v in later:
        kind = fleet_kinds[v.kind]
        assert (v.mass, v.v_max, v.LENGTH, v.color) == (kind.mass, kind.v_max, kind.length,
                                                        kind.color)
    again = episode(7)
    assert again[1] == kinds and np.array_equal(again[2], masses)  # same seed, same kinds
    assert episode(8)[1] != kinds


def test_ego_kind_is_configurable():
    env = MassAssignment(gym.make("highway-fast-v0"), ego_kind="hgv")
    _, info = env.reset(seed=0)
    ego = env.unwrapped.vehicle
    assert (ego.kind, ego.mass, ego.LENGTH) == ("hgv", HGV.mass, HGV.length)
    m = info["momentum"]
    assert m["vehicles"]["kind"][m["ego_index"]] == "hgv"


def test_compliant_targets_never_exceed_the_cap_and_the_others_ignore_it():
    env = MomentumSpeedControl(
        MassAssignment(gym.make("highway-fast-v0", config={"vehicles_count": 30}),
                       fleet=CAPPING_FLEET), compliance=0.5)
    env.reset(seed=2)
    base = env.unwrapped
    others = [v for v in base.road.vehicles if v is not base.vehicle]
    own = {id(v): v.target_speed for v in others}
    ignored = 0
    for _ in range(6):
        env.step(1)
        for v in others:
            if v.compliant:
                assert v.target_speed <= v.reference_speed + 1e-9
            else:
                assert v.target_speed == own[id(v)]  # untouched
                ignored += v.target_speed > v.reference_speed + 1.0
    assert {v.compliant for v in others} == {True, False}
    assert ignored > 0  # some non-compliant vehicle drives on above its v*


def test_compliance_zero_and_one():
    for share in (0.0, 1.0):
        env = MomentumSpeedControl(MassAssignment(gym.make("highway-fast-v0")), compliance=share)
        _, info = env.reset(seed=0)
        m = info["momentum"]["vehicles"]
        others = ~m["ego"]
        assert np.all(m["compliant"][others] == bool(share))


def test_ego_modes():
    def ego_after(mode: str):
        env = MomentumSpeedControl(MassAssignment(gym.make("highway-fast-v0"),
                                                  fleet=CAPPING_FLEET), ego=mode)
        env.reset(seed=2)
        for _ in range(4):
            *_, info = env.step(3)  # FASTER
        return env.unwrapped.vehicle, info["momentum"]

    ego, m = ego_after("cap")
    assert ego.MAX_SPEED == pytest.approx(min(ego.v_max, ego.reference_speed))
    assert ego.target_speed <= ego.reference_speed + 1e-9
    ego, m = ego_after("advice")
    assert ego.MAX_SPEED == CAR.v_max
    assert np.isfinite(m["vehicles"]["reference_speed"][m["ego_index"]])
    ego, m = ego_after("none")
    assert np.isnan(m["vehicles"]["reference_speed"][m["ego_index"]])


def test_info_agrees_with_delta_v_and_exposure_by_hand():
    env = MomentumSpeedControl(MassAssignment(gym.make("highway-fast-v0",
                                                       config={"vehicles_count": 30}),
                                              fleet=CAPPING_FLEET))
    infos = _run(env, 5, seed=2)
    m = infos[-1]["momentum"]["vehicles"]
    x, road, v, mass = m["position"], m["road"], m["speed"], m["mass"]
    radius = env.layer.controller.radius
    ds, do = exposure(x, road, v, mass, radius)
    np.testing.assert_allclose(m["dv_self"], ds)
    np.testing.assert_allclose(m["dv_other"], do)
    checked = 0
    for i in np.flatnonzero(m["dv_self"] > 0):
        ahead = [j for j in range(len(v)) if road[j] == road[i] and 0 < x[j] - x[i] <= radius
                 and v[j] <= v[i]]
        pairs = [delta_v(mass[i], mass[j], v[i], v[j]) for j in ahead]
        assert m["dv_self"][i] == pytest.approx(max(p[0] for p in pairs))
        assert m["dv_other"][i] == pytest.approx(max(p[1] for p in pairs))
        checked += 1
    assert checked > 0


def test_running_risk_is_the_sum_of_tick_exceedances():
    # highway-fast-v0: 1 policy step = 1 s = the control period, and the tick is the step's
    # last frame, so each info shows the dv that the tick integrated.
    env = MomentumSpeedControl(MassAssignment(gym.make("highway-fast-v0",
                                                       config={"vehicles_count": 30}),
                                              fleet=CAPPING_FLEET))
    infos = _run(env, 6, seed=2)
    ctrl = env.layer.controller
    final = infos[-1]["momentum"]["vehicles"]
    expected = {vid: [0.0, 0.0] for vid in final["id"]}
    for info in infos:
        m = info["momentum"]["vehicles"]
        for k, vid in enumerate(m["id"]):
            if vid in expected:
                expected[vid][0] += max(0.0, m["dv_self"][k] - ctrl.dv_self_max) * ctrl.period
                expected[vid][1] += max(0.0, m["dv_other"][k] - ctrl.dv_other_max) * ctrl.period
    got = {vid: [rs, ro] for vid, rs, ro in zip(final["id"], final["risk_self"],
                                                final["risk_other"], strict=True)}
    for vid in expected:
        np.testing.assert_allclose(got[vid], expected[vid], atol=1e-9)
    assert final["risk_self"].sum() + final["risk_other"].sum() > 0


def test_speed_control_runs_on_simulated_time_whatever_the_policy_frequency():
    ticks = {}
    for policy_hz in (1, 5):
        env = MomentumSpeedControl(MassAssignment(gym.make(
            "highway-v0", config={"policy_frequency": policy_hz, "vehicles_count": 10})))
        env.reset(seed=0)
        count = 0
        tick = env.layer.speed_tick

        def counted(tick=tick):
            nonlocal count
            count += 1
            tick()

        env.layer.speed_tick = counted
        for _ in range(2 * policy_hz):  # 2 s of simulated time
            env.step(1)
        ticks[policy_hz] = count
    assert ticks == {1: 2, 5: 2}


def test_refused_vehicles_are_not_created_and_are_counted():
    fleet = equal_fleet((MOTORCYCLE, CAR), name="two")
    env = MomentumAccessGate(MassAssignment(
        gym.make("intersection-v0", config={"spawn_probability": 1.0, "duration": 10}),
        fleet=fleet), access=MOTORCYCLES_ONLY)
    _, info = env.reset(seed=3)
    at_reset = info["momentum"]["refused"]["II"]
    for _ in range(8):
        *_, info = env.step(1)
        others = [v for v in env.unwrapped.road.vehicles if v is not env.unwrapped.vehicle]
        assert all(v.kind == "motorcycle" for v in others)  # every car was refused
    m = info["momentum"]
    assert m["refused"]["II"] > at_reset  # spawns during the episode were gated too
    assert m["refused"]["I"] == 0 and m["admitted"]["II"] == 0
    assert m["requested"]["II"] == m["refused"]["II"]


def test_gate_at_reset_on_highway_removes_before_the_first_observation():
    env = MomentumAccessGate(MassAssignment(gym.make("highway-fast-v0"),
                                            fleet=equal_fleet((MOTORCYCLE, CAR))),
                             access=MOTORCYCLES_ONLY)
    obs, info = env.reset(seed=0)
    base = env.unwrapped
    m = info["momentum"]
    kept = len(base.road.vehicles)
    assert kept == 1 + m["admitted"]["I"]  # the ego plus the admitted motorcycles
    assert m["refused"]["II"] > 0 and base.config["vehicles_count"] == sum(m["requested"].values())
    # The first observation is already that of the gated scene.
    assert np.array_equal(obs, base.observation_type.observe())


def test_gate_decisions_follow_the_controller():
    env = MomentumAccessGate(MassAssignment(gym.make("intersection-v0",
                                                     config={"spawn_probability": 1.0})))
    infos = _run(env, 6, seed=5)
    ctrl = env.layer.gate.controller
    # One controller step at reset, then one per second of simulated time.
    assert ctrl.steps == 1 + round(infos[-1]["momentum"]["time"])
    # Spawned after the last tick: decided already, counted at the next controller step.
    gate = env.layer.gate
    assert ctrl.requested_per_class.sum() + gate.pending == gate.requested.sum()
    assert ctrl.admitted_per_class.sum() + gate.pending >= gate.admitted.sum()


def test_risk_weight_lowers_the_reward_by_the_ego_risk():
    def rewards(weight: float):
        env = MomentumSpeedControl(MassAssignment(gym.make("highway-fast-v0",
                                                           config={"vehicles_count": 30}),
                                                  fleet=CAPPING_FLEET, ego_kind="motorcycle"),
                                   risk_weight=weight)
        env.reset(seed=2)
        out = []
        for _ in range(5):
            before = env.layer.ego_risk()
            _, r, *_ = env.step(3)
            out.append((r, env.layer.ego_risk() - before))
        return out

    plain, weighted = rewards(0.0), rewards(2.0)
    assert any(risk > 0 for _, risk in plain)
    for (r0, risk), (r1, _) in zip(plain, weighted, strict=True):
        assert r1 == pytest.approx(r0 - 2.0 * risk)


@pytest.mark.parametrize("make, match", [
    (lambda e: MomentumSpeedControl(MassAssignment(e), compliance=-0.1), "compliance"),
    (lambda e: MomentumSpeedControl(MassAssignment(e), compliance=1.5),
     r"compliance must be in \[0.0, 1.0\]"),
    (lambda e: MomentumSpeedControl(MassAssignment(e), ego="follow"), "ego must be one of"),
    (lambda e: MomentumSpeedControl(MassAssignment(e), radius=0), "radius"),
    (lambda e: MassAssignment(e, ego_kind="bus"), "ego_kind"),
    (lambda e: MassAssignment(e, fleet="combined"), "fleet"),
    (lambda e: MassAssignment(e, risk_weight=-1), "risk_weight"),
    (lambda e: MomentumAccessGate(MassAssignment(e), access=None), "access"),
    (lambda e: MassAssignment(MassAssignment(e)), "only once"),
    # Every argument of every wrapper: one line naming it and what it may be.
    (lambda e: MassAssignment(e, seed="abc"), r"seed must be None or an integer >= 0 \(got 'abc'\)"),
    (lambda e: MassAssignment(e, seed=-1), r"seed must be None or an integer >= 0"),
    (lambda e: MassAssignment(e, seed=1.5), r"seed must be None or an integer >= 0"),
    (lambda e: MassAssignment(e, seed=True), r"seed must be None or an integer >= 0"),
    (lambda e: MomentumAccessGate(MassAssignment(e), seed="abc"), "seed must be None or an"),
    (lambda e: MomentumSpeedControl(MassAssignment(e), seed=[1]), "seed must be None or an"),
    (lambda e: MassAssignment(e, ego_kind=[]), "ego_kind must be .* a non-empty sequence"),
    (lambda e: MassAssignment(e, ego_kind=3), "ego_kind must be"),
    (lambda e: MassAssignment(e, risk_weight=float("nan")), "risk_weight must be finite"),
    (lambda e: MomentumAccessGate(MassAssignment(e), access={}), "access must be a"),
    (lambda e: MomentumSpeedControl(MassAssignment(e), dv_self_max=0), "dv_self_max must be > 0"),
    (lambda e: MomentumSpeedControl(MassAssignment(e), dv_other_max="x"),
     "dv_other_max must be a number"),
    (lambda e: MomentumSpeedControl(MassAssignment(e), period=0), "period must be > 0"),
    (lambda e: MomentumSpeedControl(MassAssignment(e), period=float("inf")),
     "period must be finite"),
    (lambda e: MomentumSpeedControl(MassAssignment(e), compliance=float("nan")),
     r"compliance must be in \[0.0, 1.0\]"),
    (lambda e: MomentumSpeedControl(MassAssignment(e), v_min=-1), "v_min must be >= 0"),
    (lambda e: MomentumSpeedControl(MassAssignment(e), speed_actuation="max"),
     r"speed_actuation must be one of \['cap', 'hold', 'target'\]"),
    (lambda e: MomentumSpeedControl(MassAssignment(e), risk_weight=-2), "risk_weight must be >= 0"),
    (lambda e: MassAssignment(e, risk_weight=[1, 2]), "risk_weight must be a single number"),
    (lambda e: MomentumSpeedControl(MassAssignment(e), v_min=[1, 2]),
     "v_min must be a single number"),
    (lambda e: MomentumSpeedControl(MassAssignment(e), radius=[300, 200]),
     "radius must be a single number"),
    (lambda e: MomentumSpeedControl(MassAssignment(e), compliance=[0.5]),
     "compliance must be a single number"),
])
def test_bad_input_names_the_parameter(make, match):
    with pytest.raises(ValueError, match=match) as refused:
        make(gym.make("highway-fast-v0"))
    assert "\n" not in str(refused.value)  # one line


def test_speed_control_without_masses_says_what_to_do():
    env = MomentumSpeedControl(gym.make("highway-fast-v0"))
    with pytest.raises(ValueError, match="MassAssignment"):
        env.reset(seed=0)


def test_our_envs_are_refused():
    with pytest.raises(ValueError, match="runs its own momentum control"):
        MassAssignment(gym.make("momentum-overtake-v0"))


def test_a_deep_copy_steps_on_its_own():
    # highway-env's simplify() and tree-search agents deep-copy the env: the copy's hooks
    # must drive the copy, never the original.
    env = MomentumSpeedControl(MassAssignment(gym.make("intersection-v0")))
    env.reset(seed=0)
    env.step(1)
    clone = copy.deepcopy(env.unwrapped)
    clone.step(1)
    clone.step(1)
    assert env.layer.time == pytest.approx(1.0)
    assert clone.momentum_layer.time == pytest.approx(3.0)
    assert clone.momentum_layer.env is clone


class _FrameCounter:
    """Takes highway-env's "record video wrapper" place (``set_record_video_wrapper``), so it
    sees every simulation frame as RecordVideo would, drawn by highway-env's own ``render()``
    (not through the wrappers); counts the pixels of each frame in the given colours."""

    def __init__(self, env, colours) -> None:
        self.env, self.frames_per_sec = env.unwrapped, None
        self.colours = np.array([(r << 16) | (g << 8) | b for r, g, b in colours])
        self.stray: list[int] = []
        self.last = np.zeros(0, dtype=np.uint32)

    def _capture_frame(self) -> None:
        rgb = self.env.render()[..., :3].astype(np.uint32)
        packed = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
        self.stray.append(int(np.isin(packed, self.colours).sum()))
        self.last = packed


def test_every_vehicle_is_drawn_in_its_kinds_colour_in_every_frame():
    # highway-env recolours vehicles behind our back: intersection-v0's RegulatedRoad sets
    # ``color = None`` on a vehicle that must yield and deletes it when it may go, and then
    # VehicleGraphics draws highway-env's defaults (light blue for an IDM vehicle, yellow,
    # red once crashed). None of 120 frames (every simulation frame) may show them.
    from highway_env.vehicle.graphics import VehicleGraphics

    env = MassAssignment(gym.make("intersection-v0", render_mode="rgb_array", config={
        "screen_width": 300, "screen_height": 300, "scaling": 5.5 * 1.3 / 2}))
    counter = _FrameCounter(env, [VehicleGraphics.BLUE, VehicleGraphics.YELLOW,
                                  VehicleGraphics.RED])
    env.reset(seed=0)
    env.unwrapped.set_record_video_wrapper(counter)
    yielding = 0
    while len(counter.stray) < 120:
        *_, terminated, truncated, _ = env.step(1)
        counter._capture_frame()  # the step's last frame (RecordVideo takes it after step)
        yielding += sum(bool(getattr(v, "is_yielding", False))
                        for v in env.unwrapped.road.vehicles)
        if terminated or truncated:
            env.reset()
    env.close()
    assert yielding > 0  # the case highway-env recolours happened
    stray = np.array(counter.stray[:120])
    assert np.count_nonzero(stray) == 0, f"default colours in {np.count_nonzero(stray)} of 120"
    # and the kinds' own colours are there
    kinds = {(r << 16) | (g << 8) | b for r, g, b in
             (k.color for k in env.kinds.fleet.kinds)}
    assert np.isin(counter.last, list(kinds)).any()


class _DirectMeasures:
    """What the layer reports, computed directly from highway-env's vehicles after every
    frame: one ``SafetyAccumulator.update_vehicles`` per frame on freshly read attributes,
    road codes numbered in the order edges are first seen. Hooked in after the layer's own
    hooks, so it sees each frame's road as the layer does."""

    def __init__(self, env) -> None:
        from momentum_highway.envs.wrappers.hooks import scene_hooks

        self.base, self.layer = env.unwrapped, env.layer
        hooks = scene_hooks(env)
        hooks.scene.append(self.begin)
        hooks.frame.append(self.after_frame)
        self.acc, self.codes = None, {}

    def code(self, vehicle) -> int:
        return self.codes.setdefault(vehicle.lane_index[:2], len(self.codes))

    def begin(self) -> None:
        from momentum_highway.safety import SafetyAccumulator

        self.acc, self.codes = SafetyAccumulator(), {}
        for v in self.base.road.vehicles:  # the layer's tick at reset numbers these first
            self.code(v)

    def after_frame(self) -> None:
        from momentum_highway.envs.momentum_env import lane_positions

        rows = [v for v in self.base.road.vehicles if v.lane_index is not None]
        lanes = [v.lane_index for v in rows]
        targets = [getattr(v, "target_lane_index", None) or li
                   for v, li in zip(rows, lanes, strict=True)]
        self.acc.update_vehicles(
            self.layer.time, self.layer.dt, [v.momentum_id for v in rows],
            [self.code(v) for v in rows], [li[2] for li in lanes], lane_positions(rows),
            [v.speed for v in rows], [v.mass for v in rows],
            [getattr(v, "LENGTH", 5.0) for v in rows],
            target_lane=[t[2] if t[:2] == li[:2] else li[2]
                         for t, li in zip(targets, lanes, strict=True)])

    def check(self, info: dict) -> None:
        """The step's ``info["momentum"]`` against the direct computation, bit for bit."""
        from momentum_highway.envs.momentum_env import lane_positions

        m = info["momentum"]
        table, vehicles = m["vehicles"], list(self.base.road.vehicles)
        x = lane_positions(vehicles)
        road = np.array([self.code(v) for v in vehicles])
        speed = np.array([v.speed for v in vehicles], dtype=float)
        mass = np.array([v.mass for v in vehicles], dtype=float)
        dv_self, dv_other = exposure(x, road, speed, mass, self.layer.controller.radius)
        np.testing.assert_array_equal(table["id"], [v.momentum_id for v in vehicles])
        np.testing.assert_array_equal(table["kind"], [v.kind for v in vehicles])
        for name, want in (("position", x), ("road", road), ("speed", speed), ("mass", mass),
                           ("dv_self", dv_self), ("dv_other", dv_other),
                           ("ttc", [self.acc.ttc_now(v.momentum_id) for v in vehicles]),
                           ("target_speed", [getattr(v, "target_speed", np.nan)
                                             for v in vehicles]),
                           ("reference_speed", [getattr(v, "reference_speed", np.nan)
                                                for v in vehicles])):
            np.testing.assert_array_equal(table[name], want, err_msg=name)
        agents = m["agents"]
        for k, ego in enumerate(self.base.controlled_vehicles):
            totals = self.acc.totals(ego.momentum_id)
            assert agents["ttc"][k] == pytest.approx(self.acc.ttc_now(ego.momentum_id),
                                                     rel=0, abs=0, nan_ok=True)
            assert agents["injury_self"][k] == pytest.approx(totals["inj_self_s"], rel=0,
                                                             abs=0, nan_ok=True)
            assert agents["injury_other"][k] == pytest.approx(totals["inj_other_s"], rel=0,
                                                              abs=0, nan_ok=True)

    def check_totals(self) -> None:
        """Every vehicle's totals and every conflict event so far, bit for bit."""
        layer, direct = self.layer.safety.vehicle_table(), self.acc.vehicle_table()
        assert layer.keys() == direct.keys()
        for key in layer:
            np.testing.assert_array_equal(layer[key], direct[key], err_msg=key)
        layer, direct = self.layer.safety.events(), self.acc.events()
        for key in layer:
            np.testing.assert_array_equal(layer[key], direct[key], err_msg=key)


@pytest.mark.parametrize("env_id, config", [
    ("highway-fast-v0", {"vehicles_count": 30}),  # lane changes, conflicts
    ("merge-v0", {}),  # sine and curved lanes, several edges
    ("intersection-v0", {"spawn_probability": 0.9}),  # spawns after the frames, many edges
    ("highway-fast-v0", {"policy_frequency": 3}),  # ticks between policy steps
])
def test_cached_and_batched_frames_give_the_direct_numbers(env_id, config):
    """The layer caches what is fixed per vehicle and lane, reads each frame's vehicles in
    one pass and runs the frames' safety steps in one compiled call: every number in info,
    and every total and event of the measures, is what reading and computing each frame
    directly gives, to the last bit."""
    env = MomentumSpeedControl(MassAssignment(gym.make(env_id, config=config), seed=3),
                               seed=3, compliance=0.8)
    direct = _DirectMeasures(env)
    rng = np.random.default_rng(0)
    for episode in range(2):
        _, info = env.reset(seed=episode)
        env.action_space.seed(episode)
        direct.check(info)
        for _ in range(8):
            action = env.action_space.sample() if rng.random() < 0.5 else 1
            *_, terminated, truncated, info = env.step(action)
            direct.check(info)
            if terminated or truncated:
                break
        direct.check_totals()
    assert direct.acc.steps > 0
    env.close()
