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
import functools
import io
import json
import math
import os
import struct
import sys
import uuid
import zipfile
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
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
    return _jsonable(obj, (_where,))


def _location(where: tuple) -> str:
    """``$.a[0].b`` from the chain of (parent, key) pairs `_jsonable` passes down (an int
    key is a list index)."""
    parts = []
    while len(where) == 2:
        where, key = where
        parts.append(f"[{key}]" if type(key) is int else f".{key}")
    return where[0] + "".join(reversed(parts))


def _jsonable(obj: Any, where: tuple) -> Any:
    # ``where`` is the path as a chain of tuples, formatted only for an error message: a
    # record's hundreds of values would otherwise each format their path.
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
        return _jsonable(obj.tolist(), where)
    if isinstance(obj, np.generic):  # complex, datetime64, ... : make them explicit
        raise TypeError(f"{_location(where)}: numpy {obj.dtype} is not JSON-serialisable")
    if isinstance(obj, enum.Enum):
        return _jsonable(obj.value, where)
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _jsonable(getattr(obj, f.name), (where, f.name))
                for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        out = {}
        for key, value in obj.items():
            if isinstance(key, (bool, np.bool_)) or not isinstance(key, (str, int, np.integer)):
                raise TypeError(f"{_location(where)}: mapping key {key!r} must be a str or int")
            out[str(key)] = _jsonable(value, (where, str(key)))
        return out
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v, (where, i)) for i, v in enumerate(obj)]
    raise TypeError(f"{_location(where)}: {type(obj).__name__} is not JSON-serialisable")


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


def sync_filesystem(path: str | os.PathLike[str]) -> None:
    """Flush to disk what was written to the filesystem that holds ``path``.

    A batch of result files is written without a fsync each and made durable at once here:
    Linux's ``syncfs`` on that one filesystem (``os.sync``, which flushes every filesystem of
    the machine and can block for seconds on a busy shared disk, elsewhere or when
    ``syncfs`` is not available).
    """
    syncfs = _libc_syncfs()
    if syncfs is not None:
        fd = os.open(path, os.O_RDONLY)
        try:
            if syncfs(fd) == 0:
                return
        finally:
            os.close(fd)
    os.sync()


@functools.cache
def _libc_syncfs() -> Callable[[int], int] | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        syncfs = libc.syncfs
    except (OSError, AttributeError):
        return None
    syncfs.argtypes, syncfs.restype = [ctypes.c_int], ctypes.c_int
    return syncfs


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

    The archive is laid out as `zipfile` lays it out (the same bytes for the same deflate
    streams), written directly: a run stores some 70 small arrays, and `zipfile`'s
    per-member bookkeeping cost as much as deflating them. Deflate is ISA-L's (``isal``,
    about 3x zlib's speed at level 1, a standard stream any inflater reads) when installed,
    zlib's otherwise. An archive beyond the classic zip limits (a member or the whole over
    2 GiB, more than 65535 members) is written by `zipfile` with its zip64 records.
    """
    members = []
    for key, value in arrays.items():
        arr = np.asarray(value)
        if arr.dtype == object:
            raise TypeError(f"series {key!r} has dtype object; give a numeric or string "
                            "array")
        members.append((f"{key}.npy", _npy_bytes(arr)))
    if (len(members) > _ZIP_MAX_MEMBERS
            or sum(len(raw) for _, raw in members) > _ZIP_MAX_SIZE):
        return _encode_npz_zip64(members, compress)
    return _zip_archive(members, _deflate if compress else None)


def _npy_bytes(arr: np.ndarray) -> bytes | memoryview:
    """``arr`` in numpy's ``.npy`` format (`numpy.lib.format.write_array`'s bytes)."""
    if arr.flags.c_contiguous and arr.dtype.names is None and not arr.dtype.hasobject:
        return _npy_header_bytes(arr.dtype, arr.shape) + arr.tobytes()
    member = io.BytesIO()
    np.lib.format.write_array(member, arr, allow_pickle=False)
    return member.getbuffer()


@functools.lru_cache(maxsize=1024)
def _npy_header_bytes(dtype: np.dtype, shape: tuple[int, ...]) -> bytes:
    """The ``.npy`` header of a C-ordered array (a run's arrays repeat a few shapes)."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {
        "descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False,
        "shape": shape})
    return header.getvalue()


try:  # ISA-L's deflate when installed (a dependency of the package; zlib is the fallback)
    from isal import isal_zlib as _deflate_lib
except ImportError:  # pragma: no cover - the package depends on isal
    _deflate_lib = zlib


def _deflate(raw: bytes | memoryview) -> bytes:
    """A raw deflate stream of ``raw`` at level 1 (what `zipfile` stores for a member)."""
    c = _deflate_lib.compressobj(1, _deflate_lib.DEFLATED, -15)
    return c.compress(raw) + c.flush()


