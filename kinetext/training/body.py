"""The body a checkpoint generates on: its fixed bone lengths (mm), carried in the checkpoint header.

Training writes the header field `body` = {"bone_lengths_mm": [20 floats], "source": "..."}: the median of every
bone's length over every frame of the training split (`training_body`). `checkpoint_bone_lengths(ckpt)` reads it
back; a checkpoint without the field (trained before it existed) gets the bone lengths of its default initial pose
instead (that pose's features are local joint positions, so they give the bones directly: the pose is a real
training frame, the medoid first frame).
"""

from __future__ import annotations

import numpy as np

from kinetext.motion.representation import from_features
from kinetext.motion.skeleton_fit import NUM_BONES, bone_lengths_of, check_lengths, median_bone_lengths

BODY_FIELD = "body"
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


def checkpoint_bone_lengths(checkpoint) -> np.ndarray:
    """(20,) bone lengths in mm: the header's `body` field, else the checkpoint's default initial pose."""
    body = (getattr(checkpoint, "metadata", None) or {}).get(BODY_FIELD)
    if body is not None:
        values = body.get("bone_lengths_mm") if isinstance(body, dict) else None
        if not isinstance(values, list) or len(values) != NUM_BONES:
            raise ValueError(f"checkpoint: header field 'body' must hold {NUM_BONES} bone_lengths_mm")
        try:
            return check_lengths(np.asarray(values, dtype=np.float64))
        except (TypeError, ValueError) as e:
            raise ValueError(f"checkpoint: header field 'body': {e}") from None
    pose = checkpoint.model.default_initial_pose.detach().cpu().numpy().astype(np.float64)
    raw = pose * np.asarray(checkpoint.std, np.float64) + np.asarray(checkpoint.mean, np.float64)
    lengths = bone_lengths_of(from_features(raw[None])[0])
    try:
        return check_lengths(lengths)
    except ValueError as e:
        raise ValueError(f"checkpoint: its default initial pose gives no usable bone lengths ({e})") from None
