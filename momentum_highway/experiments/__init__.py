"""Monte Carlo experiments: the engine-agnostic runner (seeds, executors, resumable results)."""

from momentum_highway.experiments.runner import (
    CSV_BASE_COLUMNS,
    ExperimentResult,
    RunFn,
    RunResult,
    RunTask,
    derive_seed,
    flatten_record,
    load_records,
    make_tasks,
    run_experiment,
    run_files,
    to_jsonable,
    write_json_atomic,
    write_manifest,
    write_npz_atomic,
    write_runs_csv,
)

__all__ = [
    "CSV_BASE_COLUMNS",
    "ExperimentResult",
    "RunFn",
    "RunResult",
    "RunTask",
    "derive_seed",
    "flatten_record",
    "load_records",
    "make_tasks",
    "run_experiment",
    "run_files",
    "to_jsonable",
    "write_json_atomic",
    "write_manifest",
    "write_npz_atomic",
    "write_runs_csv",
]
