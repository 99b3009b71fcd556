"""The paper's pose representation (Section 4.1, after Holden et al. 2016) and its exact inverse.

Per frame 64 float32 channels (docs/design.md section 2):
  [0]      root height (y of joint 0; the floor is y = 0),
  [1:61]   joints 1..20, xyz each, in the character's local frame (root x/z removed, rotated to face +z),
  [61:64]  root trajectory: x and z velocity in the local frame (mm per frame) and rotational velocity
           about y (rad per frame), each from frame t to frame t+1 (the last frame repeats the previous one).

The facing direction comes from the hips and shoulders (left minus right, crossed with up), smoothed over
time with a Gaussian (scipy.ndimage). Written by hand: no library implements this particular encoding.
`from_features` integrates the trajectory back; with the start position and heading of the original clip
(`initial_state`) it reproduces the input to float32 precision.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from kinetext.skeleton import BODY_PARTS, HIPS, NUM_JOINTS, PART_NAMES, SHOULDERS

FEATURE_DIM = 64
ROOT_HEIGHT = 0
LOCAL_JOINTS = slice(1, 61)
TRAJECTORY = slice(61, 64)
FACING_SIGMA_FRAMES = 2.0  # Gaussian sigma of the facing smoothing (0.16 s at 12.5 Hz; Holden: 20 at 120 Hz)


def _check_positions(positions: np.ndarray) -> np.ndarray:
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"positions must be (frames, {NUM_JOINTS}, 3), got {p.shape}")
    if p.shape[0] < 1:
        raise ValueError("positions must have at least one frame")
    return p


def facing_angles(positions: np.ndarray, sigma: float = FACING_SIGMA_FRAMES) -> np.ndarray:
    """(T, 21, 3) -> (T,) heading in radians: the angle about +y from +z to the character's forward.

    Forward is (hips across + shoulders across) x up, with across = left - right (+x is the character's left).
    """
    p = _check_positions(positions)
    across = (p[:, HIPS[0]] - p[:, HIPS[1]]) + (p[:, SHOULDERS[0]] - p[:, SHOULDERS[1]])
    # across x up with up = +y: (ax, ay, az) x (0, 1, 0) = (-az, 0, ax)
    fwd = np.stack([-across[:, 2], across[:, 0]], axis=-1)  # (x, z)
    if sigma > 0 and len(fwd) > 1:
        fwd = gaussian_filter1d(fwd, sigma, axis=0, mode="nearest")
    norm = np.linalg.norm(fwd, axis=-1)
    if np.any(norm < 1e-6):
        t = int(np.argmax(norm < 1e-6))
        raise ValueError(f"frame {t}: hips and shoulders are degenerate, the facing direction is undefined")
    return np.arctan2(fwd[:, 0], fwd[:, 1])


def _rotate_y(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate (T, ..., 3) vectors about +y by angle (T,) radians: the rotation taking +z to (sin a, 0, cos a)."""
    c = np.cos(angle)
    s = np.sin(angle)
    shape = (-1,) + (1,) * (v.ndim - 2)
    c = c.reshape(shape)
    s = s.reshape(shape)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([c * x + s * z, y, -s * x + c * z], axis=-1)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def initial_state(positions: np.ndarray, sigma: float = FACING_SIGMA_FRAMES) -> tuple[tuple[float, float], float]:
    """The (start_xz, start_heading) that makes `from_features(to_features(p), ...)` reproduce p exactly."""
    p = _check_positions(positions)
    heading = facing_angles(p, sigma)
    return (float(p[0, 0, 0]), float(p[0, 0, 2])), float(heading[0])


def to_features(positions: np.ndarray, sigma: float = FACING_SIGMA_FRAMES) -> np.ndarray:
    """(T, 21, 3) global positions in mm (y-up, floor at y = 0) -> (T, 64) float32 features."""
    p = _check_positions(positions)
    n = p.shape[0]
    heading = facing_angles(p, sigma)
    root = p[:, 0]
    rel = p.copy()
    rel[..., 0] -= root[:, None, 0]
    rel[..., 2] -= root[:, None, 2]
    local = _rotate_y(rel, -heading)
    out = np.empty((n, FEATURE_DIM), dtype=np.float64)
    out[:, ROOT_HEIGHT] = p[:, 0, 1]
    out[:, LOCAL_JOINTS] = local[:, 1:].reshape(n, -1)
    if n > 1:
        step = np.diff(root, axis=0)
        step[:, 1] = 0.0
        vel = _rotate_y(step, -heading[:-1])
        rot = _wrap(np.diff(heading))
        out[:-1, 61] = vel[:, 0]
        out[:-1, 62] = vel[:, 2]
        out[:-1, 63] = rot
        out[-1, 61:64] = out[-2, 61:64]
    else:
        out[:, 61:64] = 0.0
    return out.astype(np.float32)


def trajectory(features: np.ndarray, start_xz=(0.0, 0.0), start_heading: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Integrate the trajectory channels: (T, 64) -> root x/z (T, 2) in mm and heading (T,) in radians."""
    f = np.asarray(features, dtype=np.float64)
    if f.ndim != 2 or f.shape[1] != FEATURE_DIM:
        raise ValueError(f"features must be (frames, {FEATURE_DIM}), got {f.shape}")
    n = f.shape[0]
    heading = np.empty(n)
    heading[0] = start_heading
    heading[1:] = start_heading + np.cumsum(f[:-1, 63])
    vel = np.zeros((n, 3))
    vel[:, 0] = f[:, 61]
    vel[:, 2] = f[:, 62]
    step = _rotate_y(vel, heading)[:-1]
    xz = np.empty((n, 2))
    xz[0] = start_xz
    xz[1:] = np.asarray(start_xz, dtype=np.float64) + np.cumsum(step[:, [0, 2]], axis=0)
    return xz, heading


def from_features(features: np.ndarray, start_xz=(0.0, 0.0), start_heading: float = 0.0) -> np.ndarray:
    """(T, 64) features -> (T, 21, 3) float32 global positions in mm: the exact inverse of `to_features`."""
    f = np.asarray(features, dtype=np.float64)
    xz, heading = trajectory(f, start_xz, start_heading)
    n = f.shape[0]
    local = np.zeros((n, NUM_JOINTS, 3))
    local[:, 1:] = f[:, LOCAL_JOINTS].reshape(n, NUM_JOINTS - 1, 3)
    out = _rotate_y(local, heading)
    out[:, 0, 1] = f[:, ROOT_HEIGHT]
    out[..., 0] += xz[:, None, 0]
    out[..., 2] += xz[:, None, 1]
    return out.astype(np.float32)


def joint_channels(joint: int) -> list[int]:
    """Feature channels holding a joint: joint 0 -> [root height]; joint j > 0 -> its 3 local coordinates."""
    if not 0 <= joint < NUM_JOINTS:
        raise ValueError(f"joint index must be in 0..{NUM_JOINTS - 1}, got {joint}")
    if joint == 0:
        return [ROOT_HEIGHT]
    base = 1 + 3 * (joint - 1)
    return [base, base + 1, base + 2]


def part_channels() -> dict[str, np.ndarray]:
    """Body part name -> sorted feature channel indices; the trunk also owns root height and the trajectory.

    Every channel belongs to exactly one part."""
    out: dict[str, np.ndarray] = {}
    for name in PART_NAMES:
        ch = [c for j in BODY_PARTS[name] for c in joint_channels(j)]
        if name == "trunk":
            ch += list(range(TRAJECTORY.start, TRAJECTORY.stop))
        out[name] = np.array(sorted(ch), dtype=np.int64)
    return out


def floor_offset(positions: np.ndarray, feet: tuple[int, ...] | None = None) -> float:
    """Height of the floor under a clip: the lowest foot joint over the clip (mm)."""
    from kinetext.skeleton import FEET

    p = np.asarray(positions)
    idx = list(FEET if feet is None else feet)
    return float(np.min(p[:, idx, 1]))


def put_on_floor(positions: np.ndarray) -> np.ndarray:
    """Shift a clip vertically so its lowest foot joint touches y = 0 (the representation's floor)."""
    p = np.array(positions, dtype=np.float32, copy=True)
    p[..., 1] -= floor_offset(p)
    return p
