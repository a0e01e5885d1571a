"""Tiny run functions for testing the Monte Carlo runner.

They live in the package (not in tests/) so that worker processes, which import a run function
by its module path, can always find them, whatever the start method (fork, spawn, forkserver,
dask workers) and whether or not ``tests/`` is importable.
"""

from __future__ import annotations

import numpy as np

from momentum_highway.experiments.runner import RunResult, RunTask


def toy_run(task: RunTask) -> RunResult:
    """A few numbers and a series drawn from the task's own seed only."""
    rng = np.random.default_rng(task.seed)
    n = int(task.config.get("n", 16))
    scale = float(task.config.get("scale", 1.0))
    x = scale * rng.standard_normal(n)
    return RunResult(
        scalars={
            "mean": float(x.mean()),
            "std": np.float64(x.std()),  # numpy scalars are accepted
            "first": float(x[0]),
            "count": np.int64(n),
            "label": f"{task.scenario}-{task.run}",
            "positive": bool(x.mean() > 0),
        },
        series={"t": np.arange(n, dtype=float), "x": x},
    )


def failing_run(task: RunTask) -> RunResult:
    """Like `toy_run`, but raises for the run index ``config["fail_run"]``."""
    if task.run == task.config.get("fail_run"):
        raise ValueError(f"planned failure in run {task.run}")
    return toy_run(task)


def scalars_only_run(task: RunTask) -> RunResult:
    """No series: the runner must write no .npz."""
    rng = np.random.default_rng(task.seed)
    return RunResult(scalars={"u": float(rng.random()), "missing": float("nan")})


def bad_result_run(task: RunTask) -> RunResult:
    """Returns a scalar of an unsupported type: recorded as an error, not a crash."""
    return RunResult(scalars={"bad": [1, 2, 3]})


def object_series_run(task: RunTask) -> RunResult:
    """A series no ``.npz`` can hold without pickles (dtype object): the run fails."""
    return RunResult(scalars={"u": 1.0}, series={"o": np.array([{}, 1], dtype=object)})


def sleepy_run(task: RunTask) -> RunResult:
    """Like `toy_run` after ``config["sleep_s"]`` s: a run that is still going when the
    test interrupts the experiment."""
    import time

    time.sleep(float(task.config.get("sleep_s", 0.0)))
    return toy_run(task)
