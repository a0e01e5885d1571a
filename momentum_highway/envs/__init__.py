"""highway-env engine: mass-carrying vehicles, road builders and the registered envs."""

from gymnasium.envs.registration import register, registry

#: gymnasium id -> entry point of the envs this package registers on import.
ENTRY_POINTS = {
    "momentum-overtake-v0": "momentum_highway.envs.overtake:OvertakeEnv",
    "momentum-access-v0": "momentum_highway.envs.gate:AccessEnv",
    "momentum-combined-v0": "momentum_highway.envs.gate:CombinedEnv",
}


def register_envs() -> None:
    for env_id, entry_point in ENTRY_POINTS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point)
