"""What memory.py promises: free heap pages go back to the system between units."""

import subprocess
import sys

import pytest

_FRAGMENTS = """
import sys
import numpy as np
from momentum_highway.memory import release_free_memory

def rss():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * 4096

# Like a batch's results: many arrays of a few kB (under malloc's mmap threshold), every
# other one kept so the freed space is fragmented, as after a unit is written.
arrays = [np.ones(500) for _ in range(100_000)]
kept = arrays[::50]
del arrays
before = rss()
trimmed = release_free_memory()
print(trimmed, before, rss())
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim")
def test_release_free_memory_returns_freed_small_arrays_to_the_system():
    out = subprocess.run([sys.executable, "-c", _FRAGMENTS], capture_output=True, text=True,
                         check=True).stdout.split()
    trimmed, before, after = out[0] == "True", int(out[1]), int(out[2])
    assert trimmed
    # About 400 MB of small arrays were freed; at least half of it leaves the process.
    assert before - after > 200 * 2**20, (before, after)
