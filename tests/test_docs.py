"""The documentation runs: every code block of README.md and docs/, every link, the CLI page.

The rules for code blocks (also on docs/about/contributing.md):

* ``python``: the page's python blocks run in order in one fresh interpreter, in a temporary
  folder, headless (``SDL_VIDEODRIVER=dummy``); a block with ``title="name.py"`` is written to
  that file instead, for the next blocks to import.
* ``bash``: run with ``bash -e`` in the same folder; a ``pip install`` of this project is
  checked (its extras exist in pyproject.toml), not run.
* ``console``: shown, not run; each ``momentum-highway ...`` line must parse.
* ``text``: shown, not run.

``<!-- docs-test: slow -->`` before a block runs it only under ``-m slow`` (by default its
``momentum-highway`` lines are parsed); ``<!-- docs-test: ci -->`` marks the test command, which
``.ci/run`` must run. Any other fence language fails.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import textwrap
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]
RUN, SHOWN = {"python", "bash"}, {"console", "text"}
FENCE = re.compile(r"^```(\S*)([^\n]*)\n(.*?)^```[ \t]*$", re.M | re.S)
MARKER = re.compile(r"<!--\s*docs-test:\s*(\w+)\s*-->\s*$")
SCRIPTS = ROOT / "scripts"
OPERATORS = {"&&", "||", ";", "|"}


def rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


@dataclass
class Block:
    page: Path
    line: int
    lang: str
    title: str | None
    code: str
    marker: str | None


def blocks(page: Path) -> list[Block]:
    text = page.read_text()
    out = []
    for m in FENCE.finditer(text):
        before = text[: m.start()].rstrip("\n").rsplit("\n", 1)[-1]
        marker = MARKER.search(before)
        title = re.search(r'title="([^"]+)"', m.group(2))
        out.append(Block(page, text.count("\n", 0, m.start()) + 1, m.group(1),
                         title.group(1) if title else None, m.group(3),
                         marker.group(1) if marker else None))
    return out


ALL_BLOCKS = [b for p in PAGES for b in blocks(p)]


def env() -> dict[str, str]:
    e = dict(os.environ, SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy", MPLBACKEND="Agg",
             PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    # The console scripts of the interpreter running the tests come first on PATH.
    e["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), e.get("PATH", "")])
    return e


def commands(code: str) -> list[str]:
    """The commands of a shell block: continuation lines joined, comments dropped."""
    joined = code.replace("\\\n", " ")
    out = []
    for line in joined.splitlines():
        words = shlex.split(line, comments=True)
        if words:  # operators stay bare, everything else is quoted as the shell would see it
            out.append(" ".join(w if w in OPERATORS else shlex.quote(w) for w in words))
    return out


def check_cli_line(command: str) -> None:
    """Every ``momentum-highway ...`` part of a command parses with the real parser."""
    from momentum_highway.cli import build_parser

    for part in re.split(r"\s*(?:&&|\|\||;|\|)\s*", command):
        words = shlex.split(part)
        if words and words[0] == "momentum-highway":
            try:
                build_parser().parse_args(words[1:])
            except SystemExit as exc:
                raise AssertionError(f"does not parse: {part}") from exc


def check_pip(part: str) -> None:
    """``pip install -e .`` or ``-e ".[a,b]"``: the extras exist in pyproject.toml."""
    import tomllib

    words = shlex.split(part)
    assert words[:3] == ["pip", "install", "-e"], part
    m = re.fullmatch(r"\.(?:\[([\w,-]+)\])?", words[3])
    assert m, f"installs something else than this project: {part}"
    extras = (m.group(1) or "").split(",") if m.group(1) else []
    known = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    assert set(extras) <= set(known), f"unknown extras {set(extras) - set(known)} in {part}"


# ----------------------------------------------------------------------------- the blocks
def test_every_block_is_run_or_shown():
    unknown = [f"{rel(b.page)}:{b.line} ```{b.lang}" for b in ALL_BLOCKS
               if b.lang not in RUN | SHOWN]
    assert not unknown, f"fence languages must be one of {sorted(RUN | SHOWN)}: {unknown}"
    bad = [f"{rel(b.page)}:{b.line}" for b in ALL_BLOCKS if b.marker not in (None, "slow", "ci")]
    assert not bad, f"unknown docs-test marker at {bad}"
    assert any(b.lang == "python" for b in ALL_BLOCKS)


@pytest.mark.parametrize("block", [b for b in ALL_BLOCKS if b.lang in ("console", "bash")],
                         ids=lambda b: f"{rel(b.page)}:{b.line}")
def test_command_lines_parse(block):
    for command in commands(block.code):
        check_cli_line(command)
        for part in re.split(r"\s*&&\s*", command):
            if part.startswith("pip install"):
                check_pip(part)


def run_page(page: Path, tmp: Path, slow: bool) -> None:
    """Run the page's python and bash blocks (those of this speed) in order in ``tmp``."""
    todo = [b for b in blocks(page) if b.lang in RUN and b.marker != "ci"
            and (b.marker == "slow") == slow]
    for b in todo:
        where = f"{rel(page)}:{b.line}"
        if b.lang == "python" and b.title:
            (tmp / b.title).write_text(b.code)
        elif b.lang == "python":
            # One interpreter per page keeps the page's names from block to block: the blocks
            # so far are replayed into a file that runs them in order.
            pass
        else:
            for command in commands(b.code):
                parts = [p for p in re.split(r"\s*&&\s*", command)
                         if not p.startswith("pip install")]
                if not parts:
                    continue
                out = subprocess.run(["bash", "-e", "-c", " && ".join(parts)], cwd=tmp,
                                     env=env(), capture_output=True, text=True, timeout=600)
                assert out.returncode == 0, f"{where}: {command}\n{out.stdout}\n{out.stderr}"
    py = [b for b in todo if b.lang == "python" and not b.title]
    if not py:
        return
    program = ["import sys", "sys.path.insert(0, '.')", "__blocks = []"]
    for b in py:
        program.append(f"__blocks.append(({f'{rel(page)}:{b.line}'!r}, {b.code!r}))")
    program.append(textwrap.dedent("""
        for __where, __code in __blocks:
            exec(compile(__code, __where, "exec"))
    """))
    out = subprocess.run([sys.executable, "-c", "\n".join(program)], cwd=tmp, env=env(),
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, f"{rel(page)}:\n{out.stdout[-3000:]}\n{out.stderr[-6000:]}"


def pages_with(slow: bool) -> list[Path]:
    return [p for p in PAGES if any(b.lang in RUN and b.marker != "ci"
                                    and (b.marker == "slow") == slow for b in blocks(p))]


@pytest.mark.parametrize("page", pages_with(slow=False), ids=rel)
def test_page_runs(page, tmp_path):
    run_page(page, tmp_path, slow=False)


@pytest.mark.slow
@pytest.mark.parametrize("page", pages_with(slow=True), ids=rel)
def test_page_runs_slow_blocks(page, tmp_path):
    run_page(page, tmp_path, slow=True)
    if page.name == "README.md":  # the first command's files
        out = tmp_path / "out" / "overtake"
        assert {"overtake_hgv_car.mp4", "overtake_hgv_car.png", "summary.json"} <= {
            p.name for p in out.iterdir()}


def test_readme_commands_are_the_two_at_its_top():
    text = (ROOT / "README.md").read_text()
    first = [b for b in blocks(ROOT / "README.md")][:2]
    assert [b.code.strip() for b in first] == [
        "pip install -e . && momentum-highway overtake --leader hgv --follower car "
        "--out out/overtake",
        'pip install -e ".[dev,dist,sumo,rl]" && python -m pytest',
    ]
    assert text.index("```bash") < text.index("\n## ")
    # The second is what CI runs: the same install (CI adds --quiet), then the same tests.
    ci = [[w for w in shlex.split(c) if w != "--quiet"]
          for c in commands((ROOT / ".ci" / "run").read_text())]
    for part in re.split(r"\s*&&\s*", commands(first[1].code)[0]):
        assert shlex.split(part) in ci, (part, ci)
    assert len(text.splitlines()) <= 150


# ----------------------------------------------------------------------------- the links
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def slug(heading: str) -> str:
    """Python-Markdown's toc slug (what mkdocs uses for a heading's anchor)."""
    text = re.sub(r"<[^>]+>", "", heading)
    text = re.sub(r"[`*_]", "", text)
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def anchors(page: Path) -> set[str]:
    text = FENCE.sub("", page.read_text())
    # Headings, and the objects mkdocstrings documents (``::: module``, anchored by name).
    return ({slug(m.group(1)) for m in re.finditer(r"^#{1,6}\s+(.+?)\s*#*$", text, re.M)}
            | set(re.findall(r"^:::\s+(\S+)", text, re.M)))


def links(page: Path) -> list[str]:
    text = FENCE.sub("", page.read_text())
    text = re.sub(r"`[^`\n]*`", "", text)
    return [m.group(1) for m in LINK.finditer(text)]


@pytest.mark.parametrize("page", PAGES, ids=rel)
def test_links_resolve(page):
    broken = []
    for target in links(page):
        if re.match(r"[a-z]+:", target):
            continue  # http(s), mailto: not fetched (the build is offline)
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists() or ROOT not in dest.parents:
            broken.append(target)
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(target)
        elif anchor and dest.suffix != ".md":
            broken.append(target)
    assert not broken, f"{rel(page)}: broken links {broken}"


def test_readme_links_into_the_site():
    targets = {t.partition("#")[0] for t in links(ROOT / "README.md")}
    assert "docs/index.md" in targets and "docs/quickstart.md" in targets


def test_every_page_in_the_nav_within_two_clicks():
    yaml = pytest.importorskip("yaml")
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())

    def walk(items, depth):
        for item in items:
            value = next(iter(item.values())) if isinstance(item, dict) else item
            if isinstance(value, list):
                yield from walk(value, depth + 1)
            else:
                yield value, depth

    nav = dict(walk(config["nav"], 1))
    pages = {str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md")}
    assert pages == set(nav), (pages ^ set(nav))
    assert max(nav.values()) <= 2  # a tab (section) and its page
    # From the home page, each newcomer task is one link away.
    home = " ".join(links(DOCS / "index.md"))
    for target in ("guide/studies.md#reproduce-the-paper",
                   "guide/highway-env.md#the-gate-on-intersection-v0-recorded-headlessly",
                   "guide/safety.md#ttc-and-drac-on-your-own-trajectory-table",
                   "guide/engines.md#adding-an-engine-step-by-step"):
        assert target in home, target


# ----------------------------------------------------------------------------- CLI page
def test_cli_reference_is_the_parser_help():
    sys.path.insert(0, str(SCRIPTS))
    try:
        import gen_cli_reference as gen
    finally:
        sys.path.remove(str(SCRIPTS))
    assert gen.PAGE.read_text() == gen.render(), (
        "docs/reference/cli.md is out of date: run python scripts/gen_cli_reference.py")
    # ... and each section is what the installed command prints.
    page = gen.PAGE.read_text()
    cmds = [None, *gen.commands()]

    def help_of(cmd):
        argv = ["momentum-highway", *([cmd] if cmd else []), "--help"]
        out = subprocess.run(argv, env=dict(env(), COLUMNS=gen.COLUMNS), capture_output=True,
                             text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        return out.stdout

    with ThreadPoolExecutor(4) as pool:
        helps = list(pool.map(help_of, cmds))
    for cmd, text in zip(cmds, helps, strict=True):
        section = f"## {cmd or 'momentum-highway'}\n\n```text\n{text.rstrip()}\n```\n"
        assert section in page, f"the CLI page's section of {cmd!r} differs from --help"


# ----------------------------------------------------------------------------- gallery
@pytest.mark.slow
def test_gallery_script_renders_one_scene(tmp_path):
    out = subprocess.run([sys.executable, str(SCRIPTS / "render_gallery.py"), "--only",
                          "highway-fast-v0", "--out", str(tmp_path), "--no-page"], env=env(),
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    from momentum_highway.video import read_video

    frames = read_video(tmp_path / "highway-fast-v0.gif")
    assert frames.ndim == 4 and frames.shape[0] > 10 and frames.shape[2] <= 480
    assert not (frames == frames[0]).all()  # it moves


def test_gallery_page_lists_every_gif():
    gifs = {p.name for p in (DOCS / "gallery").glob("*.gif")}
    page = (DOCS / "gallery.md").read_text()
    assert gifs and all(f"gallery/{g}" in page for g in gifs)
    assert all((DOCS / "gallery" / g).stat().st_size < 400_000 for g in gifs)
