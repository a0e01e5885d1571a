"""momentum-highway: momentum-based access and speed control on highway-env.

Importing the package registers the gymnasium ids ``momentum-overtake-v0``,
``momentum-access-v0`` and ``momentum-combined-v0``, and checks that the installed
highway-env and gymnasium are within the versions the package is tested against
([`TESTED_VERSIONS`][momentum_highway.TESTED_VERSIONS], the ranges of its dependencies in ``pyproject.toml``): outside them,
one [`UntestedVersionWarning`][momentum_highway.UntestedVersionWarning] line says so. The wrappers hook highway-env's private
``_reset`` and ``_spawn_vehicle``, which a new major release may change without notice.
"""

from __future__ import annotations

import re
import warnings
from importlib import metadata

TESTED_VERSIONS: dict[str, tuple[str, str]] = {
    "highway-env": ("1.12.1", "2"),
    "gymnasium": ("1.0.0", "2"),
}
"""distribution -> (oldest tested, first untested): the dependency ranges of pyproject.toml."""


class UntestedVersionWarning(UserWarning):
    """An installed highway-env or gymnasium outside the versions momentum_highway is tested
    against."""


def _release(version: str) -> tuple[int, ...]:
    """``"1.12.2"`` -> ``(1, 12, 2)``; a pre-release or local tag counts as its release."""
    match = re.match(r"\d+(\.\d+)*", version.strip())
    return tuple(int(p) for p in match.group(0).split(".")) if match else ()


def _within(version: str, low: str, high: str) -> bool:
    def padded(v: tuple[int, ...]) -> tuple[int, ...]:
        return v + (0,) * (4 - len(v))

    got = padded(_release(version))
    return padded(_release(low)) <= got < padded(_release(high))


def check_dependency_versions(stacklevel: int = 2) -> list[str]:
    """Warn (one line each) about an installed highway-env or gymnasium outside
    [`TESTED_VERSIONS`][momentum_highway.TESTED_VERSIONS]; return those lines.

    A distribution that is not installed is skipped (importing it fails with Python's own
    message). Importing the package runs this once.

    Parameters
    ----------
    stacklevel : int
        Passed to ``warnings.warn``: the frame the warning is attributed to
        (2: the caller of this function).

    Returns
    -------
    list of str
        The warning lines, one per distribution outside its tested range (empty: all within).

    Warns
    -----
    UntestedVersionWarning
        One per such distribution
        ([`UntestedVersionWarning`][momentum_highway.UntestedVersionWarning]), naming the
        installed version, the tested range and the pip command that installs one within it.
    """
    lines = []
    for dist, (low, high) in TESTED_VERSIONS.items():
        try:
            installed = metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue  # importing it fails below with Python's own message
        if not _within(installed, low, high):
            lines.append(f"momentum_highway {__version__} is tested with {dist} >={low},<{high}"
                         f", but {dist} {installed} is installed; its envs and wrappers may "
                         f"not work (pip install '{dist}>={low},<{high}')")
    for line in lines:
        warnings.warn(line, UntestedVersionWarning, stacklevel=stacklevel)
    return lines


__version__ = "0.1.0"
"""The package version (PEP 440), as in ``pyproject.toml``."""

# stacklevel 3: the importer (frozen importlib for `import momentum_highway`), so the warning
# is one line, without a source line under it.
check_dependency_versions(stacklevel=3)

from momentum_highway._validation import UnknownConfigKeyWarning  # noqa: E402
from momentum_highway.envs import register_envs  # noqa: E402

register_envs()

__all__ = ["TESTED_VERSIONS", "UnknownConfigKeyWarning", "UntestedVersionWarning",
           "__version__", "check_dependency_versions", "register_envs"]
