"""Compositions of real clips: one after another (sequential) and upper over lower body (superimposed).

Sequential: each next clip is turned about y and moved on the ground so that its first frame stands where the
previous clip's last frame stood, facing the same way (facing averaged over 1 s, so gait sway does not decide it);
over `transition_frames` the local pose (joints relative to the root's ground point, in the frame's own facing)
and the residual facing offset are blended linearly from the previous clip's last frame into the new clip.
Superimposed: per frame, the arm joints of the hand-action clip are taken relative to its lower neck (the arms'
attachment joint) in a chest frame (y along the spine BP->BLN, z the facing), and put onto the locomotion clip's
lower neck in its own chest frame; everything else comes from the locomotion clip.
Hand-written: rigid ground-plane alignment and per-frame frame changes are a few numpy lines on this skeleton.
"""

from __future__ import annotations

import numpy as np

from kinetext.data.corpus.measure import end_headings, headings
from kinetext.skeleton import BODY_PARTS, JOINT_INDEX

# Seam tolerances (tested): the root's step and the facing's step across a seam exceed the largest step of the
# 3 frames either side by at most this much (measured on the full corpus: 34 mm and 6.4 deg at worst).
SEAM_ROOT_TOL_MM = 50.0
SEAM_HEADING_TOL_DEG = 10.0

ROOT = JOINT_INDEX["root"]
ARM_JOINTS = BODY_PARTS["left_arm"] + BODY_PARTS["right_arm"]
NECK = JOINT_INDEX["BLN"]
SPINE = JOINT_INDEX["BP"]


def rotate_about_y(positions: np.ndarray, angle: float | np.ndarray, pivot_xz: np.ndarray) -> np.ndarray:
    """Rotate (T, J, 3) positions about the vertical axis through `pivot_xz` by `angle` (radians, positive turns
    +z towards +x, i.e. towards the character's left). `angle` may be per frame (T,)."""
    p = np.asarray(positions, dtype=np.float64).copy()
    a = np.broadcast_to(np.asarray(angle, dtype=np.float64), (p.shape[0],))[:, None]
    pivot = np.asarray(pivot_xz, dtype=np.float64).reshape(-1, 2)
    x = p[:, :, 0] - pivot[:, 0:1]
    z = p[:, :, 2] - pivot[:, 1:2]
    s, c = np.sin(a), np.cos(a)
    p[:, :, 0] = c * x + s * z + pivot[:, 0:1]
    p[:, :, 2] = -s * x + c * z + pivot[:, 1:2]
    return p


def _local_pose(p: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Joints relative to the root's ground point, turned so each frame faces +z (root height kept)."""
    rel = p.copy()
    rel[:, :, 0] -= p[:, ROOT : ROOT + 1, 0]
    rel[:, :, 2] -= p[:, ROOT : ROOT + 1, 2]
    return rotate_about_y(rel, -h, np.zeros(2))


def _place(local: np.ndarray, h: np.ndarray, root_xz: np.ndarray) -> np.ndarray:
    out = rotate_about_y(local, h, np.zeros(2))
    out[:, :, 0] += root_xz[:, None, 0]
    out[:, :, 2] += root_xz[:, None, 1]
    return out


def append_clip(prev: np.ndarray, nxt: np.ndarray, fps: float, transition_frames: int) -> np.ndarray:
    """`prev` followed by `nxt` aligned to its end; returns (len(prev) - 1 + len(nxt), 21, 3).

    The previous clip's last frame is replaced by the aligned first frame of `nxt` (they stand at the same
    place), so the root never stands still for a frame at the seam."""
    a = np.asarray(prev, dtype=np.float64)
    b = np.asarray(nxt, dtype=np.float64)
    if len(a) < 2 or len(b) < 2:
        raise ValueError(f"clips to append need at least 2 frames each, got {len(a)} and {len(b)}")
    _, a_end = end_headings(a, fps)
    b_start, _ = end_headings(b, fps)
    turn = a_end - b_start
    b = rotate_about_y(b, turn, b[0, ROOT, [0, 2]])
    b[:, :, 0] += a[-1, ROOT, 0] - b[0, ROOT, 0]
    b[:, :, 2] += a[-1, ROOT, 2] - b[0, ROOT, 2]
    k = min(int(transition_frames), len(b) - 1)
    if k > 0:
        ha = headings(a)
        hb = headings(b)
        # keep hb on the same unwrapped branch as ha
        hb = hb + 2 * np.pi * np.round((ha[-1] - hb[0]) / (2 * np.pi))
        delta = ha[-1] - hb[0]
        w = (np.arange(1, k + 1) / (k + 1))[:, None, None]
        last_local = _local_pose(a[-1:], ha[-1:])
        local_b = _local_pose(b[:k], hb[:k])
        blended = (1 - w) * last_local + w * local_b
        head = hb[:k] + (1 - w[:, 0, 0]) * delta
        b[:k] = _place(blended, head, b[:k, ROOT][:, [0, 2]])
    return np.concatenate([a[:-1], b], axis=0)


def sequential(clips: list[np.ndarray], fps: float, transition_frames: int) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Play clips one after another. Returns (T, 21, 3) float32 and each clip's [start, end) frame range."""
    if len(clips) < 2:
        raise ValueError(f"a sequential composition needs at least 2 clips, got {len(clips)}")
    out = np.asarray(clips[0], dtype=np.float64)
    bounds = [(0, len(out))]
    for c in clips[1:]:
        start = len(out) - 1
        out = append_clip(out, c, fps, transition_frames)
        bounds[-1] = (bounds[-1][0], start)
        bounds.append((start, len(out)))
    return out.astype(np.float32), bounds


def _chest_frames(p: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotations whose columns are the chest's x (left), y (up the spine), z (facing) axes."""
    y = p[:, NECK] - p[:, SPINE]
    y /= np.maximum(np.linalg.norm(y, axis=-1, keepdims=True), 1e-9)
    h = headings(p)
    f = np.stack([np.sin(h), np.zeros_like(h), np.cos(h)], axis=-1)
    z = f - (f * y).sum(-1, keepdims=True) * y
    z /= np.maximum(np.linalg.norm(z, axis=-1, keepdims=True), 1e-9)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def center_crop(positions: np.ndarray, frames: int) -> np.ndarray:
    start = (len(positions) - frames) // 2
    return positions[start : start + frames]


def superimpose(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Arms of `upper` (a hand action) over everything else of `lower` (a locomotion clip), frame by frame.
    The longer clip is cropped about its middle to the shorter one's length. Returns (T, 21, 3) float32."""
    lo = np.asarray(lower, dtype=np.float64)
    up = np.asarray(upper, dtype=np.float64)
    t = min(len(lo), len(up))
    if t < 2:
        raise ValueError(f"clips to superimpose need at least 2 frames, got {len(lo)} and {len(up)}")
    lo, up = center_crop(lo, t), center_crop(up, t)
    r_lo, r_up = _chest_frames(lo), _chest_frames(up)
    arms = list(ARM_JOINTS)
    off = np.einsum("tji,tkj->tki", r_up, up[:, arms] - up[:, NECK : NECK + 1])  # R_up^T (p - neck)
    out = lo.copy()
    out[:, arms] = lo[:, NECK : NECK + 1] + np.einsum("tij,tkj->tki", r_lo, off)
    return out.astype(np.float32)
