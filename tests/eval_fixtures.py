"""Synthetic motions with sentences for the evaluation tests: six actions at two speeds, as global positions."""

from __future__ import annotations

import numpy as np

from kinetext.skeleton import JOINT_INDEX, NUM_JOINTS

# a standing rest pose (mm, y-up, facing +z, +x = the character's left)
REST = np.array(
    [
        [0, 1000, 0], [0, 1100, 0], [0, 1300, 0], [0, 1450, 0], [0, 1600, 0],
        [170, 1420, 0], [200, 1150, 0], [210, 900, 0],
        [-170, 1420, 0], [-200, 1150, 0], [-210, 900, 0],
        [100, 950, 0], [100, 520, 0], [100, 80, 0], [100, 30, 120], [100, 20, 200],
        [-100, 950, 0], [-100, 520, 0], [-100, 80, 0], [-100, 30, 120], [-100, 20, 200],
    ],
    dtype=np.float64,
)  # fmt: skip
ACTIONS = ("walks", "squats", "raises left", "raises right", "waves", "turns")
SPEEDS = ("slowly", "quickly")


def motion(action: str, speed: str, frames: int, rng: np.random.Generator) -> np.ndarray:
    t = np.arange(frames, dtype=np.float64)
    w = (0.15 if speed == "slowly" else 0.45) * (1 + 0.1 * rng.standard_normal())
    p = np.repeat(REST[None], frames, axis=0) + rng.normal(0, 3, size=(frames, NUM_JOINTS, 3))
    if action == "walks":
        p[:, :, 2] += t[:, None] * 60 * w
        p[:, 12:16, 2] += 150 * np.sin(w * t)[:, None]
        p[:, 17:21, 2] -= 150 * np.sin(w * t)[:, None]
    elif action == "squats":
        p[:, :12, 1] -= 200 * (1 - np.cos(w * t))[:, None]
        p[:, 16:17, 1] -= 200 * (1 - np.cos(w * t))[:, None]
    elif action in ("raises left", "raises right"):
        arm = [JOINT_INDEX[j] for j in (("LE", "LW") if action == "raises left" else ("RE", "RW"))]
        lift = 600 * (0.5 - 0.5 * np.cos(w * t))
        p[:, arm[0], 1] += lift / 2
        p[:, arm[1], 1] += lift
    elif action == "waves":
        p[:, [7, 10], 0] += 250 * np.sin(2 * w * t)[:, None]
        p[:, [7, 10], 1] += 500
    elif action == "turns":
        a = w * t * 0.5
        x, z = p[..., 0].copy(), p[..., 2].copy()
        p[..., 0] = np.cos(a)[:, None] * x + np.sin(a)[:, None] * z
        p[..., 2] = -np.sin(a)[:, None] * x + np.cos(a)[:, None] * z
    return p.astype(np.float32)


def dataset(n: int, seed: int) -> tuple[list[str], list[np.ndarray]]:
    rng = np.random.default_rng(seed)
    sentences, motions = [], []
    for _ in range(n):
        a, s = ACTIONS[rng.integers(len(ACTIONS))], SPEEDS[rng.integers(len(SPEEDS))]
        sentences.append(f"a person {a} {s}")
        motions.append(motion(a, s, int(rng.integers(24, 48)), rng))
    return sentences, motions
