"""Engine-agnostic controllers: the ergodic access gate (Level 1) and speed control (Level 2)."""

from momentum_highway.controllers.speed import MomentumSpeedController, ahead_set

__all__ = ["MomentumSpeedController", "ahead_set"]
