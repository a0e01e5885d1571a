"""Per-vehicle trajectories at the simulation step, as a tidy table any engine can write.

One row per vehicle per step, columns [`TRAJECTORY_KEYS`][momentum_highway.trajectories.TRAJECTORY_KEYS] (SI units):

``t`` (s), ``id`` (int, unique within the run), ``kind`` (str), ``mass`` (kg), ``length`` (m),
``road`` (str, the engine's road/edge name), ``lane`` (int, 0 = leftmost in highway-env),
``target_lane`` (int; equal to ``lane`` unless the vehicle is changing lanes), ``x`` (m,
centre along its lane), ``v`` (m/s), ``a`` (m/s^2, the longitudinal acceleration command;
NaN where the engine has none), ``heading`` (rad, world frame).

The recording interface, for every engine (highway-env, SUMO, the batch engine)
-------------------------------------------------------------------------------
::

    rec = TrajectoryRecorder()
    for each simulation step:
        rec.record(t, ids, kinds, masses, road, lane, x, v, a, heading,
                   length=..., target_lane=...)
    table = rec.table()          # dict of numpy columns
    rec.save("run_00000.npz")   # compressed npz, one array per column
    df = load_trajectories("run_00000.npz")   # a pandas DataFrame if pandas is installed

``record`` takes one row per vehicle present at that step (any sequences or arrays of one
length; scalars broadcast). ``length`` is needed for bumper-to-bumper gaps; ``target_lane``
None means nobody is changing lanes. A batched engine keeps one recorder per run. Nothing is
recorded unless the user asks for it (``--trajectories``): a Monte Carlo run stays light.

[`momentum_highway.safety.measures_from_trajectories`][momentum_highway.safety.measures_from_trajectories] computes the surrogate safety
measures from such a table with the same code the engines stream through.

Why npz and not parquet or csv: numpy is the only hard dependency; pandas is optional (a dev
dependency) and reads the columns as they are (``pandas.DataFrame(dict(np.load(path)))``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from momentum_highway._validation import as_float_array

__all__ = ["FRAME_BYTES", "ROW_BYTES", "TRAJECTORY_KEYS", "TrajectoryRecorder",
           "load_trajectories", "recording_bytes"]

FRAME_BYTES = 3300
"""Peak bytes of a recording, per recorded step and per row (while recording, then ``table()``'s
concatenation): 3.2 kB per step of 2 vehicles, 0.45 kB per row with 20 (measured with
tracemalloc, 2000 steps), rounded up."""
ROW_BYTES = 320
"""Peak bytes of a recording per row (see [`FRAME_BYTES`][momentum_highway.trajectories.FRAME_BYTES])."""

TRAJECTORY_KEYS: tuple[str, ...] = (
    "t", "id", "kind", "mass", "length", "road", "lane", "target_lane", "x", "v", "a", "heading",
)
"""Columns of a trajectory table, one row per vehicle and step: time (s), id, kind, mass (kg),
length (m), road, lane, target lane, position x (m), speed v (m/s), acceleration a (m/s^2),
heading (rad).
"""

_DTYPES = {"t": float, "id": np.int64, "kind": str, "mass": float, "length": float,
           "road": str, "lane": np.int64, "target_lane": np.int64, "x": float, "v": float,
           "a": float, "heading": float}


def recording_bytes(steps: float, vehicles: float) -> float:
    """Estimated peak bytes of recording ``steps`` steps of ``vehicles`` vehicles each.

    ``steps * (FRAME_BYTES + ROW_BYTES * vehicles)``
    ([`FRAME_BYTES`][momentum_highway.trajectories.FRAME_BYTES],
    [`ROW_BYTES`][momentum_highway.trajectories.ROW_BYTES]).

    Parameters
    ----------
    steps : float
        Recorded simulation steps.
    vehicles : float
        Vehicles (rows) per step.

    Returns
    -------
    float
        The estimate, bytes.
    """
    return steps * (FRAME_BYTES + ROW_BYTES * vehicles)


class TrajectoryRecorder:
    """Collects [`TRAJECTORY_KEYS`][momentum_highway.trajectories.TRAJECTORY_KEYS] rows step by step (see the module docstring)."""

    def __init__(self) -> None:
        self._chunks: dict[str, list[np.ndarray]] = {k: [] for k in TRAJECTORY_KEYS}
        self.rows = 0

    def record(self, t: float, ids: ArrayLike, kinds: ArrayLike, masses: ArrayLike,
               road: ArrayLike, lane: ArrayLike, x: ArrayLike, v: ArrayLike, a: ArrayLike,
               heading: ArrayLike, *, length: ArrayLike = np.nan,
               target_lane: ArrayLike | None = None) -> None:
        """Add one step: one entry per vehicle (scalars broadcast).

        Parameters
        ----------
        t : float
            The simulation time of the step, s (finite).
        ids : array_like of int
            The vehicles' ids (unique within the run); their number sets the rows of the step.
        kinds : str or array_like of str
            The vehicles' kinds.
        masses : float or array_like
            Their masses, kg (finite).
        road : str or array_like of str
            The engine's road or edge name of each.
        lane : int or array_like of int
            Their lane indices (0 = leftmost in highway-env).
        x : float or array_like
            Their positions along the lane (centre), m (finite).
        v : float or array_like
            Their speeds, m/s (finite).
        a : float or array_like
            Their longitudinal acceleration commands, m/s^2 (NaN where the engine has none).
        heading : float or array_like
            Their headings in the world frame, rad.
        length : float or array_like
            Their lengths, m (needed for bumper-to-bumper gaps; NaN if not given).
        target_lane : int or array_like of int or None
            The lane each is changing to; None: equal to ``lane`` (nobody is changing lanes).

        Returns
        -------
        None

        Raises
        ------
        ValueError
            If ``ids`` are not integers, ``t`` is not a finite number, a column has neither
            one entry nor one per vehicle, or ``masses``, ``x`` or ``v`` are not finite.
        """
        try:
            ids = np.asarray(ids, dtype=np.int64).ravel()
        except (TypeError, ValueError):
            raise ValueError(f"ids must be integers, one per vehicle (got {ids!r})") from None
        n = ids.size
        t = float(as_float_array("t", t))
        if not np.isfinite(t):
            raise ValueError(f"t must be finite (got {t!r})")
        cols: dict[str, Any] = {"t": t, "id": ids, "kind": kinds, "mass": masses,
                                "length": length, "road": road, "lane": lane,
                                "target_lane": lane if target_lane is None else target_lane,
                                "x": x, "v": v, "a": a, "heading": heading}
        out = {}
        for k, val in cols.items():
            arr = np.asarray(val, dtype=_DTYPES[k]).ravel()
            if arr.size == 1 and n != 1:
                arr = np.repeat(arr, n)
            if arr.size != n:
                raise ValueError(f"{k} must have one entry per vehicle ({n}), got {arr.size}")
            out[k] = arr
        for k in ("mass", "x", "v"):
            if not np.all(np.isfinite(out[k])):
                raise ValueError(f"{k} must be finite")
        for k, arr in out.items():
            self._chunks[k].append(arr)
        self.rows += n

    def table(self) -> dict[str, np.ndarray]:
        """The columns recorded so far (copies)."""
        return {k: (np.concatenate(c) if c else np.zeros(0, _DTYPES[k]))
                for k, c in self._chunks.items()}

    def save(self, path: str | Path) -> Path:
        """Write the table as a compressed ``.npz`` of columns (atomically); returns the path.

        Missing parent folders are created. Read it back with
        [`load_trajectories`][momentum_highway.trajectories.load_trajectories].

        Parameters
        ----------
        path : str or pathlib.Path
            The file to write.

        Returns
        -------
        pathlib.Path
            ``path``.
        """
        from momentum_highway.resultio import write_npz_atomic

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_npz_atomic(self.table(), path)
        return path


def load_trajectories(path: str | Path, as_frame: bool | None = None):
    """The table written by [`TrajectoryRecorder.save`][momentum_highway.trajectories.TrajectoryRecorder.save].

    A pandas DataFrame when pandas is installed (``as_frame=None``) or asked for
    (``as_frame=True``), else a dict of numpy columns.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.npz`` file.
    as_frame : bool or None
        True: a DataFrame (pandas required); False: the dict of columns; None: a DataFrame if
        pandas is installed, else the dict.

    Returns
    -------
    pandas.DataFrame or dict of str to numpy.ndarray
        One row per vehicle and step, columns
        [`TRAJECTORY_KEYS`][momentum_highway.trajectories.TRAJECTORY_KEYS].

    Raises
    ------
    ImportError
        If ``as_frame`` is True and pandas is not installed.
    """
    with np.load(Path(path), allow_pickle=False) as data:
        cols = {k: data[k] for k in data.files}
    if as_frame is False:
        return cols
    try:
        import pandas as pd
    except ImportError:
        if as_frame:
            raise
        return cols
    return pd.DataFrame(cols)
