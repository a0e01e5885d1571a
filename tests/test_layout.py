"""Package layout: import side effects, the shared class names and the public re-exports."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

SDL_PREFIX = "momentum-highway-sdl-"


def _run(code: str, tmp: Path, **env_overrides: str) -> subprocess.CompletedProcess:
    # A fresh interpreter with its own temp dir, so nothing earlier in this process (or a
    # parallel test) has already made the runtime dir or set the variables.
    env = {k: v for k, v in os.environ.items()
           if k not in ("XDG_RUNTIME_DIR", "SDL_VIDEODRIVER", "DISPLAY")}
    env.update(TMPDIR=str(tmp), TEMP=str(tmp), TMP=str(tmp), **env_overrides)
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          timeout=300, check=True)


def _sdl_dirs(tmp: Path) -> list[Path]:
    return sorted(tmp.glob(f"{SDL_PREFIX}*"))


def test_import_creates_no_sdl_runtime_dir(tmp_path):
    # The env modules too: a bare ``import momentum_highway`` does not load the rendering code.
    proc = _run("import tempfile, momentum_highway, momentum_highway.envs.overtake\n"
                "import momentum_highway.envs.rendering\n"
                "print(tempfile.gettempdir())", tmp_path)
    assert Path(proc.stdout.strip()) == tmp_path  # the child really used this temp dir
    assert _sdl_dirs(tmp_path) == []


def test_first_viewer_makes_one_runtime_dir_and_picks_offscreen(tmp_path):
    code = """
import json, os
import gymnasium as gym
import momentum_highway
frames = []
for _ in range(2):
    env = gym.make("momentum-overtake-v0", config={"duration": 2}, render_mode="rgb_array")
    env.reset(seed=0)
    frames.append(env.render().shape)
    env.close()
print(json.dumps({"driver": os.environ.get("SDL_VIDEODRIVER"),
                  "xdg": os.environ.get("XDG_RUNTIME_DIR"), "shapes": frames}))
"""
    out = json.loads(_run(code, tmp_path).stdout.strip().splitlines()[-1])
    dirs = _sdl_dirs(tmp_path)
    assert len(dirs) == 1  # made once, reused by the second viewer
    assert out["xdg"] == str(dirs[0])
    assert out["driver"] == "offscreen"
    assert all(len(s) == 3 for s in out["shapes"])


def test_one_class_names_function():
    from momentum_highway.physics import MomentumClasses, class_names
    from momentum_highway.plots import studies

    assert studies.class_names is class_names  # the figures' legends use the same names
    assert class_names(3) == ["I", "II", "III"]
    assert class_names(11)[-2:] == ["X", "11"]
    assert MomentumClasses([1.0, 2.0]).names == ["I", "II", "III"]


def test_public_reexports():
    import importlib
    import pkgutil

    from momentum_highway import plots, report

    for pkg in (plots, report):
        modules = [importlib.import_module(f"{pkg.__name__}.{m.name}")
                   for m in pkgutil.iter_modules(pkg.__path__)]
        for name in pkg.__all__:
            assert any(getattr(m, name, None) is getattr(pkg, name) for m in modules), name
