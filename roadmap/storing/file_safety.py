"""File safety: output paths, advisory locks and atomic writes (no JAX, no NumPy).

Every file the library writes goes through :func:`write_locked`: under the
output's advisory lock (:func:`output_lock`, ``fcntl.flock`` on a lock file
beside the output), to a temporary file in the same folder, flushed,
fsynced, renamed over the output and the folder fsynced, so a crash leaves
the old file or the new one, never a mix, and a second process writing the
same file is refused with its pid, host and command. :func:`check_path` is
the check of every path argument. The bytes written are
:mod:`roadmap.file_format`'s.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import re
import secrets
import socket
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ngik_jax.errors import InvalidParameterError

from ..errors import RoadmapFileError
from .validate import short_repr

try:
    import fcntl
except ImportError:  # not POSIX: writes are atomic but not locked
    fcntl = None

__all__ = ["check_path", "output_lock", "write_locked"]


def check_path(path: Any, func: str, name: str = "path") -> str:
    """``path`` as a ``str`` file name, or an :class:`InvalidParameterError` naming ``func``'s argument.

    A file name is a ``str`` or an ``os.PathLike`` giving one (bytes are
    refused: messages and side files need text), without a NUL byte (which
    no operating system accepts in a name).

    Args:
      path: the argument.
      func: the function it was given to, for the message (e.g. ``"roadmap.io.load"``).
      name: the argument's name, for the message.

    Returns:
      ``os.fspath(path)``.

    Raises:
      InvalidParameterError: None, a number, bytes, another object, or a NUL byte.
    """
    text = None
    if isinstance(path, str | os.PathLike):
        with contextlib.suppress(TypeError):
            text = os.fspath(path)
    if not isinstance(text, str):
        raise InvalidParameterError(
            f"{func}: {name} must be a file name (a str or os.PathLike), got {_short(path)} ({type(path).__name__})"
        )
    if "\0" in text:
        raise InvalidParameterError(f"{func}: {name} {text!r} holds a NUL byte: no file can have that name")
    return text


def _short(value: Any) -> str:
    return short_repr(value, 80)


def write_locked(path: str | os.PathLike[str], data: bytes, what: str) -> Path:
    """Write ``data`` to ``path`` atomically, under the output's lock (see :func:`output_lock`).

    Args:
      path: the output file (checked by the caller, :func:`check_path`).
      data: the file's bytes.
      what: what the file is (``"roadmap file"``), for the messages.

    Returns:
      ``Path(path)``.

    Raises:
      RoadmapFileError: the file cannot be written, or another process is writing it.
    """
    try:
        with output_lock(path, what=what) as key:
            lock = _HELD[key]
            with lock.mutex:  # one writer of the file at a time in this process too
                _atomic_write(os.fspath(path), data, locked=lock.fd is not None)
    except RoadmapFileError:
        raise
    except OSError as e:
        raise RoadmapFileError(f"cannot write {what} {os.fspath(path)!r}: {e}") from e
    return Path(path)


def _atomic_write(path: str, data: bytes, *, locked: bool) -> None:
    """Write ``data`` to ``path`` via a temp file + fsync + rename + dir fsync.

    Under the lock (``locked``), temporary files of earlier saves of the same
    file (killed before their rename) are removed first.
    """
    folder, name = _split(path)
    prefix = _temp_prefix(folder, name)
    if locked:
        _remove_stale_temporaries(folder, prefix)
    tmp = os.path.join(folder, f"{prefix}{secrets.token_hex(6)}.tmp")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    fd = os.open(tmp, flags, 0o666)  # the umask applies, as for open()
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(folder)


def _split(path: str | os.PathLike[str]) -> tuple[str, str]:
    """(absolute folder, file name) of an output path."""
    path = os.fspath(path)
    name = os.path.basename(path)
    if not name or name in (".", ".."):
        raise IsADirectoryError(f"{path!r} names a folder, not a file")
    return os.path.dirname(os.path.abspath(path)), name


def _name_max(folder: str) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (AttributeError, OSError, ValueError):
        return 255


def _side_name(folder: str, name: str, suffix_len: int) -> str:
    """The stem of a file kept beside ``name``: ``.<name>.`` when that plus
    ``suffix_len`` bytes fits the folder's NAME_MAX, else ``.trm-<hash>.`` (a
    fixed 22 bytes). Deterministic, so the next save finds it."""
    readable = f".{name}."
    if len(os.fsencode(readable)) + suffix_len <= _name_max(folder):
        return readable
    return f".trm-{hashlib.sha256(os.fsencode(name)).hexdigest()[:16]}."


def _temp_prefix(folder: str, name: str) -> str:
    return _side_name(folder, name, len("0123456789ab.tmp"))


def _remove_stale_temporaries(folder: str, prefix: str) -> None:
    pattern = re.compile(re.escape(prefix) + r"[0-9a-f]{12}\.tmp")
    with contextlib.suppress(OSError), os.scandir(folder) as it:
        for entry in it:
            if pattern.fullmatch(entry.name) and entry.is_file(follow_symlinks=False):
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)


def _fsync_dir(folder: str) -> None:
    if os.name != "posix":  # directories cannot be opened for fsync on Windows
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@dataclasses.dataclass
class _Lock:
    fd: int | None  # None: no advisory locking here (not POSIX, or the file system has none)
    count: int
    pid: int
    mutex: threading.RLock = dataclasses.field(default_factory=threading.RLock)


_HELD: dict[str, _Lock] = {}  # lock file -> this process's hold on it
_HELD_GUARD = threading.Lock()


@contextlib.contextmanager
def output_lock(path: str | os.PathLike[str] | None, *, what: str = "output file") -> Iterator[str | None]:
    """Hold the advisory write lock of an output file for the block's duration.

    The lock is ``fcntl.flock`` on a lock file beside the output
    (``.<name>.lock``, or ``.trm-<hash>.lock`` when that name would be too
    long), holding the owner's pid, host, command and start time; the
    operating system releases it when its process dies, however it dies.
    :func:`save` and :func:`save_checkpoint` take it for each write; hold it
    around a whole job (a map build) so that a second job writing the same
    file is refused at once instead of overwriting it. Reentrant within a
    process (threads included); on systems without ``fcntl``, or file systems
    without locks, it does nothing.

    Args:
      path: the output file; None: no lock (for an optional output).
      what: what the file is, for the message.

    Yields:
      The lock file's path (None for ``path=None``).

    Raises:
      InvalidParameterError: ``path`` is neither None nor a file name.
      RoadmapFileError: another process holds the lock (the message names
        its pid, host and command), or the lock file cannot be created.
    """
    if path is None:
        yield None
        return
    path = check_path(path, "roadmap.io.output_lock")
    key = _acquire(path, what)
    try:
        yield key
    finally:
        _release(key)


def _acquire(path: str | os.PathLike[str], what: str) -> str:
    try:
        folder, name = _split(path)
        folder = os.path.realpath(folder)
        key = os.path.join(folder, _side_name(folder, name, len("lock")) + "lock")
    except OSError as e:
        raise RoadmapFileError(f"cannot write {what} {os.fspath(path)!r}: {e}") from e
    with _HELD_GUARD:
        held = _HELD.get(key)
        if held is not None and held.pid == os.getpid():
            held.count += 1
            return key
        fd = _take(key, what, os.fspath(path)) if fcntl is not None else None
        _HELD[key] = _Lock(fd, 1, os.getpid())  # (a forked child's inherited entry is replaced)
        return key


def _take(key: str, what: str, path: str) -> int | None:
    """flock the lock file (created if needed); retry if it was replaced meanwhile."""
    while True:
        try:
            fd = os.open(key, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o666)
        except OSError as e:
            raise RoadmapFileError(f"cannot write {what} {path!r}: cannot create its lock file: {e}") from e
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise RoadmapFileError(
                f"cannot write {what} {path!r}: it is being written by another process ({holder}; "
                f"lock file {key!r}); wait for it to finish or write elsewhere"
            ) from None
        except OSError:  # ENOLCK, EOPNOTSUPP...: a file system without locks
            os.close(fd)
            with contextlib.suppress(OSError):
                os.unlink(key)
            return None
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(key))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the previous owner removed it between our open and our lock
    info = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "command": " ".join(sys.argv)[:300],
        "since": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    with contextlib.suppress(OSError):
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(info).encode(), 0)
    return fd


def _holder(fd: int) -> str:
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode())
        return f"pid {int(info['pid'])} on host {info['host']}, {info['command']!r}, since {info['since']}"
    except Exception:  # noqa: BLE001 - written a moment ago, or by something else
        return "a process that has not written its pid yet"


def _release(key: str) -> None:
    with _HELD_GUARD:
        held = _HELD[key]
        held.count -= 1
        if held.count:
            return
        del _HELD[key]
        if held.fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(key)  # while still locked: a waiter re-checks the inode
            os.close(held.fd)
