"""How a vehicle's speed is made to follow its reference speed ``v*``: the speed actuation.

The paper's Level 2 computes ``v*`` ([`momentum_highway.controllers.speed`][momentum_highway.controllers.speed]); it does not say
how a vehicle is made to drive it, and simulators do it differently. Three actuations, each
one physics whatever the engine (only the model's own limits differ):

``target``
    ``v*`` is the desired speed of the car-following model: the IDM's v0 = min(own, ``v*``). Above
    ``v*`` the IDM's free-road term, a_max (1 - (v / v0)^delta), brakes gently for a small excess
    (5 % above ``v*`` with delta 4: -0.65 m/s^2 for a_max 3) and hard for a large one.
``cap``
    as ``target``, and ``v*`` is also a hard bound on the speed: a vehicle above it brakes to it at
    least at the model's deceleration limit b, a = min(a_model, max((``v*`` - v) / dt, -b)), and
    never drives above it. SUMO bounds every vehicle this way by its desired speed.
``hold``
    the speed is commanded to ``v*`` each frame, up or down, within the model's acceleration
    limits and the safe speed to its leader: the model keeps its own desired speed (its
    acceleration a_model carries the leader term) and a = min(a_model, clip((``v*`` - v) / dt,
    -b, a_max)). This is TraCI ``vehicle.setSpeed(``v*``)`` in SUMO's default speed mode, which
    the paper's authors call on every vehicle on the protected road once per second.

A vehicle without advice (NaN ``v*``: not on the controlled road, not compliant) is left alone
in every mode. The functions broadcast over numpy arrays (engines with batch axes) and
accept scalars (a vehicle of the highway engine).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from momentum_highway._validation import as_positive, check_choice

__all__ = ["DEFAULT_SPEED_ACTUATION", "EGO_MODES", "SPEED_ACTUATIONS", "actuated_acceleration",
           "check_speed_actuation", "desired_speed"]

SPEED_ACTUATIONS: tuple[str, ...] = ("target", "cap", "hold")
"""The speed actuations, in the order the reports list them."""
EGO_MODES: tuple[str, ...] = ("advice", "cap", "none")
"""What the speed control does to an ego vehicle (an agent's): ``advice`` (reported only),
``cap`` (its speed is capped at ``v*``) or ``none``. Used by
[`MomentumSpeedControl`][momentum_highway.envs.wrappers.speed.MomentumSpeedControl]."""
DEFAULT_SPEED_ACTUATION = "target"
"""What the highway and batch engines did before the switch existed: ``v*`` as the IDM target."""


def check_speed_actuation(value: object) -> str:
    """Check that ``value`` names a speed actuation.

    Parameters
    ----------
    value : object
        The actuation asked for: one of
        [`SPEED_ACTUATIONS`][momentum_highway.actuation.SPEED_ACTUATIONS] (``"target"``,
        ``"cap"``, ``"hold"``).

    Returns
    -------
    str
        ``value``, as a string.

    Raises
    ------
    ValueError
        If ``value`` is not one of the actuations (the message names ``speed_actuation`` and
        lists them).
    """
    return str(check_choice("speed_actuation", value, SPEED_ACTUATIONS))


def desired_speed(mode: str, own: ArrayLike, reference: ArrayLike) -> np.ndarray:
    """The car-following model's desired speed under the actuation ``mode``.

    min(own, ``v*``) under ``target`` and ``cap``; ``own`` under ``hold`` (where ``v*`` acts on
    the acceleration instead, see
    [`actuated_acceleration`][momentum_highway.actuation.actuated_acceleration]). Where ``v*``
    is NaN (no advice), ``own`` in every mode.

    Parameters
    ----------
    mode : str
        The speed actuation, one of
        [`SPEED_ACTUATIONS`][momentum_highway.actuation.SPEED_ACTUATIONS].
    own : float or array_like
        The vehicle's own desired speed (the model's v0 without advice), m/s.
    reference : float or array_like
        The reference speed ``v*``, m/s (NaN: no advice); broadcasts with ``own``.

    Returns
    -------
    numpy.ndarray
        The desired speed, m/s, of the broadcast shape of ``own`` and ``reference`` (a new
        array).

    Raises
    ------
    ValueError
        If ``mode`` is not one of the actuations.
    """
    own = np.asarray(own, dtype=float)
    ref = np.asarray(reference, dtype=float)
    if check_speed_actuation(mode) == "hold":
        return np.broadcast_to(own, np.broadcast_shapes(own.shape, ref.shape)).copy()
    return np.where(np.isnan(ref), own, np.minimum(own, ref))


def actuated_acceleration(mode: str, acceleration: ArrayLike, speed: ArrayLike,
                          reference: ArrayLike, dt: float, *, decel_limit: float,
                          accel_limit: float) -> np.ndarray:
    """The acceleration (m/s^2) a vehicle applies over the next frame of ``dt`` s.

    Under ``target`` the model's command is returned unchanged. Otherwise, with ``reach`` =
    (``v*`` - v) / dt, the acceleration that reaches ``v*`` at the end of the frame: under
    ``cap`` min(a_model, max(reach, -b)), under ``hold`` min(a_model, clip(reach, -b, a_max)).
    Where ``v*`` is NaN (no advice) the model's command is kept in every mode.

    Parameters
    ----------
    mode : str
        The speed actuation, one of
        [`SPEED_ACTUATIONS`][momentum_highway.actuation.SPEED_ACTUATIONS].
    acceleration : float or array_like
        What the car-following model commands (a_model), m/s^2, with the desired speed of
        [`desired_speed`][momentum_highway.actuation.desired_speed].
    speed : float or array_like
        The vehicle's speed v now, m/s (not used under ``target``).
    reference : float or array_like
        The reference speed ``v*``, m/s (NaN: no advice); the arrays broadcast together.
    dt : float
        The frame length, s (> 0).
    decel_limit : float
        The model's comfortable deceleration b, m/s^2 (> 0).
    accel_limit : float
        The model's maximum acceleration a_max, m/s^2 (> 0; used under ``hold`` only).

    Returns
    -------
    numpy.ndarray
        The acceleration to apply, m/s^2, of the broadcast shape of ``acceleration`` and
        ``reference`` (and ``speed``, under ``cap`` and ``hold``); a new array.

    Raises
    ------
    ValueError
        If ``mode`` is not one of the actuations, or ``dt``, ``decel_limit`` or
        ``accel_limit`` is not finite and > 0.
    """
    mode = check_speed_actuation(mode)
    dt = float(as_positive("dt", dt))
    b = float(as_positive("decel_limit", decel_limit))
    a_max = float(as_positive("accel_limit", accel_limit))
    acc = np.asarray(acceleration, dtype=float)
    ref = np.asarray(reference, dtype=float)
    if mode == "target":
        return np.broadcast_to(acc, np.broadcast_shapes(acc.shape, ref.shape)).copy()
    # The acceleration that reaches v* exactly at the end of the frame (explicit Euler).
    reach = (ref - np.asarray(speed, dtype=float)) / dt
    bound = np.maximum(reach, -b) if mode == "cap" else np.clip(reach, -b, a_max)
    return np.where(np.isnan(ref), acc, np.minimum(acc, bound))
