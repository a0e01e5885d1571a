"""The engine-neutral gate process (paper Sec. II): demand, entry queue, classes, the gate.

Every engine (highway-env, the gate-level engine, later the batched and SUMO engines) runs
Level 1 through this one class and only adds what is its own: moving vehicles from the entry
to the gate and on along main or alt. What the process owns:

* **Demand.** One Bernoulli arrival per control period at the network entry, with the fleet's
  kind, drawn for the whole run up front from the run's *demand* stream, two uniforms per
  tick (so a shorter run is a prefix of a longer one). An arrival is named
  by its tick (there is at most one per tick).
* **Entry queue.** Arrivals wait, first in first out, until the engine reports that it placed
  them on the road; none is ever dropped.
* **Classification and the gate.** rho_max = m * min(v_max, main road limit) gives the
  momentum class; [`ErgodicAccessController`][momentum_highway.controllers.access.ErgodicAccessController] decides with the uniform that the *gate*
  stream drew for that arrival, so a vehicle's coin does not depend on which other vehicles
  reach the gate with it, nor on the engine.
* **Robustness** (``setup.robustness``). Per arrival, from dedicated children of the demand
  and gate streams ([`child_stream`][momentum_highway.gate_process.child_stream]): whether the vehicle follows the speed advice
  (``compliant``) and the mass it declares and the controllers see (``seen_mass``,
  ``seen_rho``: misreport and noise). Requests and admissions are counted in the true class.
* **History.** One row per tick: ``arrivals`` (at the entry, ticks x classes), ``requests``
  and ``admitted`` (at the gate, whose timing depends on traffic), ``queue``, and the
  controller's ``pi``, ``yhat``, ``e``, ``y``. Engines add their own columns to the same row.

Common random numbers: the run seed is split with ``SeedSequence.spawn`` into the demand, the
gate and the engine stream ([`run_streams`][momentum_highway.gate_process.run_streams]), so two engines given one seed see the same
arrivals of the same kinds at the same ticks, and the same coin per vehicle at the gate.

Everything is batched over a leading runs axis (one run is a batch of one), so the gate-level
and batched engines advance a thousand runs per numpy call through the same code.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numba
import numpy as np

from momentum_highway.controllers.access import ErgodicAccessController
from momentum_highway.memory import check_memory, memory_limit
from momentum_highway.physics import MomentumClasses
from momentum_highway.scenarios import GateSetup

__all__ = ["PROCESS_HISTORY_KEYS", "RUN_TICK_BYTES", "GateProcess", "RunStreams",
           "check_gate_memory", "child_stream", "engine_seed", "gate_process_bytes",
           "run_streams"]

RUN_TICK_BYTES = 640
"""Bytes a run holds per control tick: the process's draws, queue and decisions (75), its
history of ~22 columns (176) and the controller's doubling history (up to 160), the episode's
copy of the series and the engine's columns; 600 measured (gate engine, combined D, 8 runs x
20000 s, peak RSS), rounded up."""
ADVICE_TICK_BYTES = 32 * 16
"""Bytes per tick of advice in transit per run (``advice_delay_s``): the batch engine's buffers
hold (value, vid) for 32 vehicle slots at first, 16 bytes each."""

PROCESS_HISTORY_KEYS: tuple[str, ...] = (
    "t", "arrivals", "requests", "admitted", "queue", "pi", "yhat", "e", "y",
)
"""Columns the process writes into every tick's history row."""


class RunStreams(NamedTuple):
    """The three independent random streams of one run."""

    demand: np.random.SeedSequence
    gate: np.random.SeedSequence
    engine: np.random.SeedSequence


