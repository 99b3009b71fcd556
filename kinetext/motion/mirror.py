"""Left/right mirror images of a motion, in positions and in the 64-channel representation (kinetext's data
augmentation, not the paper's; docs/model.md "Following the sentence").

The mirror is the reflection x -> -x in the character's frame with every left joint exchanged with its right
partner (`skeleton.LEFT_RIGHT_PAIRS`): a left turn becomes a right turn, the left hand's wave the right hand's.
On features it is a fixed permutation of channels with sign flips (local x of every joint, the sideways root
velocity and the rotational velocity change sign), so `mirror_features(to_features(p))` equals
`to_features(mirror_positions(p))`.
"""

from __future__ import annotations

import numpy as np

from kinetext.motion.representation import FEATURE_DIM, LOCAL_JOINTS, TRAJECTORY
from kinetext.skeleton import LEFT_RIGHT_PAIRS, NUM_JOINTS


def _joint_permutation() -> np.ndarray:
    perm = np.arange(NUM_JOINTS)
    for a, b in LEFT_RIGHT_PAIRS:
        perm[a], perm[b] = b, a
    return perm


JOINT_PERMUTATION = _joint_permutation()


def _feature_map() -> tuple[np.ndarray, np.ndarray]:
    """(source channel, sign) of every output channel."""
    src = np.arange(FEATURE_DIM)
    sign = np.ones(FEATURE_DIM, dtype=np.float32)
    first = LOCAL_JOINTS.start
    for j in range(1, NUM_JOINTS):  # joint j's xyz live at first + 3 (j - 1)
        k = int(JOINT_PERMUTATION[j])
        for axis in range(3):
            src[first + 3 * (j - 1) + axis] = first + 3 * (k - 1) + axis
        sign[first + 3 * (j - 1)] = -1.0  # local x
    t = TRAJECTORY.start
    sign[t] = -1.0  # sideways root velocity
    sign[t + 2] = -1.0  # rotational velocity about y
    return src, sign


_SRC, _SIGN = _feature_map()


def mirror_features(features: np.ndarray) -> np.ndarray:
    """(..., 64) raw (not normalised) features -> the mirrored motion's features."""
    f = np.asarray(features)
    if f.shape[-1] != FEATURE_DIM:
        raise ValueError(f"features must have {FEATURE_DIM} channels, got {f.shape}")
    return (f[..., _SRC] * _SIGN).astype(f.dtype, copy=False)


def mirror_positions(positions: np.ndarray) -> np.ndarray:
    """(T, 21, 3) global positions -> the mirror image in the world's x (left/right joints exchanged)."""
    p = np.asarray(positions)
    if p.ndim != 3 or p.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"positions must be (frames, {NUM_JOINTS}, 3), got {p.shape}")
    out = p[:, JOINT_PERMUTATION].copy()
    out[..., 0] *= -1
    return out
