"""The injury-curves study: the paper's Figs. 1-2 and the 1 % MAIS3+ thresholds they give."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from momentum_highway.injury import (
    NHTSA_FRONTAL,
    NHTSA_REAR,
    THRESHOLD_LEVEL,
    THRESHOLD_P,
    paper_thresholds,
    threshold_table_kmh,
)
from momentum_highway.plots.injury import plot_injury_curves
from momentum_highway.resultio import write_json_atomic
from momentum_highway.units import to_kmh

__all__ = ["run_curves"]


def run_curves(out_dir: str | os.PathLike[str], *, dpi: int = 150) -> dict[str, Any]:
    """Draw the paper's two injury-curve figures and write ``summary.json`` into ``out_dir``.

    Writes ``injury_frontal.png`` and ``injury_rear.png`` (probability vs dv, 0-120 km/h, one
    line per level, the 1 % MAIS3+ threshold marked, and the paper's stated threshold too
    where it differs) and ``summary.json`` with ``mais3_1pct_frontal_kmh``,
    ``mais3_1pct_rear_kmh``, ``paper_dv_self_max_kmh``, ``paper_dv_other_max_kmh``,
    ``threshold_p`` and ``thresholds_kmh`` ({kind: {level: 1 % threshold in km/h, or null
    outside validity}}). All files are written atomically. Returns the summary plus
    ``"figures"``, the PNG paths.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table = threshold_table_kmh(THRESHOLD_P)
    # Round away the km/h -> m/s -> km/h float noise so the JSON shows 23.19, not 23.189999...
    paper = {k: round(float(to_kmh(v)), 9) for k, v in paper_thresholds().items()}
    frontal_kmh = table["frontal"][THRESHOLD_LEVEL]
    rear_kmh = table["rear"][THRESHOLD_LEVEL]
    if frontal_kmh is None or rear_kmh is None:  # cannot happen with the NHTSA table
        raise RuntimeError("1 % MAIS3+ threshold outside the curves' validity")

    figures = [
        plot_injury_curves(NHTSA_FRONTAL, out / "injury_frontal.png",
                           title="Frontal collision: NHTSA MAIS(05/08) injury risk",
                           threshold_kmh=frontal_kmh, paper_kmh=paper["dv_self_max"], dpi=dpi),
        plot_injury_curves(NHTSA_REAR, out / "injury_rear.png",
                           title="Rear-end collision: NHTSA MAIS(05/08) injury risk",
                           threshold_kmh=rear_kmh, paper_kmh=paper["dv_other_max"], dpi=dpi),
    ]

    summary: dict[str, Any] = {
        "mais3_1pct_frontal_kmh": frontal_kmh,
        "mais3_1pct_rear_kmh": rear_kmh,
        "paper_dv_self_max_kmh": paper["dv_self_max"],
        "paper_dv_other_max_kmh": paper["dv_other_max"],
        "threshold_p": THRESHOLD_P,
        "thresholds_kmh": table,
    }
    write_json_atomic(summary, out / "summary.json")
    return {**summary, "figures": [str(p) for p in figures]}
