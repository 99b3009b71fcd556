"""Planted feet: detect when a foot is on the floor and keep it where it landed, with rigid legs.

- Contacts (`detect_contacts`), per foot (left, right), from the motion itself: the foot's lowest joint of the ball
  and toe (LMrot/LF, RMrot/RF) is low and its horizontal speed (the mean of ball and toe, central differences) is
  small, with hysteresis: a contact starts where the foot is below `on_height_mm` and slower than `on_speed_mm_s`,
  and lasts while it stays below `off_height_mm` and slower than `off_speed_mm_s`; contacts shorter than
  `min_frames` are dropped. (The model does not predict the store's contact channels, so they are not available at
  generation time.) Vectorised: runs of the loose condition that hold a frame of the strict one.
- Locking (`plant_feet`): during a contact the foot (ankle, ball, toe) is translated horizontally so that the
  mean of ball and toe stays where it was at the contact's first frame; after the contact the offset decays
  linearly to zero over `release_s`, so the foot glides back to the predicted path instead of jumping. A contact
  that starts inside such a release starts from where the foot is shown. The knee follows by two-bone IK from the
  hip (pole: the current knee), so thigh and shin keep their lengths; where the pinned ankle is out of the leg's
  reach, the ankle stops at full reach on the line to it (the foot slides there rather than the leg stretching).
  Heights are not changed. Cost: a short loop over contacts (a handful per clip), array operations otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinetext.motion.skeleton_fit import as_positions, check_lengths, two_bone_ik

# hip, knee, ankle, ball of foot, toe per side
LEGS: tuple[tuple[int, int, int, int, int], ...] = ((11, 12, 13, 14, 15), (16, 17, 18, 19, 20))


@dataclass(frozen=True)
class FootLockConfig:
    on_height_mm: float = 40.0
    off_height_mm: float = 70.0
    on_speed_mm_s: float = 600.0
    off_speed_mm_s: float = 1000.0
    min_frames: int = 2
    release_s: float = 0.25
    max_offset_mm: float = 250.0  # a held foot this far behind the predicted one takes a step
    swing_s: float = 0.32
    lift_mm: float = 60.0


def _foot_point(p: np.ndarray, side: int) -> np.ndarray:
    _, _, _, ball, toe = LEGS[side]
    return 0.5 * (p[:, ball, [0, 2]] + p[:, toe, [0, 2]])


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of every run of True."""
    m = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(m[1:] != m[:-1])
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def detect_contacts(positions: np.ndarray, fps: float, config: FootLockConfig = FootLockConfig()) -> np.ndarray:
    """(T, 21, 3) mm, floor at y = 0 -> (T, 2) bool: is the left / right foot planted (module docstring)."""
    p = as_positions(positions)
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps}")
    out = np.zeros((len(p), 2), dtype=bool)
    for side, (_, _, _, ball, toe) in enumerate(LEGS):
        low = np.minimum(p[:, ball, 1], p[:, toe, 1])
        xz = _foot_point(p, side)
        speed = np.linalg.norm(np.gradient(xz, axis=0), axis=-1) * fps if len(p) > 1 else np.zeros(len(p))
        keep = (low < config.off_height_mm) & (speed < config.off_speed_mm_s)
        strict = keep & (low < config.on_height_mm) & (speed < config.on_speed_mm_s)
        run = np.cumsum(~keep)  # frames of one run of `keep` share an id
        seeded = np.bincount(run[strict], minlength=int(run.max()) + 1) > 0
        contact = keep & seeded[run]
        if config.min_frames > 1:
            sizes = np.bincount(run[contact], minlength=int(run.max()) + 1)
            contact &= sizes[run] >= config.min_frames
        out[:, side] = contact
    return out


def plant_offsets(
    point: np.ndarray, contact: np.ndarray, release: int, max_offset: float = np.inf, swing: int = 4, lift: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(T, 2) foot point on the floor, (T,) contacts -> ((T, 2) horizontal offsets, (T,) lift in mm).

    The offsets hold the point still during each contact and fade out over `release` frames after it. Where a held
    foot falls more than `max_offset` behind the predicted one (a model whose feet glide with the body instead of
    stepping), the foot takes a step: over `swing` frames it moves (smoothstep) to half `max_offset` ahead of the
    predicted point along its direction of travel, raised by up to `lift` (a sine arc), and is held there."""
    point = np.asarray(point, dtype=np.float64)
    delta = np.zeros_like(point)
    up = np.zeros(len(point))
    t = len(point)
    for a, b in _runs(contact):
        start = a
        while start < b:
            target = point[start] + delta[start]
            held = target - point[start:b]
            far = np.flatnonzero(np.linalg.norm(held, axis=-1) > max_offset)
            if not far.size or start + far[0] + swing >= b:
                delta[start:b] = held
                break
            s = start + int(far[0])  # the first frame too far behind: the swing starts here
            delta[start:s] = held[: s - start]
            land = s + swing
            heading = point[land] - point[land - 1]
            norm = float(np.linalg.norm(heading))
            ahead = heading / norm * (0.5 * max_offset) if norm > 1e-3 else np.zeros(2)
            k = np.arange(1, swing + 1) / (swing + 1.0)
            w = (k * k * (3.0 - 2.0 * k))[:, None]
            prev = delta[s - 1] if s > 0 else np.zeros(2)
            delta[s:land] = (1.0 - w) * prev + w * ahead
            up[s:land] = lift * np.sin(np.pi * k)
            delta[land] = ahead
            start = land
        n = min(release, t - b)
        if n > 0:
            r = 1.0 - np.arange(1, n + 1) / (release + 1.0)
            delta[b : b + n] = delta[b - 1] * r[:, None]
    return delta, up


def plant_feet(
    positions: np.ndarray,
    lengths: np.ndarray,
    fps: float,
    contacts: np.ndarray | None = None,
    config: FootLockConfig = FootLockConfig(),
) -> np.ndarray:
    """Rigid positions (T, 21, 3) with bone `lengths` (20,) -> float32 positions whose planted feet stay put
    (module docstring). `contacts` (T, 2) bool overrides the detection."""
    p = as_positions(positions)
    lengths = check_lengths(lengths)
    c = detect_contacts(p, fps, config) if contacts is None else np.asarray(contacts, dtype=bool)
    if c.shape != (len(p), 2):
        raise ValueError(f"contacts must be ({len(p)}, 2), got {c.shape}")
    out = p.copy()
    release = max(0, int(round(config.release_s * fps)))
    swing = max(1, int(round(config.swing_s * fps)))
    for side, (hip, knee, ankle, ball, toe) in enumerate(LEGS):
        if not c[:, side].any():
            continue
        delta, up = plant_offsets(
            _foot_point(p, side), c[:, side], release, config.max_offset_mm, swing, config.lift_mm
        )
        active = np.any(delta != 0.0, axis=1) | (up != 0.0)
        if not active.any():
            continue
        target = p[active, ankle].copy()
        target[:, [0, 2]] += delta[active]
        target[:, 1] += up[active]
        mid, end = two_bone_ik(p[active, hip], p[active, knee], target, lengths[knee - 1], lengths[ankle - 1])
        shift = end - p[active, ankle]
        out[active, knee] = mid
        for j in (ankle, ball, toe):
            out[active, j] = p[active, j] + shift
    return out.astype(np.float32)
