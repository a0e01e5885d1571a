"""The batch engine's regression set: every series of a few short runs of every gate scenario.

``python tests/data/make_batch_regression.py`` runs :data:`CASES` on the batch engine and
writes ``tests/data/batch_regression.npz`` (compressed): for each case and seed, every array
of ``GateEpisode.series()`` and, for the runs that record them, the trajectory table's
columns, under ``<case>__<seed>__<series>`` (``traj_<column>`` for the trajectories).
``tests/test_batch_regression.py`` reruns the same cases and compares every series.

The stored file was made from the numpy batch engine as it stood before its frame was
compiled (issue 23), so the test holds the compiled frame to the numpy model.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = HERE / "batch_regression.npz"
DURATION = 200.0
SEEDS = (0, 1, 2)

#: name -> (study, scenario, overrides, seeds, seeds that record trajectories)
CASES: dict[str, tuple[str, str, dict, tuple[int, ...], tuple[int, ...]]] = {
    **{f"combined_{s}": ("combined", s, {}, SEEDS, (0,) if s == "A" else ())
       for s in "ABCDEF"},
    **{f"access_{s}": ("access", s, {}, SEEDS, ()) for s in "ABC"},
    "combined_D_message_loss": ("combined", "D", {"message_loss": 0.3}, (0, 1), ()),
    "combined_D_advice_delay": ("combined", "D", {"advice_delay_s": 2.0}, (0, 1), ()),
    "combined_D_compliance": ("combined", "D", {"compliance": 0.7}, (0, 1), (1,)),
    "combined_D_mass_noise": ("combined", "D", {"mass_noise": 0.2}, (0, 1), ()),
    **{f"combined_B_{a}": ("combined", "B", {"speed_actuation": a}, (0, 1), ())
       for a in ("target", "cap", "hold")},
}


def run_case(name: str) -> dict[str, np.ndarray]:
    """Every series of every run of one case, keyed ``<case>__<seed>__<series>``."""
    from momentum_highway.engines import get_engine
    from momentum_highway.scenarios import resolve_gate_setup

    study, scenario, overrides, seeds, traj = CASES[name]
    setup = resolve_gate_setup(study, scenario, overrides, DURATION, 0.0)
    out: dict[str, np.ndarray] = {}
    with tempfile.TemporaryDirectory() as tmp:
        paths = [Path(tmp) / f"{seed}.npz" if seed in traj else None for seed in seeds]
        episodes = get_engine("batch").run_gate_batch([setup] * len(seeds), list(seeds),
                                                      trajectories=paths)
        for seed, ep, path in zip(seeds, episodes, paths, strict=True):
            for key, arr in ep.series().items():
                out[f"{name}__{seed}__{key}"] = np.asarray(arr)
            if path is not None:
                with np.load(path, allow_pickle=False) as table:
                    for key in table.files:
                        out[f"{name}__{seed}__traj_{key}"] = table[key]
    return out


def main() -> int:
    arrays: dict[str, np.ndarray] = {}
    for name in CASES:
        arrays.update(run_case(name))
        print(name, file=sys.stderr)
    np.savez_compressed(DATA, **arrays)
    print(f"wrote {DATA.name}: {len(arrays)} arrays, {DATA.stat().st_size / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
