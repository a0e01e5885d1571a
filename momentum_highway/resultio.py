"""Atomic, strict result files: JSON with numpy types, npz without pickles, any bytes.

Every result file of the project goes through here, so a killed run never leaves half a file
and every JSON is valid for any reader (NaN and infinities become null).
"""

from __future__ import annotations

import dataclasses
import enum
import io
import json
import math
import os
import uuid
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np


def to_jsonable(obj: Any, _where: str = "$") -> Any:
    """A copy of ``obj`` made of dict/list/str/int/float/bool/None only.

    Why: results must be plain, valid JSON that any tool reads. numpy scalars and arrays become
    Python numbers and lists, dataclasses become dicts, tuples become lists, paths and enums
    become their string/value, and non-finite floats (NaN, +-inf) become ``null`` (JSON has no
    NaN). Anything else raises TypeError naming where it was found.
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist(), _where)
    if isinstance(obj, np.generic):  # complex, datetime64, ... : make them explicit
        raise TypeError(f"{_where}: numpy {obj.dtype} is not JSON-serialisable")
    if isinstance(obj, enum.Enum):
        return to_jsonable(obj.value, _where)
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {
            f.name: to_jsonable(getattr(obj, f.name), f"{_where}.{f.name}")
            for f in dataclasses.fields(obj)
        }
    if isinstance(obj, Mapping):
        out = {}
        for key, value in obj.items():
            if isinstance(key, (bool, np.bool_)) or not isinstance(key, (str, int, np.integer)):
                raise TypeError(f"{_where}: mapping key {key!r} must be a str or int")
            out[str(key)] = to_jsonable(value, f"{_where}.{key}")
        return out
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v, f"{_where}[{i}]") for i, v in enumerate(obj)]
    raise TypeError(f"{_where}: {type(obj).__name__} is not JSON-serialisable")


def atomic_write(path: Path, write: Callable[[io.BufferedWriter], None], *,
                 durable: bool = True) -> None:
    # Temp file in the same folder (same filesystem, so os.replace is atomic), created with
    # os.open(0o666) so the umask applies as for any normal file (mkstemp would force 0600).
    # ``durable=False`` skips the fsync: the file is still replaced atomically (a killed
    # process leaves the old file or the new one), only a power cut may lose it; batched
    # writers sync once per batch instead of once per file.
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            if durable:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_json_atomic(obj: Any, path: str | os.PathLike[str], *, indent: int | None = 2,
                      durable: bool = True) -> Path:
    """Write ``to_jsonable(obj)`` as strict JSON to ``path`` atomically; return the path.

    Readers never see a half-written file: they see the old one or the new one.
    """
    path = Path(path)
    text = json.dumps(to_jsonable(obj), indent=indent, allow_nan=False) + "\n"
    data = text.encode("utf-8")
    atomic_write(path, lambda fh: fh.write(data), durable=durable)
    return path


def _write_npz(fh, arrays: Mapping[str, np.ndarray], compress: bool) -> None:
    # numpy's own savez_compressed, at deflate level 1: per-run series are small and many,
    # and level 1 is several times faster than the default 6 for nearly the same size.
    mode = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(fh, mode="w", compression=mode, compresslevel=1 if compress else None,
                         allowZip64=True) as zf:
        for key, arr in arrays.items():
            with zf.open(f"{key}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, arr, allow_pickle=False)


def write_npz_atomic(
    arrays: Mapping[str, Any], path: str | os.PathLike[str], *, compress: bool = True,
    durable: bool = True,
) -> Path:
    """Write named arrays to an ``.npz`` atomically; return the path.

    Object arrays are refused so the file loads with ``allow_pickle=False`` (no code runs when
    a result folder is opened).
    """
    path = Path(path)
    clean: dict[str, np.ndarray] = {}
    for key, value in arrays.items():
        arr = np.asarray(value)
        if arr.dtype == object:
            raise TypeError(f"series {key!r} has dtype object; give a numeric or string array")
        clean[str(key)] = arr
    atomic_write(path, lambda fh: _write_npz(fh, clean, compress), durable=durable)
    return path


# --------------------------------------------------------------------------------------------
# Per-run files
# --------------------------------------------------------------------------------------------
