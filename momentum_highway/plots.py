"""Figures for the studies, drawn with matplotlib's Agg canvas (no display, no pyplot state)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from momentum_highway.resultio import atomic_write
from momentum_highway.units import to_kmh

KIND_COLORS = {"motorcycle": "#ff8c00", "car": "#2878e6", "hgv": "#822896",
               "hgv_slow": "#b070c0", "stranded": "#787878"}
CLASS_COLORS = ("#ff8c00", "#2878e6", "#822896", "#444444")
LEADER_TITLES = {"hgv": "A: slow HGV (60 km/h)", "motorcycle": "B: slow motorcycle (60 km/h)",
                 "stranded": "C: standing PV"}


def new_figure(figsize=(7.0, 4.0)) -> Figure:
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 150) -> Path:
    """Save as PNG atomically, so a killed run never leaves half a figure."""
    path = Path(path)
    atomic_write(path, lambda fh: fig.savefig(fh, dpi=dpi, format="png"))
    return path


def _trace_axes(axes, trace: Mapping[str, np.ndarray], summary: Mapping, label: str,
                color: str) -> None:
    t = trace["t"]
    ax_v, ax_s, ax_o = axes
    ax_v.plot(t, to_kmh(trace["speed"]), color=color, label=label)
    ax_v.plot(t, to_kmh(trace["reference_speed"]), color=color, ls=":", lw=1)
    ax_s.plot(t, to_kmh(trace["dv_self"]), color=color, label=label)
    ax_o.plot(t, to_kmh(trace["dv_other"]), color=color, label=label)


def _decorate(axes, summary: Mapping, first_col: bool = True) -> None:
    ax_v, ax_s, ax_o = axes
    ax_s.axhline(summary["dv_self_max_kmh"], color="k", ls="--", lw=1, label="threshold")
    ax_o.axhline(summary["dv_other_max_kmh"], color="k", ls="--", lw=1, label="threshold")
    if first_col:
        ax_v.set_ylabel("speed [km/h]")
        ax_s.set_ylabel(r"$\Delta v_i$ (self) [km/h]")
        ax_o.set_ylabel(r"$\Delta v_j$ (other) [km/h]")
    ax_o.set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)


def plot_overtake(trace: Mapping[str, np.ndarray], summary: Mapping, path) -> Path:
    """One scene: speed (and v*, dotted), dv_self and dv_other against time, with thresholds."""
    fig = new_figure((7.5, 7.0))
    axes = fig.subplots(3, 1, sharex=True)
    color = KIND_COLORS.get(summary["follower"], "C0")
    _trace_axes(axes, trace, summary, summary["follower"], color)
    _decorate(axes, summary)
    if summary.get("t_notice_s") is not None:
        for ax in axes:
            ax.axvline(summary["t_notice_s"], color="grey", lw=0.8, ls="-.")
    mode = "with" if summary["speed_control"] else "without"
    axes[0].set_title(f"{summary['follower']} overtakes {LEADER_TITLES[summary['leader']]}, "
                      f"{mode} speed control")
    axes[0].legend(["speed", "reference v*"], loc="lower left", fontsize=8)
    return save_figure(fig, path)


def plot_overtake_grid(results: Mapping[tuple[str, str], Mapping], path,
                       leaders=("hgv", "motorcycle", "stranded"),
                       followers=("motorcycle", "car", "hgv")) -> Path:
    """The paper's Fig. 9: rows speed / dv_self / dv_other, columns leaders A-C."""
    fig = new_figure((13.0, 8.5))
    axes = fig.subplots(3, len(leaders), sharex="col", sharey="row", squeeze=False)
    for c, lead in enumerate(leaders):
        col = axes[:, c]
        summary = None
        for fol in followers:
            res = results[(lead, fol)]
            summary = res["summary"]
            _trace_axes(col, res["trace"], summary, fol, KIND_COLORS.get(fol, "C0"))
        _decorate(col, summary, first_col=(c == 0))
        col[0].set_title(LEADER_TITLES[lead])
    axes[0, 0].legend(loc="lower left", fontsize=8, title="follower (dotted: v*)")
    axes[1, 0].legend(loc="upper right", fontsize=8)
    mode = "with" if summary["speed_control"] else "without"
    fig.suptitle(f"Overtake manoeuvres {mode} momentum-based speed control")
    return save_figure(fig, path)