def run_streams(seed: int) -> RunStreams:
    """Split a run seed into the demand, gate and engine streams (in that order, always).

    Parameters
    ----------
    seed : int
        The run's seed (>= 0).

    Returns
    -------
    RunStreams
        The demand, gate and engine streams, the children of ``SeedSequence(seed)``.

    Raises
    ------
    ValueError
        For a seed that is not an int >= 0 (a bool is refused).

    Examples
    --------
    >>> streams = run_streams(7)
    >>> streams.gate.spawn_key
    (1,)
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an int >= 0 (got {seed!r})")
    return RunStreams(*np.random.SeedSequence(int(seed)).spawn(3))


def child_stream(parent: np.random.SeedSequence, k: int) -> np.random.SeedSequence:
    """The k-th child of ``parent``, the same on every call (``spawn`` would move on).

    Children of the demand stream: 0 compliance. Of the gate stream: 0 mass misreport, 1 mass
    noise. Of the engine stream: 0 message loss (highway engine).

    Parameters
    ----------
    parent : numpy.random.SeedSequence
        The stream, usually one of [`run_streams`][momentum_highway.gate_process.run_streams].
    k : int
        Index of the child (its last spawn key).

    Returns
    -------
    numpy.random.SeedSequence
        The child: ``parent``'s entropy, with ``k`` appended to its spawn key.
    """
    return np.random.SeedSequence(entropy=parent.entropy,
                                  spawn_key=tuple(parent.spawn_key) + (int(k),))


def engine_seed(seed: int) -> int:
    """An int seed for a simulator's own generator, from the run's engine stream.

    Parameters
    ----------
    seed : int
        The run's seed (>= 0).

    Returns
    -------
    int
        The first 32-bit word of the engine stream's state, in ``[0, 2**32)``.

    Raises
    ------
    ValueError
        For a seed that is not an int >= 0 (as
        [`run_streams`][momentum_highway.gate_process.run_streams]).
    """
    return int(run_streams(seed).engine.generate_state(1, dtype=np.uint32)[0])


def gate_process_bytes(setup: GateSetup, n_runs: int) -> float:
    """Estimated peak bytes of ``n_runs`` runs of ``setup`` in one process.

    Per run: [`RUN_TICK_BYTES`][momentum_highway.gate_process.RUN_TICK_BYTES] per control
    tick, plus the buffers of advice in transit (``setup.robustness.advice_delay_s``).

    Parameters
    ----------
    setup : GateSetup
        The run's [`GateSetup`][momentum_highway.scenarios.GateSetup] (its ``duration``,
        ``period`` and ``robustness`` are read).
    n_runs : int
        Runs stepped together in the process.

    Returns
    -------
    float
        The estimate, bytes; a float, so an absurd duration cannot overflow it.
    """
    ticks = float(setup.duration) / setup.period + 1.0
    delay = setup.robustness.advice_delay_s / setup.period
    return n_runs * (ticks * RUN_TICK_BYTES + (delay + 1.0) * ADVICE_TICK_BYTES)


def check_gate_memory(setup: GateSetup, n_runs: int = 1) -> None:
    """Refuse ``n_runs`` runs of ``setup`` whose per-tick arrays would not fit in memory.

    The estimate is [`gate_process_bytes`][momentum_highway.gate_process.gate_process_bytes];
    the limit that of [`check_memory`][momentum_highway.memory.check_memory].

    Parameters
    ----------
    setup : GateSetup
        The run's [`GateSetup`][momentum_highway.scenarios.GateSetup].
    n_runs : int, default 1
        Runs stepped together in the process.

    Raises
    ------
    ValueError
        When the estimate exceeds the memory available; the message names ``duration``, the
        number of runs stepped together and about how long a run would fit.
    """
    need = gate_process_bytes(setup, n_runs)
    limit = memory_limit()
    runs = f"{n_runs} runs stepped together" if n_runs > 1 else "one run"
    most = (f"at most about {limit / (n_runs * RUN_TICK_BYTES) * setup.period:.3g} s fits"
            if limit else "")
    check_memory(need, f"duration = {setup.duration:g} s ({setup.duration / setup.period:.3g} "
                       f"control ticks, {runs}): the gate process's per-tick arrays", most)


# ------------------------------------------------------------------ the tick's bookkeeping
# Compiled loops over a batch's queues and arrivals: each replaces a chain of numpy calls over
# (runs, ...) arrays (a few microseconds each, most of the process's cost per tick at a batch
# of hundreds of runs) with one pass that reads and writes the same entries.


@numba.njit(cache=True, error_model="numpy")
def _queue_heads(order, n_entered, n_arrived, depth):  # pragma: no cover - compiled
    """(runs, depth): each run's ``depth`` oldest queued arrival ticks, -1 past its queue."""
    runs = order.shape[0]
    out = np.full((runs, depth), -1, np.int64)
    for r in range(runs):
        first = n_entered[r]
        for j in range(min(depth, n_arrived[r] - first)):
            out[r, j] = order[r, first + j]
    return out


