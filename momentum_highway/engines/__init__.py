"""Engines by name: a registry resolved lazily, like gymnasium's env ids.

``get_engine("highway")`` imports the engine's module only when it is asked for, so the gate
engine runs without pygame and an engine whose optional extra is missing fails with one
message that names the extra. A third engine registers itself with [`register_engine`][momentum_highway.engines.register_engine]
(see [`momentum_highway.engines.base`][momentum_highway.engines.base] for the contract it implements and the
capabilities it declares, ``get_engine(name).capabilities()``).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from momentum_highway.engines.base import (
    CAPABILITIES,
    HISTORY_KEYS,
    OVERTAKE_TRACE_KEYS,
    VEHICLE_KEYS,
    Engine,
    EngineUnsupported,
    GateEpisode,
    OvertakeEpisode,
)

__all__ = [
    "CAPABILITIES",
    "HISTORY_KEYS",
    "OVERTAKE_TRACE_KEYS",
    "VEHICLE_KEYS",
    "Engine",
    "EngineUnavailable",
    "EngineUnsupported",
    "GateEpisode",
    "OvertakeEpisode",
    "check_engine",
    "engine_names",
    "get_engine",
    "register_engine",
    "registry",
]


class EngineUnavailable(ImportError):
    """A registered engine whose optional dependencies are not installed."""


@dataclass(frozen=True)
class EngineSpec:
    name: str
    entry_point: str  # "module:Class"
    extra: str | None = None  # the pip extra that installs what it needs
    requires: tuple[str, ...] = ()  # modules it imports
    description: str = ""


registry: dict[str, EngineSpec] = {}
"""name -> EngineSpec, like gymnasium's env registry"""
_INSTANCES: dict[str, Engine] = {}


def register_engine(name: str, entry_point: str, *, extra: str | None = None,
                    requires: tuple[str, ...] = (), description: str = "") -> None:
    """Make ``name`` resolvable by [`get_engine`][momentum_highway.engines.get_engine];
    ``entry_point`` is imported on first use only.

    Registering a name again replaces its entry (and drops the instance made from the old one).

    Parameters
    ----------
    name : str
        The engine's name, as ``get_engine`` and the ``engine`` options take it.
    entry_point : str
        ``"module:Class"``: the class, an [`Engine`][momentum_highway.engines.base.Engine]
        made with no arguments.
    extra : str or None
        The pip extra of momentum-highway that installs what the engine needs (named in the
        message when a module of ``requires`` is missing); None: none.
    requires : tuple of str
        Modules the engine imports, checked by ``get_engine`` before the entry point.
    description : str
        One line on the engine, shown where the registered engines are listed.

    Returns
    -------
    None

    Raises
    ------
    ValueError
        If ``entry_point`` has no ``:``.
    """
    if ":" not in entry_point:
        raise ValueError(f"entry_point must be 'module:Class' (got {entry_point!r})")
    registry[name] = EngineSpec(name, entry_point, extra, tuple(requires), description)
    _INSTANCES.pop(name, None)


def engine_names() -> list[str]:
    """The names of the registered engines, sorted."""
    return sorted(registry)


def check_engine(name: str) -> str:
    """Check that ``name`` is a registered engine.

    Parameters
    ----------
    name : str
        The engine asked for.

    Returns
    -------
    str
        ``name``.

    Raises
    ------
    ValueError
        If ``name`` is not registered (the message lists the registered engines with their
        descriptions).
    """
    if name not in registry:
        known = ", ".join(f"{n} ({s.description})" if s.description else n
                          for n, s in sorted(registry.items()))
        raise ValueError(f"engine must be one of: {known} (got {name!r})")
    return name


def get_engine(name: str) -> Engine:
    """The engine registered as ``name`` (one instance per process).

    The first call checks the engine's required modules, imports its entry point and makes
    the instance; later calls return the same one.

    Parameters
    ----------
    name : str
        A registered engine (see [`engine_names`][momentum_highway.engines.engine_names]).

    Returns
    -------
    Engine
        The engine ([`Engine`][momentum_highway.engines.base.Engine]).

    Raises
    ------
    ValueError
        If ``name`` is not registered.
    EngineUnavailable
        If a module the engine requires is not installed
        ([`EngineUnavailable`][momentum_highway.engines.EngineUnavailable]; the message
        names the pip extra that installs it).
    """
    check_engine(name)
    if name in _INSTANCES:
        return _INSTANCES[name]
    spec = registry[name]
    for module in spec.requires:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            hint = (f"pip install 'momentum-highway[{spec.extra}]'" if spec.extra
                    else f"install {module}")
            raise EngineUnavailable(
                f"engine {name!r} needs the {spec.extra or module!r} extra "
                f"(module {module!r} is missing: {exc}); {hint}") from exc
    module_name, attr = spec.entry_point.split(":")
    engine = getattr(importlib.import_module(module_name), attr)()
    _INSTANCES[name] = engine
    return engine


register_engine("highway", "momentum_highway.engines.highway:HighwayEngine",
                requires=("highway_env", "pygame"),
                description="highway-env, IDM/MOBIL traffic")
register_engine("batch", "momentum_highway.engines.batch:BatchEngine",
                description="the highway engine's IDM/MOBIL model, runs stepped as arrays")
register_engine("gate", "momentum_highway.engines.gate:GateLevelEngine",
                description="the access process without traffic")
register_engine("sumo", "momentum_highway.engines.sumo:SumoEngine", extra="sumo",
                requires=("libsumo", "sumo"),
                description="Eclipse SUMO, IDM with highway-env's parameters")
register_engine("sumo-krauss", "momentum_highway.engines.sumo:SumoKraussEngine", extra="sumo",
                requires=("libsumo", "sumo"),
                description="Eclipse SUMO, default Krauss and LC2013 (the authors' setting)")
