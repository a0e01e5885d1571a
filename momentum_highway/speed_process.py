"""The engine-neutral speed process (paper Sec. III): Level 2, batched over runs x vehicles.

Every engine (highway-env, the batch engine, SUMO) and the wrappers for stock highway-env
tasks run Level 2 through this one class, as they run Level 1 through
[`GateProcess`][momentum_highway.gate_process.GateProcess]; what stays in an engine is moving its
vehicles and its actuator. Once per control period an engine hands the process the vehicles
on its controlled roads, as ``(runs, slots)`` arrays with a ``valid`` mask (one run is a batch
of one), and gets back what each vehicle is to do ([`SpeedTick`][momentum_highway.speed_process.SpeedTick]). What the process owns:

* **Reports.** Each vehicle reports (x, road, v, v_max) once per period; a report is lost
  with probability ``message_loss``. The coin of a report is a function of the run's stream,
  the vehicle's key and the tick alone ([`keyed_uniform`][momentum_highway.speed_process.keyed_uniform]), so the same vehicle loses the
  same reports in every engine, whatever order the engine lists its vehicles in. The process
  keeps each present vehicle's last received report and forgets a vehicle that was absent at a
  tick; it never extrapolates one.
* **v*** ([`MomentumSpeedController`][momentum_highway.controllers.speed.MomentumSpeedController]) from the
  received reports, with the masses the controllers see (``seen_mass``); a vehicle never
  received is in no S_i and gets no ``v*``. On the ideal path (the paper's) ``v*`` is computed from
  the vehicles as they are now, with the same sets S_i as the exposure.
* **Delay.** The advice computed ``advice_delay_s`` ago is delivered now (keyed by vehicle, so
  it never reaches another vehicle); a vehicle keeps its last delivered advice.
* **Compliance and seen masses.** Taken per vehicle from the caller (the gate process draws
  them per arrival, since the gate classifies by the declared mass too), or drawn here per
  vehicle key ([`SpeedProcess.vehicle_draws`][momentum_highway.speed_process.SpeedProcess.vehicle_draws], the wrappers for stock tasks).
* **The desired speed** of each ``speed_actuation``
  ([`momentum_highway.actuation.desired_speed`][momentum_highway.actuation.desired_speed]) for the engine's actuator.
* **Exposure and exceedance**: dv_self, dv_other with the true masses and state
  ([`momentum_highway.metrics.exposure`][momentum_highway.metrics.exposure]) and one period's risk
  ([`exceedance`][momentum_highway.metrics.exceedance]).

Vehicle ids (``vid``) key the process's state: non-negative ints, unique within a run (the
engines' own ids; the state arrays grow to the largest one). ``key`` (default: ``vid``) keys
the coins: the gate engines pass the vehicle's arrival tick, which names the same vehicle in
every engine given the run's seed.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike

from momentum_highway._validation import as_nonnegative, check_bool
from momentum_highway.actuation import (
    DEFAULT_SPEED_ACTUATION,
    check_speed_actuation,
    desired_speed,
)
from momentum_highway.controllers.pairs import pair_pass
from momentum_highway.controllers.speed import NO_SET, MomentumSpeedController
from momentum_highway.gate_process import child_stream, run_streams
from momentum_highway.metrics import exceedance
from momentum_highway.scenarios import GateSetup, Robustness

__all__ = ["SpeedProcess", "SpeedTick", "keyed_uniform", "loss_stream", "stream_key"]

_LOSS, _COMPLY, _LIE, _NOISE_A, _NOISE_B = range(5)
"""Salts of the keyed draws, so that the loss, compliance and mass coins of one vehicle are
independent of each other."""

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_TICK = np.uint64(0xD1B54A32D192ED03)


def _mix(x: np.ndarray) -> np.ndarray:
    # SplitMix64's finaliser: a bijection of uint64 whose output bits each depend on every
    # input bit, so neighbouring keys and ticks give unrelated coins.
    x = x ^ (x >> np.uint64(30))
    x = x * _M1
    x = x ^ (x >> np.uint64(27))
    x = x * _M2
    return x ^ (x >> np.uint64(31))


def stream_key(stream: np.random.SeedSequence) -> np.uint64:
    """A 64-bit key of ``stream`` for [`keyed_uniform`][momentum_highway.speed_process.keyed_uniform].

    Parameters
    ----------
    stream : numpy.random.SeedSequence
        The run's stream (e.g. its [`loss_stream`][momentum_highway.speed_process.loss_stream]).

    Returns
    -------
    numpy.uint64
        The first 64-bit word of the stream's state (the same on every call).
    """
    return np.uint64(stream.generate_state(1, dtype=np.uint64)[0])


def loss_stream(seed: int) -> np.random.SeedSequence:
    """The stream of a gate run's report coins: child 0 of its engine stream.

    Parameters
    ----------
    seed : int
        The run's seed (>= 0), split by
        [`run_streams`][momentum_highway.gate_process.run_streams].

    Returns
    -------
    numpy.random.SeedSequence
        [`child_stream`][momentum_highway.gate_process.child_stream] 0 of the run's engine
        stream.

    Raises
    ------
    ValueError
        For a seed that is not an int >= 0.
    """
    return child_stream(run_streams(seed).engine, 0)


def keyed_uniform(key: ArrayLike, vehicle: ArrayLike, tick: ArrayLike, salt: int = 0
                  ) -> np.ndarray:
    """Uniforms in [0, 1), one per (``key``, ``vehicle``, ``tick``), all broadcast together.

    A counter-based draw: each value depends on its three integers (and ``salt``) only, never
    on how many other values were drawn before it or in what order, so engines that list their
    vehicles differently draw the same coin for the same vehicle at the same tick.

    Parameters
    ----------
    key : int or array_like of int
        The run's key, as unsigned 64-bit integers
        ([`stream_key`][momentum_highway.speed_process.stream_key]).
    vehicle : int or array_like of int
        The vehicles' keys (64-bit integers).
    tick : int or array_like of int
        The control ticks (64-bit integers).
    salt : int, default 0
        Which draw of a vehicle this is (loss, compliance, mass, ...), so that different
        draws of one vehicle and tick are independent.

    Returns
    -------
    numpy.ndarray
        Uniforms in [0, 1) (53-bit float64), of the broadcast shape of ``key``, ``vehicle``
        and ``tick``.
    """
    with np.errstate(over="ignore"):
        k = np.asarray(key, dtype=np.uint64)
        vid = np.asarray(vehicle, dtype=np.int64).astype(np.uint64)
        t = np.asarray(tick, dtype=np.int64).astype(np.uint64)
        x = _mix(k ^ (np.uint64(salt) * _TICK + _GOLDEN))
        x = _mix(x ^ (vid * _GOLDEN))
        x = _mix(x ^ ((t + np.uint64(1)) * _TICK))
    return (x >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


#: The inputs of a tick that are checked on the valid slots, in the order they are checked,
#: and what each must be (the ValueError's words).
_TICK_INPUTS = (("vid", ">= 0"), ("position", "finite (m)"), ("speed", "finite (m/s)"),
                ("mass", "finite and > 0 (kg)"), ("seen_mass", "finite and > 0 (kg)"),
                ("v_max", "a speed >= 0 in m/s (finite)"))


@numba.njit(cache=True, error_model="numpy")
def _first_bad_input(valid, vid, x, v, mass, seen_mass, v_max, check_seen
                     ):  # pragma: no cover - compiled
    """The index in ``_TICK_INPUTS`` of the first input out of range on some valid slot
    (``seen_mass`` only where ``check_seen``), -1 when all are fine: one pass over the slots,
    where numpy takes one per input (a tenth of the tick's cost at 250 runs)."""
    bad = 0  # bit i: input i is out of range somewhere
    runs, n = valid.shape
    for r in range(runs):
        for k in range(n):
            if not valid[r, k]:
                continue
            if vid[r, k] < 0:
                bad |= 1
            if not np.isfinite(x[r, k]):
                bad |= 2
            if not np.isfinite(v[r, k]):
                bad |= 4
            m = mass[r, k]
            if not (m > 0.0 and m < np.inf):
                bad |= 8
            if check_seen:
                m = seen_mass[r, k]
                if not (m > 0.0 and m < np.inf):
                    bad |= 16
            top = v_max[r, k]
            if not (top >= 0.0 and top < np.inf):
                bad |= 32
    for i in range(6):
        if (bad >> i) & 1:
            return i
    return -1


def _check_tick_inputs(valid, vid, x, v, mass, seen_mass, v_max) -> None:
    """A one-line ValueError naming the first unusable array of a tick (valid slots only;
    ``seen_mass`` None: not given, nothing to check)."""
    bad = _first_bad_input(valid, vid, x, v, mass, mass if seen_mass is None else seen_mass,
                           v_max, seen_mass is not None)
    if bad >= 0:
        name, ok = _TICK_INPUTS[bad]
        raise ValueError(f"{name} must be {ok} for every valid vehicle")


@dataclass(frozen=True)
class SpeedTick:
    """One control tick of the speed process, aligned with the slots it was given.

    Every array has the input's shape; entries of invalid slots are NaN (float), False (bool)
    or 0 (risks). Returned by [`SpeedProcess.step`][momentum_highway.speed_process.SpeedProcess.step].

    Parameters
    ----------
    reference : numpy.ndarray
        ``v*`` in force, m/s: the delivered advice, or the vehicle's own ``v_max`` before its
        first; ``v_max`` when speed control is off.
    follows : numpy.ndarray of bool
        The vehicle follows ``v*`` (speed control on, compliant, advice in force).
    actuated : numpy.ndarray
        What the actuator is given, m/s: ``v*`` where the vehicle follows it, NaN elsewhere.
    desired : numpy.ndarray
        The car-following model's desired speed under the speed actuation, m/s.
    dv_self, dv_other : numpy.ndarray
        The worst speed change to self and to the other over S_i now, m/s (true masses).
    risk_self, risk_other : numpy.ndarray
        This period's contribution to the risk integrals, m/s * s.
    lost : numpy.ndarray of bool
        The vehicle's report of this tick was lost.
    """

    #: v* in force (m/s): the delivered advice, or the vehicle's own v_max before its first;
    #: v_max when speed control is off
    reference: np.ndarray
    #: the vehicle follows v* (speed control on, compliant, advice in force)
    follows: np.ndarray
    #: what the actuator is given: v* where the vehicle follows it, NaN elsewhere
    actuated: np.ndarray
    #: the car-following model's desired speed under the speed actuation (m/s)
    desired: np.ndarray
    #: worst speed change to self and to the other over S_i now (m/s, true masses)
    dv_self: np.ndarray
    dv_other: np.ndarray
    #: this period's contribution to the risk integrals (m/s * s)
    risk_self: np.ndarray
    risk_other: np.ndarray
    #: the vehicle's report of this tick was lost
    lost: np.ndarray

    def run_risk(self) -> np.ndarray:
        """(runs, 2): this tick's risk (self, other) summed over each run's vehicles, in slot
        order (a sequential sum: the same whatever else the batch holds).

        Returns
        -------
        numpy.ndarray
            Shape (runs, 2), m/s * s: column 0 the risk to self, column 1 to the other (one
            row for a tick of one run).
        """
        rs = np.atleast_2d(self.risk_self)
        ro = np.atleast_2d(self.risk_other)
        if rs.shape[-1] == 0:
            return np.zeros((rs.shape[0], 2))
        return np.stack([np.cumsum(rs, axis=-1)[:, -1], np.cumsum(ro, axis=-1)[:, -1]], axis=1)


class SpeedProcess:
    """Level 2 of ``n_runs`` runs in lockstep (see the module docstring).

    Parameters
    ----------
    controller
        The ``v*`` controller (thresholds, radius, control period).
    n_runs
        Runs stepped together (>= 1).
    robustness
        Compliance, advice delay, message loss and the mass options; the default is the
        paper's ideal case.
    enabled
        Speed control on; off, the process still gives the exposure and the risks.
    v_min
        Road minimum of ``v*`` (m/s, >= 0).
    actuation
        How a vehicle follows ``v*`` (``momentum_highway.actuation``).
    streams
        One random stream per run for the keyed draws (``len(streams) == n_runs``); None:
        fresh OS entropy. Needed only when a draw is made (``message_loss`` > 0 or
        [`vehicle_draws`][momentum_highway.speed_process.SpeedProcess.vehicle_draws]).
    log
        Keep the last tick's inputs and outputs per run in [`log`][momentum_highway.speed_process.SpeedProcess.log] (tests, diagnostics).
    """

    def __init__(self, controller: MomentumSpeedController, n_runs: int = 1, *,
                 robustness: Robustness | None = None, enabled: bool = True,
                 v_min: float = 0.0, actuation: str = DEFAULT_SPEED_ACTUATION,
                 streams: Sequence[np.random.SeedSequence] | None = None,
                 log: bool = False) -> None:
        if not isinstance(controller, MomentumSpeedController):
            raise ValueError(f"controller must be a MomentumSpeedController (got "
                             f"{type(controller).__name__})")
        if isinstance(n_runs, bool) or not isinstance(n_runs, (int, np.integer)) or n_runs < 1:
            raise ValueError(f"n_runs must be an int >= 1 (got {n_runs!r})")
        self.controller = controller
        self.n_runs = int(n_runs)
        self.robustness = Robustness() if robustness is None else robustness
        self.enabled = check_bool("enabled", enabled)
        self.v_min = float(as_nonnegative("v_min", v_min))
        self.actuation = check_speed_actuation(actuation)
        self.delay = self.robustness.delay_ticks(controller.period)
        if streams is None:
            streams = np.random.SeedSequence().spawn(self.n_runs)
        streams = list(streams)
        if len(streams) != self.n_runs:
            raise ValueError(f"streams must hold one stream per run ({self.n_runs}), got "
                             f"{len(streams)}")
        self.keys = np.array([stream_key(s) for s in streams], dtype=np.uint64)
        self.robust = self.enabled and not self.robustness.ideal_speed_control
        self.keep_log = check_bool("log", log)
        self.log: list[dict] | None = None
        """Per run, the last tick's: observed, received (vids), input (the controller's vid,
        x, road, v, m, v_max), computed and delivered (``{vid: ``v*``}``); None before."""
        self.tick = -1
        self._capacity = 0
        self._state: dict[str, np.ndarray] = {}
        # Advice in transit: per tick, the (run, vid, v*) of every packet computed then.
        self._transit: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque()

    @classmethod
    def for_gate(cls, setup: GateSetup, seeds: Sequence[int] | int, *,
                 log: bool = False) -> SpeedProcess:
        """The speed process of gate runs of ``setup`` (one per seed), as every engine runs
        them: the report coins from the run's [`loss_stream`][momentum_highway.speed_process.loss_stream].

        Parameters
        ----------
        setup : GateSetup
            The runs' setup ([`GateSetup`][momentum_highway.scenarios.GateSetup]): its speed
            control thresholds, robustness, ``speed_control`` switch, ``v_min`` and speed
            actuation.
        seeds : int or sequence of int
            One run seed (an int >= 0) per run; an int: one run.
        log : bool, default False
            Keep the last tick's inputs and outputs per run in
            [`log`][momentum_highway.speed_process.SpeedProcess.log].

        Returns
        -------
        SpeedProcess
            The process of ``len(seeds)`` runs.

        Raises
        ------
        ValueError
            For a setup or seed the controller, the process or
            [`run_streams`][momentum_highway.gate_process.run_streams] refuses.
        """
        seeds = [seeds] if isinstance(seeds, (int, np.integer)) else list(seeds)
        return cls(MomentumSpeedController.from_config(setup.speed), len(seeds),
                   robustness=setup.robustness, enabled=setup.speed_control,
                   v_min=setup.v_min, actuation=setup.speed_actuation,
                   streams=[loss_stream(s) for s in seeds], log=log)

    # ------------------------------------------------------------------------- draws
    def vehicle_draws(self, keys: ArrayLike, mass: ArrayLike, heaviest: ArrayLike,
                      run: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(compliant, seen_mass) of the vehicles ``keys`` of run ``run``, drawn per key.

        For engines without a gate process (the wrappers for stock tasks): ``compliance``
        decides who follows ``v*``; a ``heaviest`` vehicle declares ``mass_misreport_factor``
        times its ``mass`` with probability ``mass_misreport``; ``mass_noise`` is a relative
        Gaussian error on the declared mass, floored at 1e-3.

        Each coin is a [`keyed_uniform`][momentum_highway.speed_process.keyed_uniform] of the
        run's key, the vehicle's key and tick 0, so a vehicle gets the same draws on every
        call. With the ideal robustness (compliance 1, no misreport, no noise) nothing is
        drawn.

        Parameters
        ----------
        keys : array_like of int
            The vehicles' keys.
        mass : array_like
            Their true masses, kg (the shape of ``keys``).
        heaviest : array_like of bool
            Which of them belong to the heaviest kind (those ``mass_misreport`` concerns).
        run : int, default 0
            The run (0 <= run < ``n_runs``).

        Returns
        -------
        compliant : numpy.ndarray of bool
            Who follows ``v*``.
        seen_mass : numpy.ndarray
            The masses the controllers see, kg.
        """
        rob = self.robustness
        keys = np.asarray(keys, dtype=np.int64)
        mass = np.asarray(mass, dtype=float)
        if rob.compliance == 1.0 and rob.mass_misreport == 0.0 and rob.mass_noise == 0.0:
            return np.ones(keys.shape, bool), mass  # nothing to draw: every coin would agree
        k = self.keys[run]
        compliant = keyed_uniform(k, keys, 0, _COMPLY) < rob.compliance
        lie = (keyed_uniform(k, keys, 0, _LIE) < rob.mass_misreport) & np.asarray(heaviest, bool)
        mult = np.where(lie, rob.mass_misreport_factor, 1.0)
        if rob.mass_noise > 0:
            # Box-Muller from two keyed uniforms (1 - u keeps the log finite).
            u1 = 1.0 - keyed_uniform(k, keys, 0, _NOISE_A)
            u2 = keyed_uniform(k, keys, 0, _NOISE_B)
            z = np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)
            mult = mult * np.maximum(1.0 + rob.mass_noise * z, 1e-3)
        return compliant, mass * mult

    # -------------------------------------------------------------------------- state
    def _grow(self, need: int) -> None:
        if need <= self._capacity:
            return
        cap = max(64, self._capacity)
        while cap < need:
            cap *= 2
        fills = {"rep_x": 0.0, "rep_v": 0.0, "rep_top": 0.0, "rep_road": 0,
                 "rep_known": False, "last_seen": -2, "advice": np.nan, "n_lost": 0}
        for name, fill in fills.items():
            new = np.full((self.n_runs, cap), fill, dtype=np.asarray(fill).dtype)
            if name in self._state:
                new[:, :self._capacity] = self._state[name]
            self._state[name] = new
        self._capacity = cap

    def reports_lost(self, vids: ArrayLike, run: ArrayLike = 0) -> np.ndarray:
        """How many reports of the vehicles ``vids`` (of runs ``run``, broadcast with them)
        were lost so far.

        Parameters
        ----------
        vids : array_like of int
            Vehicle ids; an id the process never held has 0.
        run : int or array_like of int, default 0
            The run of each, broadcast with ``vids``.

        Returns
        -------
        numpy.ndarray of int64
            The number of lost reports, of the broadcast shape.
        """
        vids, run = np.asarray(vids, dtype=np.int64), np.asarray(run, dtype=np.int64)
        if "n_lost" not in self._state:  # none lost yet (nor any state: no loss drawn)
            return np.zeros(np.broadcast_shapes(vids.shape, run.shape), np.int64)
        vids, run = np.broadcast_arrays(vids, run)
        out = np.zeros(vids.shape, np.int64)
        inside = (vids >= 0) & (vids < self._capacity)
        out[inside] = self._state["n_lost"][run[inside], vids[inside]]
        return out

    # --------------------------------------------------------------------------- tick
    def step(self, valid: ArrayLike, vid: ArrayLike, position: ArrayLike, road: ArrayLike,
             speed: ArrayLike, mass: ArrayLike, v_max: ArrayLike, *,
             seen_mass: ArrayLike | None = None, compliant: ArrayLike | None = None,
             key: ArrayLike | None = None) -> SpeedTick:
        """One control tick: call it exactly once per period, with or without vehicles.

        Arrays are ``(runs, slots)`` (or ``(slots,)`` for one run): ``valid`` marks the
        vehicles on the controlled roads; ``position`` (m along the road), ``road`` (int code:
        S_i never spans two), ``speed`` (m/s), ``mass`` (kg, true), ``v_max`` (m/s, the
        vehicle's own desired speed: its maximum capped by the lane). ``seen_mass``: the
        masses the controllers see (default: the true ones); ``compliant``: who follows ``v*``
        (default: all); ``key``: the coins' vehicle keys (default: ``vid``).

        Each array other than ``valid`` has the shape of ``valid`` (or broadcasts to it);
        entries of invalid slots are ignored.

        Parameters
        ----------
        valid : array_like of bool
            The vehicles on the controlled roads, ``(runs, slots)`` with ``runs == n_runs``,
            or ``(slots,)`` for one run.
        vid : array_like of int
            The vehicles' ids (>= 0, unique within a run).
        position : array_like
            Longitudinal positions along the road, m (finite).
        road : array_like of int
            Road codes: S_i never spans two roads.
        speed : array_like
            Speeds, m/s (finite).
        mass : array_like
            True masses, kg (finite, > 0).
        v_max : array_like
            Each vehicle's own desired speed, m/s (finite, >= 0).
        seen_mass : array_like, optional
            The masses the controllers see, kg (finite, > 0); None: ``mass``.
        compliant : array_like of bool, optional
            Who follows ``v*``; None: every valid vehicle.
        key : array_like of int, optional
            The vehicles' keys for the report coins
            ([`keyed_uniform`][momentum_highway.speed_process.keyed_uniform]); None: ``vid``.

        Returns
        -------
        SpeedTick
            What each slot's vehicle is to do, and its exposure and risks; arrays of the
            shape of ``valid`` (``(slots,)`` arrays for a one-dimensional ``valid``).

        Raises
        ------
        ValueError
            For a ``valid`` without one row per run, a negative ``vid``, or a position, speed,
            mass, ``seen_mass`` or ``v_max`` out of range on a valid slot.
        """
        one_run = np.ndim(valid) == 1
        valid = np.atleast_2d(np.asarray(valid, dtype=bool))
        shape = valid.shape
        if shape[0] != self.n_runs:
            raise ValueError(f"valid must have {self.n_runs} rows (one per run), got shape "
                             f"{shape}")

        def arr(a, dtype=float):
            # the caller's array in the tick's shape (no copy when it has it); what invalid
            # slots hold is never read: the checks and the compiled pair pass below take the
            # valid slots only, and every output is masked
            a = np.asarray(a, dtype=dtype)
            if a.shape == shape:
                return a
            return a.reshape(shape) if a.size == valid.size else np.broadcast_to(a, shape)

        vid = arr(vid, np.int64)
        x = arr(position)
        road = arr(road, np.int64)
        v = arr(speed)
        m = arr(mass)
        top = arr(v_max)
        seen = m if seen_mass is None else arr(seen_mass)
        comply = valid if compliant is None else arr(compliant, bool)
        coin_key = vid if key is None else arr(key, np.int64)
        # One check of the whole tick's inputs, on the valid slots.
        _check_tick_inputs(valid, vid, x, v, m, None if seen_mass is None else seen, top)
        self.tick += 1
        ctrl = self.controller
        lost = np.zeros(shape, bool)
        if self.enabled and not self.robust:
            # v* (seen masses) and the exposure (true masses) in one pass over S_i
            v_star, dv_self, dv_other = self._pairs(x, road, v, seen, m, top, valid, True, True)
            reference = np.where(valid, v_star, np.nan)
            follows = valid.copy()
        else:
            if not self.enabled:
                reference = np.where(valid, top, np.nan)
                follows = np.zeros(shape, bool)
            else:
                reference, follows, lost = self._robust(valid, vid, x, road, v, seen, top,
                                                        comply, coin_key)
            _, dv_self, dv_other = self._pairs(x, road, v, m, m, top, valid, False, True)
        actuated = np.where(follows, reference, np.nan)
        desired = np.where(valid, desired_speed(self.actuation, top, actuated), np.nan)
        # (an invalid slot has an empty S_i: exposure 0, risk 0)
        risk_self = exceedance(dv_self, ctrl.dv_self_max, ctrl.period)
        risk_other = exceedance(dv_other, ctrl.dv_other_max, ctrl.period)
        dv_self = np.where(valid, dv_self, np.nan)
        dv_other = np.where(valid, dv_other, np.nan)
        out = SpeedTick(reference, follows, actuated, desired, dv_self, dv_other, risk_self,
                        risk_other, lost)
        if one_run:
            out = SpeedTick(*(getattr(out, f)[0] for f in SpeedTick.__dataclass_fields__))
        return out

    def _pairs(self, x, road, v, seen, mass, top, valid, want_references, want_exposure):
        """The compiled pass of ``reference_speeds`` (with ``seen`` masses, ``v_min`` lowered
        to a vehicle's ``v_max`` where that is below) and of ``exposure`` (with ``mass``) on
        checked (runs, slots) arrays."""
        ctrl = self.controller
        # (v_min is read only for v*)
        v_min = np.minimum(self.v_min, top) if want_references else top
        return pair_pass(x, road, v, seen, mass, valid, v_min, top,
                         float(ctrl.radius), float(ctrl.dv_self_max), float(ctrl.dv_other_max),
                         NO_SET, False, want_references, want_exposure)

    def _robust(self, valid, vid, x, road, v, seen, top, comply, coin_key):
        rob = self.robustness
        r, c = np.nonzero(valid)
        ids = vid[r, c]
        if ids.size:
            self._grow(int(ids.max()) + 1)
        st = self._state
        tick = self.tick
        if rob.message_loss > 0 and ids.size:
            coins = keyed_uniform(self.keys[r], coin_key[r, c], tick, _LOSS)
            lost_flat = coins < rob.message_loss
        else:
            lost_flat = np.zeros(ids.size, bool)
        lost = np.zeros(valid.shape, bool)
        lost[r, c] = lost_flat
        if ids.size:
            # A vehicle absent at the last tick is forgotten: its old report is not kept.
            back = st["last_seen"][r, ids] != tick - 1
            st["rep_known"][r[back], ids[back]] = False
            st["last_seen"][r, ids] = tick
            np.add.at(st["n_lost"], (r[lost_flat], ids[lost_flat]), 1)
            got = ~lost_flat
            gr, gi, gc = r[got], ids[got], c[got]
            st["rep_x"][gr, gi] = x[gr, gc]
            st["rep_v"][gr, gi] = v[gr, gc]
            st["rep_top"][gr, gi] = top[gr, gc]
            st["rep_road"][gr, gi] = road[gr, gc]
            st["rep_known"][gr, gi] = True
        known = np.zeros(valid.shape, bool)
        inputs = {k: np.zeros(valid.shape, dt) for k, dt in
                  (("x", float), ("v", float), ("top", float), ("road", np.int64))}
        if ids.size:
            known[r, c] = st["rep_known"][r, ids]
            for name, col in (("x", "rep_x"), ("v", "rep_v"), ("top", "rep_top"),
                              ("road", "rep_road")):
                inputs[name][r, c] = st[col][r, ids]
        computed = self._pairs(inputs["x"], inputs["road"], inputs["v"], seen, seen,
                               inputs["top"], known, True, False)[0]
        kr, kc = np.nonzero(known)
        self._transit.append((kr, vid[kr, kc], computed[kr, kc]))
        delivered = (self._transit.popleft() if len(self._transit) > self.delay
                     else (np.zeros(0, np.int64),) * 2 + (np.zeros(0),))
        if delivered[0].size:
            self._grow(int(delivered[1].max()) + 1)
            st["advice"][delivered[0], delivered[1]] = delivered[2]
        advice = np.full(valid.shape, np.nan)
        if ids.size:
            advice[r, c] = st["advice"][r, ids]
        has = np.isfinite(advice)
        reference = np.where(valid, np.where(has, advice, top), np.nan)
        follows = valid & has & comply
        if self.keep_log:
            self.log = [self._run_log(run, valid, vid, lost, known, inputs, seen, computed,
                                      delivered) for run in range(self.n_runs)]
        return reference, follows, lost

    def _run_log(self, run, valid, vid, lost, known, inputs, seen, computed, delivered):
        ok, kn = valid[run], known[run]
        d_run = delivered[0] == run
        return {
            "time": self.tick * self.controller.period,
            "observed": vid[run, ok].tolist(),
            "received": vid[run, ok & ~lost[run]].tolist(),
            "input": {"vid": vid[run, kn].astype(np.int64), "x": inputs["x"][run, kn],
                      "road": inputs["road"][run, kn], "v": inputs["v"][run, kn],
                      "m": seen[run, kn], "v_max": inputs["top"][run, kn]},
            "computed": dict(zip(vid[run, kn].tolist(), computed[run, kn].tolist(),
                                 strict=True)),
            "delivered": dict(zip(delivered[1][d_run].tolist(), delivered[2][d_run].tolist(),
                                  strict=True)),
        }
