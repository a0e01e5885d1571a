"""``momentum-access-v0`` and ``momentum-combined-v0``: a protected road behind an access gate.

Network: approach -> gate -> split -> main (protected) or alt (for refused vehicles). Each
control period (1 s) a vehicle asks for access with the scenario's Bernoulli probability; it
enters the approach on a free lane or waits, counted, in an entry queue (never dropped). At
the gate (``gate_position`` m before the split, or ``"spawn"``) the ergodic access controller
admits it to main or routes it to alt. On main, speed control and exposure apply.

The approach has two lanes by default: one IDM lane at 50 km/h carries only about 21 veh/min,
less than the 33 veh/min of the access study's high demand and the combined study's 24.
"""

from __future__ import annotations

import numpy as np
from highway_env import utils

from momentum_highway._validation import as_positive, as_scalar
from momentum_highway.envs.momentum_env import MomentumEnv
from momentum_highway.envs.momentum_road import MomentumRoad
from momentum_highway.envs.networks import (
    ALT,
    ALT_BEND,
    ALT_ROADS,
    APPROACH,
    LANE_WIDTH,
    MAIN,
    gate_network,
)
from momentum_highway.envs.observation import (
    SCENE_OBSERVATIONS,
    check_observation_config,
    env_name,
)
from momentum_highway.envs.rendering import draw_text_box
from momentum_highway.envs.vehicle import JAM_DISTANCE, MomentumVehicle
from momentum_highway.gate_process import GateProcess, run_streams
from momentum_highway.scenarios import (
    GATE_OVERRIDES,
    LANE_CHANGE_PARAMS,
    get_scenario,
    resolve_gate_setup,
)
from momentum_highway.speed_process import SpeedProcess
from momentum_highway.units import to_kmh


