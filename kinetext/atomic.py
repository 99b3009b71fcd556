"""Atomic file writes: a temp file in the target's folder, then os.replace, so readers never see a partial file.

On any failure (an exception, KeyboardInterrupt included) the temp file is removed and the old file, if any, is
left as it was. The temp file is hidden (`.<name>.<random><suffix>`) and, being in the same folder, is on the same
file system, which is what makes os.replace atomic. Written by hand: the standard library has no atomic replace of
a file, and the small packages that do (atomicwrites) are unmaintained.

Permissions: `mode` is set on the temp file before it is renamed (0o644 by default, readable by all, as a file
from `open` is under the usual umask); `mode=None` keeps the owner-only 0o600 that `tempfile.mkstemp` gives.
`fsync=True` flushes the data to disk before the rename (for caches that must survive a power cut).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

DEFAULT_MODE = 0o644


@contextmanager
def atomic_path(
    path: str | os.PathLike, suffix: str | None = None, mode: int | None = DEFAULT_MODE, fsync: bool = False
) -> Iterator[Path]:
    """Yield an empty temp file's path beside `path`; on success it replaces `path`, on failure it is removed.

    For writers that need a file name (ffmpeg, matplotlib, safetensors). `suffix` is the temp file's ending,
    `path`'s own suffix by default (some writers choose the format from it). Missing parent folders are made.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix if suffix is None else suffix
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        if fsync:
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except Exception as e:
        tmp.unlink(missing_ok=True)
        if isinstance(e, OSError) or str(tmp) in str(e) or tmp.name in str(e):
            # name the user's file, not the hidden temp file (e.g. disk full: "[Errno 28]" with no path)
            detail = e.strerror if isinstance(e, OSError) and e.strerror else str(e) or type(e).__name__
            detail = detail.replace(str(tmp), str(path)).replace(tmp.name, path.name).splitlines()[0]
            message = f"cannot write {path}: {detail}"
            errno_ = e.errno if isinstance(e, OSError) else None
            # OSError(errno, text) becomes the errno's subclass (FileNotFoundError, PermissionError...)
            raise (OSError(errno_, message) if errno_ else OSError(message)) from None
        raise
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(
    path: str | os.PathLike, data: bytes, suffix: str = ".tmp", mode: int | None = DEFAULT_MODE, fsync: bool = False
) -> Path:
    """Write `data` to `path` atomically. Returns the path."""
    path = Path(path)
    with atomic_path(path, suffix=suffix, mode=mode, fsync=fsync) as tmp:
        tmp.write_bytes(data)
    return path


def atomic_write_text(
    path: str | os.PathLike,
    text: str,
    encoding: str = "utf-8",
    suffix: str = ".tmp",
    mode: int | None = DEFAULT_MODE,
    fsync: bool = False,
) -> Path:
    """Write `text` to `path` atomically (newlines as given). Returns the path."""
    return atomic_write_bytes(path, text.encode(encoding), suffix=suffix, mode=mode, fsync=fsync)


def remove_stale_temps(folder: str | os.PathLike, names: list[str] | tuple[str, ...]) -> list[Path]:
    """Remove the hidden temp files `atomic_path` leaves beside each of `names` in `folder` when its process was
    killed (SIGKILL runs no cleanup): `.<name>.<8 random characters><any suffix>`. Call it only where one writer
    owns `folder` (a run directory), as a rerun does before it writes. Returns what was removed."""
    import re

    folder = Path(folder)
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    patterns = [re.compile(rf"^\.{re.escape(n)}\.[A-Za-z0-9_]{{8}}(\..*)?$") for n in names]
    for p in folder.iterdir():
        if any(pat.match(p.name) for pat in patterns) and p.is_file() and not p.is_symlink():
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def describe_existing(path: str | os.PathLike) -> str:
    """A short description of what is at `path`, for refusals ("a file of 11.0 MB", "a folder with 3 entries")."""
    p = Path(path)
    if p.is_symlink():
        return "a symbolic link"
    if p.is_dir():
        n = sum(1 for _ in p.iterdir())
        return f"a folder with {n} entr{'y' if n == 1 else 'ies'}"
    if p.is_file():
        return (
            f"a file of {p.stat().st_size / 1e6:.1f} MB"
            if p.stat().st_size >= 100_000
            else (f"a file of {p.stat().st_size} bytes")
        )
    return "something that is not a regular file"
