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


def add_run_arguments(parser) -> None:
    """The options every resumable training command shares (train-tokenizer, train-masked)."""
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    parser.add_argument("--minutes", type=float, default=None, help="stop this session after M minutes of wall time")
    parser.add_argument("--steps", type=int, default=None, help="length of the schedule in steps (default: preset's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resume", action="store_true", help="continue DIR/latest.safetensors")
    parser.add_argument("--overwrite", action="store_true", help="start afresh in a directory holding another run")


def check_schedule(minutes: float | None, steps: int | None, resume: bool) -> None:
    """One-line errors for a resumable run's --minutes, --steps and --resume."""
    import math

    if minutes is not None and not (math.isfinite(minutes) and minutes > 0):
        raise ValueError(f"--minutes must be a positive number, got {minutes}")
    if steps is not None and steps < 1:
        raise ValueError(f"--steps must be at least 1, got {steps}")
    if resume and steps is not None:
        raise ValueError("--steps cannot change a run on --resume (its schedule is in latest.safetensors)")


def check_run_dir(out: Path, resume: bool, overwrite: bool, latest: str, run_files: Iterable[str]) -> None:
    """A run directory may be used: `--resume` needs its `latest`; a fresh run refuses another run's files there
    unless `overwrite`."""
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out}: exists ({describe_existing(out)}); --out names a run directory")
    if resume:
        if not (out / latest).is_file():
            raise FileNotFoundError(f"{out}: no {latest} to --resume; leave out --resume to start")
        return
    present = [n for n in run_files if (out / n).exists()]
    if present and not overwrite:
        raise FileExistsError(
            f"{out}: holds another run ({', '.join(present)}); pass --resume to continue it, --overwrite to start "
            "afresh there (its checkpoints and logs are replaced), or choose another --out"
        )
