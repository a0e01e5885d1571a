"""The batch engine reproduces its regression set (``tests/data/make_batch_regression.py``).

The set was stored from the numpy batch engine before its frame was compiled (issue 23): every
series of a few 200 s runs of every combined (A-F) and access (A-C) scenario, the robust
options on combined D, every speed actuation on combined B, trajectories of two runs. The
compiled frame evaluates the same expressions in the same order (no fastmath, no fused
multiply-adds), and it reproduces every one of the set's 3017 arrays bit for bit: the test
asks for exact equality (NaN where NaN). A future change of the order of arithmetic may loosen
a series in :data:`TOLERANCE`, with the reason.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

DATA_DIR = Path(__file__).resolve().parent / "data"
_spec = importlib.util.spec_from_file_location("make_batch_regression",
                                               DATA_DIR / "make_batch_regression.py")
make = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make)

#: series name -> (relative tolerance, reason) where exact equality is not asked (none so far)
TOLERANCE: dict[str, tuple[float, str]] = {}


@pytest.fixture(scope="module")
def stored():
    with np.load(make.DATA, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


@pytest.mark.parametrize("case", list(make.CASES))
def test_batch_engine_reproduces_the_regression_set(case, stored):
    got = make.run_case(case)
    want = {k: v for k, v in stored.items() if k.startswith(f"{case}__")}
    assert sorted(got) == sorted(want)
    for key, expected in want.items():
        actual = got[key]
        assert actual.shape == expected.shape, key
        series = key.split("__", 2)[2]
        if expected.dtype.kind == "f" and series in TOLERANCE:
            np.testing.assert_allclose(actual, expected, rtol=TOLERANCE[series][0],
                                       atol=1e-12, equal_nan=True, err_msg=key)
        else:
            np.testing.assert_array_equal(actual, expected, err_msg=key)
