"""Scenario presets: one place for every number of the paper's case studies.

Presets are frozen dataclasses; change one with ``dataclasses.replace`` (or ``.with_``).
Speeds are in m/s, converted from the paper's km/h here and nowhere else.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from momentum_highway._validation import (
    as_positive,
    as_scalar,
    check_bool,
    check_choice,
    check_in_range,
    check_positive_int,
)
from momentum_highway.actuation import DEFAULT_SPEED_ACTUATION, check_speed_actuation
from momentum_highway.units import kmh, to_kmh
from momentum_highway.vehicles import ACCESS_FLEET, COMBINED_FLEET, Fleet

# Paper Sec. III-A: 1 % MAIS3+ on the frontal (self) and rear-end (other) curves, as the paper
# states them. The frontal curve of DESIGN.md actually gives ~23.7 km/h; see injury.py.
DV_SELF_MAX_PAPER = kmh(23.19)
"""Largest speed change to self, m/s: 23.19 km/h, 1 % MAIS3+ on the frontal curve as the paper
states it (paper Sec. III-A; the frontal curve itself gives about 23.7 km/h, see
[`injury`][momentum_highway.injury]).
"""
DV_OTHER_MAX_PAPER = kmh(30.86)
"""Largest speed change to the other vehicle, m/s: 30.86 km/h, 1 % MAIS3+ on the rear-end curve
(paper Sec. III-A).
"""


class _With:
    def with_(self, **changes):
        return replace(self, **changes)


def check_logistic(delta_l: float, delta_u: float, lam: float, pi0: float
                   ) -> tuple[float, float, float, float]:
    """The four numbers of a logistic admission function, checked.

    ``p = delta_l + delta_u / (1 + exp(-lam (pi - pi0)))`` must stay a probability.

    Parameters
    ----------
    delta_l : float
        The lowest admission probability, in [0, 1].
    delta_u : float
        The range above it, in [0, 1], with ``delta_l + delta_u <= 1``.
    lam : float
        The slope (> 0).
    pi0 : float
        The midpoint, in units of the controller's output pi (finite).

    Returns
    -------
    tuple of float
        ``(delta_l, delta_u, lam, pi0)`` as floats.

    Raises
    ------
    ValueError
        For a value out of range (the message names it).
    """
    delta_l = check_in_range("delta_l", delta_l, 0.0, 1.0)
    delta_u = check_in_range("delta_u", delta_u, 0.0, 1.0)
    if delta_l + delta_u > 1.0 + 1e-12:
        raise ValueError(
            f"delta_l + delta_u must be <= 1: the probability range [delta_l, delta_l + "
            f"delta_u] must lie in [0, 1] (got delta_l={delta_l}, delta_u={delta_u},"
            f" delta_l + delta_u={delta_l + delta_u})"
        )
    return delta_l, delta_u, as_scalar("lam", lam, as_positive), as_scalar("pi0", pi0)


@dataclass(frozen=True)
class LogisticParams(_With):
    """One class's logistic admission function, p = delta_l + delta_u / (1 + exp(-lam (pi - pi0))).

    Parameters
    ----------
    delta_l : float
        The lowest admission probability, in [0, 1].
    delta_u : float
        The range above it, in [0, 1], with ``delta_l + delta_u <= 1``.
    lam : float
        The slope (> 0).
    pi0 : float
        The midpoint, in units of the controller's output pi (finite).

    Raises
    ------
    ValueError
        For a value out of range ([`check_logistic`][momentum_highway.scenarios.check_logistic]).
    """

    delta_l: float
    delta_u: float
    lam: float
    pi0: float

    def __post_init__(self) -> None:
        check_logistic(self.delta_l, self.delta_u, self.lam, self.pi0)


@dataclass(frozen=True)
class AccessControlConfig(_With):
    """Settings of the access controller (paper Sec. II): the reference, the lag controller, the filter, the classes and their logistic admission functions.

    Parameters
    ----------
    reference_veh_per_min : float
        The reference admitted flow r, vehicles per minute (> 0).
    alpha, beta, kappa : float
        The lag controller ``C(z) = kappa (z - alpha) / (z - beta)``; ``|beta| < 1``.
    filter_window : int
        Length of the moving-average filter, ticks (>= 1).
    class_boundaries : tuple of float
        Increasing momentum boundaries between the classes, kg m/s.
    logistics : tuple of LogisticParams
        One admission function per class (``len(class_boundaries) + 1`` of them).
    period : float
        The control period, s (> 0).

    Raises
    ------
    ValueError
        For a value out of range, or a number of logistics that does not match the classes.
    """
    reference_veh_per_min: float
    alpha: float = 0.9
    beta: float = 0.99
    kappa: float = 1.0
    filter_window: int = 20
    class_boundaries: tuple[float, ...] = (1e4, 3.3e5)
    logistics: tuple[LogisticParams, ...] = (
        LogisticParams(0.05, 0.9, 1.0, -3.0),
        LogisticParams(0.05, 0.9, 1.0, 0.0),
        LogisticParams(0.05, 0.9, 1.0, 3.0),
    )
    period: float = 1.0

    def __post_init__(self) -> None:
        as_scalar("reference_veh_per_min", self.reference_veh_per_min, as_positive)
        as_scalar("alpha", self.alpha)
        as_scalar("kappa", self.kappa)
        # The lag controller's pole: |beta| < 1, or the ergodicity result does not hold.
        check_in_range("beta", self.beta, -1.0, 1.0, low_open=True, high_open=True)
        check_positive_int("filter_window", self.filter_window)
        as_scalar("period", self.period, as_positive)
        if len(self.logistics) != len(self.class_boundaries) + 1:
            raise ValueError(
                f"logistics must have one entry per class ({len(self.class_boundaries) + 1}), "
                f"got {len(self.logistics)}"
            )


@dataclass(frozen=True)
class SpeedControlConfig(_With):
    """Settings of the momentum speed controller (paper Sec. III).

    Parameters
    ----------
    dv_self_max : float
        Largest speed change a vehicle may risk for itself, m/s.
    dv_other_max : float
        Largest speed change it may inflict on the vehicle ahead, m/s.
    radius : float
        How far ahead the set S_i reaches, m.
    period : float
        How often the reference speeds are recomputed, s.

    Raises
    ------
    ValueError
        For a value that is not finite and > 0.
    """
    dv_self_max: float = DV_SELF_MAX_PAPER
    dv_other_max: float = DV_OTHER_MAX_PAPER
    radius: float = 300.0
    period: float = 1.0

    def __post_init__(self) -> None:
        for name in ("dv_self_max", "dv_other_max", "radius", "period"):
            as_scalar(name, getattr(self, name), as_positive)


@dataclass(frozen=True)
class GateNetwork(_With):
    """Approach -> gate -> split -> main (protected) or alt (refused). Lengths in m.

    Parameters
    ----------
    approach_length : float, default 169.0
        Length of the approach road to the split, m (> 0).
    approach_lanes : int, default 2
        Lanes of the approach, in [1, [`MAX_LANES`][momentum_highway.scenarios.MAX_LANES]].
    approach_speed : float, default 50 km/h
        Speed limit of the approach, m/s (> 0).
    gate_to_split : float, default 30.0
        Where the gate stands, m before the split, in [0, ``approach_length``].
    main_length : float, default 807.0
        Length of the main (protected) road, m (> 0).
    main_lanes : int, default 1
        Lanes of the main road, in [1, ``MAX_LANES``].
    main_speed : float, default 100 km/h
        Speed limit of the main road, m/s (> 0); it also sets the classes' rho_max.
    main_min_speed : float, default 0.0
        Minimum speed of the main road, m/s (not checked; the speed controller's minimum of a
        run is [`GateSetup`][momentum_highway.scenarios.GateSetup]'s ``v_min``).
    alt_length : float, default 183.0
        Length of the alternative road the refused vehicles take, m (> 0).
    alt_lanes : int, default 1
        Lanes of the alternative road, in [1, ``MAX_LANES``].
    alt_speed : float, default 100 km/h
        Speed limit of the alternative road, m/s (> 0).

    Raises
    ------
    ValueError
        For a length or speed that is not finite and > 0, a gate off the approach, or a number
        of lanes out of range.
    """

    approach_length: float = 169.0
    approach_lanes: int = 2
    approach_speed: float = kmh(50)
    gate_to_split: float = 30.0
    main_length: float = 807.0
    main_lanes: int = 1
    main_speed: float = kmh(100)
    main_min_speed: float = 0.0
    alt_length: float = 183.0
    alt_lanes: int = 1
    alt_speed: float = kmh(100)

    def __post_init__(self) -> None:
        for name in ("approach_length", "main_length", "alt_length", "approach_speed",
                     "main_speed", "alt_speed"):
            as_positive(name, getattr(self, name))
        check_in_range("gate_to_split", self.gate_to_split, 0.0, self.approach_length)
        for name in ("approach_lanes", "main_lanes", "alt_lanes"):
            check_positive_int(name, getattr(self, name), MAX_LANES)


MAX_LANES = 16
"""Lanes of one road at most: beyond any real carriageway (the widest carry about a dozen in one
direction); a million lanes never finished building (highway-env's neighbour search)."""


def check_run_length(duration: float, warmup: float) -> None:
    """Check a preset's duration > 0 and warm-up >= 0 (finite).

    How they relate is checked where a run is resolved
    ([`resolve_gate_setup`][momentum_highway.scenarios.resolve_gate_setup]), since a run may
    override either.

    Parameters
    ----------
    duration : float
        Length of a run, s.
    warmup : float
        Time at the start of a run that the analysis leaves out, s.

    Raises
    ------
    ValueError
        For a duration that is not finite and > 0, or a warm-up that is not finite and >= 0.
    """
    check_in_range("duration", duration, 0.0, float("inf"), low_open=True, high_open=True)
    check_in_range("warmup", warmup, 0.0, float("inf"), high_open=True)


@dataclass(frozen=True)
class AccessScenario(_With):
    """Paper Sec. II-D: demand level x the ergodic gate.

    Parameters
    ----------
    name : str
        The scenario's letter (``"A"``, ``"B"``, ``"C"``).
    demand_per_class_per_min : float
        Arrival demand of each class, vehicles per minute.
    access : AccessControlConfig
        The access controller
        ([`AccessControlConfig`][momentum_highway.scenarios.AccessControlConfig]).
    network : GateNetwork, default GateNetwork()
        The road ([`GateNetwork`][momentum_highway.scenarios.GateNetwork]).
    fleet : Fleet, default ACCESS_FLEET
        The arriving vehicles ([`ACCESS_FLEET`][momentum_highway.vehicles.ACCESS_FLEET]).
    access_control : bool, default True
        Whether the gate is on.
    speed_control : bool, default False
        Whether the momentum speed controller runs on the main road (the access study leaves
        speeds to the drivers).
    speed : SpeedControlConfig, default SpeedControlConfig()
        The speed controller's settings, when it runs.
    duration : float, default 1000.0
        Length of a run, s (> 0).
    warmup : float, default 100.0
        Time the analysis leaves out at the start, s (>= 0).
    paper_runs : int, default 1000
        The number of Monte Carlo runs of the paper.

    Raises
    ------
    ValueError
        For a duration or warm-up out of range
        ([`check_run_length`][momentum_highway.scenarios.check_run_length]).
    """

    name: str
    demand_per_class_per_min: float
    access: AccessControlConfig
    network: GateNetwork = field(default_factory=GateNetwork)
    fleet: Fleet = ACCESS_FLEET
    # The access study gates the flow and leaves speeds to the drivers (paper Sec. II-D).
    access_control: bool = True
    speed_control: bool = False
    speed: SpeedControlConfig = field(default_factory=SpeedControlConfig)
    duration: float = 1000.0
    warmup: float = 100.0
    paper_runs: int = 1000

    def __post_init__(self) -> None:
        check_run_length(self.duration, self.warmup)

    @property
    def arrival_probability(self) -> float:
        """Bernoulli probability of one arrival per 1 s step (all classes together)."""
        p = self.demand_per_class_per_min * len(self.fleet.kinds) / 60.0
        return check_in_range("arrival probability", p, 0.0, 1.0)

    @property
    def demand_veh_per_min(self) -> float:
        """Arrival demand of all classes together, vehicles per minute."""
        return self.demand_per_class_per_min * len(self.fleet.kinds)


ACCESS_CONTROL_PAPER = AccessControlConfig(reference_veh_per_min=9.0)
"""The access study's controller (paper Sec. II-D): reference 9 veh/min, the default lag
controller, filter, class boundaries and logistic functions.
"""

ACCESS_SCENARIOS: Mapping[str, AccessScenario] = {
    name: AccessScenario(name, demand, ACCESS_CONTROL_PAPER)
    for name, demand in (("A", 1.0), ("B", 6.0), ("C", 11.0))
}
"""The access study's scenarios A, B and C: demand 1, 6 and 11 veh/min against a reference of 9."""


# Combined study. The authors' SUMO code uses class boundaries 1.5e4 / 3e5 kg m/s here:
# with the paper's 1e4 a 300 kg motorcycle at 130 km/h (1.08e4 kg m/s) would be class II.
COMBINED_ACCESS = AccessControlConfig(
    reference_veh_per_min=12.0,
    class_boundaries=(1.5e4, 3e5),
    logistics=(
        LogisticParams(0.90, 0.09, 1.0, -3.0),
        LogisticParams(0.30, 0.69, 1.0, 0.0),
        LogisticParams(0.01, 0.98, 1.0, 3.0),
    ),
)
"""The combined study's access controller: reference 12 veh/min, class boundaries 1.5e4 / 3e5 kg
m/s (the authors' SUMO code: with 1e4 a 300 kg motorcycle at 130 km/h, 1.08e4 kg m/s, would be
class II) and its own logistic functions.
"""

COMBINED_NETWORK = GateNetwork(
    main_length=800.0, main_lanes=3, main_speed=kmh(130), alt_length=183.0, alt_speed=kmh(50),
)
"""The combined study's road: an 800 m three-lane main road at 130 km/h and a 183 m alternative at
50 km/h.
"""


@dataclass(frozen=True)
class CombinedScenario(_With):
    """Paper Sec. IV: scenarios A-F (speed control and/or access control, demand level).

    Parameters
    ----------
    name : str
        The scenario's letter (``"A"`` to ``"F"``).
    speed_control : bool
        Whether the momentum speed controller runs on the main road.
    access_control : bool
        Whether the gate is on.
    arrival_probability : float, default 0.4
        Bernoulli probability of one arrival per control period, in [0, 1].
    access : AccessControlConfig, default COMBINED_ACCESS
        The access controller ([`COMBINED_ACCESS`][momentum_highway.scenarios.COMBINED_ACCESS]).
    speed : SpeedControlConfig, default SpeedControlConfig()
        The speed controller's settings.
    network : GateNetwork, default COMBINED_NETWORK
        The road ([`COMBINED_NETWORK`][momentum_highway.scenarios.COMBINED_NETWORK]).
    fleet : Fleet, default COMBINED_FLEET
        The arriving vehicles ([`COMBINED_FLEET`][momentum_highway.vehicles.COMBINED_FLEET]).
    duration : float, default 3600.0
        Length of a run, s (> 0).
    warmup : float, default 100.0
        Time the analysis leaves out at the start, s (>= 0).
    paper_runs : int, default 100
        The number of Monte Carlo runs of the paper.

    Raises
    ------
    ValueError
        For an arrival probability out of [0, 1], or a duration or warm-up out of range.
    """

    name: str
    speed_control: bool
    access_control: bool
    arrival_probability: float = 0.4
    access: AccessControlConfig = COMBINED_ACCESS
    speed: SpeedControlConfig = field(default_factory=SpeedControlConfig)
    network: GateNetwork = COMBINED_NETWORK
    fleet: Fleet = COMBINED_FLEET
    duration: float = 3600.0
    warmup: float = 100.0
    paper_runs: int = 100

    def __post_init__(self) -> None:
        check_in_range("arrival_probability", self.arrival_probability, 0.0, 1.0)
        check_run_length(self.duration, self.warmup)



_REDUCED = COMBINED_ACCESS.reference_veh_per_min / 60.0
COMBINED_SCENARIOS: Mapping[str, CombinedScenario] = {
    "A": CombinedScenario("A", speed_control=False, access_control=False),
    "B": CombinedScenario("B", speed_control=True, access_control=False),
    "C": CombinedScenario("C", speed_control=False, access_control=True),
    "D": CombinedScenario("D", speed_control=True, access_control=True),
    # E = A and F = B with the demand cut to the admitted flow r.
    "E": CombinedScenario("E", speed_control=False, access_control=False,
                          arrival_probability=_REDUCED),
    "F": CombinedScenario("F", speed_control=True, access_control=False,
                          arrival_probability=_REDUCED),
}
"""The combined study's scenarios A to F: A none, B speed control, C access control, D both; E and
F are A and B with the demand cut to the admitted flow r.
"""


@dataclass(frozen=True)
class OvertakeScenario(_With):
    """Paper Sec. III-C: a fast follower overtakes a slow (or standing) leader.

    Parameters
    ----------
    leader : str, default "hgv"
        The leader, a key of [`OVERTAKE_LEADERS`][momentum_highway.vehicles.OVERTAKE_LEADERS]
        (``hgv``, ``motorcycle``, ``stranded``).
    follower : str, default "car"
        The follower, a key of
        [`OVERTAKE_FOLLOWERS`][momentum_highway.vehicles.OVERTAKE_FOLLOWERS] (``motorcycle``,
        ``car``, ``hgv``).
    speed_control : bool, default True
        Whether the momentum speed controller advises the follower.
    speed : SpeedControlConfig, default SpeedControlConfig()
        The speed controller's settings.
    v_max : float, default 130 km/h
        The road's speed limit, m/s (> 0).
    v_min : float, default 60 km/h
        The road's minimum speed, the lowest reference speed, m/s, in [0, ``v_max``].
    lanes : int, default 2
        Lanes of the road, in [2, [`MAX_LANES`][momentum_highway.scenarios.MAX_LANES]].
    road_length : float, default 4000.0
        Length of the road, m (> 0).
    duration : float, default 80.0
        Length of an episode, s (> 0).
    speed_actuation : str, default DEFAULT_SPEED_ACTUATION
        How v* acts on the follower's speed (a mode of
        [`actuation`][momentum_highway.actuation]).

    Raises
    ------
    ValueError
        For a value out of range or an unknown actuation mode.
    """

    leader: str = "hgv"
    follower: str = "car"
    speed_control: bool = True
    speed: SpeedControlConfig = field(default_factory=SpeedControlConfig)
    v_max: float = kmh(130)
    v_min: float = kmh(60)
    lanes: int = 2
    road_length: float = 4000.0
    duration: float = 80.0
    #: how v* acts on the follower's speed (``momentum_highway.actuation``)
    speed_actuation: str = DEFAULT_SPEED_ACTUATION

    def __post_init__(self) -> None:
        check_speed_actuation(self.speed_actuation)
        for name in ("v_max", "road_length", "duration"):
            as_scalar(name, getattr(self, name), as_positive)
        check_in_range("v_min", self.v_min, 0.0, self.v_max)
        if not isinstance(self.lanes, (int, np.integer)) or isinstance(self.lanes, bool) \
                or not 2 <= self.lanes <= MAX_LANES:
            raise ValueError(f"lanes must be an integer in [2, {MAX_LANES}] to overtake "
                             f"(got {self.lanes!r})")


OVERTAKE_PRESET = OvertakeScenario()
"""The overtake study's preset (paper Sec. III-C), with its defaults."""

GATE_STUDIES: Mapping[str, Mapping[str, AccessScenario | CombinedScenario]] = {
    "access": ACCESS_SCENARIOS,
    "combined": COMBINED_SCENARIOS,
}
"""The gate studies' scenario tables: ``study -> name -> scenario`` (``access``, ``combined``)."""


def get_scenario(study: str, name: str):
    """The preset scenario ``name`` of a gate study.

    Parameters
    ----------
    study : str
        ``"access"`` or ``"combined"`` (a key of [`GATE_STUDIES`][momentum_highway.scenarios.GATE_STUDIES]).
    name : str
        The scenario's letter, e.g. ``"C"``.

    Returns
    -------
    AccessScenario or CombinedScenario

    Raises
    ------
    ValueError
        For an unknown study or scenario (the message lists the choices).

    Examples
    --------
    >>> get_scenario("access", "C").name
    'C'
    """
    check_choice("study", study, GATE_STUDIES)
    table = GATE_STUDIES[study]
    check_choice("scenario", name, table)
    return table[name]


ROBUSTNESS_KEYS: tuple[str, ...] = (
    "compliance", "advice_delay_s", "message_loss", "mass_misreport", "mass_misreport_factor",
    "mass_noise",
)
"""The robustness overrides (the paper's open questions), in the fields of
[`Robustness`][momentum_highway.scenarios.Robustness]."""


@dataclass(frozen=True)
class Robustness(_With):
    """Departures from the paper's ideal case; the defaults are the ideal case itself.

    * ``compliance`` in [0, 1]: share of vehicles that follow the speed advice (drawn per
      arrival); the others keep their own target speed (v_max capped by the lane).
    * ``advice_delay_s`` >= 0 s, a multiple of the control period: the advice applied at tick
      k is computed from the state observed at tick k - d.
    * ``message_loss`` in [0, 1): probability that a vehicle's state report of a period is lost;
      the controller then uses the last report it received from that vehicle.
    * ``mass_misreport`` in [0, 1]: share of the heaviest kinds' vehicles (largest mass of the
      fleet) that declare ``mass_misreport_factor`` (in (0, 1]) times their mass.
    * ``mass_noise`` >= 0: relative Gaussian error (sigma) of the masses the controllers see.

    Parameters
    ----------
    compliance : float, default 1.0
        Share of the vehicles that follow the speed advice, in [0, 1].
    advice_delay_s : float, default 0.0
        Delay of the advice, s (>= 0; a multiple of the control period, checked by
        [`delay_ticks`][momentum_highway.scenarios.Robustness.delay_ticks]).
    message_loss : float, default 0.0
        Probability that a state report is lost, in [0, 1).
    mass_misreport : float, default 0.0
        Share of the heaviest kinds' vehicles that misreport their mass, in [0, 1].
    mass_misreport_factor : float, default 0.1
        The factor they declare their mass with, in (0, 1].
    mass_noise : float, default 0.0
        Relative standard deviation of the seen masses (>= 0).

    Raises
    ------
    ValueError
        For a value out of its range (the message names it).
    """

    compliance: float = 1.0
    advice_delay_s: float = 0.0
    message_loss: float = 0.0
    mass_misreport: float = 0.0
    mass_misreport_factor: float = 0.1
    mass_noise: float = 0.0

    def __post_init__(self) -> None:
        inf = float("inf")
        for name, low, high, low_open, high_open in (
            ("compliance", 0.0, 1.0, False, False),
            ("advice_delay_s", 0.0, inf, False, True),
            ("message_loss", 0.0, 1.0, False, True),
            ("mass_misreport", 0.0, 1.0, False, False),
            ("mass_misreport_factor", 0.0, 1.0, True, False),
            ("mass_noise", 0.0, inf, False, True),
        ):
            value = check_in_range(name, getattr(self, name), low, high, low_open=low_open,
                                   high_open=high_open)
            object.__setattr__(self, name, value)

    def delay_ticks(self, period: float) -> int:
        """``advice_delay_s`` in control periods.

        Parameters
        ----------
        period : float
            The control period, s (> 0).

        Returns
        -------
        int
            The delay, ticks.

        Raises
        ------
        ValueError
            Unless ``advice_delay_s`` is a whole multiple of ``period``.
        """
        ticks = self.advice_delay_s / period
        if abs(ticks - round(ticks)) > 1e-9:
            raise ValueError(f"advice_delay_s must be a multiple of the control period "
                             f"({period} s), >= 0 (got {self.advice_delay_s!r})")
        return int(round(ticks))

    @property
    def ideal_speed_control(self) -> bool:
        """True when speed control sees and reaches every vehicle as in the paper."""
        return (self.compliance == 1.0 and self.advice_delay_s == 0.0
                and self.message_loss == 0.0 and self.mass_misreport == 0.0
                and self.mass_noise == 0.0)


LANE_CHANGE_PARAMS: Mapping[str, tuple[str, str, float, float, bool]] = {
    "mobil_politeness": ("mobil", "POLITENESS", 0.0, 1.0, False),
    "mobil_min_acc_gain": ("mobil", "LANE_CHANGE_MIN_ACC_GAIN", 0.0, 10.0, False),
    "mobil_max_braking_imposed": ("mobil", "LANE_CHANGE_MAX_BRAKING_IMPOSED", 0.0, 10.0, True),
    "mobil_lane_change_delay": ("mobil", "LANE_CHANGE_DELAY", 0.0, 60.0, True),
    "lc_strategic": ("lc2013", "lcStrategic", 0.0, 100.0, False),
    "lc_cooperative": ("lc2013", "lcCooperative", 0.0, 1.0, False),
    "lc_speed_gain": ("lc2013", "lcSpeedGain", 0.0, 100.0, False),
    "lc_keep_right": ("lc2013", "lcKeepRight", 0.0, 100.0, False),
    "lc_overtake_right": ("lc2013", "lcOvertakeRight", 0.0, 1.0, False),
    "lc_speed_gain_right": ("lc2013", "lcSpeedGainRight", 0.0, 100.0, True),
    "lc_lookahead_left": ("lc2013", "lcLookaheadLeft", 0.0, 100.0, True),
    "lc_assertive": ("lc2013", "lcAssertive", 0.0, 100.0, True),
    "lc_sigma": ("lc2013", "lcSigma", 0.0, 1.0, False),
}
"""Lane-change settings of the traffic engines, as overrides: key -> (model, the model's own
parameter name, low, high, low_open). MOBIL's are the attributes of highway-env's ``IDMVehicle``
(highway and batch engines); LC2013's are SUMO vType attributes (SUMO engines). Each engine
reads its own model's keys and ignores the other's."""

LANE_CHANGE_MODELS: tuple[str, ...] = ("native", "matched")
"""Values of ``lane_change``: ``native`` (each engine its own model) or ``matched`` (the engines'
models set to agree).
"""

SUMO_VTYPE_PARAMS: Mapping[str, tuple[str, float, float, bool]] = {
    "sumo_accel": ("accel", 0.0, 20.0, True),
    "sumo_decel": ("decel", 0.0, 20.0, True),
    "sumo_sigma": ("sigma", 0.0, 1.0, False),
    "sumo_tau": ("tau", 0.0, 10.0, True),
    "sumo_min_gap": ("minGap", 0.0, 20.0, False),
    "sumo_speed_dev": ("speedDev", 0.0, 1.0, False),
}
"""SUMO vType attributes set on every kind, as overrides of the SUMO engines (the others ignore
them): key -> (SUMO attribute, low, high, low_open). Unset, the engine ``sumo`` takes highway-
env's IDM values and ``sumo-krauss`` SUMO's defaults for the kind's vClass (a motorcycle
accelerates at 6 and brakes at 10 m/s^2 there), with ``speedDev`` 0. The authors' script gives
every type accel 2, decel 4.5 and SUMO's default speedDev 0.1: these keys switch such
differences on one at a time (README "Engines side by side")."""


FLEET_PARAMS: Mapping[str, tuple[str | None, str, float, float]] = {
    "mass_motorcycle": ("motorcycle", "mass", 1.0, 1e6),
    "mass_car": ("car", "mass", 1.0, 1e6),
    "mass_hgv": ("hgv", "mass", 1.0, 1e6),
    "vehicle_length": (None, "length", 0.1, 30.0),
}
"""The fleet's physical make-up, as overrides: key -> (kinds it sets, attribute, low, high).
``mass_<kind>`` sets the mass of that kind and its variants (``mass_hgv`` the slow HGVs too),
``vehicle_length`` every kind's length. The authors' SUMO route file has 200 / 2000 / 40000 kg
and 1 m for every type: these keys switch that difference on."""


def fleet_with_overrides(fleet: Fleet, overrides: Mapping[str, object]) -> Fleet:
    """``fleet`` with the [`FLEET_PARAMS`][momentum_highway.scenarios.FLEET_PARAMS] among ``overrides`` applied, range-checked.

    A ``mass_<kind>`` key that names no kind of the fleet is refused (it would do nothing).

    Parameters
    ----------
    fleet : Fleet
        The preset's [`Fleet`][momentum_highway.vehicles.Fleet].
    overrides : mapping of str to object
        A run's overrides; keys other than ``FLEET_PARAMS``' are ignored. Masses in kg,
        ``vehicle_length`` in m.

    Returns
    -------
    Fleet
        ``fleet`` itself when nothing changes, else a copy with the changed kinds.

    Raises
    ------
    ValueError
        For a value out of its range, or a ``mass_<kind>`` the fleet has no kind for.
    """
    kinds = list(fleet.kinds)
    for key, (kind, attribute, low, high) in FLEET_PARAMS.items():
        if key not in overrides:
            continue
        value = check_in_range(key, overrides[key], low, high, low_open=False)
        hit = [i for i, k in enumerate(kinds)
               if kind is None or k.name == kind or k.name.startswith(kind + "_")]
        if not hit:
            raise ValueError(f"{key}: the {fleet.name} fleet has no {kind} (its kinds: "
                             f"{', '.join(k.name for k in kinds)})")
        for i in hit:
            kinds[i] = kinds[i].with_(**{attribute: value})
    return fleet if kinds == list(fleet.kinds) else replace(fleet, kinds=tuple(kinds))


def sumo_vtype_overrides(overrides: Mapping[str, object]) -> dict[str, float]:
    """The SUMO vType overrides among ``overrides`` as SUMO attributes, range-checked.

    The keys of [`SUMO_VTYPE_PARAMS`][momentum_highway.scenarios.SUMO_VTYPE_PARAMS].

    Parameters
    ----------
    overrides : mapping of str to object
        A run's overrides; keys other than ``SUMO_VTYPE_PARAMS``' are ignored.

    Returns
    -------
    dict of str to float
        SUMO vType attribute (``accel``, ``decel``, ...) -> value, SUMO's units (m/s^2, s, m).

    Raises
    ------
    ValueError
        For a value out of its range.
    """
    out = {}
    for key, (attribute, low, high, low_open) in SUMO_VTYPE_PARAMS.items():
        if key in overrides:
            out[attribute] = check_in_range(key, overrides[key], low, high, low_open=low_open)
    return out

MATCHED_LANE_CHANGE: Mapping[str, float] = {
    "mobil_min_acc_gain": 0.7,
    "lc_keep_right": 0.0,
    "lc_overtake_right": 1.0,
    "lc_speed_gain_right": 1.0,
    "lc_lookahead_left": 1.0,
    "lc_speed_gain": 10.0,
}
"""``lane_change_model="matched"``: the setting under which MOBIL (batch, highway) and LC2013
(SUMO) change lanes at the same rate on the combined study's main road (scenario A; README
"Engines side by side"). LC2013 loses what MOBIL does not have, the keep-right urge, the ban on
passing on the right and its left/right asymmetries (MOBIL is symmetric), and its speed-gain
urge is raised; MOBIL's incentive threshold is raised from highway-env's 0.2 m/s^2, whose many
marginal changes (gains of 0.2-0.7 m/s^2, which LC2013 never makes) move neither risk nor travel
time (measured). Explicit lane-change overrides win."""


@dataclass(frozen=True)
class LaneChangeConfig(_With):
    """The lane-change behaviour of a run.

    Parameters
    ----------
    model : str, default "native"
        ``native`` (each engine's own defaults) or ``matched``
        ([`MATCHED_LANE_CHANGE`][momentum_highway.scenarios.MATCHED_LANE_CHANGE]); see
        [`LANE_CHANGE_MODELS`][momentum_highway.scenarios.LANE_CHANGE_MODELS].
    mobil : mapping of str to float, default {}
        MOBIL parameters that differ from highway-env's defaults: ``IDMVehicle`` attribute
        -> value.
    lc2013 : mapping of str to float, default {}
        LC2013 parameters that differ from SUMO's defaults: vType attribute -> value.
    """

    model: str = "native"
    mobil: Mapping[str, float] = field(default_factory=dict)
    lc2013: Mapping[str, float] = field(default_factory=dict)

    @classmethod
    def from_overrides(cls, overrides: Mapping[str, object]) -> LaneChangeConfig:
        """The lane-change settings of a run's overrides.

        ``lane_change_model="matched"`` starts from ``MATCHED_LANE_CHANGE``; explicit
        [`LANE_CHANGE_PARAMS`][momentum_highway.scenarios.LANE_CHANGE_PARAMS] keys win.

        Parameters
        ----------
        overrides : mapping of str to object
            A run's overrides; keys other than ``lane_change_model`` and
            ``LANE_CHANGE_PARAMS``' are ignored.

        Returns
        -------
        LaneChangeConfig

        Raises
        ------
        ValueError
            For an unknown model or a value out of its range.
        """
        model = check_choice("lane_change_model", overrides.get("lane_change_model", "native"),
                             LANE_CHANGE_MODELS)
        values: dict[str, object] = dict(MATCHED_LANE_CHANGE) if model == "matched" else {}
        values.update({k: v for k, v in overrides.items() if k in LANE_CHANGE_PARAMS})
        per_model: dict[str, dict[str, float]] = {"mobil": {}, "lc2013": {}}
        for key, value in values.items():
            family, name, low, high, low_open = LANE_CHANGE_PARAMS[key]
            per_model[family][name] = check_in_range(key, value, low, high, low_open=low_open)
        return cls(str(model), per_model["mobil"], per_model["lc2013"])


GATE_OVERRIDES: tuple[str, ...] = (
    "gate_position", "access_control", "speed_control", "arrival_probability",
    "approach_lanes", "main_lanes", "dv_self_max", "dv_other_max", "radius", "v_min",
    "reference_veh_per_min", *ROBUSTNESS_KEYS, "speed_actuation", "lane_change_model",
    *LANE_CHANGE_PARAMS, *SUMO_VTYPE_PARAMS, *FLEET_PARAMS,
)
"""What a run of a gate study may change of its preset, in SI units (the "preset terms")."""


@dataclass(frozen=True)
class GateSetup:
    """One gate-study run in preset terms, resolved: what every engine builds its model from.

    Build it with [`resolve_gate_setup`][momentum_highway.scenarios.resolve_gate_setup], which
    checks every value; the constructor does not.

    Parameters
    ----------
    study : str
        ``"access"`` or ``"combined"``.
    scenario : str
        The preset's letter.
    network : GateNetwork
        The road.
    fleet : Fleet
        The arriving vehicles.
    access : AccessControlConfig
        The access controller.
    speed : SpeedControlConfig
        The speed controller.
    arrival_probability : float
        Bernoulli probability of one arrival per control period, in [0, 1].
    access_control, speed_control : bool
        Whether the gate, and the speed controller, run.
    gate_position : float or None
        Where the gate stands, m before the split; None for a gate at spawn (decided when the
        request is drawn, before the approach).
    v_min : float
        The speed controller's minimum reference speed, m/s.
    duration : float
        Length of a run, s.
    warmup : float
        Time the analysis leaves out at the start, s.
    robustness : Robustness, default Robustness()
        Compliance, delays, message loss and mass errors (defaults: the paper's ideal case).
    speed_actuation : str, default DEFAULT_SPEED_ACTUATION
        How v* is made to act on a vehicle's speed ([`actuation`][momentum_highway.actuation]).
    lane_change : LaneChangeConfig, default LaneChangeConfig()
        MOBIL / LC2013 settings of the traffic engines.
    sumo_vtype : mapping of str to float, default {}
        SUMO vType attributes of every kind (SUMO engines;
        [`SUMO_VTYPE_PARAMS`][momentum_highway.scenarios.SUMO_VTYPE_PARAMS]).
    overrides : mapping of str to object, default {}
        The overrides this setup was resolved with (engines that rebuild from preset terms).
    """

    study: str
    scenario: str
    network: GateNetwork
    fleet: Fleet
    access: AccessControlConfig
    speed: SpeedControlConfig
    arrival_probability: float
    access_control: bool
    speed_control: bool
    gate_position: float | None
    v_min: float
    duration: float
    warmup: float
    #: compliance, delays, message loss and mass errors (defaults: the paper's ideal case)
    robustness: Robustness = field(default_factory=Robustness)
    #: how v* is made to act on a vehicle's speed (``momentum_highway.actuation``)
    speed_actuation: str = DEFAULT_SPEED_ACTUATION
    #: MOBIL / LC2013 settings of the traffic engines
    lane_change: LaneChangeConfig = field(default_factory=LaneChangeConfig)
    #: SUMO vType attributes of every kind (SUMO engines; [`SUMO_VTYPE_PARAMS`][momentum_highway.scenarios.SUMO_VTYPE_PARAMS])
    sumo_vtype: Mapping[str, float] = field(default_factory=dict)
    #: the overrides this setup was resolved with (engines that rebuild from preset terms)
    overrides: Mapping[str, object] = field(default_factory=dict)

    @property
    def period(self) -> float:
        """The control period, s (the access controller's)."""
        return self.access.period

    @property
    def n_ticks(self) -> int:
        """Control ticks of a run: one at t = 0, then one per period."""
        return int(round(self.duration / self.period)) + 1

    @property
    def gate_x(self) -> float | None:
        """Longitudinal coordinate of the gate on the approach (None: at spawn)."""
        if self.gate_position is None:
            return None
        return self.network.approach_length - self.gate_position


def resolve_gate_setup(study: str, scenario: str, overrides: Mapping[str, object] | None = None,
                       duration: float | None = None, warmup: float | None = None) -> GateSetup:
    """The preset ``study``/``scenario`` with ``overrides`` applied.

    Every bad value is refused here, before any engine starts, with the parameter's name.

    Parameters
    ----------
    study : str
        ``"access"`` or ``"combined"`` (a key of
        [`GATE_STUDIES`][momentum_highway.scenarios.GATE_STUDIES]).
    scenario : str
        The preset's letter, e.g. ``"C"``.
    overrides : mapping of str to object, optional
        Keys of [`GATE_OVERRIDES`][momentum_highway.scenarios.GATE_OVERRIDES], in preset
        terms (SI units; [`user_overrides`][momentum_highway.scenarios.user_overrides]
        converts the units people write); a None value is ignored. ``gate_position`` may be
        ``"spawn"``.
    duration : float, optional
        Length of the run, s; default the preset's. A whole number of control periods, at
        least one period longer than the warm-up.
    warmup : float, optional
        Time the analysis leaves out at the start, s (>= 0); default the preset's.

    Returns
    -------
    GateSetup

    Raises
    ------
    ValueError
        For an unknown study, scenario or override key, or a value out of its range (speeds
        are refused in km/h, the unit of their ``--param KEY_kmh``).

    Examples
    --------
    >>> setup = resolve_gate_setup("combined", "D", {"main_lanes": 2}, duration=600.0)
    >>> setup.network.main_lanes, setup.n_ticks, setup.speed_control
    (2, 601, True)
    """
    preset = get_scenario(study, scenario)
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - set(GATE_OVERRIDES))
    if unknown:
        raise ValueError(f"unknown override(s) {unknown}; allowed: {list(GATE_OVERRIDES)}")
    ov = {k: v for k, v in overrides.items() if v is not None}
    network = preset.network
    for key in ("approach_lanes", "main_lanes"):
        if key in ov:
            network = network.with_(**{key: check_positive_int(key, ov[key])})
    gate = ov.get("gate_position", network.gate_to_split)
    if gate == "spawn":
        gate_position = None
    else:
        if isinstance(gate, str):
            raise ValueError(f"gate_position must be metres before the split or 'spawn' "
                             f"(got {gate!r})")
        gate_position = check_in_range("gate_position", gate, 0.0, network.approach_length)
    access = preset.access
    if "reference_veh_per_min" in ov:
        access = access.with_(reference_veh_per_min=as_scalar(
            "reference_veh_per_min", ov["reference_veh_per_min"], as_positive))
    speed = preset.speed
    for key in ("dv_self_max", "dv_other_max", "radius"):
        if key in ov:
            if key != "radius":  # a threshold: refused in km/h, the unit of --param KEY_kmh
                _check_kmh(key, ov[key], 0.0, float("inf"), low_open=True)
            speed = speed.with_(**{key: as_scalar(key, ov[key], as_positive)})
    duration = check_in_range("duration", preset.duration if duration is None else duration,
                              0.0, float("inf"), low_open=True, high_open=True)
    warmup = check_in_range("warmup", preset.warmup if warmup is None else warmup,
                            0.0, float("inf"), high_open=True)
    period = preset.access.period
    # The analysis starts after the warm-up: it needs at least one control tick after it.
    if duration < warmup + period:
        raise ValueError(f"duration must exceed the warmup ({warmup:g} s) by at least one "
                         f"control period ({period:g} s): duration >= {warmup + period:g} s "
                         f"(got {duration:.10g} s)")
    # A run is a whole number of control ticks: a duration between two would be rounded away.
    ticks = duration / period
    if abs(ticks - round(ticks)) > 1e-9 * max(1.0, ticks):
        raise ValueError(f"duration must be a whole number of control periods ({period:g} s) "
                         f"(got {duration:.10g} s)")
    robustness = Robustness(**{k: ov[k] for k in ROBUSTNESS_KEYS if k in ov})
    robustness.delay_ticks(period)
    if robustness.advice_delay_s >= duration:
        raise ValueError(f"advice_delay_s must be shorter than the run, in [0, {duration:g}) s "
                         f"(got {robustness.advice_delay_s:g}): no advice would ever arrive")
    return GateSetup(
        study=study,
        scenario=scenario,
        network=network,
        fleet=fleet_with_overrides(preset.fleet, ov),
        access=access,
        speed=speed,
        arrival_probability=check_in_range(
            "arrival_probability", ov.get("arrival_probability", preset.arrival_probability),
            0.0, 1.0),
        access_control=check_bool("access_control",
                                  ov.get("access_control", preset.access_control)),
        speed_control=check_bool("speed_control", ov.get("speed_control", preset.speed_control)),
        gate_position=gate_position,
        v_min=_check_kmh("v_min", ov.get("v_min", 0.0), 0.0, network.main_speed,
                         what="the main road's speed limit"),
        duration=duration,
        warmup=warmup,
        robustness=robustness,
        speed_actuation=check_speed_actuation(ov.get("speed_actuation",
                                                     DEFAULT_SPEED_ACTUATION)),
        lane_change=LaneChangeConfig.from_overrides(ov),
        sumo_vtype=sumo_vtype_overrides(ov),
        overrides=ov,
    )


def _check_kmh(key: str, value: object, low: float, high: float, *, low_open: bool = False,
               what: str = "") -> float:
    """A speed override (SI, m/s) checked in [low, high], refused in km/h, the unit of its
    ``--param KEY_kmh`` (``v_min_kmh=200`` says 200 km/h, not 55.55555555555556)."""
    v = as_scalar(key, value)
    if (v > low if low_open else v >= low) and v <= high:
        return v
    if high == float("inf"):
        allowed = f"{'>' if low_open else '>='} {to_kmh(low):.4g} km/h"
    else:
        allowed = (f"in {'(' if low_open else '['}{to_kmh(low):.4g}, {to_kmh(high):.4g}] km/h"
                   + (f", up to {what}" if what else ""))
    raise ValueError(f"{key}_kmh must be {allowed} (got {to_kmh(v):.4g} km/h)")


USER_OVERRIDES: Mapping[str, tuple[str, Callable[[float], float]]] = {
    "dv_self_max_kmh": ("dv_self_max", kmh),
    "dv_other_max_kmh": ("dv_other_max", kmh),
    "v_min_kmh": ("v_min", kmh),
    # The rest are in SI units already; resolve_gate_setup checks their types and ranges.
    **{key: (key, lambda v: v) for key in (
        "radius", "gate_position", "arrival_probability", "reference_veh_per_min",
        "approach_lanes", "main_lanes", "access_control", "speed_control", *ROBUSTNESS_KEYS,
        "speed_actuation", "lane_change_model", *LANE_CHANGE_PARAMS, *SUMO_VTYPE_PARAMS,
        *FLEET_PARAMS)},
}
"""Overrides in the units people write (km/h, veh/min, m, shares): user key -> (key of
``GATE_OVERRIDES``, conversion to SI). The one place a sweep or a command line turns human units
into preset terms; keys already in SI units map to themselves."""


def user_overrides(values: Mapping[str, object]) -> dict[str, object]:
    """``{"dv_self_max_kmh": 15}`` -> ``{"dv_self_max": 4.1667}``: user units to preset terms.

    The values' ranges are checked by
    [`resolve_gate_setup`][momentum_highway.scenarios.resolve_gate_setup]; a string or a bool
    (``gate_position="spawn"``) passes as is.

    Parameters
    ----------
    values : mapping of str to object
        Keys of [`USER_OVERRIDES`][momentum_highway.scenarios.USER_OVERRIDES] (``*_kmh`` in
        km/h, the others in SI units).

    Returns
    -------
    dict of str to object
        Keys of [`GATE_OVERRIDES`][momentum_highway.scenarios.GATE_OVERRIDES], SI units.

    Raises
    ------
    ValueError
        For an unknown key (the message lists the allowed ones), or two keys that set the
        same preset term.

    Examples
    --------
    >>> round(user_overrides({"dv_self_max_kmh": 15})["dv_self_max"], 4)
    4.1667
    """
    unknown = sorted(set(values) - set(USER_OVERRIDES))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown}; allowed: {list(USER_OVERRIDES)}")
    out: dict[str, object] = {}
    for key, value in values.items():
        target, convert = USER_OVERRIDES[key]
        if target in out:
            raise ValueError(f"parameter {key!r} sets {target!r}, which another parameter "
                             "sets too")
        # A word or a flag is left for resolve_gate_setup to refuse with its range.
        out[target] = value if isinstance(value, (str, bool)) else convert(value)
    return out
