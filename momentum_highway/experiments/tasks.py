"""Tasks and results of the Monte Carlo runner: what a run is given and what it returns.

A task's seed is a function of (root seed, scenario, run) only, so a run's numbers do not
depend on how many runs or scenarios an experiment asks for, nor on where it runs.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from momentum_highway.resultio import to_jsonable

__all__ = ["BatchRunFn", "RunFn", "RunResult", "RunTask", "Scalar", "check_scenario_name", "derive_seed",
           "make_tasks"]

Scalar = float | int | str | bool | None


def check_scenario_name(name: str) -> str:
    """``name`` if it can be a folder under ``runs/`` (nothing that could escape it).

    Parameters
    ----------
    name : str
        A scenario name.

    Returns
    -------
    str
        ``name``.

    Raises
    ------
    ValueError
        For an empty name, ``.`` or ``..``, or one with ``/``, ``\\`` or a NUL.
    """
    if (
        not isinstance(name, str)
        or not name
        or name in (".", "..")
        or any(ch in name for ch in ("/", "\\", "\0"))
    ):
        raise ValueError(
            f"scenario name must be a non-empty string usable as a folder name, got {name!r}"
        )
    return name


@dataclass(frozen=True)
class RunTask:
    """One Monte Carlo run: everything a worker needs, and nothing else.

    Parameters
    ----------
    study : str
        The study's name.
    scenario : str
        The scenario (its folder under ``runs/``).
    run : int
        The run's index within the scenario.
    seed : int
        The run's seed ([`derive_seed`][momentum_highway.experiments.tasks.derive_seed]).
    config : dict
        The full, JSON-normalised scenario config of the run (tuples are lists, NaN is
        None), so what the run function sees is exactly what is stored beside its result.
    engine : str
        The engine's name.
    """

    study: str
    scenario: str
    run: int
    seed: int
    config: dict[str, Any]
    engine: str


@dataclass
class RunResult:
    """What a run function returns.

    Parameters
    ----------
    scalars : dict, default {}
        One row of ``runs.csv`` (values: float, int, str, bool or None; numpy scalars are
        accepted and converted).
    series : dict of str to numpy.ndarray, default {}
        Per-run time series saved in the run's ``.npz``; leave it empty to write no ``.npz``
        at all.
    """

    scalars: dict[str, Scalar] = field(default_factory=dict)
    series: dict[str, np.ndarray] = field(default_factory=dict)


RunFn = Callable[[RunTask], RunResult]
BatchRunFn = Callable[[Sequence[RunTask]], Sequence["RunResult | BaseException"]]
"""Runs several tasks of one scenario at once; returns one result (or exception) per task."""


def derive_seed(root_seed: int, scenario: str, run: int) -> int:
    """Seed of run ``run`` of ``scenario``: a function of these three values only.

    ``SeedSequence(root_seed, spawn_key=(crc32(scenario), run)).generate_state(1)[0]``. CRC32
    (not Python's ``hash``, which is salted per process) keeps it stable across processes,
    machines and Python versions; using the run index as spawn key keeps it independent of
    how many runs or scenarios an experiment asks for.

    Parameters
    ----------
    root_seed : int
        The experiment's seed (>= 0).
    scenario : str
        The scenario's name ([`check_scenario_name`][momentum_highway.experiments.tasks.check_scenario_name]).
    run : int
        The run's index (>= 0).

    Returns
    -------
    int
        The seed, in ``[0, 2**32)``.

    Raises
    ------
    TypeError
        For a root seed that is not an int.
    ValueError
        For a negative root seed, a bad run index or scenario name.
    """
    if isinstance(root_seed, bool) or not isinstance(root_seed, (int, np.integer)):
        raise TypeError(f"root_seed must be an int, got {type(root_seed).__name__}")
    if root_seed < 0:
        raise ValueError(f"root_seed must be >= 0, got {root_seed}")
    if isinstance(run, bool) or not isinstance(run, (int, np.integer)) or run < 0:
        raise ValueError(f"run must be an int >= 0, got {run!r}")
    key = zlib.crc32(check_scenario_name(scenario).encode("utf-8"))
    seq = np.random.SeedSequence(int(root_seed), spawn_key=(key, int(run)))
    return int(seq.generate_state(1)[0])


def make_tasks(
    study: str,
    scenarios: Mapping[str, Mapping[str, Any]],
    runs: int | Iterable[int],
    root_seed: int,
    engine: str,
) -> list[RunTask]:
    """Tasks for every (scenario, run), scenario-major, with seeds from `derive_seed`.

    ``runs`` is a count (runs 0 .. runs-1) or an explicit iterable of run indices (to add runs
    100-199 to an experiment later, say). Each task gets its own JSON-normalised deep copy of
    its scenario's config, so a run function that mutates its config cannot affect other runs.

    Parameters
    ----------
    study : str
        The study's name.
    scenarios : mapping of str to mapping
        Scenario name -> its config.
    runs : int or iterable of int
        A count, or the run indices (unique).
    root_seed : int
        The experiment's seed (>= 0).
    engine : str
        The engine's name.

    Returns
    -------
    list of RunTask

    Raises
    ------
    ValueError
        For a negative count, repeated run indices, or a bad scenario name or seed.
    TypeError
        For a config that is not a mapping.

    Examples
    --------
    >>> tasks = make_tasks("access", {"A": {"duration": 100.0}}, 2, 0, "gate")
    >>> [(t.scenario, t.run) for t in tasks], tasks[0].seed == derive_seed(0, "A", 0)
    ([('A', 0), ('A', 1)], True)
    """
    if isinstance(runs, (int, np.integer)) and not isinstance(runs, bool):
        if runs < 0:
            raise ValueError(f"runs must be >= 0, got {runs}")
        run_ids = list(range(int(runs)))
    else:
        run_ids = [int(r) for r in runs]
        if len(set(run_ids)) != len(run_ids):
            raise ValueError("run indices must be unique")
    tasks = []
    for name, config in scenarios.items():
        check_scenario_name(name)
        if not isinstance(config, Mapping):
            raise TypeError(f"config of scenario {name!r} must be a mapping")
        for run in run_ids:
            tasks.append(
                RunTask(
                    study=str(study),
                    scenario=name,
                    run=run,
                    seed=derive_seed(root_seed, name, run),
                    config=to_jsonable(dict(config)),
                    engine=str(engine),
                )
            )
    return tasks
