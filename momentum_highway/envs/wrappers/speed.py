"""``MomentumSpeedControl``: the paper's speed control (Level 2) on any highway-env task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from highway_env.vehicle.behavior import IDMVehicle

from momentum_highway._validation import as_nonnegative, as_scalar, check_choice
from momentum_highway.actuation import (
    DEFAULT_SPEED_ACTUATION,
    EGO_MODES,
    actuated_acceleration,
    check_speed_actuation,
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


def comfort_limits(vehicle) -> tuple[float, float]:
    """A vehicle's comfortable deceleration and acceleration.

    Read from its behaviour class at each use (``intersection-v0`` sets its traffic class's
    ``COMFORT_ACC_MIN`` / ``COMFORT_ACC_MAX`` to -3 / 6 when it builds a scene).

    Parameters
    ----------
    vehicle : highway_env.vehicle.kinematics.Vehicle
        Any vehicle.

    Returns
    -------
    tuple of float
        (b, a_max), m/s^2: the magnitude of its ``COMFORT_ACC_MIN`` and its
        ``COMFORT_ACC_MAX`` (``IDMVehicle``'s 5 and 3 for a class without them).
    """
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
    behaviour model chose for the frame is then bounded
    ([`actuate`][momentum_highway.envs.wrappers.speed.SpeedPolicy.actuate]).

    Parameters
    ----------
    robustness : Robustness
        Compliance and the robustness options of the speed process
        ([`Robustness`][momentum_highway.scenarios.Robustness]).
    ego : str
        What the policy does to the agents: ``"advice"``, ``"cap"`` or ``"none"``
        (``EGO_MODES``).
    seed : int or None
        Seed of the speed process's draws (>= 0), on the speed control's own stream
        (``SPEED_STREAM``); None: fresh OS entropy until reset gives one.
    speed_actuation : str
        ``"target"``, ``"cap"`` or ``"hold"`` (``momentum_highway.actuation``).

    Raises
    ------
    ValueError
        For an unknown ``ego`` or ``speed_actuation``, or a bad seed.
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

    @property
    def bounds_accelerations(self) -> bool:
        """Whether [`actuate`][momentum_highway.envs.wrappers.speed.SpeedPolicy.actuate] can
        change any acceleration (``cap`` or ``hold``, or ``ego="cap"``)."""
        return self.actuation != "target" or self.ego == "cap"

    def reseed(self, seed: int | None) -> None:
        """Seed the speed process's draws; the next episode takes the seed's first stream.

        Parameters
        ----------
        seed : int or None
            Reset's seed (>= 0); None: fresh OS entropy.
        """
        self._base = np.random.SeedSequence(seed, spawn_key=(SPEED_STREAM,))
        self._episodes = 0
        self.stream = self._base

    def begin_episode(self) -> None:
        """The episode's stream for the speed process's draws: the n-th child of the seed's
        stream at the n-th reset since it was seeded, so reset() without a seed moves on."""
        self.stream = child_stream(self._base, self._episodes)
        self._episodes += 1

    def apply(self, vehicles: list, is_ego: list[bool], compliant: np.ndarray,
              agents: dict[int, int] | None = None) -> None:
        """At a control tick, after ``reference_speed`` (``v*``) was written on every vehicle:
        who is compliant (an agent never is; under ``ego="none"`` its ``v*`` is dropped), then
        [`hold`][momentum_highway.envs.wrappers.speed.SpeedPolicy.hold].

        Parameters
        ----------
        vehicles : list
            The vehicles of the tick.
        is_ego : list of bool
            Whether each is a controlled vehicle.
        compliant : numpy.ndarray
            The speed process's draw per vehicle (bool): whether it follows ``v*``.
        agents : dict or None
            The map ``id(vehicle)`` -> agent index that ``is_ego`` was read from, if any: then
            [`hold_frame`][momentum_highway.envs.wrappers.speed.SpeedPolicy.hold_frame] holds
            the same followers until the next tick while the road and this map are the same.
        """
        for veh, ego, draw in zip(vehicles, is_ego, compliant.tolist(), strict=True):
            if ego:
                veh.compliant = False
                if self.ego == "none":
                    veh.reference_speed = np.nan
            else:
                veh.compliant = bool(draw) and hasattr(veh, "target_speed")
        followers, capped = self._held(vehicles, is_ego)
        self._hold(followers, capped)
        # Until the next tick, what hold reads of these vehicles does not change (v*, who is
        # compliant, who is an agent): hold_frame keeps to these, while the road keeps them.
        self._held_since_tick = (list(vehicles), agents, followers, capped)

    @staticmethod
    def _held(vehicles: list, is_ego: list[bool]) -> tuple[list, list]:
        """(compliant vehicles, agents) that have a ``v*``, each as (vehicle, ``v*``)."""
        followers, capped = [], []
        for veh, ego in zip(vehicles, is_ego, strict=True):
            ref = getattr(veh, "reference_speed", None)
            if ref is None or ref != ref:  # no advice yet, or NaN (ego="none")
                continue
            if ego:
                capped.append((veh, ref))
            elif getattr(veh, "compliant", False):
                followers.append((veh, ref))
        return followers, capped

    def _hold(self, followers: list, capped: list) -> None:
        """hold's targets for these compliant vehicles and (under ``ego="cap"``) agents."""
        if self.ego == "cap":
            for veh, ref in capped:
                self._cap_agent(veh, ref)
        if self.actuation == "hold":
            return
        for veh, ref in followers:
            written = getattr(veh, "momentum_written_target", None)
            if written is None or veh.target_speed != written:
                veh.own_target_speed = float(veh.target_speed)
            own = veh.own_target_speed
            # desired_speed(actuation, own, ref) for a finite ref: np.minimum(own, ref),
            # which is own when own < ref or own is NaN, else ref (so -0.0 and 0.0 alike).
            target = own if (own < ref or own != own) else ref
            veh.target_speed = veh.momentum_written_target = target

    def hold(self, vehicles: list, is_ego: list[bool]) -> None:
        """Every frame: compliant targets per the actuation; under ``ego="cap"`` the agents'.

        Parameters
        ----------
        vehicles : list
            The vehicles on the road.
        is_ego : list of bool
            Whether each is a controlled vehicle.
        """
        self._hold(*self._held(vehicles, is_ego))

    def hold_frame(self, vehicles: list, agents: dict[int, int]) -> None:
        """[`hold`][momentum_highway.envs.wrappers.speed.SpeedPolicy.hold] after a frame
        without a tick: the same targets, from the vehicles the last tick found to follow
        ``v*`` while the road has the same vehicles and agents, else from every vehicle.

        Parameters
        ----------
        vehicles : list
            The vehicles on the road.
        agents : dict
            ``id(vehicle)`` -> index of each controlled vehicle (a new dict when they change).
        """
        since = getattr(self, "_held_since_tick", None)
        if since is None or since[1] is not agents or since[0] != vehicles:
            self.hold(vehicles, [id(v) in agents for v in vehicles])
            return
        # The tick's followers and agents, with the v* each carries now (whoever wrote it
        # since the tick, the engine or the user, is obeyed, as hold would).
        self._hold(*(self._current(pairs) for pairs in since[2:4]))

    @staticmethod
    def _current(pairs: list) -> list:
        """(vehicle, its ``v*`` now) of the vehicles of ``pairs`` that still have one."""
        out = []
        for veh, _ in pairs:
            ref = getattr(veh, "reference_speed", None)
            if ref is not None and ref == ref:
                out.append((veh, ref))
        return out

    def actuate(self, vehicles: list, is_ego: list[bool], dt: float) -> None:
        """Before every frame, once the vehicles have chosen their actions: under ``cap`` and
        ``hold``, bound each compliant vehicle's acceleration for the frame by ``v*``; under
        ``ego="cap"``, bound the agents' by ``cap`` (their cap min(``v*``, v_max)), so no action
        of theirs, discrete or continuous, takes them above it within a frame.

        Works on any highway-env vehicle class, since every one stores what it will apply in
        ``action["acceleration"]`` before the road steps it; its own limits (b, a_max) come
        from [`comfort_limits`][momentum_highway.envs.wrappers.speed.comfort_limits]. One
        vectorised call per mode and set of limits.

        Parameters
        ----------
        vehicles : list
            The vehicles on the road.
        is_ego : list of bool
            Whether each is a controlled vehicle.
        dt : float
            The frame's length, s.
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

    Masses come from [`MassAssignment`][momentum_highway.envs.wrappers.mass.MassAssignment],
    which must wrap the same env (inside or outside this wrapper). Adds ``info["momentum"]``
    (see [`layer`][momentum_highway.envs.wrappers.layer]).

    Parameters
    ----------
    env : gymnasium.Env
        A stock highway-env task (any id), possibly wrapped, with ``MassAssignment``.
    dv_self_max : float
        Largest speed change a vehicle may risk for itself, m/s (> 0).
    dv_other_max : float
        Largest speed change it may inflict on the vehicle it would strike, m/s (> 0).
    radius : float
        How far ahead S_i reaches, m (> 0).
    period : float
        The control period, s of simulated time (> 0).
    compliance : float
        The share of the other vehicles that follow ``v*``, in [0, 1].
    ego : str
        ``"advice"``, ``"cap"`` or ``"none"`` (``EGO_MODES``).
    v_min : float
        The road minimum speed, m/s (>= 0).
    seed : int or None
        Seed of the speed process's draws (>= 0) until the first seeded reset; None: fresh
        OS entropy.
    speed_actuation : str
        ``"target"``, ``"cap"`` or ``"hold"``.
    advice_delay_s : float
        Delay of the advice, s (>= 0, a multiple of ``period``).
    message_loss : float
        Probability that a vehicle's report of a period is lost, in [0, 1).
    mass_misreport : float
        Share of the fleet's heaviest kind that declares a lower mass, in [0, 1].
    mass_misreport_factor : float
        The declared mass over the true one, in (0, 1].
    mass_noise : float
        Relative Gaussian error of the masses the controller sees (>= 0).
    risk_weight : float
        Weight (>= 0) of the agents' momentum risk subtracted from the reward, per m/s * s.

    Raises
    ------
    ValueError
        For a value out of its range, an unknown mode, a delay that is not a whole number of
        periods, a wrapper applied twice, or an env that is not a stock highway-env task.

    Examples
    --------
    >>> import gymnasium as gym
    >>> import highway_env  # noqa: F401
    >>> from momentum_highway.envs.wrappers import MassAssignment
    >>> env = MomentumSpeedControl(MassAssignment(gym.make("highway-fast-v0"), seed=0), seed=0)
    >>> _, info = env.reset(seed=0)
    >>> *_, info = env.step(1)
    >>> agent = info["momentum"]["agents"].row(0)
    >>> agent["reference_speed"] > 0
    True
    >>> env.close()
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
