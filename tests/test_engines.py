"""Registry, gate process, common random numbers, the gate-level engine; what every engine
must do (batches included) is in test_engine_contract.py."""

from __future__ import annotations

import json

import numpy as np
import pytest

from momentum_highway import engines
from momentum_highway.cli import main
from momentum_highway.engines import (
    HISTORY_KEYS,
    VEHICLE_KEYS,
    EngineUnavailable,
    GateEpisode,
    check_engine,
    get_engine,
    register_engine,
)
from momentum_highway.engines.gate import ticks_to_gate
from momentum_highway.experiments.access import run_access_study
from momentum_highway.experiments.compare import paired_difference
from momentum_highway.experiments.runner import load_records, run_files
from momentum_highway.gate_process import GateProcess, run_streams
from momentum_highway.scenarios import ACCESS_SCENARIOS, resolve_gate_setup
from momentum_highway.units import kmh

# ---------------------------------------------------------------- registry


def test_registry_resolves_engines_by_name():
    assert {"highway", "gate"} <= set(engines.engine_names())
    assert get_engine("gate") is get_engine("gate")  # one instance per process
    assert get_engine("gate").name == "gate"
    with pytest.raises(ValueError, match=r"engine must be one of: .*gate.*highway"):
        check_engine("nope")


def test_missing_extra_gets_one_clear_message(monkeypatch):
    monkeypatch.setitem(engines.registry, "fancy", engines.registry["gate"])  # restored after
    register_engine("fancy", "momentum_highway.engines.gate:GateLevelEngine", extra="fancy",
                    requires=("no_such_module_for_momentum_highway",))
    with pytest.raises(EngineUnavailable, match=r"needs the 'fancy' extra.*"
                       r"pip install 'momentum-highway\[fancy\]'"):
        get_engine("fancy")


def test_episode_refuses_an_incomplete_history():
    history = {k: np.zeros(3) for k in HISTORY_KEYS if k != "arrivals"}
    vehicles = {k: np.zeros(0) for k in VEHICLE_KEYS}
    with pytest.raises(ValueError, match="arrivals"):
        GateEpisode(history, vehicles, 0, 0, 1.0, "test")


# ---------------------------------------------------------------- gate process


def _setup(scenario="C", duration=200.0, **overrides):
    return resolve_gate_setup("access", scenario, overrides, duration, warmup=0.0)


def test_run_streams_are_three_independent_children():
    s = run_streams(7)
    draws = [np.random.default_rng(x).random(4) for x in s]
    assert len({tuple(d) for d in draws}) == 3
    assert np.array_equal(np.random.default_rng(run_streams(7).gate).random(4), draws[1])
    with pytest.raises(ValueError, match="seed"):
        run_streams(-1)


def test_demand_depends_on_the_demand_stream_only():
    """Same seed: same arrivals and kinds whatever the gate, the controller or the engine do."""
    base = GateProcess(_setup(), 3)
    for other in (_setup(access_control=False), _setup(gate_position="spawn"),
                  _setup(approach_lanes=1)):
        proc = GateProcess(other, 3)
        np.testing.assert_array_equal(proc.arrive, base.arrive)
        np.testing.assert_array_equal(proc.kind, base.kind)
        np.testing.assert_array_equal(proc.gate_u, base.gate_u)
    assert not np.array_equal(GateProcess(_setup(), 4).arrive, base.arrive)
    # Bernoulli(0.55) per tick over 201 ticks, equal kind shares.
    p, n = ACCESS_SCENARIOS["C"].arrival_probability, base.n_ticks
    big = GateProcess(_setup(duration=20000.0), 3)
    assert abs(big.arrive.sum() - p * big.n_ticks) < 4 * np.sqrt(big.n_ticks * p * (1 - p))
    shares = np.bincount(big.kind[big.arrive], minlength=3) / big.arrive.sum()
    np.testing.assert_allclose(shares, 1 / 3, atol=0.02)
    assert n == 201


def test_classes_follow_rho_max_of_the_preset():
    proc = GateProcess(_setup(), 0)
    # 200 kg x 100 km/h, 2 t x 100 km/h, 20 t x 72 km/h against boundaries 1e4 and 3.3e5.
    np.testing.assert_allclose(proc.kind_rho, [200 * kmh(100), 2000 * kmh(100), 20000 * kmh(72)])
    assert proc.kind_class.tolist() == [0, 1, 2]


