"""``VehicleTable``: the per-vehicle columns of ``info["momentum"]``, in a form vector envs keep.

gymnasium's vector envs stack each info entry over the sub-envs (``VectorEnv._add_info``): a
number becomes one array, an ndarray one array of the same shape per sub-env (so a column of
12 vehicles next to one of 10 cannot be stacked), a dict is stacked key by key, and any other
object is kept as it is in an object array. A table is such an object: a vector env holds one
table per sub-env, ``info["momentum"]["vehicles"][k]["mass"]``, whatever their vehicle counts.

gymnasium's ``check_env`` compares infos with ``data_equivalence``, which compares ndarrays
with ``np.allclose`` (NaN != NaN) and other objects with ``==``; a table's ``==`` counts NaN
equal to NaN (no ``v*`` yet, no TTC yet), so the same seed and actions give equal tables.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["VehicleTable"]


class VehicleTable:
    """Read-only columns of equal length: column name -> 1-D numpy array, one row per vehicle.

    Used like a pandas DataFrame: ``table["mass"]`` is a column, ``len(table)`` the number of
    rows (vehicles), iterating or ``keys()`` gives the column names, ``row(k)`` one vehicle as
    a dict, ``to_frame()`` a DataFrame (needs pandas). ``dict(table)`` gives the columns.
    The arrays are read-only (copy one to change it); ``==`` is exact, with NaN equal to NaN.
    Deliberately neither a dict nor an ndarray, so gymnasium's vector envs keep it whole.

    The tables of ``info["momentum"]`` are built every step, and most steps of a training
    nobody reads them: their arrays are made from the step's values on first use of any
    column (``table["mass"]``, ``==``, ``row``, ``to_frame``, pickling), which gives the same
    arrays as making them at once.

    Parameters
    ----------
    columns : Mapping[str, array_like]
        Column name -> values, one per row (copied).

    Raises
    ------
    ValueError
        If a column is not 1-D, or the columns differ in length.
    """

    def __init__(self, columns: Mapping[str, ArrayLike]) -> None:
        frozen: dict[str, np.ndarray] = {}
        for name, values in columns.items():
            column = np.array(values)  # a copy: the table never shares memory with its input
            if column.ndim != 1:
                raise ValueError(f"column {name!r} must be 1-D (got shape {column.shape})")
            column.setflags(write=False)
            frozen[str(name)] = column
        lengths = {c.size for c in frozen.values()}
        if len(lengths) > 1:
            raise ValueError("columns must have one length (got "
                             + ", ".join(f"{k}: {c.size}" for k, c in frozen.items()) + ")")
        self._data: dict[str, Any] = frozen
        self._rows = lengths.pop() if lengths else 0
        self._make: Callable[[], dict[str, np.ndarray]] | None = None

    @classmethod
    def _lazy(cls, names: tuple[str, ...], rows: int,
              make: Callable[[], dict[str, np.ndarray]]) -> VehicleTable:
        """A table of ``rows`` rows whose columns ``names`` are made on first use: ``make()``
        returns them (name -> a new 1-D array of ``rows`` values referenced nowhere else, in
        the order of ``names``), from values that do not change, captured when the table was
        built (the layer's snapshot, built every step). Frozen in place, not copied."""
        table = cls.__new__(cls)
        table._data = dict.fromkeys(names)
        table._rows = int(rows)
        table._make = make
        return table

    @property
    def _columns(self) -> dict[str, np.ndarray]:
        """The columns, made now if they are deferred (once)."""
        if self._make is not None:
            data = self._make()
            for column in data.values():
                column.setflags(write=False)
            self._data, self._make = data, None
        return self._data

    # --- mapping of columns -------------------------------------------------------------------
    @property
    def columns(self) -> tuple[str, ...]:
        """The column names, in order."""
        return tuple(self._data)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self._columns[name]
        except KeyError:
            raise KeyError(f"no column {name!r}; columns: {', '.join(self._data)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._data

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def keys(self):
        """The column names (a dict view)."""
        return self._data.keys()

    def values(self):
        """The columns' arrays (a dict view)."""
        return self._columns.values()

    def items(self):
        """(name, array) of every column (a dict view)."""
        return self._columns.items()

    def get(self, name: str, default: Any = None) -> Any:
        """One column, or a default.

        Parameters
        ----------
        name : str
            The column's name.
        default : object
            What to return without such a column.

        Returns
        -------
        numpy.ndarray or object
            The column's (read-only) array, or ``default``.
        """
        return self._columns.get(name, default)

    # --- rows ---------------------------------------------------------------------------------
    def __len__(self) -> int:
        return self._rows

    def row(self, index: int) -> dict[str, Any]:
        """One vehicle.

        Parameters
        ----------
        index : int
            The row (negative counts from the end).

        Returns
        -------
        dict
            Column name -> its value (a Python scalar).

        Raises
        ------
        IndexError
            If there is no such row.
        """
        return {name: column[index].item() for name, column in self._columns.items()}

    def to_frame(self):
        """The table as a pandas DataFrame (a copy).

        Returns
        -------
        pandas.DataFrame
            One column per column, one row per row.

        Raises
        ------
        ImportError
            Without pandas.
        """
        import pandas as pd  # optional dependency, only for this conversion

        return pd.DataFrame({name: column.copy() for name, column in self._columns.items()})

    # --- comparison, copies, display ----------------------------------------------------------
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, VehicleTable):
            return NotImplemented
        if self.columns != other.columns:
            return False
        for a, b in zip(self._columns.values(), other._columns.values(), strict=True):
            if a.dtype != b.dtype or a.shape != b.shape:
                return False
            nan_aware = a.dtype.kind in "fc"
            if not np.array_equal(a, b, equal_nan=nan_aware):
                return False
        return True

    __hash__ = None  # equal tables need not be the same object; not a dict key

    def __reduce__(self):
        # Rebuilt through the constructor: unpickled (async vector env) columns are read-only too.
        return (VehicleTable, ({k: np.array(v) for k, v in self._columns.items()},))

    def __repr__(self) -> str:
        return f"VehicleTable({self._rows} rows: {', '.join(self._data)})"
