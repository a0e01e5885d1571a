"""``MomentumSpeedControl``: the paper's speed control (Level 2) on any highway-env task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from momentum_highway._validation import as_nonnegative, check_choice, check_in_range
from momentum_highway.controllers.speed import MomentumSpeedController
from momentum_highway.envs.wrappers.base import MomentumWrapper
from momentum_highway.envs.wrappers.layer import SPEED_DEFAULTS, check_seed, part_rng

__all__ = ["EGO_MODES", "MomentumSpeedControl", "SpeedPolicy"]

COMPLIANCE_STREAM = 2
"""Stream of the episode's seed that compliance is drawn from (see ``layer.part_rng``)."""

EGO_MODES = ("advice", "cap", "none")


class SpeedPolicy:
    """Who follows v*: a ``compliance`` share of the other vehicles, and the agent per ``ego``.

    A compliant vehicle's target speed is min(its own target, v*) at every frame, with v* of
    the last control tick. Its own target is what the env (or its behaviour model) last set:
    a change the wrapper did not write (``intersection-v0`` sets 0 for a vehicle that must
    yield, and the lane's limit once it may go) becomes the vehicle's own target, so the
    momentum cap only ever lowers what the task asks for.
    """

    def __init__(self, compliance: float, ego: str, seed: int | None) -> None:
        self.compliance = check_in_range("compliance", compliance, 0.0, 1.0)
        self.ego = check_choice("ego", ego, EGO_MODES)
        self.reseed(check_seed("seed", seed))

    def reseed(self, seed: int | None) -> None:
        self.rng = part_rng(seed, COMPLIANCE_STREAM)

    def begin_episode(self) -> None:
        """Nothing to forget: compliance lives on the vehicles, which are new each episode."""

    def apply(self, vehicles: list, is_ego: list[bool]) -> None:
        """At a control tick, after ``reference_speed`` (v*) was written on every vehicle."""
        for veh, ego in zip(vehicles, is_ego, strict=True):
            if ego:
                veh.compliant = False
                if self.ego == "none":
                    veh.reference_speed = np.nan
            elif not hasattr(veh, "compliant"):
                # Drawn once per vehicle, at its first tick, in road order; one draw per
                # vehicle even when it cannot comply, so the stream does not depend on it.
                draw = self.rng.random()
                veh.compliant = bool(draw < self.compliance) and hasattr(veh, "target_speed")
        self.hold(vehicles, is_ego)

    def hold(self, vehicles: list, is_ego: list[bool]) -> None:
        """Every frame: compliant targets at most v*; under ``ego="cap"`` the agent's too."""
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
        if not followers:
            return
        own = []
        for veh in followers:
            written = getattr(veh, "momentum_written_target", None)
            if written is None or veh.target_speed != written:
                veh.own_target_speed = float(veh.target_speed)
            own.append(veh.own_target_speed)
        for veh, target in zip(followers, np.minimum(own, refs).tolist(), strict=True):
            veh.target_speed = veh.momentum_written_target = target

    def actuate(self, vehicles: list, is_ego: list[bool], dt: float) -> None:
        """Before every frame: nothing yet (v* acts through the target speeds)."""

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
    whatever the policy frequency) every vehicle gets v* = max(v_min, min(v_max, min_j (v_j +
    r_ij))) over the vehicles ahead of it on the same highway-env edge (any lane), not faster,
    within ``radius`` m (> 0), with the closing-speed caps r_ij from ``dv_self_max`` /
    ``dv_other_max`` (m/s, > 0): the same ``MomentumSpeedController`` and ``vehicle_arrays``
    as our envs. ``v_min`` (m/s, >= 0) is the road minimum.

    ``compliance`` (in [0, 1]): the share of the other vehicles, chosen per vehicle with the
    wrapper's own generator (``seed``: None or an integer >= 0, then reset's seed), whose IDM
    target speed is held at min(own target, v*); the others keep their own target.

    ``ego``: ``"advice"`` (default) reports the agents' v* in ``info["momentum"]`` only;
    ``"cap"`` also caps each agent's speed at its v*; ``"none"`` leaves the agents out.

    Masses come from :class:`MassAssignment`, which must wrap the same env (inside or outside
    this wrapper). Adds ``info["momentum"]`` (see ``momentum_highway.envs.wrappers.layer``).
    """

    def __init__(self, env: gym.Env, dv_self_max: float = SPEED_DEFAULTS.dv_self_max,
                 dv_other_max: float = SPEED_DEFAULTS.dv_other_max,
                 radius: float = SPEED_DEFAULTS.radius, period: float = SPEED_DEFAULTS.period,
                 compliance: float = 1.0, ego: str = "advice", v_min: float = 0.0,
                 seed: int | None = None, *, risk_weight: float = 0.0) -> None:
        self.controller = MomentumSpeedController(dv_self_max, dv_other_max, radius, period)
        self.policy = SpeedPolicy(compliance, ego, seed)
        self.v_min = float(as_nonnegative("v_min", v_min))
        super().__init__(env, risk_weight=risk_weight, dv_self_max=dv_self_max,
                         dv_other_max=dv_other_max, radius=radius, period=period,
                         compliance=compliance, ego=ego, v_min=v_min, seed=seed)
        self.layer.plug("speed", self.policy, "MomentumSpeedControl")
        self.layer.set_speed_controller(self.controller, self.v_min)