@numba.njit(cache=True, error_model="numpy")
def _enter(order, n_entered, n_arrived, counts, t_entered, time):  # pragma: no cover
    """The ``counts[r]`` oldest queued arrivals of each run r enter at ``time``; False (and
    nothing written) when a count is below 0 or above its run's queue."""
    runs = order.shape[0]
    for r in range(runs):
        if counts[r] < 0 or counts[r] > n_arrived[r] - n_entered[r]:
            return False
    for r in range(runs):
        first = n_entered[r]
        for j in range(counts[r]):
            t_entered[r, order[r, first + j]] = time
        n_entered[r] = first + counts[r]
    return True


@numba.njit(cache=True, error_model="numpy")
def _gate_inputs(ids, ok, decision, arrive, seen_rho, gate_u):  # pragma: no cover
    """The seen rho_max and the coin of each arrival at the gate ((runs, m); 0 and 1 where
    not ``ok``), and what is wrong with them: 0 nothing, 1 an arrival decided before, 2 a
    tick at which no vehicle arrived (or outside the run)."""
    runs, m = ids.shape
    n_ticks = decision.shape[1]
    rho = np.zeros((runs, m))
    u = np.ones((runs, m))
    twice = False
    no_arrival = False
    for r in range(runs):
        for j in range(m):
            if not ok[r, j]:
                continue
            t = ids[r, j]
            if t < 0 or t >= n_ticks:
                no_arrival = True
                continue
            if decision[r, t] >= 0:
                twice = True
            if not arrive[r, t]:
                no_arrival = True
            rho[r, j] = seen_rho[r, t]
            u[r, j] = gate_u[r, t]
    return (1 if twice else 2 if no_arrival else 0), rho, u


@numba.njit(cache=True, error_model="numpy")
def _record_decisions(ids, ok, admitted, arrival_class, decision, t_decided, time, requests,
                      admissions):  # pragma: no cover - compiled
    """Each arrival's decision and its time, and the tick's requests and admissions per (true)
    class."""
    runs, m = ids.shape
    for r in range(runs):
        for j in range(m):
            if not ok[r, j]:
                continue
            t = ids[r, j]
            c = arrival_class[r, t]
            requests[r, c] += 1
            if admitted[r, j]:
                admissions[r, c] += 1
            decision[r, t] = 1 if admitted[r, j] else 0
            t_decided[r, t] = time


