"""The control tick's fast paths: the same results, and the same refusals, as the plain ones.

The batch engine's tick runs the gate process, the access controller, the speed process and
the safety tables on hundreds of runs at once; their compiled loops and batch shortcuts must
give what the straightforward definitions give, number for number.
"""

from __future__ import annotations

import numpy as np
import pytest

from momentum_highway.controllers.pairs import ahead_matrix, pair_pass
from momentum_highway.gate_process import GateProcess
from momentum_highway.safety import SafetyAccumulator
from momentum_highway.scenarios import resolve_gate_setup
from momentum_highway.speed_process import SpeedProcess


# ------------------------------------------------------------------------------ the pairs
@pytest.mark.parametrize("seed", range(4))
def test_the_positional_scan_of_the_pairs_equals_the_pass_over_given_sets(seed):
    # S_i from the vehicles sorted by position (stopping past the radius) and S_i given as
    # sets: the same v* and exposures to the last bit, with ties in position and speed,
    # two roads and padding.
    rng = np.random.default_rng(seed)
    runs, n, radius = 40, 12, 60.0
    x = np.round(rng.uniform(0.0, 200.0, (runs, n)), 0)  # whole metres: ties in position
    v = np.round(rng.uniform(10.0, 30.0, (runs, n)), 0)  # and in speed
    road = rng.integers(0, 2, (runs, n))
    valid = rng.random((runs, n)) < 0.7
    seen = rng.uniform(1e3, 3e4, (runs, n))
    mass = rng.uniform(1e3, 3e4, (runs, n))
    v_max = rng.uniform(20.0, 36.0, (runs, n))
    v_min = np.minimum(5.0, v_max)
    sets = ahead_matrix(x, road, v, valid, radius)
    assert sets.any()
    scanned = pair_pass(x, road, v, seen, mass, valid, v_min, v_max, radius, 6.4, 8.6, sets,
                        False, True, True)
    given = pair_pass(x, road, v, seen, mass, valid, v_min, v_max, radius, 6.4, 8.6, sets,
                      True, True, True)
    for a, b in zip(scanned, given, strict=True):
        np.testing.assert_array_equal(a[valid], b[valid])
    assert (scanned[0][valid] < v_max[valid]).any()  # some vehicle is capped


# ----------------------------------------------------------------------- the safety table
def test_a_runs_table_is_its_rows_of_the_batch_table():
    # Vehicles of three runs appear in turns (their slots interleave), some in conflict;
    # run 1 has none at all.
    acc = SafetyAccumulator()
    dt = 0.1
    for k in range(40):
        t = k * dt
        ids = [0, 1, 0, 1, 2] if k >= 10 else [0, 1]
        run = [0, 0, 2, 2, 2] if k >= 10 else [2, 2]
        x = [30.0 * t, 50.0 + 20.0 * t, 30.0 * t, 60.0 + 25.0 * t, 200.0][:len(ids)]
        v = [30.0, 20.0, 30.0, 25.0, 10.0][:len(ids)]
        acc.update_vehicles(t, dt, ids, "r", 0, x, v, [2000.0] * len(ids), 5.0, run=run)
    whole = acc.vehicle_table()
    assert whole["conflicts_all"].sum() >= 2
    assert whole["run"].tolist() == sorted(whole["run"].tolist())
    for r in range(3):
        table = acc.vehicle_table(r)
        rows = whole["run"] == r
        assert sorted(table) == sorted(whole)
        for key, col in table.items():
            np.testing.assert_array_equal(col, whole[key][rows], err_msg=key)
    assert acc.vehicle_table(1)["id"].size == 0


# ----------------------------------------------------------------- the speed process
def _speed_tick(**bad):
    proc = SpeedProcess.for_gate(resolve_gate_setup("combined", "D"), [0, 1])
    arrays = {"vid": np.array([[0, 1], [2, 3]]), "position": np.array([[10.0, 50.0]] * 2),
              "speed": np.full((2, 2), 20.0), "mass": np.full((2, 2), 2e3),
              "v_max": np.full((2, 2), 30.0), "seen_mass": np.full((2, 2), 2e3)}
    valid = np.array([[True, True], [True, False]])
    where = bad.pop("where", (0, 1))
    for name, value in bad.items():
        arrays[name] = arrays[name].copy()
        arrays[name][where] = value
    return proc.step(valid, arrays["vid"], arrays["position"], 0, arrays["speed"],
                     arrays["mass"], arrays["v_max"], seen_mass=arrays["seen_mass"])


@pytest.mark.parametrize(("name", "value", "words"), [
    ("vid", -1, "vid must be >= 0"),
    ("position", np.nan, "position must be finite (m)"),
    ("speed", np.inf, "speed must be finite (m/s)"),
    ("mass", 0.0, "mass must be finite and > 0 (kg)"),
    ("seen_mass", np.nan, "seen_mass must be finite and > 0 (kg)"),
    ("v_max", -1.0, "v_max must be a speed >= 0 in m/s (finite)"),
])
def test_a_tick_refuses_each_bad_input_of_a_valid_vehicle_by_name(name, value, words):
    with pytest.raises(ValueError, match=f"^{words.replace('(', '[(]').replace(')', '[)]')}"):
        _speed_tick(**{name: value})


