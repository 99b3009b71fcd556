"""Foot contacts (4 channels, for LA, LF, RA, RF): a foot joint is in contact when it is low and slow.

Thresholds are in this project's units (mm, mm/s), so they do not depend on the frame rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinetext.skeleton import FEET

CONTACT_JOINTS = FEET  # (LA, LF, RA, RF)


@dataclass(frozen=True)
class ContactConfig:
    ankle_height_mm: float = 120.0  # an ankle joint sits ~70-100 mm above the floor when the heel is down
    toe_height_mm: float = 50.0
    max_speed_mm_s: float = 400.0


def foot_contacts(positions: np.ndarray, fps: float, config: ContactConfig = ContactConfig()) -> np.ndarray:
    """(T, 21, 3) mm, floor at y = 0 -> (T, 4) uint8 contact flags for LA, LF, RA, RF."""
    p = np.asarray(positions, dtype=np.float64)
    feet = p[:, list(CONTACT_JOINTS)]  # (T, 4, 3)
    if len(p) > 1:
        v = np.linalg.norm(np.diff(feet, axis=0), axis=-1) * fps
        speed = np.concatenate([v, v[-1:]], axis=0)
    else:
        speed = np.zeros(feet.shape[:2])
    height_limit = np.array([config.ankle_height_mm, config.toe_height_mm] * 2)
    return ((feet[..., 1] < height_limit) & (speed < config.max_speed_mm_s)).astype(np.uint8)
