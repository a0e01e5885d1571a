"""Two result folders side by side on the same presets and seeds, as paired differences.

Run ``r`` of a scenario has the same seed in every engine (the seed depends on the root seed,
the scenario and the run index only), and the gate process splits it into the same demand and
gate streams, so run ``r`` of two engines sees the same arrivals and the same coin per vehicle
(common random numbers). The difference of a per-run number between two engines is therefore
taken run by run, and its 95 % t interval is far tighter than that of two independent samples.
A difference whose interval holds 0 is within the Monte Carlo noise.

The arithmetic is [`momentum_highway.statistics.paired_difference`][momentum_highway.statistics.paired_difference] (re-exported here):
``b - a``, the change from a to b.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from momentum_highway.experiments.summaries import ok_records
from momentum_highway.statistics import paired_difference

__all__ = ["compare_runs", "paired_difference"]


def compare_runs(records_a: Sequence[Mapping[str, Any]], records_b: Sequence[Mapping[str, Any]],
                 scenarios: Sequence[str], keys: Sequence[str]
                 ) -> dict[str, dict[str, dict[str, Any]]]:
    """``{scenario: {key: paired_difference}}`` of the per-run scalars of two result folders:
    ``b - a``, the change from the runs of ``records_a`` (the baseline) to those of
    ``records_b``.

    Runs are paired by index, and only where both records carry the same seed (same root seed,
    same scenario), so a folder of another root seed is never paired by mistake.

    Parameters
    ----------
    records_a : sequence of mapping
        The baseline's run records (e.g.
        [`load_records`][momentum_highway.experiments.records.load_records] of the reference
        engine's folder).
    records_b : sequence of mapping
        The compared folder's run records.
    scenarios : sequence of str
        The scenarios to compare.
    keys : sequence of str
        The per-run scalars to compare.

    Returns
    -------
    dict
        ``{scenario: {key: paired_difference(...)}}``: each entry as
        [`paired_difference`][momentum_highway.statistics.paired_difference]'s, in the
        scalar's unit.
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
