"""Looping a cyclic action (walk, run, wave): `--loop` cuts the motion where it comes back to its first pose and
blends the end into the start, so that played in a loop (with the root's travel carried on, as a game engine's
root motion does) the last frame steps into the first like any two neighbouring frames.

- Poses are compared in the body's own frame (`local_pose`: the root's ground position and the hips' heading
  taken out, the height kept). The cycle's end `e` is the frame in the second half of the motion, at least
  `min_cycle_s` in, whose local pose and local joint velocities are nearest the first frame's.
- Blend: over the last `blend_s` before e, every joint's local rotation (`kinetext.motion.pose`, rig kinetext) is
  turned by a growing share w (smoothstep 0 -> 1) of the rotation that takes its rotation at e to its rotation at
  frame 0, and so is the pelvis's tilt (not its heading); the root height moves by w times its difference. At e the
  pose is frame 0's, so frames 0 .. e-1 loop: the seam step e-1 -> 0 is the motion's own step e-1 -> e, changed
  by the blend. The motion is moved by what the blend changes in the rigid body (forward kinematics of the blended
  rotations minus that of the motion's own), so rigid bones keep their lengths, a motion whose bones change length
  (`--no-fit`, or a capture's neck-to-shoulder) keeps those changes, and frames before the window are untouched.
  The ground path is the motion's. A foot that stands still in the source inside the window is held where it
  landed (`resample.pin_feet`); one whose contact lasts to the cycle's end glides with the blend to where the
  closing pose puts it.
- `seam_jump` measures a loop: the largest joint move (mm) between the local poses of the last and the first
  frame; `step_jumps` the same between neighbouring frames, for comparison with a captured cycle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from kinetext.motion.pose import KIT_RIG, Pose, solve
from kinetext.skeleton import JOINT_INDEX, KIT


@dataclass(frozen=True)
class LoopConfig:
    min_cycle_s: float = 0.8
    blend_s: float = 0.4
    velocity_weight: float = 1.0  # how much a velocity mismatch (mm per frame) counts against a pose mismatch (mm)


def headings(positions: np.ndarray) -> np.ndarray:
    """(T, 21, 3) -> (T,) the angle about +y from +z to the hips' forward ((LH - RH) x up)."""
    p = np.asarray(positions, dtype=np.float64)
    across = p[:, JOINT_INDEX["LH"]] - p[:, JOINT_INDEX["RH"]]
    # forward = across x up = (-across_z, 0, across_x)
    return np.arctan2(-across[:, 2], across[:, 0])


def local_pose(positions: np.ndarray) -> np.ndarray:
    """(T, 21, 3) -> (T, 21, 3): every frame relative to its root's ground position, turned to face +z."""
    p = np.asarray(positions, dtype=np.float64)
    rel = p.copy()
    rel[..., 0] -= p[:, :1, 0]
    rel[..., 2] -= p[:, :1, 2]
    h = headings(p)
    c, s = np.cos(-h)[:, None], np.sin(-h)[:, None]
    x, z = rel[..., 0].copy(), rel[..., 2].copy()
    rel[..., 0] = c * x + s * z
    rel[..., 2] = -s * x + c * z
    return rel


def step_jumps(positions: np.ndarray) -> np.ndarray:
    """(T, 21, 3) -> (T-1,): the largest joint move (mm) between the local poses of neighbouring frames."""
    loc = local_pose(positions)
    return np.linalg.norm(np.diff(loc, axis=0), axis=-1).max(axis=-1)


def seam_jump(positions: np.ndarray) -> float:
    """The largest joint move (mm) from the last frame's local pose to the first's: the step a loop plays."""
    loc = local_pose(positions)
    return float(np.linalg.norm(loc[0] - loc[-1], axis=-1).max())


