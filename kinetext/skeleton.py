"""The canonical 21-joint KIT-ML skeleton: the only place joint indices are written down.

Every reader maps its source onto this skeleton; every model, metric and renderer asks this module for
joint names, parents, the paper's five body parts and the upper/lower split of the two streams.
Coordinates are y-up, millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "root",  # 0 pelvis centre
    "BP",  # 1 lower back
    "BT",  # 2 thorax
    "BLN",  # 3 lower neck
    "BUN",  # 4 upper neck / head
    "LS",  # 5 left shoulder
    "LE",  # 6 left elbow
    "LW",  # 7 left wrist
    "RS",  # 8 right shoulder
    "RE",  # 9 right elbow
    "RW",  # 10 right wrist
    "LH",  # 11 left hip
    "LK",  # 12 left knee
    "LA",  # 13 left ankle
    "LMrot",  # 14 left ball of foot
    "LF",  # 15 left toe tip
    "RH",  # 16 right hip
    "RK",  # 17 right knee
    "RA",  # 18 right ankle
    "RMrot",  # 19 right ball of foot
    "RF",  # 20 right toe tip
)
NUM_JOINTS = len(JOINT_NAMES)
PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 3, 3, 5, 6, 3, 8, 9, 0, 11, 12, 13, 14, 0, 16, 17, 18, 19)
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}

# The paper's five body parts (Du et al. 2015), as joint indices.
BODY_PARTS: dict[str, tuple[int, ...]] = {
    "trunk": (0, 1, 2, 3, 4),
    "left_arm": (5, 6, 7),
    "right_arm": (8, 9, 10),
    "left_leg": (11, 12, 13, 14, 15),
    "right_leg": (16, 17, 18, 19, 20),
}
PART_NAMES: tuple[str, ...] = ("trunk", "left_arm", "right_arm", "left_leg", "right_leg")
# The two streams: arms (with the trunk) make the upper body, legs (with the trunk) the lower body.
UPPER_PARTS: tuple[str, ...] = ("left_arm", "right_arm")
LOWER_PARTS: tuple[str, ...] = ("left_leg", "right_leg")

# Joints used by the representation to estimate the facing direction.
HIPS = (JOINT_INDEX["LH"], JOINT_INDEX["RH"])
SHOULDERS = (JOINT_INDEX["LS"], JOINT_INDEX["RS"])
FEET = (JOINT_INDEX["LA"], JOINT_INDEX["LF"], JOINT_INDEX["RA"], JOINT_INDEX["RF"])
LEFT_RIGHT_PAIRS: tuple[tuple[int, int], ...] = (
    (5, 8),
    (6, 9),
    (7, 10),
    (11, 16),
    (12, 17),
    (13, 18),
    (14, 19),
    (15, 20),
)

# Rows of the paper's appendix tables (APE / AVE), as the joints averaged in each row. The official code computes
# one value per joint (BP = "pelvis", BT = "torso", BLN/BUN = lower/upper neck, ..., LF/RF = "foot") and the
# paper reports 10 joint rows; these rows partition all 21 joints (knees and balls of the feet go with the
# feet). docs/evaluation.md gives the reasoning. "Trajectory" is the root's ground-plane (x/z) trajectory, not a
# joint: the metrics handle it.
TABLE_ROWS: dict[str, tuple[int, ...]] = {
    "Root": (0,),
    "Torso": (2,),
    "Pelvis": (1,),
    "Neck": (3, 4),
    "Left Arm": (5, 6, 7),
    "Right Arm": (8, 9, 10),
    "Left Hip": (11,),
    "Right Hip": (16,),
    "Left Foot": (12, 13, 14, 15),
    "Right Foot": (17, 18, 19, 20),
}


@dataclass(frozen=True)
class Skeleton:
    """Names and topology; an object so that functions can take 'a skeleton' rather than globals."""

    names: tuple[str, ...] = JOINT_NAMES
    parents: tuple[int, ...] = PARENTS

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def bone_lengths(self, positions: np.ndarray) -> np.ndarray:
        """(..., J, 3) positions -> (..., J-1) lengths of the bones to each non-root joint."""
        child = np.arange(1, self.num_joints)
        parent = np.asarray(self.parents[1:])
        return np.linalg.norm(positions[..., child, :] - positions[..., parent, :], axis=-1)


KIT = Skeleton()
