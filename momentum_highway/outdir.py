"""The ``--out`` folder of a command: checked, created only as needed, locked while in use.

`OutDir` is what a command holds while it writes into its folder:

* **Checked first**: an empty path, a file, a folder that cannot be created or written is
  refused with one line naming the path and the reason (`OutDirError`, a ValueError,
  so a command line reports it like any other bad input).
* **One writer at a time**: ``OUT/.lock`` is locked with ``flock`` and holds the pid and
  command of its holder; a second command into the same folder, or into a folder inside it
  or around it (``reproduce --out X`` and ``access --out X/access``), is refused with
  `OutDirBusy` naming the other pid. The kernel releases a ``flock`` when its holder
  dies however it dies, so a lock left by a killed command never blocks (a stale file is
  just taken over).
* **One kind of study per folder**: a command that writes a study (``kind``: its name,
  ``overtake --all`` for the grid) records it in ``OUT/.kind.json``, and a command of another
  kind is refused in one line (`OutDirKindError`) instead of overwriting that study's
  ``summary.json``. A folder written before the record existed is recognised by its
  ``manifest.json`` (``study``) or its files (`folder_kind`).
* **Nothing left behind**: on exit the lock file is removed, and a folder this command
  created that is still empty (say, the command was refused after parsing) is removed too.
  Files are never deleted, and a folder that existed before is left as it was.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

try:  # POSIX; elsewhere folders are simply not locked
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = ["KIND_NAME", "LOCK_NAME", "LockHolder", "OutDir", "OutDirBusy", "OutDirError",
           "OutDirKindError", "check_out_path", "folder_kind", "lock_holder"]

LOCK_NAME = ".lock"
"""Name of the lock file inside a locked folder."""
KIND_NAME = ".kind.json"
"""Name of the file that records which kind of study (command) a folder holds."""

# How deep below a folder to look for the lock of another command (reproduce writes its
# studies two levels down, e.g. OUT/engines/sumo); folders of per-run files are not entered.
_NESTED_DEPTH = 3
_NOT_ENTERED = frozenset({"runs", "trajectories", "videos"})

# Lock descriptors held by this process; a forked child (a worker) closes its copies, so a
# lock is never kept alive by a process that does not own it.
_HELD: set[int] = set()


def _close_inherited_locks() -> None:
    for fd in list(_HELD):
        with contextlib.suppress(OSError):
            os.close(fd)
    _HELD.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_inherited_locks)


class OutDirError(ValueError):
    """An output folder that cannot be used; the message names the path and the reason."""


class OutDirBusy(OutDirError):
    """Another running command holds the lock of the folder (or of one inside or around it)."""


class OutDirKindError(OutDirError):
    """The folder holds another kind of study than the command would write."""


def _read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def folder_kind(folder: str | os.PathLike[str]) -> str | None:
    """The kind of study ``folder`` holds (the command that wrote it), or None if none.

    From ``.kind.json``; for a folder written before that file existed, from
    ``manifest.json``'s study (``robustness/...`` is a robustness study), else from the
    files only one command writes. None: no study there, or one of no known kind.
    """
    folder = Path(folder)
    record = _read_json(folder / KIND_NAME)
    if isinstance(record, dict) and isinstance(record.get("kind"), str):
        return record["kind"]
    manifest = _read_json(folder / "manifest.json")
    if isinstance(manifest, dict) and isinstance(manifest.get("study"), str):
        return manifest["study"].split("/")[0]
    if (folder / "reproduce.json").is_file():
        return "reproduce"
    if (folder / "train.json").is_file():
        return "train"
    summary = _read_json(folder / "summary.json")
    if isinstance(summary, dict):
        if "scenes" in summary:
            return "overtake --all"
        if "leader" in summary and "follower" in summary:
            return "overtake"
        if "mais3_1pct_frontal_kmh" in summary:
            return "curves"
    return None


@dataclass(frozen=True)
class LockHolder:
    """Who holds a folder's lock, as written in its lock file (None where unreadable)."""

    folder: Path
    pid: int | None
    command: str | None

    def describe(self) -> str:
        who = f"pid {self.pid}" if self.pid is not None else "another process"
        return f"{who}: {self.command}" if self.command else who


