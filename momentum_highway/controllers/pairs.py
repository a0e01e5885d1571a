"""The pairs of Level 2 (i, j in S_i), compiled: the sets S_i, the caps on v* and the exposure.

Why compiled: every engine's speed process evaluates them once per control period on
(runs, vehicles) arrays, and as numpy expressions over (runs, n, n) pair matrices they cost
their dozens of array calls and their n x n temporaries, not their arithmetic. One loop
over the pairs of each run does the same products, quotients and comparisons, in the same
order as the formulas of [`momentum_highway.controllers.speed`][momentum_highway.controllers.speed] and
[`momentum_highway.metrics`][momentum_highway.metrics] state them (no fastmath, no fused
multiply-adds), so the numbers are the same to the last bit.

The functions take arrays with one batch axis, (runs, n), already checked and with padding
neutralised (``controllers.speed.neutralise_padding``); the public, checked entry points are
[`ahead_set`][momentum_highway.controllers.speed.ahead_set],
[`MomentumSpeedController.reference_speeds`][momentum_highway.controllers.speed.MomentumSpeedController.reference_speeds]
and [`exposure`][momentum_highway.metrics.exposure].
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["BAD_INPUT", "ahead_matrix", "capped_references", "first_bad_input",
           "worst_exposure"]


@numba.njit(cache=True, error_model="numpy")
def _ahead(x_i, x_j, road_i, road_j, v_i, v_j, radius):  # pragma: no cover - compiled
    """j is in S_i (both valid): on one road, 0 < x_j - x_i <= radius and v_j <= v_i.

    On scalars, with one return: written with array arguments and an early return, numba
    compiled it 30 times slower."""
    gap = x_j - x_i
    return road_j == road_i and gap > 0.0 and gap <= radius and v_j <= v_i


@numba.njit(cache=True, error_model="numpy")
def ahead_matrix(x, road, v, valid, radius):  # pragma: no cover - compiled
    """``S[b, i, j]`` (bool): j is in S_i, for (runs, n) arrays.

    j is in S_i when both are valid, on one road, 0 < x_j - x_i <= radius and v_j <= v_i
    (the compiled loop of
    [`ahead_set`][momentum_highway.controllers.speed.ahead_set]).

    Parameters
    ----------
    x : numpy.ndarray
        Longitudinal positions, m, (runs, n) float.
    road : numpy.ndarray
        Road codes, (runs, n) int.
    v : numpy.ndarray
        Speeds, m/s, (runs, n) float.
    valid : numpy.ndarray
        The real vehicles, (runs, n) bool.
    radius : float
        How far ahead S_i reaches, m.

    Returns
    -------
    numpy.ndarray of bool
        ``S``, shape (runs, n, n).
    """
    runs, n = x.shape
    out = np.zeros((runs, n, n), np.bool_)
    for b in range(runs):
        for i in range(n):
            for j in range(n):
                out[b, i, j] = valid[b, i] and valid[b, j] and _ahead(
                    x[b, i], x[b, j], road[b, i], road[b, j], v[b, i], v[b, j], radius)
    return out


@numba.njit(cache=True, error_model="numpy")
def capped_references(x, road, v, mass, valid, v_min, v_max, radius, dv_self_max,
                      dv_other_max, in_set, has_set):  # pragma: no cover - compiled
    """``v*`` of every vehicle: max(v_min, min(v_max, min_{j in S_i} (v_j + r_ij))), with
    r_ij = min(dv_self_max / (m_j / (m_i + m_j)), dv_other_max / (m_i / (m_i + m_j))).

    ``in_set`` (runs, n, n) is used where ``has_set``, else S_i is formed from the arrays
    (``valid`` marks the vehicles). The compiled loop of
    [`MomentumSpeedController.reference_speeds`][momentum_highway.controllers.speed.MomentumSpeedController.reference_speeds];
    nothing is checked here.

    Parameters
    ----------
    x : numpy.ndarray
        Longitudinal positions, m, (runs, n) float.
    road : numpy.ndarray
        Road codes, (runs, n) int.
    v : numpy.ndarray
        Speeds, m/s, (runs, n) float.
    mass : numpy.ndarray
        Masses, kg, (runs, n) float (> 0).
    valid : numpy.ndarray
        The real vehicles, (runs, n) bool.
    v_min, v_max : numpy.ndarray
        The bounds of ``v*``, m/s, (runs, n) float.
    radius : float
        How far ahead S_i reaches, m (used only without ``has_set``).
    dv_self_max, dv_other_max : float
        The thresholds on the speed change to self and to the other, m/s.
    in_set : numpy.ndarray
        The sets S_i, (runs, n, n) bool, or a placeholder
        ([`NO_SET`][momentum_highway.controllers.speed.NO_SET]) without ``has_set``.
    has_set : bool
        Whether ``in_set`` holds the sets.

    Returns
    -------
    numpy.ndarray
        ``v*``, m/s, (runs, n) float.
    """
    runs, n = x.shape
    out = np.empty((runs, n))
    for b in range(runs):
        for i in range(n):
            cap = np.inf
            for j in range(n if has_set or valid[b, i] else 0):
                if has_set:
                    member = in_set[b, i, j]
                else:
                    member = valid[b, i] and valid[b, j] and _ahead(
                        x[b, i], x[b, j], road[b, i], road[b, j], v[b, i], v[b, j], radius)
                if not member:
                    continue
                m_i, m_j = mass[b, i], mass[b, j]
                total = m_i + m_j
                self_share = m_j / total
                other_share = m_i / total
                bound = v[b, j] + min(dv_self_max / self_share, dv_other_max / other_share)
                if bound < cap:
                    cap = bound
            out[b, i] = max(v_min[b, i], min(v_max[b, i], cap))
    return out


@numba.njit(cache=True, error_model="numpy")
def worst_exposure(x, road, v, mass, valid, radius, in_set, has_set):  # pragma: no cover
    """(dv_self, dv_other) of every vehicle: the largest m_j / (m_i + m_j) max(0, v_i - v_j)
    and m_i / (m_i + m_j) max(0, v_i - v_j) over S_i (0 when S_i is empty).

    The compiled loop of [`exposure`][momentum_highway.metrics.exposure]; nothing is
    checked here.

    Parameters
    ----------
    x : numpy.ndarray
        Longitudinal positions, m, (runs, n) float.
    road : numpy.ndarray
        Road codes, (runs, n) int.
    v : numpy.ndarray
        Speeds, m/s, (runs, n) float.
    mass : numpy.ndarray
        Masses, kg, (runs, n) float (> 0).
    valid : numpy.ndarray
        The real vehicles, (runs, n) bool.
    radius : float
        How far ahead S_i reaches, m (used only without ``has_set``).
    in_set : numpy.ndarray
        The sets S_i, (runs, n, n) bool, or a placeholder without ``has_set``.
    has_set : bool
        Whether ``in_set`` holds the sets.

    Returns
    -------
    dv_self, dv_other : numpy.ndarray
        The worst speed change to self and to the other, m/s, each (runs, n) float.
    """
    runs, n = x.shape
    dv_self = np.zeros((runs, n))
    dv_other = np.zeros((runs, n))
    for b in range(runs):
        for i in range(n):
            worst_self, worst_other = 0.0, 0.0
            for j in range(n if has_set or valid[b, i] else 0):
                if has_set:
                    member = in_set[b, i, j]
                else:
                    member = valid[b, i] and valid[b, j] and _ahead(
                        x[b, i], x[b, j], road[b, i], road[b, j], v[b, i], v[b, j], radius)
                if not member:
                    continue
                m_i, m_j = mass[b, i], mass[b, j]
                total = m_i + m_j
                closing = max(0.0, v[b, i] - v[b, j])
                d_self = m_j / total * closing
                d_other = m_i / total * closing
                if d_self > worst_self:
                    worst_self = d_self
                if d_other > worst_other:
                    worst_other = d_other
            dv_self[b, i] = worst_self
            dv_other[b, i] = worst_other
    return dv_self, dv_other


@numba.njit(cache=True, error_model="numpy")
def first_bad_input(position, speed, mass, seen_mass, v_max):  # pragma: no cover - compiled
    """0 if every entry is usable, else the code of the first bad array (in ``BAD_INPUT``):
    positions and speeds finite, masses finite and > 0, ``v_max`` finite and >= 0.

    The arrays are scanned entry by entry (all five of one shape, padding already filled
    with usable values); the first bad entry decides the code.

    Parameters
    ----------
    position : numpy.ndarray
        Longitudinal positions, m.
    speed : numpy.ndarray
        Speeds, m/s.
    mass : numpy.ndarray
        True masses, kg.
    seen_mass : numpy.ndarray
        The masses the controllers see, kg.
    v_max : numpy.ndarray
        Maximum speeds, m/s.

    Returns
    -------
    int
        0, or the key in ``BAD_INPUT`` of the message to raise (1 position, 2 speed,
        3 mass, 4 seen_mass, 5 v_max).
    """
    flat = (position.ravel(), speed.ravel(), mass.ravel(), seen_mass.ravel(), v_max.ravel())
    for k in range(flat[0].size):
        if not np.isfinite(flat[0][k]):
            return 1
        if not np.isfinite(flat[1][k]):
            return 2
        if not (np.isfinite(flat[2][k]) and flat[2][k] > 0.0):
            return 3
        if not (np.isfinite(flat[3][k]) and flat[3][k] > 0.0):
            return 4
        if not (np.isfinite(flat[4][k]) and flat[4][k] >= 0.0):
            return 5
    return 0


#: what ``first_bad_input`` reports, by its code
BAD_INPUT = {1: "position must be finite (m) for every valid vehicle",
             2: "speed must be finite (m/s) for every valid vehicle",
             3: "mass must be finite and > 0 (kg) for every valid vehicle",
             4: "seen_mass must be finite and > 0 (kg) for every valid vehicle",
             5: "v_max must be a speed >= 0 in m/s (finite) for every valid vehicle"}
