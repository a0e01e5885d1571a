"""The speed process: Level 2 in one place, the same in every engine and wrapper."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from momentum_highway.controllers.speed import MomentumSpeedController
from momentum_highway.engines import get_engine
from momentum_highway.metrics import exposure
from momentum_highway.scenarios import Robustness, resolve_gate_setup
from momentum_highway.speed_process import (
    SpeedProcess,
    keyed_uniform,
    loss_stream,
    stream_key,
)

KMH = 1 / 3.6
DV_SELF, DV_OTHER = 23.19 * KMH, 30.86 * KMH
PACKAGE = Path(__file__).resolve().parents[1] / "momentum_highway"


def _controller() -> MomentumSpeedController:
    return MomentumSpeedController(DV_SELF, DV_OTHER, radius=300.0, period=1.0)


# ------------------------------------------------------------------------ keyed coins


def test_keyed_coins_depend_on_key_vehicle_and_tick_only():
    key = stream_key(np.random.SeedSequence(7))
    vehicles = np.arange(2000)
    u = keyed_uniform(key, vehicles, 5)
    perm = np.random.default_rng(0).permutation(vehicles.size)
    # Listed in any order, a vehicle draws the same coin; drawn one at a time, too.
    np.testing.assert_array_equal(keyed_uniform(key, vehicles[perm], 5), u[perm])
    assert keyed_uniform(key, 17, 5) == u[17]
    assert np.all((u >= 0) & (u < 1))
    # Another tick, vehicle, key or salt gives unrelated coins.
    for other in (keyed_uniform(key, vehicles, 6), keyed_uniform(key, vehicles + 1, 5),
                  keyed_uniform(stream_key(np.random.SeedSequence(8)), vehicles, 5),
                  keyed_uniform(key, vehicles, 5, salt=1)):
        assert abs(np.corrcoef(u, other)[0, 1]) < 0.1
        assert np.mean(u == other) < 0.01


def test_keyed_coins_are_uniform():
    u = keyed_uniform(stream_key(np.random.SeedSequence(1)), np.arange(200)[:, None],
                      np.arange(500)[None, :]).ravel()
    counts = np.histogram(u, bins=20, range=(0, 1))[0]
    expected = u.size / 20
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    assert chi2 < 43.8  # the 0.999 quantile of chi2 with 19 degrees of freedom
    assert abs(u.mean() - 0.5) < 0.005


# ------------------------------------------------------------------------ the ideal path


def test_ideal_tick_is_the_papers_reference_speed_and_exposure():
    # A 2500 kg car at 30 m/s, 100 m behind a 20 t HGV at 60 km/h, same road.
    m_i, m_j, v_i, v_j = 2500.0, 20000.0, 30.0, 60 * KMH
    r_ij = min((m_i + m_j) / m_j * DV_SELF, (m_i + m_j) / m_i * DV_OTHER)
    proc = SpeedProcess(_controller(), v_min=0.0)
    out = proc.step([True, True], [0, 1], [0.0, 100.0], [0, 0], [v_i, v_j], [m_i, m_j],
                    [36.1, 20.0])
    assert out.reference[0] == pytest.approx(v_j + r_ij, abs=1e-12)
    assert out.reference[1] == pytest.approx(20.0)  # nobody ahead: its own maximum
    assert out.dv_self[0] == pytest.approx(m_j / (m_i + m_j) * (v_i - v_j), abs=1e-12)
    assert out.dv_other[0] == pytest.approx(m_i / (m_i + m_j) * (v_i - v_j), abs=1e-12)
    # dv_self = 0.889 * 13.33 = 11.85 m/s > 6.44: one period's excess is the risk.
    assert out.risk_self[0] == pytest.approx(out.dv_self[0] - DV_SELF, abs=1e-12)
    assert out.risk_other[0] == 0.0
    assert out.follows.all()
    np.testing.assert_array_equal(out.actuated, out.reference)
    np.testing.assert_array_equal(out.desired, np.minimum([36.1, 20.0], out.reference))


def test_speed_control_off_gives_own_speeds_and_still_the_exposure():
    proc = SpeedProcess(_controller(), enabled=False)
    out = proc.step([True, True], [0, 1], [0.0, 100.0], [0, 0], [30.0, 10.0],
                    [2500.0, 20000.0], [36.1, 20.0])
    np.testing.assert_array_equal(out.reference, [36.1, 20.0])
    assert not out.follows.any() and np.isnan(out.actuated).all()
    np.testing.assert_array_equal(out.desired, [36.1, 20.0])
    assert out.dv_self[0] > 0


def test_batch_rows_are_independent_and_padding_is_inert():
    rng = np.random.default_rng(3)
    n_runs, n = 3, 12
    x = rng.uniform(0, 800, (n_runs, n))
    v = rng.uniform(10, 36, (n_runs, n))
    m = rng.choice([300.0, 2500.0, 20000.0], (n_runs, n))
    top = np.full((n_runs, n), 36.1)
    valid = rng.random((n_runs, n)) < 0.8
    vid = np.tile(np.arange(n), (n_runs, 1))
    rob = Robustness(message_loss=0.3, advice_delay_s=1.0, compliance=0.7)
    streams = [loss_stream(s) for s in (11, 12, 13)]
    batch = SpeedProcess(_controller(), n_runs, robustness=rob, streams=streams)
    alone = [SpeedProcess(_controller(), robustness=rob, streams=[s]) for s in streams]
    comply = rng.random((n_runs, n)) < 0.7
    for _ in range(4):
        v = np.clip(v + rng.normal(0, 1, v.shape), 0, 36)
        x = x + v
        out = batch.step(valid, vid, x, 0, v, m, top, compliant=comply)
        for r, proc in enumerate(alone):
            one = proc.step(valid[r][valid[r]], vid[r][valid[r]], x[r][valid[r]], 0,
                            v[r][valid[r]], m[r][valid[r]], top[r][valid[r]],
                            compliant=comply[r][valid[r]])
            for field in ("reference", "actuated", "dv_self", "risk_self", "lost", "follows"):
                np.testing.assert_array_equal(getattr(out, field)[r][valid[r]],
                                              getattr(one, field), err_msg=field)
        assert np.isnan(out.reference[~valid]).all() and (out.risk_self[~valid] == 0).all()


# --------------------------------------------------------------------- robust speed control


def _random_scene(rng, n):
    return (rng.uniform(0, 600, n), rng.uniform(8, 36, n),
            rng.choice([300.0, 2500.0, 20000.0], n))


def test_lost_reports_are_the_vehicles_own_whatever_the_slot_order():
    rob = Robustness(message_loss=0.5)
    a = SpeedProcess(_controller(), robustness=rob, streams=[loss_stream(5)], log=True)
    b = SpeedProcess(_controller(), robustness=rob, streams=[loss_stream(5)], log=True)
    rng = np.random.default_rng(0)
    n = 30
    ids = np.arange(n) * 3 + 1
    x, v, m = _random_scene(rng, n)
    for tick in range(6):
        perm = rng.permutation(n)
        x = x + v
        oa = a.step(np.ones(n, bool), ids, x, 0, v, m, 36.1)
        ob = b.step(np.ones(n, bool), ids[perm], x[perm], 0, v[perm], m[perm], 36.1)
        np.testing.assert_array_equal(oa.lost[perm], ob.lost)
        np.testing.assert_array_equal(oa.reference[perm], ob.reference)
        assert sorted(a.log[0]["received"]) == sorted(b.log[0]["received"])
        assert a.log[0]["computed"] == pytest.approx(b.log[0]["computed"])
        # The coin of each report is the keyed one of (run stream, vehicle, tick).
        coins = keyed_uniform(stream_key(loss_stream(5)), ids, tick)
        np.testing.assert_array_equal(oa.lost, coins < 0.5)
    assert 0.3 < np.mean(a.reports_lost(ids)) / 6 < 0.7


def test_a_lost_report_keeps_the_last_received_state_and_an_absent_vehicle_is_forgotten():
    rob = Robustness(message_loss=0.5)
    proc = SpeedProcess(_controller(), robustness=rob, streams=[loss_stream(2)], log=True)
    key = stream_key(loss_stream(2))
    last = {}
    for tick in range(12):
        present = [0, 1] if tick != 5 else [1]  # vehicle 0 leaves the road for one tick
        x = np.array([10.0 * tick, 10.0 * tick + 50.0])[present]
        v = np.array([20.0 + tick, 15.0])[present]
        proc.step(np.ones(len(present), bool), present, x, 0, v, 2000.0, 36.1)
        log = proc.log[0]
        lost = keyed_uniform(key, present, tick) < 0.5
        if tick == 5:
            last.pop(0, None)
        for vid, xi, vi, gone in zip(present, x, v, lost, strict=True):
            if not gone:
                last[vid] = (xi, vi)
        fed = dict(zip(log["input"]["vid"].tolist(),
                       zip(log["input"]["x"].tolist(), log["input"]["v"].tolist(),
                           strict=True), strict=True))
        assert fed == last


def test_advice_is_delivered_after_the_delay_to_the_vehicle_it_was_computed_for():
    rob = Robustness(advice_delay_s=2.0)
    proc = SpeedProcess(_controller(), robustness=rob, log=True)
    rng = np.random.default_rng(4)
    computed = []
    for tick in range(8):
        n = 6 + tick % 3
        ids = np.arange(tick, tick + n)  # vehicles come and go
        x, v, m = _random_scene(rng, n)
        out = proc.step(np.ones(n, bool), ids, x, 0, v, m, 36.1)
        computed.append(proc.log[0]["computed"])
        if tick < 2:
            assert proc.log[0]["delivered"] == {}
            np.testing.assert_array_equal(out.reference, 36.1)  # none yet: own maximum
        else:
            assert proc.log[0]["delivered"] == computed[tick - 2]
        # Each vehicle follows the last advice delivered to it, never another vehicle's.
        advice = {}
        for packet in computed[: max(tick - 1, 0)]:
            advice.update(packet)
        for vid, ref in zip(ids.tolist(), out.reference.tolist(), strict=True):
            assert ref == (advice[vid] if vid in advice else 36.1)


def test_compliance_and_seen_masses():
    rob = Robustness(compliance=0.5, mass_misreport=1.0, mass_misreport_factor=0.1)
    proc = SpeedProcess(_controller(), robustness=rob, streams=[np.random.SeedSequence(9)])
    ids = np.arange(4000)
    mass = np.where(ids % 2 == 0, 20000.0, 2500.0)
    compliant, seen = proc.vehicle_draws(ids, mass, mass == 20000.0)
    assert 0.45 < compliant.mean() < 0.55
    np.testing.assert_array_equal(seen, np.where(mass == 20000.0, 2000.0, 2500.0))
    again = proc.vehicle_draws(ids[::-1], mass[::-1], mass[::-1] == 20000.0)
    np.testing.assert_array_equal(again[0], compliant[::-1])
    noisy = SpeedProcess(_controller(), robustness=Robustness(mass_noise=0.2),
                         streams=[np.random.SeedSequence(9)])
    _, seen = noisy.vehicle_draws(ids, mass, mass == 20000.0)
    rel = seen / mass - 1.0
    assert abs(rel.mean()) < 0.02 and 0.18 < rel.std() < 0.22
    # The controller sees the seen masses, the exposure the true ones.
    out = proc.step(np.ones(2, bool), [0, 1], [0.0, 100.0], 0, [30.0, 10.0], [2500.0, 20000.0],
                    36.1, seen_mass=[2500.0, 2000.0], compliant=[False, True])
    true = exposure([0.0, 100.0], [0, 0], [30.0, 10.0], [2500.0, 20000.0])
    assert out.dv_self[0] == pytest.approx(true[0][0])
    lying = _controller().reference_speeds([0.0, 100.0], [0, 0], [30.0, 10.0],
                                           [2500.0, 2000.0], [36.1, 36.1])
    assert out.reference[0] == pytest.approx(lying[0])
    assert not out.follows[0] and np.isnan(out.actuated[0]) and out.desired[0] == 36.1


@pytest.mark.parametrize("bad, match", [
    (dict(n_runs=0), "n_runs"), (dict(v_min=-1.0), "v_min"), (dict(actuation="push"),
                                                              "speed_actuation"),
    (dict(robustness=Robustness(advice_delay_s=0.5)), "advice_delay_s"),
])
def test_bad_settings_are_refused_at_construction(bad, match):
    with pytest.raises(ValueError, match=match):
        SpeedProcess(_controller(), **bad)


# ----------------------------------------------------------- every engine drives the process


def _expected_lost(vehicles, seed: int, p: float) -> np.ndarray:
    """Each vehicle's lost reports, from the keyed coins of the ticks it spent on main."""
    key = stream_key(loss_stream(seed))
    out = []
    for arrival, t_in, t_out in zip(vehicles["arrival"], vehicles["t_enter_main"],
                                    vehicles["t_exit_main"], strict=True):
        ticks = np.arange(math.ceil(t_in - 1e-9), round(t_out))
        out.append(int((keyed_uniform(key, arrival, ticks) < p).sum()))
    return np.array(out)


