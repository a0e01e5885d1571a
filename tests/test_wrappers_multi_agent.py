"""The momentum wrappers on multi-agent highway-env tasks: every agent has its kind, its advice
and its row in ``info["momentum"]["agents"]``."""

from __future__ import annotations

import gymnasium as gym
import highway_env  # noqa: F401  (registers the stock ids)
import numpy as np
import pytest
from highway_env.vehicle.graphics import VehicleGraphics

from momentum_highway.envs.wrappers import (
    MassAssignment,
    MomentumAccessGate,
    MomentumSpeedControl,
)
from momentum_highway.vehicles import CAR, HGV, MOTORCYCLE

THREE_AGENTS = {
    "controlled_vehicles": 3,
    "vehicles_count": 15,
    "action": {"type": "MultiAgentAction", "action_config": {"type": "DiscreteMetaAction"}},
    "observation": {"type": "MultiAgentObservation",
                    "observation_config": {"type": "Kinematics"}},
}
IDLE = (1, 1, 1)


def three_agents(**mass_args) -> gym.Env:
    env = MassAssignment(gym.make("highway-fast-v0", config=THREE_AGENTS), **mass_args)
    return MomentumSpeedControl(MomentumAccessGate(env))


def test_each_agent_has_its_kind_mass_and_advice():
    env = three_agents(ego_kind=("motorcycle", "car", HGV))
    _, info = env.reset(seed=0)
    for _ in range(2):
        *_, info = env.step(IDLE)
    egos = env.unwrapped.controlled_vehicles
    assert [(v.kind, v.mass, v.LENGTH) for v in egos] == [
        (k.name, k.mass, k.length) for k in (MOTORCYCLE, CAR, HGV)]
    assert all(v.color == VehicleGraphics.EGO_COLOR for v in egos)
    m = info["momentum"]
    agents, vehicles = m["agents"], m["vehicles"]
    assert len(agents) == 3 and vehicles["ego"].sum() == 3
    assert list(agents["kind"]) == ["motorcycle", "car", "hgv"]
    np.testing.assert_array_equal(agents["mass"], [MOTORCYCLE.mass, CAR.mass, HGV.mass])
    # Each row points at that agent in the vehicle table and repeats its numbers.
    for k, ego in enumerate(egos):
        row = agents["row"][k]
        assert vehicles["ego"][row] and vehicles["id"][row] == agents["id"][k]
        assert agents["speed"][k] == vehicles["speed"][row] == ego.speed
        assert agents["reference_speed"][k] == vehicles["reference_speed"][row]
        assert np.isfinite(agents["reference_speed"][k])  # advice for every agent
        assert agents["ttc"][k] == vehicles["ttc"][row] or np.isnan(agents["ttc"][k])
        assert agents["injury_self"][k] >= 0 and agents["injury_other"][k] >= 0
        assert agents["risk_self"][k] == vehicles["risk_self"][row]
    assert m["ego_index"] == agents["row"][0]
    assert not vehicles["compliant"][vehicles["ego"]].any()  # agents are not traffic
    env.close()


def test_one_kind_for_all_agents_or_drawn_from_the_fleet():
    env = three_agents(ego_kind="hgv")
    env.reset(seed=0)
    assert {v.kind for v in env.unwrapped.controlled_vehicles} == {"hgv"}

    def fleet_kinds(seed):
        env = three_agents(ego_kind="fleet")
        _, info = env.reset(seed=seed)
        return list(info["momentum"]["agents"]["kind"])

    drawn = {tuple(fleet_kinds(s)) for s in range(6)}
    assert len(drawn) > 1  # drawn, not fixed
    assert fleet_kinds(3) == fleet_kinds(3)  # and seeded


def test_a_kind_per_agent_must_match_the_number_of_agents():
    with pytest.raises(ValueError, match=r"ego_kind gives 2 kinds but highway-fast-v0 has 3 "
                                         r"controlled vehicles \(config 'controlled_vehicles'\)"):
        three_agents(ego_kind=("car", "hgv"))
    env = MassAssignment(gym.make("highway-fast-v0"), ego_kind=("car",))
    with pytest.raises(ValueError, match="ego_kind gives 1 kinds but highway-fast-v0 has 2"):
        env.reset(options={"config": {**THREE_AGENTS, "controlled_vehicles": 2}})
    with pytest.raises(ValueError, match=r"ego_kind\[1\] must be"):
        MassAssignment(gym.make("highway-fast-v0", config=THREE_AGENTS),
                       ego_kind=("car", "bus", "hgv"))


def test_ego_cap_caps_every_agent():
    env = MomentumSpeedControl(MassAssignment(gym.make("highway-fast-v0", config=THREE_AGENTS)),
                               ego="cap")
    env.reset(seed=1)
    for _ in range(3):
        *_, info = env.step((3, 3, 3))  # FASTER
    for ego in env.unwrapped.controlled_vehicles:
        assert ego.MAX_SPEED == pytest.approx(min(ego.v_max, ego.reference_speed))


@pytest.mark.parametrize("env_id", ["intersection-multi-agent-v0", "intersection-multi-agent-v1",
                                    "intersection-multi-agent-v2"])
def test_intersection_multi_agent_ids(env_id):
    env = gym.make(env_id)
    n_agents = env.unwrapped.config["controlled_vehicles"]
    env = MomentumSpeedControl(MomentumAccessGate(MassAssignment(env, ego_kind="fleet")),
                               risk_weight=0.5)
    _, info = env.reset(seed=2)
    plain = MomentumSpeedControl(MomentumAccessGate(MassAssignment(gym.make(env_id),
                                                                   ego_kind="fleet")))
    plain.reset(seed=2)
    for _ in range(3):
        before = env.layer.agent_risks()
        _, reward, *_, info = env.step((1,) * n_agents)
        _, plain_reward, *_ = plain.step((1,) * n_agents)
        step_risk = env.layer.agent_risks() - before
        if isinstance(plain_reward, tuple):  # MultiAgentWrapper (v1, v2): one reward per agent
            assert isinstance(reward, tuple) and len(reward) == n_agents
            np.testing.assert_allclose(reward, np.array(plain_reward) - 0.5 * step_risk)
        else:
            assert reward == pytest.approx(plain_reward - 0.5 * step_risk.sum())
    agents = info["momentum"]["agents"]
    egos = env.unwrapped.controlled_vehicles
    assert len(agents) == n_agents == len(egos) == 2
    assert list(agents["kind"]) == [v.kind for v in egos]
    assert all(v.mass > 0 and v.color == VehicleGraphics.EGO_COLOR for v in egos)
    assert np.isfinite(agents["reference_speed"]).all()
    env.close()
