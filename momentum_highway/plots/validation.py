"""The ``validate-engines`` figure: every engine's means with 95 % intervals, side by side."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway.plots.figure import new_figure, save_figure
from momentum_highway.report.validation import MATRIX_METRICS, actuation_groups

__all__ = ["plot_validation"]


def plot_validation(study: str, engines: Sequence[str], table: Mapping[str, Any],
                    path: Path, engine_of: Mapping[str, str] | None = None) -> Path:
    """The validation figure: per headline metric (rows) and speed actuation (columns; one
    row of panels without actuations), each engine's mean and 95 % CI per scenario.

    Parameters
    ----------
    study : str
        ``access`` (admitted shares and travel time) or ``combined`` (the matrix metrics).
    engines : sequence of str
        The variant labels (engine names, or ``engine:actuation``).
    table : mapping
        The validation table (``validate.validation_table``): scenario -> metric -> row with
        its ``label``, ``unit`` and per-variant ``engines`` cells (``mean``, ``ci95``).
    path : path
        The PNG to write.
    engine_of : mapping, optional
        Label -> engine (default: the label itself).

    Returns
    -------
    Path
        ``path``.
    """
    engine_of = dict(engine_of or {e: e for e in engines})
    keys = (["admitted_share_I", "admitted_share_II", "admitted_share_III", "travel_time_s"]
            if study == "access" else list(MATRIX_METRICS))
    groups = actuation_groups(engines, engine_of)
    scenarios = list(table)
    matrix = "" not in groups
    shape = (len(keys), len(groups)) if matrix else (1, len(keys))
    fig = new_figure(figsize=(3.6 * shape[1], 3.0 * shape[0] + 0.4))
    axes = np.atleast_2d(fig.subplots(*shape, squeeze=False))
    engine_names = list(dict.fromkeys(engine_of[e] for e in engines))
    for col, (actuation, labels) in enumerate(groups.items()):
        width = 0.8 / len(labels)
        for row, key in enumerate(keys):
            ax = axes[row, col] if matrix else axes[0, row]
            row0 = table[scenarios[0]][key]
            for label in labels:
                j = engine_names.index(engine_of[label])
                xs, ys, lo, hi = [], [], [], []
                for i, name in enumerate(scenarios):
                    cell = table[name][key]["engines"][label]
                    if cell["mean"] is None:
                        continue
                    xs.append(i - 0.4 + width * (labels.index(label) + 0.5))
                    ys.append(cell["mean"])
                    ci = cell["ci95"] or [cell["mean"], cell["mean"]]
                    lo.append(cell["mean"] - ci[0])
                    hi.append(ci[1] - cell["mean"])
                ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o", capsize=3, color=f"C{j}",
                            label=engine_of[label])
            ax.set_xticks(range(len(scenarios)), scenarios)
            title = row0["label"] + (f" ({row0['unit']})" if row0["unit"] else "")
            ax.set_title(title + (f"\n{actuation}" if matrix and row == 0 else ""), fontsize=9)
            if key.startswith("risk") and matrix:
                ax.set_yscale("symlog", linthresh=0.01)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"{study} study: " + ("engine x speed actuation" if matrix else
                                       "engines side by side")
                 + " (mean, 95 % CI, paired seeds)")
    return save_figure(fig, path)
