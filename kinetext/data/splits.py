"""Seeded train/val/test splits by source clip id, so no source clip leaks across splits."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

SPLITS = ("train", "val", "test")
DEFAULT_FRACTIONS = (0.6, 0.2, 0.2)


def split_counts(n: int, fractions: tuple[float, ...] = DEFAULT_FRACTIONS) -> list[int]:
    """How many of n ids go to each split: rounded cumulative fractions, so the counts sum to n."""
    f = np.asarray(fractions, dtype=np.float64)
    if f.ndim != 1 or len(f) == 0 or np.any(f < 0) or f.sum() <= 0:
        raise ValueError(f"split fractions must be non-negative and sum to > 0, got {fractions}")
    edges = np.rint(np.cumsum(f / f.sum()) * n).astype(int)
    edges[-1] = n
    return np.diff(np.concatenate([[0], edges])).tolist()


def assign_splits(
    source_ids: Iterable[str],
    seed: int,
    fractions: tuple[float, ...] = DEFAULT_FRACTIONS,
    names: tuple[str, ...] = SPLITS,
) -> dict[str, str]:
    """Source clip id -> split name. Deterministic for a seed and a set of ids (input order does not matter)."""
    if len(names) != len(fractions):
        raise ValueError(f"{len(names)} split names for {len(fractions)} fractions")
    ids = sorted(set(source_ids))
    order = np.random.default_rng(seed).permutation(len(ids))
    out: dict[str, str] = {}
    start = 0
    for name, count in zip(names, split_counts(len(ids), fractions), strict=True):
        for k in order[start : start + count]:
            out[ids[k]] = name
        start += count
    return out