class GateProcess:
    """Level 1 of ``setup`` for ``len(seeds)`` runs in lockstep.

    The whole run's demand, gate coins and robustness draws are drawn at construction, from
    each seed's [`run_streams`][momentum_highway.gate_process.run_streams]. Per control tick
    an engine calls, in this order:

    1. [`begin_tick`][momentum_highway.gate_process.GateProcess.begin_tick] - this tick's arrivals join the entry queue;
    2. [`queued`][momentum_highway.gate_process.GateProcess.queued] / [`entered`][momentum_highway.gate_process.GateProcess.entered] - which arrivals wait, and which the engine placed;
    3. [`decide`][momentum_highway.gate_process.GateProcess.decide] - exactly once, with the arrivals at the gate now (maybe none); the
       controller steps once per tick, as in the paper;
    4. [`end_tick`][momentum_highway.gate_process.GateProcess.end_tick] - writes the tick's history row, with the engine's own columns.

    Parameters
    ----------
    setup : GateSetup
        The run's [`GateSetup`][momentum_highway.scenarios.GateSetup]: fleet, arrival
        probability, duration and period, access settings (used when
        ``setup.access_control``; otherwise every vehicle is admitted) and robustness.
    seeds : int or sequence of int
        One seed per run (>= 0); a single int is one run.

    Raises
    ------
    ValueError
        For an empty ``seeds``, a seed that is not an int >= 0, or runs whose per-tick arrays
        would not fit in memory
        ([`check_gate_memory`][momentum_highway.gate_process.check_gate_memory]).

    Examples
    --------
    Two runs of the access study's scenario B, the first tick, without traffic (every
    arrival is placed and reaches the gate at once):

    >>> from momentum_highway.scenarios import resolve_gate_setup
    >>> process = GateProcess(resolve_gate_setup("access", "B"), [0, 1])
    >>> arrived = process.begin_tick()
    >>> process.enter_all()
    >>> heads = process.queue_heads(1)
    >>> admitted = process.decide(heads)
    >>> process.end_tick()
    >>> process.run_history(0)["t"].tolist()
    [0.0]
    """

    def __init__(self, setup: GateSetup, seeds: Sequence[int] | int) -> None:
        seeds = [seeds] if isinstance(seeds, (int, np.integer)) else list(seeds)
        if not seeds:
            raise ValueError("seeds must name at least one run")
        check_gate_memory(setup, len(seeds))  # before the first per-tick array
        self.setup = setup
        self.n_runs = len(seeds)
        self.n_ticks = setup.n_ticks
        self.period = setup.period
        fleet = setup.fleet
        self.kinds = fleet.kinds
        self.classes = MomentumClasses(setup.access.class_boundaries)
        self.n_classes = self.classes.n_classes
        self.kind_rho = np.array([k.mass * min(k.v_max, setup.network.main_speed)
                                  for k in fleet.kinds])
        self.kind_class = np.asarray(self.classes.classify(self.kind_rho), dtype=np.int64)

        shape = (self.n_runs, self.n_ticks)
        self.arrive = np.zeros(shape, bool)
        self.kind = np.full(shape, -1, np.int64)
        self.gate_u = np.ones(shape)
        rob = setup.robustness
        self.robustness = rob
        #: per arrival tick: follows the speed advice (common random numbers, demand child 0)
        self.compliant = np.ones(shape, bool)
        mass_mult = np.ones(shape)
        heaviest = np.array([k.mass == max(q.mass for q in fleet.kinds) for k in fleet.kinds])
        for r, seed in enumerate(seeds):
            streams = run_streams(seed)
            demand = np.random.default_rng(streams.demand)
            # Two uniforms per tick, tick after tick: the kind of tick k's vehicle depends
            # neither on the arrival probability nor on the run's length (a shorter run is a
            # prefix of a longer one with the same seed).
            u = demand.random((self.n_ticks, 2))
            u_arrive, kinds = u[:, 0], fleet.index_of(u[:, 1])
            self.arrive[r] = u_arrive < setup.arrival_probability
            self.kind[r] = np.where(self.arrive[r], kinds, -1)
            self.gate_u[r] = np.random.default_rng(streams.gate).random(self.n_ticks)
            # Robustness draws, one per tick from dedicated children, always drawn (so one
            # option never moves another's numbers); with the defaults they change nothing.
            u_comply = np.random.default_rng(child_stream(streams.demand, 0)).random(self.n_ticks)
            self.compliant[r] = u_comply < rob.compliance
            u_lie = np.random.default_rng(child_stream(streams.gate, 0)).random(self.n_ticks)
            lie = (u_lie < rob.mass_misreport) & heaviest[np.maximum(self.kind[r], 0)]
            z = np.random.default_rng(child_stream(streams.gate, 1)).standard_normal(
                self.n_ticks)
            noise = np.maximum(1.0 + rob.mass_noise * z, 1e-3) if rob.mass_noise > 0 else 1.0
            mass_mult[r] = np.where(lie, rob.mass_misreport_factor, 1.0) * noise
        self.arrival_class = np.where(self.arrive, self.kind_class[np.maximum(self.kind, 0)], -1)
        #: per arrival tick: the mass the controllers see (declared, with noise) and its
        #: rho_max; classification at the gate uses these, the metrics the true ones.
        safe_kind = np.maximum(self.kind, 0)
        self.seen_mass = fleet.masses[safe_kind] * mass_mult
        self.seen_rho = self.kind_rho[safe_kind] * mass_mult

        # FIFO entry queue: arrival ticks in order, and how many have arrived / entered.
        self._order = np.full(shape, self.n_ticks, np.int64)
        counts = self.arrive.sum(axis=1)
        for r in range(self.n_runs):
            self._order[r, : counts[r]] = np.flatnonzero(self.arrive[r])
        self.n_arrived = np.zeros(self.n_runs, np.int64)
        self.n_entered = np.zeros(self.n_runs, np.int64)
        #: per arrival: -1 not decided yet, 0 refused (alt), 1 admitted (main)
        self.decision = np.full(shape, -1, np.int8)
        self.t_decided = np.full(shape, np.nan)
        self.t_entered = np.full(shape, np.nan)

        self.controller = (ErgodicAccessController.from_config(setup.access, (self.n_runs,))
                           if setup.access_control else None)
        self.tick = -1
        self._decided_this_tick = False
        self._requests = np.zeros((self.n_runs, self.n_classes), np.int64)
        self._admitted = np.zeros((self.n_runs, self.n_classes), np.int64)
        self.history: dict[str, np.ndarray] = {}
        self._rows = 0

    # ----------------------------------------------------------------------------- tick
    @property
    def time(self) -> float:
        return self.tick * self.period

    def begin_tick(self) -> np.ndarray:
        """Advance to the next tick.

        Returns
        -------
        numpy.ndarray
            Bool, shape (runs,): the runs with an arrival at the new tick.

        Raises
        ------
        RuntimeError
            When [`decide`][momentum_highway.gate_process.GateProcess.decide] was not called
            at the current tick, or the current tick is the run's last.
        """
        if self.tick >= 0 and not self._decided_this_tick:
            raise RuntimeError("decide() must be called once per tick, before the next tick")
        if self.tick + 1 >= self.n_ticks:
            raise RuntimeError(f"the run has {self.n_ticks} ticks; no tick after the last")
        self.tick += 1
        self._decided_this_tick = False
        self._requests[:] = 0
        self._admitted[:] = 0
        new = self.arrive[:, self.tick]
        self.n_arrived += new
        return new

    def queued(self, run: int) -> np.ndarray:
        """Arrival ticks waiting at the entry of ``run``, oldest first.

        Parameters
        ----------
        run : int
            Index of the run in the batch.

        Returns
        -------
        numpy.ndarray
            The arrival ticks (int64), a view of the process's queue: do not modify it.
        """
        return self._order[run, self.n_entered[run]: self.n_arrived[run]]

    @property
    def queue_length(self) -> np.ndarray:
        return self.n_arrived - self.n_entered

    def entered(self, run: int, count: int = 1) -> np.ndarray:
        """The engine placed the ``count`` oldest queued arrivals of ``run`` on the road.

        Their entry time is the current tick's time.

        Parameters
        ----------
        run : int
            Index of the run in the batch.
        count : int, default 1
            How many of the oldest queued arrivals entered.

        Returns
        -------
        numpy.ndarray
            Their arrival ticks, oldest first.

        Raises
        ------
        ValueError
            When fewer than ``count`` arrivals are queued in ``run``.
        """
        heads = self.queued(run)[:count]
        if heads.size < count:
            raise ValueError(f"only {heads.size} arrival(s) queued in run {run}, not {count}")
        self.n_entered[run] += count
        self.t_entered[run, heads] = self.time
        return heads

    def queue_heads(self, depth: int) -> np.ndarray:
        """The ``depth`` oldest queued arrival ticks of every run.

        Parameters
        ----------
        depth : int
            How many queue places to return per run.

        Returns
        -------
        numpy.ndarray
            Int64, shape (runs, depth): arrival ticks, oldest first; -1 past a run's queue.
        """
        return _queue_heads(self._order, self.n_entered, self.n_arrived, max(int(depth), 0))

    def enter_counts(self, counts: np.ndarray) -> None:
        """The engine placed the ``counts[r]`` oldest queued arrivals of each run r.

        Their entry time is the current tick's time.

        Parameters
        ----------
        counts : array_like of int
            Shape (runs,) (or anything of that size): arrivals placed per run.

        Raises
        ------
        ValueError
            For a count below 0 or above the run's queue length.
        """
        counts = np.asarray(counts, np.int64).reshape(self.n_runs)
        if not _enter(self._order, self.n_entered, self.n_arrived, counts, self.t_entered,
                      float(self.time)):
            raise ValueError("counts must be in [0, queue length] per run")

    def enter_all(self) -> None:
        """Every queued arrival enters at once (engines without an entry bottleneck)."""
        length = self.queue_length
        if not length.any():
            return
        offsets = np.arange(int(length.max()))
        valid = offsets < length[:, None]
        cols = np.minimum(self.n_entered[:, None] + offsets, self.n_ticks - 1)
        ids = np.take_along_axis(self._order, cols, axis=1)
        self.t_entered[np.nonzero(valid)[0], ids[valid]] = self.time
        self.n_entered += length

    def decide(self, arrivals: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
        """One gate step for every run, with the arrivals at the gate now.

        Call it exactly once per tick, also with no arrival: the controller steps once per
        tick. Each arrival is classified by the momentum the controllers see (``seen_rho``)
        and decided with its own coin (``gate_u``); without access control every arrival is
        admitted.

        Parameters
        ----------
        arrivals : array_like of int
            Shape (runs, m) (reshaped to it): the arrival ticks of the vehicles at the gate,
            padded with anything that ``valid`` masks.
        valid : array_like of bool, optional
            Shape (runs, m): which entries are arrivals. Default: the entries >= 0.

        Returns
        -------
        numpy.ndarray
            Bool, shape (runs, m): admitted (main road); False for refused and padding.

        Raises
        ------
        RuntimeError
            When it was already called at this tick.
        ValueError
            For an arrival decided before, or a tick at which no vehicle arrived (or one
            outside the run).
        """
        if self._decided_this_tick:
            raise RuntimeError("decide() was already called at this tick")
        ids = np.asarray(arrivals, dtype=np.int64).reshape(self.n_runs, -1)
        ok = (ids >= 0) if valid is None else np.asarray(valid, bool).reshape(ids.shape)
        # every arrival's seen rho_max and coin (0 and 1 on padding), all checked first
        wrong, rho, u = _gate_inputs(ids, ok, self.decision, self.arrive, self.seen_rho,
                                     self.gate_u)
        if wrong == 1:
            raise ValueError("an arrival reached the gate twice")
        if wrong == 2:
            raise ValueError("arrivals must be ticks at which a vehicle arrived")
        if self.controller is not None:
            admitted = self.controller.step_batch(rho, ok, u)
        else:
            admitted = ok.copy()
        _record_decisions(ids, ok, admitted, self.arrival_class, self.decision, self.t_decided,
                          float(self.time), self._requests, self._admitted)
        self._decided_this_tick = True
        return admitted

    def decide_one_run(self, run: int, arrivals: Sequence[int]) -> np.ndarray:
        """``decide`` for a batch of one run (the simulator-per-run engines).

        As [`decide`][momentum_highway.gate_process.GateProcess.decide], with the arrivals of
        run 0 only.

        Parameters
        ----------
        run : int
            Must be 0.
        arrivals : sequence of int
            The arrival ticks of the vehicles at the gate now (maybe none).

        Returns
        -------
        numpy.ndarray
            Bool, one per arrival: admitted.

        Raises
        ------
        ValueError
            Unless the process has exactly one run and ``run`` is 0; as
            [`decide`][momentum_highway.gate_process.GateProcess.decide] otherwise.
        RuntimeError
            As [`decide`][momentum_highway.gate_process.GateProcess.decide].
        """
        if self.n_runs != 1 or run != 0:
            raise ValueError("decide_one_run needs a process of exactly one run (run 0)")
        return self.decide(np.asarray(arrivals, np.int64).reshape(1, -1))[0]

    def end_tick(self, **engine_columns: np.ndarray) -> None:
        """Write this tick's history row: the process's columns, then the engine's.

        The process's columns are
        [`PROCESS_HISTORY_KEYS`][momentum_highway.gate_process.PROCESS_HISTORY_KEYS]; without
        access control ``pi``, ``yhat`` and ``e`` are NaN and ``y`` is the admissions of the
        tick.

        Parameters
        ----------
        **engine_columns : array_like
            The engine's own columns of the row, each broadcast to (runs, ...); the same names
            at every tick.

        Raises
        ------
        RuntimeError
            When [`decide`][momentum_highway.gate_process.GateProcess.decide] was not called
            at this tick.
        ValueError
            For a column named as one of the process's, or a set of columns that differs from
            the first row's.
        """
        if not self._decided_this_tick:
            raise RuntimeError("decide() must be called once per tick before end_tick()")
        arrivals = np.zeros((self.n_runs, self.n_classes), np.int64)
        new = np.flatnonzero(self.arrive[:, self.tick])
        arrivals[new, self.arrival_class[new, self.tick]] = 1
        if self.controller is not None:
            last = self.controller.latest()
            pi, yhat, e, y = last["pi"], last["yhat"], last["e"], last["y"]
        else:
            nan = np.full(self.n_runs, np.nan)
            pi, yhat, e, y = nan, nan, nan, self._admitted.sum(axis=1).astype(float)
        # (no copies: the row is copied into the history below)
        row = {"t": self.time, "arrivals": arrivals, "requests": self._requests,
               "admitted": self._admitted, "queue": self.queue_length, "pi": pi,
               "yhat": yhat, "e": e, "y": y}
        if not self.history:
            row["t"] = np.full(self.n_runs, self.time)
        for key, value in engine_columns.items():
            if key in row:
                raise ValueError(f"history column {key!r} belongs to the gate process")
            value = np.asarray(value)
            if not (value.ndim and value.shape[0] == self.n_runs):
                value = np.broadcast_to(value, (self.n_runs, *value.shape[1:]))
            row[key] = value
        if not self.history:
            self.history = {k: np.zeros((self.n_ticks, *np.shape(v)), np.asarray(v).dtype)
                            for k, v in row.items()}
        elif set(row) != set(self.history):
            raise ValueError(f"history columns changed: {sorted(row)} != {sorted(self.history)}")
        for key, value in row.items():
            self.history[key][self.tick] = value
        self._rows = self.tick + 1

    # --------------------------------------------------------------------------- results
    def run_history(self, run: int) -> dict[str, np.ndarray]:
        """The rows written so far of one run.

        Parameters
        ----------
        run : int
            Index of the run in the batch.

        Returns
        -------
        dict of str to numpy.ndarray
            Every history column, a copy of shape (ticks, ...).
        """
        return {k: v[: self._rows, run].copy() for k, v in self.history.items()}

    def take_histories(self) -> dict[str, np.ndarray]:
        """Every run's history at once, moved out of the process: what `run_history` gives
        run ``r`` is ``out[key][r]``.

        For an engine done with the process: each column becomes a (runs, ticks, ...) array
        and the process's own (ticks, runs, ...) one is released before the next column, so
        the histories of a batch never exist twice (a copy per run did, at the end of every
        batch). The process keeps no history afterwards.

        Returns
        -------
        dict of str to numpy.ndarray
            Every history column, (runs, ticks, ...), C-ordered.
        """
        out = {}
        for key in list(self.history):
            column = self.history.pop(key)[: self._rows]
            out[key] = np.ascontiguousarray(np.swapaxes(column, 0, 1))
            del column
        self._rows = 0
        return out

    def last(self, key: str, run: int = 0):
        """The newest value of a history column of ``run``.

        Parameters
        ----------
        key : str
            The column's name.
        run : int, default 0
            Index of the run in the batch.

        Returns
        -------
        numpy.ndarray or scalar or None
            The column's value at the last row written; None before the first row.

        Raises
        ------
        KeyError
            For a column the history does not have.
        """
        if not self._rows:
            return None
        return self.history[key][self._rows - 1, run]

    def arrival_table(self, run: int) -> dict[str, np.ndarray]:
        """Every arrival of ``run`` so far, oldest first.

        Parameters
        ----------
        run : int
            Index of the run in the batch.

        Returns
        -------
        dict of str to numpy.ndarray
            ``tick``, ``kind`` (index into the fleet's kinds), ``class`` (true class),
            ``decision`` (-1 not decided yet, 0 refused, 1 admitted), and ``t_arrival``,
            ``t_entered``, ``t_decided`` (s; NaN: not yet).
        """
        ticks = self._order[run, : self.n_arrived[run]]
        return {
            "tick": ticks,
            "kind": self.kind[run, ticks],
            "class": self.arrival_class[run, ticks],
            "decision": self.decision[run, ticks],
            "t_arrival": ticks * self.period,
            "t_entered": self.t_entered[run, ticks],
            "t_decided": self.t_decided[run, ticks],
        }
