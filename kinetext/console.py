"""How the commands talk on the terminal."""

from __future__ import annotations

import contextlib
import sys
import warnings
from collections.abc import Iterator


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
