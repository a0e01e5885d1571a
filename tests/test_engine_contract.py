"""Every engine does what it declares: each registered engine and the engines guide's example.

For each: the declared capabilities have their types; ``run_gate`` on a short combined run of
a preset returns the contract's history and vehicle columns (traffic columns NaN exactly when
the engine declares no traffic); the same seed gives the same run, and ``run_gate_batch`` of two
seeds gives the two runs; trajectories are written when declared and refused with
``EngineUnsupported`` when not; the overtake runs when declared and is refused when not. Then
the declarations themselves: a wrong one fails when the class is defined, and no module of the
package finds out what an engine can do other than by reading them.
"""

from __future__ import annotations

import ast
import re

import numpy as np
import pytest
from test_docs import ALL_BLOCKS, ROOT, blocks

from momentum_highway.engines import (
    CAPABILITIES,
    HISTORY_KEYS,
    OVERTAKE_TRACE_KEYS,
    VEHICLE_KEYS,
    Engine,
    EngineUnavailable,
    EngineUnsupported,
    GateEpisode,
    OvertakeEpisode,
    engine_names,
    get_engine,
)
from momentum_highway.engines.base import OPTIONAL_VEHICLE_KEYS
from momentum_highway.scenarios import OVERTAKE_PRESET, GateSetup, resolve_gate_setup
from momentum_highway.trajectories import TRAJECTORY_KEYS

GUIDE = ROOT / "docs" / "guide" / "engines.md"
EXAMPLE = "guide-example"  # the complete engine of the guide's "Adding an engine"

# 40 s of scenario C: a dozen arrivals, about half of them on the protected road.
SETUP: GateSetup = resolve_gate_setup("combined", "C", duration=40.0, warmup=0.0)
SEEDS = (3, 4)
OVERTAKE = OVERTAKE_PRESET.with_(duration=8.0)


def guide_engine() -> Engine:
    """An instance of the engine the guide's ``my_engine.py`` block defines, run as written."""
    (block,) = [b for b in blocks(GUIDE) if b.title == "my_engine.py"]
    namespace: dict = {"__name__": "my_engine"}
    exec(compile(block.code, f"{GUIDE.name}:{block.line}", "exec"), namespace)
    (cls,) = [v for v in namespace.values()
              if isinstance(v, type) and issubclass(v, Engine) and v is not Engine]
    return cls()


@pytest.fixture(scope="module", params=[*engine_names(), EXAMPLE])
def engine(request) -> Engine:
    if request.param == EXAMPLE:
        return guide_engine()
    try:
        return get_engine(request.param)
    except EngineUnavailable as missing:
        pytest.skip(str(missing))


@pytest.fixture(scope="module")
def runs(engine) -> dict[str, list[GateEpisode]]:
    """``run_gate`` of each seed, of the first seed again, and ``run_gate_batch`` of both."""
    return {"single": [engine.run_gate(SETUP, s) for s in SEEDS],
            "again": [engine.run_gate(SETUP, SEEDS[0])],
            "batch": engine.run_gate_batch([SETUP] * len(SEEDS), list(SEEDS))}


