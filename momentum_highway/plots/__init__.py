"""Figures of every study, drawn headless with matplotlib's Agg canvas (never pyplot).

``figure`` holds the canvas, saving and colours; ``overtake``, ``injury`` and ``studies`` the
figures of the overtake scenes, the injury curves and the access/combined studies.
"""

from momentum_highway.plots.figure import (
    CLASS_COLORS,
    KIND_COLORS,
    new_figure,
    save_figure,
    save_rgb_png,
)
from momentum_highway.plots.injury import plot_injury_curves
from momentum_highway.plots.overtake import LEADER_TITLES, plot_overtake, plot_overtake_grid
from momentum_highway.plots.results import (
    VERDICT_COLORS,
    compact_png,
    plot_claims_grid,
    plot_engine_risk,
)
from momentum_highway.plots.robustness import plot_robustness
from momentum_highway.plots.studies import (
    moving_average,
    plot_access_share,
    plot_arrival_rates,
    plot_class_mix,
    plot_control_error,
    plot_probability_functions,
    plot_risk,
    plot_travel_times,
)

__all__ = [
    "CLASS_COLORS",
    "KIND_COLORS",
    "LEADER_TITLES",
    "VERDICT_COLORS",
    "compact_png",
    "moving_average",
    "new_figure",
    "plot_access_share",
    "plot_arrival_rates",
    "plot_claims_grid",
    "plot_class_mix",
    "plot_control_error",
    "plot_engine_risk",
    "plot_injury_curves",
    "plot_overtake",
    "plot_overtake_grid",
    "plot_probability_functions",
    "plot_robustness",
    "plot_risk",
    "plot_travel_times",
    "save_figure",
    "save_rgb_png",
]
