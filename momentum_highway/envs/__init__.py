"""highway-env engine: mass-carrying vehicles, road builders and the registered envs."""

from gymnasium.envs.registration import register, registry

ENTRY_POINTS = {
    "momentum-overtake-v0": "momentum_highway.envs.overtake:OvertakeEnv",
    "momentum-access-v0": "momentum_highway.envs.gate:AccessEnv",
    "momentum-combined-v0": "momentum_highway.envs.gate:CombinedEnv",
}
"""gymnasium id -> entry point of the envs this package registers on import."""


def register_envs() -> None:
    """Register the gymnasium ids of [`ENTRY_POINTS`][momentum_highway.envs.ENTRY_POINTS] that are
    not registered yet (importing ``momentum_highway`` calls it).
    """
    for env_id, entry_point in ENTRY_POINTS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point)
