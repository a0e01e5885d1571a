"""Early, explicit input checks shared by every module.

Each check names the offending parameter and the allowed range, so a bad preset or a NaN
coming out of a simulator fails where it enters, not ten calls later.
"""

from __future__ import annotations

import difflib
import math
import warnings
from collections.abc import Callable, Iterable, Mapping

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


_PLAIN_NUMBERS = (float, int)
"""Python's own numbers (``type`` exactly, so not bool): checked without numpy, since these
checks run on settings once per control period and numpy's calls cost microseconds each."""


def as_finite(name: str, value: ArrayLike) -> np.ndarray:
    if type(value) in _PLAIN_NUMBERS:
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite (got {value!r})")
        return np.asarray(value, dtype=float)
    arr = as_float_array(name, value)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (got {value!r})")
    return arr


def as_positive(name: str, value: ArrayLike) -> np.ndarray:
    arr = as_finite(name, value)
    if (value <= 0) if type(value) in _PLAIN_NUMBERS else np.any(arr <= 0):
        raise ValueError(f"{name} must be > 0 (got {value!r})")
    return arr


def as_nonnegative(name: str, value: ArrayLike) -> np.ndarray:
    arr = as_finite(name, value)
    if (value < 0) if type(value) in _PLAIN_NUMBERS else np.any(arr < 0):
        raise ValueError(f"{name} must be >= 0 (got {value!r})")
    return arr


def as_speed(name: str, value: ArrayLike, *, inf_ok: bool = False) -> np.ndarray:
    """Vehicle speeds in m/s, checked the same way by the physics and the controller API.

    Finite numbers (with ``inf_ok``, +inf too: "no vehicle ahead" in
    [`reference_speed`][momentum_highway.physics.reference_speed]). A negative speed is a vehicle
    reversing, which highway-env's vehicles do (down to their ``MIN_SPEED`` of -40 m/s, e.g.
    when IDM brakes to a stop); the engines pass those speeds, so it is accepted by both APIs
    and the formula applies as it is.
    """
    arr = as_float_array(name, value)
    bad = np.isnan(arr) | (arr == -np.inf) | ((arr == np.inf) & (not inf_ok))
    if np.any(bad):
        what = "finite, or inf for no vehicle ahead" if inf_ok else "finite"
        raise ValueError(f"{name} must be a speed in m/s ({what}), got {value!r}")
    return arr