def test_bad_inputs_of_invalid_slots_are_ignored_and_the_first_bad_input_is_named():
    out = _speed_tick(position=np.nan, speed=np.nan, mass=-1.0, where=(1, 1))
    assert np.isnan(out.desired[1, 1]) and np.isfinite(out.desired[0]).all()
    with pytest.raises(ValueError, match="^position must be"):
        _speed_tick(position=np.nan, mass=-1.0, v_max=np.inf)


# ------------------------------------------------------------------- the gate process
def _process(runs=3):
    return GateProcess(resolve_gate_setup("access", "C", None, 200.0, None), list(range(runs)))


def test_queue_heads_and_entries_follow_each_runs_queue():
    proc = _process()
    for _ in range(6):
        proc.begin_tick()
        proc.decide(np.full((3, 1), -1))
        proc.end_tick()
    proc.begin_tick()
    length = proc.queue_length.copy()
    heads = proc.queue_heads(int(length.max()) + 2)
    for r in range(3):
        np.testing.assert_array_equal(heads[r, :length[r]], proc.queued(r))
        assert (heads[r, length[r]:] == -1).all()
    assert proc.queue_heads(0).shape == (3, 0)
    counts = np.minimum(length, 1)
    proc.enter_counts(counts)
    for r in range(3):
        np.testing.assert_array_equal(proc.queued(r), heads[r, counts[r]:length[r]])
        entered = heads[r, :counts[r]]
        assert (proc.t_entered[r, entered] == proc.time).all()
    # a count out of range is refused and nothing enters
    before = proc.n_entered.copy()
    with pytest.raises(ValueError, match=r"counts must be in \[0, queue length\] per run"):
        proc.enter_counts(proc.queue_length + np.array([0, 0, 1]))
    with pytest.raises(ValueError, match="counts must be in"):
        proc.enter_counts([-1, 0, 0])
    np.testing.assert_array_equal(proc.n_entered, before)


def test_decide_counts_each_arrival_in_its_class_and_refuses_bad_ticks():
    proc = _process()
    ticks = [np.flatnonzero(proc.arrive[r])[:2] for r in range(3)]
    last = max(t.max() for t in ticks)
    for _ in range(last + 1):
        proc.begin_tick()
        if proc.tick < last:
            proc.decide(np.full((3, 1), -1))
            proc.end_tick()
    ids = np.array([t for t in ticks])  # two arrivals per run
    admitted = proc.decide(ids)
    for r in range(3):
        cls = proc.arrival_class[r, ids[r]]
        np.testing.assert_array_equal(proc._requests[r], np.bincount(cls, minlength=3))
        np.testing.assert_array_equal(proc._admitted[r],
                                      np.bincount(cls[admitted[r]], minlength=3))
        np.testing.assert_array_equal(proc.decision[r, ids[r]], admitted[r].astype(np.int8))
        assert (proc.t_decided[r, ids[r]] == proc.time).all()
    proc.end_tick()
    proc.begin_tick()
    with pytest.raises(ValueError, match="an arrival reached the gate twice"):
        proc.decide(ids[:, :1])
    no_arrival = np.flatnonzero(~proc.arrive[0])[0]
    for bad in (no_arrival, proc.n_ticks, proc.n_ticks + 5):
        with pytest.raises(ValueError, match="arrivals must be ticks at which a vehicle"):
            proc.decide(np.array([[bad], [-1], [-1]]))
    # an explicit mask: a negative tick it marks valid is no arrival either
    with pytest.raises(ValueError, match="arrivals must be ticks at which a vehicle"):
        proc.decide(np.array([[-2], [-1], [-1]]), valid=np.array([[True], [False], [False]]))
    assert proc.decide(np.full((3, 1), -1)).tolist() == [[False]] * 3


def test_take_histories_gives_each_run_its_history_and_keeps_none():
    """What take_histories moves out of the process is, run by run, what run_history gave,
    contiguous per run; the process holds no history afterwards."""
    proc = _process(runs=4)
    for _ in range(12):
        proc.begin_tick()
        proc.decide(np.full((4, 1), -1))
        proc.end_tick(on_main=np.arange(4 * 3).reshape(4, 3))
    want = [proc.run_history(r) for r in range(4)]
    taken = proc.take_histories()
    assert proc.history == {}
    for r in range(4):
        assert sorted(taken) == sorted(want[r])
        for key, column in want[r].items():
            got = taken[key][r]
            assert got.dtype == column.dtype and got.flags.c_contiguous, key
            np.testing.assert_array_equal(got, column, err_msg=key)
