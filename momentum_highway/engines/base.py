"""The engine contract: what every simulator returns, and the interface it implements.

An engine turns a run in preset terms (a resolved [`GateSetup`][momentum_highway.scenarios.GateSetup]
or [`OvertakeScenario`][momentum_highway.scenarios.OvertakeScenario], and a run seed) into an episode
defined here, once. Metrics, summaries, figures and reports are computed from these episodes
only, never from an engine's internals, so a table of two engines side by side compares like
with like. Level 1 is shared: every gate engine runs
[`GateProcess`][momentum_highway.gate_process.GateProcess], seeded from the run seed, so engines given
one seed see the same demand (common random numbers).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from momentum_highway.gate_process import PROCESS_HISTORY_KEYS
from momentum_highway.scenarios import GateSetup, OvertakeScenario

__all__ = [
    "CAPABILITIES",
    "HISTORY_KEYS",
    "OPTIONAL_VEHICLE_KEYS",
    "OVERTAKE_TRACE_KEYS",
    "VEHICLE_KEYS",
    "Engine",
    "EngineUnsupported",
    "GateEpisode",
    "OvertakeEpisode",
]

HISTORY_KEYS: tuple[str, ...] = (
    *PROCESS_HISTORY_KEYS, "on_main", "on_approach", "on_alt", "risk_self", "risk_other",
)
"""Per-tick history of a gate run: the gate process's columns, then the engine's. ``on_main`` is
ticks x classes; an engine without traffic fills traffic columns with NaN."""

VEHICLE_KEYS: tuple[str, ...] = (
    "vid", "arrival", "kind", "mass", "class", "route", "t_enter_main", "t_exit_main",
    "travel_time_s", "risk_self", "risk_other", "crashed",
)
"""One row per vehicle that arrived and entered the network. ``arrival`` is the tick at which it
arrived (the common-random-numbers key that pairs a vehicle across engines); ``route`` is
"main", "alt", or "approach" while undecided; undefined numbers are NaN."""

OPTIONAL_VEHICLE_KEYS: tuple[str, ...] = ("lane_changes", "reports_lost")
"""Vehicle columns an engine may add (written to the run's series when present):
``lane_changes``, the lane changes completed on the protected road; ``reports_lost``, the
vehicle's speed-control reports lost on it (``message_loss``, the speed process's count)."""

OVERTAKE_TRACE_KEYS: tuple[str, ...] = (
    "t", "speed", "reference_speed", "dv_self", "dv_other", "gap", "lane", "leader_speed",
)
"""The follower's series of an overtake run, one sample per simulation frame."""


class EngineUnsupported(ValueError):
    """The engine exists but does not run this study."""


def _check_keys(what: str, got: Mapping[str, Any], want: Sequence[str]) -> None:
    missing = [k for k in want if k not in got]
    if missing:
        raise ValueError(f"{what} lacks {missing}")


