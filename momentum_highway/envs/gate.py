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

from momentum_highway._validation import check_choice, check_in_range
from momentum_highway.controllers.access import ErgodicAccessController
from momentum_highway.envs.common import MomentumEnv
from momentum_highway.envs.rendering import draw_text_box
from momentum_highway.envs.road import MomentumRoad
from momentum_highway.envs.roads import (
    ALT,
    ALT_BEND,
    ALT_ROADS,
    APPROACH,
    LANE_WIDTH,
    MAIN,
    gate_network,
)
from momentum_highway.envs.vehicle import JAM_DISTANCE, MomentumVehicle
from momentum_highway.physics import MomentumClasses
from momentum_highway.scenarios import ACCESS_SCENARIOS, COMBINED_SCENARIOS
from momentum_highway.units import to_kmh


class GateEnv(MomentumEnv):
    """Shared machinery of the access and combined envs; presets come from ``scenarios``."""

    controlled_roads = (MAIN,)
    presets: dict = {}

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        utils.update_config(config, {
            "scenario": None,  # preset name; None: the class default
            "gate_position": 30.0,  # m before the split, or "spawn"
            "access_control": None,  # None: from the preset
            "speed_control": None,
            "arrival_probability": None,  # per control period; None: from the preset
            "approach_lanes": None,
            "main_lanes": None,
            "duration": None,  # s; None: from the preset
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
    default_scenario = "A"

    def _resolve(self) -> None:
        cfg = self.config
        name = cfg["scenario"] or self.default_scenario
        check_choice("scenario", name, self.presets)
        preset = self.presets[name]
        self.scenario = preset
        self.network_cfg = preset.network
        for key in ("approach_lanes", "main_lanes"):
            if cfg[key] is not None:
                self.network_cfg = self.network_cfg.with_(**{key: int(cfg[key])})
        self.access_cfg = preset.access
        self.fleet = preset.fleet
        self.arrival_probability = check_in_range(
            "arrival_probability",
            preset.arrival_probability if cfg["arrival_probability"] is None
            else cfg["arrival_probability"], 0.0, 1.0)
        self.access_enabled = bool(self._preset_flag(preset, "access_control"))
        self.speed_enabled = bool(self._preset_flag(preset, "speed_control"))
        cfg["speed_control"] = self.speed_enabled
        if cfg["duration"] is None:
            cfg["duration"] = float(preset.duration)
        gate = cfg["gate_position"]
        if gate != "spawn":
            check_in_range("gate_position", gate, 0.0, self.network_cfg.approach_length)
        self.gate_x = None if gate == "spawn" else self.network_cfg.approach_length - float(gate)
        if cfg["control_period"] != self.access_cfg.period:
            raise ValueError("control_period must equal the access controller's period "
                             f"({self.access_cfg.period} s)")

    def _preset_flag(self, preset, key: str) -> bool:
        value = self.config[key]
        return getattr(preset, key) if value is None else value

    # --- scene -----------------------------------------------------------------------------
    def _reset(self) -> None:
        self._resolve()
        self._reset_control()
        net = gate_network(self.network_cfg)
        self.road = MomentumRoad(network=net, np_random=self.np_random,
                         record_history=self.config["show_trajectories"],
                                 fast_neighbours=self.config["fast_neighbours"])
        self.controlled_vehicles = []
        self.classes = MomentumClasses(self.access_cfg.class_boundaries)
        self.access = ErgodicAccessController.from_config(self.access_cfg)
        self.queue: list = []  # (kind, momentum class, admitted or None, t_request)
        self.removed = 0
        self.last_decision: bool | None = None
        n = self.classes.n_classes
        self.history: dict[str, list] = {k: [] for k in (
            "t", "requests", "admitted", "queue", "on_main", "on_approach", "on_alt",
            "pi", "yhat", "e", "y", "risk_self", "risk_other")}
        self._tick_requests = np.zeros(n, int)
        self._tick_admitted = np.zeros(n, int)
        self._control_tick()

    def rho_max(self, kind) -> float:
        return kind.mass * min(kind.v_max, self.network_cfg.main_speed)

    def _on_control_tick(self) -> None:
        n = self.classes.n_classes
        self._tick_requests = np.zeros(n, int)
        self._tick_admitted = np.zeros(n, int)
        self._clear_finished()
        if self.np_random.random() < self.arrival_probability:
            kind = self.fleet.kinds[self.fleet.sample(self.np_random)]
            self.queue.append([kind, self.classes.classify(self.rho_max(kind)), None, self.time])
        if self.gate_x is None:
            # Gate at spawn: decide on this period's new request, before the approach.
            pending = [q for q in self.queue if q[2] is None]
            decisions = self._decide([q[1] for q in pending], [q[0] for q in pending])
            for q, ok in zip(pending, decisions, strict=True):
                q[2] = ok
        self._insert_from_queue()
        if self.gate_x is not None:
            at_gate = [v for v in self.road.vehicles
                       if v.lane_index[:2] == APPROACH and not v.gate_decided
                       and v.lane.local_coordinates(v.position)[0] >= self.gate_x]
            decisions = self._decide([v.momentum_class for v in at_gate],
                                     [v.momentum_kind for v in at_gate])
            for v, ok in zip(at_gate, decisions, strict=True):
                self._route(v, ok)

    def _decide(self, classes: list[int], kinds: list) -> list[bool]:
        """One gate step for the vehicles at the gate now; the controller steps every period."""
        rho = np.array([self.rho_max(k) for k in kinds], dtype=float)
        if self.access_enabled:
            admitted = self.access.step(rho, self.np_random)
        else:
            admitted = np.ones(len(kinds), bool)
        for c, ok in zip(classes, admitted, strict=True):
            self._tick_requests[c] += 1
            self._tick_admitted[c] += int(ok)
        if len(kinds):
            self.last_decision = bool(admitted[-1])
        return [bool(a) for a in admitted]

    def _route(self, vehicle, admitted: bool) -> None:
        vehicle.gate_decided = True
        vehicle.admitted = admitted
        onward = [(*MAIN, None)] if admitted else [(*ALT_BEND, None), (*ALT, None)]
        vehicle.route = [vehicle.lane_index, *onward]
        if not admitted:
            # Lanes of alt cross those of main at the fork; alt is a fly-over (see roads.py),
            # located by route, since geometry alone is ambiguous where the roads meet.
            vehicle.flyover_from_x = self.network_cfg.approach_length
        self.tracker.records[vehicle.vid].route = "main" if admitted else "alt"

    def _lane_clearance(self, lane_index) -> float:
        lane = self.road.network.get_lane(lane_index)
        xs = [lane.local_coordinates(v.position)[0] - v.LENGTH / 2 for v in self.road.vehicles
              if v.lane_index == lane_index]
        return min(xs) if xs else np.inf

    def _insert_from_queue(self) -> None:
        speed = self.network_cfg.approach_speed
        lanes = [(*APPROACH, k) for k in range(self.network_cfg.approach_lanes)]
        clear = {ix: self._lane_clearance(ix) for ix in lanes}
        while self.queue:
            kind, cls, decision, _ = self.queue[0]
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
            v.momentum_class = int(cls)
            v.gate_decided = False
            self.road.vehicles.append(v)
            self.register_vehicle(v, "approach", int(cls))
            if decision is not None:
                self._route(v, decision)
            clear[ix] = -np.inf  # one vehicle per lane and period
            self.queue.pop(0)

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
        # Main and alt fork from the same point: geometry alone cannot tell, for the first
        # metres, which road a vehicle is on; its route can.
        if getattr(vehicle, "admitted", False) and vehicle.lane_index[:2] == MAIN:
            return 0
        return None

    def _after_frame(self) -> None:
        super()._after_frame()
        for v in self.road.vehicles:
            if self.controlled_road_code(v) is not None:
                rec = self.tracker.records[v.vid]
                if rec.t_enter is None:
                    rec.t_enter = self.time

    def _control_tick(self) -> None:
        super()._control_tick()
        h = self.history
        h["t"].append(self.time)
        h["requests"].append(self._tick_requests.copy())
        h["admitted"].append(self._tick_admitted.copy())
        h["queue"].append(len(self.queue))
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
        h["on_main"].append(on_main)
        h["on_approach"].append(counts[APPROACH])
        h["on_alt"].append(counts[ALT])
        if self.access_enabled and self.access.steps:
            h["pi"].append(float(self.access.pi[-1]))
            h["yhat"].append(float(self.access.yhat[-1]))
            h["e"].append(float(self.access.e[-1]))
            h["y"].append(float(self.access.y[-1]))
        else:
            for k in ("pi", "yhat", "e"):
                h[k].append(np.nan)
            h["y"].append(float(self._tick_admitted.sum()))
        h["risk_self"].append(self.tick_risk[0])
        h["risk_other"].append(self.tick_risk[1])

    # --- results ------------------------------------------------------------------------------
    def history_arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.history.items()}

    def vehicle_table(self) -> list[dict]:
        """One row per vehicle that asked for access and entered the network."""
        rows = []
        for vid, r in self.tracker.records.items():
            rows.append({"vid": vid, "kind": r.kind, "mass": r.mass, "class": r.momentum_class,
                         "route": r.route, "t_enter_main": r.t_enter, "t_exit_main": r.t_exit,
                         "travel_time_s": r.travel_time if r.route == "main" else None,
                         "risk_self": r.risk_self, "risk_other": r.risk_other,
                         "crashed": r.crashed})
        return rows

    def gate_state(self) -> np.ndarray:
        h = self.history
        last = [h[k][-1] if h[k] else 0.0 for k in ("pi", "yhat", "e")]
        on_main = h["on_main"][-1] if h["on_main"] else np.zeros(self.classes.n_classes)
        return np.nan_to_num(np.array([*last, len(self.queue), *on_main], dtype=float))

    def _info(self, obs, action=None) -> dict:
        info = super()._info(obs, action)
        state = self.gate_state()
        info.update({"queue": len(self.queue), "vehicles": len(self.road.vehicles),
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
        lines.append((f"queue {len(self.queue)}   on main per class "
                      + " / ".join(str(int(x)) for x in st[4:]), ink))
        lines.append((f"crashes {self.crashes}   main limit "
                      f"{to_kmh(self.network_cfg.main_speed):.0f} km/h", ink))
        draw_text_box(surface, lines, anchor_bottom=True)


class AccessEnv(GateEnv):
    """The access case study (paper Sec. II-D); ``scenario`` in {"A", "B", "C"} (demand)."""

    presets = ACCESS_SCENARIOS
    default_scenario = "C"

    def _resolve(self) -> None:
        super()._resolve()

    def _preset_flag(self, preset, key: str) -> bool:
        value = self.config[key]
        if value is not None:
            return value
        return key == "access_control"


class CombinedEnv(GateEnv):
    """The combined study (paper Sec. IV); ``scenario`` in {"A", ..., "F"}."""

    presets = COMBINED_SCENARIOS
    default_scenario = "D"
