"""Robustness options (compliance, advice delay, message loss, mass misreport and noise)."""

import gymnasium as gym
import numpy as np
import pytest

import momentum_highway  # noqa: F401  (registers the ids)
from momentum_highway.engines.gate import GateLevelEngine
from momentum_highway.envs.momentum_env import vehicle_arrays
from momentum_highway.gate_process import GateProcess
from momentum_highway.scenarios import Robustness, resolve_gate_setup

DEFAULTS = {"compliance": 1.0, "advice_delay_s": 0.0, "message_loss": 0.0,
            "mass_misreport": 0.0, "mass_misreport_factor": 0.1, "mass_noise": 0.0}
SERIES = ("arrivals", "requests", "admitted")


def _env_run(study, scenario, seed=1, duration=40, record=None, **config):
    """Step a gate env to the end; ``record(env, tick)`` is called at every control tick."""
    env = gym.make(f"momentum-{study}-v0",
                   config={"scenario": scenario, "duration": duration, **config})
    try:
        env.reset(seed=seed)
        u = env.unwrapped
        if record:
            record(u, 0)
        for k in range(1, duration + 1):
            env.step(0)
            if record:
                record(u, k)
        return u.history_arrays(), u.vehicle_table()
    finally:
        env.close()


def _main_arrays(u):
    return vehicle_arrays(u.road.vehicles, u.controlled_road_code)


# ----------------------------------------------------------------------------- defaults


def test_setup_defaults_are_the_ideal_case():
    setup = resolve_gate_setup("combined", "D")
    assert setup.robustness == Robustness()
    assert setup.robustness.ideal_speed_control
    assert resolve_gate_setup("combined", "D", DEFAULTS).robustness == Robustness()


def test_explicit_defaults_reproduce_every_series_in_both_engines():
    h0, t0 = _env_run("combined", "D", duration=40)
    h1, t1 = _env_run("combined", "D", duration=40, **DEFAULTS)
    for key in h0:
        np.testing.assert_array_equal(h1[key], h0[key], err_msg=key)
    assert t1 == t0
    gate = GateLevelEngine()
    e0 = gate.run_gate(resolve_gate_setup("access", "C", {}, 300.0, 0.0), 5)
    e1 = gate.run_gate(resolve_gate_setup("access", "C", DEFAULTS, 300.0, 0.0), 5)
    for key in SERIES:
        np.testing.assert_array_equal(e1.history[key], e0.history[key], err_msg=key)


def test_robustness_draws_leave_the_pinned_draws_alone_and_are_common():
    base = GateProcess(resolve_gate_setup("access", "C", {}, 300.0, 0.0), 3)
    half = GateProcess(resolve_gate_setup("access", "C", {"compliance": 0.5, "mass_noise": 0.2,
                                                          "mass_misreport": 0.5}, 300.0, 0.0), 3)
    more = GateProcess(resolve_gate_setup("access", "C", {"compliance": 0.7,
                                                          "access_control": False}, 300.0, 0.0), 3)
    for proc in (half, more):
        np.testing.assert_array_equal(proc.arrive, base.arrive)
        np.testing.assert_array_equal(proc.kind, base.kind)
        np.testing.assert_array_equal(proc.gate_u, base.gate_u)
    np.testing.assert_array_equal(base.seen_rho, base.kind_rho[np.maximum(base.kind, 0)])
    assert base.compliant.all()
    # One uniform per vehicle: whoever complies at 0.5 complies at 0.7 too.
    assert np.all(more.compliant[half.compliant])
    assert 0.3 < half.compliant[half.arrive].mean() < 0.7
    assert np.all(half.seen_mass > 0)


# ----------------------------------------------------------------------------- gate side


def test_heavy_misreport_makes_the_gate_see_hgvs_as_class_one():
    gate = GateLevelEngine()
    honest = gate.run_gate(resolve_gate_setup("access", "C", {}, 4000.0, 0.0), 11)
    lying = gate.run_gate(resolve_gate_setup(
        "access", "C", {"mass_misreport": 1.0, "mass_misreport_factor": 0.01}, 4000.0, 0.0), 11)
    np.testing.assert_array_equal(lying.history["arrivals"], honest.history["arrivals"])

    def share(ep):
        return ep.history["admitted"].sum(axis=0) / ep.history["requests"].sum(axis=0)

    s_honest, s_lying = share(honest), share(lying)
    assert s_honest[2] < s_honest[0] - 0.2  # honest HGVs are mostly refused at high demand
    assert abs(s_lying[2] - s_lying[0]) < 0.04  # lying HGVs pass as motorcycles
    # Requests are counted in the true class: the same HGVs ask.
    np.testing.assert_array_equal(lying.history["requests"].sum(axis=0)[2],
                                  honest.history["requests"].sum(axis=0)[2])


def test_metrics_use_true_masses_and_the_controller_the_seen_ones():
    inputs = []

    def record(u, k):
        if u.speed_control_log is not None and len(u.speed_control_log["input"]["vid"]):
            true = {veh.vid: veh.mass for veh in u.road.vehicles}
            inp = u.speed_control_log["input"]
            inputs.extend((true[vid], m) for vid, m in zip(inp["vid"], inp["m"], strict=True))

    _, table = _env_run("combined", "B", duration=40, record=record, mass_noise=0.3)
    masses = {"motorcycle": 300.0, "car": 2500.0, "hgv": 20000.0, "hgv_slow": 20000.0}
    assert all(row["mass"] == masses[row["kind"]] for row in table)
    assert inputs and all(seen > 0 for _, seen in inputs)
    assert any(seen != true for true, seen in inputs)


# ----------------------------------------------------------------------------- compliance


