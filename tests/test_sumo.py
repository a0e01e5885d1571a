"""The SUMO engine, on real SUMO (the ``sumo`` extra): short runs of each study."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("libsumo")
pytest.importorskip("sumo")

from momentum_highway.cli import main  # noqa: E402
from momentum_highway.engines import HISTORY_KEYS, VEHICLE_KEYS, get_engine  # noqa: E402
from momentum_highway.engines.sumo import SumoEngine, sumo_session  # noqa: E402
from momentum_highway.engines.sumo_net import (  # noqa: E402
    CAR_FOLLOWING,
    build_net,
    gate_net_xml,
    idm_parameters,
    vtypes_xml,
)
from momentum_highway.experiments.overtake import (  # noqa: E402
    expected_reference_speed,
    run_overtake,
)
from momentum_highway.experiments.runner import load_records  # noqa: E402
from momentum_highway.experiments.summaries import safety_scalars  # noqa: E402
from momentum_highway.safety import measures_from_trajectories  # noqa: E402
from momentum_highway.scenarios import resolve_gate_setup  # noqa: E402
from momentum_highway.trajectories import TRAJECTORY_KEYS, load_trajectories  # noqa: E402
from momentum_highway.units import kmh  # noqa: E402


@pytest.fixture(scope="module")
def combined_d():
    """Combined D (both controls) for 240 s on SUMO's IDM, v* as a hard cap, with the per-tick
    log."""
    engine = SumoEngine(record=True)
    episode = engine.run_gate(resolve_gate_setup("combined", "D", {"speed_actuation": "cap"},
                                                 duration=240.0), 5)
    return episode, engine.last_log


# ---------------------------------------------------------------- inputs


def test_network_is_built_from_the_preset(tmp_path):
    import sumolib

    setup = resolve_gate_setup("combined", "A")
    net = sumolib.net.readNet(str(build_net(gate_net_xml(setup.network), tmp_path)))
    cfg = setup.network
    edges = {e.getID(): e for e in net.getEdges()}
    assert set(edges) == {"approach", "main", "alt"}
    for name, length, lanes, speed in (
            ("approach", cfg.approach_length, cfg.approach_lanes, cfg.approach_speed),
            ("main", cfg.main_length, max(cfg.main_lanes, cfg.approach_lanes), cfg.main_speed),
            ("alt", cfg.alt_length, max(cfg.alt_lanes, cfg.approach_lanes), cfg.alt_speed)):
        assert edges[name].getLength() == pytest.approx(length, abs=0.01)
        assert edges[name].getLaneNumber() == lanes
        assert edges[name].getSpeed() == pytest.approx(speed, abs=0.01)
    # Approach lane k continues into main's and alt's lane k counted from the left.
    links = sorted((lane.getIndex(), c.getToLane().getID())
                   for lane in edges["approach"].getLanes() for c in lane.getOutgoing())
    assert links == [(0, "alt_0"), (0, "main_1"), (1, "alt_1"), (1, "main_2")]


def test_one_vtype_per_kind_with_highway_envs_idm():
    from momentum_highway.envs.vehicle import IDM_CONSTANTS

    setup = resolve_gate_setup("combined", "A")
    root = ET.fromstring(vtypes_xml(setup.fleet.kinds, CAR_FOLLOWING["idm"]))
    types = {t.get("id"): t for t in root.iter("vType")}
    assert set(types) == {k.name for k in setup.fleet.kinds}
    for kind in setup.fleet.kinds:
        t = types[kind.name]
        assert float(t.get("length")) == kind.length
        assert float(t.get("maxSpeed")) == pytest.approx(kind.v_max)
        assert t.get("carFollowModel") == "IDM"
        # The pinned constants, not IDMVehicle's attributes: an IntersectionEnv made earlier
        # in the same process has rewritten those (COMFORT_ACC_MAX 6, COMFORT_ACC_MIN -3).
        assert float(t.get("tau")) == IDM_CONSTANTS["TIME_WANTED"] == 1.5
        assert float(t.get("accel")) == IDM_CONSTANTS["COMFORT_ACC_MAX"] == 3.0
        assert float(t.get("decel")) == -IDM_CONSTANTS["COMFORT_ACC_MIN"] == 5.0
        assert "mass" not in t.attrib  # the mass is ours, not SUMO's
    assert idm_parameters()["delta"] == IDM_CONSTANTS["DELTA"] == 4.0
    krauss = ET.fromstring(vtypes_xml(setup.fleet.kinds, CAR_FOLLOWING["krauss"]))
    assert {t.get("carFollowModel") for t in krauss.iter("vType")} == {"Krauss"}
    assert all("tau" not in t.attrib for t in krauss.iter("vType"))  # SUMO's defaults


def test_sumo_vtype_overrides_reach_every_vtype():
    """sumo_accel / sumo_decel / sumo_speed_dev (the authors' vType values) win over the
    defaults of both settings; the IDM's emergencyDecel stays at least the decel."""
    from momentum_highway.scenarios import user_overrides

    setup = resolve_gate_setup("combined", "D", overrides=user_overrides(
        {"sumo_accel": 2, "sumo_decel": 7.5, "sumo_speed_dev": 0.1}))
    assert setup.sumo_vtype == {"accel": 2.0, "decel": 7.5, "speedDev": 0.1}
    for cf in ("krauss", "idm"):
        root = ET.fromstring(vtypes_xml(setup.fleet.kinds, CAR_FOLLOWING[cf], None,
                                        setup.sumo_vtype))
        for t in root.iter("vType"):
            assert (t.get("accel"), t.get("decel"), t.get("speedDev")) == ("2.0", "7.5", "0.1")
            if cf == "idm":
                assert float(t.get("emergencyDecel")) == 7.5  # above the IDM's ACC_MAX 6
    assert resolve_gate_setup("combined", "D").sumo_vtype == {}
    with pytest.raises(ValueError, match=r"sumo_decel must be in \(0.0, 20.0\]"):
        resolve_gate_setup("combined", "D", overrides={"sumo_decel": 0.0})


# ---------------------------------------------------------------- the gate study


def test_vehicles_spawn_and_the_gate_admits_and_refuses(combined_d):
    episode, _ = combined_d
    h, v = episode.history, episode.vehicles
    assert set(HISTORY_KEYS) <= set(h) and set(VEHICLE_KEYS) <= set(v)
    assert len(v["vid"]) > 50  # 0.4 veh/s for 240 s, minus the entry queue
    assert h["on_main"].sum(axis=1).max() > 0 and h["on_alt"].max() > 0
    routes = set(v["route"].tolist())
    assert {"main", "alt"} <= routes
    assert h["admitted"].sum() < h["requests"].sum()  # some refused
    # Class III (HGVs) is admitted least (logistic (0.01, 0.98, 1, 3)).
    req, adm = h["requests"].sum(axis=0), h["admitted"].sum(axis=0)
    assert adm[2] / req[2] < adm[0] / req[0]
    assert episode.crashes == 0


def test_refused_vehicles_drive_on_alt_and_admitted_on_main(combined_d):
    episode, log = combined_d
    v = episode.vehicles
    roads = {}
    for vid, road in zip(log["vid"].tolist(), log["road"].tolist(), strict=True):
        roads.setdefault(vid, set()).add(road)
    refused = v["vid"][v["route"] == "alt"]
    admitted = v["vid"][v["route"] == "main"]
    assert refused.size and admitted.size
    on_alt = [vid for vid in refused.tolist() if "alt" in roads.get(vid, ())]
    assert len(on_alt) >= 0.8 * refused.size  # the last ones may still be on the approach
    assert not any("main" in roads.get(vid, ()) for vid in refused.tolist())
    assert not any("alt" in roads.get(vid, ()) for vid in admitted.tolist())
    # Travel time on main only for admitted vehicles, and about 800 m at <= 130 km/h.
    tt = v["travel_time_s"][v["route"] == "main"]
    tt = tt[np.isfinite(tt)]
    assert tt.size and tt.min() >= 800.0 / kmh(130) - 1.0
    assert np.all(np.isnan(v["travel_time_s"][v["route"] == "alt"]))


def test_vehicles_on_main_follow_the_caps(combined_d):
    _, log = combined_d
    on_main = (log["road"] == "main") & np.isfinite(log["cap"])
    assert on_main.sum() > 100
    assert np.nanmin(log["cap"][on_main]) < kmh(100)  # speed control did cap someone
    # A cap in force for three periods is respected: braking from 130 km/h to the lowest v*
    # (a motorcycle behind a 60 km/h HGV: 16.67 + 6.54 = 23.2 m/s) at the IDM's decel of
    # 5 m/s2 takes 2.6 s (the IDM's own braking, up to 6 m/s2, only shortens it); 0.05 m/s.
    caps: dict[int, list[float]] = {}
    held = []
    for vid, road, speed, cap in zip(log["vid"].tolist(), log["road"].tolist(),
                                     log["speed"].tolist(), log["cap"].tolist(), strict=True):
        if road != "main" or not np.isfinite(cap):
            continue
        seen = caps.setdefault(vid, [])
        if seen[-3:] == [cap, cap, cap]:
            held.append(speed - cap)
        seen.append(cap)
    assert len(held) > 100
    assert max(held) <= 0.05


def test_arrivals_equal_the_other_engines_for_one_seed():
    setup = resolve_gate_setup("access", "C", duration=200.0)
    sumo = get_engine("sumo").run_gate(setup, 11)
    gate = get_engine("gate").run_gate(setup, 11)
    np.testing.assert_array_equal(sumo.history["arrivals"], gate.history["arrivals"])
    assert sumo.history["arrivals"].sum() > 50
    # Each SUMO vehicle has the kind the gate engine drew for its arrival tick.
    kind_of = dict(zip(gate.vehicles["arrival"].tolist(), gate.vehicles["kind"].tolist(),
                       strict=True))
    assert all(kind_of[a] == k for a, k in zip(sumo.vehicles["arrival"].tolist(),
                                               sumo.vehicles["kind"].tolist(), strict=True))
    short = resolve_gate_setup("combined", "C", duration=40.0, warmup=0.0)
    highway = get_engine("highway").run_gate(short, 11)
    np.testing.assert_array_equal(get_engine("sumo-krauss").run_gate(short, 11)
                                  .history["arrivals"], highway.history["arrivals"])


def test_two_runs_in_one_process_are_identical_and_close_what_was_left_open(tmp_path):
    import libsumo

    setup = resolve_gate_setup("combined", "B", duration=120.0)
    engine = get_engine("sumo-krauss")  # Krauss draws from SUMO's generator (dawdling)
    # A simulation left open in this process is closed by the next run.
    net = build_net(gate_net_xml(setup.network), tmp_path)
    (tmp_path / "t.add.xml").write_text(vtypes_xml(setup.fleet.kinds, CAR_FOLLOWING["krauss"]))
    libsumo.start(["sumo", "-n", str(net), "-a", str(tmp_path / "t.add.xml"),
                   "--no-step-log", "true"])
    first = engine.run_gate(setup, 3)
    assert not libsumo.simulation.isLoaded()
    second = engine.run_gate(setup, 3)
    for key in ("requests", "admitted", "on_main", "risk_self"):
        np.testing.assert_array_equal(first.history[key], second.history[key])
    for key in ("arrival", "t_enter_main", "travel_time_s", "risk_self"):
        np.testing.assert_array_equal(first.vehicles[key], second.vehicles[key])
    other = engine.run_gate(setup, 4)
    assert not np.array_equal(first.history["arrivals"], other.history["arrivals"])


def test_traci_socket_gives_the_libsumo_result():
    setup = resolve_gate_setup("combined", "D", duration=60.0, warmup=0.0)
    in_process = SumoEngine(traci=False).run_gate(setup, 2)
    socket = SumoEngine(traci=True).run_gate(setup, 2)
    for key in ("admitted", "on_main", "risk_self"):
        np.testing.assert_array_equal(in_process.history[key], socket.history[key])


def test_no_compliance_is_no_speed_control():
    # Robustness: with compliance 0 nobody follows v*, so D is C, vehicle for vehicle.
    d = get_engine("sumo").run_gate(
        resolve_gate_setup("combined", "D", {"compliance": 0.0}, duration=150.0), 8)
    c = get_engine("sumo").run_gate(resolve_gate_setup("combined", "C", duration=150.0), 8)
    np.testing.assert_allclose(d.vehicles["risk_self"], c.vehicles["risk_self"])
    np.testing.assert_allclose(d.vehicles["travel_time_s"], c.vehicles["travel_time_s"])
    full = get_engine("sumo").run_gate(resolve_gate_setup("combined", "D", duration=150.0), 8)
    assert np.nansum(full.vehicles["risk_self"]) < np.nansum(c.vehicles["risk_self"])


def test_bad_input_is_refused_early():
    with pytest.raises(ValueError, match="gate_position"):
        get_engine("sumo").run_gate(
            resolve_gate_setup("access", "A", {"gate_position": 5.0}, duration=10.0,
                               warmup=0.0), 0)
    with pytest.raises(ValueError, match="car_following"):
        SumoEngine("wiedemann")


def test_missing_sumo_names_the_extra():
    code = ("import sys; sys.modules['libsumo'] = None\n"
            "from momentum_highway.engines import EngineUnavailable, get_engine\n"
            "get_engine('gate')\n"
            "try:\n    get_engine('sumo')\nexcept EngineUnavailable as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert "momentum-highway[sumo]" in out and "libsumo" in out


def test_session_closes_on_error(tmp_path):
    import libsumo

    setup = resolve_gate_setup("combined", "A")
    net = build_net(gate_net_xml(setup.network), tmp_path)
    types = tmp_path / "t.add.xml"
    types.write_text(vtypes_xml(setup.fleet.kinds, CAR_FOLLOWING["idm"]))
    with pytest.raises(RuntimeError, match="inside"), sumo_session(net, types, 1.0, 0) as sim:
        sim.simulationStep()
        raise RuntimeError("inside")
    assert not libsumo.simulation.isLoaded()


# ---------------------------------------------------------------- SSMs, trajectories, lane changes


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Combined D for 240 s on SUMO's IDM, with its trajectory table."""
    path = tmp_path_factory.mktemp("traj") / "run.npz"
    episode = SumoEngine().run_gate(resolve_gate_setup("combined", "D", duration=240.0), 5,
                                    trajectories=path)
    return episode, load_trajectories(path, as_frame=False)


def test_safety_measures_stream_into_the_series(recorded):
    episode, _ = recorded
    series = episode.series()
    assert {"ssm_veh_id", "ssm_veh_time_s_main", "ssm_veh_min_ttc_s_main",
            "ssm_event_follower"} <= set(series)
    # Every vehicle the measures saw is a vehicle of the run (ids are the table's vid).
    assert set(series["ssm_veh_id"].tolist()) <= set(series["veh_vid"].tolist())
    scalars = safety_scalars(series, ["I", "II", "III"])
    assert scalars["ssm_vehicle_hours"] > 0
    assert scalars["ssm_net_vehicle_hours"] > scalars["ssm_vehicle_hours"]  # approach, alt


def test_trajectories_are_recorded_every_step(recorded):
    episode, table = recorded
    assert list(table) == list(TRAJECTORY_KEYS)
    assert set(np.unique(table["road"]).tolist()) <= {"approach", "main", "alt"}
    assert set(episode.vehicles["vid"].tolist()) <= set(table["id"].tolist())
    assert np.allclose(np.diff(np.unique(table["t"])), 0.2)  # every SUMO step
    main_rows = table["road"] == "main"
    assert table["lane"][main_rows].min() >= 0 and np.all(table["target_lane"] == table["lane"])
    assert np.all(np.abs(table["heading"][main_rows]) < 1e-9)  # main runs straight east
    assert np.all(table["heading"][table["road"] == "alt"] > 0)  # alt bends to the right
    # The table holds what the engine streamed: the same measures computed from it.
    acc = measures_from_trajectories(table, {"main": "main"}, zones=("main", "other"), dt=0.2)
    again = acc.vehicle_table()
    np.testing.assert_array_equal(again["id"], episode.safety["veh_id"])
    for key in ("time_s_main", "tet_s_main", "inj_self_s_main", "time_s_other"):
        np.testing.assert_allclose(again[key], episode.safety[f"veh_{key}"])


def test_lane_changes_on_main_are_counted(recorded):
    episode, table = recorded
    lc = episode.vehicles["lane_changes"]
    assert lc.dtype.kind == "i" and lc.size == episode.vehicles["vid"].size and lc.min() >= 0
    assert lc.sum() > 0
    # The same count from the trajectory table: a lane index change between two steps on main.
    order = np.lexsort((table["t"], table["id"]))
    vid, road, lane = table["id"][order], table["road"][order], table["lane"][order]
    change = ((vid[1:] == vid[:-1]) & (road[1:] == "main") & (road[:-1] == "main")
              & (lane[1:] != lane[:-1]))
    counts = dict(zip(*np.unique(vid[1:][change], return_counts=True), strict=True))
    assert lc.tolist() == [int(counts.get(v, 0)) for v in episode.vehicles["vid"].tolist()]


def test_sumo_ssm_device_agrees_with_our_conflicts():
    # Krauss (1 s steps) on combined A: the device and our measures flag the same pairs.
    engine = SumoEngine("krauss", ssm_device=True)
    episode = engine.run_gate(resolve_gate_setup("combined", "A", duration=600.0), 11)
    dev, ev = engine.last_ssm_device, episode.safety
    assert dev is not None and ev is not None
    assert SumoEngine("krauss").ssm_device is False
    ours = {frozenset((f"v{f}", f"v{ld}")) for f, ld, hit in zip(
        ev["event_follower"], ev["event_leader"], ev["event_drac_conflict"], strict=True) if hit}
    theirs = {frozenset(p) for p, d in zip(zip(dev["ego"], dev["foe"], strict=True),
                                           dev["max_drac"], strict=True) if d > 3.0}
    assert ours and ours == theirs


def test_overtake_records_trajectories_and_safety(tmp_path):
    path = tmp_path / "overtake.npz"
    result = run_overtake("motorcycle", "hgv", True, engine="sumo", seed=0, trajectories=path)
    table = load_trajectories(path, as_frame=False)
    assert list(table) == list(TRAJECTORY_KEYS) and set(table["id"].tolist()) == {0, 1}
    assert set(table["road"].tolist()) == {"highway"}
    assert "min_ttc_follower_s" in result["summary"] and "conflicts_leader" in result["summary"]


# ---------------------------------------------------------------- the studies through the CLI


def test_combined_and_access_on_sumo_through_the_cli(tmp_path):
    out = tmp_path / "combined"
    # Two worker processes: libsumo holds one simulation per process.
    assert main(["combined", "--engine", "sumo", "--scenarios", "A,D", "--runs", "2",
                 "--duration", "200", "--jobs", "2", "--no-frame", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["engine"] == "sumo" and summary["n_ok"] == 4
    a, d = summary["scenarios"]["A"], summary["scenarios"]["D"]
    assert d["risk_self"] < a["risk_self"]
    assert (out / "runs.csv").exists() and (out / "manifest.json").exists()
    records = load_records(out)
    assert {r["engine"] for r in records} == {"sumo"}
    access = tmp_path / "access"
    assert main(["access", "--engine", "sumo-krauss", "--scenarios", "C", "--runs", "1",
                 "--duration", "200", "--jobs", "1", "--no-frame", "--out", str(access)]) == 0
    share = json.loads((access / "summary.json").read_text())["scenarios"]["C"]
    assert share["admitted_share"]["I"] > share["admitted_share"]["III"]


def test_overtake_runs_on_sumo(tmp_path):
    result = run_overtake("hgv", "car", True, engine="sumo", seed=0)
    s, trace = result["summary"], result["trace"]
    assert s["engine"] == "sumo" and s["overtaken"] and not s["crashed"]
    params = {"dv_self_max": kmh(23.19), "dv_other_max": kmh(30.86), "v_max": kmh(130),
              "v_min": kmh(60)}
    plateau = expected_reference_speed("hgv", "car", params)
    assert s["speed_alongside_kmh"] == pytest.approx(plateau * 3.6, abs=1.0)
    assert trace["speed"].max() <= kmh(130) + 0.01
    with pytest.warns(UserWarning, match="no video"):
        run_overtake("stranded", "motorcycle", True, engine="sumo-krauss",
                     video=Path(tempfile.gettempdir()) / "unused.mp4")
    out = tmp_path / "overtake"
    assert main(["overtake", "--engine", "sumo", "--leader", "motorcycle", "--follower", "hgv",
                 "--no-video", "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["overtaken"] is True


def test_fleet_overrides_set_the_authors_masses_and_lengths_in_every_engine():
    """mass_<kind> / vehicle_length (the authors' route file: 200 / 2000 / 40000 kg, 1 m)
    reach the vTypes, the batch engine's vehicles and the speed controller's masses; the slow
    HGVs follow mass_hgv; the momentum classes stay those of the paper's fleet."""
    from momentum_highway.engines import get_engine
    from momentum_highway.scenarios import user_overrides

    authors = {"mass_motorcycle": 200, "mass_car": 2000, "mass_hgv": 40000, "vehicle_length": 1}
    setup = resolve_gate_setup("combined", "D", overrides=user_overrides(authors),
                               duration=120.0, warmup=0.0)
    assert [(k.name, k.mass, k.length) for k in setup.fleet.kinds] == [
        ("motorcycle", 200.0, 1.0), ("car", 2000.0, 1.0), ("hgv", 40000.0, 1.0),
        ("hgv_slow", 40000.0, 1.0)]
    assert setup.fleet.shares == resolve_gate_setup("combined", "D").fleet.shares
    root = ET.fromstring(vtypes_xml(setup.fleet.kinds, CAR_FOLLOWING["krauss"], None))
    assert {t.get("length") for t in root.iter("vType")} == {"1.0"}
    episode = get_engine("batch").run_gate(setup, seed=3)
    masses = set(np.asarray(episode.vehicles["mass"]).tolist())
    assert masses and masses <= {200.0, 2000.0, 40000.0}
    kind_class = dict(zip(episode.vehicles["kind"].tolist(),
                          np.asarray(episode.vehicles["class"]).tolist(), strict=True))
    assert kind_class == {"motorcycle": 0, "car": 1, "hgv": 2, "hgv_slow": 2}
    with pytest.raises(ValueError, match=r"mass_hgv must be in \[1.0, 1000000.0\]"):
        resolve_gate_setup("combined", "D", overrides={"mass_hgv": 0.0})
    with pytest.raises(ValueError, match=r"vehicle_length must be in \[0.1, 30.0\]"):
        resolve_gate_setup("combined", "D", overrides={"vehicle_length": 40.0})
