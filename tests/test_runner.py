"""Tests of the Monte Carlo runner (momentum_highway.experiments.runner).

Real runs, real worker processes, real files: the run functions live in
momentum_highway.experiments._selftest so that child processes can import them.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
import zipfile
import zlib

import numpy as np
import pytest

from momentum_highway.experiments import (
    CSV_BASE_COLUMNS,
    derive_seed,
    load_records,
    make_tasks,
    run_experiment,
    run_files,
    write_json_atomic,
    write_manifest,
    write_npz_atomic,
    write_runs_csv,
)
from momentum_highway.experiments import runner as runner_mod
from momentum_highway.experiments._selftest import (
    bad_result_run,
    failing_run,
    object_series_run,
    scalars_only_run,
    toy_run,
)
from momentum_highway.resultio import (
    atomic_write,
    decode_npz,
    encode_npz,
    sync_filesystem,
    to_jsonable,
    write_npz_checked,
)

SCENARIOS = {"A": {"n": 8, "scale": 1.0}, "B": {"n": 5, "scale": 10.0}}
VOLATILE = ("wall_time_s", "finished_utc")


def _stable(records):
    """Records without the fields that legitimately change between executions."""
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in records]


def _tasks(root_seed=7, runs=3, scenarios=SCENARIOS):
    return make_tasks("toy", scenarios, runs, root_seed, "none")


def _no_temp_files(out_dir):
    return not [p for p in out_dir.rglob("*") if p.name.endswith(".tmp")]


# ---------------------------------------------------------------- seeds and tasks


def test_seed_derivation_is_pinned():
    # The derivation is part of the results' identity: changing it silently changes every
    # published number, so pin both the formula and one literal value.
    expected = np.random.SeedSequence(123, spawn_key=(zlib.crc32(b"B"), 3)).generate_state(1)[0]
    assert derive_seed(123, "B", 3) == int(expected)
    assert derive_seed(42, "A", 0) == 647790145


def test_seeds_independent_of_run_count_scenarios_and_order():
    few = {(t.scenario, t.run): t.seed for t in _tasks(runs=5)}
    many = {(t.scenario, t.run): t.seed for t in _tasks(runs=50)}
    assert all(many[k] == v for k, v in few.items())
    only_b = make_tasks("other-study", {"B": {}}, [3, 40], 7, "other-engine")
    assert only_b[0].seed == many[("B", 3)] and only_b[1].seed == many[("B", 40)]
    reordered = make_tasks("toy", {"B": SCENARIOS["B"], "A": SCENARIOS["A"]}, 5, 7, "none")
    assert {(t.scenario, t.run): t.seed for t in reordered} == few


def test_seeds_distinct_and_depend_on_root():
    seeds = [t.seed for t in _tasks(runs=200)]
    assert len(set(seeds)) == len(seeds)
    other = [t.seed for t in _tasks(root_seed=8, runs=200)]
    assert not set(seeds) & set(other)
    assert all(isinstance(s, int) and 0 <= s < 2**32 for s in seeds)


def test_make_tasks_normalises_and_copies_config():
    tasks = make_tasks("s", {"A": {"v": (1.0, np.float32(2.5)), "k": np.int64(3)}}, 2, 0, "e")
    assert tasks[0].config == {"v": [1.0, 2.5], "k": 3}
    assert type(tasks[0].config["k"]) is int
    tasks[0].config["v"].append(99)  # a run mutating its config must not leak into others
    assert tasks[1].config == {"v": [1.0, 2.5], "k": 3}
    assert [(t.study, t.scenario, t.run, t.engine) for t in tasks] == [
        ("s", "A", 0, "e"),
        ("s", "A", 1, "e"),
    ]


@pytest.mark.parametrize("name", ["", ".", "..", "a/b", "a\\b"])
def test_bad_scenario_names_rejected(name):
    with pytest.raises(ValueError, match="scenario name"):
        make_tasks("s", {name: {}}, 1, 0, "e")


def test_make_tasks_rejects_bad_arguments():
    with pytest.raises(ValueError):
        make_tasks("s", {"A": {}}, -1, 0, "e")
    with pytest.raises(ValueError):
        make_tasks("s", {"A": {}}, [1, 1], 0, "e")
    with pytest.raises(ValueError):
        make_tasks("s", {"A": {}}, 1, -5, "e")
    with pytest.raises(TypeError):
        make_tasks("s", {"A": {"f": object()}}, 1, 0, "e")


# ---------------------------------------------------------------- determinism


def test_same_root_seed_same_numbers_whatever_jobs(tmp_path):
    tasks = _tasks(runs=4)
    serial = run_experiment(tasks, toy_run, tmp_path / "j1", jobs=1, progress=False)
    pooled = run_experiment(tasks, toy_run, tmp_path / "j2", jobs=2, progress=False)
    assert serial.n_ok == pooled.n_ok == len(tasks)
    assert _stable(serial.records) == _stable(pooled.records)
    assert [(r["scenario"], r["run"]) for r in pooled.records] == [
        (t.scenario, t.run) for t in tasks
    ]  # task order, not completion order
    for t in tasks:
        a = serial.load_series(t.scenario, t.run)
        b = pooled.load_series(t.scenario, t.run)
        assert a.keys() == b.keys() == {"t", "x"}
        np.testing.assert_array_equal(a["x"], b["x"])
    # The same file to the byte, whether this process encoded it or a worker did.
    assert [r["npz"] for r in serial.records] == [r["npz"] for r in pooled.records]


def test_a_series_that_cannot_be_stored_fails_its_run_in_a_pool_too(tmp_path):
    tasks = make_tasks("toy", {"A": {"n": 4}}, 2, 0, "e")
    done = run_experiment(tasks, object_series_run, tmp_path, jobs=2, progress=False)
    assert done.n_failed == 2
    for record in done.records:
        assert record["status"] == "error"
        assert "has dtype object" in record["error"]["message"]
    assert not list(tmp_path.rglob("*.npz"))


def test_spawned_workers_import_the_run_function(tmp_path):
    # spawn re-imports everything in the child: proves run functions need only be importable.
    tasks = _tasks(runs=2)
    spawned = run_experiment(
        tasks, toy_run, tmp_path / "spawn", jobs=2, progress=False, mp_context="spawn"
    )
    serial = run_experiment(tasks, toy_run, tmp_path / "serial", jobs=1, progress=False)
    assert spawned.n_ok == len(tasks)
    assert _stable(spawned.records) == _stable(serial.records)


def test_different_root_seed_different_numbers(tmp_path):
    a = run_experiment(_tasks(7), toy_run, tmp_path / "a", jobs=1, progress=False)
    b = run_experiment(_tasks(8), toy_run, tmp_path / "b", jobs=1, progress=False)
    means_a = [r["scalars"]["mean"] for r in a.records]
    means_b = [r["scalars"]["mean"] for r in b.records]
    assert all(x != y for x, y in zip(means_a, means_b, strict=True))


def test_run_values_match_a_direct_call(tmp_path):
    task = _tasks(runs=1)[0]
    res = run_experiment([task], toy_run, tmp_path, jobs=1, progress=False)
    rec = res.records[0]
    direct = toy_run(task)
    assert rec["scalars"]["mean"] == direct.scalars["mean"]  # exact: JSON round-trips floats
    assert rec["scalars"]["count"] == 8 and rec["scalars"]["positive"] in (True, False)
    assert rec["status"] == "ok" and rec["error"] is None
    assert rec["seed"] == task.seed and rec["config"] == task.config
    assert rec["series"] == ["t", "x"]
    assert rec["wall_time_s"] >= 0


# ---------------------------------------------------------------- resume


def test_resume_runs_only_what_is_missing(tmp_path):
    tasks = _tasks(runs=2)  # 4 tasks
    first = run_experiment(tasks, toy_run, tmp_path, jobs=1, progress=False)
    assert (first.n_ok, first.n_skipped) == (4, 0)
    paths = [run_files(tmp_path, t.scenario, t.run)[0] for t in tasks]
    mtimes = {p: p.stat().st_mtime_ns for p in paths}
    paths[2].unlink()

    second = run_experiment(tasks, toy_run, tmp_path, jobs=2, progress=False)
    assert (second.n_ok, second.n_failed, second.n_skipped) == (4, 0, 3)
    for p in (paths[0], paths[1], paths[3]):
        assert p.stat().st_mtime_ns == mtimes[p], f"{p.name} was rewritten"
    assert paths[2].exists()
    assert _stable(second.records) == _stable(first.records)

    third = run_experiment(tasks, toy_run, tmp_path, jobs=1, progress=False)
    assert third.n_skipped == 4
    assert _no_temp_files(tmp_path)


def test_resume_reruns_when_inputs_change(tmp_path):
    run_experiment(_tasks(runs=2), toy_run, tmp_path, jobs=1, progress=False)
    changed_config = _tasks(runs=2, scenarios={"A": {"n": 9}, "B": SCENARIOS["B"]})
    res = run_experiment(changed_config, toy_run, tmp_path, jobs=1, progress=False)
    assert res.n_skipped == 2  # only scenario B is unchanged
    assert res.records[0]["scalars"]["count"] == 9
    res = run_experiment(_tasks(root_seed=99, runs=2), toy_run, tmp_path, jobs=1, progress=False)
    assert res.n_skipped == 0


def test_resume_reruns_when_series_file_is_missing(tmp_path):
    tasks = _tasks(runs=1)
    run_experiment(tasks, toy_run, tmp_path, jobs=1, progress=False)
    run_files(tmp_path, "A", 0)[1].unlink()
    res = run_experiment(tasks, toy_run, tmp_path, jobs=1, progress=False)
    assert res.n_skipped == 1
    assert set(res.load_series("A", 0)) == {"t", "x"}


def _truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _flip_a_byte(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # same size: only the checksum can tell
    path.write_bytes(bytes(data))


def _drop_digest_and_truncate(path):
    # A record written before records carried the .npz digest: checked the slow way.
    json_path = path.with_suffix(".json")
    record = json.loads(json_path.read_text())
    del record["npz"]
    json_path.write_text(json.dumps(record))
    _truncate(path)


def _other_runs_record(path):
    record = json.loads(path.read_text())
    record["run"] = 0  # run 1's file holds run 0's record (a bad copy, say)
    path.write_text(json.dumps(record))


DAMAGE = {
    "npz truncated": (1, _truncate),
    "npz corrupt, same size": (1, _flip_a_byte),
    "npz missing": (1, lambda p: p.unlink()),
    "npz truncated, record without digest": (1, _drop_digest_and_truncate),
    "json truncated": (0, _truncate),
    "json not a record": (0, lambda p: p.write_text("[1, 2, 3]\n")),
    "json of another run": (0, _other_runs_record),
    "json without scalars": (0, lambda p: p.write_text(json.dumps(
        {k: v for k, v in json.loads(p.read_text()).items() if k != "scalars"}))),
}


@pytest.mark.parametrize("kind", sorted(DAMAGE))
def test_resume_redoes_a_damaged_run_and_names_the_file(kind, tmp_path, capsys):
    tasks = _tasks(runs=3)  # 6 tasks
    first = run_experiment(tasks, toy_run, tmp_path, jobs=1, progress=False)
    which, damage = DAMAGE[kind]
    bad = run_files(tmp_path, "A", 1)[which]
    damage(bad)
    capsys.readouterr()

    again = run_experiment(tasks, toy_run, tmp_path, jobs=1, progress=False)
    err = capsys.readouterr().err
    assert (again.n_ok, again.n_skipped) == (6, 5)
    assert [path for path, _ in again.damaged] == [bad]
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"warning: {bad}:"), err
    assert _stable(again.records) == _stable(first.records)
    for t in tasks:  # every series loads again, the redone one too
        np.testing.assert_array_equal(again.load_series(t.scenario, t.run)["x"],
                                      first.load_series(t.scenario, t.run)["x"])
    assert run_experiment(tasks, toy_run, tmp_path, jobs=1, progress=False).n_skipped == 6
    assert capsys.readouterr().err == ""


def test_a_damaged_npz_is_refused_by_name_when_read(tmp_path):
    from momentum_highway.experiments.runfiles import DamagedRunError
    from momentum_highway.experiments.summaries import load_run_series

    res = run_experiment(_tasks(runs=1), toy_run, tmp_path, jobs=1, progress=False)
    npz = run_files(tmp_path, "B", 0)[1]
    _truncate(npz)
    with pytest.raises(DamagedRunError, match=f"{npz}: truncated"):
        load_run_series(tmp_path, res.records[1])
    with pytest.raises(DamagedRunError, match="truncated"):
        res.load_series("B", 0)
    npz.unlink()
    with pytest.raises(DamagedRunError, match=f"{npz}: missing"):
        load_run_series(tmp_path, res.records[1])


def test_the_record_holds_the_size_and_crc32_of_its_npz(tmp_path):
    res = run_experiment(_tasks(runs=1), toy_run, tmp_path, jobs=1, progress=False)
    npz = run_files(tmp_path, "A", 0)[1]
    data = npz.read_bytes()
    assert res.records[0]["npz"] == {"size_bytes": len(data), "crc32": zlib.crc32(data)}
    # The same arrays give the same bytes (no timestamps), so the digest is reproducible.
    other = run_experiment(_tasks(runs=1), toy_run, tmp_path / "again", jobs=2, progress=False)
    assert run_files(tmp_path / "again", "A", 0)[1].read_bytes() == data
    assert other.records[0]["npz"] == res.records[0]["npz"]


def test_many_damaged_runs_are_named_up_to_a_limit(tmp_path, capsys):
    tasks = make_tasks("toy", {"A": {"n": 4}}, runner_mod.MAX_DAMAGE_LINES + 5, 3, "none")
    run_experiment(tasks, toy_run, tmp_path, jobs=1, progress=False)
    for t in tasks:
        _truncate(run_files(tmp_path, t.scenario, t.run)[1])
    capsys.readouterr()
    again = run_experiment(tasks, toy_run, tmp_path, jobs=1, progress=False)
    lines = capsys.readouterr().err.splitlines()
    assert len(again.damaged) == len(tasks) and again.n_skipped == 0
    assert len(lines) == runner_mod.MAX_DAMAGE_LINES + 1
    assert lines[-1].startswith("warning: 5 more damaged run(s)")


def test_runs_made_with_other_inputs_are_redone_with_one_note(tmp_path, capsys):
    run_experiment(_tasks(runs=3), toy_run, tmp_path, jobs=1, progress=False)
    capsys.readouterr()
    res = run_experiment(_tasks(root_seed=99, runs=3), toy_run, tmp_path, jobs=1,
                         progress=False)
    err = capsys.readouterr().err.splitlines()
    assert res.n_skipped == 0 and res.damaged == []
    assert err == [f"note: 6 run(s) under {tmp_path / 'runs'} were made with another seed, "
                   "config, engine or study and are done again"]


def test_a_file_that_cannot_be_written_names_itself_and_keeps_finished_runs(tmp_path):
    from momentum_highway.resultio import ResultWriteError

    tasks = _tasks(runs=2)
    run_experiment(tasks[:2], toy_run, tmp_path, jobs=1, progress=False)  # A 0 and 1
    kept = {p: p.stat().st_mtime_ns for p in (tmp_path / "runs" / "A").iterdir()}
    blocker = tmp_path / "runs" / "B"  # a file where the runs of B should go
    blocker.write_text("not a folder\n")
    with pytest.raises(ResultWriteError) as info:
        run_experiment(tasks, toy_run, tmp_path, jobs=2, progress=False)
    assert str(info.value).startswith(f"cannot write {tmp_path / 'runs' / 'B'}/run_0000")
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "runs" / "A").iterdir()} == kept
    assert _no_temp_files(tmp_path)
    blocker.unlink()
    assert run_experiment(tasks, toy_run, tmp_path, jobs=1, progress=False).n_skipped == 2


# ---------------------------------------------------------------- failures


def test_failing_run_is_recorded_and_retried(tmp_path):
    scenarios = {"A": {"n": 4, "fail_run": 2}}
    tasks = make_tasks("toy", scenarios, 4, 1, "none")
    res = run_experiment(tasks, failing_run, tmp_path, jobs=2, progress=False)
    assert (res.n_ok, res.n_failed, res.n_skipped) == (3, 1, 0)
    bad = res.records[2]
    assert bad["status"] == "error" and bad["run"] == 2
    assert bad["error"]["type"] == "ValueError"
    assert bad["error"]["message"] == "planned failure in run 2"
    assert "failing_run" in bad["error"]["traceback"]
    assert not run_files(tmp_path, "A", 2)[1].exists()
    assert [r["status"] for r in res.records] == ["ok", "ok", "error", "ok"]
    with pytest.raises(KeyError):
        res.load_series("A", 2)

    # Same tasks, a run function that no longer fails: only the failed run is executed.
    retry = run_experiment(tasks, toy_run, tmp_path, jobs=1, progress=False)
    assert (retry.n_ok, retry.n_failed, retry.n_skipped) == (4, 0, 3)
    assert retry.records[2]["status"] == "ok"


def test_invalid_result_is_an_error_not_a_crash(tmp_path):
    res = run_experiment(_tasks(runs=1), bad_result_run, tmp_path, jobs=1, progress=False)
    assert res.n_failed == 2
    assert res.records[0]["error"]["type"] == "TypeError"
    assert "bad" in res.records[0]["error"]["message"]


# ---------------------------------------------------------------- files and tables


def test_scalars_only_run_writes_no_npz_and_nan_becomes_null(tmp_path):
    res = run_experiment(_tasks(runs=2), scalars_only_run, tmp_path, jobs=1, progress=False)
    assert res.n_ok == 4
    assert not list(tmp_path.rglob("*.npz"))
    assert res.load_series("A", 0) == {}
    text = run_files(tmp_path, "A", 0)[0].read_text()
    assert '"missing": null' in text and "NaN" not in text


def test_runs_csv_is_tidy_and_readable(tmp_path):
    scenarios = {"A": {"n": 4, "fail_run": 1}, "B": {"n": 3}}
    tasks = make_tasks("toy", scenarios, 3, 5, "none")
    res = run_experiment(tasks, failing_run, tmp_path, jobs=1, progress=False)
    path = write_runs_csv(res.records, tmp_path / "runs.csv")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(tasks)
    header = list(rows[0])
    scalar_cols = sorted(["mean", "std", "first", "count", "label", "positive"])
    assert header == [*CSV_BASE_COLUMNS, *scalar_cols, "error"]
    assert [(r["scenario"], int(r["run"])) for r in rows] == [(t.scenario, t.run) for t in tasks]
    assert [int(r["seed"]) for r in rows] == [t.seed for t in tasks]
    failed = rows[1]
    assert failed["status"] == "error" and failed["mean"] == ""
    assert failed["error"].startswith("ValueError: planned failure")
    assert float(rows[0]["mean"]) == res.records[0]["scalars"]["mean"]
    assert res.frame_rows()[0]["mean"] == res.records[0]["scalars"]["mean"]

    pd = pytest.importorskip("pandas")
    frame = pd.read_csv(path)
    assert frame.shape[0] == len(tasks)
    assert frame["mean"].isna().sum() == 1
    assert frame.groupby("scenario")["run"].count().to_dict() == {"A": 3, "B": 3}


def test_load_records_rebuilds_from_folder(tmp_path):
    tasks = _tasks(runs=3)
    res = run_experiment(tasks, toy_run, tmp_path, jobs=1, progress=False)
    assert load_records(tmp_path) == res.records  # tasks are scenario-major, run-sorted


def test_load_records_names_and_leaves_out_a_damaged_record(tmp_path, capsys):
    res = run_experiment(_tasks(runs=3), toy_run, tmp_path, jobs=1, progress=False)
    bad = run_files(tmp_path, "A", 1)[0]
    _truncate(bad)
    odd = run_files(tmp_path, "B", 2)[0]
    odd.write_text('{"scenario": "B", "run": null}')
    capsys.readouterr()
    assert load_records(tmp_path) == [r for r in res.records
                                      if (r["scenario"], r["run"]) not in (("A", 1), ("B", 2))]
    assert capsys.readouterr().err.splitlines() == [
        f"warning: {bad}: not a readable run record; left out",
        f"warning: {odd}: not a readable run record; left out"]


def test_manifest_has_the_reproducibility_keys(tmp_path):
    tasks = _tasks(runs=2)
    res = run_experiment(tasks, toy_run, tmp_path, jobs=1, progress=False)
    path = write_manifest(
        tmp_path,
        study="toy",
        engine="none",
        config={"scenarios": SCENARIOS, "runs": 2},
        root_seed=7,
        tasks=tasks,
        wall_time=res.wall_time,
        extra={"jobs": 1},
    )
    manifest = json.loads(path.read_text())
    for key in (
        "study",
        "engine",
        "root_seed",
        "config",
        "seeds",
        "python",
        "platform",
        "packages",
        "wall_time_s",
        "command",
        "created_utc",
        "jobs",
    ):
        assert key in manifest, key
    assert manifest["config"]["scenarios"] == SCENARIOS
    assert manifest["seeds"]["B"]["1"] == tasks[3].seed
    packages = manifest["packages"]
    for name in ("momentum_highway", "numpy", "gymnasium", "highway-env", "matplotlib"):
        assert name in packages
    assert packages["numpy"] == np.__version__
    with pytest.raises(ValueError, match="overwrite"):
        write_manifest(
            tmp_path,
            study="t",
            engine="e",
            config={},
            root_seed=0,
            tasks=[],
            wall_time=0.0,
            extra={"seeds": {}},
        )


def test_write_json_atomic_strict_json_with_numpy(tmp_path):
    obj = {
        "a": np.float64(1.5),
        "b": np.arange(3),
        "c": (float("nan"), float("inf"), np.int32(4)),
        "d": np.bool_(True),
        1: "int key",
    }
    path = write_json_atomic(obj, tmp_path / "sub" / "x.json")
    loaded = json.loads(path.read_text())  # strict: would fail on NaN/Infinity tokens
    assert loaded == {"a": 1.5, "b": [0, 1, 2], "c": [None, None, 4], "d": True, "1": "int key"}
    assert _no_temp_files(tmp_path)


def test_failed_atomic_write_leaves_old_file_and_no_temp(tmp_path):
    path = write_json_atomic({"v": 1}, tmp_path / "x.json")

    def explode(fh):
        fh.write(b'{"v": 2')  # half written ...
        raise RuntimeError("disk full")  # ... then the writer dies

    with pytest.raises(RuntimeError):
        atomic_write(path, explode)
    assert json.loads(path.read_text()) == {"v": 1}
    assert _no_temp_files(tmp_path)
    with pytest.raises(TypeError):
        write_npz_atomic({"o": np.array([{}, 1], dtype=object)}, tmp_path / "o.npz")
    assert not (tmp_path / "o.npz").exists()


def test_npz_roundtrip(tmp_path):
    arrays = {"x": np.linspace(0, 1, 7), "k": np.arange(4, dtype=np.int16)}
    path = write_npz_atomic(arrays, tmp_path / "s.npz")
    with np.load(path, allow_pickle=False) as data:
        assert set(data.files) == {"x", "k"}
        np.testing.assert_array_equal(data["k"], arrays["k"])
        assert data["k"].dtype == np.int16


_NPZ_CASES = {
    "float": np.linspace(0, 1, 1001), "counts": np.arange(3003).reshape(1001, 3) % 7,
    "scalar": np.float64(3.5), "empty": np.zeros((0, 3)), "bools": np.array([True, False]),
    "fortran": np.asfortranarray(np.arange(12.0).reshape(3, 4)),
    "strided": np.arange(10)[::2], "names": np.array(["car", "motorcycle"]),
    "int16": np.arange(5, dtype=np.int16), "ümlaut": np.arange(3),
}


def test_encoded_npz_is_the_zip_that_zipfile_writes(tmp_path):
    """encode_npz writes its archive itself (zipfile's per-member cost was as large as the
    deflate): every member as zipfile would record it, numpy's .npy bytes inside, CRCs that
    check, the same bytes each time."""
    data = encode_npz(_NPZ_CASES)
    assert encode_npz(_NPZ_CASES) == data
    ref = io.BytesIO()
    with zipfile.ZipFile(ref, "w", zipfile.ZIP_DEFLATED) as zf:
        for key, value in _NPZ_CASES.items():
            npy = io.BytesIO()
            np.lib.format.write_array(npy, np.asarray(value), allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type, info.external_attr = zipfile.ZIP_DEFLATED, 0o600 << 16
            zf.writestr(info, npy.getvalue(), compresslevel=1)
    with zipfile.ZipFile(io.BytesIO(data)) as ours, zipfile.ZipFile(ref) as theirs:
        assert ours.testzip() is None
        infos = ours.infolist()
        assert len(infos) == len(_NPZ_CASES)
        for mine, want in zip(infos, theirs.infolist(), strict=True):
            # every field but the sizes and offsets, which follow the deflate stream
            same = ("filename", "date_time", "compress_type", "external_attr", "flag_bits",
                    "create_system", "create_version", "extract_version", "CRC",
                    "file_size")
            assert [getattr(mine, f) for f in same] == [getattr(want, f) for f in same]
            assert ours.read(mine) == theirs.read(want)  # numpy's .npy bytes
    path = tmp_path / "cases.npz"
    write_npz_checked(_NPZ_CASES, path)
    with np.load(path, allow_pickle=False) as loaded:
        assert loaded.files == list(_NPZ_CASES)
        for key, value in _NPZ_CASES.items():
            got = loaded[key]
            assert got.dtype == np.asarray(value).dtype and got.shape == np.shape(value), key
            np.testing.assert_array_equal(got, value, err_msg=key)
    stored = encode_npz(_NPZ_CASES, compress=False)
    with zipfile.ZipFile(io.BytesIO(stored)) as zf:
        assert {i.compress_type for i in zf.infolist()} == {zipfile.ZIP_STORED}
        assert zf.testzip() is None


def test_an_archive_past_the_classic_zip_limits_gets_zip64_records():
    """More than 65535 members (the classic end record's count) goes through zipfile's
    zip64 records, and loads (decode_npz hands it to numpy.load)."""
    many = {f"a{i}": np.int8(i % 100) for i in range(0x10000 + 1)}
    data = encode_npz(many, compress=False)
    with np.load(io.BytesIO(data), allow_pickle=False) as loaded:
        assert len(loaded.files) == len(many)
        assert int(loaded["a65536"]) == 65536 % 100
    assert int(decode_npz(data, ["a65536", "nope"])["a65536"]) == 65536 % 100


def _same_arrays(got, want):
    assert list(got) == list(want)
    for key, value in want.items():
        assert got[key].dtype == value.dtype and got[key].shape == value.shape, key
        # writable, and laid out as numpy.load lays it out (Fortran order kept)
        assert got[key].flags.writeable, key
        assert got[key].flags.f_contiguous == value.flags.f_contiguous, key
        np.testing.assert_array_equal(got[key], value, err_msg=key)


def test_decode_npz_gives_what_numpy_load_gives(tmp_path):
    """Our archives and numpy's own (savez_compressed: zipfile with zip64 extras in the
    local headers) decode to numpy.load's arrays, all or only the keys asked for."""
    ours = encode_npz(_NPZ_CASES)
    np.savez_compressed(tmp_path / "numpy.npz", **_NPZ_CASES)
    for data in (ours, (tmp_path / "numpy.npz").read_bytes(),
                 encode_npz(_NPZ_CASES, compress=False)):
        with np.load(io.BytesIO(data), allow_pickle=False) as loaded:
            want = {k: loaded[k] for k in loaded.files}
        _same_arrays(decode_npz(data), want)
        _same_arrays(decode_npz(data, ["names", "counts", "absent"]),
                     {k: want[k] for k in ("counts", "names")})


