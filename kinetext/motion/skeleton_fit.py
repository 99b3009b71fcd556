"""Fit joint positions to one rigid body: every bone keeps a fixed length in every frame.

A model regresses 21 joint positions per frame with nothing that keeps bones rigid; a BVH (or any rig) has fixed
bone lengths, so it cannot show the same motion. `fit_skeleton` turns predicted positions into positions of a
rigid body of given bone lengths, vectorised over frames: it walks the kinematic tree root-outward (parents come
before children in `kinetext.skeleton.PARENTS`) and puts each joint at the given length from its already fitted
parent, in the direction of the joint's *predicted* position (the nearest point to it on that sphere), so errors do
not accumulate down a chain the way keeping each bone's own direction would. The root keeps its predicted
position. Where a predicted joint coincides with its fitted parent, the predicted bone's own direction is used,
and failing that the bone's direction in the previous frame (or straight down in frame 0).

Bone lengths: `bone_lengths_of(pose)` measures them on one pose (e.g. a checkpoint's default initial pose);
`median_bone_lengths(clips)` takes the median over every frame of a set of clips (the training data).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from kinetext.skeleton import NUM_JOINTS, PARENTS

NUM_BONES = NUM_JOINTS - 1  # bone k ends at joint k + 1


def as_positions(positions: np.ndarray) -> np.ndarray:
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"positions must be (frames, {NUM_JOINTS}, 3), got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("positions contain NaN or infinite values")
    return p


def check_lengths(lengths: np.ndarray) -> np.ndarray:
    """Validate (20,) bone lengths in mm: finite and positive."""
    x = np.asarray(lengths, dtype=np.float64)
    if x.shape != (NUM_BONES,):
        raise ValueError(f"bone lengths must be ({NUM_BONES},) (one per non-root joint), got {x.shape}")
    if not (np.isfinite(x).all() and (x > 0).all()):
        raise ValueError(f"bone lengths must be finite and positive, got min {np.nanmin(x)}")
    return x


def bone_lengths_of(pose: np.ndarray) -> np.ndarray:
    """(21, 3) one pose -> (20,) bone lengths (mm)."""
    p = np.asarray(pose, dtype=np.float64)
    if p.shape != (NUM_JOINTS, 3):
        raise ValueError(f"a pose must be ({NUM_JOINTS}, 3), got {p.shape}")
    return np.linalg.norm(p[1:] - p[list(PARENTS[1:])], axis=-1)


def median_bone_lengths(clips: Iterable[np.ndarray]) -> np.ndarray:
    """The median of every bone's length over all frames of the clips ((T, 21, 3) each)."""
    lengths = [np.linalg.norm(as_positions(c)[:, 1:] - as_positions(c)[:, list(PARENTS[1:])], axis=-1) for c in clips]
    if not lengths:
        raise ValueError("no clips to measure bone lengths on")
    return np.median(np.concatenate(lengths, axis=0), axis=0)


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    ok = n[..., 0] > 1e-6
    return v / np.where(n > 1e-6, n, 1.0), ok


