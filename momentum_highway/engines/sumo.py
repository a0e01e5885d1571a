"""``--engine sumo`` and ``--engine sumo-krauss``: Eclipse SUMO behind the engine contract.

The independent cross-check: the same presets, the same
[`GateProcess`][momentum_highway.gate_process.GateProcess] (demand, entry queue, classes, the
[`ErgodicAccessController`][momentum_highway.controllers.access.ErgodicAccessController]), the same
[`MomentumSpeedController`][momentum_highway.controllers.speed.MomentumSpeedController] and the same metrics
([`momentum_highway.metrics`][momentum_highway.metrics]) drive a different simulator. Only moving vehicles is SUMO's.

**Inputs from the preset, at run time.** Each run writes the network as plain ``.nod.xml`` /
``.edg.xml`` / ``.con.xml`` into a temporary folder and builds it with ``netconvert``
(`momentum_highway.engines.sumo_net`, which mirrors the highway engine's geometry), with
one vType per vehicle kind (length, width, maximum speed). The mass stays ours: SUMO's
``mass`` feeds only its emission models, so the controllers and metrics take it from the kind.

**Two car-following settings** (two engine names, one class):

* ``sumo``: SUMO's IDM with highway-env's parameters (accel 3, decel 5 m/s2, time gap 1.5 s,
  delta 4, bumper jam gap 5 m) and 0.2 s steps, highway-env's 5 Hz: a like-for-like check of
  the highway engine's traffic;
* ``sumo-krauss``: SUMO's default Krauss with its default LC2013 lane changing and the vClass
  defaults (motorcycle, passenger, truck), 1 s steps: the setting the paper's authors used.

Both use LC2013 (SUMO has no MOBIL) and a speed factor of exactly 1, so the road limit binds
as in the highway engine. ``MOMENTUM_SUMO_CF`` = ``idm`` or ``krauss`` overrides the setting
of ``sumo`` (for a quick check without a second engine name).

**Per control period (1 s)** the engine advances SUMO by one period, then, in the highway
engine's order: vehicles past the end of main leave the tracker; ``proc.begin_tick()``; the
gate at spawn decides; queued arrivals enter on a free approach lane (room for the vehicle, the
jam gap and 1 s at the entry speed, one per lane and period, as in the highway engine);
vehicles whose centre has passed the gate are decided by ``proc.decide`` and a refused one is
rerouted to alt (``vehicle.setRoute``); speed control and exposure run on the vehicles on
main; ``proc.end_tick``.

**Speed control follows ``speed_actuation``** ([`momentum_highway.actuation`][momentum_highway.actuation], SUMO's side
in `momentum_highway.engines.sumo_actuation`): ``cap`` sets the vehicle's speed factor so
that its desired speed, which SUMO also enforces as a bound, is ``v*``; ``hold`` commands ``v*`` with
``vehicle.setSpeed`` as the paper's authors do; ``target`` is ``cap`` with Krauss and, with the
IDM, drives a vehicle above its ``v*`` by the IDM's free approach (SUMO alone would stop it at
``v*``). Vehicles that follow no advice (robustness options) are released.

**State through subscriptions.** Each vehicle is subscribed at insertion to road, lane, lane
position and speed; once per period one ``vehicle.getAllSubscriptionResults()`` returns all
of them (no call per vehicle per quantity). Collisions come from one
``simulation.getCollisions()`` per SUMO step. Positions are converted to the highway engine's
convention: the centre of the body (SUMO reports the front bumper), so S_i and the gaps are
the same quantities.

**Surrogate safety measures, lane changes, trajectories: after every SUMO step** (0.2 s with
``sumo``, 1 s with ``sumo-krauss``), as the highway env's ``observe_frame`` and the batch
engine after every frame. The step's subscription results (read anyway, one call) feed
[`SafetyAccumulator`][momentum_highway.safety.SafetyAccumulator] (zones ``main`` and ``other``, ids the
vehicle table's ``vid``, lanes in highway-env's order, ``x`` the centre along the vehicle's
edge, length and mass per kind; ``GateEpisode.safety``), count the lane changes completed on
main (``lane_changes`` of the vehicle table) and, with ``trajectories=``, a
[`TrajectoryRecorder`][momentum_highway.trajectories.TrajectoryRecorder] (roads ``approach``/``main``/
``alt``; ``a`` is SUMO's acceleration over the step, ``heading`` from SUMO's angle; only
then are acceleration and angle subscribed too). The target lane is the lane: LC2013 without
``--lanechange.duration`` moves a vehicle across within one step. After the last tick SUMO
runs one more period, so the measures cover the same n_ticks periods as in the other engines.
Cost (combined A, IDM): about 0.35 ms per SUMO step, nearly all the accumulator's. With
``ssm_device=True`` every vType also carries SUMO's own SSM device (``has.ssm.device``, TTC
and DRAC at 3 s and 3 m/s^2), whose conflicts land in ``last_ssm_device`` for cross-checks
(``benchmarks/ssm_sumo_crosscheck.py --study``).

**libsumo runs one simulation per process.** A run closes any simulation left loaded in the
process before it starts and closes its own when it ends (even on error), so runs in
sequence in one process are independent; parallel runs go to the runner's worker processes
(process pool or Dask, one thread per worker). libsumo is the default; TraCI (a socket to a
SUMO child) is used when ``MOMENTUM_SUMO_GUI=1`` (``sumo-gui``, to watch a run) or
``MOMENTUM_SUMO_TRACI=1`` (``sumo`` over a socket).

Robustness options (``setup.robustness``) act as in every engine: mass errors at the gate
(the gate process), and compliance, advice delay, lost reports and seen masses in speed
control (the speed process, [`momentum_highway.speed_process`][momentum_highway.speed_process]).
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from momentum_highway.controllers.speed import MomentumSpeedController
from momentum_highway.engines.base import Engine, GateEpisode, OvertakeEpisode, vehicle_columns
from momentum_highway.engines.sumo_actuation import SumoActuator
from momentum_highway.engines.sumo_net import (
    ALT,
    APPROACH,
    CAR_FOLLOWING,
    HIGHWAY,
    MAIN,
    CarFollowing,
    build_net,
    gate_net_xml,
    highway_net_xml,
    sumo_binary,
    sumo_environ,
    vtypes_xml,
)
from momentum_highway.gate_process import GateProcess, engine_seed
from momentum_highway.metrics import ExposureTracker, exposure
from momentum_highway.safety import DRAC_THRESHOLD, TTC_THRESHOLD, SafetyAccumulator
from momentum_highway.scenarios import GateSetup, OvertakeScenario
from momentum_highway.speed_process import SpeedProcess
from momentum_highway.trajectories import TrajectoryRecorder
from momentum_highway.vehicles import OVERTAKE_FOLLOWERS, OVERTAKE_LEADERS, VehicleKind

__all__ = ["SumoEngine", "SumoKraussEngine", "read_ssm_conflicts", "sumo_session"]

_JAM_GAP = 5.0
"""highway-env's bumper-to-bumper jam gap (m), which the entry check of the highway engine
uses."""
SAFETY_ZONES: tuple[str, ...] = ("main", "other")
"""zones of the surrogate safety measures, as the highway engine's (envs/momentum_env.py)"""
_ROADS: tuple[str, ...] = (APPROACH, MAIN, ALT)
"""road codes of the gate network in the per-step arrays, and their trajectory-table names"""
_ROAD_CODE: dict[str, int] = {name: k for k, name in enumerate(_ROADS)}
_MAIN_CODE = _ROAD_CODE[MAIN]
SSM_DEVICE_RANGE = 300.0
"""SUMO's SSM device when ``ssm_device`` is on: TTC and DRAC with the thresholds of
``momentum_highway.safety`` (SUMO's defaults, 3 s and 3 m/s^2); range 300 m (SUMO's default 50 m
would miss a fast follower 3 s from a standing queue); no per-step trajectories."""


