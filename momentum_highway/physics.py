r"""Momentum physics of a perfectly inelastic, one-dimensional rear-end collision.

Paper Sec. III-A: vehicle $i$ (mass $m_i$, speed $v_i$) closes on vehicle $j$ ($m_j$, $v_j$).
After the collision both share the speed $(m_i v_i + m_j v_j) / (m_i + m_j)$, so

$$
\Delta v_i = \frac{m_j}{m_i + m_j} \lvert v_i - v_j \rvert \ \text{(risk to self)}, \qquad
\Delta v_j = \frac{m_i}{m_i + m_j} \lvert v_i - v_j \rvert \ \text{(risk to the other)}.
$$

Every function broadcasts over numpy arrays and returns floats for scalar input. Units: kg,
m/s, kg m/s.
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

    Parameters
    ----------
    n : int
        The number of classes (>= 0).

    Returns
    -------
    list of str
        ``["I", "II", ...]``; the 11th and later are ``"11"``, ``"12"``, ...

    Raises
    ------
    ValueError
        For an ``n`` that is not an integer >= 0 (a bool is refused).

    Examples
    --------
    >>> class_names(3)
    ['I', 'II', 'III']
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"n must be an integer >= 0 (got {n!r})")
    return [_ROMAN[k] if k < len(_ROMAN) else str(k + 1) for k in range(int(n))]


def _out(x: np.ndarray):
    return float(x) if np.ndim(x) == 0 else x


def delta_v(m_i: ArrayLike, m_j: ArrayLike, v_i: ArrayLike, v_j: ArrayLike):
    r"""Speed changes of the striking vehicle i and the struck vehicle j in a collision.

    $\Delta v_i = \frac{m_j}{m_i + m_j} \lvert v_i - v_j \rvert$ and
    $\Delta v_j = \frac{m_i}{m_i + m_j} \lvert v_i - v_j \rvert$ (paper Sec. III-A).

    Parameters
    ----------
    m_i, m_j : float or array_like
        Masses of the striking and the struck vehicle, kg (> 0).
    v_i, v_j : float or array_like
        Their speeds, m/s (finite); the arrays broadcast together.

    Returns
    -------
    dv_i, dv_j : float or numpy.ndarray
        The speed change of each, m/s (floats for scalar input).

    Raises
    ------
    ValueError
        For a mass that is not finite and > 0, a speed that is not finite, or shapes that do
        not broadcast.

    Examples
    --------
    A 200 kg motorcycle closing on a 20 t HGV at 10 m/s (36 km/h):

    >>> dv_moto, dv_hgv = delta_v(200.0, 20000.0, 10.0, 0.0)
    >>> round(dv_moto, 2), round(dv_hgv, 3)
    (9.9, 0.099)
    """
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
    r"""Largest closing speed $r_{ij}$ that keeps both speed changes under their caps.

    $$
    r_{ij} = \min\Bigl(\frac{m_i + m_j}{m_j}\,\Delta v^{\text{self}}_{\max},\
                         \frac{m_i + m_j}{m_i}\,\Delta v^{\text{other}}_{\max}\Bigr),
    $$

    so that $\Delta v_i \le \Delta v^{\text{self}}_{\max}$ and
    $\Delta v_j \le \Delta v^{\text{other}}_{\max}$ (see [`delta_v`][momentum_highway.physics.delta_v]).

    Parameters
    ----------
    m_i, m_j : float or array_like
        Masses of the follower i and the vehicle j ahead, kg (> 0).
    dv_self_max, dv_other_max : float or array_like
        The caps on the speed change to self and to the other, m/s (> 0).

    Returns
    -------
    float or numpy.ndarray
        $r_{ij}$, m/s.

    Raises
    ------
    ValueError
        For a value that is not finite and > 0, or shapes that do not broadcast.

    Examples
    --------
    A 2.5 t car behind a 20 t HGV, with the paper's caps (23.19 and 30.86 km/h):

    >>> from momentum_highway.units import kmh, to_kmh
    >>> round(to_kmh(closing_speed_cap(2500.0, 20000.0, kmh(23.19), kmh(30.86))), 2)
    26.09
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
    r"""The paper's reference speed $v_i^*$ for one slower vehicle j ahead.

    $$
    v_i^* = \max\bigl(v_{\min},\ \min(v_{\max},\ v_j + r_{ij})\bigr),
    $$

    with $r_{ij}$ of [`closing_speed_cap`][momentum_highway.physics.closing_speed_cap]. With
    several vehicles in $S_i$ the reference is the minimum over them of $v_j + r_{ij}$ (see
    [`MomentumSpeedController`][momentum_highway.controllers.speed.MomentumSpeedController]);
    pass ``v_j = inf`` (and any mass) when $S_i$ is empty to get ``v_max``.

    Parameters
    ----------
    v_j : float or array_like
        Speed of the vehicle ahead, m/s: finite or +inf (negative: a reversing vehicle, as
        highway-env's may be).
    m_i, m_j : float or array_like
        Masses of the follower and of the vehicle ahead, kg (> 0).
    v_min, v_max : float or array_like
        The follower's speed limits, m/s (finite, >= 0); where ``v_max < v_min`` the maximum
        wins (a vehicle is never asked for more than it can do).
    dv_self_max, dv_other_max : float or array_like
        The caps on the speed change to self and to the other, m/s (> 0).

    Returns
    -------
    float or numpy.ndarray
        $v_i^*$, m/s.

    Raises
    ------
    ValueError
        As the controller checks its arrays (the same messages): a value out of range, or
        shapes that do not broadcast.

    Examples
    --------
    The car behind an HGV at 60 km/h, limits 60 and 130 km/h:

    >>> from momentum_highway.units import kmh, to_kmh
    >>> v = reference_speed(kmh(60), 2500.0, 20000.0, kmh(60), kmh(130), kmh(23.19), kmh(30.86))
    >>> round(to_kmh(v), 1)
    86.1
    """
    v_j = as_speed("v_j", v_j, inf_ok=True)  # +inf stands for an empty S_i (see above)
    v_min, v_max = speed_limits(v_min, v_max)
    cap = closing_speed_cap(m_i, m_j, dv_self_max, dv_other_max)
    check_shapes("v_j, v_min, v_max and the masses", v_j=v_j, v_min=v_min, v_max=v_max, cap=cap)
    return _out(np.maximum(v_min, np.minimum(v_max, v_j + cap)))


