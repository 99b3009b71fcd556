"""Trimming a motion to a time span: `--trim START:END` in seconds (either side may be left out: `:2.5`, `1:`).

The kept frames are those whose instant k / fps lies in [START, END]; END past the motion's end keeps up to the
end (a batch's sentences have different lengths); a span that keeps fewer than two frames is refused.
"""

from __future__ import annotations

import math

import numpy as np

MIN_FRAMES = 2


def parse_trim(text: str) -> tuple[float | None, float | None]:
    """'START:END' -> (start, end) seconds, None where left out; ValueError naming the value."""
    hint = "expected START:END in seconds, e.g. 0.5:3, :2.5 or 1:"
    if not isinstance(text, str) or text.count(":") != 1:
        raise ValueError(f"--trim {text!r}: {hint}")
    parts = text.split(":")
    out: list[float | None] = []
    for name, part in zip(("START", "END"), parts, strict=True):
        if not part.strip():
            out.append(None)
            continue
        try:
            v = float(part)
        except ValueError:
            raise ValueError(f"--trim {text!r}: {name} {part!r} is not a number of seconds ({hint})") from None
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"--trim {text!r}: {name} must be a finite number of seconds >= 0, got {part!r}")
        out.append(v)
    start, end = out
    if start is not None and end is not None and end <= start:
        raise ValueError(f"--trim {text!r}: END must be after START")
    return start, end


def trim_slice(frames: int, fps: float, start: float | None, end: float | None) -> slice:
    """The frames of a `frames`-long motion at `fps` whose instants lie in [start, end] (module docstring)."""
    duration = (frames - 1) / fps
    first = 0 if start is None else int(math.ceil(start * fps - 1e-6))
    last = frames - 1 if end is None else min(frames - 1, int(math.floor(end * fps + 1e-6)))
    if last - first + 1 < MIN_FRAMES:
        span = f"{start or 0:g}:{'' if end is None else f'{end:g}'}"
        raise ValueError(
            f"--trim {span}: keeps {max(last - first + 1, 0)} frames of a {duration:.2f} s motion "
            f"({frames} frames at {fps:g} fps); a motion needs at least {MIN_FRAMES}"
        )
    return slice(first, last + 1)


def trim(positions: np.ndarray, fps: float, start: float | None, end: float | None) -> np.ndarray:
    p = np.asarray(positions)
    return p[trim_slice(len(p), fps, start, end)].copy()
