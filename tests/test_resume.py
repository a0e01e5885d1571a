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