def check_out_path(out: str | os.PathLike[str], flag: str = "--out") -> Path:
    """``out`` as a Path, refused if it cannot be a folder (empty path, an existing file)."""
    if not isinstance(out, (str, os.PathLike)):
        raise OutDirError(f"{flag} must be a folder path, got {type(out).__name__}")
    text = os.fspath(out)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if not text.strip():
        # Path("") is the current folder: an empty value must not write there.
        raise OutDirError(f"{flag} {text!r}: empty path; give a folder (created if missing)")
    if "\0" in text:
        raise OutDirError(f"{flag} {text!r}: a path cannot hold a NUL character")
    path = Path(text)
    try:
        if path.exists() and not path.is_dir():
            raise OutDirError(f"{flag} {text}: exists and is not a folder")
    except OSError as exc:  # a name too long, a loop of links, no permission to look
        raise OutDirError(f"{flag} {text}: {exc.strerror or exc}") from exc
    return path


def _read_holder(folder: Path, fd: int) -> LockHolder:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        info = json.loads(os.read(fd, 65536).decode("utf-8"))
        pid, command = info.get("pid"), info.get("command")
    except (OSError, ValueError, AttributeError):  # being written, or not ours
        pid, command = None, None
    return LockHolder(folder, pid if isinstance(pid, int) else None,
                      command if isinstance(command, str) else None)