def _equal(x: np.ndarray, y: np.ndarray) -> bool:
    if x.shape != y.shape or x.dtype.kind != y.dtype.kind:
        return False
    return bool(np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"))


def same_run(a: GateEpisode, b: GateEpisode) -> bool:
    """Assert that ``a`` and ``b`` are one run, every series column equal."""
    sa, sb = a.series(), b.series()
    differ = {k for k in {*sa, *sb} if k not in sa or k not in sb or not _equal(sa[k], sb[k])}
    assert not differ, f"{a.engine}: {sorted(differ)} differ"
    return True


def test_capabilities_are_declared_with_their_types(engine):
    caps = engine.capabilities()
    assert list(caps) == list(CAPABILITIES)
    for key, value in caps.items():
        assert type(value) is CAPABILITIES[key], (engine.name, key, value)
        assert getattr(engine, key) == value
    assert caps["batch_size"] >= 1
    assert caps["supports_overtake"] or not caps["overtake_trajectories"]


def test_run_gate_returns_the_contract(engine, runs):
    ep = runs["single"][0]
    assert isinstance(ep, GateEpisode) and ep.engine == engine.name
    assert list(ep.history) == list(HISTORY_KEYS)
    assert set(VEHICLE_KEYS) <= set(ep.vehicles) <= {*VEHICLE_KEYS, *OPTIONAL_VEHICLE_KEYS}
    assert len(ep.history["t"]) == round(SETUP.duration / SETUP.period) + 1
    n = len(ep.vehicles["vid"])
    assert n > 5 and all(len(col) == n for col in ep.vehicles.values())
    assert set(ep.vehicles["route"]) <= {"main", "alt", "approach"}
    # Traffic columns are numbers exactly when the engine declares traffic, NaN otherwise.
    for key in ("on_main", "on_alt", "risk_self", "risk_other"):
        finite = np.isfinite(ep.history[key])
        assert finite.all() if engine.traffic else not finite.any(), key
    assert np.isfinite(ep.vehicles["risk_self"]).any() == engine.traffic


def test_same_seed_same_run_and_a_batch_is_its_runs(engine, runs):
    first, second = runs["single"]
    assert same_run(runs["again"][0], first)
    assert not np.array_equal(first.history["arrivals"], second.history["arrivals"])
    assert len(runs["batch"]) == len(SEEDS)
    for single, batched in zip(runs["single"], runs["batch"], strict=True):
        assert same_run(batched, single)


def test_trajectories_are_written_when_declared_and_refused_when_not(engine, runs, tmp_path):
    single, batched = tmp_path / "single.npz", tmp_path / "batch" / "run_1.npz"
    if not engine.records_trajectories:
        for ask in (lambda: engine.run_gate(SETUP, SEEDS[0], trajectories=single),
                    lambda: engine.run_gate_batch([SETUP] * 2, list(SEEDS),
                                                  trajectories=[None, batched])):
            with pytest.raises(EngineUnsupported, match=rf"'{re.escape(engine.name)}'.*"
                                                        "records_trajectories"):
                ask()
        assert not any(tmp_path.rglob("*.npz"))
        return
    # Recording changes nothing in the run.
    assert same_run(engine.run_gate(SETUP, SEEDS[0], trajectories=single), runs["single"][0])
    episodes = engine.run_gate_batch([SETUP] * 2, list(SEEDS), trajectories=[None, batched])
    assert sorted(tmp_path.rglob("*.npz")) == sorted([single, batched])
    with np.load(batched) as table:
        assert set(TRAJECTORY_KEYS) <= set(table.files)
        assert np.unique(table["id"]).size > 5  # the run's dozen vehicles
    assert same_run(episodes[1], runs["single"][1])


def test_overtake_runs_when_declared_and_is_refused_when_not(engine, tmp_path):
    path = tmp_path / "overtake.npz"
    if not engine.supports_overtake:
        with pytest.raises(EngineUnsupported, match=rf"'{re.escape(engine.name)}'.*"
                                                    "supports_overtake"):
            engine.run_overtake(OVERTAKE, 0)
        return
    if engine.overtake_trajectories:
        ep = engine.run_overtake(OVERTAKE, 0, trajectories=path)
        with np.load(path) as table:
            assert set(TRAJECTORY_KEYS) <= set(table.files)
            assert set(np.unique(table["id"]).tolist()) == {0, 1}  # follower, leader
    else:
        with pytest.raises(EngineUnsupported, match="overtake_trajectories"):
            engine.run_overtake(OVERTAKE, 0, trajectories=path)
        assert not path.exists()
        ep = engine.run_overtake(OVERTAKE, 0)
    assert isinstance(ep, OvertakeEpisode) and ep.engine == engine.name
    assert set(OVERTAKE_TRACE_KEYS) <= set(ep.trace) and len(ep.trace["t"]) > 1
    assert ep.trace["t"][-1] == pytest.approx(OVERTAKE.duration, abs=1.0)


# ---------------------------------------------------------------- the declarations


@pytest.mark.parametrize("body, error, match", [
    ({"traffic": 1}, TypeError, r"Odd\.traffic must be bool \(got 1\)"),
    ({"batch_size": True}, TypeError, r"Odd\.batch_size must be int \(got True\)"),
    ({"batch_size": 0}, ValueError, r"Odd\.batch_size must be >= 1"),
    ({"supports_overtake": True}, TypeError, r"supports_overtake is True but the class does not"),
    ({"run_overtake": lambda self, scenario, seed, **kw: None}, TypeError,
     r"supports_overtake is False but the class defines run_overtake"),
    ({"overtake_trajectories": True, "supports_overtake": True,
      "run_overtake": lambda self, scenario, seed, **kw: None, "batch_size": 2}, None, None),
    ({"overtake_trajectories": True}, TypeError, r"Odd\.overtake_trajectories needs"),
])
def test_a_wrong_declaration_fails_when_the_class_is_defined(body, error, match):
    if error is None:
        assert type("Odd", (Engine,), body).capabilities()["batch_size"] == 2
        return
    with pytest.raises(error, match=match):
        type("Odd", (Engine,), body)


ENGINE_METHODS = frozenset(k for k in vars(Engine) if k.startswith("run_"))
# A name that holds an engine in the package's code, or a call that returns one.
ENGINE_EXPR = re.compile(r"^(eng|engine|self\.engine|get_engine\(.*\))$")


def capability_probes(source: str) -> list[str]:
    """The calls in ``source`` that find out what an engine can do other than by reading its
    declared capabilities: a signature taken of an engine method, or ``getattr``/``hasattr``
    of a capability or engine method, or on an engine."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Call) or not node.args:
            continue
        func, first = ast.unparse(node.func), node.args[0]
        if func.split(".")[-1] in ("signature", "getfullargspec", "getargspec"):
            if isinstance(first, ast.Attribute) and first.attr in ENGINE_METHODS:
                found.append(ast.unparse(node))
        elif func in ("getattr", "hasattr") and len(node.args) > 1:
            name = node.args[1]
            named = isinstance(name, ast.Constant) and name.value in {*CAPABILITIES,
                                                                      *ENGINE_METHODS}
            if named or ENGINE_EXPR.match(ast.unparse(first)):
                found.append(ast.unparse(node))
    return found


def test_the_probe_finder_finds_the_probes_it_replaced():
    assert capability_probes('bool(getattr(engine, "one_run_per_process", False))')
    assert capability_probes('"trajectories" in inspect.signature(eng.run_overtake).parameters')
    assert capability_probes('hasattr(get_engine(name), "anything")')
    assert capability_probes('getattr(cls, "records_trajectories")')
    assert not capability_probes('engine.one_run_per_process or getattr(args, "jobs", None)')


def test_no_module_probes_an_engine_for_a_capability():
    sources = {str(p.relative_to(ROOT)): p.read_text()
               for folder in ("momentum_highway", "benchmarks", "scripts", "examples")
               for p in sorted((ROOT / folder).rglob("*.py"))}
    sources.update({f"{b.page.relative_to(ROOT)}:{b.line}": b.code for b in ALL_BLOCKS
                    if b.lang == "python"})
    assert len(sources) > 100
    found = {where: p for where, code in sources.items() if (p := capability_probes(code))}
    assert not found, f"read the declared capability instead (Engine.capabilities()): {found}"

