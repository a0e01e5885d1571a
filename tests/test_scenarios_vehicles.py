"""The presets carry the paper's numbers (and DESIGN.md's documented deviations); vehicle kinds,
fleets and their validation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from momentum_highway.physics import MomentumClasses, max_momentum
from momentum_highway.scenarios import (
    ACCESS_CONTROL_PAPER,
    ACCESS_SCENARIOS,
    COMBINED_ACCESS,
    COMBINED_SCENARIOS,
    DV_OTHER_MAX_PAPER,
    DV_SELF_MAX_PAPER,
    AccessControlConfig,
    AccessScenario,
    CombinedScenario,
    LogisticParams,
    OvertakeScenario,
    SpeedControlConfig,
    get_scenario,
)
from momentum_highway.units import kmh
from momentum_highway.vehicles import (
    ACCESS_FLEET,
    CAR,
    COMBINED_FLEET,
    HGV,
    KINDS,
    MOTORCYCLE,
    OVERTAKE_FOLLOWERS,
    OVERTAKE_LEADERS,
    STRANDED_CAR,
    Fleet,
    VehicleKind,
    equal_fleet,
    get_kind,
)


def _logistics(cfg: AccessControlConfig):
    return [(p.delta_l, p.delta_u, p.lam, p.pi0) for p in cfg.logistics]


# --- thresholds ------------------------------------------------------------------------------
def test_paper_thresholds():
    assert DV_SELF_MAX_PAPER == pytest.approx(23.19 / 3.6)
    assert DV_OTHER_MAX_PAPER == pytest.approx(30.86 / 3.6)
    sc = SpeedControlConfig()
    assert (sc.dv_self_max, sc.dv_other_max) == (DV_SELF_MAX_PAPER, DV_OTHER_MAX_PAPER)
    assert sc.radius == 300.0 and sc.period == 1.0


# --- access study (paper Sec. II-D) ------------------------------------------------------------
@pytest.mark.parametrize(("name", "demand", "p"), [("A", 1, 0.05), ("B", 6, 0.3), ("C", 11, 0.55)])
def test_access_demand_levels(name, demand, p):
    sc = ACCESS_SCENARIOS[name]
    assert sc.name == name
    assert sc.demand_per_class_per_min == demand
    # Bernoulli per 1 s step for all three classes together: 3 * demand / 60.
    assert sc.arrival_probability == pytest.approx(p)
    assert sc.demand_veh_per_min == pytest.approx(3 * demand)
    assert get_scenario("access", name) is sc


def test_access_controller_preset():
    cfg = ACCESS_SCENARIOS["B"].access
    assert cfg is ACCESS_CONTROL_PAPER
    assert cfg.reference_veh_per_min == 9.0
    assert (cfg.alpha, cfg.beta, cfg.kappa) == (0.9, 0.99, 1.0)
    assert cfg.filter_window == 20
    assert cfg.period == 1.0
    assert cfg.class_boundaries == (1e4, 3.3e5)
    assert _logistics(cfg) == [(0.05, 0.9, 1.0, -3.0), (0.05, 0.9, 1.0, 0.0),
                               (0.05, 0.9, 1.0, 3.0)]


def test_access_network_and_run_sizes():
    sc = ACCESS_SCENARIOS["C"]
    net = sc.network
    assert net.approach_speed == pytest.approx(kmh(50))
    assert net.main_speed == pytest.approx(kmh(100))
    assert net.alt_speed == pytest.approx(kmh(100))
    assert net.gate_to_split == 30.0
    assert sc.duration == 1000.0 and sc.paper_runs == 1000
    assert sc.fleet is ACCESS_FLEET


def test_access_fleet():
    assert [k.mass for k in ACCESS_FLEET.kinds] == [200.0, 2000.0, 20000.0]
    assert ACCESS_FLEET.v_max == pytest.approx([kmh(144), kmh(144), kmh(72)])
    assert ACCESS_FLEET.shares == pytest.approx((1 / 3, 1 / 3, 1 / 3))
    main_speed = ACCESS_SCENARIOS["A"].network.main_speed
    rho = max_momentum(ACCESS_FLEET.masses, ACCESS_FLEET.v_max, main_speed)
    classes = MomentumClasses(ACCESS_CONTROL_PAPER.class_boundaries)
    assert classes.classify(rho).tolist() == [0, 1, 2]


def test_access_arrival_probability_above_one_raises():
    with pytest.raises(ValueError, match="arrival probability"):
        _ = AccessScenario("X", 30.0, ACCESS_CONTROL_PAPER).arrival_probability  # 1.5


def test_access_config_needs_one_logistic_per_class():
    with pytest.raises(ValueError, match="logistics"):
        AccessControlConfig(9.0, logistics=(LogisticParams(0.05, 0.9, 1.0, 0.0),))
    with pytest.raises(ValueError, match="reference_veh_per_min"):
        AccessControlConfig(0.0)


# --- combined study (paper Sec. IV) -------------------------------------------------------------
@pytest.mark.parametrize(
    ("name", "speed", "access", "p"),
    [
        ("A", False, False, 0.4),
        ("B", True, False, 0.4),
        ("C", False, True, 0.4),
        ("D", True, True, 0.4),
        ("E", False, False, 0.2),  # demand cut to r = 12 veh/min
        ("F", True, False, 0.2),
    ],
)
def test_combined_scenarios(name, speed, access, p):
    sc = COMBINED_SCENARIOS[name]
    assert get_scenario("combined", name) is sc
    assert (sc.name, sc.speed_control, sc.access_control) == (name, speed, access)
    assert sc.arrival_probability == pytest.approx(p)
    assert sc.arrival_probability * 60 == pytest.approx(24.0 if p == 0.4 else 12.0)
    assert sc.duration == 3600.0 and sc.paper_runs == 100
    assert sc.access is COMBINED_ACCESS and sc.fleet is COMBINED_FLEET


def test_combined_access_preset():
    cfg = COMBINED_ACCESS
    assert cfg.reference_veh_per_min == 12.0
    assert (cfg.alpha, cfg.beta, cfg.kappa, cfg.filter_window) == (0.9, 0.99, 1.0, 20)
    # The authors' SUMO boundaries (DESIGN.md), not the paper's 1e4 / 3.3e5.
    assert cfg.class_boundaries == (1.5e4, 3e5)
    assert _logistics(cfg) == [(0.90, 0.09, 1.0, -3.0), (0.3, 0.69, 1.0, 0.0),
                               (0.01, 0.98, 1.0, 3.0)]


def test_combined_network_and_speed_config():
    sc = COMBINED_SCENARIOS["D"]
    assert sc.network.main_length == 800.0
    assert sc.network.main_lanes == 3
    assert sc.network.main_speed == pytest.approx(kmh(130))
    assert (sc.speed.dv_self_max, sc.speed.dv_other_max) == (DV_SELF_MAX_PAPER,
                                                             DV_OTHER_MAX_PAPER)
    assert sc.speed.radius == 300.0 and sc.speed.period == 1.0


def test_combined_fleet():
    kinds = {k.name: k for k in COMBINED_FLEET.kinds}
    shares = dict(zip([k.name for k in COMBINED_FLEET.kinds], COMBINED_FLEET.shares, strict=True))
    assert sum(shares.values()) == pytest.approx(1.0)
    # Equal class shares: motorcycle, car, HGVs (fast + slow) one third each.
    assert shares["motorcycle"] == pytest.approx(1 / 3)
    assert shares["car"] == pytest.approx(1 / 3)
    hgv = [n for n, k in kinds.items() if k.mass == 20000.0]
    assert sum(shares[n] for n in hgv) == pytest.approx(1 / 3)
    # 30 % of HGVs limited to 60 km/h.
    slow = [n for n in hgv if kinds[n].v_max == pytest.approx(kmh(60))]
    assert len(slow) == 1
    assert shares[slow[0]] / sum(shares[n] for n in hgv) == pytest.approx(0.3)
    assert kinds["motorcycle"].mass == 300.0 and kinds["car"].mass == 2500.0
    # Classes with the combined boundaries: motorcycle I, car II, both HGVs III.
    rho = max_momentum(COMBINED_FLEET.masses, COMBINED_FLEET.v_max, kmh(130))
    assert MomentumClasses(COMBINED_ACCESS.class_boundaries).classify(rho).tolist() == [0, 1, 2, 2]


def test_combined_arrival_probability_validated():
    with pytest.raises(ValueError, match="arrival_probability"):
        CombinedScenario("X", True, True, arrival_probability=1.5)


# --- overtake study (paper Sec. III-C) -----------------------------------------------------------
def test_overtake_preset():
    sc = OvertakeScenario()
    assert sc.v_max == pytest.approx(kmh(130)) and sc.v_min == pytest.approx(kmh(60))
    assert sc.lanes == 2
    assert sc.speed.radius == 300.0 and sc.speed.period == 1.0
    assert (sc.speed.dv_self_max, sc.speed.dv_other_max) == (DV_SELF_MAX_PAPER,
                                                             DV_OTHER_MAX_PAPER)


def test_overtake_kinds():
    assert {n: k.mass for n, k in OVERTAKE_FOLLOWERS.items()} == {
        "motorcycle": 300.0, "car": 2500.0, "hgv": 20000.0
    }
    for k in OVERTAKE_FOLLOWERS.values():
        assert k.v_max >= kmh(130) - 1e-9  # the road limit binds
    lead = {n: (k.mass, s) for n, (k, s) in OVERTAKE_LEADERS.items()}
    assert lead["hgv"] == (20000.0, pytest.approx(kmh(60)))
    assert lead["motorcycle"] == (300.0, pytest.approx(kmh(60)))
    assert lead["stranded"] == (2500.0, 0.0)


# --- get_scenario -------------------------------------------------------------------------------
def test_get_scenario_unknown_study():
    with pytest.raises(ValueError, match=r"study must be one of \['access', 'combined'\]"):
        get_scenario("nope", "A")


def test_get_scenario_unknown_name():
    with pytest.raises(ValueError, match=r"scenario must be one of \['A', 'B', 'C'\]"):
        get_scenario("access", "D")
    with pytest.raises(ValueError, match=r"one of \['A', 'B', 'C', 'D', 'E', 'F'\] \(got 'G'\)"):
        get_scenario("combined", "G")


def test_presets_are_frozen_and_with_returns_a_copy():
    sc = COMBINED_SCENARIOS["A"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.duration = 1.0  # type: ignore[misc]
    short = sc.with_(duration=60.0)
    assert short.duration == 60.0 and sc.duration == 3600.0


# --- vehicle kinds -------------------------------------------------------------------------------
def test_kinds():
    assert (MOTORCYCLE.mass, CAR.mass, HGV.mass, STRANDED_CAR.mass) == (300.0, 2500.0, 20000.0,
                                                                         2500.0)
    assert STRANDED_CAR.v_max == 0.0
    assert set(KINDS) == {"motorcycle", "car", "hgv", "hgv_slow", "stranded"}


@pytest.mark.parametrize(
    ("alias", "kind"),
    [("pv", CAR), ("PV", CAR), ("passenger", CAR), ("truck", HGV), ("motorbike", MOTORCYCLE),
     ("Car", CAR), ("hgv", HGV), ("stranded", STRANDED_CAR)],
)
def test_get_kind_aliases(alias, kind):
    assert get_kind(alias) is kind


def test_get_kind_unknown():
    allowed = r"allowed: \['car', 'hgv', 'hgv_slow', 'motorcycle', 'stranded'\]"
    with pytest.raises(ValueError, match=r"bicycle.*" + allowed):
        get_kind("bicycle")


@pytest.mark.parametrize(
    ("field", "value"),
    [("mass", -1.0), ("mass", 0.0), ("mass", float("nan")), ("v_max", -1.0), ("length", 0.0),
     ("width", -2.0)],
)
def test_vehicle_kind_validation(field, value):
    args = {"name": "x", "mass": 1000.0, "v_max": 30.0, "length": 4.0, "width": 1.8,
            "color": (0, 0, 0)}
    args[field] = value
    with pytest.raises(ValueError, match=field):
        VehicleKind(**args)


def test_with_changes_a_copy():
    light = HGV.with_(mass=10000.0)
    assert light.mass == 10000.0 and HGV.mass == 20000.0 and light.length == HGV.length
    with pytest.raises(ValueError, match="mass"):
        HGV.with_(mass=-5.0)


# --- fleets --------------------------------------------------------------------------------------
def test_fleet_sample_frequencies_match_shares():
    rng = np.random.default_rng(12345)
    n = 60_000
    idx = COMBINED_FLEET.sample(rng, n)
    assert idx.shape == (n,)
    freq = np.bincount(idx, minlength=4) / n
    # 4 sigma of a binomial share (sigma <= sqrt(0.25/n) = 0.002).
    assert freq == pytest.approx(np.array(COMBINED_FLEET.shares), abs=0.008)


def test_fleet_sample_zero_share_never_drawn():
    fleet = Fleet((MOTORCYCLE, CAR, HGV), (0.0, 0.25, 0.75))
    idx = fleet.sample(np.random.default_rng(0), 20_000)
    counts = np.bincount(idx, minlength=3)
    assert counts[0] == 0
    assert counts[1] / 20_000 == pytest.approx(0.25, abs=0.015)


def test_fleet_sample_scalar_and_seeded():
    a = ACCESS_FLEET.sample(np.random.default_rng(3))
    assert type(a) is int and 0 <= a < 3
    x = ACCESS_FLEET.sample(np.random.default_rng(3), 50)
    y = ACCESS_FLEET.sample(np.random.default_rng(3), 50)
    assert np.array_equal(x, y)


def test_fleet_shares_must_sum_to_one():
    with pytest.raises(ValueError, match="sum to 1"):
        Fleet((MOTORCYCLE, CAR), (0.5, 0.6))
    with pytest.raises(ValueError, match="shares"):
        Fleet((MOTORCYCLE, CAR), (1.5, -0.5))
    with pytest.raises(ValueError, match="same"):
        Fleet((MOTORCYCLE, CAR), (1.0,))
    with pytest.raises(ValueError):
        Fleet((), ())


def test_equal_fleet():
    f = equal_fleet((MOTORCYCLE, CAR, HGV, STRANDED_CAR), name="four")
    assert f.shares == pytest.approx((0.25,) * 4) and f.name == "four"
    assert f.masses.tolist() == [300.0, 2500.0, 20000.0, 2500.0]


@pytest.mark.parametrize("kinds", [[], (), iter(())])
def test_equal_fleet_refuses_no_kinds(kinds):
    """An empty fleet is a one-line ValueError naming kinds, not a ZeroDivisionError."""
    with pytest.raises(ValueError, match=r"^kinds must hold at least 1 vehicle kind"):
        equal_fleet(kinds)
