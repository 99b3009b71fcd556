"""What both corpus builders (`bandai`, `cmu`) use to cut and seed clips: a run-independent string hash and the
split of a long clip into equal parts."""

from __future__ import annotations

import itertools

import numpy as np


def stable_hash(s: str) -> int:
    """A seed-independent, run-independent 32-bit number for a string (Python's hash() is salted per run)."""
    h = 2166136261
    for b in s.encode("utf-8"):
        h = ((h ^ b) * 16777619) & 0xFFFFFFFF
    return h


def clip_parts(positions: np.ndarray, fps: float, max_seconds: float) -> list[np.ndarray]:
    """`positions` cut into the fewest equal parts (frames rounded) of at most `max_seconds` each; itself if short."""
    n = int(np.ceil(len(positions) / (max_seconds * fps)))
    if n <= 1:
        return [positions]
    edges = np.linspace(0, len(positions), n + 1).round().astype(int)
    return [positions[a:b] for a, b in itertools.pairwise(edges)]