@pytest.mark.parametrize("engine", ["highway", "batch", "sumo"])
def test_every_engine_loses_the_same_reports_of_the_same_vehicles(engine):
    seed, p = 4, 0.5
    setup = resolve_gate_setup("combined", "B", {"message_loss": p}, 150.0, warmup=0.0)
    ep = get_engine(engine).run_gate(setup, seed)
    veh = ep.vehicles
    done = ((veh["route"] == "main") & np.isfinite(veh["t_exit_main"].astype(float))
            & ~veh["crashed"].astype(bool))
    assert done.sum() >= 8
    sel = {k: np.asarray(val)[done] for k, val in veh.items()}
    np.testing.assert_array_equal(np.asarray(sel["reports_lost"]), _expected_lost(sel, seed, p))
    assert np.asarray(sel["reports_lost"]).sum() > 20


def test_no_engine_or_wrapper_implements_robust_speed_control_itself():
    """Report loss, delay, compliance and seen masses live in the speed process only."""
    options = {"message_loss", "delay_ticks", "compliance", "mass_misreport", "mass_noise",
               "mass_misreport_factor"}
    users = {}
    for path in sorted((PACKAGE / "engines").glob("*.py")) + sorted(
            (PACKAGE / "envs").rglob("*.py")):
        tree = ast.parse(path.read_text())
        attrs = {node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)}
        found = sorted(attrs & options)
        if found and path.name != "speed.py":
            users[path.relative_to(PACKAGE).as_posix()] = found
        # The wrappers' speed policy holds the options only to hand them to the process.
        if path.name == "speed.py":
            assert attrs & options <= {"compliance"}, path
    assert users == {}
    callers = {p.relative_to(PACKAGE).as_posix() for p in PACKAGE.rglob("*.py")
               if "SpeedProcess" in p.read_text() and p.name != "speed_process.py"}
    assert {"engines/batch.py", "engines/sumo.py", "envs/momentum_env.py", "envs/gate.py",
            "envs/wrappers/layer.py"} <= callers