def lock_holder(folder: str | os.PathLike[str]) -> LockHolder | None:
    """Who holds the lock of ``folder`` now, or None (no lock file, or a stale one)."""
    if fcntl is None:
        return None
    folder = Path(folder)
    try:
        fd = os.open(folder / LOCK_NAME, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _read_holder(folder, fd)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _nested_holders(folder: Path) -> list[LockHolder]:
    """Held locks of the folders around ``folder`` (its parents) and inside it."""
    folder = folder.resolve()
    found = [h for h in map(lock_holder, folder.parents) if h is not None]
    base_depth = len(folder.parts)
    for here, dirs, files in os.walk(folder):
        here_path = Path(here)
        if LOCK_NAME in files and here_path != folder:
            holder = lock_holder(here_path)
            if holder is not None:
                found.append(holder)
        if len(here_path.parts) - base_depth >= _NESTED_DEPTH:
            dirs.clear()
        else:
            dirs[:] = [d for d in dirs if d not in _NOT_ENTERED and not d.startswith(".")]
    return found


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


class OutDir:
    """Context manager: the checked, created-if-needed and locked output folder of a command.

    ``command``: what the lock file says is writing (shown to a second command). ``lock``:
    False for a command that only reads the folder. ``create``: False to refuse a missing
    folder instead of creating it. ``flag``: the option named in messages.
    """

    def __init__(self, out: str | os.PathLike[str], *, command: str, lock: bool = True,
                 create: bool = True, flag: str = "--out", kind: str | None = None) -> None:
        self.flag = flag
        self.text = os.fspath(out) if isinstance(out, (str, os.PathLike)) else out
        self.path = check_out_path(out, flag)
        self.command = command
        self.kind = kind
        self._lock, self._create = lock, create
        self._created: list[Path] = []  # folders this command made, outermost first
        self._fd: int | None = None
        self._wrote_kind = False
        self._before: set[str] = set()  # what the folder held when the kind was recorded

    # -- entering -------------------------------------------------------------------------

    def __enter__(self) -> OutDir:
        try:
            self._make_folder()
            if self._lock:
                self._acquire()
            if self.kind is not None:
                self._claim_kind()
        except BaseException:
            self._leave()
            raise
        return self

    def _make_folder(self) -> None:
        if self.path.is_dir():
            return
        if not self._create:
            raise OutDirError(f"{self.flag} {self.text}: no such folder")
        missing = [p for p in (self.path, *self.path.parents) if not p.exists()]
        for folder in reversed(missing):  # outermost first, so each has its parent
            try:
                folder.mkdir()
            except FileExistsError:
                if not folder.is_dir():
                    what = (f"is a link to {os.readlink(folder)}, which does not exist"
                            if folder.is_symlink() else "exists and is not a folder")
                    raise OutDirError(f"{self.flag} {self.text}: {folder} {what}") from None
                continue
            except OSError as exc:
                raise OutDirError(f"{self.flag} {self.text} cannot be created: {folder}: "
                                  f"{exc.strerror or exc}") from exc
            self._created.append(folder)

    def _refuse_if_busy(self, holders: list[LockHolder]) -> None:
        for holder in holders:
            if holder.folder == self.path.resolve():
                where = f"{self.flag} {self.text} is in use"
            elif holder.folder in self.path.resolve().parents:
                where = f"{self.flag} {self.text} is inside {holder.folder}, which is in use"
            else:
                where = f"{self.flag} {self.text} contains {holder.folder}, which is in use"
            raise OutDirBusy(f"{where} by another command ({holder.describe()}); wait for it "
                             "to end or choose another folder")

    def _acquire(self) -> None:
        if fcntl is None:
            return
        lock_path = self.path / LOCK_NAME
        for attempt in range(20):
            try:
                fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise OutDirError(f"{self.flag} {self.text}: cannot write there "
                                  f"({exc.strerror or exc})") from exc
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_holder(self.path.resolve(), fd)
                os.close(fd)
                if attempt < 2:  # perhaps only another command's quick look (lock_holder)
                    time.sleep(0.05)
                    continue
                self._refuse_if_busy([holder])
            # The holder before us removes the file as it leaves: if the file we locked is no
            # longer the one at the path, lock the new one instead.
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(lock_path))
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            self._fd = fd
            _HELD.add(fd)
            break
        else:  # pragma: no cover - twenty lost races in a row
            raise OutDirBusy(f"{self.flag} {self.text}: its lock keeps changing hands")
        try:
            text = json.dumps({"pid": os.getpid(), "command": self.command,
                               "started_utc": _utc_now()}) + "\n"
            os.ftruncate(self._fd, 0)
            os.pwrite(self._fd, text.encode("utf-8"), 0)
        except OSError as exc:
            raise OutDirError(f"{self.flag} {self.text}: cannot write there "
                              f"({exc.strerror or exc})") from exc
        self._refuse_if_busy(_nested_holders(self.path))

    def _claim_kind(self) -> None:
        found = folder_kind(self.path)
        if found is not None and found != self.kind:
            raise OutDirKindError(
                f"{self.flag} {self.text} holds a study of `momentum-highway {found}`; "
                f"`momentum-highway {self.kind}` would overwrite it: choose another "
                f"{self.flag}")
        if (self.path / KIND_NAME).is_file():
            return
        self._before = set(os.listdir(self.path)) - {LOCK_NAME}
        text = json.dumps({"kind": self.kind, "command": self.command}) + "\n"
        tmp = self.path / f"{KIND_NAME}.{os.getpid()}.tmp"
        try:
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, self.path / KIND_NAME)
        except OSError as exc:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise OutDirError(f"{self.flag} {self.text}: cannot write there "
                              f"({exc.strerror or exc})") from exc
        self._wrote_kind = True

    # -- leaving --------------------------------------------------------------------------

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._leave()

    def _leave(self) -> None:
        if self._fd is not None:
            # Unlink while still holding the lock (see _acquire for the other side).
            with contextlib.suppress(OSError):
                os.unlink(self.path / LOCK_NAME)
            _HELD.discard(self._fd)
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = None
        if self._wrote_kind:
            # Recorded by this command: kept only if the command wrote something beside it.
            self._wrote_kind = False
            now = set(os.listdir(self.path)) if self.path.is_dir() else set()
            if now - {KIND_NAME, LOCK_NAME} == self._before:
                with contextlib.suppress(OSError):
                    os.unlink(self.path / KIND_NAME)
        if self._created:
            self._remove_empty(self._created[0])
            self._created = []

    @staticmethod
    def _remove_empty(top: Path) -> None:
        # Only a tree this command created, and only if nothing at all was written into it:
        # its (empty) folders go, deepest first; rmdir would refuse anything else anyway.
        tree = list(os.walk(top, topdown=False))
        if any(files for _here, _dirs, files in tree):
            return
        for here, _dirs, _files in tree:
            with contextlib.suppress(OSError):
                os.rmdir(here)
