"""Reading an untrusted file: regular files only (a FIFO, a device such as /dev/zero, a folder or a symlink to one
is refused before any read, so nothing hangs or reads without end) and at most a byte bound, whatever size the
file system reports. Every failure (missing, unreadable, not regular, too large, not UTF-8) is one
MotionFormatError naming the file."""

from __future__ import annotations

import os
import stat
from pathlib import Path

from kinetext.motion.types import MotionFormatError

_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))  # fmt: skip


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def require_regular(path: str | os.PathLike, what: str, max_bytes: int | None = None) -> int:
    """Check that `path` (after symlinks) is a regular file of at most `max_bytes`; return its size. For readers
    that hand the path to a library (numpy, safetensors): a FIFO would make them wait for ever."""
    path = Path(path)
    try:
        file_stat = os.stat(path)
    except FileNotFoundError:
        raise MotionFormatError(f"{path}: {what} not found") from None
    except OSError as e:
        raise MotionFormatError(f"{path}: cannot read {what} ({e.strerror or e})") from None
    if not stat.S_ISREG(file_stat.st_mode):
        raise MotionFormatError(f"{path}: cannot read {what} (it is {_kind(file_stat.st_mode)}, not a regular file)")
    if max_bytes is not None and file_stat.st_size > max_bytes:
        raise MotionFormatError(
            f"{path}: file is {file_stat.st_size} bytes, more than the {max_bytes} a {what} may have"
        )
    return file_stat.st_size


def read_bytes_limited(path: str | os.PathLike, what: str, max_bytes: int) -> bytes:
    """The bytes of regular file `path`, at most `max_bytes` (a file that grows past it while read is refused)."""
    path = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO returns at once (instead of waiting for a writer), and is then refused
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise MotionFormatError(f"{path}: {what} not found") from None
    except OSError as e:
        raise MotionFormatError(f"{path}: cannot read {what} ({e.strerror or e})") from None
    try:
        file_stat = os.fstat(fd)
        if not stat.S_ISREG(file_stat.st_mode):
            raise MotionFormatError(
                f"{path}: cannot read {what} (it is {_kind(file_stat.st_mode)}, not a regular file)"
            )
        if file_stat.st_size > max_bytes:
            raise MotionFormatError(
                f"{path}: file is {file_stat.st_size} bytes, more than the {max_bytes} a {what} may have"
            )
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, min(1 << 20, max_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > max_bytes:
                raise MotionFormatError(f"{path}: file is more than the {max_bytes} bytes a {what} may have")
        return b"".join(chunks)
    except OSError as e:
        raise MotionFormatError(f"{path}: cannot read {what} ({e.strerror or e})") from None
    finally:
        os.close(fd)


def read_utf8(path: str | os.PathLike, what: str, max_bytes: int) -> str:
    """The text of `path` (`what` names the kind of file in messages, e.g. "split file")."""
    raw = read_bytes_limited(path, what, max_bytes)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise MotionFormatError(f"{path}: not UTF-8 text at byte {e.start}") from None