_ZIP_MAX_MEMBERS = 0xFFFF
_ZIP_MAX_SIZE = (1 << 31) - 1  # zipfile's ZIP64_LIMIT: beyond it, zip64 records
# 1980-01-01 00:00:00 in MS-DOS time and date, as _ZIP_DATE_TIME
_DOS_TIME = (_ZIP_DATE_TIME[3] << 11) | (_ZIP_DATE_TIME[4] << 5) | (_ZIP_DATE_TIME[5] // 2)
_DOS_DATE = ((_ZIP_DATE_TIME[0] - 1980) << 9) | (_ZIP_DATE_TIME[1] << 5) | _ZIP_DATE_TIME[2]
_ZIP_VERSION = 20  # zipfile's DEFAULT_VERSION, which deflate needs too
_UNIX = 3  # "made by" system, as zipfile on a POSIX system
_MEMBER_MODE = 0o600 << 16  # what ZipFile gives a member written by name


def _zip_archive(members: Sequence[tuple[str, bytes | memoryview]],
                 deflate: Callable[[bytes | memoryview], bytes] | None) -> bytes:
    """A zip archive of ``(name, content)`` members as `zipfile.ZipFile.writestr` writes it
    to a seekable file (sizes in the local headers, no data descriptors), deflated by
    ``deflate`` (None: stored)."""
    method = zipfile.ZIP_DEFLATED if deflate is not None else zipfile.ZIP_STORED
    parts: list[bytes | memoryview] = []
    central: list[bytes] = []
    offset = 0
    for name, raw in members:
        try:
            encoded, flags = name.encode("ascii"), 0
        except UnicodeEncodeError:
            encoded, flags = name.encode("utf-8"), 0x800  # zipfile's UTF-8 name flag
        data = deflate(raw) if deflate is not None else raw
        crc = zlib.crc32(raw)
        local = struct.pack("<4s2B4HL2L2H", b"PK\x03\x04", _ZIP_VERSION, 0, flags, method,
                            _DOS_TIME, _DOS_DATE, crc, len(data), len(raw), len(encoded), 0)
        central.append(struct.pack(
            "<4s4B4HL2L5H2L", b"PK\x01\x02", _ZIP_VERSION, _UNIX, _ZIP_VERSION, 0, flags,
            method, _DOS_TIME, _DOS_DATE, crc, len(data), len(raw), len(encoded), 0, 0, 0, 0,
            _MEMBER_MODE, offset) + encoded)
        parts += [local, encoded, data]
        offset += len(local) + len(encoded) + len(data)
    directory = b"".join(central)
    end = struct.pack("<4s4H2LH", b"PK\x05\x06", 0, 0, len(central), len(central),
                      len(directory), offset, 0)
    return b"".join([*parts, directory, end])


def _encode_npz_zip64(members: Sequence[tuple[str, bytes | memoryview]], compress: bool
                      ) -> bytes:
    """`encode_npz`'s archive through `zipfile` (zip64 records where needed)."""
    mode = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    buf = io.BytesIO()
    # Interrupts wait for the archive: one landing while zipfile opens a member turns into
    # zipfile's own ValueError (an open writing handle at close), and the run would be
    # recorded as failed instead of the experiment stopping.
    with deferred_interrupts(), zipfile.ZipFile(buf, mode="w", compression=mode,
                                                allowZip64=True) as zf:
        for name, raw in members:
            info = zipfile.ZipInfo(name, date_time=_ZIP_DATE_TIME)
            info.compress_type = mode
            info.external_attr = _MEMBER_MODE
            zf.writestr(info, raw, compresslevel=1 if compress else None)
    return buf.getvalue()


def decode_npz(data: bytes, keys: Iterable[str] | None = None) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` held in memory, as `numpy.load` gives them, no pickles.

    ``keys``: only these arrays (those the archive holds; None: all). Reading a few of a
    run's 70 arrays through `numpy.load` costs mostly the parsing of the whole zip
    directory; this reads the directory with one `struct` call per member, inflates only
    the members asked for and checks each one's CRC32. Archives it does not lay out
    itself (zip64 records, members that are not ``.npy``, encryption, other compression)
    go through `numpy.load`.

    Raises
    ------
    ValueError
        For bytes that are not a readable ``.npz`` (a damaged archive or member).
    """
    wanted = None if keys is None else set(keys)
    members = _npz_directory(data)
    if members is None:
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as loaded:
                names = [k for k in loaded.files if wanted is None or k in wanted]
                return {k: loaded[k] for k in names}
        except (zipfile.BadZipFile, OSError, EOFError, zlib.error) as exc:
            raise ValueError(str(exc) or type(exc).__name__) from None
    out = {}
    for key, (method, crc, compressed, size, offset) in members.items():
        if wanted is not None and key not in wanted:
            continue
        head = struct.unpack_from("<4s2B4HL2L2H", data, offset)
        if head[0] != b"PK\x03\x04":
            raise ValueError(f"member {key!r}: no local header at byte {offset}")
        start = offset + 30 + head[10] + head[11]
        chunk = data[start:start + compressed]
        try:
            raw = (_deflate_lib.decompress(chunk, -15) if method == zipfile.ZIP_DEFLATED
                   else chunk)
        except (zlib.error, _deflate_lib.error) as exc:
            raise ValueError(f"member {key!r}: {exc}") from None
        if len(raw) != size or zlib.crc32(raw) != crc:
            raise ValueError(f"member {key!r}: bad CRC-32 or size")
        out[key] = _npy_array(raw)
    return out


def _npy_array(raw: bytes) -> np.ndarray:
    """The array of ``.npy`` bytes, as `numpy.lib.format.read_array` reads it (a writable
    copy). The header is parsed once per distinct header: a run's arrays repeat a few
    headers, and numpy parses each with `ast.literal_eval`."""
    if raw[:8] == b"\x93NUMPY\x01\x00" and len(raw) >= 10:
        end = 10 + int.from_bytes(raw[8:10], "little")
        dtype, shape, fortran = _npy_header(raw[:end])
        count = math.prod(shape)
        if not dtype.hasobject and count and dtype.itemsize \
                and len(raw) - end == count * dtype.itemsize:
            flat = np.frombuffer(raw, dtype=dtype, count=count, offset=end)
            if fortran:  # as read_array: the reversed shape, transposed
                return flat.reshape(shape[::-1]).transpose().copy(order="F")
            return flat.reshape(shape).copy()
    return np.lib.format.read_array(io.BytesIO(raw), allow_pickle=False)


@functools.lru_cache(maxsize=256)
def _npy_header(header: bytes) -> tuple[np.dtype, tuple[int, ...], bool]:
    shape, fortran, dtype = np.lib.format.read_array_header_1_0(io.BytesIO(header[8:]))
    return dtype, shape, fortran


def _npz_directory(data: bytes) -> dict[str, tuple[int, int, int, int, int]] | None:
    """The ``.npy`` members of a classic zip archive: name (without ``.npy``) -> (method,
    CRC32, compressed size, size, local header offset); None for what `decode_npz` leaves
    to `numpy.load`."""
    if len(data) < 22 or data[-22:-18] != b"PK\x05\x06":
        return None  # an archive comment or not a zip: numpy.load decides
    _, disk, _, count, total, dir_size, dir_offset, _ = struct.unpack_from(
        "<4s4H2LH", data, len(data) - 22)
    if disk or count != total or count == 0xFFFF or dir_offset == 0xFFFFFFFF:
        return None  # zip64 or multi-disk
    if dir_offset + dir_size > len(data) - 22:
        raise ValueError("the zip directory runs past the end of the file")
    members = {}
    pos = dir_offset
    for _ in range(count):
        (sig, _, _, _, _, flags, method, _, _, crc, compressed, size, n_name, n_extra,
         n_comment, _, _, _, offset) = struct.unpack_from("<4s4B4HL2L5H2L", data, pos)
        if sig != b"PK\x01\x02":
            raise ValueError(f"bad zip directory entry at byte {pos}")
        raw_name = data[pos + 46:pos + 46 + n_name]
        try:  # ASCII reads the same in both of zip's encodings, and decodes fastest
            name = raw_name.decode("ascii")
        except UnicodeDecodeError:
            name = raw_name.decode("utf-8" if flags & 0x800 else "cp437")
        pos += 46 + n_name + n_extra + n_comment
        if (flags & 0x1 or method not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)
                or not name.endswith(".npy") or 0xFFFFFFFF in (compressed, size, offset)):
            return None
        members[name[:-4]] = (method, crc, compressed, size, offset)
    return members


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
            return _size_damage(size, expected)
        actual = FileDigest.of_file(path)
    except FileNotFoundError:
        return "missing"
    except OSError as exc:
        return f"unreadable ({exc.strerror or exc})"
    return _crc_damage(actual, expected)


def bytes_damage(data: bytes, expected: FileDigest) -> str | None:
    """`file_damage` for a file's content already read (``data``); None if it matches."""
    if len(data) != expected.size:
        return _size_damage(len(data), expected)
    return _crc_damage(FileDigest.of_bytes(data), expected)


def _size_damage(size: int, expected: FileDigest) -> str:
    if size < expected.size:
        return f"truncated ({size} of {expected.size} bytes)"
    return f"{size} bytes, {expected.size} expected"


def _crc_damage(actual: FileDigest, expected: FileDigest) -> str | None:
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
