"""Early, explicit input checks shared by every module.

Each check names the offending parameter and the allowed range, so a bad preset or a NaN
coming out of a simulator fails where it enters, not ten calls later.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def as_float_array(name: str, value: ArrayLike) -> np.ndarray:
    """``value`` as floats, or a ValueError that names the parameter (a word, None, a bool)."""
    if isinstance(value, (bool, np.bool_, str, bytes)) or value is None:
        raise ValueError(f"{name} must be a number (got {value!r})")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number (got {value!r})") from None


def as_finite(name: str, value: ArrayLike) -> np.ndarray:
    arr = as_float_array(name, value)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (got {value!r})")
    return arr


def as_positive(name: str, value: ArrayLike) -> np.ndarray:
    arr = as_finite(name, value)
    if np.any(arr <= 0):
        raise ValueError(f"{name} must be > 0 (got {value!r})")
    return arr


def as_nonnegative(name: str, value: ArrayLike) -> np.ndarray:
    arr = as_finite(name, value)
    if np.any(arr < 0):
        raise ValueError(f"{name} must be >= 0 (got {value!r})")
    return arr


def check_in_range(
    name: str, value: float, low: float, high: float, *, low_open: bool = False,
    high_open: bool = False,
) -> float:
    value = float(as_float_array(name, value))
    lo_ok = value > low if low_open else value >= low
    hi_ok = value < high if high_open else value <= high
    if not (np.isfinite(value) and lo_ok and hi_ok):
        lb = "(" if low_open else "["
        rb = ")" if high_open else "]"
        raise ValueError(f"{name} must be in {lb}{low}, {high}{rb} (got {value!r})")
    return value


def check_choice(name: str, value: object, choices) -> object:
    if value not in choices:
        raise ValueError(f"{name} must be one of {sorted(choices)} (got {value!r})")
    return value


def check_bool(name: str, value: object) -> bool:
    # A string such as "yes" or "false" is truthy in Python; refuse it rather than guess.
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ValueError(f"{name} must be true or false (got {value!r})")


def check_positive_int(name: str, value: object) -> int:
    # 2.0 (from JSON, say) is an integer; 1.5, True and "2" are not.
    integral = isinstance(value, (int, np.integer)) or (
        isinstance(value, (float, np.floating)) and float(value).is_integer())
    if isinstance(value, (bool, np.bool_)) or not integral or value < 1:
        raise ValueError(f"{name} must be an integer >= 1 (got {value!r})")
    return int(value)