def test_decode_npz_refuses_a_damaged_member():
    data = bytearray(encode_npz({"x": np.linspace(0, 1, 5000), "k": np.arange(3)}))
    data[200] ^= 0xFF  # inside x's deflate stream
    with pytest.raises(ValueError, match="member 'x'"):
        decode_npz(bytes(data), ["x"])
    assert decode_npz(bytes(data), ["k"])["k"].tolist() == [0, 1, 2]  # k is intact
    with pytest.raises(ValueError):
        decode_npz(bytes(data[:-30]))  # the directory cut


# ---------------------------------------------------------------- arguments


def test_run_experiment_rejects_bad_arguments(tmp_path):
    tasks = _tasks(runs=1)
    with pytest.raises(ValueError, match="executor"):
        run_experiment(tasks, toy_run, tmp_path, executor="threads")
    with pytest.raises(ValueError, match="jobs"):
        run_experiment(tasks, toy_run, tmp_path, jobs=0)
    with pytest.raises(ValueError, match="duplicate"):
        run_experiment(tasks + tasks[:1], toy_run, tmp_path, jobs=1)
    with pytest.raises(TypeError):
        run_experiment([("A", 0)], toy_run, tmp_path, jobs=1)


def test_empty_experiment(tmp_path):
    res = run_experiment([], toy_run, tmp_path / "empty", progress=False)
    assert (res.records, res.n_ok, res.n_failed, res.n_skipped) == ([], 0, 0, 0)
    assert (tmp_path / "empty").is_dir()


