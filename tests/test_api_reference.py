"""The API reference (docs/reference/api.md) is complete, current and renders.

Fast checks, on the source: the page is what ``scripts/gen_api_reference.py`` writes; every
public name it documents has a docstring; every class and function on it that takes
parameters (its constructor or dataclass fields, its public methods) has a NumPy
``Parameters`` section naming exactly its parameters; no docstring of a documented module
holds a raw Sphinx role (the site renders Markdown: ``[Name][momentum_highway.module.Name]``
links); the documented modules are the ones docs/reference/public-api.md declares stable;
the ``Examples`` of the main entry points run (doctest).

Built page checks (one ``mkdocs build`` into a temporary folder, about 15 s): every class on
the page shows its constructor signature, no raw role and no literal ``:class:`` text is left,
the main entry points show a Parameters table, and the math pages carry KaTeX from the site.
"""

from __future__ import annotations

import doctest
import importlib
import os
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest
from griffe import DocstringSectionKind

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import gen_api_reference as gen  # noqa: E402

ROLE = re.compile(r":(?:class|func|meth|data|mod|attr|exc|obj):`")
# Modules being rewritten in parallel (issue 24): their Sphinx roles and missing docstrings are
# allowed here until then; each entry must still need its allowance, so the list only shrinks.
PENDING_ROLES: set[str] = set()
PENDING_DOCSTRINGS: set[str] = set()


def _names(module: str, *names: str) -> list[str]:
    return [f"{module}.{n}" for n in names]


# Names (module-level, or Class.method) of files being rewritten in parallel (issue 24) whose
# docstring has no NumPy Parameters section matching the signature. The set may only
# shrink: each entry must still fail the check (drop it once it passes), and no name may
# be added.
PENDING_PARAMETERS: set[str] = set()
# The main entry points: their docstrings carry Examples, run here.
DOCTEST_MODULES = ["momentum_highway.physics", "momentum_highway.controllers.speed",
                   "momentum_highway.controllers.access", "momentum_highway.injury",
                   "momentum_highway.units", "momentum_highway.scenarios",
                   "momentum_highway.vehicles", "momentum_highway.statistics",
                   "momentum_highway.catalogue", "momentum_highway.gate_process",
                   "momentum_highway.engines.gate", "momentum_highway.engines.highway",
                   "momentum_highway.envs.observation", "momentum_highway.highway_params",
                   "momentum_highway.rl.envs", "momentum_highway.rl.shield",
                   "momentum_highway.rl.policies", "momentum_highway.rl.evaluate",
                   "momentum_highway.experiments.overtake", "momentum_highway.experiments.sweep",
                   "momentum_highway.experiments.robustness",
                   "momentum_highway.experiments.records",
                   "momentum_highway.experiments.reproduce",
                   "momentum_highway.envs.wrappers.access"]
# Classes and functions whose rendered docstring must have a Parameters table.
WITH_PARAMETERS = [
    "momentum_highway.physics.delta_v", "momentum_highway.physics.closing_speed_cap",
    "momentum_highway.physics.reference_speed", "momentum_highway.physics.max_momentum",
    "momentum_highway.physics.MomentumClasses",
    "momentum_highway.controllers.speed.MomentumSpeedController",
    "momentum_highway.controllers.access.ErgodicAccessController",
    "momentum_highway.controllers.access.LogisticAdmission",
    "momentum_highway.injury.InjuryCurve", "momentum_highway.injury.InjuryCurve.threshold",
    "momentum_highway.envs.wrappers.access.MomentumAccessGate",
    "momentum_highway.rl.envs.make_env", "momentum_highway.scenarios.AccessControlConfig",
    "momentum_highway.scenarios.SpeedControlConfig", "momentum_highway.vehicles.get_kind",
    "momentum_highway.scenarios.resolve_gate_setup", "momentum_highway.scenarios.GateSetup",
    "momentum_highway.gate_process.GateProcess",
    "momentum_highway.gate_process.GateProcess.decide",
    "momentum_highway.rl.envs.EnvOptions", "momentum_highway.rl.shield.SpeedShield",
    "momentum_highway.rl.evaluate.evaluate", "momentum_highway.rl.evaluate.paired_differences",
    "momentum_highway.rl.train.train", "momentum_highway.video.RecordFrames",
    "momentum_highway.experiments.access.run_access_study",
    "momentum_highway.experiments.combined.run_combined_study",
    "momentum_highway.experiments.overtake.run_overtake",
    "momentum_highway.experiments.sweep.run_sweep",
    "momentum_highway.experiments.robustness.run_robustness",
    "momentum_highway.experiments.records.load_records",
    "momentum_highway.experiments.reproduce.reproduce",
    "momentum_highway.engines.base.Engine.run_gate",
]


