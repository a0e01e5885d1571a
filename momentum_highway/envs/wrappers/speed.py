"""``MomentumSpeedControl``: the paper's speed control (Level 2) on any highway-env task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from highway_env.vehicle.behavior import IDMVehicle

from momentum_highway._validation import as_nonnegative, as_scalar, check_choice
from momentum_highway.actuation import (
    DEFAULT_SPEED_ACTUATION,
    actuated_acceleration,
    check_speed_actuation,
    desired_speed,
)
from momentum_highway.controllers.speed import MomentumSpeedController
from momentum_highway.envs.wrappers.base import MomentumWrapper
from momentum_highway.envs.wrappers.layer import SPEED_DEFAULTS, check_seed
from momentum_highway.gate_process import child_stream
from momentum_highway.scenarios import Robustness
from momentum_highway.speed_process import SpeedProcess

__all__ = ["EGO_MODES", "MomentumSpeedControl", "SpeedPolicy", "comfort_limits"]

SPEED_STREAM = 2
"""Stream of the episode's seed that the speed process draws from: compliance, lost reports,
seen masses (see ``layer.part_rng``)."""

EGO_MODES = ("advice", "cap", "none")
"""What the speed control does to the ego vehicle: ``advice`` (reported only), ``cap`` (its speed
is capped at ``v*``) or ``none``.
"""


def comfort_limits(vehicle) -> tuple[float, float]:
    """(b, a_max) in m/s^2: the magnitude of the vehicle's comfortable deceleration and its
    comfortable acceleration, read from its behaviour class (``IDMVehicle``'s 5 and 3 for a
    class without them). Read at each use: ``intersection-v0`` sets its traffic class's
    ``COMFORT_ACC_MIN`` / ``COMFORT_ACC_MAX`` to -3 / 6 when it builds a scene."""
    b = abs(float(getattr(vehicle, "COMFORT_ACC_MIN", IDMVehicle.COMFORT_ACC_MIN)))
    a_max = float(getattr(vehicle, "COMFORT_ACC_MAX", IDMVehicle.COMFORT_ACC_MAX))
    return b, a_max


class SpeedPolicy:
    """Who follows ``v*``, and how: the vehicles the speed process finds compliant (a
    ``robustness.compliance`` share of the other vehicles, drawn per vehicle), the agent per
    ``ego``, each compliant vehicle under ``speed_actuation`` (``momentum_highway.actuation``).

    Under ``target`` and ``cap`` a compliant vehicle's target speed is min(its own target, ``v*``)
    at every frame, with ``v*`` of the last control tick. Its own target is what the env (or its
    behaviour model) last set: a change the wrapper did not write (``intersection-v0`` sets 0
    for a vehicle that must yield, and the lane's limit once it may go) becomes the vehicle's
    own target, so the momentum cap only ever lowers what the task asks for. Under ``hold``
    the target stays the vehicle's own. Under ``cap`` and ``hold`` the acceleration its
    behaviour model chose for the frame is then bounded ([`actuate`][momentum_highway.envs.wrappers.speed.SpeedPolicy.actuate]).
    """

    def __init__(self, robustness: Robustness, ego: str, seed: int | None,
                 speed_actuation: str = DEFAULT_SPEED_ACTUATION) -> None:
        self.robustness = robustness
        self.ego = check_choice("ego", ego, EGO_MODES)
        self.actuation = check_speed_actuation(speed_actuation)
        self.reseed(check_seed("seed", seed))

    @property
    def compliance(self) -> float:
        """The share of the other vehicles that follow ``v*``."""
        return self.robustness.compliance

    def reseed(self, seed: int | None) -> None:
        self._base = np.random.SeedSequence(seed, spawn_key=(SPEED_STREAM,))
        self._episodes = 0
        self.stream = self._base

    def begin_episode(self) -> None:
        """The episode's stream for the speed process's draws: the n-th child of the seed's
        stream at the n-th reset since it was seeded, so reset() without a seed moves on."""
        self.stream = child_stream(self._base, self._episodes)
        self._episodes += 1

    def apply(self, vehicles: list, is_ego: list[bool], compliant: np.ndarray) -> None:
        """At a control tick, after ``reference_speed`` (``v*``) was written on every vehicle;
        ``compliant``: the speed process's draw per vehicle."""
        for veh, ego, draw in zip(vehicles, is_ego, compliant.tolist(), strict=True):
            if ego:
                veh.compliant = False
                if self.ego == "none":
                    veh.reference_speed = np.nan
            else:
                veh.compliant = bool(draw) and hasattr(veh, "target_speed")
        self.hold(vehicles, is_ego)

    def hold(self, vehicles: list, is_ego: list[bool]) -> None:
        """Every frame: compliant targets per the actuation; under ``ego="cap"`` the agent's."""
        followers, refs = [], []
        for veh, ego in zip(vehicles, is_ego, strict=True):
            ref = getattr(veh, "reference_speed", None)
            if ref is None or np.isnan(ref):
                continue
            if ego:
                if self.ego == "cap":
                    self._cap_agent(veh, ref)
            elif getattr(veh, "compliant", False):
                followers.append(veh)
                refs.append(ref)
        if not followers or self.actuation == "hold":
            return
        own = []
        for veh in followers:
            written = getattr(veh, "momentum_written_target", None)
            if written is None or veh.target_speed != written:
                veh.own_target_speed = float(veh.target_speed)
            own.append(veh.own_target_speed)
        for veh, target in zip(followers, desired_speed(self.actuation, own, refs).tolist(),
                               strict=True):
            veh.target_speed = veh.momentum_written_target = target

    def actuate(self, vehicles: list, is_ego: list[bool], dt: float) -> None:
        """Before every frame, once the vehicles have chosen their actions: under ``cap`` and
        ``hold``, bound each compliant vehicle's acceleration for the frame by ``v*``; under
        ``ego="cap"``, bound the agents' by ``cap`` (their cap min(``v*``, v_max)), so no action
        of theirs, discrete or continuous, takes them above it within a frame.

        Works on any highway-env vehicle class, since every one stores what it will apply in
        ``action["acceleration"]`` before the road steps it; its own limits (b, a_max) come
        from [`comfort_limits`][momentum_highway.envs.wrappers.speed.comfort_limits]. One vectorised call per mode and set of limits.
        """
        groups: dict[tuple[str, float, float], list] = {}
        for veh, ego in zip(vehicles, is_ego, strict=True):
            if veh.crashed:
                continue
            if ego:
                if self.ego != "cap":
                    continue
                mode = "cap"
            elif self.actuation == "target" or not getattr(veh, "compliant", False):
                continue
            else:
                mode = self.actuation
            action = getattr(veh, "action", None)
            ref = getattr(veh, "reference_speed", None)
            if (isinstance(action, dict) and "acceleration" in action and ref is not None
                    and not np.isnan(ref)):
                cap = min(float(ref), float(veh.v_max)) if ego else float(ref)
                groups.setdefault((mode, *comfort_limits(veh)), []).append((veh, cap))
        for (mode, b, a_max), members in groups.items():
            group = [veh for veh, _ in members]
            commanded = [self._commanded(v) for v in group]
            acc = actuated_acceleration(
                mode, commanded, [v.speed for v in group], [cap for _, cap in members], dt,
                decel_limit=b, accel_limit=a_max)
            for veh, own, a in zip(group, commanded, acc.tolist(), strict=True):
                veh.action["acceleration"] = a
                veh.momentum_bounded_action = (veh.action, own)

    @staticmethod
    def _commanded(veh) -> float:
        """The acceleration the vehicle's model or agent commanded for this frame. A
        continuous action's dict lasts a whole policy period; once bounded here, its own value
        is the one kept beside it, so a bound applies to one frame only."""
        bounded = getattr(veh, "momentum_bounded_action", None)
        if bounded is not None and bounded[0] is veh.action:
            return bounded[1]
        return float(veh.action["acceleration"])

    @staticmethod
    def _cap_agent(veh, ref: float) -> None:
        # The kinematic model clips any action (discrete or continuous) at MAX_SPEED, so that
        # is the cap; a target speed (DiscreteMetaAction) is lowered too, so the agent's own
        # speed controller aims at the cap instead of pushing against it.
        cap = min(float(veh.v_max), float(ref))
        veh.MAX_SPEED = cap
        if getattr(veh, "target_speed", None) is not None:
            veh.target_speed = min(veh.target_speed, cap)


class MomentumSpeedControl(MomentumWrapper):
    """Momentum-based speed control (paper Sec. III) on any highway-env task.

    Once per ``period`` s (> 0) of simulated time (checked after every simulation frame,
    whatever the policy frequency) every vehicle gets ``v*`` = max(v_min, min(v_max, min_j (v_j +
    r_ij))) over the vehicles ahead of it on the same highway-env edge (any lane), not faster,
    within ``radius`` m (> 0), with the closing-speed caps r_ij from ``dv_self_max`` /
    ``dv_other_max`` (m/s, > 0): the same ``MomentumSpeedController`` and ``vehicle_arrays``
    as our envs. ``v_min`` (m/s, >= 0) is the road minimum.

    ``compliance`` (in [0, 1]): the share of the other vehicles that follow ``v*``; the others keep
    their own behaviour. The robustness options of the studies act as in every engine (the
    speed process, [`momentum_highway.speed_process`][momentum_highway.speed_process]): ``advice_delay_s`` (s, >= 0, a
    multiple of ``period``: the advice delivered now was computed that long ago),
    ``message_loss`` (in [0, 1): each vehicle's report of a period is lost with that
    probability and the controller keeps its last received one), ``mass_misreport`` (in
    [0, 1]: the share of the fleet's heaviest kind that declares ``mass_misreport_factor``, in
    (0, 1], times its mass) and ``mass_noise`` (>= 0: relative Gaussian error of the masses the
    controller sees). Every draw is per vehicle (and tick) from the wrapper's own stream
    (``seed``: None or an integer >= 0, then reset's seed). ``speed_actuation`` says how a compliant
    vehicle follows it (``momentum_highway.actuation``; dt = 1 / simulation_frequency, b and
    a_max its behaviour class's comfortable limits, 5 and 3 m/s^2 for highway-env's IDM):

    * ``"target"`` (default): ``v*`` is the desired speed of its car-following model, target
      speed = min(own target, ``v*``);
    * ``"cap"``: as ``"target"``, and ``v*`` also bounds its speed: after its behaviour model has
      chosen the frame's acceleration a, a = min(a, max((``v*`` - v) / dt, -b)); above ``v*`` it
      brakes to ``v*`` at least at b and never drives above it;
    * ``"hold"``: its speed is commanded to ``v*``, up or down, within its limits and the safe
      speed to its leader: its target stays its own and a = min(a, clip((``v*`` - v) / dt, -b,
      a_max)), a carrying the model's leader term.

    ``ego``: ``"advice"`` (default) reports the agents' ``v*`` in ``info["momentum"]`` only;
    ``"cap"`` also caps each agent's speed at its cap min(``v*``, v_max), at every frame and
    for any action: its target speed is lowered to the cap and its acceleration bounded as
    under ``speed_actuation="cap"`` (it never accelerates past the cap within a frame; above
    it, after ``v*`` dropped at a tick, it brakes at least at b); ``"none"`` leaves the agents
    out.

    Masses come from [`MassAssignment`][momentum_highway.envs.wrappers.mass.MassAssignment], which must wrap the same env (inside or outside
    this wrapper). Adds ``info["momentum"]`` (see ``momentum_highway.envs.wrappers.layer``).
    """

    def __init__(self, env: gym.Env, dv_self_max: float = SPEED_DEFAULTS.dv_self_max,
                 dv_other_max: float = SPEED_DEFAULTS.dv_other_max,
                 radius: float = SPEED_DEFAULTS.radius, period: float = SPEED_DEFAULTS.period,
                 compliance: float = 1.0, ego: str = "advice", v_min: float = 0.0,
                 seed: int | None = None, *, speed_actuation: str = DEFAULT_SPEED_ACTUATION,
                 advice_delay_s: float = 0.0, message_loss: float = 0.0,
                 mass_misreport: float = 0.0, mass_misreport_factor: float = 0.1,
                 mass_noise: float = 0.0, risk_weight: float = 0.0) -> None:
        self.controller = MomentumSpeedController(dv_self_max, dv_other_max, radius, period)
        robustness = Robustness(compliance=compliance, advice_delay_s=advice_delay_s,
                                message_loss=message_loss, mass_misreport=mass_misreport,
                                mass_misreport_factor=mass_misreport_factor,
                                mass_noise=mass_noise)
        # The process checks the options together (a delay of whole periods): refused here,
        # not at the first reset.
        SpeedProcess(self.controller, robustness=robustness, actuation=speed_actuation)
        self.policy = SpeedPolicy(robustness, ego, seed, speed_actuation)
        self.v_min = as_scalar("v_min", v_min, as_nonnegative)
        super().__init__(env, risk_weight=risk_weight, dv_self_max=dv_self_max,
                         dv_other_max=dv_other_max, radius=radius, period=period,
                         compliance=compliance, ego=ego, v_min=v_min, seed=seed,
                         speed_actuation=speed_actuation, advice_delay_s=advice_delay_s,
                         message_loss=message_loss, mass_misreport=mass_misreport,
                         mass_misreport_factor=mass_misreport_factor, mass_noise=mass_noise)
        self.layer.plug("speed", self.policy, "MomentumSpeedControl")
        self.layer.set_speed_controller(self.controller, self.v_min)
