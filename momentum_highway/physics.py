"""Momentum physics of a perfectly inelastic, one-dimensional rear-end collision.

Paper Sec. III-A: vehicle i (mass m_i, speed v_i) closes on vehicle j (m_j, v_j). After the
collision both share the speed (m_i v_i + m_j v_j) / (m_i + m_j), so

    dv_i = m_j / (m_i + m_j) |v_i - v_j|        (risk to self)
    dv_j = m_i / (m_i + m_j) |v_i - v_j|        (risk to the other)

Every function broadcasts over numpy arrays and returns floats for scalar input.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from momentum_highway._validation import (
    as_finite,
    as_nonnegative,
    as_positive,
    as_speed,
    check_shapes,
    speed_limits,
)

_ROMAN = ("I", "II", "III", "IV", "V", "VI", "VII", "VIII", "IX", "X")


def class_names(n: int) -> list[str]:
    """Roman names of the first ``n`` momentum classes, I first (the paper's naming).

    Past X the classes are numbered, because the paper never uses more than a handful.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"n must be an integer >= 0 (got {n!r})")
    return [_ROMAN[k] if k < len(_ROMAN) else str(k + 1) for k in range(int(n))]


def _out(x: np.ndarray):
    return float(x) if np.ndim(x) == 0 else x


def delta_v(m_i: ArrayLike, m_j: ArrayLike, v_i: ArrayLike, v_j: ArrayLike):
    """Speed change (dv_i, dv_j) in m/s of the striking vehicle i and the struck vehicle j."""
    m_i = as_positive("m_i", m_i)
    m_j = as_positive("m_j", m_j)
    v_i, v_j = as_finite("v_i", v_i), as_finite("v_j", v_j)
    check_shapes("m_i, m_j, v_i and v_j", m_i=m_i, m_j=m_j, v_i=v_i, v_j=v_j)
    closing = np.abs(v_i - v_j)
    total = m_i + m_j
    return _out(m_j / total * closing), _out(m_i / total * closing)


def closing_speed_cap(
    m_i: ArrayLike, m_j: ArrayLike, dv_self_max: ArrayLike, dv_other_max: ArrayLike
):
    """Largest closing speed r_ij (m/s) that keeps dv_i <= dv_self_max and dv_j <= dv_other_max.

    r_ij = min((m_i + m_j) / m_j * dv_self_max, (m_i + m_j) / m_i * dv_other_max).
    """
    m_i = as_positive("m_i", m_i)
    m_j = as_positive("m_j", m_j)
    dv_self_max = as_positive("dv_self_max", dv_self_max)
    dv_other_max = as_positive("dv_other_max", dv_other_max)
    check_shapes("m_i, m_j, dv_self_max and dv_other_max", m_i=m_i, m_j=m_j,
                 dv_self_max=dv_self_max, dv_other_max=dv_other_max)
    total = m_i + m_j
    return _out(np.minimum(total / m_j * dv_self_max, total / m_i * dv_other_max))


def reference_speed(
    v_j: ArrayLike,
    m_i: ArrayLike,
    m_j: ArrayLike,
    v_min: ArrayLike,
    v_max: ArrayLike,
    dv_self_max: ArrayLike,
    dv_other_max: ArrayLike,
):
    """Paper eq. (v_i^*): v* = max(v_min, min(v_max, v_j + r_ij)) for one slower vehicle j ahead.

    With several vehicles in S_i the reference is the minimum over them of ``v_j + r_ij``
    (see :class:`momentum_highway.controllers.MomentumSpeedController`); pass ``v_j = inf``
    (and any mass) when S_i is empty to get ``v_max``.

    Checked as the controller checks its arrays (``_validation.as_speed`` and
    ``speed_limits``, the same messages): ``v_j`` is finite or +inf (negative: a reversing
    vehicle, as highway-env's may be), ``v_min`` and ``v_max`` finite and >= 0, and where
    ``v_max < v_min`` the maximum wins (a vehicle is never asked for more than it can do).
    """
    v_j = as_speed("v_j", v_j, inf_ok=True)  # +inf stands for an empty S_i (see above)
    v_min, v_max = speed_limits(v_min, v_max)
    cap = closing_speed_cap(m_i, m_j, dv_self_max, dv_other_max)
    check_shapes("v_j, v_min, v_max and the masses", v_j=v_j, v_min=v_min, v_max=v_max, cap=cap)
    return _out(np.maximum(v_min, np.minimum(v_max, v_j + cap)))


def max_momentum(mass: ArrayLike, v_vehicle_max: ArrayLike, v_road_max: ArrayLike):
    """rho_max = m * min(v_vehicle_max, v_road_max) in kg m/s (paper eq. 1)."""
    mass = as_positive("mass", mass)
    v_vehicle_max = as_positive("v_vehicle_max", v_vehicle_max)
    v_road_max = as_positive("v_road_max", v_road_max)
    check_shapes("mass, v_vehicle_max and v_road_max", mass=mass, v_vehicle_max=v_vehicle_max,
                 v_road_max=v_road_max)
    return _out(mass * np.minimum(v_vehicle_max, v_road_max))


class MomentumClasses:
    """Momentum classes from increasing boundaries (kg m/s).

    Class I is rho <= boundaries[0], class II is boundaries[0] < rho <= boundaries[1], and so
    on, as in the paper; ``classify`` returns 0 for class I, 1 for class II, ...
    """

    def __init__(self, boundaries: Sequence[float]):
        b = as_positive("boundaries", boundaries)
        if b.ndim > 1:
            raise ValueError(f"boundaries must be a 1-D sequence (got {boundaries!r})")
        b = b.ravel()
        if b.size == 0 or np.any(np.diff(b) <= 0):
            raise ValueError(f"boundaries must be non-empty and strictly increasing (got {boundaries!r})")
        self.boundaries = b

    @property
    def n_classes(self) -> int:
        return self.boundaries.size + 1

    @property
    def names(self) -> list[str]:
        return class_names(self.n_classes)

    def classify(self, rho: ArrayLike):
        rho = as_nonnegative("rho", rho)
        # side="left": a momentum equal to a boundary belongs to the lower class (<=).
        cls = np.searchsorted(self.boundaries, rho, side="left")
        return int(cls) if np.ndim(cls) == 0 else cls.astype(np.int64)

    def __repr__(self) -> str:
        return f"MomentumClasses({self.boundaries.tolist()})"
