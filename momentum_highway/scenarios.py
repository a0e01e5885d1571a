"""Scenario presets: one place for every number of the paper's case studies.

Presets are frozen dataclasses; change one with ``dataclasses.replace`` (or ``.with_``).
Speeds are in m/s, converted from the paper's km/h here and nowhere else.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

from momentum_highway._validation import as_positive, check_in_range
from momentum_highway.units import kmh
from momentum_highway.vehicles import ACCESS_FLEET, COMBINED_FLEET, Fleet

# Paper Sec. III-A: 1 % MAIS3+ on the frontal (self) and rear-end (other) curves, as the paper
# states them. The frontal curve of DESIGN.md actually gives ~23.7 km/h; see injury.py.
DV_SELF_MAX_PAPER = kmh(23.19)
DV_OTHER_MAX_PAPER = kmh(30.86)


class _With:
    def with_(self, **changes):
        return replace(self, **changes)


@dataclass(frozen=True)
class LogisticParams(_With):
    """p = delta_l + delta_u / (1 + exp(-lam (pi - pi0)))."""

    delta_l: float
    delta_u: float
    lam: float
    pi0: float


@dataclass(frozen=True)
class AccessControlConfig(_With):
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
        as_positive("reference_veh_per_min", self.reference_veh_per_min)
        if len(self.logistics) != len(self.class_boundaries) + 1:
            raise ValueError(
                f"logistics must have one entry per class ({len(self.class_boundaries) + 1}), "
                f"got {len(self.logistics)}"
            )


@dataclass(frozen=True)
class SpeedControlConfig(_With):
    dv_self_max: float = DV_SELF_MAX_PAPER
    dv_other_max: float = DV_OTHER_MAX_PAPER
    radius: float = 300.0
    period: float = 1.0

    def __post_init__(self) -> None:
        as_positive("dv_self_max", self.dv_self_max)
        as_positive("dv_other_max", self.dv_other_max)
        as_positive("radius", self.radius)
        as_positive("period", self.period)


@dataclass(frozen=True)
class GateNetwork(_With):
    """Approach -> gate -> split -> main (protected) or alt (refused). Lengths in m."""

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
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1 (got {getattr(self, name)!r})")


@dataclass(frozen=True)
class AccessScenario(_With):
    """Paper Sec. II-D: demand level x the ergodic gate."""

    name: str
    demand_per_class_per_min: float
    access: AccessControlConfig
    network: GateNetwork = field(default_factory=GateNetwork)
    fleet: Fleet = ACCESS_FLEET
    duration: float = 1000.0
    warmup: float = 100.0
    paper_runs: int = 1000

    @property
    def arrival_probability(self) -> float:
        """Bernoulli probability of one arrival per 1 s step (all classes together)."""
        p = self.demand_per_class_per_min * len(self.fleet.kinds) / 60.0
        return check_in_range("arrival probability", p, 0.0, 1.0)

    @property
    def demand_veh_per_min(self) -> float:
        return self.demand_per_class_per_min * len(self.fleet.kinds)


ACCESS_CONTROL_PAPER = AccessControlConfig(reference_veh_per_min=9.0)

ACCESS_SCENARIOS: Mapping[str, AccessScenario] = {
    name: AccessScenario(name, demand, ACCESS_CONTROL_PAPER)
    for name, demand in (("A", 1.0), ("B", 6.0), ("C", 11.0))
}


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

COMBINED_NETWORK = GateNetwork(
    main_length=800.0, main_lanes=3, main_speed=kmh(130), alt_length=183.0, alt_speed=kmh(50),
)


@dataclass(frozen=True)
class CombinedScenario(_With):
    """Paper Sec. IV: scenarios A-F (speed control and/or access control, demand level)."""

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


@dataclass(frozen=True)
class OvertakeScenario(_With):
    """Paper Sec. III-C: a fast follower overtakes a slow (or standing) leader."""

    leader: str = "hgv"
    follower: str = "car"
    speed_control: bool = True
    speed: SpeedControlConfig = field(default_factory=SpeedControlConfig)
    v_max: float = kmh(130)
    v_min: float = kmh(60)
    lanes: int = 2
    road_length: float = 4000.0
    duration: float = 90.0


def get_scenario(study: str, name: str):
    tables = {"access": ACCESS_SCENARIOS, "combined": COMBINED_SCENARIOS}
    if study not in tables:
        raise ValueError(f"unknown study {study!r}; allowed: {sorted(tables)}")
    if name not in tables[study]:
        raise ValueError(
            f"unknown {study} scenario {name!r}; allowed: {sorted(tables[study])}"
        )
    return tables[study][name]