@pytest.fixture(scope="module")
def package():
    return gen.load()


def module_of(package, path: str):
    return package if path == "momentum_highway" else package[path.removeprefix("momentum_highway.")]


def test_api_page_is_current():
    assert (ROOT / "docs/reference/api.md").read_text() == gen.page(), (
        "docs/reference/api.md is out of date: run python scripts/gen_api_reference.py")


def test_documented_modules_are_declared_stable():
    declared = (ROOT / "docs/reference/public-api.md").read_text()
    stable = declared.split("## Internal")[0]
    for path in gen.MODULES:
        short = path.removeprefix("momentum_highway.")
        last = "." + short.rsplit(".", 1)[-1]
        assert f"`{short}`" in stable or f"`{last}`" in stable, (
            f"{path} is on the API page but not declared stable in public-api.md")


def test_every_public_name_has_a_docstring(package):
    missing = []
    for path in gen.MODULES:
        module = module_of(package, path)
        if not module.docstring:
            missing.append(path)
        for name in gen.documented(module):
            member = module.members[name]
            target = member.final_target if member.is_alias else member
            if not target.docstring:
                missing.append(f"{path}.{name}")
    assert sorted(set(missing) - PENDING_DOCSTRINGS) == []
    assert PENDING_DOCSTRINGS <= set(missing), "a pending name got its docstring: drop it"


def _constructed(obj) -> bool:
    """A class with a constructor of its own, or a dataclass (griffe writes its __init__)."""
    return "__init__" in obj.members or "dataclass" in obj.labels


def _signature(obj) -> list[str] | None:
    """The parameters to document (no self/cls), or None for what needs no section."""
    if obj.is_class:
        if not _constructed(obj):
            return None
        obj = obj.members["__init__"]
    if not obj.is_function:
        return None
    names = [p.name for p in obj.parameters if p.name not in ("self", "cls")]
    return names or None


def _documented_parameters(*objs) -> list[str] | None:
    """Names in the NumPy Parameters sections of ``objs`` (None: no such section)."""
    names, found = [], False
    for obj in objs:
        if obj is None or not obj.docstring:
            continue
        for section in obj.docstring.parse("numpy"):
            if section.kind is DocstringSectionKind.parameters:
                found = True
                names += [p.name.lstrip("*") for p in section.value]
    return names if found else None


def parameter_problem(obj) -> str | None:
    """Why ``obj``'s Parameters section does not match its signature (None: it does)."""
    wanted = _signature(obj)
    if wanted is None:
        return None
    # merge_init_into_class: a class's table may be in its docstring or its __init__'s.
    init = obj.members.get("__init__") if obj.is_class else None
    documented = _documented_parameters(obj, init)
    if documented is None:
        return f"no Parameters section (parameters {wanted})"
    stale = [n for n in documented if n not in wanted]
    missing = [n for n in wanted if n not in documented]
    if stale or missing:
        return f"Parameters section: missing {missing}, not in the signature {stale}"
    return None