def test_queue_is_fifo_and_never_drops():
    setup = _setup(arrival_probability=1.0, access_control=False)
    proc = GateProcess(setup, 0)
    for _ in range(3):
        proc.begin_tick()
        proc.decide(np.empty((1, 0), int))
        proc.end_tick()
    assert proc.queued(0).tolist() == [0, 1, 2]
    assert proc.entered(0, 2).tolist() == [0, 1]
    assert proc.queued(0).tolist() == [2] and proc.queue_length.tolist() == [1]
    with pytest.raises(ValueError, match="queued"):
        proc.entered(0, 2)
    h = proc.run_history(0)
    assert h["arrivals"].sum() == 3 and h["queue"].tolist() == [1, 2, 3]


def test_tick_protocol_is_enforced():
    proc = GateProcess(_setup(), 0)
    proc.begin_tick()
    with pytest.raises(RuntimeError, match="decide"):
        proc.end_tick()
    proc.decide(np.empty((1, 0), int))
    with pytest.raises(RuntimeError, match="already"):
        proc.decide(np.empty((1, 0), int))
    proc.end_tick()
    proc.begin_tick()
    with pytest.raises(RuntimeError, match="decide"):
        proc.begin_tick()


def test_without_access_control_every_request_is_admitted_and_counted_by_class():
    setup = _setup(arrival_probability=1.0, access_control=False)
    proc = GateProcess(setup, 5)
    proc.begin_tick()
    proc.decide(np.empty((1, 0), int))
    proc.end_tick()
    proc.begin_tick()
    admitted = proc.decide_one_run(0, [0, 1])
    proc.end_tick()
    assert admitted.tolist() == [True, True]
    h = proc.run_history(0)
    expected = np.bincount(proc.kind_class[proc.kind[0, :2]], minlength=3)
    np.testing.assert_array_equal(h["requests"][1], expected)
    np.testing.assert_array_equal(h["admitted"][1], expected)
    assert np.isnan(h["pi"]).all() and h["y"].tolist() == [0.0, 2.0]
    with pytest.raises(ValueError, match="twice"):
        proc.begin_tick()
        proc.decide_one_run(0, [0])


def test_each_vehicle_brings_its_own_coin():
    """Two engines that present the same vehicles in another order get the same decisions."""
    setup = _setup(arrival_probability=1.0)
    a, b = GateProcess(setup, 9), GateProcess(setup, 9)
    for proc in (a, b):
        proc.begin_tick()
        proc.decide(np.empty((1, 0), int))
        proc.end_tick()
        proc.begin_tick()
    got_a = a.decide_one_run(0, [0, 1])
    got_b = b.decide_one_run(0, [1, 0])
    assert got_a.tolist() == got_b[::-1].tolist()
    # The coin of arrival k is the k-th uniform of the gate stream.
    u = np.random.default_rng(run_streams(9).gate).random(2)
    p = a.controller.probabilities(0.0)[a.kind_class[a.kind[0, :2]]]
    assert got_a.tolist() == (u < p).tolist()


# ---------------------------------------------------------------- the gate-level engine


def test_ticks_to_gate_is_the_free_flow_time():
    setup = _setup()
    # gate 30 m before the 169 m approach's end, 50 km/h, entry at half a vehicle length.
    expected = [int(np.ceil((139.0 - k.length / 2) / kmh(50))) for k in setup.fleet.kinds]
    assert ticks_to_gate(setup).tolist() == expected == [10, 10, 10]
    assert ticks_to_gate(_setup(gate_position="spawn")).tolist() == [0, 0, 0]
    ep = get_engine("gate").run_gate(setup, 1)
    first_arrival = int(np.flatnonzero(ep.history["arrivals"].sum(axis=1))[0])
    first_request = int(np.flatnonzero(ep.history["requests"].sum(axis=1))[0])
    assert first_request == first_arrival + 10


