"""The metric catalogue: complete rows, and every former table is a view of it."""

from __future__ import annotations

import dataclasses

import pytest

from momentum_highway import catalogue
from momentum_highway.catalogue import MEASURES, Measure, axis_label, label_of, lookup


def test_every_row_is_complete():
    assert MEASURES
    for key, row in MEASURES.items():
        assert row.key == key
        assert row.label.strip(), key
        assert isinstance(row.unit, str), key  # '' is a pure number
        assert row.direction in catalogue.DIRECTIONS, key
        assert row.family in catalogue.FAMILIES, key
        assert row.scale > 0, key
    with pytest.raises(dataclasses.FrozenInstanceError):
        MEASURES["risk_self"].label = "x"
    with pytest.raises(TypeError):
        MEASURES["x"] = MEASURES["risk_self"]  # a read-only mapping
    with pytest.raises(ValueError, match="direction"):
        Measure("x", "x", "", "sideways", "gate")


def test_lookup_of_per_class_keys():
    assert lookup("composition_II") == (MEASURES["composition"], "II")
    assert lookup("risk_self_III") == (MEASURES["risk_self"], "III")
    assert lookup("risk_self") == (MEASURES["risk_self"], None)
    assert label_of("admitted_share_I") == "admitted share, class I"
    assert axis_label("risk_self") == "risk to self R_i [m/s·s]"
    assert axis_label("mean_speed") == "mean speed [km/h]"  # shown in km/h, stored in m/s
    assert MEASURES["mean_speed"].scale == 3.6
    for bad in ("composition", "crashes_II", "no_such_measure"):
        with pytest.raises(KeyError):
            lookup(bad)


def test_the_former_tables_are_views_of_the_catalogue():
    from momentum_highway.experiments.combined import SAFETY_MEASURES
    from momentum_highway.experiments.sweep import HEADLINE_METRICS
    from momentum_highway.experiments.validate import _TRAFFIC, METRICS
    from momentum_highway.plots.safety import SAFETY_PANELS
    from momentum_highway.rl.evaluate import FIGURE_PANELS

    # validate: (key, label, unit) rows, gate numbers then traffic numbers.
    assert _TRAFFIC[0] == ("travel_time_s", "travel time on main", "s")
    for rows in METRICS.values():
        for key, label, unit in rows:
            assert label == label_of(key) and unit == lookup(key)[0].unit
        assert [k for k, _, _ in rows][:2] == ["admitted_flow_veh_per_min", "admitted_share_I"]
    # combined: every safety row, with its unit and whether higher is worse.
    assert list(SAFETY_MEASURES) == [m.key for m in catalogue.family("safety")]
    assert SAFETY_MEASURES["min_ttc_s"] == ("s", False)
    assert SAFETY_MEASURES["tit_s2_per_veh_h"] == ("s²/veh-h", True)
    # sweep: the headline keys (per-class ones as stems) all resolve.
    assert HEADLINE_METRICS["combined"] == ("risk_self", "risk_other", "travel_time_s",
                                            "composition")
    for keys in HEADLINE_METRICS.values():
        for key in keys:
            assert key in MEASURES
    # evaluate's figure: label and scale from the row.
    assert dict((k, s) for k, _, s in FIGURE_PANELS)["mean_speed"] == 3.6
    for key, label, _ in FIGURE_PANELS:
        assert label == axis_label(key)
    for key, label in SAFETY_PANELS:
        assert label == axis_label(key)


def test_every_evaluation_entry_is_a_row():
    import numpy as np

    from momentum_highway.rl.evaluate import summarise_episodes

    run = {"seed": 0, "scalars": {"distance_m": 500.0, "time_s": 30.0, "ego_crashed": 0,
                                  "mean_speed_mps": 16.0, "return": 1.0}}
    summary = summarise_episodes([run, {**run, "seed": 1}])
    measures = {k: v for k, v in summary.items() if isinstance(v, dict)}
    assert measures and set(measures) <= set(MEASURES)
    assert summary["mean_speed"]["unit"] == "m/s" and summary["mean_speed"]["value"] == 16.0
    assert summary["ego_min_ttc"]["unit"] == "s (episodes where the ego closed on a leader)"
    assert np.isfinite(summary["ego_collisions_per_100km"]["ci95"][1])


def test_sweep_values_read_the_same_through_the_catalogue():
    from momentum_highway.experiments.sweep import metric_value

    entry = {"risk_self": 0.5, "composition": {"I": 0.25, "II": None}, "travel_time_s": None}
    for key in ("risk_self", "composition_I", "composition_II", "travel_time_s", "risk_other"):
        assert catalogue.entry_value(entry, key) == metric_value(entry, key)
    assert catalogue.entry_value(entry, "composition_I") == 0.25


def test_safety_scalars_have_a_row_each():
    # Every per-vehicle-hour safety total the studies compute is a catalogue row.
    from momentum_highway.experiments.summaries import _SSM_RATES

    for stem in _SSM_RATES.values():
        assert MEASURES[stem].family == "safety"
