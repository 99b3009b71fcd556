"""What the commands share below themselves: how they talk on the terminal (one-line warnings) and the checks every
command makes the same way before it loads anything (`--trust-checkpoint`, `--device`, `--dpi`, outputs that exist).
No command imports another command's names: what two commands share lives here."""

from __future__ import annotations

import contextlib
import sys
import warnings
from collections.abc import Iterable, Iterator
from pathlib import Path

from kinetext.atomic import describe_existing

MAX_DPI = 600  # `--dpi` of the .mp4/.gif renders (generate, render)


@contextlib.contextmanager
def one_line_warnings(command: str) -> Iterator[None]:
    """Inside, a warning prints as one line `kinetext COMMAND: warning: MESSAGE` on stderr (no file and line)."""

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        print(f"kinetext {command}: warning: {message}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


def add_trust_argument(parser) -> None:
    """`--trust-checkpoint`, the same for every command that loads a checkpoint (docs/reliability.md)."""
    parser.add_argument(
        "--trust-checkpoint",
        action="store_true",
        help="load a checkpoint that names a local text-encoder folder, another encoder identity, "
        "or has no weights_sha256 (docs/reliability.md)",
    )


def check_device(device: str) -> None:
    """`cpu`, `cuda` or `cuda:N` that exists here, else one line naming it."""
    import re

    import torch

    if not re.fullmatch(r"cpu|cuda(:\d+)?", device):
        raise ValueError(f"--device {device!r}: use cpu, cuda or cuda:N")
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ValueError(f"--device {device}: no CUDA device is available")
        index = int(device.split(":")[1]) if ":" in device else 0
        if index >= torch.cuda.device_count():
            raise ValueError(f"--device {device}: this machine has {torch.cuda.device_count()} CUDA device(s)")


def check_dpi(dpi: int) -> None:
    """`--dpi` in 10..MAX_DPI, else one line."""
    if not 10 <= dpi <= MAX_DPI:
        raise ValueError(f"--dpi must be in 10..{MAX_DPI}, got {dpi}")


def refuse_existing(paths: Iterable[Path], what: str = "") -> None:
    """FileExistsError naming the first of `paths` that exists (a dangling link counts) and how many more, unless
    none does; `what` is added after the count (e.g. " in -o DIR, not written by this batch")."""
    there = [p for p in paths if p.exists() or p.is_symlink()]
    if there:
        more = f" and {len(there) - 1} more" if len(there) > 1 else ""
        raise FileExistsError(
            f"{there[0]}: exists ({describe_existing(there[0])}){more}{what}; pass --overwrite to replace, "
            "or choose another output"
        )
