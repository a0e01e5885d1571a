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
    """``x`` formatted with ``fmt``, or ``n/a`` for None, NaN and inf."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return format(float(x), fmt)


def fpct(x: Any) -> str:
    """A fraction as a percentage with one decimal (``0.125`` -> ``12.5 %``), or ``n/a``."""
    return "n/a" if x is None else f"{100 * float(x):.1f} %"


def fci(ci: Sequence[float] | None, fmt: str = ".3f") -> str:
    """`` [lo, hi]`` of a confidence interval, or nothing when there is none (one run)."""
    return "" if not ci else f" [{fnum(ci[0], fmt)}, {fnum(ci[1], fmt)}]"