def speed_limits(v_min: ArrayLike, v_max: ArrayLike, valid: ArrayLike | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``(v_min, v_max)`` of the reference-speed formula: the one check of both APIs.

    Each must be finite and >= 0 (``valid``: only where it is True; padded entries may hold
    any placeholder). One rule where a vehicle's ``v_max`` is below ``v_min``: **v_max wins**,
    ``v_min`` is lowered to it. A vehicle is never asked for more than it can do: a road
    minimum above a vehicle's maximum (a stranded car on a 60 km/h-minimum highway) gives way
    to the maximum, in [`reference_speed`][momentum_highway.physics.reference_speed] and in
    [`reference_speeds`][momentum_highway.controllers.speed.MomentumSpeedController.reference_speeds] alike.
    """
    v_min_in, v_max_in = v_min, v_max
    v_min, v_max = as_float_array("v_min", v_min), as_float_array("v_max", v_max)
    shape = check_shapes("v_min and v_max", v_min=v_min, v_max=v_max)
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        shape = check_shapes("v_min, v_max and valid", v_min=v_min, v_max=v_max, valid=valid)
        v_min = np.where(valid, v_min, 0.0)
        v_max = np.where(valid, v_max, 0.0)
    for name, arr, given in (("v_min", v_min, v_min_in), ("v_max", v_max, v_max_in)):
        if not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise ValueError(f"{name} must be a speed >= 0 in m/s (finite), got {given!r}")
    v_max = np.broadcast_to(v_max, shape)
    return np.minimum(np.broadcast_to(v_min, shape), v_max), v_max


def as_scalar(name: str, value: object, check: Callable[[str, ArrayLike], np.ndarray] = as_finite
              ) -> float:
    """One number, checked by ``check`` (`as_finite`, `as_positive`, ...); a list
    or an array is refused with the parameter's name, not a numpy TypeError."""
    arr = check(name, value)
    if arr.ndim != 0:
        raise ValueError(f"{name} must be a single number (got {value!r})")
    return float(arr)


def check_in_range(
    name: str, value: float, low: float, high: float, *, low_open: bool = False,
    high_open: bool = False,
) -> float:
    value = as_scalar(name, value, as_float_array)
    lo_ok = value > low if low_open else value >= low
    hi_ok = value < high if high_open else value <= high
    if not (np.isfinite(value) and lo_ok and hi_ok):
        lb = "(" if low_open else "["
        rb = ")" if high_open else "]"
        raise ValueError(f"{name} must be in {lb}{low}, {high}{rb} (got {value!r})")
    return value


def check_choice(name: str, value: object, choices) -> object:
    try:
        known = value in choices
    except TypeError:  # a list or a dict: unhashable, so certainly not a name
        known = False
    if not known:
        raise ValueError(f"{name} must be one of {sorted(choices)} (got {value!r})")
    return value


def check_bool(name: str, value: object) -> bool:
    # A string such as "yes" or "false" is truthy in Python; refuse it rather than guess.
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ValueError(f"{name} must be true or false (got {value!r})")


def check_positive_int(name: str, value: object, high: int | None = None) -> int:
    """An integer >= 1 (and <= ``high`` if given); 2.0 (from JSON, say) is one, 1.5, True and
    "2" are not."""
    integral = isinstance(value, (int, np.integer)) or (
        isinstance(value, (float, np.floating)) and float(value).is_integer())
    if (isinstance(value, (bool, np.bool_)) or not integral or value < 1
            or (high is not None and value > high)):
        allowed = ">= 1" if high is None else f"in [1, {high}]"
        raise ValueError(f"{name} must be an integer {allowed} (got {value!r})")
    return int(value)


def check_shapes(what: str, **arrays: np.ndarray) -> tuple[int, ...]:
    """The common shape of ``arrays``, or a ValueError naming each one's shape."""
    try:
        return np.broadcast_shapes(*(np.shape(a) for a in arrays.values()))
    except ValueError:
        shapes = ", ".join(f"{k} {np.shape(a)}" for k, a in arrays.items())
        raise ValueError(f"{what} must have matching shapes (got {shapes})") from None


def check_same_shape(**arrays: np.ndarray) -> tuple[int, ...]:
    """The one shape all ``arrays`` have (no broadcasting), or a ValueError naming them."""
    shapes = {k: np.shape(a) for k, a in arrays.items()}
    if len(set(shapes.values())) > 1:
        got = ", ".join(f"{k} {v}" for k, v in shapes.items())
        raise ValueError(f"{', '.join(shapes)} must have the same shape (got {got})")
    return next(iter(shapes.values()))


def split_list(name: str, value: str, key: Callable[[str], object] | None = None) -> list[str]:
    """``"a, b,c"`` -> ``["a", "b", "c"]``; an empty item (``"a,,b"``, ``"a,"``) or one
    listed twice (compared by ``key``, e.g. ``str.upper``) is refused, naming ``name``.

    Why refuse, not drop: ``A,,B`` is a typo for something; a dropped item means a study
    quietly runs less than was asked.
    """
    items = [s.strip() for s in str(value).split(",")]
    if not any(items):
        raise ValueError(f"{name}: no value given (got {value!r})")
    if "" in items:
        raise ValueError(f"{name}: empty item in {value!r} (a doubled, leading or trailing "
                         "comma)")
    keys = [key(i) if key else i for i in items]
    twice = sorted({str(k) for k in keys if keys.count(k) > 1})
    if twice:
        raise ValueError(f"{name}: {', '.join(twice)} listed twice in {value!r}")
    return items


class UnknownConfigKeyWarning(UserWarning):
    """A config key the env does not know (ignored); escalate with
    ``warnings.simplefilter("error", UnknownConfigKeyWarning)`` to make it an error."""


def warn_unknown_keys(what: str, given: Mapping[str, object], known: Iterable[str]) -> list[str]:
    """Warn once per key of ``given`` not in ``known``, naming the closest known key.

    Why a warning, not an error, even for a near miss of one of our own keys: highway-env
    users pass one config to several tasks and wrappers on purpose (``lanes_count`` of
    highway-v0 is a near miss of our ``lanes``), and highway-env itself ignores unknown keys.
    The warning names the key and the likely intended one in the first line the user sees.
    Returns the unknown keys.
    """
    known = list(known)
    unknown = [k for k in given if k not in known]
    for key in unknown:
        close = difflib.get_close_matches(str(key), known, n=1, cutoff=0.6)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        warnings.warn(f"{what}: unknown key {key!r} is ignored{hint}", UnknownConfigKeyWarning,
                      stacklevel=3)
    return unknown
