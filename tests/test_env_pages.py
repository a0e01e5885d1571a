"""docs/envs/: one page per environment, generated from the code by scripts/gen_env_pages.py."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import gymnasium as gym
import pytest

import momentum_highway  # noqa: F401  (registers the envs)
from momentum_highway.envs import ENTRY_POINTS

ROOT = Path(__file__).resolve().parents[1]
ENVS = ROOT / "docs" / "envs"
sys.path.insert(0, str(ROOT / "scripts"))


def test_pages_are_what_the_generator_writes():
    import gen_env_pages

    assert gen_env_pages.main(["--check"]) == 0, (
        "docs/envs/ is out of date: run python scripts/gen_env_pages.py")


@pytest.mark.parametrize("env_id", list(ENTRY_POINTS))
def test_page_has_every_default_key_and_the_real_spaces(env_id):
    page = (ENVS / f"{env_id}.md").read_text()
    module, _, cls = ENTRY_POINTS[env_id].partition(":")
    config = getattr(__import__(module, fromlist=[cls]), cls).default_config()
    missing = [k for k in config if f"| `{k}` |" not in page]
    assert not missing, f"{env_id}: keys without a row {missing}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make(env_id)
    try:
        assert f"env.observation_space = {env.observation_space}" in page
        assert f"env.action_space      = {env.action_space}" in page
    finally:
        env.close()
    assert f'gym.make("{env_id}"' in page and f"../gallery/{env_id}.gif" in page


def test_an_undocumented_key_stops_the_generator(monkeypatch):
    import gen_env_pages

    monkeypatch.delitem(gen_env_pages.CONFIG_DOCS, "radius")
    with pytest.raises(SystemExit, match="radius"):
        gen_env_pages.env_page("momentum-overtake-v0")


def test_stock_page_lists_the_gallery_tasks_and_the_momentum_columns():
    page = (ENVS / "stock-tasks.md").read_text()
    for gif in ("highway-fast-v0", "intersection-v0", "merge-v0", "racetrack-v0",
                "roundabout-v0"):
        assert f"../gallery/{gif}.gif" in page
    for column in ("mass", "reference_speed", "dv_self", "risk_other", "ttc", "injury_self"):
        assert f"| `{column}` |" in page
