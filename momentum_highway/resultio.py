"""Atomic, strict result files: JSON with numpy types, npz without pickles, any bytes.

Every result file of the project goes through here, so a killed run never leaves half a file
and every JSON is valid for any reader (NaN and infinities become null). A write that fails
(disk full, a folder made read-only) raises `ResultWriteError` naming the file, never
the temp file. An ``.npz`` comes with its `FileDigest` (size and CRC32 of its bytes),
which the writer of a record stores beside it so that a reader can tell a damaged file from
a good one (`file_damage`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import io
import json
import math
import os
import uuid
import zipfile
import zlib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from momentum_highway.interrupts import deferred_interrupts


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


class ResultWriteError(OSError):
    """A result file could not be written; ``filename`` is the file meant, not its temp file.

    An OSError (``errno`` and ``strerror`` are the original's), so callers that handle OS
    errors keep working; its message is one line: ``cannot write PATH: REASON``.
    """

    def __str__(self) -> str:
        return f"cannot write {self.filename}: {self.strerror}"


def atomic_write(path: Path, write: Callable[[io.BufferedWriter], None], *,
                 durable: bool = True) -> None:
    # Temp file in the same folder (same filesystem, so os.replace is atomic), created with
    # os.open(0o666) so the umask applies as for any normal file (mkstemp would force 0600).
    # ``durable=False`` skips the fsync: the file is still replaced atomically (a killed
    # process leaves the old file or the new one), only a power cut may lose it; batched
    # writers sync once per batch instead of once per file.
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # os.open inside the cleanup's try: Python acts on a signal as the call returns, so
        # a Ctrl-C during it would otherwise leave the new temp file behind.
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            with os.fdopen(fd, "wb") as fh:
                write(fh)
                fh.flush()
                if durable:
                    os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException as exc:
            if not isinstance(exc, FileExistsError):  # that temp name is someone else's
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
            raise
    except OSError as exc:
        if isinstance(exc, ResultWriteError):
            raise
        # Name the file the caller meant; the temp name would only confuse.
        raise ResultWriteError(exc.errno, exc.strerror or str(exc), str(path)) from exc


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


_ZIP_DATE_TIME = (1980, 1, 1, 0, 0, 0)
"""Timestamp of every member of our ``.npz`` files: a fixed one, so the same arrays always give
the same bytes (and the same digest), whenever and wherever they are written."""


def encode_npz(arrays: Mapping[str, Any], *, compress: bool = True) -> bytes:
    """The bytes of an ``.npz`` of ``arrays`` (what `numpy.load` reads), no pickles.

    numpy's format, deflate level 1 (per-run series are small and many, and level 1 is
    several times faster than the default 6 for nearly the same size), fixed member
    timestamps. Object arrays are refused, so the file loads with ``allow_pickle=False`` (no
    code runs when a result folder is opened).
    """
    mode = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    buf = io.BytesIO()
    # Interrupts wait for the archive: one landing while zipfile opens a member turns into
    # zipfile's own ValueError (an open writing handle at close), and the run would be
    # recorded as failed instead of the experiment stopping.
    with deferred_interrupts(), zipfile.ZipFile(buf, mode="w", compression=mode,
                                                allowZip64=True) as zf:
        for key, value in arrays.items():
            arr = np.asarray(value)
            if arr.dtype == object:
                raise TypeError(f"series {key!r} has dtype object; give a numeric or string "
                                "array")
            member = io.BytesIO()
            np.lib.format.write_array(member, arr, allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE_TIME)
            info.compress_type = mode
            info.external_attr = 0o600 << 16  # what ZipFile gives a member written by name
            zf.writestr(info, member.getbuffer(), compresslevel=1 if compress else None)
    return buf.getvalue()


@dataclasses.dataclass(frozen=True)
class EncodedNpz:
    """The bytes of an ``.npz`` (`encode_npz`) and the names of its arrays, ready to write.

    Why: deflating a run's series is most of what storing it costs. A worker encodes the
    series of the runs it computed, so the one process that writes every file only writes
    bytes, and what crosses between the processes is the compressed file, not the arrays.

    Parameters
    ----------
    data : bytes
        The file's content.
    names : tuple of str
        The arrays it holds, in the order written.
    """

    data: bytes
    names: tuple[str, ...]

    @classmethod
    def of(cls, arrays: Mapping[str, Any], *, compress: bool = True) -> EncodedNpz:
        """``arrays`` encoded by `encode_npz` (same arguments)."""
        return cls(encode_npz(arrays, compress=compress), tuple(arrays))


@dataclasses.dataclass(frozen=True)
class FileDigest:
    """Size (bytes) and CRC32 of a file's content: enough to tell a damaged copy.

    Why CRC32 and not a cryptographic hash: it guards against truncation and corruption (a
    killed writer, a full disk, a bad copy), not against tampering, and zlib computes it at
    memory speed, so checking thousands of runs on resume stays cheap.
    """

    size: int
    crc32: int

    @classmethod
    def of_bytes(cls, data: bytes) -> FileDigest:
        return cls(len(data), zlib.crc32(data))

    @classmethod
    def of_file(cls, path: str | os.PathLike[str]) -> FileDigest:
        crc, size = 0, 0
        with open(path, "rb") as fh:
            while chunk := fh.read(1 << 20):
                crc = zlib.crc32(chunk, crc)
                size += len(chunk)
        return cls(size, crc)

    def to_json(self) -> dict[str, int]:
        return {"size_bytes": self.size, "crc32": self.crc32}

    @classmethod
    def from_json(cls, obj: Any) -> FileDigest | None:
        """The digest stored by `to_json`, or None if ``obj`` is not one."""
        if not isinstance(obj, Mapping):
            return None
        size, crc = obj.get("size_bytes"), obj.get("crc32")
        if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0
                   for v in (size, crc)):
            return None
        return cls(size, crc)


def write_npz_checked(
    arrays: Mapping[str, Any] | EncodedNpz, path: str | os.PathLike[str], *,
    compress: bool = True, durable: bool = True,
) -> FileDigest:
    """Write named arrays to an ``.npz`` atomically; return the digest of the bytes written.

    ``arrays`` may be encoded already (`EncodedNpz`: its bytes are written as they are).
    Store the digest with whatever refers to the file, and check it with `file_damage`
    before trusting the file again.
    """
    data = (arrays.data if isinstance(arrays, EncodedNpz)
            else encode_npz(arrays, compress=compress))
    atomic_write(Path(path), lambda fh: fh.write(data), durable=durable)
    return FileDigest.of_bytes(data)


def write_npz_atomic(
    arrays: Mapping[str, Any], path: str | os.PathLike[str], *, compress: bool = True,
    durable: bool = True,
) -> Path:
    """Write named arrays to an ``.npz`` atomically (`encode_npz`); return the path."""
    write_npz_checked(arrays, path, compress=compress, durable=durable)
    return Path(path)


# --------------------------------------------------------------------------------------------
# Per-run files
# --------------------------------------------------------------------------------------------


def file_damage(path: str | os.PathLike[str], expected: FileDigest) -> str | None:
    """Why the file at ``path`` is not the one ``expected`` describes; None if it is.

    The size first (a stat: catches a truncated or missing file without reading it), then
    the CRC32 of the content.
    """
    try:
        size = os.stat(path).st_size
        if size != expected.size:
            if size < expected.size:
                return f"truncated ({size} of {expected.size} bytes)"
            return f"{size} bytes, {expected.size} expected"
        actual = FileDigest.of_file(path)
    except FileNotFoundError:
        return "missing"
    except OSError as exc:
        return f"unreadable ({exc.strerror or exc})"
    if actual != expected:
        return f"corrupt (CRC32 {actual.crc32:08x}, {expected.crc32:08x} expected)"
    return None


def npz_damage(path: str | os.PathLike[str], members: Sequence[str]) -> str | None:
    """Why ``path`` is not a sound ``.npz`` of exactly ``members``; None if it is.

    For files written without a digest: reads every member and checks its zip CRC, which
    costs a full decompression (a digest check reads the bytes once and inflates nothing).
    """
    try:
        with zipfile.ZipFile(path) as zf:
            names = sorted(zf.namelist())
            bad = zf.testzip()
    except FileNotFoundError:
        return "missing"
    except OSError as exc:
        return f"unreadable ({exc.strerror or exc})"
    except (zipfile.BadZipFile, EOFError, ValueError, zlib.error) as exc:
        return f"not a readable .npz ({exc})"
    if bad is not None:
        return f"corrupt (member {bad} fails its CRC)"
    expected = sorted(f"{m}.npy" for m in members)
    if names != expected:
        return f"holds {names}, {expected} expected"
    return None