def cycle_end(positions: np.ndarray, fps: float, config: LoopConfig = LoopConfig()) -> int:
    """The frame e that comes back nearest to frame 0 (module docstring)."""
    p = np.asarray(positions, dtype=np.float64)
    lo = max(2, int(np.ceil(config.min_cycle_s * fps)), (len(p) + 1) // 2)
    if len(p) - 1 < lo:
        raise ValueError(
            f"--loop: the motion is {len(p)} frames ({(len(p) - 1) / fps:.2f} s at {fps:g} fps); a loop needs at "
            f"least {max(2 * lo - 1, lo + 1)} frames (two cycles of {config.min_cycle_s:g} s to choose from)"
        )
    loc = local_pose(p)
    vel = np.gradient(loc, axis=0)
    cand = np.arange(lo, len(p))
    pose_err = np.linalg.norm(loc[cand] - loc[0], axis=-1).mean(axis=-1)
    vel_err = np.linalg.norm(vel[cand] - vel[0], axis=-1).mean(axis=-1)
    return int(cand[np.argmin(pose_err + config.velocity_weight * vel_err)])


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _yaw(angle: np.ndarray) -> np.ndarray:
    return Rotation.from_euler("y", np.asarray(angle)[:, None]).as_matrix()


def make_loop(positions: np.ndarray, fps: float, config: LoopConfig = LoopConfig(), closed: bool = False) -> np.ndarray:
    """(T, 21, 3) mm -> (e, 21, 3) float32 frames that loop (module docstring); with `closed`, e + 1 frames, the
    last being the closing pose (frame 0's pose where the cycle ends) for periodic resampling."""
    p = np.asarray(positions, dtype=np.float64)
    e = cycle_end(p, fps, config)
    n = max(1, min(int(round(config.blend_s * fps)), e // 2))
    w = _smoothstep((np.arange(e + 1) - (e - n)) / n)  # 0 before the window, 1 at e
    out = _plant_in_window(_blend_rotations(p[: e + 1], w), p[: e + 1], w, e - n, fade=max(1, round(0.1 * fps)))
    return (out if closed else out[:e]).astype(np.float32)


def _blend_rotations(p: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The motion moved by what the blend changes in the rigid body: p + FK(blended) - FK(as is). For a rigid motion
    that is FK(blended); for one whose bones change length the changes are kept where the blend does nothing."""
    pose = solve(KIT_RIG, p)
    local = pose.local.copy()
    e = len(p) - 1
    h = headings(p)
    tilt = np.einsum("tji,tjk->tik", _yaw(h), local[:, 0])  # Ry(h)^T @ R_root
    for j in range(local.shape[1]):
        cur = tilt if j == 0 else local[:, j]
        delta = Rotation.from_matrix(cur[0] @ cur[e].T).as_rotvec()
        step = Rotation.from_rotvec(w[:, None] * delta[None]).as_matrix()
        blended = step @ cur
        local[:, j] = _yaw(h) @ blended if j == 0 else blended
    root = pose.root.copy()
    root[:, 1] -= w * (root[e, 1] - root[0, 1])
    moved = Pose(KIT_RIG, root, local, pose.offsets).kit_positions() - pose.kit_positions()
    return p + moved


def _plant_in_window(out: np.ndarray, src: np.ndarray, w: np.ndarray, start: int, fade: int) -> np.ndarray:
    """Feet that stand still in the source inside the blend window stand still in the loop too (`resample.pin_feet`)
    where they are at the contact's first frame; a contact that lasts to the cycle's end instead glides, with the
    blend's share w, to where the closing pose puts the foot, so the seam is unchanged."""
    from kinetext.motion.resample import foot_points, pin_feet, still_feet

    still = still_feet(src)
    contact = np.zeros((len(src), 2), dtype=bool)
    contact[:-1] |= still
    contact[1:] |= still
    contact[:start] = False
    point = foot_points(out)
    targets = point.copy()
    for side in range(2):
        m = np.concatenate([[False], contact[:, side], [False]])
        edges = np.flatnonzero(m[1:] != m[:-1])
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            first, last = point[a, side], point[b - 1, side]
            if b < len(src):  # held where it landed
                targets[a:b, side] = first
            else:  # to the closing pose's place, as the blend goes
                share = (w[a:b] - w[a]) / max(1.0 - w[a], 1e-9)
                targets[a:b, side] = first + share[:, None] * (last - first)
    lengths = np.median(KIT.bone_lengths(src), axis=0)
    return pin_feet(out, contact, targets, lengths, fade)