# ------------------------------------------------------------ the wrappers' robustness options


def _wrapped(**options):
    import gymnasium as gym

    from momentum_highway.envs.wrappers import MassAssignment, MomentumSpeedControl

    env = gym.make("highway-fast-v0")
    return MomentumSpeedControl(MassAssignment(env, seed=0), seed=0, **options)


@pytest.mark.parametrize("option, value", [("advice_delay_s", 0.5), ("message_loss", 1.0),
                                           ("mass_misreport", 2.0), ("mass_noise", -0.1)])
def test_wrapper_refuses_bad_robustness_options_naming_them(option, value):
    with pytest.raises(ValueError, match=option):
        _wrapped(**{option: value})


def test_wrapper_delays_and_loses_advice_as_the_process_does():
    from momentum_highway.envs.wrappers.layer import momentum_layer

    def run(**options):
        env = _wrapped(**options)
        _, info = env.reset(seed=3)
        tables = [info["momentum"]["vehicles"]]
        for _ in range(6):
            *_, info = env.step(1)
            tables.append(info["momentum"]["vehicles"])
        layer = momentum_layer(env)
        lost = int(layer.process.reports_lost(tables[-1]["id"]).sum())
        env.close()
        return tables, lost

    ideal, lost = run()
    assert lost == 0
    assert any(np.any(t["reference_speed"] < t["speed"] - 0.5) for t in ideal)
    delayed, _ = run(advice_delay_s=2.0)
    # No advice before the first delivery: every vehicle's v* is its own maximum.
    first = delayed[0]
    assert np.all(first["reference_speed"] >= first["speed"] - 1e-9)
    lossy, lost = run(message_loss=0.5)
    again, lost_again = run(message_loss=0.5)
    assert lost > 10 and lost == lost_again
    for a, b in zip(lossy, again, strict=True):
        np.testing.assert_array_equal(a["reference_speed"], b["reference_speed"])
