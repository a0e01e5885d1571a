"""NHTSA MAIS(05/08) injury-risk curves as functions of delta-v (Wang 2022, DOT HS 813 219).

The paper (Sec. I-B, Figs. 1-2) uses these univariate logistic curves to turn a collision's
speed change dv into the probability of an injury of a given MAIS level or worse, and
(Sec. III-A) picks its speed-control thresholds as the dv of a 1 % MAIS3+ risk: the frontal
curve for the striking vehicle (``dv_self_max``) and the rear-end curve for the struck one
(``dv_other_max``).

The report states the curves in miles per hour,

    P(MAIS level or worse | dv) = 1 / (1 + exp(-(b0 + b1 * dv_mph))),

and the coefficients here are exactly those of DESIGN.md's table. The package is SI inside, so
[`InjuryCurve.probability`][momentum_highway.injury.InjuryCurve.probability] and [`InjuryCurve.threshold`][momentum_highway.injury.InjuryCurve.threshold] take and return dv in m/s
and convert to mph internally; km/h appears only in plots and summaries.

Caveats worth knowing before using the curves as a cumulative family:

* The paper considers the rear-end MAIS1+ curve valid only for dv <= 85 km/h (Fig. 2 caption):
  above that it falls below the MAIS2+ curve (they cross at about 86.6 km/h). That curve
  carries ``dv_valid_max = 85 km/h`` and returns NaN beyond it.
* Other pairs also cross inside the paper's 0-120 km/h plot range, so "level k or worse" is
  not monotone in k everywhere: frontal MAIS1+/MAIS2+ at about 97 km/h (MAIS1+/MAIS3+ at
  about 115 km/h), rear MAIS4+/MAIS5+ at about 77 km/h, rear MAIS2+/MAIS3+ at about 96 km/h,
  rear MAIS4+/fatal at about 114 km/h. The paper puts no limit on those curves, so neither
  does this module.
* Both MAIS1+ curves already give more than 1 % at dv = 0 (18.3 % frontal, 13.9 % rear), so a
  low-probability threshold does not exist for them and [`InjuryCurve.threshold`][momentum_highway.injury.InjuryCurve.threshold] raises.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from momentum_highway._validation import as_nonnegative, check_choice, check_in_range
from momentum_highway.units import KMH, MPH, kmh, to_kmh

__all__ = [
    "KINDS",
    "LEVELS",
    "NHTSA_FRONTAL",
    "NHTSA_REAR",
    "REAR_MAIS1_DV_VALID_MAX",
    "THRESHOLD_LEVEL",
    "THRESHOLD_P",
    "InjuryCurve",
    "derived_thresholds",
    "nhtsa_curve",
    "paper_thresholds",
    "threshold_table_kmh",
]

LEVELS: tuple[str, ...] = ("MAIS1+", "MAIS2+", "MAIS3+", "MAIS4+", "MAIS5+", "fatal")
"""Injury levels in increasing severity, the keys of [`NHTSA_FRONTAL`][momentum_highway.injury.NHTSA_FRONTAL] / [`NHTSA_REAR`][momentum_highway.injury.NHTSA_REAR]."""

KINDS: tuple[str, ...] = ("frontal", "rear")
"""Collision kinds: ``frontal`` for the striking vehicle, ``rear`` for the struck one."""

REAR_MAIS1_DV_VALID_MAX = kmh(85.0)
"""Validity limit (m/s) of the rear-end MAIS1+ curve: the paper uses it only for dv <= 85 km/h."""

THRESHOLD_P = 0.01
"""Risk at which the paper sets its speed-control thresholds (Sec. III-A): 1 % ..."""

THRESHOLD_LEVEL = "MAIS3+"
"""... of an injury of this level or worse."""

# Paper Sec. III-A, as stated there (km/h). See derived_thresholds() for what the curves give.
_PAPER_DV_SELF_MAX_KMH = 23.19
_PAPER_DV_OTHER_MAX_KMH = 30.86


def _logistic(z: np.ndarray) -> np.ndarray:
    """Overflow-free 1 / (1 + exp(-z)); no scipy needed and no warnings for large |z|."""
    z = np.asarray(z, dtype=float)
    ez = np.exp(-np.abs(z))  # in (0, 1], never overflows
    return np.where(z >= 0, 1.0 / (1.0 + ez), ez / (1.0 + ez))


def _out(x: np.ndarray) -> float | np.ndarray:
    return float(x) if np.ndim(x) == 0 else x


@dataclass(frozen=True)
class InjuryCurve:
    """One logistic injury-risk curve: P(injury of ``level`` or worse) as a function of dv.

    Parameters
    ----------
    level : str
        Injury level, e.g. ``"MAIS3+"`` or ``"fatal"``.
    kind : {"frontal", "rear"}
        The collision the curve is fitted to.
    b0 : float
        Intercept of the logit (dimensionless).
    b1 : float
        Slope of the logit **per mph**, as the NHTSA report states it; must be > 0 so the
        risk grows with dv and the curve can be inverted by
        [`threshold`][momentum_highway.injury.InjuryCurve.threshold].
    dv_valid_max : float or None
        Optional validity limit, m/s; beyond it
        [`probability`][momentum_highway.injury.InjuryCurve.probability] returns NaN, because a
        number from outside the fitted range would look trustworthy and is not (the rear-end
        MAIS1+ curve, paper Fig. 2).

    Examples
    --------
    >>> curve = nhtsa_curve("frontal", "MAIS3+")
    >>> curve.kind, curve.level, 0.0 < curve.probability(10.0) < 1.0
    ('frontal', 'MAIS3+', True)
    """

    level: str
    kind: Literal["frontal", "rear"]
    b0: float
    b1: float
    dv_valid_max: float | None = None

    def __post_init__(self) -> None:
        check_choice("kind", self.kind, set(KINDS))
        if not (math.isfinite(self.b0)):
            raise ValueError(f"b0 must be finite (got {self.b0!r})")
        if not (math.isfinite(self.b1) and self.b1 > 0):
            raise ValueError(f"b1 must be finite and > 0 (got {self.b1!r})")
        if self.dv_valid_max is not None and not (
            math.isfinite(self.dv_valid_max) and self.dv_valid_max > 0
        ):
            raise ValueError(f"dv_valid_max must be finite and > 0 (got {self.dv_valid_max!r})")

    @property
    def name(self) -> str:
        """Readable label, e.g. ``"rear MAIS3+"``."""
        return f"{self.kind} {self.level}"

    def probability(self, dv: ArrayLike) -> float | np.ndarray:
        """Probability of an injury of this level or worse for a speed change ``dv`` (m/s).

        Broadcasts over arrays and returns a float for scalar input. Values above
        ``dv_valid_max`` give NaN: the curve is not defined there, and NaN propagates so a
        caller cannot mistake it for a risk estimate.

        Parameters
        ----------
        dv : float or array_like
            The speed change, m/s (finite, >= 0: a speed change is a magnitude).

        Returns
        -------
        float or numpy.ndarray
            The probability, in (0, 1); NaN above ``dv_valid_max``.

        Raises
        ------
        ValueError
            For a NaN, infinite or negative ``dv`` (rather than silently producing a
            probability).

        Examples
        --------
        >>> from momentum_highway.units import kmh
        >>> round(nhtsa_curve("rear", "MAIS3+").probability(kmh(30.86)), 4)
        0.01
        """
        dv = as_nonnegative("dv", dv)
        p = _logistic(self.b0 + self.b1 * (dv / MPH))
        if self.dv_valid_max is not None:
            p = np.where(dv > self.dv_valid_max, np.nan, p)
        return _out(p)

    def threshold(self, p: float) -> float:
        r"""Speed change at which this curve's probability equals ``p``.

        The inverse logistic, $\Delta v_{\text{mph}} = (\ln\frac{p}{1 - p} - b_0) / b_1$,
        converted to m/s. This is how the paper's speed-control thresholds are chosen
        (1 % MAIS3+).

        Parameters
        ----------
        p : float
            The injury probability, in (0, 1).

        Returns
        -------
        float
            The speed change, m/s.

        Raises
        ------
        ValueError
            For ``p`` outside (0, 1), or an answer outside the curve's domain: below 0 (the
            curve already exceeds ``p`` at rest, e.g. MAIS1+ at 1 %) or above
            ``dv_valid_max`` (the curve is not valid there).

        Examples
        --------
        The 1 % MAIS3+ threshold of the rear-end curve, the paper's cap on the risk to
        others:

        >>> from momentum_highway.units import to_kmh
        >>> round(to_kmh(nhtsa_curve("rear", "MAIS3+").threshold(0.01)), 2)
        30.86
        """
        p = check_in_range("p", p, 0.0, 1.0, low_open=True, high_open=True)
        logit = math.log(p) - math.log1p(-p)
        dv = (logit - self.b0) / self.b1 * MPH
        if dv < 0:
            raise ValueError(
                f"p={p!r} is below the {self.name} risk at dv = 0 "
                f"({float(self.probability(0.0)):.4g}); no dv >= 0 gives it"
            )
        if self.dv_valid_max is not None and dv > self.dv_valid_max:
            raise ValueError(
                f"the {self.name} threshold for p={p!r} is {dv / KMH:.2f} km/h, beyond the "
                f"curve's validity limit dv_valid_max = {self.dv_valid_max / KMH:.2f} km/h"
            )
        return dv


def _curves(kind: Literal["frontal", "rear"], table: dict[str, tuple[float, float]],
            limits: Mapping[str, float] | None = None) -> Mapping[str, InjuryCurve]:
    limits = limits or {}
    return MappingProxyType(
        {lvl: InjuryCurve(lvl, kind, b0, b1, limits.get(lvl)) for lvl, (b0, b1) in table.items()}
    )


# DESIGN.md table (Wang 2022, DOT HS 813 219): level -> (b0, b1 per mph).
NHTSA_FRONTAL: Mapping[str, InjuryCurve] = _curves(
    "frontal",
    {
        "MAIS1+": (-1.4930, 0.0854),
        "MAIS2+": (-4.9429, 0.1425),
        "MAIS3+": (-6.9774, 0.1620),
        "MAIS4+": (-8.4254, 0.1586),
        "MAIS5+": (-8.8355, 0.1566),
        "fatal": (-9.0422, 0.1571),
    },
)
"""Frontal-collision curves (risk to the striking vehicle's occupants), read-only mapping."""

NHTSA_REAR: Mapping[str, InjuryCurve] = _curves(
    "rear",
    {
        "MAIS1+": (-1.8199, 0.0671),
        "MAIS2+": (-6.1818, 0.1482),
        "MAIS3+": (-8.0329, 0.1793),
        "MAIS4+": (-11.8787, 0.2210),
        "MAIS5+": (-12.1944, 0.2276),
        "fatal": (-12.1982, 0.2255),
    },
    limits={"MAIS1+": REAR_MAIS1_DV_VALID_MAX},
)
"""Rear-end curves (risk to the struck vehicle's occupants), read-only mapping.

The MAIS1+ curve is limited to dv <= 85 km/h (paper, Fig. 2 caption)."""


def nhtsa_curve(kind: str, level: str) -> InjuryCurve:
    """Look up a curve by kind and level, with a clear error.

    Parameters
    ----------
    kind : {"frontal", "rear"}
        The collision: ``frontal`` for the striking vehicle, ``rear`` for the struck one.
    level : str
        One of [`LEVELS`][momentum_highway.injury.LEVELS], e.g. ``"MAIS3+"``.

    Returns
    -------
    InjuryCurve
        The curve of [`NHTSA_FRONTAL`][momentum_highway.injury.NHTSA_FRONTAL] or
        [`NHTSA_REAR`][momentum_highway.injury.NHTSA_REAR].

    Raises
    ------
    ValueError
        For an unknown kind or level (the message lists the choices).
    """
    check_choice("kind", kind, set(KINDS))
    check_choice("level", level, set(LEVELS))
    return (NHTSA_FRONTAL if kind == "frontal" else NHTSA_REAR)[level]


def paper_thresholds() -> dict[str, float]:
    """The speed-control thresholds exactly as the paper states them, in m/s.

    ``dv_self_max`` = 23.19 km/h (frontal curve, striking vehicle) and ``dv_other_max`` =
    30.86 km/h (rear-end curve, struck vehicle), paper Sec. III-A. The presets use these so
    results compare with the paper; [`derived_thresholds`][momentum_highway.injury.derived_thresholds] gives what the curves give.
    """
    return {"dv_self_max": kmh(_PAPER_DV_SELF_MAX_KMH), "dv_other_max": kmh(_PAPER_DV_OTHER_MAX_KMH)}


def derived_thresholds(p: float = 0.01, level: str = "MAIS3+") -> dict[str, float]:
    """Thresholds (m/s) computed from the curves: the dv where risk of ``level`` equals ``p``.

    ``dv_self_max`` comes from the frontal curve (the striking vehicle hits with its front),
    ``dv_other_max`` from the rear-end curve (the struck vehicle is hit from behind), the
    pairing the paper uses in Sec. III-A.

    With the defaults (1 % MAIS3+) the rear-end curve gives 30.86 km/h, matching the paper's
    ``dv_other_max``. The frontal curve gives about 23.67 km/h (14.70 mph), not the paper's
    23.19 km/h: with DESIGN.md's coefficients (b0 = -6.9774, b1 = 0.1620 / mph) 23.19 km/h is
    a 0.954 % risk, and reproducing 23.19 km/h at exactly 1 % would need b1 of about 0.1653 /
    mph. The paper does not say how it obtained 23.19, so the cause is unknown (a different
    coefficient set or rounding in the authors' source is plausible). DESIGN.md's decision:
    presets use the paper's 23.19 km/h ([`paper_thresholds`][momentum_highway.injury.paper_thresholds]) so results compare with
    the paper, and this function lets a user derive thresholds from any curve and
    probability instead.

    Parameters
    ----------
    p : float, default 0.01
        The injury probability, in (0, 1).
    level : str, default "MAIS3+"
        One of [`LEVELS`][momentum_highway.injury.LEVELS].

    Returns
    -------
    dict of str to float
        ``dv_self_max`` and ``dv_other_max``, m/s.

    Raises
    ------
    ValueError
        For an unknown level, or (from
        [`InjuryCurve.threshold`][momentum_highway.injury.InjuryCurve.threshold]) a ``p``
        outside (0, 1) or a threshold outside its curve's domain, e.g. MAIS1+ at 1 %.

    Examples
    --------
    >>> from momentum_highway.units import to_kmh
    >>> {k: round(to_kmh(v), 2) for k, v in derived_thresholds().items()}
    {'dv_self_max': 23.67, 'dv_other_max': 30.86}
    """
    check_choice("level", level, set(LEVELS))
    return {
        "dv_self_max": NHTSA_FRONTAL[level].threshold(p),
        "dv_other_max": NHTSA_REAR[level].threshold(p),
    }


def _threshold_kmh(curve: InjuryCurve, p: float) -> float | None:
    """The curve's threshold in km/h, or None when it lies outside the curve's domain."""
    try:
        return float(to_kmh(curve.threshold(p)))
    except ValueError:
        return None


def threshold_table_kmh(p: float = THRESHOLD_P) -> dict[str, dict[str, float | None]]:
    """Every curve's threshold at risk ``p``, in km/h (for tables and plots).

    Parameters
    ----------
    p : float, default THRESHOLD_P
        The injury probability, in (0, 1) (the paper's 1 %).

    Returns
    -------
    dict
        ``{kind: {level: threshold in km/h, or None}}``: None where the threshold lies
        outside the curve's domain (below 0 or beyond ``dv_valid_max``).

    Raises
    ------
    ValueError
        For ``p`` outside (0, 1) (checked first, so it is not taken for a threshold outside
        every curve's domain).
    """
    p = check_in_range("p", p, 0.0, 1.0, low_open=True, high_open=True)
    return {
        "frontal": {lvl: _threshold_kmh(NHTSA_FRONTAL[lvl], p) for lvl in LEVELS},
        "rear": {lvl: _threshold_kmh(NHTSA_REAR[lvl], p) for lvl in LEVELS},
    }
