"""The momentum wrappers in gymnasium vector envs, sync and async, with sub-envs that hold
different numbers of vehicles: ``info["momentum"]`` keeps one ``VehicleTable`` per sub-env."""

from __future__ import annotations

import pickle

import gymnasium as gym
import highway_env  # noqa: F401  (registers the stock ids)
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence

import momentum_highway  # noqa: F401  (registers our ids)
from momentum_highway.envs.wrappers import (
    MassAssignment,
    MomentumAccessGate,
    MomentumSpeedControl,
    VehicleTable,
)

N_ENVS = 4
WRAPPERS = [MassAssignment, MomentumAccessGate, MomentumSpeedControl]


def wrapped_factory(env_id: str):
    """An env factory that wraps inside (the other way to get the wrappers into a vector env)."""
    def make():
        return MomentumSpeedControl(MomentumAccessGate(MassAssignment(gym.make(env_id))),
                                    compliance=0.8)

    return make


def vector_env(env_id: str, mode: str, way: str) -> gym.vector.VectorEnv:
    if way == "wrappers":
        return gym.make_vec(env_id, num_envs=N_ENVS, vectorization_mode=mode, wrappers=WRAPPERS)
    vector = gym.vector.SyncVectorEnv if mode == "sync" else gym.vector.AsyncVectorEnv
    return vector([wrapped_factory(env_id)] * N_ENVS)


def check_momentum_info(envs: gym.vector.VectorEnv, info: dict) -> tuple[int, ...]:
    """The stacked ``info["momentum"]`` of one step is sound; returns each sub-env's count."""
    m = info["momentum"]
    tables, agents = m["vehicles"], m["agents"]
    assert tables.dtype == object and tables.shape == (N_ENVS,) and m["_vehicles"].all()
    assert m["time"].shape == m["ego_index"].shape == (N_ENVS,)
    for k in range(N_ENVS):
        table = tables[k]
        assert isinstance(table, VehicleTable) and isinstance(agents[k], VehicleTable)
        assert all(len(column) == len(table) for column in table.values())
        assert table["ego"].sum() == len(agents[k]) == 1
        assert m["ego_index"][k] == agents[k]["row"][0] and table["ego"][m["ego_index"][k]]
        if isinstance(envs, gym.vector.SyncVectorEnv):
            assert len(table) == len(envs.envs[k].unwrapped.road.vehicles)
    return tuple(len(t) for t in tables)


def run(env_id: str, mode: str, way: str, steps: int) -> None:
    envs = vector_env(env_id, mode, way)
    try:
        _, info = envs.reset(seed=0)
        counts = {check_momentum_info(envs, info)}
        envs.action_space.seed(0)
        times = [info["momentum"]["time"].copy()]
        for _ in range(steps):
            *_, info = envs.step(envs.action_space.sample())
            counts.add(check_momentum_info(envs, info))
            times.append(info["momentum"]["time"].copy())
    finally:
        envs.close()
    # The sub-envs disagreed on their vehicle counts (the case that crashed on stacking) ...
    assert any(len(set(c)) > 1 for c in counts), counts
    if steps >= 50:
        # ... and went through episode ends (autoreset), where a sub-env's clock restarts.
        assert (np.diff(np.array(times), axis=0) < 0).any()


@pytest.mark.parametrize("mode, way", [("sync", "wrappers"), ("sync", "factory"),
                                       ("async", "wrappers"), ("async", "factory")])
def test_short_vector_run(mode, way):
    run("highway-fast-v0", mode, way, steps=5)


@pytest.mark.slow
@pytest.mark.parametrize("way", ["wrappers", "factory"])
@pytest.mark.parametrize("mode", ["sync", "async"])
@pytest.mark.parametrize("env_id", ["highway-fast-v0", "merge-v0", "roundabout-v0",
                                    "intersection-v0"])
def test_200_steps_of_4_sub_envs(env_id, mode, way):
    run(env_id, mode, way, steps=200)


def test_one_sub_env_of_a_vector_env_as_a_frame():
    pytest.importorskip("pandas")
    envs = gym.make_vec("highway-fast-v0", num_envs=2, vectorization_mode="sync",
                        wrappers=WRAPPERS)
    _, info = envs.reset(seed=0)
    frame = info["momentum"]["vehicles"][1].to_frame()
    sub = envs.envs[1].unwrapped
    assert len(frame) == len(sub.road.vehicles)
    assert frame["mass"].tolist() == [v.mass for v in sub.road.vehicles]
    assert list(frame.columns) == list(info["momentum"]["vehicles"][1].columns)
    envs.close()


@pytest.mark.parametrize("env_id", ["momentum-overtake-v0", "momentum-access-v0",
                                    "momentum-combined-v0"])
def test_our_envs_vectorise(env_id):
    # Their infos are scalars only (the per-vehicle state stays in the env), so the stacking
    # gives one array per key.
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync", config={"duration": 5})
    _, info = envs.reset(seed=0)
    for _ in range(2):
        *_, info = envs.step(envs.action_space.sample())
    assert info and all(v.shape == (2,) and v.dtype != object for v in info.values())
    envs.close()


def test_vehicle_table_is_read_only_nan_aware_and_pickles():
    table = VehicleTable({"id": [3, 4], "kind": ["car", "hgv"], "ttc": [np.nan, 2.5]})
    assert len(table) == 2 and table.columns == ("id", "kind", "ttc")
    assert table.row(1) == {"id": 4, "kind": "hgv", "ttc": 2.5}
    with pytest.raises(ValueError, match="read-only"):
        table["ttc"][0] = 1.0
    # check_env compares infos with data_equivalence: NaN equals NaN in a table (not in a
    # bare ndarray, which it compares with np.allclose).
    again = VehicleTable({"id": [3, 4], "kind": ["car", "hgv"], "ttc": [np.nan, 2.5]})
    assert data_equivalence({"v": table}, {"v": again})
    assert not data_equivalence({"v": table["ttc"]}, {"v": again["ttc"]})
    assert table != VehicleTable({"id": [3, 4], "kind": ["car", "hgv"], "ttc": [np.nan, 2.0]})
    # An async vector env pickles infos across processes: the copy is equal and read-only too.
    copy = pickle.loads(pickle.dumps(table))
    assert copy == table and not copy["ttc"].flags.writeable
    with pytest.raises(ValueError, match="one length"):
        VehicleTable({"id": [1, 2], "mass": [1.0]})
