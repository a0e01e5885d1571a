"""The measures the package reports, one row each: label, unit, which way is better, per class.

Every table, figure, the report and ``evaluate`` read their words and units from here, so a
new measure is one row in [`MEASURES`][momentum_highway.catalogue.MEASURES] plus the code that computes it. The constants that
older modules published (``experiments.validate.METRICS``, ``experiments.combined.
SAFETY_MEASURES``, ``experiments.sweep.HEADLINE_METRICS``, ``rl.evaluate.FIGURE_PANELS``) are
views of this catalogue.

A measure's ``key`` is the name its numbers carry: a per-run scalar (``risk_self``), a
summary entry (``ego_collisions_per_100km``) or, for the surrogate safety measures, the stem
of the scalars ``ssm_<key>[_<class>]``. A per-class number is ``<key>_<class>`` with the
class in Roman numerals (``composition_II``); [`lookup`][momentum_highway.catalogue.lookup] resolves both forms.

Ground floor: imports only the standard library.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Literal

__all__ = [
    "DIRECTIONS",
    "FAMILIES",
    "HEADLINES",
    "MEASURES",
    "Measure",
    "axis_label",
    "entry_value",
    "family",
    "label_of",
    "legend_label",
    "lookup",
    "measure",
    "split_class",
]

Direction = Literal["lower", "higher", "neutral"]
DIRECTIONS: tuple[str, ...] = ("lower", "higher", "neutral")
"""Which way is better: ``lower`` (risks, collisions), ``higher`` (flow, min TTC), ``neutral``
(a share or count that is neither good nor bad in itself)."""
FAMILIES: tuple[str, ...] = ("gate", "traffic", "safety", "episode")
"""Where a measure comes from: the gate (every engine), traffic (an engine that moves vehicles),
the surrogate safety measures (``momentum_highway.safety``), an evaluated episode (``momentum-
highway evaluate``)."""


@dataclass(frozen=True)
class Measure:
    """One reported measure.

    Parameters
    ----------
    key : str
        The name its numbers carry (see the module's introduction).
    label : str
        The words figures and tables show.
    unit : str
        The unit the number is stored in (``""`` for a pure number).
    direction : {"lower", "higher", "neutral"}
        Which way is better ([`DIRECTIONS`][momentum_highway.catalogue.DIRECTIONS]).
    family : str
        Where it comes from ([`FAMILIES`][momentum_highway.catalogue.FAMILIES]).
    per_class : bool, default False
        The number also exists per momentum class (``<key>_<class>``).
    pooled : bool, default True
        A number over all classes exists under ``key`` itself (not so for the shares, which
        are only per class).
    scale : float, default 1.0
        Figures and tables show ``scale * value``.
    display_unit : str, optional
        The unit of the shown number; default ``unit``.
    symbol : str, default ""
        The paper's symbol, if it has one.
    note : str, default ""
        What the number covers, where the label alone would mislead.

    Raises
    ------
    ValueError
        For an unknown direction or family, or a measure that is neither pooled nor per class.
    """

    key: str
    label: str
    unit: str
    direction: Direction
    family: str
    per_class: bool = False
    pooled: bool = True
    scale: float = 1.0
    display_unit: str | None = None
    symbol: str = ""
    note: str = ""

    def __post_init__(self) -> None:
        if self.direction not in DIRECTIONS:
            raise ValueError(f"{self.key}: direction must be one of {DIRECTIONS}")
        if self.family not in FAMILIES:
            raise ValueError(f"{self.key}: family must be one of {FAMILIES}")
        if not self.pooled and not self.per_class:
            raise ValueError(f"{self.key}: a measure that is not pooled must be per class")

    @property
    def shown_unit(self) -> str:
        """The unit of the displayed number (``scale * value``)."""
        return self.unit if self.display_unit is None else self.display_unit

    @property
    def higher_is_worse(self) -> bool:
        """True when lower is better (``direction == "lower"``)."""
        return self.direction == "lower"


_VEH_H = "per vehicle-hour driven on the protected road"

MEASURES: Mapping[str, Measure] = MappingProxyType({m.key: m for m in (
    # The gate: every engine has these.
    Measure("admitted_flow_veh_per_min", "admitted flow", "veh/min", "higher", "gate"),
    Measure("admitted_share", "admitted share", "", "neutral", "gate", per_class=True,
            pooled=False, note="admitted / requested"),
    Measure("composition", "composition", "", "neutral", "gate", per_class=True,
            pooled=False, note="share of the admitted flow"),
    # Traffic on the protected road ("main"): only an engine that moves vehicles.
    Measure("travel_time_s", "travel time on main", "s", "lower", "traffic", per_class=True,
            note="vehicles that completed the protected road without crashing"),
    Measure("mean_speed_kmh", "space-mean speed on main", "km/h", "higher", "traffic"),
    Measure("lane_changes_per_vehicle", "lane changes per vehicle on main", "", "neutral",
            "traffic"),
    Measure("risk_self", "risk to self", "m/s·s", "lower", "traffic", per_class=True,
            symbol="R_i"),
    Measure("risk_other", "risk to others", "m/s·s", "lower", "traffic", per_class=True,
            symbol="R_j"),
    Measure("crashes", "collisions (vehicles)", "", "lower", "traffic"),
    # Surrogate safety measures, stems of the scalars ssm_<key>[_<class>].
    Measure("conflicts_per_veh_h", "TTC conflicts", "1/veh-h", "lower", "safety",
            per_class=True, note="TTC < 3 s, " + _VEH_H),
    Measure("drac_conflicts_per_veh_h", "DRAC conflicts", "1/veh-h", "lower", "safety",
            per_class=True, note="DRAC > 3 m/s², " + _VEH_H),
    Measure("tet_s_per_veh_h", "TET", "s/veh-h", "lower", "safety", per_class=True),
    Measure("tit_s2_per_veh_h", "TIT", "s²/veh-h", "lower", "safety", per_class=True),
    Measure("max_drac", "max DRAC per run", "m/s²", "lower", "safety", per_class=True),
    Measure("min_ttc_s", "min TTC per run", "s", "higher", "safety", per_class=True),
    Measure("inj_self_s_per_veh_h", "P(MAIS3+) self, frontal", "s/veh-h", "lower", "safety",
            per_class=True),
    Measure("inj_other_s_per_veh_h", "P(MAIS3+) other, rear", "s/veh-h", "lower", "safety",
            per_class=True),
    Measure("inj_received_s_per_veh_h", "P(MAIS3+) received, rear", "s/veh-h", "lower",
            "safety", per_class=True, note="by the leader's class"),
    Measure("conflicts_as_leader_per_veh_h", "TTC conflicts as leader", "1/veh-h", "lower",
            "safety", per_class=True, note="by the leader's class"),
    # An evaluated episode (summary entries of momentum-highway evaluate).
    Measure("ego_collisions_per_episode", "ego collisions", "per episode", "lower",
            "episode"),
    Measure("ego_collisions_per_100km", "ego collisions", "per 100 km", "lower", "episode"),
    Measure("other_collisions_per_episode", "collisions among the others", "per episode",
            "lower", "episode"),
    Measure("ego_injury_self_per_hour", "injury exposure, self", "s per h driven", "lower",
            "episode", display_unit="s/h"),
    Measure("ego_injury_other_per_hour", "injury exposure, others", "s per h driven", "lower",
            "episode", display_unit="s/h"),
    Measure("ego_ttc_conflicts_per_episode", "ego TTC conflicts", "per episode", "lower",
            "episode"),
    Measure("ego_tet_per_episode", "ego TET", "s per episode", "lower", "episode"),
    Measure("ego_min_ttc", "ego min TTC", "s", "higher", "episode",
            note="episodes where the ego closed on a leader"),
    Measure("behind_ttc_conflicts_per_episode", "TTC conflicts behind the ego", "per episode",
            "lower", "episode"),
    Measure("behind_min_ttc", "min TTC behind the ego", "s", "higher", "episode",
            note="conflict events, TTC < 3 s"),
    Measure("mean_speed", "mean speed", "m/s", "neutral", "episode", scale=3.6,
            display_unit="km/h"),
    Measure("distance_per_episode", "distance", "m", "neutral", "episode"),
    Measure("return_per_episode", "return", "per episode", "higher", "episode"),
    Measure("max_speed_above_vstar", "largest speed above v*", "m/s", "lower", "episode"),
    Measure("max_rise_above_vstar", "largest rise above v*", "m/s", "lower", "episode"),
    Measure("shield_interventions_per_episode", "shield interventions", "per episode",
            "neutral", "episode"),
)})
"""Every measure, in the order tables and figures list them within a family."""

HEADLINES: Mapping[str, tuple[str, ...]] = MappingProxyType({
    "combined": ("risk_self", "risk_other", "travel_time_s", "composition"),
    "access": ("admitted_share", "composition", "admitted_flow_veh_per_min", "risk_self",
               "risk_other", "travel_time_s"),
})
"""The headline measures of each gate study, as a sweep plots them (per-class ones expanded to
one panel per class)."""

_CLASS = re.compile(r"^(?P<stem>.+)_(?P<cls>[IVXLC]+)$")


def split_class(key: str) -> tuple[str, str | None]:
    """Split a key into the measure's key and its class.

    Parameters
    ----------
    key : str
        A measure's key, or ``<key>_<class>`` of a per-class measure.

    Returns
    -------
    tuple
        ``(stem, class)``: ``"composition_II"`` -> ``("composition", "II")``; any key that is
        not a per-class measure's with a class suffix -> ``(key, None)``.

    Examples
    --------
    >>> split_class("composition_II"), split_class("crashes")
    (('composition', 'II'), ('crashes', None))
    """
    m = _CLASS.match(key)
    if m and m["stem"] in MEASURES and MEASURES[m["stem"]].per_class:
        return m["stem"], m["cls"]
    return key, None


def lookup(key: str) -> tuple[Measure, str | None]:
    """The measure of ``key`` and its class (None: all classes).

    Parameters
    ----------
    key : str
        A measure's key, or ``<key>_<class>`` of a per-class measure.

    Returns
    -------
    tuple
        ``(Measure, class or None)``.

    Raises
    ------
    KeyError
        When no row of [`MEASURES`][momentum_highway.catalogue.MEASURES] has the key (or a class was given to a measure that
        has none, or none to one that exists only per class).
    """
    stem, cls = split_class(key)
    row = MEASURES.get(stem)
    if row is None or (cls is None and not row.pooled):
        raise KeyError(f"{key!r} is not a measure of momentum_highway.catalogue")
    return row, cls


def measure(key: str) -> Measure:
    """The row of ``key`` (a class suffix is allowed).

    See [`lookup`][momentum_highway.catalogue.lookup].

    Parameters
    ----------
    key : str
        A measure's key, or ``<key>_<class>`` of a per-class measure.

    Returns
    -------
    Measure

    Raises
    ------
    KeyError
        As [`lookup`][momentum_highway.catalogue.lookup].
    """
    return lookup(key)[0]


def label_of(key: str) -> str:
    """The words of ``key``, with its class: ``"composition, class II"``.

    Parameters
    ----------
    key : str
        A measure's key, or ``<key>_<class>`` of a per-class measure.

    Returns
    -------
    str

    Raises
    ------
    KeyError
        As [`lookup`][momentum_highway.catalogue.lookup].
    """
    row, cls = lookup(key)
    return row.label + (f", class {cls}" if cls else "")


def axis_label(key: str, symbol: bool = True) -> str:
    """What a figure's axis or a table's column says: ``"risk to self R_i [m/s·s]"``.

    The unit is the displayed one (``display_unit``: the value times ``scale``); a pure
    number has no brackets.

    Parameters
    ----------
    key : str
        A measure's key, or ``<key>_<class>`` of a per-class measure.
    symbol : bool, default True
        Add the paper's symbol, where the measure has one.

    Returns
    -------
    str

    Raises
    ------
    KeyError
        As [`lookup`][momentum_highway.catalogue.lookup].

    Examples
    --------
    >>> axis_label("risk_self_II")
    'risk to self, class II R_i [m/s·s]'
    """
    row, _ = lookup(key)
    text = legend_label(key) if symbol else label_of(key)
    return text + (f" [{row.shown_unit}]" if row.shown_unit else "")


def legend_label(key: str) -> str:
    """A legend's entry, where the axis carries the unit: ``"risk to self R_i"``.

    Parameters
    ----------
    key : str
        A measure's key, or ``<key>_<class>`` of a per-class measure.

    Returns
    -------
    str

    Raises
    ------
    KeyError
        As [`lookup`][momentum_highway.catalogue.lookup].
    """
    row, _ = lookup(key)
    return label_of(key) + (f" {row.symbol}" if row.symbol else "")


def family(name: str) -> tuple[Measure, ...]:
    """The rows of one family, in catalogue order.

    Parameters
    ----------
    name : str
        One of [`FAMILIES`][momentum_highway.catalogue.FAMILIES].

    Returns
    -------
    tuple of Measure

    Raises
    ------
    ValueError
        For an unknown family.
    """
    if name not in FAMILIES:
        raise ValueError(f"family must be one of {FAMILIES} (got {name!r})")
    return tuple(m for m in MEASURES.values() if m.family == name)


def entry_value(entry: Mapping[str, Any], key: str) -> float | None:
    """The number of ``key`` in a summary entry (None where it has none).

    A measure kept only per class (the shares) is stored as ``{class: value}`` under its key,
    so ``"composition_II"`` reads ``entry["composition"]["II"]``; any other key is
    ``entry[key]``.

    Parameters
    ----------
    entry : mapping of str to object
        A summary entry (one scenario's numbers).
    key : str
        A measure's key, or ``<key>_<class>`` of a per-class measure.

    Returns
    -------
    float or None
        The number; None where the entry has none.

    Examples
    --------
    >>> entry_value({"composition": {"II": 0.25}, "crashes": 3}, "composition_II")
    0.25
    """
    stem, cls = split_class(key)
    row = MEASURES.get(stem)
    if cls is not None and row is not None and not row.pooled:
        value = (entry.get(stem) or {}).get(cls)
    else:
        value = entry.get(key)
    return None if value is None else float(value)
