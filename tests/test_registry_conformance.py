"""Every task highway-env registers, wrapped in all three momentum wrappers, in any order.

The ids come from gymnasium's registry at collection time, so a task a later highway-env adds
is covered without a change here. For each: gymnasium's ``check_env`` passes wrapped wherever
it passes stock (or the wrappers refuse the task at construction, naming it); a vector env of
two sub-envs with different durations (the check highway-env's own suite applies) stacks
``info["momentum"]``; and the same seed and actions give the same observations, rewards and
infos. By default one task per highway-env module runs; ``-m slow`` runs every id.
"""

from __future__ import annotations

import itertools
import warnings

import gymnasium as gym
import highway_env  # noqa: F401  (registers the stock ids)
import numpy as np
import pytest
from gymnasium.error import DependencyNotInstalled
from gymnasium.utils.env_checker import check_env, data_equivalence

from momentum_highway.envs.wrappers import (
    MassAssignment,
    MomentumAccessGate,
    MomentumSpeedControl,
    VehicleTable,
)

HIGHWAY_IDS = [env_id for env_id, spec in gym.registry.items()
               if isinstance(spec.entry_point, str) and "highway_env" in spec.entry_point]

def _cheapest_first(env_id: str) -> tuple[bool, int]:
    return "fast" not in env_id, HIGHWAY_IDS.index(env_id)


# One id per highway-env module (highway_env.envs.intersection_env, ...): the first registered,
# or its "fast" variant where there is one (highway-fast-v0: the same task, a quarter the cost).
FAMILY_IDS = sorted({gym.registry[i].entry_point.split(":")[0]: i
                     for i in sorted(HIGHWAY_IDS, key=_cheapest_first, reverse=True)}.values(),
                    key=HIGHWAY_IDS.index)
OTHER_IDS = [i for i in HIGHWAY_IDS if i not in FAMILY_IDS]

WRAPPERS = {"mass": MassAssignment, "gate": MomentumAccessGate, "speed": MomentumSpeedControl}
ORDERS = list(itertools.permutations(WRAPPERS))
INNER_FIRST = ("mass", "gate", "speed")


def by_family(slow_ids: list[str]) -> list:
    """The family ids as they are, the others marked slow."""
    return FAMILY_IDS + [pytest.param(i, marks=pytest.mark.slow) for i in slow_ids]


def make_stock(env_id: str, config: dict | None = None) -> gym.Env:
    """``gym.make`` of a stock id; skips an id whose optional dependency is missing (stock
    cannot build it either). A task whose constructor takes no config gets it by configure."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "v0 is out of date" and similar, stock's own
        try:
            try:
                return gym.make(env_id, config=config)
            except TypeError:
                env = gym.make(env_id)
                env.unwrapped.configure(config or {})
                return env
        except DependencyNotInstalled as missing:
            pytest.skip(f"{env_id}: {missing}")


def wrapped(env: gym.Env, order=INNER_FIRST) -> gym.Env | None:
    """``env`` in the three wrappers, innermost first; None if they refuse the task, which
    they may only do with a one-line ValueError naming it."""
    try:
        for name in order:
            env = WRAPPERS[name](env)
    except ValueError as refusal:
        message = str(refusal)
        assert "\n" not in message and env.unwrapped.spec.id in message, message
        return None
    return env


def check_env_failure(env: gym.Env) -> str | None:
    """What gymnasium's ``check_env`` finds wrong with ``env`` (None: it passes)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            check_env(env, skip_render_check=True)
    except AssertionError as failure:
        return str(failure) or type(failure).__name__
    return None


@pytest.mark.parametrize("env_id", by_family(OTHER_IDS))
def test_check_env_passes_wrapped_wherever_it_passes_stock(env_id):
    env = wrapped(make_stock(env_id))
    if env is None:
        return  # refused, with the task named
    failure = check_env_failure(env)
    env.close()
    if failure is not None:
        stock_failure = check_env_failure(make_stock(env_id))
        if stock_failure is not None:
            pytest.skip(f"{env_id}: stock highway-env fails check_env too ({stock_failure})")
    assert failure is None, f"{env_id} wrapped: {failure}"


@pytest.mark.slow
@pytest.mark.parametrize("order", ORDERS[1:], ids="-".join)
@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
def test_check_env_passes_in_every_order(env_id, order):
    env = wrapped(make_stock(env_id), order)
    assert env is None or check_env_failure(env) is None


