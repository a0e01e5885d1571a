"""A rerun after damage on disk: the damaged run is named and done again, nothing crashes.

The case of issue 14: a run's ``.npz`` cut in half (its ``.json`` intact) used to be trusted on
resume, and every later rerun crashed with ``zipfile.BadZipFile`` in the summary.
"""

from __future__ import annotations

import json

import pytest

from momentum_highway.cli import main
from momentum_highway.experiments.gate_study import gate_tasks, run_gate_batch, run_gate_task
from momentum_highway.experiments.runner import run_experiment, run_files

GATE = ["--engine", "gate", "--scenarios", "A", "--runs", "3", "--duration", "200",
        "--no-frame"]


@pytest.mark.slow  # the rerun draws the study's figures: about 10 s, 40 s on a busy machine
def test_a_half_truncated_npz_is_redone_on_rerun(tmp_path, capsys):
    out = tmp_path / "study"
    # The three runs `access` would have made (the study's own tasks; no figures drawn).
    tasks = gate_tasks("access", ["A"], 3, 200.0, 0, "gate")
    first = run_experiment(tasks, run_gate_task, out, jobs=1, progress=False,
                           batch_fn=run_gate_batch, batch_size=250)
    json_path, npz_path = run_files(out, "A", 1)
    data = npz_path.read_bytes()
    npz_path.write_bytes(data[: len(data) // 2])
    capsys.readouterr()

    assert main(["access", *GATE, "--out", str(out)]) == 0
    err = capsys.readouterr().err
    warnings = [line for line in err.splitlines() if line.startswith("warning:")]
    assert warnings == [f"warning: {npz_path}: truncated ({len(data) // 2} of {len(data)} "
                        "bytes); the run is done again"]
    assert "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["n_ok"], summary["n_skipped"]) == (3, 2)
    assert npz_path.read_bytes() == data  # the same run again: the same bytes
    redone = json.loads(json_path.read_text())
    assert redone["scalars"] == first.records[1]["scalars"]


# --- an edited run record is checked like any input -----------------------------------------

_EDITS = {
    "huge": ('"risk_self": 1e308', "risk_self = 1e+308 is out of range (|value| <= 1e+12)"),
    "nan": ('"risk_self": NaN', "risk_self = nan is not a finite number"),
    "infinity": ('"risk_other": -Infinity', "risk_other = -inf is not a finite number"),
    "text": ('"risk_self": "abc"', "risk_self = 'abc' is not a number"),
    "negative time": ('"duration_s": -5.0', "duration_s = -5 is negative"),
    "negative count": ('"crashes": -1', "crashes = -1 is negative"),
    "negative wall time": ('"wall_time_s": -1.0', "wall_time_s = -1 is negative"),
}


def _edit(path, key_value: str) -> None:
    key = key_value.split(":")[0]
    record = json.loads(path.read_text())
    text = json.dumps(record)
    start = text.index(key + ":")
    end = min(i for i in (text.find(",", start), text.find("}", start)) if i != -1)
    path.write_text(text[:start] + key_value + text[end:])


@pytest.mark.parametrize("case", sorted(_EDITS))
def test_an_edited_record_is_damaged_redone_and_never_summarised(tmp_path, capsys, case):
    from momentum_highway.experiments.runfiles import check_run
    from momentum_highway.experiments.runner import load_records

    edit, reason = _EDITS[case]
    out = tmp_path / "study"
    tasks = gate_tasks("access", ["A"], 2, 200.0, 0, "gate")
    first = run_experiment(tasks, run_gate_task, out, jobs=1, progress=False)
    json_path, _ = run_files(out, "A", 1)
    _edit(json_path, edit)

    check = check_run(tasks[1], out)
    assert (check.state, check.path, check.reason) == ("damaged", json_path, reason)
    capsys.readouterr()
    assert [r["run"] for r in load_records(out)] == [0]  # left out of any table
    assert capsys.readouterr().err == f"warning: {json_path}: damaged ({reason}); left out\n"

    again = run_experiment(tasks, run_gate_task, out, jobs=1, progress=False)
    assert again.damaged == [(json_path, reason)]
    assert (again.n_skipped, again.n_ok) == (1, 2)
    assert again.records[1]["scalars"] == first.records[1]["scalars"]
    assert json.loads(json_path.read_text())["scalars"] == first.records[1]["scalars"]


def test_a_run_returning_an_untrustworthy_number_is_a_failed_run(tmp_path):
    from momentum_highway.experiments.records import store_run
    from momentum_highway.experiments.runner import RunResult

    task = gate_tasks("access", ["A"], 1, 200.0, 0, "gate")[0]
    record = store_run(task, RunResult(scalars={"risk_self": 1e308}), tmp_path, 0.1)
    assert record["status"] == "error"
    assert record["error"]["message"] == ("the run returned risk_self = 1e+308 is out of range "
                                          "(|value| <= 1e+12)")
    record = store_run(task, RunResult(scalars={"risk_self": float("nan"), "mean": -3.0}),
                    tmp_path, 0.1)
    assert record["status"] == "ok" and record["scalars"]["risk_self"] is None  # NaN is null
