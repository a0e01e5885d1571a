"""Road networks built from presets: the overtake highway and the access-gate network."""

from __future__ import annotations

import numpy as np
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import RoadNetwork

from momentum_highway.scenarios import GateNetwork

LANE_WIDTH = StraightLane.DEFAULT_WIDTH

# Node names of the gate network; a road id is (from, to).
APPROACH = ("approach_start", "split")
MAIN = ("split", "main_end")
ALT = ("split", "alt_end")
ALT_ANGLE = 12.0  # degrees between main and alt at the split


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
    """Approach -> split -> main (straight on) or alt (forking off to the right).

    Both roads continue every approach lane from the split: approach lane k leads to main lane
    k and to alt lane k, so a vehicle takes either road from any lane without a lane change
    (main and alt get at least as many lanes as the approach, so nobody merges at the fork).
    The alt road forks off at ``ALT_ANGLE`` and, crossing the main lanes, is grade-separated
    (a fly-over): the env lets its vehicles collide only with each other.
    """
    net = RoadNetwork()
    east = np.array([1.0, 0.0])
    south = np.array([0.0, 1.0])
    _add_road(net, APPROACH, np.zeros(2), east, cfg.approach_length, cfg.approach_lanes,
              cfg.approach_speed, south)
    split = np.array([cfg.approach_length, 0.0])
    _add_road(net, MAIN, split, east, cfg.main_length, max(cfg.main_lanes, cfg.approach_lanes),
              cfg.main_speed, south)
    angle = np.deg2rad(ALT_ANGLE)
    alt_dir = np.array([np.cos(angle), np.sin(angle)])
    alt_lateral = np.array([-np.sin(angle), np.cos(angle)])
    _add_road(net, ALT, split, alt_dir, cfg.alt_length, max(cfg.alt_lanes, cfg.approach_lanes),
              cfg.alt_speed, alt_lateral)
    return net
