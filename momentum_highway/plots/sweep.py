"""A parameter sweep's figure: each headline metric over the grid.

One parameter: a panel per metric, the metric against the values, a line per scenario (with
the 95 % interval over runs where the study gives one). Two: a heatmap per metric (columns)
and scenario (rows). More: the same heatmaps over the first two parameters, one row per
scenario and combination of the others (small multiples). A metric's colour scale is shared
by all its panels, so colours compare across scenarios and combinations.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway import catalogue
from momentum_highway.plots.figure import new_figure, save_figure

__all__ = ["plot_sweep"]

# A grid figure has many panels; this keeps it sharp and its file and drawing time small.
_DPI = 110


def _label(metric: str) -> str:
    """The catalogue's axis label; a key it does not know is shown as it is."""
    try:
        return catalogue.axis_label(metric)
    except KeyError:
        return metric


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _lookup(doc: Mapping[str, Any]) -> dict[tuple, Mapping[str, Any]]:
    keys = list(doc["params"])
    return {tuple(p["params"][k] for k in keys): p for p in doc["points"]}


def _value(point: Mapping[str, Any] | None, scenario: str, metric: str) -> float:
    if point is None or scenario not in point["scenarios"]:
        return np.nan
    v = catalogue.entry_value(point["scenarios"][scenario], metric)
    return np.nan if v is None else v


def _ci(point: Mapping[str, Any] | None, scenario: str, metric: str) -> tuple[float, float]:
    entry = (point or {}).get("scenarios", {}).get(scenario, {})
    ci = entry.get(f"{metric}_ci95")
    return (np.nan, np.nan) if not ci else (float(ci[0]), float(ci[1]))


def _lines(doc: Mapping[str, Any], metrics: Sequence[str], path: Path) -> Path:
    key = next(iter(doc["params"]))
    values = doc["params"][key]
    xs = np.array(values, float) if _numeric(values) else np.arange(len(values), dtype=float)
    lookup = _lookup(doc)
    ncols = min(3, len(metrics))
    nrows = -(-len(metrics) // ncols)
    fig = new_figure((4.2 * ncols, 3.2 * nrows + 0.6))
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax, metric in zip(axes.flat, metrics, strict=False):
        for scenario in doc["scenarios"]:
            pts = [lookup.get((v,)) for v in values]
            ys = np.array([_value(p, scenario, metric) for p in pts])
            ax.plot(xs, ys, "o-", lw=1.5, ms=4, label=scenario)
            band = np.array([_ci(p, scenario, metric) for p in pts])
            if np.isfinite(band).any():
                ax.fill_between(xs, band[:, 0], band[:, 1], alpha=0.15, lw=0)
        ax.set_ylabel(_label(metric))
        ax.set_xlabel(key)
        if not _numeric(values):
            ax.set_xticks(xs, [_fmt(v) for v in values])
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(metrics):]:
        ax.set_visible(False)
    axes.flat[0].legend(title="scenario", fontsize=8)
    fig.suptitle(f"{doc['study']} sweep ({doc['engine']} engine, {doc['runs_per_point']} "
                 f"run(s) per point)")
    return save_figure(fig, path, dpi=_DPI)


