"""The built site as a reader sees it, and pages that describe the tree.

The slow test builds the site (``mkdocs build --strict``) and opens every page from disk in
headless Chromium at 390 and 1280 px with ``scripts/check_site.py``: no raw Sphinx role, no
stray italics, no blockquote, no literal ``\\|``, no grey console output, nothing cut or
scrolling sideways, nothing loaded from the network, no link to a folder, and a search that
answers from disk (skipped without Chromium).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "scripts"


def check_site():
    sys.path.insert(0, str(SCRIPTS))
    try:
        import check_site as module
    finally:
        sys.path.remove(str(SCRIPTS))
    return module


@pytest.mark.slow
def test_every_page_reads_well_in_a_browser(tmp_path):
    module = check_site()
    if module.find_browser() is None:
        pytest.skip("no Chromium on PATH")
    site = tmp_path / "site"
    out = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                          str(site)], cwd=ROOT, capture_output=True, text=True, timeout=600,
                         env=dict(os.environ, NO_MKDOCS_2_WARNING="1"))
    assert out.returncode == 0, out.stderr[-3000:]
    found = module.check(site)
    assert not found, "\n".join(found[:60]) + f"\n({len(found)} in all)"


def test_package_layout_names_every_module():
    """docs/guide/modelling.md's layout names every module and subpackage of the tree."""
    page = (ROOT / "docs" / "guide" / "modelling.md").read_text()
    layout = page[page.index("## Layout of the package"):]
    layout = layout[layout.index("```text"):]
    layout = layout[: layout.index("```", 7)]
    words = set(re.findall(r"[\w.]+/?", layout))
    pkg = ROOT / "momentum_highway"
    missing = []
    for path in sorted(pkg.rglob("*.py")):
        rel = path.relative_to(pkg)
        if "__pycache__" in rel.parts or (path.name == "__init__.py" and len(rel.parts) > 1):
            continue  # a subpackage's __init__ is named by its folder, below
        if path.name not in words:
            missing.append(str(rel))
    for folder in sorted(p for p in pkg.rglob("*") if (p / "__init__.py").is_file()):
        if f"{folder.name}/" not in words:
            missing.append(f"{folder.relative_to(pkg)}/")
    assert not missing, f"the package layout on docs/guide/modelling.md misses {missing}"
