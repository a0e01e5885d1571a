"""The package's import graph: no cycle, and presentation flows one way.

Every module of ``momentum_highway`` is parsed with ``ast`` (nothing is imported). An edge is
any import of a package module, at module level or inside a function; imports under
``if TYPE_CHECKING:`` are not edges (they never run). ``from momentum_highway.x import y``
is an edge to ``x.y`` when that is a module, else to ``x``; a package's ``__init__`` is a node
of its own (importing ``a.b`` is not counted as importing ``a``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import momentum_highway

PACKAGE = "momentum_highway"
ROOT = Path(momentum_highway.__file__).resolve().parent


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST, count_type_checking: bool):
    """Every Import/ImportFrom node, skipping the body of ``if TYPE_CHECKING:`` blocks."""
    stack = [tree]
    while stack:
        node = stack.pop()
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child) and not count_type_checking:
                stack.extend(child.orelse)  # the else branch does run
                continue
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                yield child
            stack.append(child)


def import_graph(count_type_checking: bool = False) -> dict[str, set[str]]:
    """Module -> the package modules it imports."""
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges: set[str] = set()
        for node in _imports(ast.parse(path.read_text(encoding="utf-8")), count_type_checking):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                if node.level:  # relative: resolve against the importing package
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    module = ".".join(base + ([node.module] if node.module else []))
                else:
                    module = node.module or ""
                targets = [f"{module}.{alias.name}" if f"{module}.{alias.name}" in modules
                           else module for alias in node.names]
            for target in targets:
                if target != PACKAGE and not target.startswith(PACKAGE + "."):
                    continue
                while target not in modules:  # `import a.b.c` of a name that is no module
                    target = target.rpartition(".")[0]
                edges.add(target)
        edges.discard(name)
        graph[name] = edges
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle ``[a, b, ..., a]`` of the graph, or None (depth-first, iterative)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    for start in sorted(graph):
        if state.get(start):
            continue
        path = [start]
        iters = [iter(sorted(graph[start]))]
        state[start] = 1
        while iters:
            nxt = next(iters[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                iters.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                iters.append(iter(sorted(graph.get(nxt, ()))))
    return None


def _under(name: str, package: str) -> bool:
    full = f"{PACKAGE}.{package}"
    return name == full or name.startswith(full + ".")


def test_the_graph_sees_real_imports():
    # The walker itself: a known module-level, function-level and relative-free import each.
    graph = import_graph()
    assert "momentum_highway.statistics" in graph["momentum_highway.experiments.summaries"]
    # run_validate_engines imports the studies inside the function: still an edge.
    assert "momentum_highway.experiments.combined" in graph[
        "momentum_highway.experiments.validate"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_no_import_cycle_even_for_type_checkers():
    cycle = find_cycle(import_graph(count_type_checking=True))
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


@pytest.mark.parametrize("layer", ["plots", "report"])
def test_presentation_imports_nothing_from_experiments(layer):
    graph = import_graph(count_type_checking=True)
    wrong = {(m, t) for m, targets in graph.items() if _under(m, layer)
             for t in targets if _under(t, "experiments")}
    assert not wrong, f"{layer} imports experiments: {sorted(wrong)}"


@pytest.mark.parametrize("module", ["statistics", "catalogue"])
def test_ground_floor_imports_nothing_from_the_package(module):
    graph = import_graph(count_type_checking=True)
    assert graph[f"{PACKAGE}.{module}"] == set()
    # And nothing outside numpy/scipy and the standard library.
    import sys

    tree = ast.parse((ROOT / f"{module}.py").read_text(encoding="utf-8"))
    tops = {(a.name if isinstance(n, ast.Import) else n.module or "").split(".")[0]
            for n in _imports(tree, True) for a in n.names}
    assert tops <= set(sys.stdlib_module_names) | {"numpy", "scipy", "__future__"}, tops


def private_imports() -> list[str]:
    """``from momentum_highway.x import _name`` across modules: each as "module: x._name".

    A name with a leading underscore is its module's own business; another module that
    needs it needs a public name (a submodule named with an underscore is a module, not a
    private name of its package, and may be imported)."""
    modules = _modules()
    found = []
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in _imports(ast.parse(path.read_text(encoding="utf-8")), True):
            if not isinstance(node, ast.ImportFrom):
                continue
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            if module != PACKAGE and not module.startswith(PACKAGE + "."):
                continue
            for alias in node.names:
                if (alias.name.startswith("_") and not alias.name.startswith("__")
                        and f"{module}.{alias.name}" not in modules):
                    found.append(f"{name}: {module}.{alias.name}")
    return found


def test_no_module_imports_another_modules_private_names():
    assert private_imports() == []
