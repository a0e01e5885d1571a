"""Refuse a run whose arrays would not fit in memory, before allocating them.

Arrays sized by a run's duration, frequency or number of runs (the gate process's per-tick
draws and history, a controller's state, an env's trace, the tasks of a study) are estimated
by the code that allocates them and checked here, so ``duration: 1e12`` fails at once with
the estimate and the parameter, not as a ``MemoryError`` (or the OOM killer) later.
"""

from __future__ import annotations

import os

__all__ = ["GIB", "MEMORY_FRACTION", "available_bytes", "check_memory", "memory_limit",
           "release_free_memory"]

GIB = 2**30
"""Bytes in one GiB (2**30)."""
MEMORY_FRACTION = 0.8
"""Share of the memory available now that one allocation may claim: the rest is headroom for the
interpreter, the simulator and whatever else the run creates besides its big arrays."""


def available_bytes() -> int | None:
    """Memory available now (Linux ``MemAvailable``, else free physical pages); None: unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def memory_limit() -> float | None:
    """Bytes one run may allocate: `MEMORY_FRACTION` of what is available (None: no
    limit known, so nothing is refused)."""
    free = available_bytes()
    return None if free is None else MEMORY_FRACTION * free


def check_memory(nbytes: float, what: str, advice: str) -> None:
    """Refuse an allocation of ``nbytes`` that does not fit in
    [`memory_limit`][momentum_highway.memory.memory_limit].

    Nothing is refused when the memory available is unknown.

    Parameters
    ----------
    nbytes : float
        The estimated peak size of the arrays about to be allocated, bytes.
    what : str
        The parameter and what it sizes, the start of the message ("duration = 1e+12 s: 1 run
        x 1e12 ticks of the gate process").
    advice : str
        What to change, the end of the message ("at most about 5e7 s fits").

    Returns
    -------
    None

    Raises
    ------
    ValueError
        If ``nbytes`` exceeds the limit: one line with ``what``, the estimate and the limit in
        GiB, and ``advice``.
    """
    limit = memory_limit()
    if limit is None or nbytes <= limit:
        return
    raise ValueError(f"{what} would need about {nbytes / GIB:.3g} GiB of memory, more than "
                     f"the {limit / GIB:.3g} GiB available to it ({MEMORY_FRACTION:.0%} of "
                     f"what is free now); {advice}")


def release_free_memory() -> bool:
    """Hand the heap's free pages back to the system (glibc ``malloc_trim``); True if it could.

    Why: a batch's results are thousands of small arrays (a few kB each, below malloc's
    mmap threshold), so once they are written or sent the memory is free but stays in the
    process, fragmented across arenas. The result folder's writer and each worker call this
    between units, so a study's resident memory is its largest unit, not every unit's
    leftovers. Elsewhere (macOS, musl, Windows) it does nothing.
    """
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return False
    trim.argtypes = [ctypes.c_size_t]
    trim(0)
    return True
