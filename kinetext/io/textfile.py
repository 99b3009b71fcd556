"""Reading an untrusted UTF-8 text file for the dataset readers: refused before reading when over a size bound,
and every failure (missing, unreadable, too large, not UTF-8) is one MotionFormatError naming the file."""

from __future__ import annotations

import os
from pathlib import Path

from kinetext.motion.types import MotionFormatError


def read_utf8(path: str | os.PathLike, what: str, max_bytes: int) -> str:
    """The text of `path` (`what` names the kind of file in messages, e.g. "split file")."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise MotionFormatError(f"{path}: file is {size} bytes, more than the {max_bytes} a {what} may have")
        return path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise MotionFormatError(f"{path}: {what} not found") from None
    except OSError as e:
        raise MotionFormatError(f"{path}: cannot read {what} ({e.strerror or e})") from None
    except UnicodeDecodeError as e:
        raise MotionFormatError(f"{path}: not UTF-8 text at byte {e.start}") from None
