"""The body fit generation ends on: predicted positions -> one rigid body (fixed bone lengths), planted feet.

`fit_motion(positions, lengths, fps, FitConfig())` runs, in order: `skeleton_fit.fit_skeleton` (every bone at its
fixed length, root-outward), `skeleton_fit.fit_limbs` (wrists half-way, ankles all the way back towards their
predicted positions by two-bone IK) and `foot_lock.plant_feet` (contacts detected on the rigid motion, planted feet
held, knees by IK). Every step keeps the bone lengths exact, so the result has the same bones in every frame and
every file written from it (.npy, .json, .bvh, .mp4/.gif, .html) shows the same motion.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kinetext.motion.foot_lock import FootLockConfig, plant_feet
from kinetext.motion.skeleton_fit import ARM_REACH, LEG_REACH, fit_limbs, fit_skeleton


@dataclass(frozen=True)
class FitConfig:
    limbs: bool = True
    arm_reach: float = ARM_REACH
    leg_reach: float = LEG_REACH
    feet: bool = True
    foot_lock: FootLockConfig = field(default_factory=FootLockConfig)


def fit_motion(positions: np.ndarray, lengths: np.ndarray, fps: float, config: FitConfig = FitConfig()) -> np.ndarray:
    """(T, 21, 3) predicted positions (mm, y-up) -> (T, 21, 3) float32 positions of a rigid body with bone
    `lengths` (20,), feet planted (module docstring)."""
    out = fit_skeleton(positions, lengths)
    if config.limbs:
        out = fit_limbs(positions, out, lengths, config.arm_reach, config.leg_reach)
    if config.feet:
        out = plant_feet(out, lengths, fps, config=config.foot_lock)
    return out
