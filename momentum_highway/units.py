"""Unit conversions for the edges (presets, plots, CLI). Everything inside is SI."""

KMH = 1.0 / 3.6
"""One km/h in m/s: ``speed_ms = speed_kmh * KMH``."""

MPH = 0.44704
"""One mile per hour in m/s."""


def kmh(speed_kmh: float) -> float:
    """Speed in m/s of ``speed_kmh`` km/h.

    Parameters
    ----------
    speed_kmh : float or numpy.ndarray
        A speed, km/h.

    Returns
    -------
    float or numpy.ndarray
        The speed, m/s.

    Examples
    --------
    >>> kmh(36.0)
    10.0
    """
    return speed_kmh * KMH


def to_kmh(speed_ms):
    """Speed in km/h of ``speed_ms`` m/s (a float or a numpy array).

    Parameters
    ----------
    speed_ms : float or numpy.ndarray
        A speed, m/s.

    Returns
    -------
    float or numpy.ndarray
        The speed, km/h.

    Examples
    --------
    >>> round(to_kmh(10.0), 9)
    36.0
    """
    return speed_ms / KMH