def _heatmaps(doc: Mapping[str, Any], metrics: Sequence[str], path: Path) -> Path:
    keys = list(doc["params"])
    kx, ky, rest = keys[0], keys[1], keys[2:]
    vx, vy = doc["params"][kx], doc["params"][ky]
    lookup = _lookup(doc)
    combos = list(itertools.product(*(doc["params"][k] for k in rest)))
    rows = [(s, c) for s in doc["scenarios"] for c in combos]

    def grid(scenario: str, combo: tuple, metric: str) -> np.ndarray:
        return np.array([[_value(lookup.get((x, y, *combo)), scenario, metric) for x in vx]
                         for y in vy])

    grids = {(r, m): grid(*r, m) for r in rows for m in metrics}
    # One row of panels only (one scenario, two parameters): wrapped three to a row, so the
    # figure reads on a page instead of being one long strip.
    wrap = len(rows) == 1 and len(metrics) > 3
    ncols = 3 if wrap else len(metrics)
    nrows = -(-len(metrics) // 3) if wrap else len(rows)
    # Panels grow with the number of values so every cell keeps room for its number.
    width = max(3.0, 0.9 * len(vx) + 1.8) * ncols
    height = max(2.4, 0.45 * len(vy) + 1.6) * nrows + 0.6
    fig = new_figure((width, height))
    panels = fig.subplots(nrows, ncols, squeeze=False)
    if wrap:
        for ax in list(panels.flat)[len(metrics):]:
            ax.set_visible(False)
        axes = panels.reshape(-1)[:len(metrics)].reshape(1, -1)
    else:
        axes = panels
    for c, metric in enumerate(metrics):
        finite = np.concatenate([g[np.isfinite(g)] for (r, m), g in grids.items()
                                 if m == metric] or [np.empty(0)])
        vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0, 1)
        if vmin == vmax:
            vmin, vmax = vmin - 0.5, vmax + 0.5
        for r, row in enumerate(rows):
            ax = axes[r, c]
            g = grids[(row, metric)]
            im = ax.imshow(np.ma.masked_invalid(g), origin="lower", aspect="auto",
                           cmap="viridis", vmin=vmin, vmax=vmax)
            for (iy, ix), v in np.ndenumerate(g):
                text = "n/a" if not np.isfinite(v) else f"{v:.3g}"
                shade = (v - vmin) / (vmax - vmin) if np.isfinite(v) else 1.0  # on white
                ax.text(ix, iy, text, ha="center", va="center", fontsize=7,
                        color="black" if shade > 0.6 else "white")
            ax.set_xticks(range(len(vx)), [_fmt(v) for v in vx], fontsize=7)
            ax.set_yticks(range(len(vy)), [_fmt(v) for v in vy], fontsize=7)
            ax.set_xlabel(kx, fontsize=8)
            ax.set_ylabel(ky, fontsize=8)
            scenario, combo = row
            where = ", ".join(f"{k}={_fmt(v)}" for k, v in zip(rest, combo, strict=True))
            ax.set_title(f"{scenario}{': ' + where if where else ''}\n{_label(metric)}",
                         fontsize=8)
        # One colour bar per metric: its scale is shared down the column anyway.
        fig.colorbar(im, ax=list(axes[:, c]), shrink=0.8)
    fig.suptitle(f"{doc['study']} sweep ({doc['engine']} engine, {doc['runs_per_point']} "
                 f"run(s) per point)")
    return save_figure(fig, path, dpi=_DPI)


def plot_sweep(doc: Mapping[str, Any], path: str | os.PathLike,
               metrics: Sequence[str] | None = None) -> Path:
    """Draw the sweep summary ``doc`` (as written by ``run_sweep``) to ``path`` (PNG).

    Lines for one parameter, heatmaps for two, small multiples of heatmaps for more.

    Parameters
    ----------
    doc : mapping
        The sweep summary (``params``, ``points``, ``metrics``, ...).
    path : str or os.PathLike
        The PNG file.
    metrics : sequence of str, optional
        The metrics drawn, one panel each; default ``doc["metrics"]``, those with a number
        somewhere in the grid. With none (every run failed) the figure says so instead of
        drawing empty panels.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    metrics = list(doc.get("metrics", []) if metrics is None else metrics)
    if not metrics or not doc.get("points"):
        fig = new_figure((6.0, 2.0))
        fig.text(0.5, 0.5, "no headline metric has a value at any grid point",
                 ha="center", va="center")
        return save_figure(fig, path, dpi=_DPI)
    if len(doc["params"]) == 1:
        return _lines(doc, metrics, path)
    return _heatmaps(doc, metrics, path)