class GateEnv(MomentumEnv):
    """Shared machinery of the access and combined envs; every number comes from a preset.

    Level 1 (demand, entry queue, classes, the gate) is the engine-neutral
    [`GateProcess`][momentum_highway.gate_process.GateProcess]; this env adds what is highway-env's:
    placing vehicles, routing them, the fly-over and the overlay. The run seed given to
    ``reset`` is split into the demand, gate and engine streams, so another engine given the
    same seed sees the same arrivals.
    """

    controlled_roads = (MAIN,)
    road_names = {APPROACH: "approach", MAIN: "main", ALT_BEND: "alt_bend", ALT: "alt"}
    study: str = ""
    default_scenario = "A"

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        utils.update_config(config, {
            "scenario": None,  # preset name; None: the class default
            # None: from the preset (scenarios.py). Overrides in SI units:
            "gate_position": None,  # m before the split, or "spawn"
            "access_control": None,
            "speed_control": None,
            "arrival_probability": None,  # per control period
            "approach_lanes": None,
            "main_lanes": None,
            "dv_self_max": None,  # m/s
            "dv_other_max": None,  # m/s
            "radius": None,  # m
            "v_min": None,  # m/s
            "reference_veh_per_min": None,  # the gate's reference flow r
            # Robustness (scenarios.Robustness; None: the ideal case of the paper)
            "compliance": None,  # share of vehicles following v*, [0, 1]
            "advice_delay_s": None,  # s, a multiple of control_period
            "message_loss": None,  # probability a state report is lost, [0, 1)
            "mass_misreport": None,  # share of the heaviest kinds declaring a lighter mass
            "mass_misreport_factor": None,  # declared / true mass, (0, 1]
            "mass_noise": None,  # relative sigma of the masses the controllers see
            "speed_actuation": None,  # "target", "cap" or "hold" (momentum_highway.actuation)
            # Lane changes (scenarios.LANE_CHANGE_PARAMS): "native" or "matched", and
            # MOBIL's politeness, gain threshold, imposed-braking limit, decision delay
            "lane_change_model": None,
            **{key: None for key in LANE_CHANGE_PARAMS},
            "duration": None,  # s
            "observation": {"type": "MomentumGate"},
            "action": {"type": "DiscreteMetaAction"},
            "simulation_frequency": 5,
            "policy_frequency": 1,
            "screen_width": 1200,
            "screen_height": 300,
            "scaling": 2.8,
            "centering_position": [0.5, 0.5],
        })
        return config

    # --- configuration -------------------------------------------------------------------
    #: What the gate envs can observe: no vehicle is driven by an agent (every vehicle is an
    #: IDM/MOBIL MomentumVehicle behind the gate), so only the gate state and the scene.
    OBSERVATIONS: tuple[str, ...] = ("MomentumGate", *SCENE_OBSERVATIONS)

    def define_spaces(self) -> None:
        # At construction and at every reset: an observation or an agent these envs cannot
        # serve is refused in one line naming the key, not an AttributeError at reset.
        check_observation_config(
            self.config["observation"], self.OBSERVATIONS, env_name(self),
            "it observes from an ego vehicle, and the gate envs have none")
        if self.config["agent"] is not False:
            raise ValueError(f"agent must be False in {env_name(self)} (got "
                             f"{self.config['agent']!r}): no vehicle here follows an agent's "
                             "actions (every vehicle is IDM/MOBIL behind the access gate)")
        super().define_spaces()

    def _resolve(self) -> None:
        self._check_config()
        cfg = self.config
        overrides = {k: cfg[k] for k in GATE_OVERRIDES if cfg.get(k) is not None}
        duration = cfg["duration"]
        if duration is not None:
            duration = as_scalar("duration", duration, as_positive)
        # Only None means the class default: "" is a wrong name, refused as such.
        scenario = self.default_scenario if cfg["scenario"] is None else cfg["scenario"]
        setup = resolve_gate_setup(self.study, scenario, overrides, duration, warmup=0.0)
        self.setup = setup
        self.scenario = get_scenario(self.study, setup.scenario)
        self.network_cfg = setup.network
        self.access_cfg = setup.access
        self.fleet = setup.fleet
        self.arrival_probability = setup.arrival_probability
        self.access_enabled = setup.access_control
        self.speed_enabled = setup.speed_control
        self.dv_self_max = setup.speed.dv_self_max
        self.dv_other_max = setup.speed.dv_other_max
        self.radius = setup.speed.radius
        self.v_min = setup.v_min
        self.duration = setup.duration
        self.gate_x = setup.gate_x
        self.robustness = setup.robustness
        self.speed_actuation = setup.speed_actuation
        if cfg["control_period"] != setup.period:
            raise ValueError("control_period must equal the access controller's period "
                             f"({setup.period} s) (got {cfg['control_period']!r})")

    def expected_vehicles(self) -> float:
        """Twice the free-flow occupancy: arrivals per second x the time to cross the
        approach and the longer of main and alt (queues and crashes add some)."""
        net = self.network_cfg
        crossing = net.approach_length / net.approach_speed + max(
            net.main_length / net.main_speed, net.alt_length / net.alt_speed)
        return 2.0 * self.arrival_probability / self.setup.period * crossing + 2.0

    # --- scene -----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode of the preset (with the config's overrides).

        Parameters
        ----------
        seed : int, optional
            The run seed: split into the demand, gate and engine streams
            ([`run_streams`][momentum_highway.gate_process.run_streams]), so another engine
            given it sees the same arrivals. None: drawn from the env's generator.
        options : dict, optional
            gymnasium's reset options (passed on).

        Returns
        -------
        tuple
            ``(observation, info)``.

        Raises
        ------
        ValueError
            For a config value out of range (named; see
            [`resolve_gate_setup`][momentum_highway.scenarios.resolve_gate_setup]).
        """
        # The run seed feeds the gate process; without one, the env's generator draws it.
        self._run_seed = seed
        return super().reset(seed=seed, options=options)

    def _reset(self) -> None:
        self._resolve()
        seed = getattr(self, "_run_seed", None)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**63 - 1))
        self.run_seed = int(seed)
        self._reset_control()
        self.process = GateProcess(self.setup, self.run_seed)
        self.access = self.process.controller  # None with access control off
        self.classes = self.process.classes
        net = gate_network(self.network_cfg)
        self.road = MomentumRoad(network=net,
                                 np_random=np.random.default_rng(run_streams(seed).engine),
                                 record_history=self.config["show_trajectories"],
                                 fast_neighbours=self.config["fast_neighbours"])
        self.controlled_vehicles = []
        self.removed = 0
        self.last_decision: bool | None = None
        self._arrival_of: dict[int, int] = {}  # vid -> arrival tick
        # Lane changes completed on main: vid -> (last main lane, count).
        self._main_lanes: dict[int, tuple[int, int]] = {}
        self._control_tick()

    def _new_speed_process(self) -> SpeedProcess:
        # The run's report coins, as every engine draws them for this seed.
        return SpeedProcess.for_gate(self.setup, self.run_seed, log=True)

    @property
    def queue_length(self) -> int:
        """Arrivals waiting at the network entry."""
        return int(self.process.queue_length[0])

    def _on_control_tick(self) -> None:
        self._clear_finished()
        proc = self.process
        new = bool(proc.begin_tick()[0])
        if self.gate_x is None:
            # Gate at spawn: decide on this period's new request, before the approach.
            self._decide([proc.tick] if new else [])
        self._insert_from_queue()
        if self.gate_x is not None:
            at_gate = [v for v in self.road.vehicles
                       if v.lane_index[:2] == APPROACH and not v.gate_decided
                       and v.lane.local_coordinates(v.position)[0] >= self.gate_x]
            decisions = self._decide([v.arrival for v in at_gate])
            for v, ok in zip(at_gate, decisions, strict=True):
                self._route(v, ok)

    def _decide(self, arrivals: list[int]) -> list[bool]:
        """The gate process's one decision step of this tick."""
        admitted = self.process.decide_one_run(0, arrivals)
        if len(arrivals):
            self.last_decision = bool(admitted[-1])
        return [bool(a) for a in admitted]

    def _route(self, vehicle, admitted: bool) -> None:
        vehicle.gate_decided = True
        vehicle.admitted = admitted
        onward = [(*MAIN, None)] if admitted else [(*ALT_BEND, None), (*ALT, None)]
        vehicle.route = [vehicle.lane_index, *onward]
        if not admitted:
            # Lanes of alt cross those of main at the fork; alt is a fly-over (see networks.py),
            # located by route, since geometry alone is ambiguous where the roads meet.
            vehicle.flyover_from_x = self.network_cfg.approach_length
        self.tracker.records[vehicle.vid].route = "main" if admitted else "alt"

    def _lane_clearance(self, lane_index) -> float:
        lane = self.road.network.get_lane(lane_index)
        xs = [lane.local_coordinates(v.position)[0] - v.LENGTH / 2 for v in self.road.vehicles
              if v.lane_index == lane_index]
        return min(xs) if xs else np.inf

    def _insert_from_queue(self) -> None:
        proc = self.process
        speed = self.network_cfg.approach_speed
        lanes = [(*APPROACH, k) for k in range(self.network_cfg.approach_lanes)]
        clear = {ix: self._lane_clearance(ix) for ix in lanes}
        for arrival in proc.queued(0):
            kind = proc.kinds[proc.kind[0, arrival]]
            v0 = min(speed, kind.v_max)
            # Room for the new vehicle plus a 1 s gap at the entry speed.
            need = kind.length + JAM_DISTANCE + v0 * 1.0
            free = [ix for ix in lanes if clear[ix] >= need]
            if not free:
                break
            ix = max(free, key=lambda i: (clear[i], -i[2]))
            lane = self.road.network.get_lane(ix)
            v = MomentumVehicle(self.road, lane.position(kind.length / 2, 0), lane.heading_at(0),
                                v0, kind=kind, route=[ix])
            v.momentum_class = int(proc.arrival_class[0, arrival])
            v.arrival = int(arrival)
            v.compliant = bool(proc.compliant[0, arrival])
            v.seen_mass = float(proc.seen_mass[0, arrival])
            v.gate_decided = False
            for name, value in self.setup.lane_change.mobil.items():
                setattr(v, name, value)  # MOBIL overrides, on the instance
            if "LANE_CHANGE_DELAY" in self.setup.lane_change.mobil:
                # highway-env's initial timer phase, with the overridden delay
                v.timer = (np.sum(v.position) * np.pi) % v.LANE_CHANGE_DELAY
            self.road.vehicles.append(v)
            self.register_vehicle(v, "approach", v.momentum_class)
            self._arrival_of[v.vid] = v.arrival
            decision = int(proc.decision[0, arrival])
            if decision >= 0:
                self._route(v, bool(decision))
            clear[ix] = -np.inf  # one vehicle per lane and period
            proc.entered(0, 1)

    def _clear_finished(self) -> None:
        keep = []
        for v in self.road.vehicles:
            road = v.lane_index[:2]
            crashed_at = self._crash_times.get(v.vid)
            done = road in (MAIN, ALT) and v.gate_decided and (
                v.lane.local_coordinates(v.position)[0] >= v.lane.length - 1.0)
            if crashed_at is not None and self.time - crashed_at >= self.config["crash_removal_delay"]:
                done = True
            if done:
                self.tracker.leave(v.vid, self.time)
                self.removed += 1
            else:
                keep.append(v)
        self.road.vehicles = keep

    def controlled_road_code(self, vehicle) -> int | None:
        """0 for an admitted vehicle on main (the protected road), else None.

        Parameters
        ----------
        vehicle : MomentumVehicle
            A vehicle of the scene.

        Returns
        -------
        int or None
        """
        # Main and alt fork from the same point: geometry alone cannot tell, for the first
        # metres, which road a vehicle is on; its route can.
        if getattr(vehicle, "admitted", False) and vehicle.lane_index[:2] == MAIN:
            return 0
        return None

    def _after_frame(self) -> None:
        super()._after_frame()
        for v in self.road.vehicles:
            if v.lane_index[:2] == MAIN and getattr(v, "admitted", False):
                last, count = self._main_lanes.get(v.vid, (v.lane_index[2], 0))
                self._main_lanes[v.vid] = (v.lane_index[2], count + (v.lane_index[2] != last))
        for v in self.road.vehicles:
            if self.controlled_road_code(v) is not None:
                rec = self.tracker.records[v.vid]
                if rec.t_enter is None:
                    rec.t_enter = self.time

    def _control_tick(self) -> None:
        super()._control_tick()
        counts = {APPROACH: 0, ALT: 0}  # ALT: everything past the split but on main
        on_main = np.zeros(self.classes.n_classes, int)
        for v in self.road.vehicles:
            road = v.lane_index[:2]
            if self.controlled_road_code(v) is not None:
                on_main[v.momentum_class] += 1
            elif road == APPROACH:
                counts[APPROACH] += 1
            elif road in (MAIN, *ALT_ROADS):
                counts[ALT] += 1
        self.process.end_tick(on_main=on_main[None], on_approach=np.array([counts[APPROACH]]),
                              on_alt=np.array([counts[ALT]]),
                              risk_self=np.array([self.tick_risk[0]]),
                              risk_other=np.array([self.tick_risk[1]]))

    # --- results ------------------------------------------------------------------------------
    def history_arrays(self) -> dict[str, np.ndarray]:
        """Per-tick history (``engines.HISTORY_KEYS``): the gate process's and this env's."""
        return self.process.run_history(0)

    def vehicle_table(self) -> list[dict]:
        """One row per vehicle that asked for access and entered the network."""
        rows = []
        lost = dict(zip(self.tracker.records, self.speed_process.reports_lost(
            list(self.tracker.records)).tolist(), strict=True))
        for vid, r in self.tracker.records.items():
            rows.append({"vid": vid, "arrival": self._arrival_of[vid], "kind": r.kind,
                         "mass": r.mass, "class": r.momentum_class, "route": r.route,
                         "t_enter_main": r.t_enter, "t_exit_main": r.t_exit,
                         "travel_time_s": r.travel_time if r.route == "main" else None,
                         "risk_self": r.risk_self, "risk_other": r.risk_other,
                         "crashed": r.crashed,
                         "lane_changes": self._main_lanes.get(vid, (0, 0))[1],
                         "reports_lost": lost[vid]})
        return rows

    def gate_state(self) -> np.ndarray:
        proc = self.process
        last = [proc.last(k) for k in ("pi", "yhat", "e")]
        last = [0.0 if x is None else float(x) for x in last]
        on_main = proc.last("on_main")
        if on_main is None:
            on_main = np.zeros(self.classes.n_classes)
        return np.nan_to_num(np.array([*last, self.queue_length, *on_main], dtype=float))

    def _info(self, obs, action=None) -> dict:
        info = super()._info(obs, action)
        state = self.gate_state()
        info.update({"queue": self.queue_length, "vehicles": len(self.road.vehicles),
                     "pi": state[0], "yhat": state[1]})
        return info

    def _is_terminated(self) -> bool:
        return False

    def view_center(self) -> np.ndarray:
        # The approach on the left, the fork just left of centre, main and alt to the right.
        half = 0.5 * self.config["screen_width"] / self.config["scaling"]
        x = max(self.network_cfg.approach_length + 0.15 * half, half - 10.0)
        return np.array([x, np.float64(40.0) / self.config["scaling"]])  # road 40 px above centre

    def draw_overlay(self, surface) -> None:
        """Draw the gate line (green: last admitted, red: refused) and the controller's state.

        Parameters
        ----------
        surface : highway_env.envs.common.graphics.WorldSurface
            The viewer's surface.
        """
        import pygame

        if self.gate_x is not None:
            top = surface.pos2pix(self.gate_x, -LANE_WIDTH / 2)
            bottom = surface.pos2pix(self.gate_x, LANE_WIDTH * (self.network_cfg.approach_lanes - 0.5))
            color = {None: (250, 250, 250), True: (40, 200, 40), False: (230, 40, 40)}[
                self.last_decision]
            pygame.draw.line(surface, color, top, bottom, 4)
        from momentum_highway.envs.rendering import font

        label = font(20)
        net = self.network_cfg
        for text, (x, y) in (("approach", (net.approach_length * 0.35, -LANE_WIDTH * 2.6)),
                             ("gate", ((self.gate_x or 0.0) - 6, -LANE_WIDTH * 2.6)),
                             ("main (protected)", (net.approach_length + 120, -LANE_WIDTH * 2.6)),
                             ("alt", (net.approach_length + 90, LANE_WIDTH * 6.5))):
            if text == "gate" and self.gate_x is None:
                continue
            surface.blit(label.render(text, True, (250, 250, 250)), surface.pos2pix(x, y))
        ink = (20, 20, 20)
        st = self.gate_state()
        lines = [(f"t = {self.time:6.1f} s   access control "
                  f"{'ON' if self.access_enabled else 'OFF'}   speed control "
                  f"{'ON' if self.speed_enabled else 'OFF'}", ink)]
        if self.access_enabled:
            probs = self.access.probabilities(st[0])
            lines.append((f"pi = {st[0]:6.2f}   yhat = {st[1]:5.1f} veh/min  "
                          f"(r = {self.access_cfg.reference_veh_per_min:g})", ink))
            lines.append(("p(admit) " + "  ".join(
                f"{n}: {p:.2f}" for n, p in zip(self.classes.names, probs, strict=True)), ink))
        lines.append((f"queue {self.queue_length}   on main per class "
                      + " / ".join(str(int(x)) for x in st[4:]), ink))
        lines.append((f"crashes {self.crashes}   main limit "
                      f"{to_kmh(self.network_cfg.main_speed):.0f} km/h", ink))
        draw_text_box(surface, lines, anchor_bottom=True)


class AccessEnv(GateEnv):
    """The access case study (paper Sec. II-D); ``scenario`` in {"A", "B", "C"} (demand)."""

    study = "access"
    default_scenario = "C"


class CombinedEnv(GateEnv):
    """The combined study (paper Sec. IV); ``scenario`` in {"A", ..., "F"}."""

    study = "combined"
    default_scenario = "D"
