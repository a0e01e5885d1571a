"""``--engine gate``: the access process without traffic dynamics.

Each arrival enters at once (no entry bottleneck) and reaches the gate after the time the
approach takes at its free speed, min(approach limit, vehicle maximum), from its entry
position (its half length, as in highway-env) to the gate; with the gate at spawn it is
decided when it arrives. Everything else is the shared
[`GateProcess`][momentum_highway.gate_process.GateProcess] with its common random numbers.

What it is for: the admitted shares, the composition and the control error it gives come
from the controller and the demand alone, so beside a traffic engine it tells how much of
each access-study number is the controller and how much is traffic. Travel times, risks and
vehicle counts on the roads are not modelled: they are NaN in the series and None in the
summaries, never zero. Runs are stepped together (``batch_size``), a thousand per numpy call.

Robustness options (``setup.robustness``): the gate-side ones, ``mass_misreport`` (with
``mass_misreport_factor``) and ``mass_noise``, act here through the gate process's
classification. ``compliance``, ``advice_delay_s`` and ``message_loss`` concern speed
control on main, which this engine does not simulate: they are accepted and ignored.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from momentum_highway.engines.base import Engine, GateEpisode
from momentum_highway.gate_process import GateProcess
from momentum_highway.scenarios import GateSetup

__all__ = ["GateLevelEngine", "ticks_to_gate"]


def ticks_to_gate(setup: GateSetup) -> np.ndarray:
    """Control ticks from entry to gate for each kind of the fleet (0 with the gate at spawn).

    A vehicle is decided at the first tick at which its centre, starting at half its length
    and moving at its free approach speed, has reached the gate.

    Parameters
    ----------
    setup : GateSetup
        The run ([`GateSetup`][momentum_highway.scenarios.GateSetup]): its gate position,
        approach speed limit, fleet and control period are read.

    Returns
    -------
    numpy.ndarray
        Int64, one per kind of ``setup.fleet``, ticks.

    Raises
    ------
    ValueError
        For a kind that cannot drive (``v_max = 0``) when the gate is not at spawn.

    Examples
    --------
    >>> from momentum_highway.scenarios import resolve_gate_setup
    >>> ticks_to_gate(resolve_gate_setup("access", "A")).tolist()
    [10, 10, 10]
    >>> ticks_to_gate(resolve_gate_setup("access", "A", {"gate_position": "spawn"})).tolist()
    [0, 0, 0]
    """
    if setup.gate_x is None:
        return np.zeros(len(setup.fleet.kinds), np.int64)
    out = []
    for kind in setup.fleet.kinds:
        v0 = min(setup.network.approach_speed, kind.v_max)
        if v0 <= 0:
            raise ValueError(f"kind {kind.name!r} cannot drive (v_max = {kind.v_max})")
        distance = max(setup.gate_x - kind.length / 2, 0.0)
        out.append(math.ceil(distance / (v0 * setup.period) - 1e-9))
    return np.array(out, np.int64)


class GateLevelEngine(Engine):
    """The gate-level engine ``gate``: the access controller and its gate without traffic.

    Each vehicle reaches the gate a fixed number of ticks after it is requested
    ([`ticks_to_gate`][momentum_highway.engines.gate.ticks_to_gate]); there is no road, so no
    safety measures, trajectories or overtake scenes. It runs 250 runs per batch, vectorised: the
    baseline of how much of each access number is the controller and how much the traffic.
    """
    name = "gate"
    traffic = False
    batch_size = 250
    records_trajectories = False  # no vehicles move: nothing to record
    supports_overtake = False
    overtake_trajectories = False
    one_run_per_process = False

    def run_gate(self, setup: GateSetup, seed: int) -> GateEpisode:
        """One run: ``run_gate_batch`` of one.

        See [`run_gate_batch`][momentum_highway.engines.gate.GateLevelEngine.run_gate_batch].

        Parameters
        ----------
        setup : GateSetup
            The run in preset terms.
        seed : int
            The run seed.

        Returns
        -------
        GateEpisode
            Traffic columns (``on_main``, ``on_alt``, risks, travel times) are NaN.
        """
        return self.run_gate_batch([setup], [seed])[0]

    def run_gate_batch(self, setups: Sequence[GateSetup], seeds: Sequence[int]
                       ) -> list[GateEpisode]:
        """Runs of one setup stepped together through one ``GateProcess``.

        One [`GateProcess`][momentum_highway.gate_process.GateProcess] of all the runs; setups
        that differ are run one group at a time (the runner batches runs of one scenario
        only). Each run's episode is the one
        [`run_gate`][momentum_highway.engines.gate.GateLevelEngine.run_gate] gives for its seed.

        Parameters
        ----------
        setups : sequence of GateSetup
            One setup per run.
        seeds : sequence of int
            One seed per run.

        Returns
        -------
        list of GateEpisode
            One per run, in order (empty for no setups).

        Raises
        ------
        ValueError
            For sequences of different lengths (when the setups differ), a kind that cannot
            reach the gate, or runs that would not fit in memory.
        """
        setups = list(setups)
        if not setups:
            return []
        if any(s != setups[0] for s in setups[1:]):
            # One batch steps one model; the runner batches runs of one scenario only.
            return [ep for s, seed in zip(setups, seeds, strict=True)
                    for ep in self.run_gate_batch([s], [seed])]
        setup = setups[0]
        proc = GateProcess(setup, list(seeds))
        delay = ticks_to_gate(setup)
        delays = np.unique(delay)
        n_runs, n_classes = proc.n_runs, proc.n_classes
        nan_classes = np.full((n_runs, n_classes), np.nan)
        nan_runs = np.full(n_runs, np.nan)
        decided = np.zeros(n_runs, np.int64)
        for _ in range(proc.n_ticks):
            proc.begin_tick()
            proc.enter_all()
            k = proc.tick
            ids = np.full((n_runs, delays.size), -1, np.int64)
            for j, d in enumerate(delays):
                if k - d < 0:
                    continue
                at = k - d
                kind = proc.kind[:, at]
                hit = proc.arrive[:, at] & (delay[np.maximum(kind, 0)] == d)
                ids[hit, j] = at
            proc.decide(ids)
            decided += (ids >= 0).sum(axis=1)
            proc.end_tick(on_main=nan_classes, on_approach=proc.n_entered - decided,
                          on_alt=nan_runs, risk_self=nan_runs, risk_other=nan_runs)
        return [self._episode(proc, r) for r in range(n_runs)]

    def _episode(self, proc: GateProcess, run: int) -> GateEpisode:
        table = proc.arrival_table(run)
        entered = np.isfinite(table["t_entered"])
        kinds = proc.kinds
        kind_idx = table["kind"][entered]
        n = int(entered.sum())
        route = np.where(table["decision"][entered] == 1, "main",
                         np.where(table["decision"][entered] == 0, "alt", "approach"))
        nan = np.full(n, np.nan)
        vehicles = {
            "vid": np.arange(n, dtype=np.int64),
            "arrival": table["tick"][entered].astype(np.int64),
            "kind": np.array([kinds[i].name for i in kind_idx], dtype=str),
            "mass": np.array([kinds[i].mass for i in kind_idx], dtype=float),
            "class": table["class"][entered].astype(np.int64),
            "route": route.astype(str),
            "t_enter_main": nan, "t_exit_main": nan.copy(), "travel_time_s": nan.copy(),
            "risk_self": nan.copy(), "risk_other": nan.copy(),
            "crashed": np.zeros(n, bool),
        }
        return GateEpisode(history=proc.run_history(run), vehicles=vehicles, crashes=0,
                           crashes_on_main=0, period=proc.period, engine=self.name)