@dataclass
class GateEpisode:
    """One run of a gate study (access or combined), engine-independent.

    Crash counts are every collision the engine reports between simulated vehicles, and
    those on the protected road.

    Parameters
    ----------
    history : dict of str to numpy.ndarray
        [`HISTORY_KEYS`][momentum_highway.engines.base.HISTORY_KEYS] (at least), one row per
        control tick, every column as long as ``t``.
    vehicles : dict of str to numpy.ndarray
        [`VEHICLE_KEYS`][momentum_highway.engines.base.VEHICLE_KEYS] (at least; and any of
        [`OPTIONAL_VEHICLE_KEYS`][momentum_highway.engines.base.OPTIONAL_VEHICLE_KEYS]), one
        entry per vehicle.
    crashes : int
        Collisions in the whole network.
    crashes_on_main : int
        Those on the protected road.
    period : float
        The control period, s.
    engine : str
        The engine's name.
    safety : dict of str to numpy.ndarray, optional
        Surrogate safety measures of the run, or None if the engine computes none (see the
        attribute below).

    Raises
    ------
    ValueError
        For a history or vehicle table that lacks a key, or history columns of different
        lengths.
    """

    history: dict[str, np.ndarray]
    vehicles: dict[str, np.ndarray]
    crashes: int
    crashes_on_main: int
    period: float
    engine: str
    #: Surrogate safety measures of the run, or None if the engine computes none: the
    #: per-vehicle table of [`momentum_highway.safety.SafetyAccumulator.vehicle_table`][momentum_highway.safety.SafetyAccumulator.vehicle_table]
    #: as ``veh_<column>`` and its conflict events as ``event_<column>``, zones ``main``
    #: (the protected road) and ``other``. Stored in the series as ``ssm_<key>``.
    safety: dict[str, np.ndarray] | None = None

    def __post_init__(self) -> None:
        _check_keys(f"{self.engine} history", self.history, HISTORY_KEYS)
        _check_keys(f"{self.engine} vehicle table", self.vehicles, VEHICLE_KEYS)
        n = len(self.history["t"])
        short = [k for k in HISTORY_KEYS if len(self.history[k]) != n]
        if short:
            raise ValueError(f"{self.engine} history columns {short} are not {n} ticks long")

    def series(self) -> dict[str, np.ndarray]:
        """Arrays for the run's ``.npz``: the history, then the vehicle table as ``veh_*``."""
        out = {k: np.asarray(self.history[k]) for k in HISTORY_KEYS}
        out.update({f"veh_{k}": np.asarray(self.vehicles[k]) for k in VEHICLE_KEYS})
        out.update({f"veh_{k}": np.asarray(self.vehicles[k]) for k in OPTIONAL_VEHICLE_KEYS
                    if k in self.vehicles})
        out["crash_counts"] = np.array([self.crashes, self.crashes_on_main], dtype=np.int64)
        out["period"] = np.array(self.period)
        if self.safety is not None:
            out.update({f"ssm_{k}": np.asarray(v) for k, v in self.safety.items()})
        return out


