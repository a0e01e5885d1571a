"""nox sessions: ``nox -s oldest`` runs the test suite against the oldest highway-env and
gymnasium that pyproject.toml declares (not part of .ci/run; run it before widening a range).

The pins are read from pyproject.toml's dependencies (``highway-env>=X,<Y``), so the session
follows the declared range; ``nox -s oldest -- tests/test_wrappers.py`` runs a part of it.
"""

from __future__ import annotations

import re
from pathlib import Path

import nox

ROOT = Path(__file__).parent
#: The dependencies whose oldest declared version the session installs.
PINNED = ("highway-env", "gymnasium")


def oldest_declared() -> list[str]:
    """``["highway-env==1.12.1", "gymnasium==1.0.0"]`` from pyproject.toml's lower bounds."""
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    pins = []
    for name in PINNED:
        match = re.search(rf'"{re.escape(name)}\s*>=\s*([0-9][0-9.]*)', text)
        if match is None:
            raise RuntimeError(f"pyproject.toml declares no lower bound for {name}")
        pins.append(f"{name}=={match.group(1)}")
    return pins


@nox.session(name="oldest")
def oldest(session: nox.Session) -> None:
    """The test suite with the oldest declared highway-env and gymnasium."""
    session.install("-e", ".[dev]")
    session.install(*oldest_declared())  # after the package: these pins win
    session.run("python", "-c", "import highway_env, gymnasium; "
                "print('highway-env', highway_env.__version__ if hasattr(highway_env, "
                "'__version__') else '?', 'gymnasium', gymnasium.__version__)")
    session.run("python", "-m", "pytest", *(session.posargs or ["tests"]))
