"""Two engines side by side on the same presets and seeds, as paired differences.

Run ``r`` of a scenario has the same seed in every engine (the seed depends on the root seed,
the scenario and the run index only), and the gate process splits it into the same demand and
gate streams, so run ``r`` of two engines sees the same arrivals and the same coin per vehicle
(common random numbers). The difference of a per-run number between two engines is therefore
taken run by run, and its 95 % t interval is far tighter than that of two independent samples.
A difference whose interval holds 0 is within the Monte Carlo noise.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from momentum_highway.experiments.summaries import mean_ci95, ok_records

__all__ = ["compare_runs", "paired_difference"]


def _finite(value: Any) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def paired_difference(a: Mapping[int, float | None], b: Mapping[int, float | None],
                      pairs: Iterable[int] | None = None) -> dict[str, Any]:
    """Mean of each side (all its runs), and the mean and 95 % CI of a - b over the paired runs.

    ``pairs`` (default: the runs both have) are the run indices that share a seed; of them,
    those where both sides have a number count. ``within_noise`` is True when the interval
    holds 0, False when it does not, and None when fewer than two pairs give no interval.
    """
    a_vals = [v for v in (_finite(x) for x in a.values()) if v is not None]
    b_vals = [v for v in (_finite(x) for x in b.values()) if v is not None]
    candidates = set(a) & set(b) if pairs is None else set(pairs)
    pairs = sorted(r for r in candidates
                   if _finite(a.get(r)) is not None and _finite(b.get(r)) is not None)
    diffs = [float(a[r]) - float(b[r]) for r in pairs]
    diff, ci = mean_ci95(diffs)
    return {
        "mean_a": float(np.mean(a_vals)) if a_vals else None,
        "mean_b": float(np.mean(b_vals)) if b_vals else None,
        "runs_a": len(a_vals),
        "runs_b": len(b_vals),
        "pairs": len(pairs),
        "difference": diff,
        "difference_ci95": ci,
        "within_noise": None if ci is None else bool(ci[0] <= 0.0 <= ci[1]),
    }


def compare_runs(records_a: Sequence[Mapping[str, Any]], records_b: Sequence[Mapping[str, Any]],
                 scenarios: Sequence[str], keys: Sequence[str]
                 ) -> dict[str, dict[str, dict[str, Any]]]:
    """``{scenario: {key: paired_difference}}`` of per-run scalars of two result folders.

    Runs are paired by index, and only where both records carry the same seed (same root seed,
    same scenario), so a folder of another root seed is never paired by mistake.
    """
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for name in scenarios:
        ra = {int(r["run"]): r for r in ok_records(records_a, name)}
        rb = {int(r["run"]): r for r in ok_records(records_b, name)}
        same_seed = {k for k in set(ra) & set(rb) if ra[k]["seed"] == rb[k]["seed"]}
        out[name] = {key: paired_difference({k: r["scalars"].get(key) for k, r in ra.items()},
                                            {k: r["scalars"].get(key) for k, r in rb.items()},
                                            same_seed)
                     for key in keys}
    return out
