"""The body a checkpoint generates on: its fixed bone lengths (mm), computed from the training data.

Training writes the header field `body` = {"bone_lengths_mm": [20 floats], "source": "..."}: the median of every
bone's length over every frame of the training split (`training_body`). The bundle reads it back
(`kinetext.models.bundle.Body`, which also gives a file without the field the bones of its default initial pose).
"""

from __future__ import annotations

import numpy as np

from kinetext.motion.skeleton_fit import median_bone_lengths

MAX_FRAMES = 200_000  # a seeded subset of frames beyond this (the median moves by well under 1 mm)


def training_body(store, split: str = "train", seed: int = 0) -> dict | None:
    """{"bone_lengths_mm", "source"} from the store's `split`, or None where its positions have no usable bones
    (e.g. a synthetic store of zeros)."""
    idx = store.split(split)
    if not idx:
        return None
    clips = [np.asarray(store.clip_positions(i), dtype=np.float64) for i in idx]
    frames = sum(len(c) for c in clips)
    if frames > MAX_FRAMES:  # keep the cost bounded on big stores
        clips = [np.concatenate(clips)[np.random.default_rng(seed).choice(frames, MAX_FRAMES, replace=False)]]
    lengths = median_bone_lengths(clips)
    if not (np.isfinite(lengths).all() and (lengths > 1.0).all()):
        return None
    return {
        "bone_lengths_mm": [round(float(v), 3) for v in lengths],
        "source": f"median over {min(frames, MAX_FRAMES)} frames of split {split!r}",
    }
