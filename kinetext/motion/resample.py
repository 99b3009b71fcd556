"""Resampling a motion to the store's frame rate (12.5 Hz by default, the paper's rate).

Exact decimation where the source rate is an integer multiple of the target (KIT 100 Hz -> every 8th frame);
otherwise linear interpolation at the target instants (Bandai 30 fps -> 12.5 Hz). Readers that have joint
rotations (BVH) resample those instead (slerp, see kinetext.io.bvh), which keeps bones rigid.
"""

from __future__ import annotations

import numpy as np

from kinetext.motion.types import Motion

DEFAULT_FPS = 12.5
_RATIO_TOL = 1e-6


def integer_ratio(src_fps: float, dst_fps: float) -> int | None:
    """src/dst when it is a whole number (within 1e-6), else None."""
    if not (src_fps > 0 and dst_fps > 0):
        raise ValueError(f"frame rates must be positive, got {src_fps} -> {dst_fps}")
    r = src_fps / dst_fps
    k = round(r)
    return int(k) if k >= 1 and abs(r - k) < _RATIO_TOL * max(1.0, r) else None


def sample_points(n_src: int, src_fps: float, dst_fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each output frame covering the same span from frame 0: the source frames before/after and the weight
    of the one after, so out = src[i0] * (1 - w) + src[i1] * w."""
    if n_src < 1:
        raise ValueError("cannot resample an empty motion")
    duration = (n_src - 1) / src_fps
    n_out = int(np.floor(duration * dst_fps + 1e-9)) + 1
    t = np.arange(n_out) * (src_fps / dst_fps)  # fractional source frame of each output frame
    i0 = np.minimum(np.floor(t + 1e-9).astype(np.int64), n_src - 1)
    i1 = np.minimum(i0 + 1, n_src - 1)
    w = np.clip(t - i0, 0.0, 1.0)
    return i0, i1, w


def resample_positions(positions: np.ndarray, src_fps: float, dst_fps: float = DEFAULT_FPS) -> np.ndarray:
    """(T, ...) samples at src_fps -> (T', ...) at dst_fps, covering the same time span from frame 0."""
    p = np.asarray(positions)
    if p.shape[0] < 1:
        raise ValueError("cannot resample an empty motion")
    k = integer_ratio(src_fps, dst_fps)
    if k is not None:
        return p[::k].copy()
    i0, i1, w = sample_points(p.shape[0], src_fps, dst_fps)
    w = w.reshape((-1,) + (1,) * (p.ndim - 1))
    out = p[i0] * (1.0 - w) + p[i1] * w
    return out.astype(p.dtype, copy=False)


def resample(motion: Motion, fps: float = DEFAULT_FPS) -> Motion:
    """A Motion at `fps` (the same object's data when the rate already matches)."""
    if abs(motion.fps - fps) < _RATIO_TOL * fps:
        return motion
    out = resample_positions(motion.positions, motion.fps, fps)
    return Motion(out, fps=fps, name=motion.name, meta={**motion.meta, "source_fps": motion.fps})