def test_progress_bar_does_not_change_results(tmp_path, capsys):
    tasks = _tasks(runs=2)
    res = run_experiment(tasks, toy_run, tmp_path / "p", jobs=1, progress=True, desc="toy-bar")
    quiet = run_experiment(tasks, toy_run, tmp_path / "q", jobs=1, progress=False)
    assert _stable(res.records) == _stable(quiet.records)
    assert "toy-bar" in capsys.readouterr().err


def test_default_jobs_is_the_available_cores():
    jobs = runner_mod.default_jobs()
    assert 1 <= jobs <= (os.cpu_count() or 1)


# ---------------------------------------------------------------- dask


def test_dask_local_cluster_gives_the_same_numbers(tmp_path):
    # A real LocalCluster of two worker processes; CI installs the `dist` extra for it.
    pytest.importorskip("distributed")
    scenarios = {"A": {"n": 4, "fail_run": 1}, "B": {"n": 3}}
    tasks = make_tasks("toy", scenarios, 3, 11, "none")
    serial = run_experiment(tasks, failing_run, tmp_path / "serial", jobs=1, progress=False)
    dask = run_experiment(
        tasks, failing_run, tmp_path / "dask", jobs=2, executor="dask", progress=False
    )
    assert (dask.n_ok, dask.n_failed) == (5, 1)
    strip = [{k: v for k, v in r.items() if k != "error"} for r in _stable(dask.records)]
    ref = [{k: v for k, v in r.items() if k != "error"} for r in _stable(serial.records)]
    assert strip == ref
    assert dask.records[1]["error"]["type"] == "ValueError"
    again = run_experiment(
        tasks, toy_run, tmp_path / "dask", jobs=2, executor="dask", progress=False
    )
    assert (again.n_ok, again.n_skipped) == (6, 5)
    assert math.isfinite(again.wall_time)


