"""Surrogate safety measures and injury-weighted exposure against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from momentum_highway.physics import delta_v
from momentum_highway.safety import (
    SafetyAccumulator,
    closing_delta_v,
    drac,
    following_pairs,
    injury_weighted_exposure,
    measures_from_trajectories,
    time_exposed_ttc,
    time_integrated_ttc,
    time_to_collision,
)
from momentum_highway.trajectories import TRAJECTORY_KEYS, TrajectoryRecorder, load_trajectories

MPH = 0.44704  # m/s per mph (the NHTSA curves are stated in mph)
FRONTAL_MAIS3 = (-6.9774, 0.1620)  # DESIGN.md table, Wang 2022
REAR_MAIS3 = (-8.0329, 0.1793)


def p_nhtsa(coef, dv):
    """P(MAIS3+ | dv) by hand: 1 / (1 + exp(-(b0 + b1 dv_mph)))."""
    b0, b1 = coef
    return 1.0 / (1.0 + math.exp(-(b0 + b1 * dv / MPH)))


# --- the measures on arrays ------------------------------------------------------------------

def test_ttc_of_two_vehicles_at_constant_speeds():
    # 40 m bumper gap, 30 m/s behind 20 m/s: 4 s.
    assert time_to_collision(40.0, 30.0, 20.0) == pytest.approx(4.0)
    assert time_to_collision(40.0, 20.0, 30.0) == math.inf  # opening
    assert time_to_collision(40.0, 25.0, 25.0) == math.inf  # equal speeds
    assert math.isnan(time_to_collision(-1.0, 30.0, 20.0))  # bodies overlap: alongside
    assert time_to_collision(np.nan, 30.0, 20.0) == math.inf  # no leader
    batch = time_to_collision([40.0, 10.0], [30.0, 30.0], [20.0, 25.0])
    np.testing.assert_allclose(batch, [4.0, 2.0])


def test_drac_of_a_closing_pair():
    # (v_f - v_l)^2 / (2 g) = 10^2 / 80 = 1.25 m/s^2
    assert drac(40.0, 30.0, 20.0) == pytest.approx(1.25)
    assert drac(40.0, 20.0, 30.0) == 0.0  # no braking needed: a true zero
    assert math.isnan(drac(0.0, 30.0, 20.0))


def test_tet_and_tit_over_a_known_series():
    ttc = [5.0, 2.5, 1.0, math.inf, math.nan, 2.0]
    # under 3 s: 2.5, 1.0, 2.0 -> 3 steps of 0.5 s; TIT = (0.5 + 2.0 + 1.0) * 0.5
    assert time_exposed_ttc(ttc, 0.5) == pytest.approx(1.5)
    assert time_integrated_ttc(ttc, 0.5) == pytest.approx(1.75)
    assert time_exposed_ttc(ttc, 0.5, threshold=1.5) == pytest.approx(0.5)
    both = time_exposed_ttc([ttc, [1.0] * 6], 0.5)
    np.testing.assert_allclose(both, [1.5, 3.0])


def test_injury_weighted_exposure_of_a_known_dv_series():
    dv = [0.0, 5.0, 10.0, math.nan]  # m/s; 0 and NaN (no closing, no leader) do not count
    want_f = (p_nhtsa(FRONTAL_MAIS3, 5.0) + p_nhtsa(FRONTAL_MAIS3, 10.0)) * 0.2
    want_r = (p_nhtsa(REAR_MAIS3, 5.0) + p_nhtsa(REAR_MAIS3, 10.0)) * 0.2
    assert injury_weighted_exposure(dv, 0.2) == pytest.approx(want_f, rel=1e-12)
    assert injury_weighted_exposure(dv, 0.2, kind="rear") == pytest.approx(want_r, rel=1e-12)


def test_max_delta_v_uses_the_masses():
    dvf, dvl = closing_delta_v(2000.0, 20000.0, 30.0, 20.0)
    assert dvf == pytest.approx(20000 / 22000 * 10)
    assert dvl == pytest.approx(2000 / 22000 * 10)
    assert (dvf, dvl) == pytest.approx(delta_v(2000.0, 20000.0, 30.0, 20.0))
    assert closing_delta_v(2000.0, 20000.0, 20.0, 30.0) == (0.0, 0.0)  # opening


def test_following_pairs_same_lane_and_target_lane():
    # vehicles: 0 in lane 1 changing to lane 0; 1 ahead in lane 0; 2 ahead in lane 1.
    out = following_pairs(["r", "r", "r"], [1, 0, 1], [0.0, 30.0, 60.0], [5.0, 5.0, 5.0],
                          target_lane=[0, 0, 1])
    pairs = set(zip(out["follower"].tolist(), out["leader"].tolist(), strict=True))
    assert (0, 2) in pairs and (0, 1) in pairs  # a leader on each lane while changing
    gaps = {(f, ld): g for f, ld, g in zip(out["follower"], out["leader"], out["gap"],
                                          strict=True)}
    assert gaps[(0, 1)] == pytest.approx(25.0)
    assert gaps[(0, 2)] == pytest.approx(55.0)
    assert (1, -1) in pairs and (2, -1) in pairs  # front vehicles: no leader
    # Without the lane change vehicle 1 is no one's leader.
    out = following_pairs(["r", "r", "r"], [1, 0, 1], [0.0, 30.0, 60.0], [5.0, 5.0, 5.0])
    assert 1 not in out["leader"].tolist()
    # Another road is never followed.
    out = following_pairs(["a", "b"], [0, 0], [0.0, 30.0], [5.0, 5.0])
    assert out["leader"].tolist() == [-1, -1]


# --- the streaming accumulator -----------------------------------------------------------------

def _closing_pair(acc, steps, dt):
    """Car (2 t, 30 m/s) from x = 0 behind an HGV (20 t, 20 m/s) from x = 50, 5 m long each."""
    for k in range(steps):
        t = k * dt
        acc.update_vehicles(t, dt, [0, 1], ["r", "r"], [0, 0], [30.0 * t, 50.0 + 20.0 * t],
                            [30.0, 20.0], [2000.0, 20000.0], [5.0, 5.0])


def test_accumulator_two_vehicles_hand_computed():
    dt, steps = 0.1, 41  # t = 0 .. 4.0 s; gap = 45 - 10 t, TTC = 4.5 - t
    acc = SafetyAccumulator()
    _closing_pair(acc, steps, dt)
    times = np.arange(steps) * dt
    ttc = 4.5 - times
    under = (ttc > 0) & (ttc < 3.0)
    table = acc.vehicle_table()
    car = int(np.nonzero(table["id"] == 0)[0][0])
    assert table["time_s_all"][car] == pytest.approx(steps * dt)
    assert table["tet_s_all"][car] == pytest.approx(under.sum() * dt)
    assert table["tit_s2_all"][car] == pytest.approx(((3.0 - ttc) * under).sum() * dt)
    assert table["min_ttc_s_all"][car] == pytest.approx(ttc[-1])
    assert table["max_drac_all"][car] == pytest.approx(100.0 / (2 * (45 - 10 * times[-1])))
    dvf, dvl = delta_v(2000.0, 20000.0, 30.0, 20.0)
    assert table["inj_self_s_all"][car] == pytest.approx(steps * dt * p_nhtsa(FRONTAL_MAIS3, dvf))
    assert table["inj_other_s_all"][car] == pytest.approx(steps * dt * p_nhtsa(REAR_MAIS3, dvl))
    hgv = 1 - car
    assert table["inj_received_s_all"][hgv] == pytest.approx(table["inj_other_s_all"][car])
    assert table["min_ttc_s_all"][hgv] == math.inf  # never closing on anyone
    assert math.isnan(table["max_drac_all"][hgv])  # never had a vehicle ahead
    assert acc.ttc_now(0) == pytest.approx(ttc[-1])

    ev = acc.events()
    assert ev["follower"].tolist() == [0] and ev["leader"].tolist() == [1]
    assert ev["t_start"][0] == pytest.approx(times[under][0])
    assert ev["duration_s"][0] == pytest.approx(under.sum() * dt)
    assert ev["min_ttc_s"][0] == pytest.approx(ttc[-1])
    assert ev["closing_speed"][0] == pytest.approx(10.0)
    assert ev["dv_follower"][0] == pytest.approx(dvf)
    assert ev["max_delta_v"][0] == pytest.approx(max(dvf, dvl))
    assert ev["open_at_end"].tolist() == [True]  # still in conflict when the run ended
    assert table["conflicts_all"][car] == 1 and table["conflicts_as_leader_all"][hgv] == 1


def test_conflict_events_split_when_the_ttc_recovers():
    acc = SafetyAccumulator()
    for k, gap in enumerate([40.0, 20.0, 40.0, 20.0, 20.0, 40.0]):  # TTC 4, 2, 4, 2, 2, 4
        acc.update_pairs(k * 1.0, 1.0, [0, 1], [1, -1], [gap, np.nan], [30.0, 20.0],
                         [20.0, np.nan], [2000.0, 2000.0], [2000.0, np.nan])
    ev = acc.events()
    assert ev["t_start"].tolist() == [1.0, 3.0]
    assert ev["duration_s"].tolist() == [1.0, 2.0]
    assert ev["ttc_conflict"].all() and not ev["drac_conflict"].any()  # DRAC 2.5 < 3
    assert not ev["open_at_end"].any()
    # A DRAC conflict with a TTC above 3 s: 20 m/s closing at 70 m (TTC 3.5 s, DRAC 2.86)
    # is none; at 60 m (TTC 3 s, DRAC 3.33) it is a DRAC conflict only.
    acc = SafetyAccumulator()
    for k, gap in enumerate([70.0, 60.0]):
        acc.update_pairs(k, 1.0, [0], [1], [gap], [40.0], [20.0], [2000.0], [2000.0])
    ev = acc.events()
    assert ev["t_start"].tolist() == [1.0]
    assert ev["drac_conflict"].tolist() == [True] and ev["ttc_conflict"].tolist() == [False]


def test_lane_change_is_measured_toward_the_target_lane():
    # The leader is in lane 0, the follower in lane 1: no pair without a lane change ...
    plain = SafetyAccumulator()
    for k in range(5):
        t = 0.1 * k
        plain.update_vehicles(t, 0.1, [0, 1], ["r", "r"], [1, 0], [30 * t, 50 + 20 * t],
                              [30.0, 20.0], [2000.0, 20000.0], [5.0, 5.0])
    assert plain.ttc_now(0) == math.inf
    # ... and the TTC to it while the follower changes into lane 0.
    changing = SafetyAccumulator()
    for k in range(5):
        t = 0.1 * k
        changing.update_vehicles(t, 0.1, [0, 1], ["r", "r"], [1, 0], [30 * t, 50 + 20 * t],
                                 [30.0, 20.0], [2000.0, 20000.0], [5.0, 5.0],
                                 target_lane=[0, 0])
    assert changing.ttc_now(0) == pytest.approx((45 - 10 * 0.4) / 10)


def test_runs_axis_equals_one_accumulator_per_run():
    dt = 0.1
    batched = SafetyAccumulator()
    singles = [SafetyAccumulator(), SafetyAccumulator()]
    for k in range(30):
        t = k * dt
        x = np.array([[30.0 * t, 50.0 + 20.0 * t, 0.0], [30.0 * t, 80.0 + 25.0 * t, 0.0]])
        v = np.array([[30.0, 20.0, 0.0], [30.0, 25.0, 0.0]])
        ids = np.array([[0, 1, -1], [0, 1, -1]])  # the third column is padding
        batched.update_vehicles(t, dt, ids, "r", 0, x, v, [[2000.0, 20000.0, 1.0]] * 2, 5.0)
        for r in range(2):
            singles[r].update_vehicles(t, dt, ids[r, :2], "r", 0, x[r, :2], v[r, :2],
                                       [2000.0, 20000.0], 5.0)
    for r in range(2):
        b, s = batched.vehicle_table(run=r), singles[r].vehicle_table()
        for key in s:
            if key != "run":
                np.testing.assert_allclose(b[key], s[key], equal_nan=True)
        assert batched.events(run=r)["min_ttc_s"].tolist() == pytest.approx(
            singles[r].events()["min_ttc_s"].tolist())


def test_bad_input_is_refused_early():
    with pytest.raises(ValueError, match="ttc_threshold"):
        SafetyAccumulator(ttc_threshold=0.0)
    with pytest.raises(ValueError, match="level"):
        SafetyAccumulator(level="MAIS9+")
    acc = SafetyAccumulator()
    with pytest.raises(ValueError, match="dt"):
        acc.update_pairs(0.0, 0.0, [0], [-1], [np.nan], [1.0], [np.nan], [1.0], [np.nan])
    with pytest.raises(ValueError, match="zone"):
        acc.update_pairs(0.0, 0.1, [0], [-1], [np.nan], [1.0], [np.nan], [1.0], [np.nan],
                         zone=[3])
    with pytest.raises(ValueError, match="m_follower"):
        acc.update_pairs(0.0, 0.1, [0], [1], [5.0], [1.0], [0.0], [0.0], [1.0])
    with pytest.raises(ValueError, match="ttc"):
        time_exposed_ttc([-1.0], 0.1)
    with pytest.raises(ValueError, match="dv"):
        injury_weighted_exposure([-1.0], 0.1)
    with pytest.raises(ValueError, match="kind"):
        injury_weighted_exposure([1.0], 0.1, kind="side")
    with pytest.raises(ValueError, match="one entry per vehicle"):
        following_pairs(["r"], [0, 0], [0.0, 1.0], 5.0)


def _random_steps(seed: int, steps: int = 60, n: int = 24):
    """Random one-run steps with lane changes, ties in x, closing pairs and vehicles coming
    and going: (t, dt, ids, road, lane, target_lane, x, v, mass, length) per step."""
    rng = np.random.default_rng(seed)
    ids = np.arange(n)
    x = rng.uniform(0.0, 300.0, n)
    v = rng.uniform(10.0, 35.0, n)
    mass = rng.choice([250.0, 1500.0, 12000.0, 40000.0], n)
    length = rng.choice([2.0, 5.0, 12.0], n)
    road = rng.integers(0, 3, n)
    lane = rng.integers(0, 3, n)
    # Two vehicles side by side, at the same x on the same lane: ids break the tie.
    x[4], v[4], road[4], lane[4] = x[3], v[3], road[3], lane[3]
    out = []
    for k in range(steps):
        x = x + 0.1 * v
        v = np.clip(v + rng.normal(0.0, 1.0, n), 0.0, 40.0)
        target = np.where(rng.random(n) < 0.2, rng.integers(0, 3, n), lane)
        on = rng.random(n) < 0.9  # some vehicles off the road this step
        out.append((0.1 * k, 0.1, ids[on], road[on], lane[on], target[on], x[on], v[on],
                    mass[on], length[on]))
    return out


def _same_measures(a: SafetyAccumulator, b: SafetyAccumulator) -> None:
    ta, tb = a.vehicle_table(), b.vehicle_table()
    assert ta.keys() == tb.keys()
    for key in ta:
        np.testing.assert_array_equal(ta[key], tb[key], err_msg=key)  # bit for bit
    ea, eb = a.events(), b.events()
    for key in ea:
        np.testing.assert_array_equal(ea[key], eb[key], err_msg=key)
    assert (a.steps, a.t) == (b.steps, b.t)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_update_frame_is_update_vehicles_to_the_bit(seed):
    """The compiled one-run path (the wrappers' kind of caller) gives the very totals and
    events of the general one, lane changes, ties and conflicts included."""
    general, fast = SafetyAccumulator(), SafetyAccumulator()
    for t, dt, ids, road, lane, target, x, v, mass, length in _random_steps(seed):
        general.update_vehicles(t, dt, ids, road, lane, x, v, mass, length, target_lane=target)
        fast.update_frame(t, dt, ids.astype(np.int64), road.astype(np.int64),
                          lane.astype(np.int64), target.astype(np.int64), x, v, mass, length)
    assert general.events()["run"].size > 0  # conflicts happened
    _same_measures(general, fast)
    ids = np.arange(-2, 30)  # unseen ids too
    np.testing.assert_array_equal(fast.ttc_of(ids), [fast.ttc_now(int(i)) for i in ids])
    assert np.isnan(fast.ttc_of([99])).all() and np.isnan(SafetyAccumulator().ttc_of([0])).all()
    assert fast.totals(3) == general.totals(3)
    assert all(math.isnan(value) for value in fast.totals(99).values())


def test_update_frame_refuses_bad_rows_like_update_vehicles():
    acc = SafetyAccumulator()
    i64 = np.array([0, 1], np.int64)
    good = dict(x=np.array([0.0, 20.0]), v=np.array([20.0, 10.0]),
                mass=np.array([1000.0, 2000.0]), length=np.array([5.0, 5.0]))
    for name, message in (("x", "x must be finite"), ("v", "v must be finite"),
                          ("mass", "mass must be > 0"), ("length", "length must be finite")):
        bad = dict(good, **{name: np.array([np.nan if name != "mass" else 0.0, 1.0])})
        with pytest.raises(ValueError, match=message):
            acc.update_frame(0.0, 0.1, i64, i64 * 0, i64 * 0, i64 * 0, **bad)
    assert acc.steps == 0  # a refused step is not counted


def test_conflict_steps_are_one_conflict_step_per_step():
    """Compiled callers may report several steps' conflicts at once: the same events."""
    one, many = SafetyAccumulator(), SafetyAccumulator()
    rng = np.random.default_rng(5)
    rows = []
    for k in range(12):
        n = int(rng.integers(0, 3))
        rows.append((0.2 * k, 0.2, rng.integers(0, 3, n), rng.integers(3, 5, n),
                     rng.uniform(0.5, 2.5, n)))
    for t, dt, fol, lead, ttc in rows:
        z = np.zeros(fol.size)
        one.conflict_step(t, dt, np.zeros(fol.size, np.int64), fol, lead, z, ttc, z + 1.0,
                          z + 2.0, z + 1000.0, z + 2000.0, z + 0.5, z + 0.7)
    step = np.concatenate([np.full(r[2].size, k) for k, r in enumerate(rows)])
    cat = [np.concatenate([r[j] for r in rows]) for j in (2, 3, 4)]
    z = np.zeros(step.size)
    many.conflict_steps([r[0] for r in rows], [r[1] for r in rows], step, cat[0], cat[1], z,
                        cat[2], z + 1.0, z + 2.0, z + 1000.0, z + 2000.0, z + 0.5, z + 0.7)
    _same_measures(one, many)
    quiet = SafetyAccumulator()
    e = np.zeros(0)
    quiet.conflict_steps([0.0, 0.1], [0.1, 0.1], e.astype(np.int64), e, e, e, e, e, e, e, e,
                         e, e)
    assert (quiet.steps, quiet.t) == (2, 0.1)


# --- trajectories -------------------------------------------------------------------------------

def test_recorder_round_trip_and_measures_from_the_table(tmp_path):
    rec = TrajectoryRecorder()
    acc = SafetyAccumulator()
    dt = 0.2
    for k in range(20):
        t = k * dt
        x = [30.0 * t, 50.0 + 20.0 * t]
        rec.record(t, [0, 1], ["car", "hgv"], [2000.0, 20000.0], "r", [0, 0], x, [30.0, 20.0],
                   [0.0, 0.0], 0.0, length=[5.0, 5.0])
        acc.update_vehicles(t, dt, [0, 1], ["r", "r"], [0, 0], x, [30.0, 20.0],
                            [2000.0, 20000.0], [5.0, 5.0])
    path = rec.save(tmp_path / "traj.npz")
    cols = load_trajectories(path, as_frame=False)
    assert tuple(cols) == TRAJECTORY_KEYS and cols["t"].size == 40
    pd = pytest.importorskip("pandas")
    frame = load_trajectories(path)
    assert isinstance(frame, pd.DataFrame) and list(frame.columns) == list(TRAJECTORY_KEYS)
    again = measures_from_trajectories(frame).vehicle_table()
    want = acc.vehicle_table()
    for key in want:
        np.testing.assert_allclose(again[key], want[key], equal_nan=True)
    with pytest.raises(ValueError, match="mass"):
        rec.record(0.0, [0], ["car"], [np.nan], "r", [0], [0.0], [1.0], [0.0], 0.0)


def test_highway_engine_trajectories_feed_the_measures(tmp_path):
    """A short real combined run: its trajectory table gives the streamed measures exactly."""
    pytest.importorskip("highway_env")
    from momentum_highway.engines import get_engine
    from momentum_highway.experiments.gate_study import gate_tasks
    from momentum_highway.experiments.summaries import safety_scalars
    from momentum_highway.scenarios import resolve_gate_setup

    setup = resolve_gate_setup("combined", "A", None, 90.0, 0.0)
    path = tmp_path / "A.npz"
    ep = get_engine("highway").run_gate(setup, 3, trajectories=path)
    table = load_trajectories(path, as_frame=False)
    assert set(np.unique(table["road"])) >= {"approach", "main"}
    acc = measures_from_trajectories(table, {"main": "main"}, zones=("main", "other"))
    streamed = {k[len("veh_"):]: v for k, v in ep.safety.items() if k.startswith("veh_")}
    recomputed = acc.vehicle_table()
    assert recomputed["id"].size > 10
    for key, want in streamed.items():
        np.testing.assert_allclose(recomputed[key], want, equal_nan=True, err_msg=key)
    series = ep.series()
    scalars = safety_scalars(series, ["I", "II", "III"])
    assert scalars["ssm_vehicle_hours"] == pytest.approx(streamed["time_s_main"].sum() / 3600)
    assert scalars["ssm_vehicle_hours"] == pytest.approx(
        sum(scalars[f"ssm_vehicle_hours_{c}"] for c in ("I", "II", "III")))
    # The gate-level engine simulates no traffic: it refuses, before any run.
    with pytest.raises(ValueError, match="records no trajectories"):
        gate_tasks("combined", "A", 1, 200.0, 0, engine="gate", trajectories=tmp_path)


def test_overtake_summary_has_both_minimum_ttcs():
    pytest.importorskip("highway_env")
    from momentum_highway.experiments.overtake import SAFETY_KEYS, run_overtake

    # The follower passes in the other lane, so it never closes on a vehicle ahead on its
    # lane; the keys are there, None where the TTC is undefined (never closing).
    summary = run_overtake("hgv", "car", config={"duration": 20.0}, engine="highway")["summary"]
    assert set(SAFETY_KEYS) <= set(summary)
    assert summary["min_ttc_follower_s"] is None
    assert summary["tet_follower_s"] == 0.0 and summary["conflicts_follower"] == 0


def test_wrapper_info_carries_ego_ttc_and_injury_exposure():
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("highway_env")
    from momentum_highway.envs.wrappers import MassAssignment, MomentumSpeedControl

    env = MomentumSpeedControl(MassAssignment(gym.make("highway-fast-v0")))
    env.reset(seed=1)
    previous = 0.0
    for _ in range(5):
        *_, info = env.step(1)
        m = info["momentum"]
        k = m["ego_index"]
        assert k >= 0
        ego = m["agents"].row(0)
        assert ego["row"] == k
        ttc = m["vehicles"]["ttc"][k]
        assert ego["ttc"] == ttc or (math.isnan(ego["ttc"]) and math.isnan(ttc))
        assert ego["ttc"] > 0
        total = ego["injury_self"]
        assert total >= previous
        previous = total
    env.close()


def test_safety_finding_names_what_gets_worse_and_for_which_class():
    from momentum_highway.experiments.combined import safety_finding

    def record(scenario, run, conflicts_iii, inj_self):
        scalars = {"ssm_vehicle_hours": 10.0, "ssm_vehicle_hours_III": 2.0,
                   "ssm_conflicts_per_veh_h": 0.03, "ssm_conflicts_per_veh_h_III": conflicts_iii,
                   "ssm_inj_self_s_per_veh_h": inj_self, "ssm_min_ttc_s": 5.0 + 0.01 * run}
        return {"scenario": scenario, "run": run, "seed": run, "status": "ok",
                "scalars": scalars}

    # B: heavy followers get more conflicts, everyone less injury exposure; A the baseline.
    records = ([record("A", r, 0.010 + 0.001 * r, 20.0 + 0.1 * r) for r in range(6)]
               + [record("B", r, 0.070 + 0.001 * r, 4.0 + 0.1 * r) for r in range(6)])
    finding = safety_finding(records, ["A", "B"])
    rows = finding["comparisons"]["B-A"]["measures"]
    assert rows["conflicts_per_veh_h/III"]["verdict"] == "worse"
    assert rows["conflicts_per_veh_h/III"]["difference"] == pytest.approx(0.06)
    assert rows["inj_self_s_per_veh_h/all"]["verdict"] == "better"
    assert rows["conflicts_per_veh_h/all"]["verdict"] == "no clear change"
    text = finding["text"]
    assert text.startswith("A control makes a measure worse beyond its 95 % interval in B-A")
    assert "conflicts_per_veh_h (class III: +0.06" in text
    assert "better in inj_self_s_per_veh_h (all)" in text
    # Without two scenarios carrying measures there is nothing to say.
    assert safety_finding(records[:6], ["A"]) is None