def fit_skeleton(positions: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(T, 21, 3) predicted positions (mm) -> (T, 21, 3) float32 positions whose bone lengths are exactly
    `lengths` (20,) in every frame, the root unchanged (see the module docstring)."""
    p = as_positions(positions)
    lengths = check_lengths(lengths)
    out = np.empty_like(p)
    out[:, 0] = p[:, 0]
    for j in range(1, NUM_JOINTS):
        parent = PARENTS[j]
        u, ok = _unit(p[:, j] - out[:, parent])
        if not ok.all():
            own, ok_own = _unit(p[:, j] - p[:, parent])
            u[~ok] = own[~ok]
            bad = ~ok & ~ok_own
            for t in np.flatnonzero(bad):  # degenerate frames only: the previous frame's direction
                u[t] = u[t - 1] if t > 0 else np.array([0.0, -1.0, 0.0])
        out[:, j] = out[:, parent] + lengths[j - 1] * u
    return out.astype(np.float32)


# The limbs as (upper joint, middle joint, end joint): shoulder-elbow-wrist and hip-knee-ankle.
LIMBS: tuple[tuple[int, int, int], ...] = ((5, 6, 7), (8, 9, 10), (11, 12, 13), (16, 17, 18))


def two_bone_ik(
    top: np.ndarray, middle: np.ndarray, target: np.ndarray, upper: float, lower: float
) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised two-bone IK: (T, 3) top joint, current middle joint (the pole: which way the joint bends) and the
    end joint's target -> (middle, end) with |middle - top| = upper and |end - middle| = lower exactly. The end
    reaches the target when it is within reach; otherwise it lies on the line to the target at the nearest
    reachable distance. The middle joint stays in the plane of top, pole and target."""
    top = np.asarray(top, dtype=np.float64)
    d = np.asarray(target, dtype=np.float64) - top
    dist = np.linalg.norm(d, axis=-1)
    u, ok = _unit(d)
    u[~ok] = np.array([0.0, -1.0, 0.0])
    reach = np.clip(dist, abs(upper - lower) + 1e-6, upper + lower - 1e-6)
    a = (upper**2 - lower**2 + reach**2) / (2.0 * reach)
    h = np.sqrt(np.maximum(upper**2 - a**2, 0.0))
    pole = np.asarray(middle, dtype=np.float64) - top
    w = pole - np.sum(pole * u, axis=-1, keepdims=True) * u
    w, ok_w = _unit(w)
    if not ok_w.all():  # pole on the line to the target: bend towards +z (forward), or +x if that is the line too
        alt = np.cross(u[~ok_w], np.array([1.0, 0.0, 0.0]))
        alt2, ok2 = _unit(alt)
        alt2[~ok2] = _unit(np.cross(u[~ok_w][~ok2], np.array([0.0, 0.0, 1.0])))[0]
        w[~ok_w] = alt2
    mid = top + a[:, None] * u + h[:, None] * w
    end = top + reach[:, None] * u
    return mid, end


ARM_REACH = 0.5  # minimises the squared elbow + wrist error on the bundled model's motions (0: 2049 mm², 1: 2545)
LEG_REACH = 1.0  # ankles exactly where predicted (the feet are what the contact step works on)


def fit_limbs(
    positions: np.ndarray,
    fitted: np.ndarray,
    lengths: np.ndarray,
    arm_reach: float = ARM_REACH,
    leg_reach: float = LEG_REACH,
) -> np.ndarray:
    """Refine a rigid fit limb by limb: move each limb's end joint (wrist, ankle) the share `arm_reach` /
    `leg_reach` of the way from its rigid-fit position to its predicted one (as far as it can reach), bending the
    elbow / knee by two-bone IK (pole: the predicted elbow / knee), and carry the joints below it (the foot) along
    rigidly. Bone lengths stay exact. A model that shortens its limbs (mean regression) gets, with reach 1, its
    wrists where predicted but strongly bent elbows; with reach 0, straight arms whose wrists overshoot."""  # fmt: skip
    p = as_positions(positions)
    out = np.asarray(fitted, dtype=np.float64).copy()
    lengths = check_lengths(lengths)
    for k, (top, mid, end) in enumerate(LIMBS):
        w = arm_reach if k < 2 else leg_reach
        if w <= 0:
            continue
        target = (1.0 - w) * out[:, end] + w * p[:, end]
        new_mid, new_end = two_bone_ik(out[:, top], p[:, mid], target, lengths[mid - 1], lengths[end - 1])
        shift = new_end - out[:, end]
        out[:, mid] = new_mid
        for j in _descendants(end):
            out[:, j] += shift
    return out.astype(np.float32)


def _descendants(joint: int) -> list[int]:
    """The joint and every joint below it, parents first."""
    out = [joint]
    for j in range(joint + 1, NUM_JOINTS):
        if PARENTS[j] in out:
            out.append(j)
    return out