def _target_log(**config):
    rows = []  # (tick, compliant, target_speed, reference_speed, top)

    def record(u, k):
        kept, *_, vmax = _main_arrays(u)
        rows.extend((k, veh.compliant, veh.target_speed, veh.reference_speed, top)
                    for veh, top in zip(kept, vmax, strict=True))

    # 90 s: long enough for a fast vehicle to close on a slow one on main in any seed tried.
    _env_run("combined", "B", duration=90, record=record, **config)
    assert len(rows) > 50
    return rows


def test_no_compliance_keeps_own_target_speeds_full_compliance_caps_them():
    none = _target_log(compliance=0.0)
    assert all(target == top for _, _, target, _, top in none)
    assert any(ref < top - 1e-6 for _, _, _, ref, top in none)  # advice was there, ignored
    full = _target_log(compliance=1.0)
    assert any(target < top - 1e-6 for _, _, target, _, top in full)
    assert all(target == ref for _, _, target, ref, _ in full)
    half = _target_log(compliance=0.5)
    assert {c for _, c, *_ in half} == {True, False}
    for _, compliant, target, ref, top in half:
        assert target == (ref if compliant else top)


# ----------------------------------------------------------------------------- delay


def test_delayed_advice_is_the_controller_output_on_the_state_two_ticks_before():
    seen, applied = {}, {}

    def record(u, k):
        kept, x, road, v, m, vmax = _main_arrays(u)
        ref = u.speed_controller.reference_speeds(x, road, v, m, vmax, u.v_min) if kept else []
        seen[k] = ([veh.vid for veh in kept], ref, vmax)
        applied[k] = {veh.vid: (veh.target_speed, top)
                      for veh, top in zip(kept, vmax, strict=True)}

    _env_run("combined", "B", seed=3, duration=60, record=record, advice_delay_s=2.0)
    checked = fresh = 0
    for k in range(2, 61):
        before = dict(zip(*seen[k - 2][:2], strict=True))
        for vid, (target, top) in applied[k].items():
            if vid in before:
                assert target == pytest.approx(before[vid], abs=1e-12)
                checked += 1
            else:  # not observed then: no advice yet, its own target speed
                assert target == top
                fresh += 1
    assert checked > 50 and fresh > 0
    assert any(np.any(ref < top - 1e-6) for _, ref, top in seen.values())  # advice really caps


# ----------------------------------------------------------------------------- loss


def test_lost_reports_leave_the_last_received_state_never_an_invented_one():
    last: dict[int, tuple[float, float]] = {}
    counts = {"stale": 0, "fresh": 0, "never": 0}

    def record(u, k):
        kept, x, _, v, _, vmax = _main_arrays(u)
        log = u.speed_control_log
        if log is None:
            assert not kept
            return
        truth = {veh.vid: (xi, vi) for veh, xi, vi in zip(kept, x, v, strict=True)}
        assert log["observed"] == list(truth)
        for vid in list(last):
            if vid not in truth:
                del last[vid]
        for vid in log["received"]:
            last[vid] = truth[vid]
        inp = log["input"]
        assert sorted(inp["vid"].tolist()) == sorted(last)
        for vid, xi, vi in zip(inp["vid"].tolist(), inp["x"], inp["v"], strict=True):
            assert (xi, vi) == last[vid]
            counts["stale" if (xi, vi) != truth[vid] else "fresh"] += 1
        for veh, top in zip(kept, vmax, strict=True):
            if veh.vid not in last:  # never received: in nobody's S_i, no advice for it
                assert veh.vid not in log["computed"]
                if getattr(veh, "advice", None) is None:
                    assert veh.target_speed == top
                counts["never"] += 1

    _env_run("combined", "B", duration=60, record=record, message_loss=0.5)
    assert counts["stale"] > 10 and counts["fresh"] > 10 and counts["never"] > 0


# ----------------------------------------------------------------------------- inputs


@pytest.mark.parametrize("key, value, text", [
    ("compliance", 1.5, r"compliance must be in \[0.0, 1.0\]"),
    ("compliance", -0.1, r"compliance must be in \[0.0, 1.0\]"),
    ("advice_delay_s", -1.0, r"advice_delay_s must be in \[0.0, inf\)"),
    ("advice_delay_s", 0.5, r"advice_delay_s must be a multiple of the control period"),
    ("message_loss", 1.0, r"message_loss must be in \[0.0, 1.0\)"),
    ("mass_misreport", 2.0, r"mass_misreport must be in \[0.0, 1.0\]"),
    ("mass_misreport_factor", 0.0, r"mass_misreport_factor must be in \(0.0, 1.0\]"),
    ("mass_misreport_factor", 1.5, r"mass_misreport_factor must be in \(0.0, 1.0\]"),
    ("mass_noise", -0.1, r"mass_noise must be in \[0.0, inf\)"),
    ("mass_noise", "big", r"mass_noise must be a number"),
])
def test_bad_values_name_the_parameter_and_range(key, value, text):
    with pytest.raises(ValueError, match=text):
        resolve_gate_setup("combined", "B", {key: value})


def test_env_refuses_bad_values():
    with pytest.raises(ValueError, match=r"message_loss must be in \[0.0, 1.0\)"):
        gym.make("momentum-access-v0", config={"message_loss": 1.2, "duration": 3})


def test_same_seed_same_result():
    cfg = {"compliance": 0.6, "message_loss": 0.3, "advice_delay_s": 1.0, "mass_noise": 0.1,
           "mass_misreport": 0.5}
    h0, t0 = _env_run("combined", "D", seed=4, duration=30, **cfg)
    h1, t1 = _env_run("combined", "D", seed=4, duration=30, **cfg)
    for key in h0:
        np.testing.assert_array_equal(h1[key], h0[key], err_msg=key)
    assert t1 == t0
