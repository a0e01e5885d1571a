"""Surrogate safety measures of the combined study, per scenario and class, with 95 % CIs."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway import catalogue
from momentum_highway.plots.figure import CLASS_COLORS, new_figure, save_figure

__all__ = ["SAFETY_PANELS", "plot_safety"]

_PANEL_KEYS = ("conflicts_per_veh_h", "tet_s_per_veh_h", "tit_s2_per_veh_h", "max_drac",
               "inj_self_s_per_veh_h", "inj_other_s_per_veh_h")
"""The measures of the panels (keys of the summary's ``safety`` entry, in the catalogue)."""
SAFETY_PANELS: tuple[tuple[str, str], ...] = tuple(
    (key, catalogue.axis_label(key)) for key in _PANEL_KEYS)
"""(measure, axis label) of each panel; the labels are the catalogue's."""


def _bars(ax, xs: list[float], width: float, stats: list[Mapping[str, Any] | None],
          color: str, label: str) -> None:
    """One group's bars (one call for all scenarios: a call per bar with its error bar was
    most of the figure's cost); an undefined measure gets a hollow marker, never a zero
    bar."""
    defined = [(x, st) for x, st in zip(xs, stats, strict=True)
               if st is not None and st.get("mean") is not None]
    missing = [x for x, st in zip(xs, stats, strict=True)
               if st is None or st.get("mean") is None]
    if defined:
        means = np.array([st["mean"] for _, st in defined], float)
        # no interval (a single run): no error bar, as NaN draws none
        lo = np.array([np.nan if st.get("ci95") is None else st["ci95"][0]
                       for _, st in defined], float)
        hi = np.array([np.nan if st.get("ci95") is None else st["ci95"][1]
                       for _, st in defined], float)
        err = np.vstack([means - lo, hi - means]).clip(0)
        ax.bar([x for x, _ in defined], means, width, yerr=err, capsize=2, color=color,
               label=label)
    if missing:
        ax.plot(missing, [0.0] * len(missing), marker="x", color=color, linestyle="none",
                label=None if defined else label)


def plot_safety(summary: Mapping[str, Mapping[str, Any]], path: str | os.PathLike) -> Path:
    """One panel per measure of ``SAFETY_PANELS``: scenarios on x, all vehicles (grey)
    and each class (its colour) side by side; error bars: 95 % t interval over runs; x: the
    measure is undefined (no vehicle-hours of that class, no vehicle ahead).

    Parameters
    ----------
    summary : mapping of str to mapping
        Scenario -> its summary entry; its ``safety``
        ([`safety_summary`][momentum_highway.experiments.combined.safety_summary]) is drawn,
        scenarios without one are left out.
    path : str or os.PathLike
        The PNG file.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    names = [n for n in summary if summary[n].get("safety")]
    classes = list(next(iter(summary[n]["safety"]["per_class"] for n in names), {})) if names \
        else []
    fig = new_figure((12.0, 6.5))
    axes = fig.subplots(2, 3)
    groups = ["all", *classes]
    width = 0.8 / max(1, len(groups))
    colors = ["#999999", *CLASS_COLORS]
    for ax, (measure, label) in zip(axes.ravel(), SAFETY_PANELS, strict=True):
        for gi, group in enumerate(groups):
            stats = [summary[name]["safety"].get(measure) if group == "all"
                     else summary[name]["safety"]["per_class"][group].get(measure)
                     for name in names]
            xs = [si + (gi - (len(groups) - 1) / 2) * width for si in range(len(names))]
            _bars(ax, xs, width, stats, colors[gi],
                  group if group == "all" else f"class {group}")
        ax.set_xticks(np.arange(len(names)), names)
        ax.set_ylabel(label, fontsize=8)
        ax.set_ylim(bottom=0.0)
        ax.grid(axis="y", alpha=0.3)
    axes.ravel()[0].legend(fontsize=7)
    fig.suptitle("Surrogate safety measures on the protected road (follower's class; "
                 "error bars 95 % CI over runs)", fontsize=10)
    return save_figure(fig, path)
