"""Vehicle kinds (mass, maximum speed, footprint, colour) and the fleets of the paper's studies.

Kinds are plain data and know nothing of any simulator; the highway-env vehicle that carries
a kind is `momentum_highway.envs.vehicle.MomentumVehicle`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from momentum_highway._validation import as_nonnegative, as_positive
from momentum_highway.units import kmh


@dataclass(frozen=True)
class VehicleKind:
    """One kind of vehicle. SI units: kg, m/s, m.

    Parameters
    ----------
    name : str
        The kind's name (a key of [`KINDS`][momentum_highway.vehicles.KINDS] for the named
        kinds).
    mass : float
        Mass, kg (> 0).
    v_max : float
        The vehicle's own maximum speed, m/s (>= 0; 0: it cannot move).
    length, width : float
        Footprint, m (> 0).
    color : tuple of int
        RGB, 0-255, in frames and figures.

    Raises
    ------
    ValueError
        For a mass, length or width that is not finite and > 0, or a ``v_max`` < 0.

    Examples
    --------
    >>> HGV.with_(v_max=kmh(60)).v_max
    16.666666666666668
    """

    name: str
    mass: float
    v_max: float
    length: float
    width: float
    color: tuple[int, int, int]

    def __post_init__(self) -> None:
        as_positive("mass", self.mass)
        as_nonnegative("v_max", self.v_max)
        as_positive("length", self.length)
        as_positive("width", self.width)

    def with_(self, **changes) -> VehicleKind:
        """A copy with ``changes`` applied (``dataclasses.replace``, checked again).

        Parameters
        ----------
        **changes
            Fields of [`VehicleKind`][momentum_highway.vehicles.VehicleKind] and their new
            values.

        Returns
        -------
        VehicleKind
        """
        return replace(self, **changes)


# Colours follow the momentum order: light = warm, heavy = dark.
MOTORCYCLE_COLOR = (255, 140, 0)
"""RGB of motorcycles in frames and figures. Colours follow the momentum order: light is warm,
heavy is dark.
"""
CAR_COLOR = (40, 120, 230)
"""RGB of cars (passenger vehicles)."""
HGV_COLOR = (130, 40, 150)
"""RGB of heavy goods vehicles."""
STRANDED_COLOR = (120, 120, 120)
"""RGB of a stranded (stopped) car."""

MOTORCYCLE = VehicleKind("motorcycle", 300.0, kmh(144), 2.2, 0.8, MOTORCYCLE_COLOR)
"""Motorcycle: 300 kg, 144 km/h, 2.2 m x 0.8 m."""
CAR = VehicleKind("car", 2500.0, kmh(144), 4.8, 1.9, CAR_COLOR)
"""Car (the paper's passenger vehicle): 2500 kg, 144 km/h, 4.8 m x 1.9 m."""
HGV = VehicleKind("hgv", 20000.0, kmh(130), 16.5, 2.55, HGV_COLOR)
"""Heavy goods vehicle: 20 000 kg, 130 km/h, 16.5 m x 2.55 m."""
STRANDED_CAR = VehicleKind("stranded", 2500.0, 0.0, 4.8, 1.9, STRANDED_COLOR)
"""A car that cannot move (``v_max = 0``): the stranded leader of the overtake study."""

SLOW_HGV = HGV.with_(name="hgv_slow", v_max=kmh(60))
"""An HGV limited to 60 km/h (``name='hgv_slow'``): 30 % of the combined study's HGVs."""

KINDS: Mapping[str, VehicleKind] = {
    k.name: k for k in (MOTORCYCLE, CAR, HGV, SLOW_HGV, STRANDED_CAR)
}
"""Every named kind: ``name -> VehicleKind`` (motorcycle, car, hgv, hgv_slow, stranded)."""
# "passenger vehicle" is the paper's name for a car.
KIND_ALIASES = {"pv": "car", "passenger": "car", "truck": "hgv", "motorbike": "motorcycle"}
"""Other names [`get_kind`][momentum_highway.vehicles.get_kind] accepts: ``pv`` and ``passenger``
(the paper's "passenger vehicle") for ``car``, ``truck`` for ``hgv``, ``motorbike`` for
``motorcycle``.
"""


def get_kind(name: str) -> VehicleKind:
    """A named vehicle kind.

    Parameters
    ----------
    name : str
        A key of [`KINDS`][momentum_highway.vehicles.KINDS] or of
        [`KIND_ALIASES`][momentum_highway.vehicles.KIND_ALIASES], any case.

    Returns
    -------
    VehicleKind

    Raises
    ------
    ValueError
        For an unknown name (the message lists the allowed ones).
    """
    key = KIND_ALIASES.get(name.lower(), name.lower())
    if key not in KINDS:
        raise ValueError(f"unknown vehicle kind {name!r}; allowed: {sorted(KINDS)}")
    return KINDS[key]


@dataclass(frozen=True)
class Fleet:
    """A mix of vehicle kinds with the probability that an arriving vehicle is of each kind.

    Parameters
    ----------
    kinds : tuple of VehicleKind
        The kinds of the fleet.
    shares : tuple of float
        The probability of each kind (>= 0, one per kind, summing to 1).
    name : str, default "fleet"
        The fleet's name (shown in summaries).

    Raises
    ------
    ValueError
        For a negative share, a number of shares that differs from the kinds (or none), or
        shares that do not sum to 1.
    """

    kinds: tuple[VehicleKind, ...]
    shares: tuple[float, ...]
    name: str = "fleet"
    _cum: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        shares = as_nonnegative("shares", self.shares)
        if len(self.kinds) != shares.size or shares.size == 0:
            raise ValueError("kinds and shares must have the same, non-zero length")
        if not np.isclose(shares.sum(), 1.0):
            raise ValueError(f"shares must sum to 1 (got {shares.sum():.6g})")
        object.__setattr__(self, "_cum", np.cumsum(shares / shares.sum()))

    def sample(self, rng: np.random.Generator, size: int | None = None):
        """Index (or indices) into ``kinds`` drawn with ``shares``.

        Parameters
        ----------
        rng : numpy.random.Generator
            The generator the uniforms are drawn from.
        size : int, optional
            How many to draw; None draws one.

        Returns
        -------
        int or numpy.ndarray
            An int for ``size=None``, else an array of ``size`` indices.
        """
        u = rng.random(size)
        return int(self.index_of(u)) if size is None else self.index_of(u)

    def index_of(self, u) -> np.ndarray:
        """Kind indices for uniforms ``u`` in [0, 1) (inverse of the cumulative shares).

        Parameters
        ----------
        u : float or array_like
            Uniforms in [0, 1).

        Returns
        -------
        numpy.ndarray
            Indices into ``kinds``, the shape of ``u`` (clipped to the last kind).
        """
        return np.minimum(np.searchsorted(self._cum, np.asarray(u), side="right"),
                          len(self.kinds) - 1)

    @property
    def masses(self) -> np.ndarray:
        """The kinds' masses, kg, in the order of ``kinds``."""
        return np.array([k.mass for k in self.kinds])

    @property
    def v_max(self) -> np.ndarray:
        """The kinds' maximum speeds, m/s, in the order of ``kinds``."""
        return np.array([k.v_max for k in self.kinds])


def equal_fleet(kinds, name: str = "fleet") -> Fleet:
    """A fleet of ``kinds`` in equal shares.

    Parameters
    ----------
    kinds : iterable of VehicleKind
        The kinds, each drawn with probability ``1 / len(kinds)``.
    name : str, default "fleet"
        The fleet's name (shown in summaries).

    Returns
    -------
    Fleet

    Raises
    ------
    ValueError
        If ``kinds`` is empty (a fleet needs at least one kind).
    """
    given = kinds
    kinds = tuple(kinds)
    if not kinds:
        raise ValueError(f"kinds must hold at least 1 vehicle kind (got {given!r})")
    return Fleet(kinds, tuple([1.0 / len(kinds)] * len(kinds)), name)


# Access study (paper Sec. II-D): motorcycle 200 kg / 144 km/h, car 2 t / 144 km/h,
# truck 20 t / 72 km/h, equal shares.
ACCESS_FLEET = equal_fleet(
    (
        MOTORCYCLE.with_(mass=200.0, v_max=kmh(144)),
        CAR.with_(mass=2000.0, v_max=kmh(144)),
        HGV.with_(v_max=kmh(72)),
    ),
    name="access",
)
"""The access study's fleet (paper Sec. II-D): motorcycle 200 kg / 144 km/h, car 2 t / 144 km/h,
truck 20 t / 72 km/h, equal shares.
"""

# Overtake study (paper Sec. III-C): masses 300 / 2500 / 20000 kg; every follower can reach
# the 130 km/h limit, so the road limit, not the vehicle, is the binding maximum.
OVERTAKE_FOLLOWERS: Mapping[str, VehicleKind] = {
    "motorcycle": MOTORCYCLE,
    "car": CAR,
    "hgv": HGV,
}
"""The overtake study's followers (paper Sec. III-C): masses 300 / 2500 / 20000 kg; each can reach
the 130 km/h limit, so the road limit is the binding maximum.
"""
OVERTAKE_LEADERS: Mapping[str, tuple[VehicleKind, float]] = {
    # kind, speed (m/s)
    "hgv": (HGV.with_(v_max=kmh(60)), kmh(60)),
    "motorcycle": (MOTORCYCLE.with_(v_max=kmh(60)), kmh(60)),
    "stranded": (STRANDED_CAR, 0.0),
}
"""The overtake study's leaders: ``name -> (kind, speed in m/s)``: an HGV and a motorcycle at 60
km/h, a stranded car at 0.
"""

# Combined study (paper Sec. IV): equal class shares, 30 % of HGVs limited to 60 km/h.
COMBINED_FLEET = Fleet(
    (MOTORCYCLE, CAR, HGV, SLOW_HGV),
    (1 / 3, 1 / 3, 0.7 / 3, 0.3 / 3),
    name="combined",
)
"""The combined study's fleet (paper Sec. IV): equal class shares, 30 % of the HGVs limited to 60
km/h ([`SLOW_HGV`][momentum_highway.vehicles.SLOW_HGV]).
"""

FLEETS: dict[str, Fleet] = {"combined": COMBINED_FLEET, "access": ACCESS_FLEET}
"""Fleets by name (``--fleet`` of ``evaluate`` and ``train``): the combined study's (paper
Sec. IV) and the access study's (Sec. II-D)."""
