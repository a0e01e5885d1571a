"""Road networks built from presets: the overtake highway and the access-gate network."""

from __future__ import annotations

import numpy as np
from highway_env.road.lane import CircularLane, LineType, StraightLane
from highway_env.road.road import RoadNetwork

from momentum_highway.scenarios import GateNetwork

LANE_WIDTH = StraightLane.DEFAULT_WIDTH

# Node names of the gate network; a road id is (from, to).
APPROACH = ("approach_start", "split")
MAIN = ("split", "main_end")
ALT_BEND = ("split", "alt_bend")
ALT = ("alt_bend", "alt_end")
ALT_ROADS = (ALT_BEND, ALT)
ALT_ANGLE = 12.0  # degrees between main and alt after the bend
# A bend, not a kink: at a kink a long HGV turning onto one alt lane sweeps across its
# neighbour, which is still driving straight, and highway-env reports side-swipes.
ALT_BEND_RADIUS = 120.0  # m, of alt's outer lane


def _add_road(net: RoadNetwork, nodes: tuple[str, str], start: np.ndarray, direction: np.ndarray,
              length: float, lanes: int, speed_limit: float, lateral: np.ndarray) -> None:
    """A straight multi-lane road; lane 0 is the leftmost (highway-env's convention)."""
    c, s, n = LineType.CONTINUOUS_LINE, LineType.STRIPED, LineType.NONE
    for k in range(lanes):
        origin = start + lateral * LANE_WIDTH * k
        line_types = (c if k == 0 else s, c if k == lanes - 1 else n)
        net.add_lane(*nodes, StraightLane(origin, origin + direction * length,
                                          line_types=line_types, speed_limit=speed_limit))


def highway(length: float, lanes: int, speed_limit: float) -> RoadNetwork:
    """A straight highway ("a" -> "b"); lane ``lanes - 1`` is the right (slow) lane."""
    net = RoadNetwork()
    _add_road(net, ("a", "b"), np.zeros(2), np.array([1.0, 0.0]), length, lanes, speed_limit,
              np.array([0.0, 1.0]))
    return net


def gate_network(cfg: GateNetwork) -> RoadNetwork:
    """Approach -> split -> main (straight on) or alt (bending off to the right).

    Both roads continue every approach lane from the split: approach lane k leads to main lane
    k and to alt lane k, so a vehicle takes either road from any lane without a lane change
    (main and alt get at least as many lanes as the approach, so nobody merges at the fork).
    Alt leaves through concentric arcs (``ALT_BEND_RADIUS``) onto a straight at
    ``ALT_ANGLE``; it crosses the main lanes, so it is grade-separated (a fly-over): the env
    lets its vehicles collide only with each other.
    """
    net = RoadNetwork()
    east = np.array([1.0, 0.0])
    south = np.array([0.0, 1.0])
    _add_road(net, APPROACH, np.zeros(2), east, cfg.approach_length, cfg.approach_lanes,
              cfg.approach_speed, south)
    split = np.array([cfg.approach_length, 0.0])
    _add_road(net, MAIN, split, east, cfg.main_length, max(cfg.main_lanes, cfg.approach_lanes),
              cfg.main_speed, south)
    lanes = max(cfg.alt_lanes, cfg.approach_lanes)
    angle = np.deg2rad(ALT_ANGLE)
    center = split + south * ALT_BEND_RADIUS
    start_phase, end_phase = 1.5 * np.pi, 1.5 * np.pi + angle
    c, st, n = LineType.CONTINUOUS_LINE, LineType.STRIPED, LineType.NONE
    bend_length = ALT_BEND_RADIUS * angle
    if cfg.alt_length <= bend_length:
        raise ValueError(f"alt_length must be > {bend_length:.1f} m, the bend (got "
                         f"{cfg.alt_length!r})")
    for k in range(lanes):
        line_types = (c if k == 0 else st, c if k == lanes - 1 else n)
        net.add_lane(*ALT_BEND, CircularLane(
            center, ALT_BEND_RADIUS - LANE_WIDTH * k, start_phase, end_phase, clockwise=True,
            line_types=line_types, speed_limit=cfg.alt_speed))
    bend_end = center + ALT_BEND_RADIUS * np.array([np.cos(end_phase), np.sin(end_phase)])
    _add_road(net, ALT, bend_end, np.array([np.cos(angle), np.sin(angle)]),
              cfg.alt_length - bend_length, lanes, cfg.alt_speed,
              np.array([-np.sin(angle), np.cos(angle)]))
    return net
