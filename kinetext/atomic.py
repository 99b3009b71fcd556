"""Atomic, owned writes: a temp file (or folder) beside the target, then a rename, so readers never see a partial
file, and nothing this process did not create is ever removed.

On any failure (an exception, KeyboardInterrupt included) the temp is removed and the old file, if any, is left as
it was. The temp is hidden (`.<name>.<token><suffix>`) and, being in the same folder, is on the same file system,
which is what makes the rename atomic. Written by hand: the standard library has no atomic replace of a file, and
the small packages that do (atomicwrites) are unmaintained.

Ownership: every temp has an owner record beside it, `.<name>.<token>.kinetext-owner`, created (O_EXCL) before
the temp and removed after it: a JSON object naming the temp, its target, and the process that made it (pid,
its start time, boot id, host). `remove_stale_temps` removes only temps whose record says their process is gone
(SIGKILL runs no cleanup), and never a file merely because its name looks like a temp: a user's
`.metrics.csv.20240101` has no record and is never touched.

No replacing: inside `with no_replace():` (or with `exclusive=True`) the final step is `os.link(temp, target)`,
which fails if the target exists, so a file that appeared while the command ran (another run, the user) is kept
and the write refused, with no window between the check and the rename. File systems without hard links fall
back to reserving the name with O_CREAT|O_EXCL before the rename.

Permissions: `mode` is set on the temp file before it is renamed (0o644 by default, readable by all, as a file
from `open` is under the usual umask); `mode=None` keeps the owner-only 0o600 that `tempfile.mkstemp` gives.
`fsync=True` flushes the data to disk before the rename (for caches that must survive a power cut).
`folder_lock` is an advisory lock (flock) on a folder a command writes as a whole (a batch's -o): a second
command refuses instead of interleaving its writes.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import socket
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path

DEFAULT_MODE = 0o644
OWNER_SUFFIX = ".kinetext-owner"
OWNER_FORMAT = "kinetext-temp-owner/1"
MAX_OWNER_BYTES = 4096
LOCK_NAME = ".kinetext.lock"

_no_replace: ContextVar[bool] = ContextVar("kinetext_atomic_no_replace", default=False)


@contextmanager
def no_replace(enabled: bool = True) -> Iterator[None]:
    """Within this block every `atomic_path` (so every writer built on it) refuses to replace an existing target,
    the check made at the rename itself (`enabled=False`: no change, for `--overwrite`)."""
    token = _no_replace.set(enabled or _no_replace.get())
    try:
        yield
    finally:
        _no_replace.reset(token)


# ---- owner records ---------------------------------------------------------------------------------------------


def _read_small(path: str | os.PathLike, limit: int) -> bytes | None:
    """At most `limit` bytes of a regular file, or None (missing, not regular, too large, unreadable)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_size > limit:
            return None
        data = os.read(fd, limit + 1)
        return data if len(data) <= limit else None
    except OSError:
        return None
    finally:
        os.close(fd)


def _boot_id() -> str:
    data = _read_small("/proc/sys/kernel/random/boot_id", 100)
    return data.decode("ascii", "replace").strip() if data else ""


def _start_time(pid: int) -> str:
    """The process's start time in clock ticks since boot (/proc/PID/stat field 22); "" where there is no /proc."""
    data = _read_small(f"/proc/{pid}/stat", 4096)
    if not data:
        return ""
    try:
        return data.decode("ascii", "replace").rsplit(")", 1)[1].split()[19]
    except IndexError:
        return ""


def _identity() -> dict:
    pid = os.getpid()
    return {"pid": pid, "start": _start_time(pid), "boot": _boot_id(), "host": socket.gethostname()}


def _process_gone(owner: dict) -> bool:
    """True only when the record's process has certainly ended: same host, and the pid is not running, or runs a
    process started at another time (the pid was reused), or the machine was rebooted since."""
    pid = owner.get("pid")
    if owner.get("host") != socket.gethostname() or isinstance(pid, bool) or not isinstance(pid, int) or pid <= 0:
        return False
    if owner.get("boot") and _boot_id() and owner["boot"] != _boot_id():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # another user's process
        return False
    except OSError:
        return False
    now = _start_time(pid)
    return bool(owner.get("start")) and bool(now) and now != owner["start"]


@dataclass
class Owned:
    """A temp this process made: `path` (not yet created for kind "old") and its owner `record`."""

    path: Path
    record: Path
    kind: str

    def release(self) -> None:
        """The temp is gone (renamed or removed): remove the record."""
        self.record.unlink(missing_ok=True)

    def discard(self) -> None:
        """Remove the temp and the record (a failed write)."""
        if self.kind == "file":
            self.path.unlink(missing_ok=True)
        elif self.path.is_dir() and not self.path.is_symlink():
            shutil.rmtree(self.path, ignore_errors=True)
        self.release()