def vehicle_columns(rows: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    """The vehicle table as typed columns (None becomes NaN) from one dict per vehicle."""
    def num(key: str) -> np.ndarray:
        return np.array([np.nan if r[key] is None else float(r[key]) for r in rows], dtype=float)

    return {
        "vid": np.array([int(r["vid"]) for r in rows], dtype=np.int64),
        "arrival": np.array([int(r["arrival"]) for r in rows], dtype=np.int64),
        "kind": np.array([str(r["kind"]) for r in rows], dtype=str),
        "mass": num("mass"),
        "class": np.array([int(r["class"]) for r in rows], dtype=np.int64),
        "route": np.array([str(r["route"]) for r in rows], dtype=str),
        "t_enter_main": num("t_enter_main"),
        "t_exit_main": num("t_exit_main"),
        "travel_time_s": num("travel_time_s"),
        "risk_self": num("risk_self"),
        "risk_other": num("risk_other"),
        "crashed": np.array([bool(r["crashed"]) for r in rows], dtype=bool),
        **{k: np.array([int(r[k]) for r in rows], dtype=np.int64)
           for k in OPTIONAL_VEHICLE_KEYS if rows and k in rows[0]},
    }


@dataclass
class OvertakeEpisode:
    """One overtake scene: the follower's trace and the numbers its summary needs.

    Parameters
    ----------
    trace : dict of str to numpy.ndarray
        [`OVERTAKE_TRACE_KEYS`][momentum_highway.engines.base.OVERTAKE_TRACE_KEYS] (at least),
        one sample per simulation frame, SI units.
    params : dict of str to float
        The resolved SI numbers the scene ran with (``radius``, ``dv_self_max``,
        ``dv_other_max``, ``v_max``, ``v_min``), so the summary never re-reads a preset.
    risk_self, risk_other : float
        The follower's exceedance risks, m/s * s.
    overtaken : bool
        The follower passed the leader.
    crashed : bool
        The follower crashed.
    engine : str
        The engine's name.
    video : pathlib.Path, optional
        The video rendered, if any.
    extra : dict, default {}
        Further numbers of the scene (the surrogate safety measures per role, where the
        engine computes them).

    Raises
    ------
    ValueError
        For a trace or params that lack a key.
    """

    trace: dict[str, np.ndarray]
    params: dict[str, float]
    risk_self: float
    risk_other: float
    overtaken: bool
    crashed: bool
    engine: str
    video: Path | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_keys(f"{self.engine} overtake trace", self.trace, OVERTAKE_TRACE_KEYS)
        _check_keys(f"{self.engine} overtake params", self.params,
                    ("radius", "dv_self_max", "dv_other_max", "v_max", "v_min"))


CAPABILITIES: Mapping[str, type] = {
    "traffic": bool,
    "batch_size": int,
    "records_trajectories": bool,
    "supports_overtake": bool,
    "overtake_trajectories": bool,
    "one_run_per_process": bool,
}
"""What an engine declares it can do, and the type of each declaration (see
[`Engine`][momentum_highway.engines.base.Engine])."""


def _asked_for(trajectories: Any) -> bool:
    """True if ``trajectories`` (a path, or one path or None per run) asks for any table."""
    if trajectories is None or isinstance(trajectories, (str, Path)):
        return trajectories is not None
    return any(p is not None for p in trajectories)


def _refused_unless(flag: str, what: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Wrap an engine method so that ``trajectories=`` reaches it only if the engine declares
    ``flag``; asked anyway, the engine raises [`EngineUnsupported`][momentum_highway.engines.base.EngineUnsupported]. This is why an
    engine that records nothing needs no ``trajectories`` parameter, and why every caller can
    ask every engine the same way. The flag is read per call, so a subclass that turns it on
    inherits a method that passes the paths through."""
    def wrap(method: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(method)
        def checked(self: Engine, *args: Any, trajectories: Any = None, **kwargs: Any) -> Any:
            if getattr(self, flag):
                return method(self, *args, trajectories=trajectories, **kwargs)
            if _asked_for(trajectories):
                raise EngineUnsupported(f"engine {self.name!r} records no {what} "
                                        f"({flag} is False)")
            return method(self, *args, **kwargs)

        return checked
    return wrap


_TRAJECTORY_METHODS: Mapping[str, tuple[str, str]] = {
    "run_gate": ("records_trajectories", "trajectories"),
    "run_gate_batch": ("records_trajectories", "trajectories"),
    "run_overtake": ("overtake_trajectories", "overtake trajectories"),
}


class Engine:
    """A simulator behind the contract. Subclass it, declare what it can do in the class
    attributes below (the defaults: a traffic engine that runs the gate studies one run at a
    time and records nothing), and register it in ``engines``.

    Callers read these declarations and nothing else: no ``getattr`` for an attribute the
    class may lack, no look at a method's signature. Asked for what it does not declare, an
    engine raises [`EngineUnsupported`][momentum_highway.engines.base.EngineUnsupported] with one line naming itself and the capability
    (``trajectories=`` to an engine that records none, the overtake study to one without
    ``supports_overtake``); [`capabilities`][momentum_highway.engines.base.Engine.capabilities] lists the declarations. A declaration of the
    wrong type, or an overtake declaration that its ``run_overtake`` contradicts, fails when
    the class is defined.
    """

    name: ClassVar[str] = "engine"
    #: Simulates traffic: travel times, risks and collisions are meaningful. False: they are
    #: NaN in the series and None in the summaries, never zero.
    traffic: ClassVar[bool] = True
    #: Runs of one scenario the runner hands to [`run_gate_batch`][momentum_highway.engines.base.Engine.run_gate_batch] at once (1: one at a
    #: time). Each run's result must not depend on the batch it ran in.
    batch_size: ClassVar[int] = 1
    #: [`run_gate`][momentum_highway.engines.base.Engine.run_gate]/[`run_gate_batch`][momentum_highway.engines.base.Engine.run_gate_batch] write a trajectory table when given
    #: ``trajectories=`` ([`momentum_highway.trajectories`][momentum_highway.trajectories]).
    records_trajectories: ClassVar[bool] = False
    #: [`run_overtake`][momentum_highway.engines.base.Engine.run_overtake] runs the overtake study.
    supports_overtake: ClassVar[bool] = False
    #: [`run_overtake`][momentum_highway.engines.base.Engine.run_overtake] writes the scene's trajectory table when given ``trajectories=``
    #: (needs ``supports_overtake``).
    overtake_trajectories: ClassVar[bool] = False
    #: Holds one simulation per process (libsumo): parallel runs need worker processes with
    #: one thread each, which the runner checks for Dask workers.
    one_run_per_process: ClassVar[bool] = False

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        where = cls.__name__
        for key, kind in CAPABILITIES.items():
            value = getattr(cls, key)
            # type(), not isinstance: True is an int, and would pass as a batch size.
            if type(value) is not kind:
                raise TypeError(f"{where}.{key} must be {kind.__name__} (got {value!r})")
        if cls.batch_size < 1:
            raise ValueError(f"{where}.batch_size must be >= 1 (got {cls.batch_size!r})")
        overtakes = cls.run_overtake is not Engine.run_overtake
        if cls.supports_overtake != overtakes:
            raise TypeError(f"{where}.supports_overtake is {cls.supports_overtake} but the "
                            f"class {'defines' if overtakes else 'does not define'} "
                            f"run_overtake")
        if cls.overtake_trajectories and not cls.supports_overtake:
            raise TypeError(f"{where}.overtake_trajectories needs supports_overtake")
        for method, (flag, what) in _TRAJECTORY_METHODS.items():
            if method in vars(cls):
                setattr(cls, method, _refused_unless(flag, what)(vars(cls)[method]))

    @classmethod
    def capabilities(cls) -> dict[str, bool | int]:
        """The engine's declared capabilities, [`CAPABILITIES`][momentum_highway.engines.base.CAPABILITIES] order."""
        return {key: getattr(cls, key) for key in CAPABILITIES}

    @_refused_unless("records_trajectories", "trajectories")
    def run_gate(self, setup: GateSetup, seed: int, *,
                 trajectories: str | Path | None = None) -> GateEpisode:
        """One run of a gate study.

        Parameters
        ----------
        setup : GateSetup
            The run in preset terms
            ([`resolve_gate_setup`][momentum_highway.scenarios.resolve_gate_setup]).
        seed : int
            The run seed (split by [`run_streams`][momentum_highway.gate_process.run_streams]).
        trajectories : str or pathlib.Path, optional
            With ``records_trajectories``: a ``.npz`` path where the run's
            [`TrajectoryRecorder`][momentum_highway.trajectories.TrajectoryRecorder] table is
            written.

        Returns
        -------
        GateEpisode

        Raises
        ------
        EngineUnsupported
            When the engine does not run this study (the base class runs none), or
            ``trajectories`` is given to an engine that records none.
        """
        raise EngineUnsupported(f"engine {self.name!r} does not run the {setup.study} study")

    @_refused_unless("records_trajectories", "trajectories")
    def run_gate_batch(self, setups: Sequence[GateSetup], seeds: Sequence[int], *,
                       trajectories: Sequence[str | Path | None] | None = None
                       ) -> list[GateEpisode]:
        """Runs, one per setup and seed, each as ``run_gate`` would give it.

        See [`run_gate`][momentum_highway.engines.base.Engine.run_gate]. The base class
        runs them one after the other; an engine with ``batch_size > 1`` steps them together.

        Parameters
        ----------
        setups : sequence of GateSetup
            One setup per run.
        seeds : sequence of int
            One seed per run.
        trajectories : sequence of str or pathlib.Path or None, optional
            With ``records_trajectories``: one ``.npz`` path (or None) per run.

        Returns
        -------
        list of GateEpisode
            One per run, in order.

        Raises
        ------
        ValueError
            For sequences of different lengths.
        EngineUnsupported
            As [`run_gate`][momentum_highway.engines.base.Engine.run_gate].
        """
        setups, seeds = list(setups), list(seeds)
        paths = [None] * len(setups) if trajectories is None else list(trajectories)
        if not len(setups) == len(seeds) == len(paths):
            raise ValueError(f"setups, seeds and trajectories must have the same length "
                             f"(got {len(setups)}, {len(seeds)}, {len(paths)})")
        return [self.run_gate(s, seed, trajectories=p)
                for s, seed, p in zip(setups, seeds, paths, strict=True)]

    @_refused_unless("overtake_trajectories", "overtake trajectories")
    def run_overtake(self, scenario: OvertakeScenario, seed: int, *,
                     video: str | Path | None = None,
                     trajectories: str | Path | None = None) -> OvertakeEpisode:
        """One overtake scene (with ``supports_overtake``).

        Parameters
        ----------
        scenario : OvertakeScenario
            The scene
            ([`overtake_scenario`][momentum_highway.experiments.overtake.overtake_scenario]).
        seed : int
            The scene's seed.
        video : str or pathlib.Path, optional
            A file to render the scene into.
        trajectories : str or pathlib.Path, optional
            With ``overtake_trajectories``: a ``.npz`` path for its trajectory table.

        Returns
        -------
        OvertakeEpisode

        Raises
        ------
        EngineUnsupported
            Without ``supports_overtake``, or ``trajectories`` given to an engine without
            ``overtake_trajectories``.
        """
        raise EngineUnsupported(f"engine {self.name!r} does not run the overtake study "
                                f"(supports_overtake is False)")
