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

__all__ = ["ahead_matrix", "pair_pass"]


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
def _pair_terms(b, i, j, v, ref_mass, mass, dv_self_max, dv_other_max, want_references,
                want_exposure, cap, worst_self, worst_other):  # pragma: no cover - compiled
    """``cap``, ``worst_self`` and ``worst_other`` of vehicle i of run b updated with one
    member j of S_i (``pair_pass``)."""
    if want_references:
        m_i, m_j = ref_mass[b, i], ref_mass[b, j]
        total = m_i + m_j
        self_share = m_j / total
        other_share = m_i / total
        bound = v[b, j] + min(dv_self_max / self_share, dv_other_max / other_share)
        if bound < cap:
            cap = bound
    if want_exposure:
        m_i, m_j = mass[b, i], mass[b, j]
        total = m_i + m_j
        closing = max(0.0, v[b, i] - v[b, j])
        d_self = m_j / total * closing
        d_other = m_i / total * closing
        if d_self > worst_self:
            worst_self = d_self
        if d_other > worst_other:
            worst_other = d_other
    return cap, worst_self, worst_other


@numba.njit(cache=True, error_model="numpy")
def _write_vehicle(b, i, cap, worst_self, worst_other, v_min, v_max, v_star, dv_self, dv_other
                   ):  # pragma: no cover - compiled
    """Vehicle i of run b's results from its pairs: v* (``cap`` between its bounds) and its
    worst exposures."""
    v_star[b, i] = max(v_min[b, i], min(v_max[b, i], cap))
    dv_self[b, i] = worst_self
    dv_other[b, i] = worst_other


@numba.njit(cache=True, error_model="numpy")
def pair_pass(x, road, v, ref_mass, mass, valid, v_min, v_max, radius, dv_self_max,
              dv_other_max, in_set, has_set, want_references, want_exposure
              ):  # pragma: no cover - compiled
    """One pass over the pairs (i, j in S_i) of every run: ``v*`` and the exposure.

    ``v*`` of each vehicle (where ``want_references``, with the masses ``ref_mass``, those the
    controller sees): max(v_min, min(v_max, min_{j in S_i} (v_j + r_ij))), r_ij =
    min(dv_self_max / (m_j / (m_i + m_j)), dv_other_max / (m_i / (m_i + m_j))); +inf caps
    nothing. The exposure (where ``want_exposure``, with the true masses ``mass``): the
    largest m_j / (m_i + m_j) max(0, v_i - v_j) (to self) and m_i / (m_i + m_j) max(0, v_i -
    v_j) (to the other) over S_i, 0 when S_i is empty. The expressions are those of
    [`reference_speeds`][momentum_highway.controllers.speed.MomentumSpeedController.reference_speeds]
    and [`exposure`][momentum_highway.metrics.exposure], term by term.

    Parameters
    ----------
    x, road, v : numpy.ndarray
        Positions (m, float), road codes (int) and speeds (m/s, float), (runs, n).
    ref_mass, mass : numpy.ndarray
        The masses the controller sees and the true ones, kg, (runs, n) float, > 0.
    valid : numpy.ndarray
        The real vehicles, (runs, n) bool; S_i holds valid vehicles only.
    v_min, v_max : numpy.ndarray
        Bounds of ``v*``, m/s, (runs, n) float.
    radius : float
        How far ahead S_i reaches, m.
    dv_self_max, dv_other_max : float
        The thresholds, m/s.
    in_set : numpy.ndarray
        (runs, n, n) bool sets S_i, used where ``has_set`` (else any placeholder: the pass
        forms S_i from the arrays).
    has_set, want_references, want_exposure : bool
        Whether ``in_set`` holds the sets, and what to compute.

    Returns
    -------
    tuple of numpy.ndarray
        ``(v_star, dv_self, dv_other)``, (runs, n) float each; an array not asked for is
        left uninitialised.
    """
    runs, n = x.shape
    v_star = np.empty((runs, n))
    dv_self = np.empty((runs, n))
    dv_other = np.empty((runs, n))
    idx = np.empty(n, np.int64)
    for b in range(runs):
        if has_set:
            # every slot, the given sets deciding membership
            for i in range(n):
                cap, worst_self, worst_other = np.inf, 0.0, 0.0
                for j in range(n):
                    if in_set[b, i, j]:
                        cap, worst_self, worst_other = _pair_terms(
                            b, i, j, v, ref_mass, mass, dv_self_max, dv_other_max,
                            want_references, want_exposure, cap, worst_self, worst_other)
                _write_vehicle(b, i, cap, worst_self, worst_other, v_min, v_max, v_star,
                               dv_self, dv_other)
            continue
        # The run's valid vehicles by position (a stable insertion sort): S_i holds vehicles
        # ahead of i within the radius only, so i's candidates are those after it, up to the
        # first one beyond the radius (the gap grows along the order). The minimum and
        # maxima below do not depend on the order of the members.
        m = 0
        for i in range(n):
            if valid[b, i]:
                t = i
                q = m
                while q > 0 and x[b, idx[q - 1]] > x[b, t]:
                    idx[q] = idx[q - 1]
                    q -= 1
                idx[q] = t
                m += 1
            else:  # an empty S_i
                _write_vehicle(b, i, np.inf, 0.0, 0.0, v_min, v_max, v_star, dv_self, dv_other)
        for p in range(m):
            i = idx[p]
            cap, worst_self, worst_other = np.inf, 0.0, 0.0
            for q in range(p + 1, m):
                j = idx[q]
                if x[b, j] - x[b, i] > radius:
                    break
                if _ahead(x[b, i], x[b, j], road[b, i], road[b, j], v[b, i], v[b, j],
                          radius):
                    cap, worst_self, worst_other = _pair_terms(
                        b, i, j, v, ref_mass, mass, dv_self_max, dv_other_max,
                        want_references, want_exposure, cap, worst_self, worst_other)
            _write_vehicle(b, i, cap, worst_self, worst_other, v_min, v_max, v_star, dv_self,
                           dv_other)
    return v_star, dv_self, dv_other
