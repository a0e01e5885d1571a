"""``manifest.json``: everything needed to reproduce and audit a result folder."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from collections.abc import Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

from momentum_highway.experiments.records import utc_now
from momentum_highway.experiments.tasks import RunTask
from momentum_highway.resultio import write_json_atomic

__all__ = ["write_manifest"]

# Versions reported in manifest.json (distribution names for importlib.metadata).
_MANIFEST_PACKAGES = (
    "numpy",
    "gymnasium",
    "highway-env",
    "matplotlib",
    "tqdm",
    "pandas",
    "dask",
    "distributed",
    "eclipse-sumo",
)


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _git_commit() -> str | None:
    # Only for a source checkout (editable install); an installed copy in site-packages may
    # sit inside some unrelated repository whose commit would be misleading.
    here = Path(__file__).resolve().parent
    if "site-packages" in here.parts:
        return None
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return None
    commit = out.stdout.strip()
    return commit if out.returncode == 0 and commit else None


def write_manifest(
    out_dir: str | os.PathLike[str],
    *,
    study: str,
    engine: str,
    config: Any,
    root_seed: int,
    tasks: Sequence[RunTask],
    wall_time: float,
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``out_dir/manifest.json``: everything needed to reproduce and audit the folder.

    Holds the full config, the root seed and every task's seed, Python and platform, versions
    of momentum_highway and its main dependencies (null when not installed), the engine, the
    wall time, the command line, the git commit of the package (when it is a checkout) and a
    UTC timestamp.

    Parameters
    ----------
    out_dir : str or os.PathLike
        The result folder.
    study : str
        The study's name.
    engine : str
        The engine's name.
    config : object
        The study's config (JSON-able).
    root_seed : int
        The root seed.
    tasks : sequence of RunTask
        The tasks of the command (their seeds are listed per scenario and run).
    wall_time : float
        The command's wall time, s.
    extra : mapping, optional
        More top-level keys (they may not overwrite the standard ones).

    Returns
    -------
    pathlib.Path
        ``out_dir/manifest.json``.

    Raises
    ------
    ValueError
        For an ``extra`` key that is a standard one.
    ResultWriteError
        When the file cannot be written.
    """
    import momentum_highway

    seeds: dict[str, dict[str, int]] = {}
    for task in tasks:
        seeds.setdefault(task.scenario, {})[str(task.run)] = task.seed
    packages = {"momentum_highway": getattr(momentum_highway, "__version__", None)}
    packages.update({name: _version(name) for name in _MANIFEST_PACKAGES})
    manifest: dict[str, Any] = {
        "study": study,
        "engine": engine,
        "root_seed": root_seed,
        "n_tasks": len(tasks),
        "scenarios": sorted(seeds),
        "config": config,
        "seeds": seeds,
        "seed_derivation": (
            "SeedSequence(root_seed, spawn_key=(zlib.crc32(scenario.encode()), run))"
            ".generate_state(1)[0]"
        ),
        "wall_time_s": wall_time,
        "python": sys.version,
        "platform": {
            "system": platform.system(),
            "release": platform.release(),
            "machine": platform.machine(),
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
        },
        "packages": packages,
        "git_commit": _git_commit(),
        "command": list(sys.argv),
        "created_utc": utc_now(),
    }
    for key, value in (extra or {}).items():
        if key in manifest:
            raise ValueError(f"extra key {key!r} would overwrite a standard manifest key")
        manifest[key] = value
    return write_json_atomic(manifest, Path(out_dir) / "manifest.json")