def parameter_problems(package) -> dict[str, str]:
    """Every class and function on the page, and every public method of its classes, whose
    Parameters section does not match its signature: ``{name: why}``."""
    out = {}
    for path in gen.MODULES:
        module = module_of(package, path)
        for name in gen.documented(module):
            member = module.members[name]
            target = member.final_target if member.is_alias else member
            objects = [(f"{path}.{name}", target)]
            if target.is_class:
                objects += [(f"{path}.{name}.{m}", meth) for m, meth in target.members.items()
                            if not m.startswith("_") and not meth.is_alias and meth.is_function]
            for where, obj in objects:
                problem = parameter_problem(obj)
                if problem is not None:
                    out[where] = problem
    return out


def test_parameters_are_documented(package):
    problems = parameter_problems(package)
    new = {k: v for k, v in problems.items() if k not in PENDING_PARAMETERS}
    assert new == {}, "give each a NumPy Parameters section naming exactly its parameters"
    fixed = sorted(PENDING_PARAMETERS - set(problems))
    assert fixed == [], "a pending name's Parameters section is right now: drop it"


def test_parameter_check_catches_mistakes():
    """The check above sees a missing section, a missing name and a stale one."""
    import griffe

    code = (
        "def none(a, b):\n    \"\"\"Nothing.\"\"\"\n"
        "def stale(a):\n    \"\"\"S.\n\n    Parameters\n    ----------\n    a : int\n"
        "        A.\n    b : int\n        Gone.\n    \"\"\"\n"
        "def good(a, *args, **kw):\n    \"\"\"G.\n\n    Parameters\n    ----------\n"
        "    a, *args : int\n        A.\n    **kw\n        K.\n    \"\"\"\n"
        "class C:\n    \"\"\"C.\n\n    Parameters\n    ----------\n    x : int\n"
        "        X.\n    \"\"\"\n    def __init__(self, x, y):\n        pass\n"
    )
    module = griffe.visit("m", filepath=Path("m.py"), code=code)
    assert "no Parameters" in parameter_problem(module["none"])
    assert "['b']" in parameter_problem(module["stale"])
    assert parameter_problem(module["good"]) is None
    assert "missing ['y']" in parameter_problem(module["C"])


def docstrings(obj):
    """Every docstring of ``obj`` and its members, with where it is."""
    if obj.docstring:
        yield obj.path, obj.docstring.value
    for member in obj.members.values():
        if not member.is_alias and not member.is_module:
            yield from docstrings(member)


def test_no_sphinx_roles(package):
    found, pending = [], set()
    for path in gen.MODULES:
        for where, text in docstrings(module_of(package, path)):
            if ROLE.search(text):
                (pending.add(path) if path in PENDING_ROLES else found.append(where))
    assert found == [], "Sphinx roles render as raw text; use [Name][momentum_highway.x.Name]"
    assert pending == PENDING_ROLES, "a pending module lost its roles: drop it from the list"


@pytest.mark.parametrize("name", DOCTEST_MODULES)
def test_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0
    assert result.attempted > 0, f"{name} has no Examples"


class _Objects(HTMLParser):
    """The mkdocstrings objects of a page: heading id -> kind, signature text, contents text."""

    def __init__(self):
        super().__init__()
        self.objects: dict[str, dict] = {}
        self.stack: list[str] = []  # open div classes
        self.current: str | None = None
        self.kinds: list[str] = []
        self.in_sig = 0
        self.text_target: str | None = None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        cls = attrs.get("class") or ""
        if tag == "div":
            self.stack.append(cls)
            if "doc-object" in cls:
                self.kinds.append(cls.split("doc-object doc-")[-1].split()[0])
            if "doc-signature" in cls and self.current:
                self.in_sig = len(self.stack)
        if tag in {"h2", "h3", "h4", "h5", "h6"} and "doc-heading" in cls and attrs.get("id"):
            self.current = attrs["id"]
            self.objects[self.current] = {"kind": self.kinds[-1] if self.kinds else "?",
                                          "signature": "", "text": ""}

    def handle_endtag(self, tag):
        if tag == "div" and self.stack:
            if self.in_sig == len(self.stack):
                self.in_sig = 0
            cls = self.stack.pop()
            if "doc-object" in cls and self.kinds:
                self.kinds.pop()

    def handle_data(self, data):
        if self.current:
            key = "signature" if self.in_sig else "text"
            self.objects[self.current][key] += data


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    # Not --strict: a page another change is midway through must not fail this test; the
    # strict build is .ci/run's.
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--no-strict", "--quiet",
                           "--site-dir", str(out)], cwd=ROOT, env=env, capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