def test_a_batch_is_made_durable_on_its_own_filesystem(tmp_path):
    """sync_filesystem flushes the folder's filesystem (syncfs on Linux, not os.sync of the
    whole machine); a folder that is not there is an error, not a silent no-op."""
    (tmp_path / "run.json").write_text("{}")
    sync_filesystem(tmp_path)
    if sys.platform.startswith("linux"):
        import momentum_highway.resultio as resultio

        assert resultio._libc_syncfs() is not None
    with pytest.raises(FileNotFoundError):
        sync_filesystem(tmp_path / "missing")


def test_to_jsonable_makes_plain_json_and_names_where_it_cannot():
    from dataclasses import dataclass
    from enum import Enum
    from pathlib import PurePosixPath

    class Mode(Enum):
        CAP = "cap"

    @dataclass
    class Point:
        x: float
        tags: tuple

    obj = {"a": np.float32(1.5), "n": np.int64(3), "ok": np.bool_(True), "nan": float("nan"),
           "arr": np.array([[1, 2], [3, 4]]), "inf": np.array([np.inf, 2.0]),
           "mode": Mode.CAP, "path": PurePosixPath("out/x"), 7: Point(2.0, (1, "b"))}
    plain = to_jsonable(obj)
    assert plain == {"a": 1.5, "n": 3, "ok": True, "nan": None, "arr": [[1, 2], [3, 4]],
                     "inf": [None, 2.0], "mode": "cap", "path": "out/x",
                     "7": {"x": 2.0, "tags": [1, "b"]}}
    assert json.loads(json.dumps(plain, allow_nan=False)) == plain
    for bad, where in (({"a": [1, {"b": object()}]}, r"\$\.a\[1\]\.b: object"),
                       ({"x": {(1, 2): 3}}, r"\$\.x: mapping key \(1, 2\)"),
                       ({"c": np.complex128(1)}, r"\$\.c: numpy complex128"),
                       ([Point(1.0, ({1},))], r"\$\[0\]\.tags\[0\]: set")):
        with pytest.raises(TypeError, match=where):
            to_jsonable(bad)


def test_on_started_runs_once_when_workers_have_the_units(tmp_path):
    """on_started comes once, when the workers have every unit (or before this process
    computes them), so the caller can prepare what follows the runs meanwhile; a rerun with
    nothing left to do does not call it."""
    calls: list[str] = []
    tasks = _tasks(runs=3)
    res = run_experiment(tasks, toy_run, tmp_path / "pool", jobs=2, progress=False,
                         on_started=lambda: calls.append("pool"))
    assert calls == ["pool"] and res.n_ok == len(tasks)
    run_experiment(tasks, toy_run, tmp_path / "serial", jobs=1, progress=False,
                   on_started=lambda: calls.append("serial"))
    assert calls == ["pool", "serial"]
    run_experiment(tasks, toy_run, tmp_path / "serial", jobs=1, progress=False,
                   on_started=lambda: calls.append("resumed"))
    assert calls == ["pool", "serial"]
