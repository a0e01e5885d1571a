"""The speed actuations of [`momentum_highway.actuation`][momentum_highway.actuation] on SUMO vehicles, through TraCI.

SUMO gives a vehicle's car-following model one desired speed, the lane's limit times the
vehicle's speed factor (bounded by its vType's maxSpeed), and bounds the speed by it too
(measured: a SUMO IDM vehicle at 30 m/s whose desired speed drops to 20 m/s brakes at 6 m/s^2,
then at its ``decel`` of 5 m/s^2 and stops at exactly 20, where highway-env's IDM approaches 20
from above for seconds). So:

``cap``
    ``vehicle.setSpeedFactor(``v*`` / lane limit)``: the desired speed is ``v*``, the bound is ``v*``,
    reached at the model's own braking and at least at ``decel``. (``setMaxSpeed``, which this
    engine used before, is the same bound reached at ``emergencyDecel``: 9 m/s^2 for a
    Krauss passenger car.)
``hold``
    ``vehicle.setSpeed(``v*``)`` in SUMO's default speed mode: the speed is commanded to ``v*``, within
    ``accel``/``decel`` and the safe speed to the leader, as the paper's authors do.
``target``
    with Krauss, the same as ``cap``: Krauss's desired speed is its bound (it has no free-road
    term that could approach a speed from above). With the IDM, the bound is SUMO's, not the
    IDM's: while a vehicle is above its ``v*``, the engine drives it by highway-env's IDM formula
    with v0 = ``v*`` (the batch engine's [`idm_acceleration`][momentum_highway.engines.batch.idm_acceleration],
    with the leader SUMO reports), commanded each SUMO step through ``setSpeed`` within SUMO's
    safe speed; once at or below ``v*`` it is SUMO's IDM again with the desired speed ``v*``.
"""

from __future__ import annotations

import math
from typing import Any

from momentum_highway.actuation import check_speed_actuation

__all__ = ["SumoActuator"]

SPEED_MODE_DEFAULT = 31
"""SUMO's default speed mode (safe speed, accel, decel, right of way, red lights), and the one
for the IDM ``target`` drive: the same without the decel bound, so highway-env's IDM may brake
up to its ACC_MAX as it does in the other engines (SUMO's emergencyDecel, set to it)."""
SPEED_MODE_NO_DECEL_BOUND = 27
TARGET_MARGIN = 1e-3
"""m/s above ``v*`` from which the IDM ``target`` drive takes over (below: SUMO's own IDM)."""
LEADER_RANGE = 300.0
"""m, how far ahead the IDM ``target`` drive looks for a leader (the IDM's term is negligible
beyond: 1.5 s x 36 m/s and the jam gap give a desired gap of 60 m, (60 / 300)^2 = 0.04)"""


class _Advice:
    __slots__ = ("ref", "limit", "factor", "held", "driving")

    def __init__(self) -> None:
        self.ref = math.nan
        self.limit = math.nan
        self.factor = 1.0
        self.held: float | None = None
        self.driving = False


