"""The package's interval arithmetic, in one place: t quantile, mean with its 95 % t interval,
the Wilson interval of a proportion, paired and Welch differences, the ratio bootstrap.

Ground floor: imports only numpy and the standard library, so every layer (experiments,
plots, report, rl) can read it without an import cycle.

**One sign for every difference:** ``paired_difference(a, b)`` and ``welch_difference(a, b)``
are ``b - a``, *the change from a to b*: ``a`` is the baseline (the reference engine, the IDM
policy, the uncontrolled scenario), ``b`` what is compared with it. A positive difference
means ``b`` is larger.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "POISSON_ZERO_UPPER_975",
    "Z_975",
    "bootstrap_ratio",
    "finite_or_none",
    "mean_ci95",
    "paired_difference",
    "t_quantile_975",
    "welch_difference",
    "wilson_interval",
]

Z_975 = 1.959963984540054
"""The standard normal quantile z_{0.975}."""

# Two-sided 95 % Student-t quantiles t_{0.975, df} for df = 1 .. 30.
_T975 = (12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281,
         2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860,
         2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423)

POISSON_ZERO_UPPER_975 = 3.6888794541139363
"""The exact 95 % upper bound of a Poisson mean after zero events (-ln 0.025)."""


def finite_or_none(value: Any) -> float | None:
    """``value`` as a float, or None when it is None, NaN or infinite.

    Parameters
    ----------
    value : object
        None, or anything ``float()`` accepts.

    Returns
    -------
    float or None

    Raises
    ------
    TypeError, ValueError
        As ``float(value)``, for a value that is not a number.

    Examples
    --------
    >>> finite_or_none("2.5"), finite_or_none(float("nan")), finite_or_none(None)
    (2.5, None, None)
    """
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def t_quantile_975(df: int) -> float:
    """Student's t quantile t_{0.975, df}, the factor of every 95 % t interval here.

    Parameters
    ----------
    df : int
        Degrees of freedom, at least 1.

    Returns
    -------
    float
        From a table to df = 30, then the Cornish-Fisher expansion (error < 1e-4).

    Raises
    ------
    ValueError
        For ``df < 1``.

    Notes
    -----
    Why not scipy: it is not a dependency, and this is the only quantile the studies need.
    """
    if df < 1:
        raise ValueError(f"df must be >= 1 (got {df})")
    if df <= len(_T975):
        return _T975[df - 1]
    z, v = Z_975, float(df)
    return (z + (z**3 + z) / (4 * v) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * v**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * v**3))


def mean_ci95(values: Iterable[float | None], nonnegative: bool = False
              ) -> tuple[float | None, list[float] | None]:
    """Mean and t-based 95 % confidence interval of ``values``.

    Parameters
    ----------
    values : iterable of float or None
        None and non-finite entries are skipped.
    nonnegative : bool
        Clip the lower bound at 0, for quantities that cannot be negative (risks, times),
        where a negative bound from few runs means nothing.

    Returns
    -------
    tuple
        ``(None, None)`` without values and ``(mean, None)`` with one (one run says nothing
        about the spread between runs); else ``(mean, [low, high])``.
    """
    vals = np.array([v for v in (finite_or_none(x) for x in values) if v is not None])
    if vals.size == 0:
        return None, None
    mean = float(vals.mean())
    if vals.size < 2:
        return mean, None
    half = t_quantile_975(vals.size - 1) * float(vals.std(ddof=1)) / math.sqrt(vals.size)
    lo = max(0.0, mean - half) if nonnegative else mean - half
    return mean, [lo, mean + half]


def wilson_interval(k: int | None, n: int | None, z: float = Z_975
                    ) -> tuple[float | None, float | None]:
    """95 % Wilson score interval of the proportion ``k / n``.

    Parameters
    ----------
    k, n : int or None
        Successes and trials; ``(None, None)`` when ``k`` is None or ``n`` is 0 or None.
    z : float
        The normal quantile (default z_{0.975}).

    Returns
    -------
    tuple of float
        ``(low, high)`` inside [0, 1].

    Notes
    -----
    Why Wilson: it stays inside [0, 1] and is honest near 100 %, where the shares of scenario
    A sit and where the normal interval collapses to a point.
    """
    if k is None or not n:
        return None, None
    p, n = float(k) / n, float(n)
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    # At k = 0 (k = n) the bound is exactly 0 (1); the formula leaves a rounding residue.
    return (0.0 if k == 0 else max(0.0, centre - half),
            1.0 if k == n else min(1.0, centre + half))


def paired_difference(a: Mapping[Any, float | None], b: Mapping[Any, float | None],
                      pairs: Iterable[Any] | None = None) -> dict[str, Any]:
    """The paired difference ``b - a`` (the change from a to b) and its 95 % t interval.

    Parameters
    ----------
    a, b : mapping
        Run (or seed) -> number of each side; None and non-finite numbers do not count.
        ``a`` is the baseline.
    pairs : iterable, optional
        The keys that are paired (share a seed); default: the keys both sides have. Of them,
        those where both sides have a number count.

    Returns
    -------
    dict
        ``mean_a``, ``mean_b`` (each side over all its runs), ``runs_a``, ``runs_b``,
        ``pairs``, ``difference`` (mean of ``b[r] - a[r]``), ``difference_ci95`` and
        ``within_noise``: True when the interval holds 0, False when it does not, None when
        fewer than two pairs give no interval.
    """
    a_vals = [v for v in (finite_or_none(x) for x in a.values()) if v is not None]
    b_vals = [v for v in (finite_or_none(x) for x in b.values()) if v is not None]
    candidates = set(a) & set(b) if pairs is None else set(pairs)
    keys = sorted(r for r in candidates
                  if finite_or_none(a.get(r)) is not None and finite_or_none(b.get(r)) is not None)
    diff, ci = mean_ci95([float(b[r]) - float(a[r]) for r in keys])
    return {
        "mean_a": float(np.mean(a_vals)) if a_vals else None,
        "mean_b": float(np.mean(b_vals)) if b_vals else None,
        "runs_a": len(a_vals),
        "runs_b": len(b_vals),
        "pairs": len(keys),
        "difference": diff,
        "difference_ci95": ci,
        "within_noise": None if ci is None else bool(ci[0] <= 0.0 <= ci[1]),
    }


def welch_difference(a: Sequence[float | None], b: Sequence[float | None]
                     ) -> tuple[float, list[float]] | None:
    """Difference of means ``b - a`` of two independent samples and its Welch 95 % interval.

    Parameters
    ----------
    a, b : sequence of float or None
        The samples (None skipped); ``a`` is the baseline.

    Returns
    -------
    tuple or None
        ``(difference, [low, high])``; None with fewer than two values on a side. The
        Welch-Satterthwaite degrees of freedom are rounded down (a slightly wider interval).
    """
    x = np.array([v for v in (finite_or_none(v) for v in a) if v is not None], float)
    y = np.array([v for v in (finite_or_none(v) for v in b) if v is not None], float)
    if x.size < 2 or y.size < 2:
        return None
    vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    diff = float(y.mean() - x.mean())
    se = math.sqrt(vx + vy)
    if se == 0:
        return diff, [diff, diff]
    df = (vx + vy) ** 2 / (vx**2 / (x.size - 1) + vy**2 / (y.size - 1))
    half = t_quantile_975(max(1, int(math.floor(df)))) * se
    return diff, [diff - half, diff + half]


def bootstrap_ratio(num: np.ndarray, den: np.ndarray, scale: float = 1.0, *,
                    events: bool = False, resamples: int = 2000, seed: int = 0
                    ) -> tuple[float | None, list[float] | None]:
    """``scale * sum(num) / sum(den)`` and its 95 % percentile bootstrap over the units.

    Parameters
    ----------
    num, den : ndarray
        Per unit (episode) numerator and denominator (e.g. collisions and km driven).
    scale : float
        Factor of the ratio (e.g. 1e5 for "per 100 km" from metres).
    events : bool
        ``num`` counts events: with none at all the bootstrap would collapse to [0, 0], so
        the interval is then the exact Poisson one, ``[0, 3.69 / sum(den)] * scale``.
    resamples, seed : int
        The bootstrap's size and its generator's fixed seed (same data, same interval).

    Returns
    -------
    tuple
        ``(None, None)`` without data or with ``sum(den) <= 0``; ``(value, None)`` with one
        unit; else ``(value, [low, high])``.
    """
    num, den = np.asarray(num, float), np.asarray(den, float)
    if num.size == 0 or den.sum() <= 0:
        return None, None
    value = scale * float(num.sum() / den.sum())
    if events and num.sum() == 0:
        return 0.0, [0.0, scale * POISSON_ZERO_UPPER_975 / float(den.sum())]
    if num.size < 2:
        return value, None
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, num.size, size=(resamples, num.size))
    d = den[idx].sum(axis=1)
    ratios = scale * num[idx].sum(axis=1) / np.where(d > 0, d, np.nan)
    lo, hi = np.nanpercentile(ratios, [2.5, 97.5])
    return value, [float(lo), float(hi)]
