"""The overtake figures (paper Fig. 9): speed, dv_self and dv_other of a follower over time."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from momentum_highway.plots.figure import KIND_COLORS, new_figure, save_figure
from momentum_highway.units import to_kmh

__all__ = ["LEADER_TITLES", "plot_overtake", "plot_overtake_grid"]

LEADER_TITLES = {"hgv": "A: slow HGV (60 km/h)", "motorcycle": "B: slow motorcycle (60 km/h)",
                 "stranded": "C: standing PV"}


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


def plot_overtake(trace: Mapping[str, np.ndarray], summary: Mapping,
                  path: str | os.PathLike) -> Path:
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


def plot_overtake_grid(results: Mapping[tuple[str, str], Mapping], path: str | os.PathLike,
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