def claim(target: str | os.PathLike, suffix: str = ".tmp", kind: str = "file") -> Owned:
    """A unique temp beside `target`, with its owner record written first: kind "file" (an empty file, 0o600),
    "dir" (an empty folder, 0o700) or "old" (only the name, a rename destination for the target's old version)."""
    if kind not in ("file", "dir", "old"):
        raise ValueError(f"claim: kind must be file, dir or old, got {kind!r}")
    target = Path(target)
    prefix = f".{target.name}."
    fd, rec = tempfile.mkstemp(dir=target.parent, prefix=prefix, suffix=OWNER_SUFFIX)
    record = Path(rec)
    token = record.name[len(prefix) : -len(OWNER_SUFFIX)]
    tmp = target.parent / f"{prefix}{token}{suffix}"
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(json.dumps({"format": OWNER_FORMAT, "temp": tmp.name, "target": target.name, "kind": kind,
                                 **_identity()}))  # fmt: skip
        if kind == "file":
            os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY | getattr(os, "O_CLOEXEC", 0), 0o600))
        elif kind == "dir":
            os.mkdir(tmp, 0o700)
        elif tmp.exists() or tmp.is_symlink():
            raise FileExistsError(errno.EEXIST, f"{tmp}: exists")
    except BaseException:
        record.unlink(missing_ok=True)
        raise
    return Owned(tmp, record, kind)


def _owner_record(path: Path) -> dict | None:
    """The parsed owner record at `path`, or None when it is not one (then the file is not ours)."""
    data = _read_small(path, MAX_OWNER_BYTES)
    if data is None:
        return None
    try:
        rec = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return None
    if not isinstance(rec, dict) or rec.get("format") != OWNER_FORMAT:
        return None
    temp, target = rec.get("temp"), rec.get("target")
    prefix = path.name[: -len(OWNER_SUFFIX)]  # ".<target>.<token>"
    if not (isinstance(temp, str) and isinstance(target, str) and rec.get("kind") in ("file", "dir", "old")):
        return None
    token = prefix[len(target) + 2 :]
    if not prefix.startswith(f".{target}.") or not token or "." in token or "/" in temp or not temp.startswith(prefix):
        return None  # a record names only its own temp, beside it
    return rec


def remove_stale_temps(folder: str | os.PathLike, names: list[str] | tuple[str, ...] | None = None) -> list[Path]:
    """Remove the temps in `folder` whose owner record says their process has ended (killed: SIGKILL runs no
    cleanup), for targets in `names` (all when None). A displaced old version (kind "old") whose target is missing
    is put back instead (the kill came between the two renames). Files without a record are never touched.
    Returns what was removed or restored."""
    folder = Path(folder)
    done: list[Path] = []
    try:
        entries = [e for e in os.scandir(folder) if e.name.startswith(".") and e.name.endswith(OWNER_SUFFIX)]
    except OSError:
        return done
    for entry in entries:
        record = Path(entry.path)
        rec = _owner_record(record)
        if rec is None or (names is not None and rec["target"] not in names) or not _process_gone(rec):
            continue
        tmp, target = folder / rec["temp"], folder / rec["target"]
        is_dir = tmp.is_dir() and not tmp.is_symlink()
        if rec["kind"] == "old" and is_dir and not (target.exists() or target.is_symlink()):
            os.replace(tmp, target)
        elif rec["kind"] == "file" and (tmp.is_file() or tmp.is_symlink()):
            tmp.unlink(missing_ok=True)
        elif rec["kind"] in ("dir", "old") and is_dir:
            shutil.rmtree(tmp, ignore_errors=True)
        record.unlink(missing_ok=True)
        done.append(tmp)
    return done


# ---- writing ------------------------------------------------------------------------------------------------


def _exists_error(path: Path) -> FileExistsError:
    return FileExistsError(  # no errno argument: the message is printed as it is, without "[Errno 17]"
        f"{path}: exists (it appeared while this command ran) and was not replaced; pass --overwrite to replace "
        "it, or choose another output",
    )


