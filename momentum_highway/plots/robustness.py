"""The robustness sweeps: risk, travel time and heavy share against each option."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway import catalogue
from momentum_highway.plots.figure import CLASS_COLORS, new_figure, save_figure

__all__ = ["plot_robustness"]

_LABELS = {"compliance": "compliance (share following v*)",
           "advice_delay_s": "advice delay [s]",
           "message_loss": "message loss probability",
           "mass_misreport": "share of HGVs declaring 0.1 x mass",
           "mass_noise": "relative mass error (sigma)"}


def _band(ax, xs, rows, key, color, label) -> None:
    mean = np.array([np.nan if r.get(key) is None else r[key] for r in rows], float)
    lo = np.array([np.nan if not r.get(f"{key}_ci95") else r[f"{key}_ci95"][0] for r in rows])
    hi = np.array([np.nan if not r.get(f"{key}_ci95") else r[f"{key}_ci95"][1] for r in rows])
    ax.plot(xs, mean, "o-", color=color, label=label, lw=1.5, ms=4)
    ax.fill_between(xs, lo, hi, color=color, alpha=0.15, lw=0)


def plot_robustness(summary: Mapping[str, Sequence[Mapping[str, Any]]],
                    path: str | os.PathLike, title: str = "") -> Path:
    """Rows: risk to self and others (95 % CI bands), travel time, class III share; a column
    per option.

    Parameters
    ----------
    summary : mapping of str to sequence of mapping
        ``experiments.robustness.summarise_sweeps``'s result.
    path : str or os.PathLike
        The PNG file.
    title : str, default ""
        The figure's title.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    options = list(summary)
    fig = new_figure((3.2 * len(options) + 1.0, 8.0))
    axes = fig.subplots(3, len(options), squeeze=False, sharey="row")
    for c, option in enumerate(options):
        rows = summary[option]
        xs = np.array([r["value"] for r in rows], float)
        ax_r, ax_t, ax_h = axes[:, c]
        for ax, key, color in ((ax_r, "risk_self", "#d62728"), (ax_r, "risk_other", "#1f77b4"),
                               (ax_t, "travel_time_s", "#444444")):
            _band(ax, xs, rows, key, color, catalogue.legend_label(key))
        heavy = [np.nan if (r.get("composition") or {}).get("III") is None
                 else r["composition"]["III"] for r in rows]
        ax_h.plot(xs, heavy, "o-", color=CLASS_COLORS[2], lw=1.5, ms=4)
        ax_h.set_xlabel(_LABELS.get(option, option))
        for ax in (ax_r, ax_t, ax_h):
            ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("mean exceedance [m/s·s]")
    axes[1, 0].set_ylabel(catalogue.axis_label("travel_time_s"))
    axes[2, 0].set_ylabel("class III share of admitted")
    axes[0, 0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)