def _constants():
    import libsumo

    return libsumo.constants


def _vars(trajectories: bool = False) -> list[int]:
    """The subscription: road, lane, lane position, speed; with ``trajectories`` also the
    acceleration and the angle (only then: each variable costs per vehicle and step)."""
    c = _constants()
    out = [c.VAR_ROAD_ID, c.VAR_LANE_INDEX, c.VAR_LANEPOSITION, c.VAR_SPEED]
    return out + [c.VAR_ACCELERATION, c.VAR_ANGLE] if trajectories else out


def _flag(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() in ("1", "true", "yes", "on")


@contextmanager
def sumo_session(net: Path, additional: Path, step_length: float, seed: int, *,
                 gui: bool = False, traci: bool = False,
                 extra_args: Sequence[str] = ()) -> Iterator[Any]:
    """Start one SUMO simulation and yield its API module (libsumo, or traci for a socket).

    Any simulation still loaded in this process is closed first (libsumo holds one per
    process), and this one is closed on exit, whatever happens inside. Vehicles are never
    teleported, and collisions are reported with the vehicles going on.

    Parameters
    ----------
    net : pathlib.Path
        The ``.net.xml`` network.
    additional : pathlib.Path
        The additional file (the vTypes).
    step_length : float
        SUMO's step, s.
    seed : int
        SUMO's ``--seed``.
    gui : bool, default False
        Run ``sumo-gui`` (over TraCI), to watch the run.
    traci : bool, default False
        Use TraCI (a socket to a SUMO child) instead of libsumo.
    extra_args : sequence of str, default ()
        More SUMO options (e.g. the SSM device's).

    Yields
    ------
    module
        ``libsumo``, or ``traci`` with ``gui`` or ``traci``.
    """
    import libsumo

    if libsumo.simulation.isLoaded():
        libsumo.close()
    use_traci = gui or traci
    cmd = [sumo_binary("sumo-gui" if gui else "sumo"), "--net-file", str(net),
           "--additional-files", str(additional), "--step-length", repr(float(step_length)),
           "--seed", str(int(seed)),
           # Stuck vehicles are never teleported away; a jam stays a jam, as in the other
           # engines. Collisions are reported and the vehicles go on (counted, never hidden).
           "--time-to-teleport", "-1", "--collision.action", "warn",
           "--collision.mingap-factor", "0",
           "--no-step-log", "true", "--no-warnings", "true", "--duration-log.disable", "true",
           *extra_args]
    if gui:
        cmd += ["--start", "true", "--quit-on-end", "true"]
    if use_traci:
        import traci as sim

        # The child needs SUMO_HOME for its data files; set it for the child only.
        os.environ.setdefault("SUMO_HOME", sumo_environ()["SUMO_HOME"])
        label = f"momentum-{os.getpid()}"
        # Bound to this process: a SUMO whose client dies before connecting would wait forever.
        from momentum_highway.workers import die_with_this_process

        sim.start(die_with_this_process(cmd), label=label)
    else:
        sim = libsumo
        sim.start(cmd)
    try:
        yield sim
    finally:
        try:
            sim.close()
        except Exception:  # already closed (SUMO ended itself); nothing left to release
            pass


def read_ssm_conflicts(path: str | Path) -> dict[str, np.ndarray]:
    """The conflicts of a SUMO SSM-device output file, one entry per ``<conflict>``.

    Columns: ``ego``, ``foe`` (SUMO vehicle ids), ``begin``, ``end`` (s), ``min_ttc_s`` (s; inf
    where SUMO wrote none or "NA"), ``ttc_time`` (s), ``ttc_x``, ``ttc_y`` (m, network
    coordinates of the minimum TTC; NaN without one), ``max_drac`` (m/s^2; NaN for none/"NA").
    Every equipped vehicle logs its own encounters, so a pair of equipped vehicles usually
    appears twice (each as ego).

    Parameters
    ----------
    path : str or pathlib.Path
        The device's XML output (``--device.ssm.file``).

    Returns
    -------
    dict of str to numpy.ndarray
        The columns above, one entry per conflict (``ego``, ``foe`` strings, the rest floats).

    Raises
    ------
    OSError
        When the file cannot be read.
    xml.etree.ElementTree.ParseError
        When it is not XML.
    """
    def value(el, attr: str, missing: float) -> float:
        raw = None if el is None else el.get(attr)
        return missing if raw in (None, "", "NA") else float(raw)

    rows: dict[str, list] = {k: [] for k in ("ego", "foe", "begin", "end", "min_ttc_s",
                                             "ttc_time", "ttc_x", "ttc_y", "max_drac")}
    for c in ET.parse(Path(path)).getroot().iter("conflict"):
        ttc, drac = c.find("minTTC"), c.find("maxDRAC")
        pos = (ttc.get("position") if ttc is not None else None) or ""
        xy = [float(p) for p in pos.split(",")[:2]] if "," in pos else [np.nan, np.nan]
        rows["ego"].append(c.get("ego"))
        rows["foe"].append(c.get("foe"))
        rows["begin"].append(float(c.get("begin")))
        rows["end"].append(float(c.get("end")))
        rows["min_ttc_s"].append(value(ttc, "value", np.inf))
        rows["ttc_time"].append(value(ttc, "time", np.nan))
        rows["ttc_x"].append(xy[0])
        rows["ttc_y"].append(xy[1])
        rows["max_drac"].append(value(drac, "value", np.nan))
    return {k: np.array(v, dtype=str if k in ("ego", "foe") else float)
            for k, v in rows.items()}


def _kind_on_road(kind: VehicleKind, road_limit: float) -> float:
    return min(kind.v_max, road_limit)


class _Vehicle:
    __slots__ = ("vid", "num", "arrival", "kind", "cls", "length", "decided", "compliant",
                 "seen_mass", "cap", "top", "exited")

    def __init__(self, num: int, arrival: int, kind: VehicleKind, cls: int, compliant: bool,
                 seen_mass: float, top: float) -> None:
        self.vid = f"v{num}"
        self.num = num
        self.arrival = arrival
        self.kind = kind
        self.cls = cls
        self.length = float(kind.length)
        self.decided = False
        self.compliant = compliant
        self.seen_mass = seen_mass
        self.cap: float | None = None
        self.top = top
        self.exited = False


def _heading(angle_deg: np.ndarray) -> np.ndarray:
    """SUMO's angle (degrees clockwise from north, y up) as highway-env's heading (rad from
    +x, y down, so that a positive heading turns right, as alt does)."""
    r = np.radians(angle_deg)
    return np.arctan2(-np.cos(r), np.sin(r))


class _GateFrames:
    """After every SUMO step of a gate run: SSMs, lane changes on main, trajectories.

    Fed with the step's ``getAllSubscriptionResults()`` (the engine reads it anyway), turned
    into arrays with one pass per quantity, so the cost per step is a few list passes and one
    [`update_vehicles`][momentum_highway.safety.SafetyAccumulator.update_vehicles]. Ids are the vehicle
    numbers (``vid`` of the vehicle table); lanes in highway-env's order (0 = leftmost: SUMO
    counts from the right); ``x`` is the centre along the vehicle's edge (front bumper minus
    half the length, so just after entering an edge it is negative, the rear still on the
    previous one); zone 0 = main, 1 = approach and alt.

    **Target lane = lane**: SUMO's LC2013 without ``--lanechange.duration`` (the engine sets
    none) moves a vehicle to the next lane within one step, so no vehicle is ever between two
    lanes and there is no target lane to pass on.
    """

    def __init__(self, c: Any, kinds: Sequence[VehicleKind], n_lanes: Mapping[str, int],
                 dt: float, trajectories: bool) -> None:
        self.dt = float(dt)
        self.vars = (c.VAR_ROAD_ID, c.VAR_LANE_INDEX, c.VAR_LANEPOSITION, c.VAR_SPEED,
                     c.VAR_ACCELERATION, c.VAR_ANGLE)
        self.n_lanes = np.array([n_lanes[r] for r in _ROADS], np.int64)
        self.k_mass = np.array([k.mass for k in kinds], float)
        self.k_len = np.array([k.length for k in kinds], float)
        self.k_names = np.array([k.name for k in kinds], str)
        self.kind_index = {k.name: i for i, k in enumerate(kinds)}
        self.safety = SafetyAccumulator(SAFETY_ZONES)
        self.recorder = TrajectoryRecorder() if trajectories else None
        self.num_of: dict[str, int] = {}
        # Per vehicle number (grown as vehicles enter): kind, last road code and lane, count.
        self.kind = np.zeros(0, np.int64)
        self.last_road = np.zeros(0, np.int64)
        self.last_lane = np.zeros(0, np.int64)
        self.lane_changes = np.zeros(0, np.int64)

    def add(self, vid: str, num: int, kind: VehicleKind) -> None:
        self.num_of[vid] = num
        if num >= self.kind.size:
            pad = max(64, self.kind.size)
            self.kind = np.concatenate([self.kind, np.zeros(pad, np.int64)])
            self.last_road = np.concatenate([self.last_road, np.full(pad, -1, np.int64)])
            self.last_lane = np.concatenate([self.last_lane, np.full(pad, -1, np.int64)])
            self.lane_changes = np.concatenate([self.lane_changes, np.zeros(pad, np.int64)])
        self.kind[num] = self.kind_index[kind.name]

    def observe(self, t: float, state: Mapping[str, Mapping[int, Any]]) -> None:
        road_v, lane_v, pos_v, v_v, acc_v, ang_v = self.vars
        vals = list(state.values())
        n = len(vals)
        # A pending vehicle (not inserted yet) has road "": code -1, dropped.
        code = np.fromiter((_ROAD_CODE.get(d[road_v], -1) for d in vals), np.int64, n)
        keep = code >= 0
        num = np.fromiter((self.num_of[k] for k in state), np.int64, n)
        lane = np.fromiter((d[lane_v] for d in vals), np.int64, n)
        pos = np.fromiter((d[pos_v] for d in vals), float, n)
        v = np.fromiter((d[v_v] for d in vals), float, n)
        if not keep.all():
            code, num, lane, pos, v = code[keep], num[keep], lane[keep], pos[keep], v[keep]
        lane = self.n_lanes[code] - 1 - lane
        kind = self.kind[num]
        length = self.k_len[kind]
        mass = self.k_mass[kind]
        x = pos - length / 2
        self.safety.update_vehicles(t, self.dt, num, code, lane, x, v, mass, length,
                                    zone=np.where(code == _MAIN_CODE, 0, 1))
        # A lane change completed on main: on main at the last step and now, another lane.
        # (Entering main from the approach keeps the lane index: not a change.)
        changed = ((code == _MAIN_CODE) & (self.last_road[num] == _MAIN_CODE)
                   & (self.last_lane[num] != lane))
        self.lane_changes[num[changed]] += 1
        self.last_road[num] = code
        self.last_lane[num] = lane
        if self.recorder is not None:
            acc = np.fromiter((d[acc_v] for d in vals), float, n)
            ang = np.fromiter((d[ang_v] for d in vals), float, n)
            if not keep.all():
                acc, ang = acc[keep], ang[keep]
            self.recorder.record(t, num, self.k_names[kind], mass, np.asarray(_ROADS)[code],
                                 lane, x, v, acc, _heading(ang), length=length)

    def safety_arrays(self) -> dict[str, np.ndarray]:
        out = {f"veh_{k}": v for k, v in self.safety.vehicle_table().items()}
        out.update({f"event_{k}": v for k, v in self.safety.events().items()})
        return out


class SumoEngine(Engine):
    """Eclipse SUMO (libsumo in process; TraCI for sumo-gui); see the module docstring.

    Parameters
    ----------
    car_following : str, optional
        ``"idm"`` (highway-env's IDM parameters) or ``"krauss"`` (SUMO's defaults); None:
        ``MOMENTUM_SUMO_CF`` (for ``SumoEngine`` itself only), else the class default
        (``idm``; ``krauss`` for
        [`SumoKraussEngine`][momentum_highway.engines.sumo.SumoKraussEngine]).
    gui : bool, optional
        Run ``sumo-gui`` to watch the runs; None reads ``MOMENTUM_SUMO_GUI``.
    traci : bool, optional
        Use TraCI instead of libsumo; None reads ``MOMENTUM_SUMO_TRACI``.
    record : bool, default False
        Keep a per-tick log of the last gate run (``last_log``).
    ssm_device : bool, default False
        Equip every vehicle with SUMO's own SSM device (a cross-check of our measures, off
        by default: it costs SUMO time) and keep its conflicts of the last run in
        ``last_ssm_device``.

    Raises
    ------
    ValueError
        For an unknown car-following model.
    """

    name = "sumo"
    default_car_following = "idm"
    traffic = True
    batch_size = 1
    records_trajectories = True
    supports_overtake = True
    overtake_trajectories = True
    #: libsumo holds one simulation per process: runs in parallel need worker processes with
    #: one thread each (the runner checks it for Dask workers)
    one_run_per_process: ClassVar[bool] = True

    def __init__(self, car_following: str | None = None, *, gui: bool | None = None,
                 traci: bool | None = None, record: bool = False,
                 ssm_device: bool = False) -> None:
        cf = car_following or (os.environ.get("MOMENTUM_SUMO_CF") if type(self) is SumoEngine
                               else None) or self.default_car_following
        if cf not in CAR_FOLLOWING:
            raise ValueError(f"car_following must be one of {sorted(CAR_FOLLOWING)} "
                             f"(got {cf!r}; MOMENTUM_SUMO_CF)")
        self.car_following: CarFollowing = CAR_FOLLOWING[cf]
        self._gui = gui
        self._traci = traci
        #: with ``record``, each gate run leaves ``last_log``: one row per vehicle in SUMO per
        #: control tick (``t``, ``vid``, ``road``, ``speed``, ``cap``: the speed cap in force,
        #: NaN before the first), for checks and plots; off by default (it costs memory)
        self.record = bool(record)
        self.last_log: dict[str, np.ndarray] | None = None
        #: with ``ssm_device``, the conflicts SUMO's SSM device logged in the last run (gate or
        #: overtake), as [`read_ssm_conflicts`][momentum_highway.engines.sumo.read_ssm_conflicts] returns them
        self.ssm_device = bool(ssm_device)
        self.last_ssm_device: dict[str, np.ndarray] | None = None

    @property
    def gui(self) -> bool:
        """Whether runs open ``sumo-gui`` (the ``gui`` given, else ``MOMENTUM_SUMO_GUI``)."""
        return _flag("MOMENTUM_SUMO_GUI") if self._gui is None else bool(self._gui)

    @property
    def traci(self) -> bool:
        """Whether runs use TraCI (the ``traci`` given, else ``MOMENTUM_SUMO_TRACI``)."""
        return _flag("MOMENTUM_SUMO_TRACI") if self._traci is None else bool(self._traci)

    # --------------------------------------------------------------------------- plumbing
    @contextmanager
    def _simulation(self, net_xml: Mapping[str, str], kinds, seed: int,
                    vtype: Mapping[str, float] | None = None) -> Iterator[Any]:
        folder = Path(tempfile.mkdtemp(prefix="momentum-sumo-"))
        try:
            net = build_net(net_xml, folder)
            types = folder / "types.add.xml"
            ssm_out = folder / "ssm.xml"
            extra: list[str] = []
            params = None
            if self.ssm_device:
                # Equipped through the vType (every kind), measured with SUMO's thresholds.
                params = {"has.ssm.device": "true"}
                extra = ["--device.ssm.measures", "TTC DRAC",
                         "--device.ssm.thresholds", f"{TTC_THRESHOLD!r} {DRAC_THRESHOLD!r}",
                         "--device.ssm.range", repr(SSM_DEVICE_RANGE),
                         "--device.ssm.trajectories", "false",
                         "--device.ssm.file", str(ssm_out)]
            types.write_text(vtypes_xml(kinds, self.car_following, params, vtype))
            # SUMO's --seed is a signed 32-bit int; the engine stream gives 32 bits.
            sumo_seed = engine_seed(seed) % (2**31 - 1)
            self.last_ssm_device = None
            with sumo_session(net, types, self.car_following.step_length, sumo_seed,
                              gui=self.gui, traci=self.traci, extra_args=extra) as sim:
                yield sim
            if self.ssm_device:  # SUMO writes the file when the simulation closes
                self.last_ssm_device = read_ssm_conflicts(ssm_out)
        finally:
            shutil.rmtree(folder, ignore_errors=True)

    def _steps_per_period(self, period: float) -> int:
        steps = period / self.car_following.step_length
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise ValueError(f"the control period ({period} s) must be a multiple of the SUMO "
                             f"step ({self.car_following.step_length} s)")
        return int(round(steps))

    @staticmethod
    def _advance(sim, steps: int, crashed: dict[str, str],
                 frames: _GateFrames | None = None,
                 actuator: SumoActuator | None = None) -> dict[str, Any] | None:
        """``steps`` SUMO steps; every vehicle in a collision is recorded with its lane.

        With ``frames``, the subscription results are read after every step and fed to it
        and to ``actuator``; the last step's are returned (None without ``frames``).
        """
        state = None
        speed_var = _constants().VAR_SPEED
        for _ in range(steps):
            sim.simulationStep()
            for col in sim.simulation.getCollisions():
                crashed.setdefault(col.collider, col.lane)
                crashed.setdefault(col.victim, col.lane)
            if frames is not None:
                state = sim.vehicle.getAllSubscriptionResults()
                frames.observe(sim.simulation.getTime(), state)
                if actuator is not None:
                    actuator.after_step(state, speed_var)
        return state

    # --------------------------------------------------------------------------- gate study
    def _check_gate(self, setup: GateSetup) -> None:
        """The gate must be far enough before the split to catch a vehicle still on the approach.

        Vehicles are decided at the first control tick at which their centre has passed the
        gate; until the next tick a vehicle moves up to one period at the approach limit, and
        it must still be on the approach then (its front before the split) to be rerouted.
        """
        if setup.gate_x is None:
            return
        longest = max(k.length for k in setup.fleet.kinds)
        need = setup.network.approach_speed * setup.period + longest / 2
        if setup.gate_position < need:
            raise ValueError(
                f"gate_position must be >= {need:.1f} m before the split for the {self.name} "
                f"engine (one control period at the approach limit plus half the longest "
                f"vehicle), or 'spawn' (got {setup.gate_position!r})")

    def run_gate(self, setup: GateSetup, seed: int, *,
                 trajectories: str | Path | None = None) -> GateEpisode:
        """One gate run. The surrogate safety measures are always streamed (``safety``).

        Parameters
        ----------
        setup : GateSetup
            The run in preset terms.
        seed : int
            The run seed (SUMO's own seed comes from its engine stream).
        trajectories : str or pathlib.Path, optional
            A ``.npz`` path for the run's trajectory table
            ([`momentum_highway.trajectories`][momentum_highway.trajectories], roads
            ``approach``/``main``/``alt``, every SUMO step).

        Returns
        -------
        GateEpisode

        Raises
        ------
        ValueError
            For a gate too close to the split to reroute a vehicle (it must be at least one
            control period at the approach limit plus half the longest vehicle before it, or
            at spawn), or a control period that is not a whole number of SUMO steps.
        """
        self._check_gate(setup)
        steps = self._steps_per_period(setup.period)
        c = _constants()
        net_cfg = setup.network
        proc = GateProcess(setup, seed)
        speed = SpeedProcess.for_gate(setup, seed)
        tracker = ExposureTracker(setup.speed.dv_self_max, setup.speed.dv_other_max)
        n_app = int(net_cfg.approach_lanes)
        main_len = float(net_cfg.main_length)
        gate_x = setup.gate_x
        vehicles: dict[str, _Vehicle] = {}
        active: dict[str, _Vehicle] = {}  # in SUMO (inserted or pending), not yet gone
        crashed: dict[str, str] = {}
        lane_of: dict[str, int] = {}  # approach lane (highway order) each vehicle entered on
        log: list[tuple] | None = [] if self.record else None
        n_classes = proc.n_classes
        period = setup.period
        v_var, road_var, lane_var, pos_var = (c.VAR_SPEED, c.VAR_ROAD_ID, c.VAR_LANE_INDEX,
                                              c.VAR_LANEPOSITION)

        # Lanes per edge as gate_net_xml builds them (main and alt have at least the approach's).
        n_lanes = {APPROACH: n_app, MAIN: max(int(net_cfg.main_lanes), n_app),
                   ALT: max(int(net_cfg.alt_lanes), n_app)}
        frames = _GateFrames(c, setup.fleet.kinds, n_lanes, self.car_following.step_length,
                             trajectories is not None)
        sub_vars = _vars(trajectories is not None)

        with self._simulation(gate_net_xml(net_cfg), setup.fleet.kinds, seed,
                              {**setup.lane_change.lc2013, **setup.sumo_vtype}) as sim:
            sim.route.add("r_main", [APPROACH, MAIN])
            sim.route.add("r_alt", [APPROACH, ALT])
            lengths: dict[str, float] = {}
            actuator = SumoActuator(sim, setup.speed_actuation, self.car_following.model,
                                    self.car_following.step_length, lengths)
            for tick in range(proc.n_ticks):
                stepped = (self._advance(sim, steps, crashed, frames, actuator) if tick > 0
                           else None)
                t = tick * period
                state = (stepped if stepped is not None
                         else sim.vehicle.getAllSubscriptionResults())
                # 1. vehicles gone, or past the end of main (the highway engine's exit rule:
                #    the centre within 1 m of main's end), leave the tracker at this tick.
                for vid in list(active):
                    veh = active[vid]
                    s = state.get(vid)
                    gone = s is None  # arrived (a pending vehicle has a result, road "")
                    past = (s is not None and s[road_var] == MAIN
                            and s[pos_var] - veh.length / 2 >= main_len - 1.0)
                    if gone or past:
                        tracker.leave(vid, t)
                        veh.exited = True
                        del active[vid]
                        actuator.forget(vid)
                # 2. the gate process's tick; at spawn, the new request is decided now.
                new = bool(proc.begin_tick()[0])
                if gate_x is None:
                    proc.decide_one_run(0, [proc.tick] if new else [])
                # 3. queued arrivals enter on a free approach lane (highway lane order: 0 left).
                pending = set(sim.simulation.getPendingVehicles())
                clear = [math.inf] * n_app
                for vid in active:
                    s = state.get(vid)
                    if vid in pending:
                        clear[lane_of[vid]] = -math.inf  # still waiting to be inserted
                    elif s is not None and s[road_var] == APPROACH:
                        h = n_app - 1 - int(s[lane_var])
                        clear[h] = min(clear[h], s[pos_var] - vehicles[vid].length)
                for arrival in proc.queued(0):
                    kind = proc.kinds[proc.kind[0, arrival]]
                    v0 = min(net_cfg.approach_speed, kind.v_max)
                    need = kind.length + _JAM_GAP + v0 * 1.0
                    free = [h for h in range(n_app) if clear[h] >= need]
                    if not free:
                        break
                    h = max(free, key=lambda i: (clear[i], -i))
                    num = len(vehicles)
                    veh = _Vehicle(num, int(arrival), kind, int(proc.arrival_class[0, arrival]),
                                   bool(proc.compliant[0, arrival]),
                                   float(proc.seen_mass[0, arrival]),
                                   _kind_on_road(kind, net_cfg.main_speed))
                    decision = int(proc.decision[0, arrival])
                    route = "r_alt" if decision == 0 else "r_main"
                    # SUMO inserts it at the end of the next step, standing at departPos
                    # then; the highway engine places it now, with its rear at the entry. A
                    # front at length + v0 * step is where that vehicle is after one step.
                    depart_pos = kind.length + v0 * self.car_following.step_length
                    sim.vehicle.add(veh.vid, route, typeID=kind.name, depart="now",
                                    departLane=str(n_app - 1 - h), departPos=repr(depart_pos),
                                    departSpeed=repr(float(v0)))
                    sim.vehicle.subscribe(veh.vid, sub_vars)
                    frames.add(veh.vid, num, kind)
                    lengths[veh.vid] = veh.length
                    lane_of[veh.vid] = h
                    vehicles[veh.vid] = active[veh.vid] = veh
                    tracker.register(veh.vid, kind.name, kind.mass, veh.cls,
                                     "approach" if decision < 0 else
                                     ("main" if decision else "alt"))
                    veh.decided = decision >= 0
                    clear[h] = -math.inf  # one vehicle per lane and period
                    proc.entered(0, 1)
                # 4. the gate: vehicles whose centre has passed it, in order of entry.
                if gate_x is not None:
                    at_gate = []
                    for vid, veh in active.items():
                        s = state.get(vid)
                        if veh.decided or s is None or not s[road_var]:
                            continue
                        if s[road_var] != APPROACH:
                            raise RuntimeError(f"{vid} left the approach undecided")
                        if s[pos_var] - veh.length / 2 >= gate_x:
                            at_gate.append(veh)
                    admitted = proc.decide_one_run(0, [v.arrival for v in at_gate])
                    for veh, ok in zip(at_gate, admitted, strict=True):
                        veh.decided = True
                        tracker.records[veh.vid].route = "main" if ok else "alt"
                        if not ok:
                            sim.vehicle.setRoute(veh.vid, [APPROACH, ALT])
                # 5. vehicles on main (centre past the split): speed control and exposure.
                on_main = [vid for vid in active
                           if (s := state.get(vid)) is not None and s[road_var] == MAIN
                           and s[pos_var] - active[vid].length / 2 >= 0.0]
                counts = np.zeros(n_classes, np.int64)
                tick_risk = (0.0, 0.0)
                vs = [active[vid] for vid in on_main]
                x = np.array([state[vid][pos_var] - v.length / 2
                              for vid, v in zip(on_main, vs, strict=True)], dtype=float)
                v = np.array([state[vid][v_var] for vid in on_main], dtype=float)
                for veh, xi, vi in zip(vs, x, v, strict=True):
                    rec = tracker.records[veh.vid]
                    if rec.t_enter is None:
                        # The centre crossed the split between ticks: interpolate back.
                        rec.t_enter = t - min(period, xi / max(vi, 1e-3))
                # Level 2 every tick, with or without vehicles (the advice in transit ages).
                out = speed.step(np.ones(len(vs), bool), [veh.num for veh in vs], x,
                                 np.zeros(len(vs), int), v, [veh.kind.mass for veh in vs],
                                 [veh.top for veh in vs],
                                 seen_mass=[veh.seen_mass for veh in vs],
                                 compliant=[veh.compliant for veh in vs],
                                 key=[veh.arrival for veh in vs])
                if on_main:
                    if setup.speed_control:
                        # The v* each vehicle follows (NaN: none), applied as actuated.
                        for veh, ref, vi in zip(vs, out.actuated.tolist(), v.tolist(),
                                                strict=True):
                            actuator.advise(veh.vid, ref, net_cfg.main_speed, vi)
                            veh.cap = None if math.isnan(ref) else ref
                    tick_risk = tracker.update(t, period, on_main, np.ones(len(vs), bool),
                                               out.dv_self, out.dv_other)
                    np.add.at(counts, [veh.cls for veh in vs], 1)
                if log is not None:
                    for vid, veh in active.items():
                        s = state.get(vid)
                        if s is not None and s[road_var]:
                            log.append((t, veh.num, s[road_var], float(s[v_var]),
                                        np.nan if veh.cap is None else veh.cap))
                on_app = sum(1 for vid in active
                             if vid in pending or ((s := state.get(vid)) is not None
                                                   and (s[road_var] == APPROACH
                                                        or (s[road_var] == MAIN
                                                            and vid not in on_main))))
                on_alt = sum(1 for vid in active
                             if (s := state.get(vid)) is not None and s[road_var] == ALT)
                proc.end_tick(on_main=counts[None], on_approach=np.array([on_app]),
                              on_alt=np.array([on_alt]), risk_self=np.array([tick_risk[0]]),
                              risk_other=np.array([tick_risk[1]]))
            # The last tick's decisions are driven for one period, as the highway and batch
            # engines simulate after every tick: the measures and the trajectories cover
            # n_ticks periods there too, and a vehicle entering at the last tick is on the road.
            self._advance(sim, steps, crashed, frames, actuator)

        rows = []
        n_main_crash = 0
        for vid, veh in vehicles.items():
            rec = tracker.records[vid]
            lane = crashed.get(vid)
            if lane is not None and lane.startswith(f"{MAIN}_"):
                n_main_crash += 1
            rows.append({"vid": veh.num, "arrival": veh.arrival, "kind": veh.kind.name,
                         "mass": veh.kind.mass, "class": veh.cls, "route": rec.route,
                         "t_enter_main": rec.t_enter, "t_exit_main": rec.t_exit,
                         "travel_time_s": rec.travel_time if rec.route == "main" else None,
                         "risk_self": rec.risk_self, "risk_other": rec.risk_other,
                         "crashed": lane is not None,
                         "lane_changes": int(frames.lane_changes[veh.num]),
                         "reports_lost": int(speed.reports_lost([veh.num])[0])})
        n_crash = sum(1 for vid in crashed if vid in vehicles)
        if log is not None:
            cols = list(zip(*log, strict=True)) if log else [(), (), (), (), ()]
            self.last_log = {"t": np.array(cols[0], float), "vid": np.array(cols[1], np.int64),
                             "road": np.array(cols[2], str), "speed": np.array(cols[3], float),
                             "cap": np.array(cols[4], float)}
        if trajectories is not None and frames.recorder is not None:
            frames.recorder.save(trajectories)
        return GateEpisode(history=proc.run_history(0), vehicles=vehicle_columns(rows),
                           crashes=n_crash, crashes_on_main=n_main_crash, period=period,
                           engine=self.name, safety=frames.safety_arrays())

    # --------------------------------------------------------------------------- overtake
    def run_overtake(self, scenario: OvertakeScenario, seed: int, *,
                     video: str | Path | None = None,
                     trajectories: str | Path | None = None) -> OvertakeEpisode:
        """One overtake scene. The summary's surrogate safety measures per role are streamed
        every step.

        Parameters
        ----------
        scenario : OvertakeScenario
            The scene.
        seed : int
            The scene's seed.
        video : str or pathlib.Path, optional
            Not supported: a warning says no video is written (watch a run with
            ``MOMENTUM_SUMO_GUI=1``).
        trajectories : str or pathlib.Path, optional
            A ``.npz`` path for its trajectory table (road ``highway``, ids 0 = follower,
            1 = leader, every SUMO step).

        Returns
        -------
        OvertakeEpisode

        Raises
        ------
        ValueError
            For fewer than two lanes, or a control period that is not a whole number of SUMO
            steps.
        """
        if video:
            warnings.warn(f"the {self.name} engine records no video (watch a run with "
                          "MOMENTUM_SUMO_GUI=1); no video written", stacklevel=2)
        c = _constants()
        steps = self._steps_per_period(scenario.speed.period)
        dt = self.car_following.step_length
        lanes = int(scenario.lanes)
        if lanes < 2:
            raise ValueError(f"lanes must be an integer >= 2 to overtake (got {lanes!r})")
        lead_kind, lead_speed = OVERTAKE_LEADERS[scenario.leader]
        fol_kind = OVERTAKE_FOLLOWERS[scenario.follower]
        v_follow = min(fol_kind.v_max, scenario.v_max)
        # The highway engine's start: the leader enters the radius 5 s after the start.
        gap = scenario.speed.radius + (v_follow - lead_speed) * 5.0
        x_f = 50.0
        x_l = x_f + gap
        speed = SpeedProcess(MomentumSpeedController.from_config(scenario.speed),
                             enabled=scenario.speed_control, v_min=scenario.v_min,
                             actuation=scenario.speed_actuation)
        tracker = ExposureTracker(scenario.speed.dv_self_max, scenario.speed.dv_other_max)
        # The leader's kind may share a name with the follower's (an HGV behind an HGV).
        lead_type = lead_kind.with_(name=f"leader_{lead_kind.name}")
        fol_type = fol_kind.with_(name=f"follower_{fol_kind.name}")
        trace: dict[str, list[float]] = {k: [] for k in (
            "t", "speed", "reference_speed", "dv_self", "dv_other", "gap", "lane",
            "leader_speed")}
        crashed: dict[str, str] = {}
        masses = np.array([fol_kind.mass, lead_kind.mass])
        tops = np.array([min(fol_kind.v_max, scenario.v_max), min(lead_kind.v_max,
                                                                   scenario.v_max)])
        lengths = np.array([fol_kind.length, lead_kind.length])
        ref = float(tops[0])
        ds_now = do_now = 0.0
        safety = SafetyAccumulator(("all",))
        recorder = TrajectoryRecorder() if trajectories is not None else None
        ids = np.array([0, 1])
        kind_names = np.array([fol_kind.name, lead_kind.name])
        with self._simulation(highway_net_xml(scenario.road_length, lanes, scenario.v_max),
                              (fol_type, lead_type), seed) as sim:
            sim.route.add("r", [HIGHWAY])
            # SUMO lane 0 is the right lane: the leader keeps right, the follower starts left.
            sim.vehicle.add("leader", "r", typeID=lead_type.name, depart="now", departLane="0",
                            departPos=repr(x_l + lead_kind.length / 2),
                            departSpeed=repr(float(lead_speed)))
            sim.vehicle.add("follower", "r", typeID=fol_type.name, depart="now",
                            departLane=str(lanes - 1), departPos=repr(x_f + fol_kind.length / 2),
                            departSpeed=repr(float(v_follow)))
            sim.vehicle.setLaneChangeMode("leader", 0)  # the leader never changes lanes
            if lead_kind.v_max <= 0:
                sim.vehicle.setSpeed("leader", 0.0)  # stranded: held standing
            for vid in ("follower", "leader"):
                sim.vehicle.subscribe(vid, _vars(recorder is not None))
            tracker.register("follower", fol_kind.name, fol_kind.mass, -1, "follower")
            tracker.register("leader", lead_kind.name, lead_kind.mass, -1, "leader")
            actuator = SumoActuator(sim, scenario.speed_actuation, self.car_following.model,
                                    dt, {"follower": float(fol_kind.length),
                                         "leader": float(lead_kind.length)})
            sim.simulationStep()  # insert both (SUMO inserts at the next step)
            t0 = sim.simulation.getTime()
            n_frames = int(round(scenario.duration / dt))
            for frame in range(n_frames + 1):
                if frame > 0:
                    self._advance(sim, 1, crashed)
                t = sim.simulation.getTime() - t0
                state = sim.vehicle.getAllSubscriptionResults()
                if "follower" not in state or "leader" not in state:
                    break  # one of them left the road
                if frame > 0:
                    actuator.after_step(state, c.VAR_SPEED)
                x = np.array([state[v][c.VAR_LANEPOSITION] for v in ("follower", "leader")])
                x = x - lengths / 2
                v = np.array([state[v][c.VAR_SPEED] for v in ("follower", "leader")])
                road = np.zeros(2, int)
                lane = np.array([lanes - 1 - int(state[v][c.VAR_LANE_INDEX])
                                 for v in ("follower", "leader")])
                if frame > 0:  # after a SUMO step (frame 0 is the start, before any)
                    safety.update_vehicles(t, dt, ids, road, lane, x, v, masses, lengths)
                    if recorder is not None:
                        recorder.record(t, ids, kind_names, masses, HIGHWAY, lane, x, v,
                                        [state[k][c.VAR_ACCELERATION]
                                         for k in ("follower", "leader")],
                                        _heading(np.array([state[k][c.VAR_ANGLE]
                                                           for k in ("follower", "leader")])),
                                        length=lengths)
                ds, do = exposure(x, road, v, masses, scenario.speed.radius)
                ds_now, do_now = float(ds[0]), float(do[0])
                if frame % steps == 0:  # the control clock: speed control and risk
                    out = speed.step(np.ones(2, bool), ids, x, road, v, masses, tops)
                    ref = float(out.reference[0])
                    if scenario.speed_control:
                        actuator.advise("follower", ref, scenario.v_max, float(v[0]))
                        if lead_kind.v_max > 0:
                            actuator.advise("leader", float(out.reference[1]), scenario.v_max,
                                            float(v[1]))
                    tracker.update(t, scenario.speed.period, ["follower", "leader"],
                                   np.ones(2, bool), out.dv_self, out.dv_other)
                trace["t"].append(t)
                trace["speed"].append(float(v[0]))
                trace["reference_speed"].append(ref)
                trace["dv_self"].append(ds_now)
                trace["dv_other"].append(do_now)
                trace["gap"].append(float(x[1] - x[0]))
                trace["lane"].append(float(lane[0]))
                trace["leader_speed"].append(float(v[1]))
                if "follower" in crashed or x[0] > scenario.road_length - 50.0:
                    break
        if recorder is not None:
            recorder.save(trajectories)
        rec = tracker.records["follower"]
        arrays = {k: np.asarray(val, dtype=float) for k, val in trace.items()}
        overtaken = bool(arrays["gap"].size and arrays["gap"][-1] < -20.0)
        params = {"radius": float(scenario.speed.radius),
                  "dv_self_max": float(scenario.speed.dv_self_max),
                  "dv_other_max": float(scenario.speed.dv_other_max),
                  "v_max": float(scenario.v_max), "v_min": float(scenario.v_min)}
        return OvertakeEpisode(trace=arrays, params=params, risk_self=float(rec.risk_self),
                               risk_other=float(rec.risk_other), overtaken=overtaken,
                               crashed="follower" in crashed, engine=self.name,
                               extra={"car_following": self.car_following.name,
                                      **_overtake_safety(safety)})


def _overtake_safety(acc: SafetyAccumulator) -> dict[str, float | int | None]:
    """The overtake summary's measures per role (as ``OvertakeEnv.safety_summary``)."""
    table = acc.vehicle_table()
    out: dict[str, float | int | None] = {}
    for role, vid in (("follower", 0), ("leader", 1)):
        row = np.nonzero(table["id"] == vid)[0]
        if row.size == 0:
            out.update({f"min_ttc_{role}_s": None, f"max_drac_{role}": None,
                        f"tet_{role}_s": None, f"conflicts_{role}": None})
            continue
        k = int(row[0])
        ttc, drac = float(table["min_ttc_s_all"][k]), float(table["max_drac_all"][k])
        out[f"min_ttc_{role}_s"] = ttc if np.isfinite(ttc) else None
        out[f"max_drac_{role}"] = drac if np.isfinite(drac) else None
        out[f"tet_{role}_s"] = float(table["tet_s_all"][k])
        out[f"conflicts_{role}"] = int(table["conflicts_all"][k])
    return out


class SumoKraussEngine(SumoEngine):
    """``--engine sumo-krauss``: SUMO's default Krauss and LC2013 (the authors' setting)."""

    name = "sumo-krauss"
    default_car_following = "krauss"
    # The capabilities are SumoEngine's: the same simulator, another car-following model.
