"""Figures of the access study (paper Figs. 5-10) and of the combined study (Figs. 12-17).

Drawn on matplotlib ``Figure`` objects with the Agg canvas (``figure.new_figure``), never pyplot,
so they work headless, keep no global state and are safe in worker processes. Every figure is
saved atomically (``figure.save_figure``) so an interrupted run never leaves half a PNG. The
functions take already-aggregated numbers (means over runs, summaries): the statistics live
in the experiment modules, the drawing here.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway import catalogue
from momentum_highway.physics import class_names
from momentum_highway.plots.figure import CLASS_COLORS, new_figure, save_figure

__all__ = [
    "moving_average",
    "plot_access_share",
    "plot_arrival_rates",
    "plot_class_mix",
    "plot_control_error",
    "plot_probability_functions",
    "plot_risk",
    "plot_travel_times",
]

_SCENARIO_STYLES = ("-", "--", ":", "-.")


def _class_color(c: int) -> str:
    return CLASS_COLORS[c % len(CLASS_COLORS)]


def moving_average(x: np.ndarray, window: int, axis: int = 0) -> np.ndarray:
    """Trailing mean over the last ``window`` samples (fewer at the start), NaN-aware.

    Trailing (causal), like the controller's own filter, so a curve never shows a change
    before it happened; at the start the window holds the samples there are.

    Parameters
    ----------
    x : numpy.ndarray
        The samples; NaN and inf are left out of the means.
    window : int
        Samples per mean (at least 1).
    axis : int, default 0
        The time axis.

    Returns
    -------
    numpy.ndarray
        The shape of ``x``; NaN where a window holds no finite sample.

    Examples
    --------
    >>> moving_average(np.array([1.0, 3.0, np.nan, 5.0]), 2).tolist()
    [1.0, 2.0, 3.0, 5.0]
    """
    x = np.moveaxis(np.asarray(x, dtype=float), axis, 0)
    window = max(1, int(window))
    finite = np.isfinite(x)
    vals = np.where(finite, x, 0.0)
    csum = np.cumsum(vals, axis=0)
    ccnt = np.cumsum(finite, axis=0)
    pad = np.zeros((1, *x.shape[1:]))
    csum = np.concatenate([pad, csum])
    ccnt = np.concatenate([pad, ccnt])
    n = x.shape[0]
    hi = np.arange(1, n + 1)
    lo = np.maximum(0, hi - window)
    s = csum[hi] - csum[lo]
    c = ccnt[hi] - ccnt[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(c > 0, s / np.maximum(c, 1), np.nan)
    return np.moveaxis(out, 0, axis)


def _per_min(agg: Mapping[str, np.ndarray]) -> float:
    return 60.0 / float(agg.get("period", 1.0))


# --------------------------------------------------------------------------------------------
# Access study
# --------------------------------------------------------------------------------------------


def plot_arrival_rates(aggs: Mapping[str, Mapping[str, np.ndarray]], path: str | os.PathLike,
                       window: int = 60) -> Path:
    """Mean request rate at the gate per class and scenario (veh/min, trailing mean).

    Parameters
    ----------
    aggs : mapping of str to mapping of str to numpy.ndarray
        Scenario -> its per-tick means over runs (``access_pools``): ``t``, ``requests``
        (ticks x classes), ``period``.
    path : str or os.PathLike
        The PNG file.
    window : int, default 60
        Ticks of the trailing mean (60 s at the 1 s period).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    names = list(aggs)
    fig = new_figure((4.0 * len(names) + 1.0, 3.6))
    axes = fig.subplots(1, len(names), sharey=True, squeeze=False)[0]
    for ax, name in zip(axes, names, strict=True):
        a = aggs[name]
        rate = moving_average(a["requests"] * _per_min(a), window)
        for c, cname in enumerate(class_names(rate.shape[1])):
            ax.plot(a["t"], rate[:, c], color=_class_color(c), label=f"class {cname}")
        ax.set_title(f"scenario {name} ({int(a['n_runs'])} runs)")
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"requests at the gate [veh/min]\n({window} s trailing mean)")
    axes[0].legend(fontsize=8, loc="lower right")
    fig.suptitle("Mean vehicle arrival rates per scenario and class")
    return save_figure(fig, path)


