"""Engine-agnostic controllers: the ergodic access gate (Level 1) and speed control (Level 2)."""

from momentum_highway.controllers.access import (
    ErgodicAccessController,
    FIRFilter,
    LagController,
    LogisticAdmission,
    LTIController,
    MovingAverageFilter,
)
from momentum_highway.controllers.speed import MomentumSpeedController, ahead_set

__all__ = [
    "ErgodicAccessController",
    "FIRFilter",
    "LTIController",
    "LagController",
    "LogisticAdmission",
    "MomentumSpeedController",
    "MovingAverageFilter",
    "ahead_set",
]