@pytest.fixture(scope="module")
def api_objects(site):
    parser = _Objects()
    parser.feed((site / "reference" / "api.html").read_text())
    return parser.objects


def test_every_class_shows_its_signature(api_objects, package):
    classes = {k: v for k, v in api_objects.items() if v["kind"] == "class"}
    assert len(classes) > 50

    def constructed(path):  # a class with a constructor of its own (or a dataclass's)
        obj = package[path.removeprefix("momentum_highway.")]
        obj = obj.final_target if obj.is_alias else obj
        return "__init__" in obj.members or "dataclass" in obj.labels or any(
            "dataclass" in str(d.value) for d in obj.decorators)

    no_signature = [k for k, v in classes.items() if constructed(k) and "(" not in v["signature"]]
    assert no_signature == []
    # A constructor with parameters shows them (merge_init_into_class).
    for name in ["momentum_highway.envs.wrappers.access.MomentumAccessGate",
                 "momentum_highway.controllers.access.ErgodicAccessController",
                 "momentum_highway.video.RecordFrames"]:
        target = package[name.removeprefix("momentum_highway.")]
        init = target.members["__init__"]
        for param in init.parameters:
            if param.name != "self":
                assert param.name in classes[name]["signature"], (name, param.name)


def test_every_documented_name_is_on_the_page_once(api_objects, package):
    expected = [f"{path}.{name}" for path in gen.MODULES
                for name in gen.documented(module_of(package, path))]
    assert len(expected) == len(set(expected))
    missing = [n for n in expected if n not in api_objects]
    assert missing == []
    for name in ["run_access_study", "run_sweep", "load_records", "make_env", "EnvOptions",
                 "SpeedShield", "paired_differences", "UnknownConfigKeyWarning"]:
        assert sum(k.rsplit(".", 1)[-1] == name for k in api_objects) == 1, name


def test_no_raw_roles_on_the_page(api_objects):
    raw = [k for k, v in api_objects.items() if ROLE.search(v["text"])
           and not any(k.startswith(p + ".") or k == p for p in PENDING_ROLES)]
    assert raw == []


def test_entry_points_have_parameter_tables(site, api_objects):
    html = (site / "reference" / "api.html").read_text()
    for name in WITH_PARAMETERS:
        assert name in api_objects, name
        start = html.index(f'id="{name}"')
        nxt = re.search(r'<h[2-6] id="momentum_highway\.', html[start + 10:])
        section = html[start: start + 10 + (nxt.start() if nxt else len(html))]
        assert "Parameters:" in section or "<b>Parameters" in section or (
            "doc-section-title" in section and "Parameters" in section), name


@pytest.mark.parametrize("page", ["guide/controllers.html", "guide/safety.html",
                                  "guide/modelling.html"])
def test_math_is_typeset_from_the_site(site, page):
    html = (site / page).read_text()
    assert 'class="arithmatex"' in html
    scripts = re.findall(r'<script src="([^"]+)"', html)
    assert any(s.endswith("javascripts/katex/katex.min.js") for s in scripts)
    assert any(s.endswith("javascripts/katex-init.js") for s in scripts)
    assert not any(s.startswith(("http:", "https:", "//")) and "katex" in s for s in scripts)
    assert (site / "javascripts/katex/fonts/KaTeX_Main-Regular.woff2").is_file()
