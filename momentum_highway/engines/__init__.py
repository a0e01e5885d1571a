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
    """Make ``name`` resolvable; ``entry_point`` is imported on first use only."""
    if ":" not in entry_point:
        raise ValueError(f"entry_point must be 'module:Class' (got {entry_point!r})")
    registry[name] = EngineSpec(name, entry_point, extra, tuple(requires), description)
    _INSTANCES.pop(name, None)


def engine_names() -> list[str]:
    """The names of the registered engines, sorted."""
    return sorted(registry)


def check_engine(name: str) -> str:
    """``name`` if it is registered, else ValueError listing the registered engines."""
    if name not in registry:
        known = ", ".join(f"{n} ({s.description})" if s.description else n
                          for n, s in sorted(registry.items()))
        raise ValueError(f"engine must be one of: {known} (got {name!r})")
    return name


def get_engine(name: str) -> Engine:
    """The engine registered as ``name`` (one instance per process)."""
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