def plot_control_error(aggs: Mapping[str, Mapping[str, np.ndarray]], path: str | os.PathLike,
                       reference: float | None = None) -> Path:
    """Mean error e(k) = r - yhat(k) over runs, shaded +- sigma/2 (the paper's Fig. 7).

    Parameters
    ----------
    aggs : mapping of str to mapping of str to numpy.ndarray
        Scenario -> its per-tick means over runs (``t``, ``e_mean``, ``e_std``, veh/min).
    path : str or os.PathLike
        The PNG file.
    reference : float, optional
        The reference r, veh/min, named in the title.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    fig = new_figure((7.5, 4.0))
    ax = fig.add_subplot()
    for i, (name, a) in enumerate(aggs.items()):
        color = f"C{i}"
        mean, half = a["e_mean"], 0.5 * a["e_std"]
        ax.plot(a["t"], mean, color=color, label=f"scenario {name}")
        ax.fill_between(a["t"], mean - half, mean + half, color=color, alpha=0.2, lw=0)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("e(k) = r - ŷ(k) [veh/min]")
    title = "Mean control error; shaded: ±σ/2 over runs"
    if reference is not None:
        title += f" (r = {reference:g} veh/min)"
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def plot_access_share(agg: Mapping[str, np.ndarray], scenario: str, path: str | os.PathLike,
                      window: int = 60) -> Path:
    """Access share of classes I-III over time (the paper's Figs. 8-10), two readings of it.

    Top: composition of the admitted flow (admitted of class c / admitted total). Bottom:
    admission rate (admitted of class c / requests of class c), the reading behind the paper's
    "60 % of the lightest vs 10 % of the heavy vehicles". Both are ratios of 60 s trailing sums
    of the run-averaged counts (equivalently, pooled over runs).

    Parameters
    ----------
    agg : mapping of str to numpy.ndarray
        One scenario's per-tick means over runs (``t``, ``requests``, ``admitted``).
    scenario : str
        Its name (in the title).
    path : str or os.PathLike
        The PNG file.
    window : int, default 60
        Ticks of the trailing sums.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    adm = moving_average(agg["admitted"], window)
    req = moving_average(agg["requests"], window)
    with np.errstate(invalid="ignore", divide="ignore"):
        total = adm.sum(axis=1, keepdims=True)
        comp = np.where(total > 0, adm / np.where(total > 0, total, 1), np.nan)
        rate = np.where(req > 0, adm / np.where(req > 0, req, 1), np.nan)
    fig = new_figure((7.5, 6.0))
    ax_c, ax_r = fig.subplots(2, 1, sharex=True)
    t = agg["t"]
    for c, cname in enumerate(class_names(adm.shape[1])):
        ax_c.plot(t, comp[:, c], color=_class_color(c), label=f"class {cname}")
        ax_r.plot(t, rate[:, c], color=_class_color(c), label=f"class {cname}")
    ax_c.set_ylabel("share of admitted flow")
    ax_r.set_ylabel("admitted / requested")
    ax_r.set_xlabel("time [s]")
    for ax in (ax_c, ax_r):
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    ax_c.legend(fontsize=8, loc="upper right")
    ax_c.set_title(f"Scenario {scenario}: mean access share of classes "
                   f"({int(agg['n_runs'])} runs, {window} s trailing window)")
    return save_figure(fig, path)


def plot_probability_functions(logistics: Sequence[Any], path: str | os.PathLike,
                               pi_range: tuple[float, float] = (-10.0, 10.0),
                               title: str = "Admission probability per class") -> Path:
    """p_yes(pi) of every class's LogisticAdmission (the paper's Fig. 5).

    Parameters
    ----------
    logistics : sequence of LogisticAdmission
        One per class, class I first.
    path : str or os.PathLike
        The PNG file.
    pi_range : tuple of float, default (-10.0, 10.0)
        The pi axis.
    title : str, default "Admission probability per class"
        The figure's title.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    pi = np.linspace(*pi_range, 401)
    fig = new_figure((6.5, 3.8))
    ax = fig.add_subplot()
    for c, (adm, cname) in enumerate(zip(logistics, class_names(len(logistics)), strict=True)):
        ax.plot(pi, adm.probability(pi), color=_class_color(c),
                label=f"class {cname}: δl={adm.delta_l:g}, δu={adm.delta_u:g}, "
                      f"λ={adm.lam:g}, π0={adm.pi0:g}")
    ax.set_xlabel("controller output π")
    ax.set_ylabel("admission probability")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return save_figure(fig, path)


# --------------------------------------------------------------------------------------------
# Combined study
# --------------------------------------------------------------------------------------------


def plot_class_mix(summary: Mapping[str, Mapping[str, Any]], path: str | os.PathLike,
                   reference: float | None = None) -> Path:
    """Admitted flow per class, stacked, per scenario (the paper's Figs. 12 and 15).

    The bar height is the admitted flow (veh/min); the labels give each class's share of it.

    Parameters
    ----------
    summary : mapping of str to mapping
        Scenario -> its summary entry (``admitted_per_class``, ``composition``; scenarios
        without ``admitted_per_class`` are left out).
    path : str or os.PathLike
        The PNG file.
    reference : float, optional
        The reference r, veh/min, drawn as a line.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    names = [n for n in summary if summary[n].get("admitted_per_class")]
    fig = new_figure((1.3 * len(names) + 3.0, 4.2))
    ax = fig.add_subplot()
    if not names:
        return save_figure(fig, path)
    classes = list(summary[names[0]]["admitted_per_class"])
    x = np.arange(len(names))
    bottom = np.zeros(len(names))
    for c, cname in enumerate(classes):
        vals = np.array([summary[n]["admitted_per_class"].get(cname) or 0.0 for n in names])
        ax.bar(x, vals, bottom=bottom, color=_class_color(c), label=f"class {cname}", width=0.6)
        for i, n in enumerate(names):
            share = (summary[n].get("composition") or {}).get(cname)
            if share is not None and vals[i] > 0.6:
                ax.text(x[i], bottom[i] + vals[i] / 2, f"{100 * share:.0f}%", ha="center",
                        va="center", fontsize=7, color="white")
        bottom += vals
    if reference is not None:
        ax.axhline(reference, color="k", ls="--", lw=0.8, label=f"r = {reference:g} veh/min")
    ax.set_xticks(x, [f"{n}\n{_mode(summary[n])}" for n in names], fontsize=8)
    ax.set_ylabel("admitted flow [veh/min]")
    ax.set_title("Composition of the admitted vehicular flow")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.grid(axis="y", alpha=0.3)
    return save_figure(fig, path)


def _mode(entry: Mapping[str, Any]) -> str:
    parts = []
    if entry.get("access_control"):
        parts.append("access")
    if entry.get("speed_control"):
        parts.append("speed")
    label = "+".join(parts) if parts else "none"
    if entry.get("reduced_demand"):
        label += "\n(demand = r)"
    return label


def _yerr(mean: float | None, ci: Sequence[float] | None) -> tuple[float, float]:
    if mean is None or ci is None:
        return (0.0, 0.0)
    return (max(0.0, mean - ci[0]), max(0.0, ci[1] - mean))


def plot_risk(summary: Mapping[str, Mapping[str, Any]], path: str | os.PathLike) -> Path:
    """Mean risk threshold exceedance (self, other) per scenario with 95 % CI over runs.

    Parameters
    ----------
    summary : mapping of str to mapping
        Scenario -> its summary entry (``risk_self``, ``risk_other`` in m/s * s, with their
        ``_ci95``).
    path : str or os.PathLike
        The PNG file.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    names = list(summary)
    fig = new_figure((1.3 * len(names) + 3.0, 4.2))
    ax = fig.add_subplot()
    x = np.arange(len(names))
    width = 0.38
    for k, (key, color) in enumerate((("risk_self", "#d62728"), ("risk_other", "#1f77b4"))):
        label = catalogue.legend_label(key)  # the unit is on the y axis
        means = [summary[n].get(key) for n in names]
        errs = np.array([_yerr(m, summary[n].get(f"{key}_ci95"))
                         for m, n in zip(means, names, strict=True)]).T
        vals = np.array([0.0 if m is None else m for m in means])
        ax.bar(x + (k - 0.5) * width, vals, width, yerr=errs, capsize=3, color=color,
               label=label)
    ax.set_xticks(x, [f"{n}\n{_mode(summary[n])}" for n in names], fontsize=8)
    ax.set_ylabel("mean exceedance per vehicle [m/s·s]")
    ax.set_title("Average risk threshold exceedance (error bars: 95 % CI over runs)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return save_figure(fig, path)


def plot_travel_times(times: Mapping[str, Mapping[str, np.ndarray]],
                      path: str | os.PathLike) -> Path:
    """Box plots of travel time on the restricted road, per class, per scenario.

    Boxes: quartiles, whiskers 1.5 IQR, white dot: mean.

    Parameters
    ----------
    times : mapping of str to mapping of str to numpy.ndarray
        ``times[scenario][class]``: the travel times (s) of vehicles that completed the road
        (``experiments.combined.travel_times_of``).
    path : str or os.PathLike
        The PNG file.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    names = list(times)
    classes: list[str] = []
    for n in names:
        for c in times[n]:
            if c not in classes:
                classes.append(c)
    fig = new_figure((1.5 * len(names) + 3.0, 4.2))
    ax = fig.add_subplot()
    n_c = max(1, len(classes))
    width = 0.8 / n_c
    for ci, cname in enumerate(classes):
        data, pos = [], []
        for i, n in enumerate(names):
            vals = np.asarray(times[n].get(cname, []), float)
            vals = vals[np.isfinite(vals)]
            if vals.size:
                data.append(vals)
                pos.append(i + (ci - (n_c - 1) / 2) * width)
        if not data:
            continue
        bp = ax.boxplot(data, positions=pos, widths=width * 0.85, patch_artist=True,
                        showmeans=True, showfliers=False,
                        meanprops={"marker": "o", "markerfacecolor": "white",
                                   "markeredgecolor": "k", "markersize": 4})
        color = _class_color(ci)
        for box in bp["boxes"]:
            box.set_facecolor(color)
            box.set_alpha(0.8)
        for med in bp["medians"]:
            med.set_color("k")
        ax.plot([], [], color=color, lw=6, label=f"class {cname}")
    ax.set_xticks(np.arange(len(names)), names)
    ax.set_xlim(-0.6, len(names) - 0.4)
    ax.set_xlabel("scenario")
    ax.set_ylabel("travel time on the restricted road [s]")
    ax.set_title("Travel times of vehicles that completed the restricted road")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return save_figure(fig, path)
