"""momentum-highway: momentum-based access and speed control on highway-env.

Importing the package registers the gymnasium ids ``momentum-overtake-v0``,
``momentum-access-v0`` and ``momentum-combined-v0``.
"""

from momentum_highway._validation import UnknownConfigKeyWarning
from momentum_highway.envs import register_envs

__version__ = "0.1.0"

register_envs()

__all__ = ["UnknownConfigKeyWarning", "__version__", "register_envs"]
