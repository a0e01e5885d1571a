"""Momentum-based speed control (paper Sec. III-B).

Each vehicle i gets the reference speed

    ``v_i*`` = max(v_min_i, min(v_max_i, min_{j in S_i} (v_j + r_ij)))

with r_ij the closing-speed cap of [`momentum_highway.physics.closing_speed_cap`][momentum_highway.physics.closing_speed_cap] and S_i
the vehicles ahead of i on the same road (any lane), not faster than i, within ``radius``.
Arrays may carry leading batch axes (independent runs): the last axis indexes vehicles and
pairs are only formed within one batch entry; ``valid`` masks padding.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from momentum_highway._validation import (
    as_finite,
    as_positive,
    as_scalar,
    as_speed,
    check_same_shape,
    check_shapes,
    speed_limits,
)
from momentum_highway.controllers.pairs import ahead_matrix, pair_pass


def check_vehicle_arrays(position: ArrayLike, road: ArrayLike, speed: ArrayLike,
                         mass: ArrayLike, valid: ArrayLike | None = None,
                         in_set: ArrayLike | None = None) -> tuple[int, ...]:
    """The shape (..., n) of one row of vehicles; a ValueError naming the array otherwise.

    ``position``, ``road``, ``speed``, ``mass`` (and ``valid``) must have one shape with a
    vehicle axis last; ``in_set`` (the sets S_i), that shape plus n; a road code must be a
    number or a name, never NaN (a NaN road would silently pair with nobody). Only shapes and
    road codes are checked here: the values are checked by the callers
    ([`reference_speeds`][momentum_highway.controllers.speed.MomentumSpeedController.reference_speeds],
    [`exposure`][momentum_highway.metrics.exposure]).

    Parameters
    ----------
    position : array_like
        Longitudinal positions along the road, m, shape (..., n).
    road : array_like
        Road codes (numbers or names), the same shape; not NaN.
    speed : array_like
        Speeds, m/s, the same shape.
    mass : array_like
        Masses, kg, the same shape.
    valid : array_like of bool, optional
        The real vehicles (False: padding), the same shape.
    in_set : array_like of bool, optional
        The sets S_i, shape (..., n, n).

    Returns
    -------
    tuple of int
        The common shape (..., n).

    Raises
    ------
    ValueError
        For arrays of different shapes, a shape without a vehicle axis (a scalar), a NaN road
        code, or an ``in_set`` that is not of shape (..., n, n).
    """
    arrays = {"position": position, "road": road, "speed": speed, "mass": mass}
    if valid is not None:
        arrays["valid"] = valid
    shape = check_same_shape(**arrays)
    if len(shape) < 1:
        raise ValueError(f"position, road, speed and mass must have a vehicle axis (got "
                         f"shape {shape}: one vehicle is an array of length 1)")
    road = np.asarray(road)
    if road.dtype.kind == "f" and np.any(np.isnan(road)):
        raise ValueError(f"road must be a road code, not NaN (got {road!r})")
    if in_set is not None and np.shape(in_set) != (*shape, shape[-1]):
        raise ValueError(f"in_set must have shape {(*shape, shape[-1])} (S_i of every vehicle "
                         f"i), got {np.shape(in_set)}")
    return shape


def ahead_set(
    position: ArrayLike,
    road: ArrayLike,
    speed: ArrayLike,
    radius: float,
    valid: ArrayLike | None = None,
) -> np.ndarray:
    """Boolean matrix ``S[..., i, j]``: j is in S_i.

    j is in S_i when it is on the same road as i, ahead of i by longitudinal position
    (0 < x_j - x_i <= radius) and not faster than i. The authors' code uses "not faster"
    (v_j <= v_i); a vehicle at equal speed closes at zero, so it only caps i at v_j + r_ij.
    Pairs are formed within one batch entry only; a vehicle with ``valid`` False is in no set
    and has an empty one.

    Parameters
    ----------
    position : array_like
        Longitudinal positions along the road, m, shape (..., n); finite everywhere,
        padding included.
    road : array_like
        Road codes (numbers or names), the same shape: S_i never spans two roads.
    speed : array_like
        Speeds, m/s, the same shape; finite everywhere, padding included.
    radius : float
        How far ahead S_i reaches, m (> 0).
    valid : array_like of bool, optional
        The real vehicles (False: padding), the same shape; None: all.

    Returns
    -------
    numpy.ndarray of bool
        ``S``, shape (..., n, n): ``S[..., i, j]`` is True when j is in S_i.

    Raises
    ------
    ValueError
        For a ``radius`` that is not one finite number > 0, or a position or speed that is
        not finite.
    """
    radius = as_scalar("radius", radius, as_positive)
    x = as_finite("position", position)
    v = as_finite("speed", speed)
    rows = pair_rows(x, road, v, np.ones(x.shape), valid)
    out = ahead_matrix(rows.position, rows.road, rows.speed, rows.valid, float(radius))
    return out.reshape(*x.shape, x.shape[-1])


class PairRows:
    """Vehicle arrays as the compiled pair loops take them: (runs, n) contiguous, roads as
    integer codes (equal where the roads are equal), ``valid`` as bool.

    Made by [`pair_rows`][momentum_highway.controllers.speed.pair_rows]; the constructor
    stores its arguments as they are, unchecked.

    Parameters
    ----------
    position : numpy.ndarray
        Longitudinal positions, m, (runs, n) float.
    road : numpy.ndarray
        Road codes, (runs, n) int64.
    speed : numpy.ndarray
        Speeds, m/s, (runs, n) float.
    mass : numpy.ndarray
        Masses, kg, (runs, n) float.
    valid : numpy.ndarray
        The real vehicles, (runs, n) bool.
    """

    __slots__ = ("mass", "position", "road", "speed", "valid")

    def __init__(self, position, road, speed, mass, valid) -> None:
        self.position, self.road, self.speed = position, road, speed
        self.mass, self.valid = mass, valid


def pair_rows(position: ArrayLike, road: ArrayLike, speed: ArrayLike, mass: ArrayLike,
              valid: ArrayLike | None = None) -> PairRows:
    """The arrays (shape (..., n), already checked) as [`PairRows`][momentum_highway.controllers.speed.PairRows].

    The leading axes are flattened into one batch axis of ``runs`` entries. Road names (or
    float codes) become their order among the distinct values of ``road``, so equal roads get
    equal integer codes; integer and bool codes are kept.

    Parameters
    ----------
    position : array_like
        Longitudinal positions, m, shape (..., n).
    road : array_like
        Road codes (numbers or names), broadcastable to that shape.
    speed : array_like
        Speeds, m/s, broadcastable to that shape.
    mass : array_like
        Masses, kg, broadcastable to that shape.
    valid : array_like of bool, optional
        The real vehicles, broadcastable to that shape; None: all.

    Returns
    -------
    PairRows
        Each array as a contiguous (runs, n) array.
    """
    x = np.atleast_1d(np.asarray(position, dtype=float))
    n, runs = x.shape[-1], int(np.prod(x.shape[:-1]))
    road = np.asarray(road)
    if road.dtype.kind not in "iub":
        # Names (or float codes): their order among the distinct values, the same equalities.
        road = np.unique(road, return_inverse=True)[1].reshape(road.shape)

    def rows(a, dtype):
        return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype), x.shape)
                                    ).reshape(runs, n)

    ok = np.ones(x.shape, bool) if valid is None else valid
    return PairRows(rows(x, float), rows(road, np.int64), rows(speed, float),
                    rows(mass, float), rows(ok, np.bool_))


NO_SET = np.zeros((1, 1, 1), np.bool_)
"""The compiled pair loops' placeholder for "no precomputed sets S_i" (they form them)."""


