"""The overtake figures (paper Fig. 11): speed, dv_self and dv_other of a follower over time."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from momentum_highway.metrics import threshold_times
from momentum_highway.plots.figure import KIND_COLORS, new_figure, save_figure
from momentum_highway.units import kmh, to_kmh

__all__ = ["LEADER_TITLES", "OVER_COLOR", "WITHIN_COLOR", "overtake_figure", "plot_overtake",
           "plot_overtake_grid", "threshold_label"]

OVER_COLOR = "#c81414"  # red: over the threshold (beyond THRESHOLD_TOLERANCE)
WITHIN_COLOR = "#147814"  # green: at the cap or below it

LEADER_TITLES = {"hgv": "A: slow HGV (60 km/h)", "motorcycle": "B: slow motorcycle (60 km/h)",
                 "stranded": "C: standing PV"}


def threshold_label(dv: np.ndarray, threshold: float, dt: float) -> tuple[str, bool]:
    """The status text of a dv trace against its threshold (m/s) and whether it is over.

    "over 17.2 s, at cap 21.5 s", "at cap 21.5 s" or "below": over and at cap as
    [`momentum_highway.metrics.exceeds`][momentum_highway.metrics.exceeds] and ``at_cap`` have it, so a vehicle held at
    its cap is labelled so, not drawn as over it.

    Parameters
    ----------
    dv : numpy.ndarray
        The dv trace, m/s, one sample per ``dt``.
    threshold : float
        Its threshold, m/s.
    dt : float
        The sample interval, s.

    Returns
    -------
    tuple
        ``(text, over)``.
    """
    over, cap = threshold_times(dv, threshold, dt)
    parts = ([f"over {over:.1f} s"] if over > 0 else []) + (
        [f"at cap {cap:.1f} s"] if cap > 0 else [])
    return (", ".join(parts) or "below"), over > 0


def _status_line(ax, lines: list[tuple[str, bool]], names: list[str] | None = None) -> None:
    """Per follower, the threshold status in the panel's top right (red only when over)."""
    for k, (text, over) in enumerate(lines):
        prefix = f"{names[k]}: " if names else ""
        ax.text(0.99, 0.97 - 0.1 * k, prefix + text, transform=ax.transAxes, ha="right",
                va="top", fontsize=8, color=OVER_COLOR if over else WITHIN_COLOR,
                bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "none", "pad": 1.5})


def _trace_axes(axes, trace: Mapping[str, np.ndarray], summary: Mapping, label: str,
                color: str) -> list[tuple[str, bool]]:
    """Draw one follower's traces; returns its threshold status of dv_self and dv_other."""
    t = trace["t"]
    ax_v, ax_s, ax_o = axes
    ax_v.plot(t, to_kmh(trace["speed"]), color=color, label=label)
    ax_v.plot(t, to_kmh(trace["reference_speed"]), color=color, ls=":", lw=1)
    ax_s.plot(t, to_kmh(trace["dv_self"]), color=color, label=label)
    ax_o.plot(t, to_kmh(trace["dv_other"]), color=color, label=label)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    return [threshold_label(np.asarray(trace[key]), kmh(summary[f"{key}_max_kmh"]), dt)
            for key in ("dv_self", "dv_other")]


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


def overtake_figure(trace: Mapping[str, np.ndarray], summary: Mapping):
    """The figure of ``plot_overtake``, unsaved.

    Parameters
    ----------
    trace : mapping of str to numpy.ndarray
        The follower's trace (``t``, ``speed``, ``reference_speed``, ``dv_self``,
        ``dv_other``; SI units).
    summary : mapping
        The scene's summary (``experiments.overtake.summarise_episode``).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = new_figure((7.5, 7.0))
    axes = fig.subplots(3, 1, sharex=True)
    color = KIND_COLORS.get(summary["follower"], "C0")
    status = _trace_axes(axes, trace, summary, summary["follower"], color)
    _decorate(axes, summary)
    for ax, line in zip(axes[1:], status, strict=True):
        _status_line(ax, [line])
    if summary.get("t_notice_s") is not None:
        for ax in axes:
            ax.axvline(summary["t_notice_s"], color="grey", lw=0.8, ls="-.")
    mode = "with" if summary["speed_control"] else "without"
    axes[0].set_title(f"{summary['follower']} overtakes {LEADER_TITLES[summary['leader']]}, "
                      f"{mode} speed control")
    axes[0].legend(["speed", "reference v*"], loc="lower left", fontsize=8)
    return fig


def plot_overtake(trace: Mapping[str, np.ndarray], summary: Mapping,
                  path: str | os.PathLike) -> Path:
    """One scene: speed (and ``v*``, dotted), dv_self and dv_other against time, with thresholds
    and, per dv panel, the time over the threshold and at the cap (red only when over).

    Parameters
    ----------
    trace : mapping of str to numpy.ndarray
        The follower's trace (SI units; shown in km/h).
    summary : mapping
        The scene's summary.
    path : str or os.PathLike
        The PNG file.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return save_figure(overtake_figure(trace, summary), path)


def plot_overtake_grid(results: Mapping[tuple[str, str], Mapping], path: str | os.PathLike,
                       leaders=("hgv", "motorcycle", "stranded"),
                       followers=("motorcycle", "car", "hgv")) -> Path:
    """The paper's Fig. 11: rows speed / dv_self / dv_other, columns leaders A-C.

    Parameters
    ----------
    results : mapping
        ``(leader, follower)`` -> ``{"trace": ..., "summary": ...}``
        (``experiments.overtake.run_grid``), every pair of ``leaders`` x ``followers``.
    path : str or os.PathLike
        The PNG file.
    leaders : sequence of str, default ("hgv", "motorcycle", "stranded")
        The columns.
    followers : sequence of str, default ("motorcycle", "car", "hgv")
        The lines of each panel.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    fig = new_figure((13.0, 8.5))
    axes = fig.subplots(3, len(leaders), sharex="col", sharey="row", squeeze=False)
    for c, lead in enumerate(leaders):
        col = axes[:, c]
        summary = None
        status = []
        for fol in followers:
            res = results[(lead, fol)]
            summary = res["summary"]
            status.append(_trace_axes(col, res["trace"], summary, fol,
                                      KIND_COLORS.get(fol, "C0")))
        _decorate(col, summary, first_col=(c == 0))
        for k, ax in enumerate(col[1:]):
            _status_line(ax, [s[k] for s in status], list(followers))
        col[0].set_title(LEADER_TITLES[lead])
    axes[0, 0].legend(loc="lower left", fontsize=8, title="follower (dotted: v*)")
    axes[1, 0].legend(loc="center right", fontsize=8)
    mode = "with" if summary["speed_control"] else "without"
    fig.suptitle(f"Overtake manoeuvres {mode} momentum-based speed control")
    return save_figure(fig, path)
