"""Unit conversions for the edges (presets, plots, CLI). Everything inside is SI."""

KMH = 1.0 / 3.6
"""One km/h in m/s: ``speed_ms = speed_kmh * KMH``."""

MPH = 0.44704
"""One mile per hour in m/s."""


def kmh(speed_kmh: float) -> float:
    return speed_kmh * KMH


def to_kmh(speed_ms):
    return speed_ms / KMH