def test_gate_engine_undefined_traffic_numbers_are_none(tmp_path):
    summary = run_access_study(tmp_path, ["C"], runs=20, duration=300.0, jobs=1, seed=0,
                               engine="gate", progress=False)
    entry = summary["scenarios"]["C"]
    assert entry["engine"] == "gate" and entry["engine_traffic"] is False
    assert entry["risk_self"] is None and entry["travel_time_s"] is None
    assert entry["entry_queue_max"] == 0 and entry["crashes"] == 0
    # The coins are fair: admissions match the logistic functions at the pi the gate used.
    for name, share in entry["admitted_share"].items():
        assert share == pytest.approx(entry["model_admitted_share"][name], abs=0.03)


def test_arrivals_are_identical_across_engines(tmp_path):
    """Common random numbers: the highway and gate engines see the same demand per run."""
    kwargs = {"runs": 2, "duration": 120.0, "jobs": 1, "seed": 4, "progress": False,
              "render_frame": False}
    run_access_study(tmp_path / "highway", ["C"], engine="highway", **kwargs)
    run_access_study(tmp_path / "gate", ["C"], engine="gate", **kwargs)
    for run in range(2):
        series = []
        for engine in ("highway", "gate"):
            with np.load(run_files(tmp_path / engine, "C", run)[1]) as data:
                series.append({k: data[k] for k in ("arrivals", "veh_arrival", "veh_kind")})
        hw, gate = series
        np.testing.assert_array_equal(hw["arrivals"], gate["arrivals"])
        assert hw["arrivals"].sum() > 20
        # The vehicles that entered the highway network are arrivals the gate engine saw too,
        # with the same kind.
        kinds = dict(zip(gate["veh_arrival"].tolist(), gate["veh_kind"].tolist(), strict=True))
        assert all(kinds[a] == k for a, k in zip(hw["veh_arrival"].tolist(),
                                                  hw["veh_kind"].tolist(), strict=True))
    records = load_records(tmp_path / "gate")
    assert {r["engine"] for r in records} == {"gate"}
    # A run's config is in preset terms, the same for every engine.
    assert records[0]["config"] == {"study": "access", "scenario": "C", "overrides": {},
                                    "duration": 120.0, "warmup": 100.0}
    assert load_records(tmp_path / "highway")[0]["config"] == records[0]["config"]


def test_cli_gate_engine(tmp_path, capsys):
    out = tmp_path / "g"
    assert main(["access", "--engine", "gate", "--runs", "30", "--duration", "300",
                 "--scenarios", "B", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["engine"] == "gate" and summary["scenarios"]["B"]["runs"] == 30
    assert "gate_frame.png" not in summary["figures"]  # no traffic to show
    assert "B: demand" in capsys.readouterr().out


def test_paired_difference():
    # b - a, the change from a to b (momentum_highway.statistics' one sign).
    d = paired_difference({0: 1.0, 1: 2.0, 2: 3.0}, {0: 0.5, 1: 1.5, 2: 2.5, 3: 9.0})
    assert d["difference"] == pytest.approx(-0.5) and d["pairs"] == 3
    assert d["difference_ci95"] == pytest.approx([-0.5, -0.5]) and d["within_noise"] is False
    assert d["mean_b"] == pytest.approx(13.5 / 4)
    d = paired_difference({0: 1.0, 1: 3.0}, {0: 2.0, 1: 2.0})
    assert d["within_noise"] is True
    assert paired_difference({0: 1.0}, {0: None})["within_noise"] is None


def test_a_shorter_run_is_a_prefix_of_a_longer_one():
    """Same seed, another duration: the same demand and coins up to the shorter run's end."""
    short, long = GateProcess(_setup(duration=200.0), 21), GateProcess(_setup(duration=900.0), 21)
    n = short.n_ticks
    for key in ("arrive", "kind", "gate_u", "compliant", "seen_mass"):
        np.testing.assert_array_equal(getattr(short, key), getattr(long, key)[:, :n], key)
    eng = get_engine("gate")
    a = eng.run_gate(_setup(duration=200.0), 21).history
    b = eng.run_gate(_setup(duration=900.0), 21).history
    for key in ("arrivals", "requests", "admitted", "pi"):
        np.testing.assert_array_equal(a[key], b[key][:n], key)