def max_momentum(mass: ArrayLike, v_vehicle_max: ArrayLike, v_road_max: ArrayLike):
    r"""Maximum momentum $\rho_{\max} = m \min(v^{\text{vehicle}}_{\max}, v^{\text{road}}_{\max})$ (paper eq. 1).

    Parameters
    ----------
    mass : float or array_like
        Vehicle mass, kg (> 0).
    v_vehicle_max, v_road_max : float or array_like
        The vehicle's top speed and the road's limit, m/s (> 0).

    Returns
    -------
    float or numpy.ndarray
        $\rho_{\max}$, kg m/s.

    Raises
    ------
    ValueError
        For a value that is not finite and > 0.

    Examples
    --------
    >>> max_momentum(20000.0, 20.0, 36.0)
    400000.0
    """
    mass = as_positive("mass", mass)
    v_vehicle_max = as_positive("v_vehicle_max", v_vehicle_max)
    v_road_max = as_positive("v_road_max", v_road_max)
    check_shapes("mass, v_vehicle_max and v_road_max", mass=mass, v_vehicle_max=v_vehicle_max,
                 v_road_max=v_road_max)
    return _out(mass * np.minimum(v_vehicle_max, v_road_max))


class MomentumClasses:
    r"""Momentum classes from increasing boundaries.

    Class I is $\rho \le b_0$, class II is $b_0 < \rho \le b_1$, and so on, as in the
    paper; [`classify`][momentum_highway.physics.MomentumClasses.classify] returns 0 for class
    I, 1 for class II, ...

    Parameters
    ----------
    boundaries : sequence of float
        Strictly increasing class boundaries $b_k$, kg m/s (> 0).

    Raises
    ------
    ValueError
        For empty, non-increasing, non-positive or multi-dimensional boundaries.

    Examples
    --------
    >>> classes = MomentumClasses([1e4, 3.3e5])
    >>> classes.names, classes.classify([5e3, 1e4, 5.6e4, 4e5]).tolist()
    (['I', 'II', 'III'], [0, 0, 1, 2])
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
        """The number of classes (one more than the boundaries)."""
        return self.boundaries.size + 1

    @property
    def names(self) -> list[str]:
        """The classes' Roman names, I first."""
        return class_names(self.n_classes)

    def classify(self, rho: ArrayLike):
        """The class index (0 for class I) of momentum ``rho``.

        A momentum equal to a boundary belongs to the lower class.

        Parameters
        ----------
        rho : float or array_like
            Momentum, kg m/s (finite, >= 0).

        Returns
        -------
        int or numpy.ndarray
            An int for scalar input, else an int64 array of the shape of ``rho``.

        Raises
        ------
        ValueError
            For a momentum that is not finite and >= 0.
        """
        rho = as_nonnegative("rho", rho)
        # side="left": a momentum equal to a boundary belongs to the lower class (<=).
        cls = np.searchsorted(self.boundaries, rho, side="left")
        return int(cls) if np.ndim(cls) == 0 else cls.astype(np.int64)

    def __repr__(self) -> str:
        return f"MomentumClasses({self.boundaries.tolist()})"