def commit(tmp: str | os.PathLike, path: str | os.PathLike, exclusive: bool | None = None) -> None:
    """Move finished file `tmp` to `path`: os.replace, or with `exclusive` (default: inside `no_replace`) a hard
    link that fails when `path` exists, then the temp's removal."""
    tmp, path = Path(tmp), Path(path)
    if not (_no_replace.get() if exclusive is None else exclusive):
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path, follow_symlinks=False)
    except FileExistsError:
        raise _exists_error(path) from None
    except OSError as e:
        if e.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EMLINK, errno.EXDEV, errno.ENOSYS):
            raise
        try:  # no hard links here (some FUSE/SMB mounts): reserve the name, then rename over the reservation
            os.close(os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
        except FileExistsError:
            raise _exists_error(path) from None
        os.replace(tmp, path)
        return
    tmp.unlink(missing_ok=True)


def _named_error(e: BaseException, tmp: Path, path: Path) -> BaseException:
    """An OSError (or an error naming the temp) as one OSError naming the user's file, not the hidden temp file
    (e.g. disk full: "[Errno 28]" with no path); anything else as it is."""
    if not (isinstance(e, OSError) or str(tmp) in str(e) or tmp.name in str(e)):
        return e
    detail = e.strerror if isinstance(e, OSError) and e.strerror else str(e) or type(e).__name__
    detail = detail.replace(str(tmp), str(path)).replace(tmp.name, path.name).splitlines()[0]
    message = f"cannot write {path}: {detail}"
    errno_ = e.errno if isinstance(e, OSError) else None
    # OSError(errno, text) becomes the errno's subclass (FileNotFoundError, PermissionError...)
    return OSError(errno_, message) if errno_ else OSError(message)


@contextmanager
def atomic_path(
    path: str | os.PathLike,
    suffix: str | None = None,
    mode: int | None = DEFAULT_MODE,
    fsync: bool = False,
    exclusive: bool | None = None,
) -> Iterator[Path]:
    """Yield an empty owned temp file's path beside `path`; on success it replaces `path` (`exclusive`, default
    inside `no_replace`: refused if `path` exists by then), on failure it is removed.

    For writers that need a file name (ffmpeg, matplotlib, safetensors). `suffix` is the temp file's ending,
    `path`'s own suffix by default (some writers choose the format from it). Missing parent folders are made.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix if suffix is None else suffix
    owned = claim(path, suffix, "file")
    tmp = owned.path
    try:
        yield tmp
        if fsync:
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
        if mode is not None:
            os.chmod(tmp, mode)
        commit(tmp, path, exclusive)
    except BaseException as e:
        owned.discard()
        if isinstance(e, FileExistsError) and str(path) in str(e):  # commit's refusal: already names the file
            raise
        named = _named_error(e, tmp, path)
        if named is e:
            raise
        raise named from None
    owned.release()


def atomic_write_bytes(
    path: str | os.PathLike,
    data: bytes,
    suffix: str = ".tmp",
    mode: int | None = DEFAULT_MODE,
    fsync: bool = False,
    exclusive: bool | None = None,
) -> Path:
    """Write `data` to `path` atomically. Returns the path."""
    path = Path(path)
    with atomic_path(path, suffix=suffix, mode=mode, fsync=fsync, exclusive=exclusive) as tmp:
        tmp.write_bytes(data)
    return path


def atomic_write_text(
    path: str | os.PathLike,
    text: str,
    encoding: str = "utf-8",
    suffix: str = ".tmp",
    mode: int | None = DEFAULT_MODE,
    fsync: bool = False,
    exclusive: bool | None = None,
) -> Path:
    """Write `text` to `path` atomically (newlines as given). Returns the path."""
    return atomic_write_bytes(path, text.encode(encoding), suffix=suffix, mode=mode, fsync=fsync, exclusive=exclusive)


def refuse_existing(paths: list[Path] | tuple[Path, ...], what: str = "") -> None:
    """FileExistsError naming the first of `paths` that exists and what it is, with the flag that replaces it.
    An early courtesy check (before minutes of work); the binding one is `commit`'s, at the rename."""
    there = [Path(p) for p in paths if Path(p).exists() or Path(p).is_symlink()]
    if there:
        more = f" and {len(there) - 1} more" if len(there) > 1 else ""
        raise FileExistsError(
            f"{there[0]}: exists ({describe_existing(there[0])}){more}{what}; pass --overwrite to replace, "
            "or choose another output"
        )


def write_new_text(path: str | os.PathLike, text: str, overwrite: bool = False) -> Path:
    """Write a report file: atomically, through an owned unique temp, refusing (FileExistsError, checked at the
    rename) a file that exists unless `overwrite`."""
    return atomic_write_text(path, text, exclusive=not overwrite)


# ---- folder locks ---------------------------------------------------------------------------------------------


@contextmanager
def folder_lock(folder: str | os.PathLike, what: str = "this folder") -> Iterator[Path]:
    """Hold an exclusive advisory lock (flock) on `folder/.kinetext.lock` for the block, or refuse at once
    (BlockingIOError naming the folder and the holder's pid) when another process holds it. The kernel releases
    the lock when its holder dies, so a killed run never blocks the next; the lock file is removed on exit."""
    import fcntl

    folder = Path(folder)
    lock = folder / LOCK_NAME
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    ours = True  # a lock file made by kinetext (empty or a pid): rewritten and removed; anything else only locked
    while True:
        try:
            fd = os.open(lock, flags, 0o644)
        except OSError as e:
            raise OSError(e.errno, f"{lock}: cannot open the lock file ({e.strerror})") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise OSError(f"{lock}: is not a regular file; remove it")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 64).decode("ascii", "replace").strip()
            os.close(fd)
            raise BlockingIOError(
                errno.EWOULDBLOCK,
                f"{folder}: another kinetext command{f' (pid {holder})' if holder.isdigit() else ''} is writing "
                f"{what}; wait for it to finish, or choose another output",
            ) from None
        try:  # the file may have been removed (and made again) by the holder we waited on: lock the current one
            same = os.stat(lock, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            head = os.pread(fd, 33, 0)
            ours = not head or (len(head) <= 32 and head.strip().isdigit())
            break
        os.close(fd)
    try:
        if ours:
            os.ftruncate(fd, 0)
            os.write(fd, str(os.getpid()).encode())
        yield lock
    finally:
        try:
            if ours:
                lock.unlink(missing_ok=True)
        finally:
            os.close(fd)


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
