"""highway-env engine: mass-carrying vehicles, road builders and the registered envs."""

from gymnasium.envs.registration import register, registry

ENV_IDS = {
    "momentum-overtake-v0": "momentum_highway.envs.overtake:OvertakeEnv",
    "momentum-access-v0": "momentum_highway.envs.gate:AccessEnv",
    "momentum-combined-v0": "momentum_highway.envs.gate:CombinedEnv",
}


def register_envs() -> None:
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point)
