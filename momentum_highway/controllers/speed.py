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
from momentum_highway.controllers.pairs import ahead_matrix, capped_references


def check_vehicle_arrays(position: ArrayLike, road: ArrayLike, speed: ArrayLike,
                         mass: ArrayLike, valid: ArrayLike | None = None,
                         in_set: ArrayLike | None = None) -> tuple[int, ...]:
    """The shape (..., n) of one row of vehicles; a ValueError naming the array otherwise.

    ``position``, ``road``, ``speed``, ``mass`` (and ``valid``) must have one shape with a
    vehicle axis last; ``in_set`` (the sets S_i), that shape plus n; a road code must be a
    number or a name, never NaN (a NaN road would silently pair with nobody).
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
    """
    radius = as_scalar("radius", radius, as_positive)
    x = as_finite("position", position)
    v = as_finite("speed", speed)
    rows = pair_rows(x, road, v, np.ones(x.shape), valid)
    out = ahead_matrix(rows.position, rows.road, rows.speed, rows.valid, float(radius))
    return out.reshape(*x.shape, x.shape[-1])


class PairRows:
    """Vehicle arrays as the compiled pair loops take them: (runs, n) contiguous, roads as
    integer codes (equal where the roads are equal), ``valid`` as bool."""

    __slots__ = ("mass", "position", "road", "speed", "valid")

    def __init__(self, position, road, speed, mass, valid) -> None:
        self.position, self.road, self.speed = position, road, speed
        self.mass, self.valid = mass, valid


def pair_rows(position: ArrayLike, road: ArrayLike, speed: ArrayLike, mass: ArrayLike,
              valid: ArrayLike | None = None) -> PairRows:
    """The arrays (shape (..., n), already checked) as [`PairRows`][momentum_highway.controllers.speed.PairRows]."""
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
    placeholder and False for None (the loops then form S_i themselves)."""
    if in_set is None:
        return NO_SET, False
    in_set = np.asarray(in_set, np.bool_)
    return np.ascontiguousarray(in_set).reshape(int(np.prod(in_set.shape[:-2])), n, n), True


def pair_mass_shares(mass: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """``(m_j / (m_i + m_j), m_i / (m_i + m_j))`` for every pair [..., i, j].

    The shares of the closing speed that i (self) and j (other) take in a collision.
    """
    m = as_positive("mass", mass)
    m_i = m[..., :, None]
    m_j = m[..., None, :]
    total = m_i + m_j
    return m_j / total, m_i / total


def neutralise_padding(valid, position, speed, mass):
    """Replace padded entries (``valid`` False, any placeholder, NaN included) by harmless
    values, so validation and pair formation see only real vehicles."""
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
        its four fields)."""
        missing = [k for k in ("dv_self_max", "dv_other_max", "radius", "period")
                   if not hasattr(cfg, k)]
        if missing:
            raise ValueError(f"cfg must be a scenarios.SpeedControlConfig (no {missing} in "
                             f"{cfg!r})")
        return cls(cfg.dv_self_max, cfg.dv_other_max, cfg.radius, cfg.period)

    def closing_caps(self, mass: ArrayLike) -> np.ndarray:
        """``r[..., i, j]``: largest closing speed of i on j under both thresholds."""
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
        and where a vehicle's ``v_max`` is below ``v_min`` the maximum wins."""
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
        v_star = capped_references(
            rows.position, rows.road, rows.speed, rows.mass, rows.valid,
            np.ascontiguousarray(v_min, float).reshape(rows.speed.shape),
            np.ascontiguousarray(v_max, float).reshape(rows.speed.shape), float(self.radius),
            float(self.dv_self_max), float(self.dv_other_max), sets, has_set)
        return v_star.reshape(speed.shape)
