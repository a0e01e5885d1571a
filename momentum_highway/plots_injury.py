"""Figures of the NHTSA injury curves (paper Figs. 1 and 2) and their 1 % MAIS3+ thresholds.

Drawn with ``matplotlib.figure.Figure`` and the Agg canvas directly, never through pyplot, so
it needs no display, keeps no global figure state and is safe to call from worker threads.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway.injury import (
    LEVELS,
    NHTSA_FRONTAL,
    NHTSA_REAR,
    InjuryCurve,
    paper_thresholds,
)
from momentum_highway.plots import new_figure, save_figure
from momentum_highway.resultio import write_json_atomic
from momentum_highway.units import KMH, to_kmh

__all__ = ["injury_curves_figures", "threshold_table_kmh"]

_DV_MAX_KMH = 120.0
_THRESHOLD_P = 0.01
_THRESHOLD_LEVEL = "MAIS3+"


def _threshold_kmh(curve: InjuryCurve, p: float) -> float | None:
    """The curve's threshold in km/h, or None when it lies outside the curve's domain."""
    try:
        return float(to_kmh(curve.threshold(p)))
    except ValueError:
        return None


def threshold_table_kmh(p: float = _THRESHOLD_P) -> dict[str, dict[str, float | None]]:
    """{kind: {level: threshold in km/h at risk ``p``, or None if outside validity}}."""
    return {
        "frontal": {lvl: _threshold_kmh(NHTSA_FRONTAL[lvl], p) for lvl in LEVELS},
        "rear": {lvl: _threshold_kmh(NHTSA_REAR[lvl], p) for lvl in LEVELS},
    }


def _draw(
    curves: Mapping[str, InjuryCurve],
    title: str,
    threshold_kmh: float,
    paper_kmh: float,
    path: Path,
    dpi: int,
) -> None:
    fig = new_figure((9.0, 4.5))
    ax = fig.add_subplot()
    dv_kmh = np.linspace(0.0, _DV_MAX_KMH, 601)  # 0.2 km/h steps; 85 km/h is a grid point
    for lvl in LEVELS:
        curve = curves[lvl]
        p = curve.probability(dv_kmh * KMH)  # NaN beyond dv_valid_max breaks the line there
        label = lvl
        if curve.dv_valid_max is not None:
            label = f"{lvl} (valid to {to_kmh(curve.dv_valid_max):.0f} km/h)"
        ax.plot(dv_kmh, p, lw=1.8, label=label)
    ax.axhline(_THRESHOLD_P, color="0.4", lw=0.8, ls=":", label=f"p = {_THRESHOLD_P:g}")
    ax.plot([threshold_kmh], [_THRESHOLD_P], "ko", ms=4)
    ax.axvline(
        threshold_kmh, color="k", lw=1.0, ls="--",
        label=f"1 % {_THRESHOLD_LEVEL}: {threshold_kmh:.2f} km/h",
    )
    if abs(paper_kmh - threshold_kmh) > 0.05:
        ax.axvline(paper_kmh, color="tab:red", lw=1.0, ls="-.",
                   label=f"paper's threshold: {paper_kmh:.2f} km/h")
    ax.set_xlim(0.0, _DV_MAX_KMH)
    ax.set_ylim(0.0, 1.0)
    ax.set_xlabel(r"$\Delta v$ (km/h)")
    ax.set_ylabel("probability of injury of level or worse (-)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    fig.legend(loc="outside right upper", fontsize="small")  # keeps the curves uncovered
    save_figure(fig, path, dpi=dpi)


def injury_curves_figures(out_dir: str | os.PathLike[str], *, dpi: int = 150) -> dict[str, Any]:
    """Draw the paper's two injury-curve figures and write ``summary.json`` into ``out_dir``.

    Writes ``injury_frontal.png`` and ``injury_rear.png`` (probability vs dv, 0-120 km/h, one
    line per level, the 1 % MAIS3+ threshold marked, and the paper's stated threshold too
    where it differs) and ``summary.json`` with ``mais3_1pct_frontal_kmh``,
    ``mais3_1pct_rear_kmh``, ``paper_dv_self_max_kmh``, ``paper_dv_other_max_kmh`` and
    ``thresholds_kmh`` ({kind: {level: 1 % threshold in km/h, or null outside validity}}).
    All files are written atomically. Returns the summary plus ``"figures"``, the PNG paths.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table = threshold_table_kmh(_THRESHOLD_P)
    # Round away the km/h -> m/s -> km/h float noise so the JSON shows 23.19, not 23.189999...
    paper = {k: round(float(to_kmh(v)), 9) for k, v in paper_thresholds().items()}
    frontal_kmh = table["frontal"][_THRESHOLD_LEVEL]
    rear_kmh = table["rear"][_THRESHOLD_LEVEL]
    if frontal_kmh is None or rear_kmh is None:  # cannot happen with the NHTSA table
        raise RuntimeError("1 % MAIS3+ threshold outside the curves' validity")

    figures = [out / "injury_frontal.png", out / "injury_rear.png"]
    _draw(NHTSA_FRONTAL, "Frontal collision: NHTSA MAIS(05/08) injury risk",
          frontal_kmh, paper["dv_self_max"], figures[0], dpi)
    _draw(NHTSA_REAR, "Rear-end collision: NHTSA MAIS(05/08) injury risk",
          rear_kmh, paper["dv_other_max"], figures[1], dpi)

    summary: dict[str, Any] = {
        "mais3_1pct_frontal_kmh": frontal_kmh,
        "mais3_1pct_rear_kmh": rear_kmh,
        "paper_dv_self_max_kmh": paper["dv_self_max"],
        "paper_dv_other_max_kmh": paper["dv_other_max"],
        "threshold_p": _THRESHOLD_P,
        "thresholds_kmh": table,
    }
    write_json_atomic(summary, out / "summary.json")
    return {**summary, "figures": [str(p) for p in figures]}