def _vector(env_id: str, wrap: bool = True) -> gym.vector.SyncVectorEnv:
    def thunk(**config):
        def make():
            env = make_stock(env_id, config)
            if not wrap:
                return env
            env = wrapped(env)
            if env is None:
                pytest.skip(f"{env_id}: refused by the wrappers")
            return env

        return make

    return gym.vector.SyncVectorEnv(
        [thunk(duration=2, simulation_frequency=2), thunk(duration=1, simulation_frequency=2)],
        autoreset_mode="SameStep")


def _run_vector(envs: gym.vector.SyncVectorEnv, check) -> None:
    """highway-env's own vector check: reset, then steps until the 1 s sub-env truncates
    (with a sampled action, so tuple (multi-agent) action spaces work too)."""
    try:
        _, info = envs.reset(seed=0)
        check(envs, info)
        envs.action_space.seed(0)
        for _ in range(2):
            *_, truncated, info = envs.step(envs.action_space.sample())
            check(envs, info)
            if truncated[0]:
                break
    finally:
        envs.close()


def _assert_stacked(envs: gym.vector.SyncVectorEnv, info: dict) -> None:
    m = info["momentum"]
    assert m["vehicles"].dtype == object and m["vehicles"].shape == (envs.num_envs,)
    assert m["_vehicles"].all()
    for k, sub in enumerate(envs.envs):
        table, agents = m["vehicles"][k], m["agents"][k]
        assert isinstance(table, VehicleTable) and isinstance(agents, VehicleTable)
        assert len(table) == len(sub.unwrapped.road.vehicles)
        assert len(agents) == len(sub.unwrapped.controlled_vehicles)
        assert m["ego_index"][k] == agents["row"][0]
    assert m["time"].dtype == np.float64 and m["ego_index"].dtype.kind == "i"
    assert all(m["refused"][name].dtype.kind == "i" for name in ("I", "II", "III"))


@pytest.mark.parametrize("env_id", by_family(OTHER_IDS))
def test_vector_env_stacks_the_momentum_info(env_id):
    try:
        _run_vector(_vector(env_id), _assert_stacked)
    except Exception as failure:
        try:  # a task stock gymnasium cannot vectorise either (tuple rewards) is not ours
            _run_vector(_vector(env_id, wrap=False), lambda envs, info: None)
        except Exception as stock_failure:
            pytest.skip(f"{env_id}: stock highway-env does not vectorise either "
                        f"({type(stock_failure).__name__}: {stock_failure})")
        raise failure


def _episode(env: gym.Env, seed: int, steps: int) -> list:
    """Step infos, observations and rewards of one seeded episode with seeded actions."""
    env.reset(seed=seed)
    env.action_space.seed(seed)  # after reset: highway-env makes a new action space there
    out = []
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        out.append((obs, reward, terminated, info))
        if terminated is True or truncated is True:
            break
    return out


def _multi_agent_ids() -> list[str]:
    from highway_env.envs.common.abstract import MultiAgentWrapper

    ids = []
    for env_id in HIGHWAY_IDS:
        wrappers = gym.registry[env_id].additional_wrappers
        if any(w.entry_point.endswith(MultiAgentWrapper.__name__) for w in wrappers):
            ids.append(env_id)
    return ids


@pytest.mark.parametrize("env_id", _multi_agent_ids()
                         + [pytest.param(i, marks=pytest.mark.slow)
                            for i in HIGHWAY_IDS if i not in _multi_agent_ids()])
def test_same_seed_and_actions_give_the_same_episode(env_id):
    # highway-env's suite skips check_env for MultiAgentWrapper tasks (tuple rewards); this is
    # its determinism check, over two steps, for them (and, under -m slow, for every id).
    env = wrapped(make_stock(env_id))
    if env is None:
        pytest.skip(f"{env_id}: refused by the wrappers")
    first, again = _episode(env, 3, 2), _episode(env, 3, 2)
    assert len(first) == len(again) > 0
    for a, b in zip(first, again, strict=True):
        assert data_equivalence(a, b, exact=True)
    env.close()


@pytest.mark.parametrize("orders", [
    pytest.param([INNER_FIRST, INNER_FIRST[::-1]], id="inner-first-and-reversed"),
    pytest.param(ORDERS, marks=pytest.mark.slow, id="all"),
])
def test_the_wrapper_order_changes_nothing(orders):
    # The layer runs kinds, gate and speed in one fixed order, however they were stacked.
    episodes = [_episode(wrapped(make_stock("intersection-v0"), order), 5, 2) for order in orders]
    for other in episodes[1:]:
        assert all(data_equivalence(a, b, exact=True)
                   for a, b in zip(episodes[0], other, strict=True))
