"""Figures of the results pages: risk per scenario and engine, and the claims matrix as a grid.

Both take the values of a ``validate-engines`` table (``engines/validation.json`` of a
``reproduce`` folder, or the ``validation.json`` that ``validate-engines`` writes), never the
experiment modules: they are drawn by ``scripts/render_results.py`` for the docs.
``compact_png`` copies a study's own figure to the docs, re-encoded to stay small.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway.plots.figure import new_figure, save_figure

__all__ = ["VERDICT_COLORS", "compact_png", "plot_claims_grid", "plot_engine_risk"]

#: Cell colour per verdict of the claims matrix (``validate-engines``); anything else is grey.
VERDICT_COLORS: Mapping[str, str] = {
    "holds": "#4caf50",
    "tie": "#ffd54f",
    "tie (reversed)": "#ffb74d",
    "fails": "#e57373",
}
_NO_VERDICT = "#d0d0d0"
_MARKERS = {"target": "o", "cap": "s", "hold": "^", "": "o"}
_RISK_LABELS = {"risk_self": "risk to self", "risk_other": "risk to others"}


def _engine_and_actuation(label: str, engine_of: Mapping[str, str]) -> tuple[str, str]:
    engine = engine_of.get(label, label.split(":")[0])
    actuation = label.split(":", 1)[1] if ":" in label else ""
    return engine, actuation


def plot_engine_risk(table: Mapping[str, Mapping[str, Any]], engines: Sequence[str],
                     path: str | os.PathLike, *, engine_of: Mapping[str, str] | None = None,
                     keys: Sequence[str] = ("risk_self", "risk_other"),
                     title: str = "") -> Path:
    """Risk per scenario and engine variant, mean with its 95 % interval, one panel per risk.

    Parameters
    ----------
    table : mapping
        Scenario -> metric -> row with ``label``, ``unit`` and ``engines`` (variant label ->
        ``{"mean": float | None, "ci95": [lo, hi] | None}``), as ``validation.json`` holds it
        under ``scenarios``.
    engines : sequence of str
        The variant labels to draw (``engine`` or ``engine:actuation``), in legend order.
    path : path-like
        The PNG to write.
    engine_of : mapping, optional
        Variant label -> engine name (colour per engine, marker per actuation).
    keys : sequence of str
        The metrics, one panel each (default: risk to self and to others, m/s·s per vehicle;
        drawn on a symlog axis from 0, intervals cut at 0).
    title : str
        Figure title.

    Returns
    -------
    Path
        ``path``.
    """
    engine_of = dict(engine_of or {})
    scenarios = list(table)
    names = list(dict.fromkeys(_engine_and_actuation(e, engine_of)[0] for e in engines))
    fig = new_figure((5.0 * len(keys) + 1.6, 3.6))
    axes = fig.subplots(1, len(keys), squeeze=False)[0]
    width = 0.8 / max(1, len(engines))
    for ax, key in zip(axes, keys, strict=True):
        unit = table[scenarios[0]][key].get("unit") or ""
        for k, label in enumerate(engines):
            engine, actuation = _engine_and_actuation(label, engine_of)
            xs, ys, lo, hi = [], [], [], []
            for i, name in enumerate(scenarios):
                cell = table[name][key]["engines"].get(label)
                if not cell or cell.get("mean") is None:
                    continue
                mean = float(cell["mean"])
                ci = cell.get("ci95") or [mean, mean]
                xs.append(i - 0.4 + width * (k + 0.5))
                ys.append(mean)
                # A risk is never negative: the t interval of a few runs is cut at 0.
                lo.append(max(0.0, mean - max(0.0, float(ci[0]))))
                hi.append(max(0.0, float(ci[1]) - mean))
            ax.errorbar(xs, ys, yerr=[lo, hi], fmt=_MARKERS.get(actuation, "o"), ms=4,
                        capsize=2, lw=1, color=f"C{names.index(engine)}", label=label)
        ax.set_yscale("symlog", linthresh=0.01)
        ax.set_ylim(bottom=0.0)
        ax.set_xticks(range(len(scenarios)), scenarios)
        ax.set_xlabel("scenario")
        ax.set_ylabel(f"{_RISK_LABELS.get(key, key)}" + (f" [{unit}]" if unit else ""))
        ax.grid(alpha=0.3, which="both", axis="y")
        for i in range(1, len(scenarios)):
            ax.axvline(i - 0.5, color="0.85", lw=0.8)
    axes[-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                    title="engine:actuation", title_fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, path, dpi=100)


def plot_claims_grid(claims: Mapping[str, Mapping[str, Mapping[str, str]]],
                     engines: Sequence[str], path: str | os.PathLike, *,
                     travel_time_claims: Mapping[str, Mapping[str, Mapping[str, Any]]]
                     | None = None, title: str = "") -> Path:
    """The claims matrix as a coloured grid: a row per claim, a column per engine variant.

    Parameters
    ----------
    claims : mapping
        Variant -> risk key (``risk_self``, ``risk_other``) -> claim text -> verdict
        (``holds``, ``tie``, ``tie (reversed)``, ``fails``), as ``validation.json`` holds it
        under ``claims``.
    engines : sequence of str
        The variant labels (columns), in order; a variant without verdicts is left out.
    path : path-like
        The PNG to write.
    travel_time_claims : mapping, optional
        Variant -> comparison (``"B vs A"``) -> ``{"change": float, "verdict": str}``: rows
        "travel time ...: no growth", the relative change printed in the cell.
    title : str
        Figure title.

    Returns
    -------
    Path
        ``path``.
    """
    columns = [e for e in engines if e in claims]
    rows: list[tuple[str, str, str]] = []  # (row label, source, key)
    for risk in ("risk_self", "risk_other"):
        texts = list(dict.fromkeys(t for e in columns for t in claims[e].get(risk, {})))
        rows += [(f"{t} [{_RISK_LABELS[risk]}]", risk, t) for t in texts]
    tt = travel_time_claims or {}
    for comp in dict.fromkeys(c for e in columns for c in tt.get(e, {})):
        rows.append((f"travel time {comp}: no growth", "tt", comp))
    colors = np.zeros((len(rows), len(columns), 3))
    fig = new_figure((1.0 * len(columns) + 5.4, 0.32 * len(rows) + 1.6))
    ax = fig.subplots()
    from matplotlib.colors import to_rgb

    for i, (_, source, key) in enumerate(rows):
        for j, e in enumerate(columns):
            if source == "tt":
                cell = tt.get(e, {}).get(key) or {}
                verdict = cell.get("verdict", "")
                change = cell.get("change")
                text = verdict + ("" if change is None else f" {change:+.0%}")
            else:
                verdict = claims[e].get(source, {}).get(key, "")
                text = verdict.replace("tie (reversed)", "tie (rev.)")
            colors[i, j] = to_rgb(VERDICT_COLORS.get(verdict, _NO_VERDICT))
            ax.text(j, i, text or "–", ha="center", va="center", fontsize=6.5)
    ax.imshow(colors, aspect="auto", interpolation="nearest")
    ax.set_xticks(range(len(columns)), columns, rotation=30, ha="right", fontsize=7)
    ax.set_yticks(range(len(rows)), [r[0] for r in rows], fontsize=7)
    ax.set_xticks(np.arange(-0.5, len(columns)), minor=True)
    ax.set_yticks(np.arange(-0.5, len(rows)), minor=True)
    ax.grid(which="minor", color="white", lw=1.5)
    ax.tick_params(which="minor", length=0)
    ax.xaxis.tick_top()
    if title:
        ax.set_title(title, fontsize=9)
    return save_figure(fig, path, dpi=100)


def compact_png(src: str | os.PathLike, dst: str | os.PathLike,
                max_bytes: int = 150_000) -> Path:
    """Copy the PNG ``src`` to ``dst``, small enough for the docs.

    A file larger than ``max_bytes`` is re-encoded with a 256-colour palette and, if that is
    not enough, scaled down in steps of 0.85 until it fits (never below 0.3 of its size).

    Parameters
    ----------
    src, dst : path-like
        The PNG to copy and where to write it (its folder is created).
    max_bytes : int
        The largest file kept as it is, in bytes.

    Returns
    -------
    Path
        ``dst``.
    """
    src, dst = Path(src), Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst)
    if dst.stat().st_size <= max_bytes:
        return dst
    from PIL import Image

    with Image.open(src) as im:
        image = im.convert("RGB")
    scale = 1.0
    while True:
        size = (max(1, round(image.width * scale)), max(1, round(image.height * scale)))
        frame = image if scale == 1.0 else image.resize(size, Image.LANCZOS)
        frame.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(
            dst, format="PNG", optimize=True)
        if dst.stat().st_size <= max_bytes or scale < 0.3:
            return dst
        scale *= 0.85