def set_rows(in_set: np.ndarray | None, n: int) -> tuple[np.ndarray, bool]:
    """``in_set`` (..., n, n) as the compiled loops take it: (runs, n, n) bool and True, or a
    placeholder and False for None (the loops then form S_i themselves).

    Parameters
    ----------
    in_set : numpy.ndarray of bool or None
        The sets S_i, shape (..., n, n) (already checked), or None.
    n : int
        The number of vehicle slots.

    Returns
    -------
    sets : numpy.ndarray of bool
        ``in_set`` as (runs, n, n), or [`NO_SET`][momentum_highway.controllers.speed.NO_SET].
    has_set : bool
        Whether ``sets`` holds the sets (False for None).
    """
    if in_set is None:
        return NO_SET, False
    in_set = np.asarray(in_set, np.bool_)
    return np.ascontiguousarray(in_set).reshape(int(np.prod(in_set.shape[:-2])), n, n), True


def pair_mass_shares(mass: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """``(m_j / (m_i + m_j), m_i / (m_i + m_j))`` for every pair [..., i, j].

    The shares of the closing speed that i (self) and j (other) take in a collision.

    Parameters
    ----------
    mass : array_like
        Masses, kg (finite, > 0), shape (..., n).

    Returns
    -------
    self_share, other_share : numpy.ndarray
        ``m_j / (m_i + m_j)`` and ``m_i / (m_i + m_j)``, each of shape (..., n, n)
        (dimensionless).

    Raises
    ------
    ValueError
        For a mass that is not finite and > 0.
    """
    m = as_positive("mass", mass)
    m_i = m[..., :, None]
    m_j = m[..., None, :]
    total = m_i + m_j
    return m_j / total, m_i / total


def neutralise_padding(valid, position, speed, mass):
    """Replace padded entries (``valid`` False, any placeholder, NaN included) by harmless
    values, so validation and pair formation see only real vehicles.

    Where ``valid`` is False the position and the speed become 0 and the mass 1.

    Parameters
    ----------
    valid : array_like of bool or None
        The real vehicles; None: all (the arrays are returned as given).
    position : array_like
        Longitudinal positions, m.
    speed : array_like
        Speeds, m/s.
    mass : array_like
        Masses, kg.

    Returns
    -------
    position, speed, mass : numpy.ndarray or array_like
        The arrays with padding replaced (unchanged inputs when ``valid`` is None).
    """
    if valid is None:
        return position, speed, mass
    valid = np.asarray(valid, dtype=bool)
    return (np.where(valid, position, 0.0), np.where(valid, speed, 0.0),
            np.where(valid, mass, 1.0))


class MomentumSpeedController:
    """Reference speeds ``v*`` for arrays of vehicles; engine-agnostic and vectorised.

    Parameters are SI: thresholds in m/s, radius in m, period in s (the engines call
    [`reference_speeds`][momentum_highway.controllers.speed.MomentumSpeedController.reference_speeds] once per ``period``).

    Parameters
    ----------
    dv_self_max : float
        The cap on the speed change a vehicle risks for itself, m/s (> 0).
    dv_other_max : float
        The cap on the speed change it may inflict on the vehicle ahead, m/s (> 0).
    radius : float
        How far ahead the set $S_i$ reaches, m (> 0).
    period : float
        How often the engines recompute the references, s (> 0).

    Raises
    ------
    ValueError
        For a value that is not finite and > 0.

    Examples
    --------
    A 20 t HGV at 60 km/h, a 2.5 t car 200 m behind it at 130 km/h and a 300 kg motorcycle 250 m
    further back:

    >>> import numpy as np
    >>> from momentum_highway.units import kmh, to_kmh
    >>> ctrl = MomentumSpeedController(kmh(23.19), kmh(30.86), radius=300.0)
    >>> v = ctrl.reference_speeds(np.array([500.0, 300.0, 50.0]), road=np.zeros(3),
    ...                           speed=kmh(np.array([60.0, 130.0, 130.0])),
    ...                           mass=np.array([20000.0, 2500.0, 300.0]),
    ...                           v_max=kmh(130), v_min=kmh(60))
    >>> to_kmh(v).round(1).tolist()
    [130.0, 86.1, 130.0]
    """

    def __init__(
        self,
        dv_self_max: float,
        dv_other_max: float,
        radius: float = 300.0,
        period: float = 1.0,
    ) -> None:
        self.dv_self_max = as_scalar("dv_self_max", dv_self_max, as_positive)
        self.dv_other_max = as_scalar("dv_other_max", dv_other_max, as_positive)
        self.radius = as_scalar("radius", radius, as_positive)
        self.period = as_scalar("period", period, as_positive)

    @classmethod
    def from_config(cls, cfg) -> MomentumSpeedController:
        """From a [`SpeedControlConfig`][momentum_highway.scenarios.SpeedControlConfig] (or anything with
        its four fields).

        Parameters
        ----------
        cfg : SpeedControlConfig
            Anything with the attributes ``dv_self_max``, ``dv_other_max`` (m/s), ``radius``
            (m) and ``period`` (s).

        Returns
        -------
        MomentumSpeedController
            The controller of those four values.

        Raises
        ------
        ValueError
            When ``cfg`` lacks one of the four attributes, or for a value the constructor
            refuses.
        """
        missing = [k for k in ("dv_self_max", "dv_other_max", "radius", "period")
                   if not hasattr(cfg, k)]
        if missing:
            raise ValueError(f"cfg must be a scenarios.SpeedControlConfig (no {missing} in "
                             f"{cfg!r})")
        return cls(cfg.dv_self_max, cfg.dv_other_max, cfg.radius, cfg.period)

    def closing_caps(self, mass: ArrayLike) -> np.ndarray:
        """``r[..., i, j]``: largest closing speed of i on j under both thresholds.

        ``r_ij = min(dv_self_max / (m_j / (m_i + m_j)), dv_other_max / (m_i / (m_i + m_j)))``,
        for every pair (the diagonal i == j included), as
        [`closing_speed_cap`][momentum_highway.physics.closing_speed_cap] with this
        controller's thresholds.

        Parameters
        ----------
        mass : array_like
            Masses, kg (finite, > 0), shape (..., n).

        Returns
        -------
        numpy.ndarray
            ``r``, m/s, shape (..., n, n).

        Raises
        ------
        ValueError
            For a mass that is not finite and > 0.
        """
        self_share, other_share = pair_mass_shares(mass)
        return np.minimum(self.dv_self_max / self_share, self.dv_other_max / other_share)

    def reference_speeds(
        self,
        position: ArrayLike,
        road: ArrayLike,
        speed: ArrayLike,
        mass: ArrayLike,
        v_max: ArrayLike,
        v_min: ArrayLike = 0.0,
        valid: ArrayLike | None = None,
        in_set: np.ndarray | None = None,
    ) -> np.ndarray:
        """``v*`` for every vehicle (same shape as ``speed``); ``in_set``: the sets S_i if already
        formed ([`ahead_set`][momentum_highway.controllers.speed.ahead_set] of the same arrays and ``self.radius``).

        Checked as [`reference_speed`][momentum_highway.physics.reference_speed] checks its numbers, with
        the same messages (``_validation.as_speed`` and ``speed_limits``), on valid entries
        only: speeds finite (negative: reversing), ``v_min`` and ``v_max`` finite and >= 0,
        and where a vehicle's ``v_max`` is below ``v_min`` the maximum wins.

        Parameters
        ----------
        position : array_like
            Longitudinal positions along the road, m, shape (..., n).
        road : array_like
            Road codes (numbers or names, not NaN), the same shape: S_i never spans two roads.
        speed : array_like
            Speeds, m/s, the same shape.
        mass : array_like
            Masses, kg (> 0), the same shape.
        v_max : float or array_like
            Each vehicle's maximum speed, m/s (>= 0), broadcastable to ``speed``.
        v_min : float or array_like, default 0.0
            The minimum of ``v*``, m/s (>= 0), broadcastable to ``speed``.
        valid : array_like of bool, optional
            The real vehicles (False: padding, whatever it holds), the same shape as
            ``speed``; None: all.
        in_set : numpy.ndarray of bool, optional
            The sets S_i, shape (..., n, n); None: formed here from the arrays and
            ``radius``.

        Returns
        -------
        numpy.ndarray
            ``v*``, m/s, the shape of ``speed``: max(v_min, min(v_max, min over S_i of
            v_j + r_ij)), ``v_max`` for an empty S_i; 0 in padded entries.

        Raises
        ------
        ValueError
            For arrays of mismatched shapes (see
            [`check_vehicle_arrays`][momentum_highway.controllers.speed.check_vehicle_arrays]),
            or, on a valid entry, a position or speed that is not finite, a mass that is not
            finite and > 0, or a ``v_min``/``v_max`` that is not finite and >= 0.
        """
        check_vehicle_arrays(position, road, speed, mass, valid, in_set)
        position, speed, mass = neutralise_padding(valid, position, speed, mass)
        position = as_finite("position", position)
        speed = as_speed("speed", speed)
        mass = as_positive("mass", mass)
        check_shapes("speed, v_max and v_min", speed=speed, v_max=v_max, v_min=v_min)
        v_min, v_max = speed_limits(v_min, v_max, valid)
        v_min, v_max = np.broadcast_to(v_min, speed.shape), np.broadcast_to(v_max, speed.shape)
        rows = pair_rows(position, road, speed, mass, valid)
        n = speed.shape[-1]
        sets, has_set = set_rows(in_set, n)
        v_star = pair_pass(
            rows.position, rows.road, rows.speed, rows.mass, rows.mass, rows.valid,
            np.ascontiguousarray(v_min, float).reshape(rows.speed.shape),
            np.ascontiguousarray(v_max, float).reshape(rows.speed.shape), float(self.radius),
            float(self.dv_self_max), float(self.dv_other_max), sets, has_set, True, False)[0]
        return v_star.reshape(speed.shape)