class SumoActuator:
    """Applies each vehicle's ``v*`` in one SUMO simulation under one speed actuation.

    ``advise`` once per control tick per vehicle on the controlled road (``v*`` NaN: no advice,
    the vehicle is released); ``after_step`` after every SUMO step (only the IDM ``target``
    drive acts there); ``forget`` when a vehicle leaves.
    """

    def __init__(self, sim: Any, mode: str, car_following_model: str, step_length: float,
                 lengths: dict[str, float], idm_params: Any = None) -> None:
        self.sim = sim
        self.mode = check_speed_actuation(mode)
        self.dt = float(step_length)
        self.lengths = lengths
        self.drive_idm = self.mode == "target" and car_following_model == "IDM"
        if self.drive_idm:
            from momentum_highway.engines.batch import IDM_PARAMS

            self.idm = idm_params or IDM_PARAMS
        self.advice: dict[str, _Advice] = {}

    # --- per control tick ----------------------------------------------------------------
    def advise(self, vid: str, ref: float, limit: float, speed: float) -> None:
        """``v*`` ``ref`` (m/s, NaN: none) for vehicle ``vid`` on a lane limited to ``limit``,
        driving at ``speed`` now."""
        adv = self.advice.get(vid)
        if math.isnan(ref):
            if adv is not None:
                self._release(vid, adv)
                del self.advice[vid]
            return
        if adv is None:
            adv = self.advice[vid] = _Advice()
        adv.ref, adv.limit = float(ref), float(limit)
        if self.mode == "hold":
            if adv.held is None or abs(adv.held - adv.ref) > 1e-9:
                self.sim.vehicle.setSpeed(vid, adv.ref)
                adv.held = adv.ref
            return
        if self.drive_idm and speed > adv.ref + TARGET_MARGIN:
            self._start_drive(vid, adv)
            self._drive(vid, adv, speed)
            return
        if adv.driving:
            self._stop_drive(vid, adv)
        self._set_factor(vid, adv, adv.ref / adv.limit)

    def forget(self, vid: str) -> None:
        self.advice.pop(vid, None)

    # --- per SUMO step -------------------------------------------------------------------
    def after_step(self, state: dict[str, dict[int, Any]], speed_var: int) -> None:
        """After a SUMO step: the next speed of every vehicle the IDM ``target`` drive holds."""
        if not self.drive_idm:
            return
        for vid, adv in self.advice.items():
            if not adv.driving:
                continue
            s = state.get(vid)
            if s is None:
                continue
            speed = float(s[speed_var])
            if speed > adv.ref + TARGET_MARGIN:
                self._drive(vid, adv, speed, state, speed_var)
            else:
                self._stop_drive(vid, adv)
                self._set_factor(vid, adv, adv.ref / adv.limit)

    # --- helpers ---------------------------------------------------------------------------
    def _set_factor(self, vid: str, adv: _Advice, factor: float) -> None:
        if abs(factor - adv.factor) > 1e-12:
            self.sim.vehicle.setSpeedFactor(vid, factor)
            adv.factor = factor

    def _release(self, vid: str, adv: _Advice) -> None:
        if adv.driving:
            self._stop_drive(vid, adv)
        if adv.held is not None:
            self.sim.vehicle.setSpeed(vid, -1.0)
        self._set_factor(vid, adv, 1.0)

    def _start_drive(self, vid: str, adv: _Advice) -> None:
        if not adv.driving:
            # The desired speed back to the vehicle's own, so SUMO's bound does not bind.
            self._set_factor(vid, adv, 1.0)
            self.sim.vehicle.setSpeedMode(vid, SPEED_MODE_NO_DECEL_BOUND)
            adv.driving = True

    def _stop_drive(self, vid: str, adv: _Advice) -> None:
        self.sim.vehicle.setSpeed(vid, -1.0)
        self.sim.vehicle.setSpeedMode(vid, SPEED_MODE_DEFAULT)
        adv.driving = False

    def _drive(self, vid: str, adv: _Advice, speed: float,
               state: dict[str, dict[int, Any]] | None = None, speed_var: int = -1) -> None:
        from momentum_highway.engines.batch import idm_acceleration

        p = self.idm
        length = self.lengths[vid]
        lead = self.sim.vehicle.getLeader(vid, LEADER_RANGE)
        if lead and lead[0]:
            lid, gap = lead
            lead_state = state.get(lid) if state is not None else None
            v_lead = (float(lead_state[speed_var]) if lead_state is not None
                      else float(self.sim.vehicle.getSpeed(lid)))
            lead_len = self.lengths.get(lid, length)
            # SUMO's gap excludes the follower's minGap (the jam distance): centre distance.
            distance = gap + p.jam_distance + 0.5 * (length + lead_len)
        else:
            v_lead, lead_len, distance = 0.0, length, math.inf
        acc = float(idm_acceleration(speed, adv.ref, distance, v_lead, length, lead_len, p))
        acc = min(max(acc, -p.acc_max), p.acc_max)
        self.sim.vehicle.setSpeed(vid, max(speed + acc * self.dt, 0.0))
