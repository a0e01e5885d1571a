"""Figures of the NHTSA injury curves (paper Figs. 1 and 2) with their thresholds marked.

Drawn with ``matplotlib.figure.Figure`` and the Agg canvas directly, never through pyplot, so
it needs no display, keeps no global figure state and is safe to call from worker threads.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from momentum_highway.injury import LEVELS, THRESHOLD_LEVEL, THRESHOLD_P, InjuryCurve
from momentum_highway.plots.figure import new_figure, save_figure
from momentum_highway.units import KMH, to_kmh

__all__ = ["plot_injury_curves"]

_DV_MAX_KMH = 120.0


def plot_injury_curves(
    curves: Mapping[str, InjuryCurve],
    path: str | os.PathLike[str],
    *,
    title: str,
    threshold_kmh: float,
    paper_kmh: float,
    p: float = THRESHOLD_P,
    level: str = THRESHOLD_LEVEL,
    dpi: int = 150,
) -> Path:
    """Probability vs dv (0-120 km/h), one line per level, the ``p`` ``level`` threshold marked.

    ``paper_kmh`` (the paper's stated threshold) gets its own line only where it differs from
    ``threshold_kmh`` by more than 0.05 km/h, so an agreeing threshold is not drawn twice.

    Parameters
    ----------
    curves : mapping of str to InjuryCurve
        Level -> curve, every level of ``injury.LEVELS`` (``NHTSA_FRONTAL`` or
        ``NHTSA_REAR``).
    path : str or os.PathLike
        The PNG file.
    title : str
        The figure's title.
    threshold_kmh : float
        The threshold the curves give at ``p``, km/h.
    paper_kmh : float
        The paper's stated threshold, km/h.
    p : float, default THRESHOLD_P
        The risk of the threshold.
    level : str, default THRESHOLD_LEVEL
        Its injury level (in the legend).
    dpi : int, default 150
        Resolution, dots per inch.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    fig = new_figure((9.0, 4.5))
    ax = fig.add_subplot()
    dv_kmh = np.linspace(0.0, _DV_MAX_KMH, 601)  # 0.2 km/h steps; 85 km/h is a grid point
    for lvl in LEVELS:
        curve = curves[lvl]
        prob = curve.probability(dv_kmh * KMH)  # NaN beyond dv_valid_max breaks the line there
        label = lvl
        if curve.dv_valid_max is not None:
            label = f"{lvl} (valid to {to_kmh(curve.dv_valid_max):.0f} km/h)"
        ax.plot(dv_kmh, prob, lw=1.8, label=label)
    ax.axhline(p, color="0.4", lw=0.8, ls=":", label=f"p = {p:g}")
    ax.plot([threshold_kmh], [p], "ko", ms=4)
    ax.axvline(
        threshold_kmh, color="k", lw=1.0, ls="--",
        label=f"{p * 100:g} % {level}: {threshold_kmh:.2f} km/h",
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
    return save_figure(fig, path, dpi=dpi)
