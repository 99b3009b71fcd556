"""Synthetic KIT-skeleton motions with known geometry, shared by the motion-pipeline tests."""

from __future__ import annotations

import numpy as np

from kinetext.skeleton import JOINT_INDEX


def t_pose() -> np.ndarray:
    """A standing body facing +z (+x is its left), mm, feet on the floor."""
    p = np.zeros((21, 3))
    coords = {
        "root": (0, 950, 0), "BP": (0, 1050, 0), "BT": (0, 1250, 0), "BLN": (0, 1450, 0), "BUN": (0, 1600, 0),
        "LS": (180, 1420, 0), "LE": (450, 1420, 0), "LW": (700, 1420, 0),
        "RS": (-180, 1420, 0), "RE": (-450, 1420, 0), "RW": (-700, 1420, 0),
        "LH": (100, 920, 0), "LK": (100, 500, 0), "LA": (100, 80, 0), "LMrot": (100, 20, 120), "LF": (100, 10, 180),
        "RH": (-100, 920, 0), "RK": (-100, 500, 0), "RA": (-100, 80, 0), "RMrot": (-100, 20, 120),
        "RF": (-100, 10, 180),
    }  # fmt: skip
    for name, xyz in coords.items():
        p[JOINT_INDEX[name]] = xyz
    return p


def yaw(p: np.ndarray, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    r = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return p @ r.T


def walking_turning(frames: int = 60) -> np.ndarray:
    """The T-pose walking along a curve while turning, with some arm swing."""
    base = t_pose()
    out = []
    for t in range(frames):
        p = base.copy()
        a = 0.3 * np.sin(t / 5)  # the left arm swings about the shoulder (rigidly)
        rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        arm = [JOINT_INDEX["LE"], JOINT_INDEX["LW"]]
        p[arm] = (p[arm] - p[JOINT_INDEX["LS"]]) @ rz.T + p[JOINT_INDEX["LS"]]
        heading = 0.03 * t
        p = yaw(p, heading)
        p[:, 0] += 1000 * np.sin(heading)
        p[:, 2] += 30 * t
        out.append(p)
    return np.array(out, dtype=np.float32)
