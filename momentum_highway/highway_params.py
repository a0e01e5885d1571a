"""highway-env's model constants as numbers, for code that needs the numbers, not the simulator.

The batch and SUMO engines reproduce highway-env's IDM, MOBIL and lateral control from these
values. Reading them from highway-env's classes would import highway-env, which imports its
every environment, pygame and matplotlib (1 to 2 s per process, paid by every worker of a
Monte Carlo study); written here they cost nothing, and ``tests/test_highway_params.py``
compares each with highway-env's own (in a fresh process, before any scene can change them),
so they cannot drift from the installed version unnoticed. The highway engine's vehicles
(``momentum_highway.envs.vehicle``) pin the same values on their class.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["IDM_CONSTANTS", "JAM_DISTANCE", "KP_LATERAL", "LANE_WIDTH", "STOCK_MAX_HEADING",
           "max_lane_change_heading"]

IDM_CONSTANTS: dict[str, float] = {
    "ACC_MAX": 6.0, "COMFORT_ACC_MAX": 3.0, "COMFORT_ACC_MIN": -5.0, "DISTANCE_WANTED": 10.0,
    "TIME_WANTED": 1.5, "DELTA": 4.0, "POLITENESS": 0.0, "LANE_CHANGE_MIN_ACC_GAIN": 0.2,
    "LANE_CHANGE_MAX_BRAKING_IMPOSED": 2.0, "LANE_CHANGE_DELAY": 1.0}
"""highway-env's IDM and MOBIL constants (``IDMVehicle``, highway-env 1.12), SI units: m/s²
for accelerations, m, s. highway-env's ``IntersectionEnv`` writes its own values
(COMFORT_ACC_MAX 6, COMFORT_ACC_MIN -3, DISTANCE_WANTED 7) onto ``IDMVehicle`` for the whole
process whenever it builds a scene; these are the class's values before that."""

JAM_DISTANCE = 5.0
"""Bumper-to-bumper jam distance of the IDM (m); highway-env's 10 m centre gap for 5 m cars."""

LANE_WIDTH = 4.0
"""highway-env's lane width (``AbstractLane.DEFAULT_WIDTH``), m."""

KP_LATERAL = 1 / 0.6
"""highway-env's lateral position gain (``ControlledVehicle.KP_LATERAL``), 1/s."""

STOCK_MAX_HEADING = math.pi / 4
"""highway-env's clip of the lane-change heading command (rad, relative to the lane)."""


def max_lane_change_heading(length: float, width: float, half_lane_width: float) -> float:
    """Largest heading (rad, relative to the lane) at which a body covers one lane width.

    A body of ``length`` x ``width`` turned by h covers L sin h + W cos h = 2 R sin(h + phi)
    of lateral road, with R the half diagonal and phi = atan(W / L); that is at most the lane
    width 2 ``half_lane_width`` for h <= arcsin(half_lane_width / R) - phi. Equivalently, a
    body centred on its lane keeps its outer rear corner inside the lane line. Capped at
    highway-env's own pi/4; 0 if the body is wider than the lane.

    Parameters
    ----------
    length, width : float
        The body, m.
    half_lane_width : float
        Half the lane's width, m.

    Returns
    -------
    float
        The heading, rad, in [0, pi/4].

    Examples
    --------
    >>> round(max_lane_change_heading(16.5, 2.55, 2.0), 4)
    0.0886
    """
    half_l, half_w = 0.5 * float(length), 0.5 * float(width)
    radius = float(np.hypot(half_l, half_w))
    if half_lane_width <= half_w:
        return 0.0
    if half_lane_width >= radius:
        return STOCK_MAX_HEADING
    # numpy's arcsin and arctan2, as the highway engine always used (math's differ in the
    # last bit for some bodies)
    return float(min(np.arcsin(half_lane_width / radius) - np.arctan2(half_w, half_l),
                     STOCK_MAX_HEADING))
