"""Number formatting shared by the report's claims and its tables: ``n/a`` for missing values.

Why one place: a claim's "ours" text and the tables quote the same numbers, and they must read
the same way in both.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

__all__ = ["fci", "fnum", "fpct"]


def fnum(x: Any, fmt: str = ".2f") -> str:
    """``x`` formatted with ``fmt``, or ``n/a`` for None, NaN and inf.

    Parameters
    ----------
    x : float or None
        The number.
    fmt : str, default ".2f"
        A format spec.

    Returns
    -------
    str

    Examples
    --------
    >>> fnum(3.14159), fnum(None), fnum(float("nan"))
    ('3.14', 'n/a', 'n/a')
    """
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return format(float(x), fmt)


def fpct(x: Any) -> str:
    """A fraction as a percentage with one decimal (``0.125`` -> ``12.5 %``), or ``n/a``.

    Parameters
    ----------
    x : float or None
        The fraction; ``n/a`` for None, NaN and inf, as
        [`fnum`][momentum_highway.report.format.fnum].

    Returns
    -------
    str

    Examples
    --------
    >>> fpct(0.125), fpct(None), fpct(float("nan"))
    ('12.5 %', 'n/a', 'n/a')
    """
    if x is None or not math.isfinite(float(x)):
        return "n/a"
    return f"{100 * float(x):.1f} %"


def fci(ci: Sequence[float] | None, fmt: str = ".3f") -> str:
    """`` [lo, hi]`` of a confidence interval, or nothing when there is none (one run).

    Parameters
    ----------
    ci : sequence of float or None
        ``[low, high]``.
    fmt : str, default ".3f"
        A format spec of each bound ([`fnum`][momentum_highway.report.format.fnum]).

    Returns
    -------
    str
        With a leading space, to follow the value.

    Examples
    --------
    >>> fci([0.1, 0.25]), fci(None)
    (' [0.100, 0.250]', '')
    """
    return "" if not ci else f" [{fnum(ci[0], fmt)}, {fnum(ci[1], fmt)}]"
