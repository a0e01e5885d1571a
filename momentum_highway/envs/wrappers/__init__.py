"""Composable gymnasium wrappers that add momentum-based control to any highway-env task.

    env = gym.make("highway-v0", render_mode="rgb_array")
    env = MomentumSpeedControl(MomentumAccessGate(MassAssignment(env)), compliance=0.8)

* [`MassAssignment`][momentum_highway.envs.wrappers.mass.MassAssignment] gives every vehicle (now and spawned later) a kind from a fleet;
* [`MomentumSpeedControl`][momentum_highway.envs.wrappers.speed.MomentumSpeedControl] writes ``v*`` into the target speeds of compliant vehicles;
* [`MomentumAccessGate`][momentum_highway.envs.wrappers.access.MomentumAccessGate] admits or refuses vehicles where the task creates them.

They share one layer per env (``layer.py``), so they compose in any order; each adds
``info["momentum"]`` (documented in ``layer.py``) and takes an optional ``risk_weight`` reward
term. They run on simulated time, hooked into every simulation frame (``hooks.py``), and
their ``rgb_array`` frames are real pictures under any SDL driver.
"""

from momentum_highway.envs.wrappers.access import MomentumAccessGate
from momentum_highway.envs.wrappers.layer import MomentumLayer, momentum_layer
from momentum_highway.envs.wrappers.mass import MassAssignment
from momentum_highway.envs.wrappers.speed import MomentumSpeedControl
from momentum_highway.envs.wrappers.table import VehicleTable

__all__ = [
    "VehicleTable",
    "MassAssignment",
    "MomentumAccessGate",
    "MomentumLayer",
    "MomentumSpeedControl",
    "momentum_layer",
]
