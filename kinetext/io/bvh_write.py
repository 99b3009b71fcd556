"""BVH export: (T, 21, 3) global positions in mm, y-up -> a BVH with fixed bone lengths and solved rotations, on
one of the rigs of `kinetext.io.target_rigs` (`kinetext` by default, `mixamo`, `smpl`).

The file (read it back with `read_bvh(path, rig=NAME)`):
- Units are the rig's (kinetext and mixamo centimetres: Blender imports with Scale 0.01 to get metres; smpl
  metres), y-up, the character faces +z, +x is its left. Frame Time is 1 / fps of the motion. Rotation order ZXY
  for every joint (CHANNELS ... Zrotation Xrotation Yrotation, intrinsic, degrees): its gimbal lock is at +-90
  degrees of pitch, which a standing body reaches far less often than the +-90 degrees of yaw that would lock a
  ZYX order. Only the root has position channels.
- Rig `kinetext`: the 21 KIT joints (`kinetext.skeleton`) with their names, plus four zero-length helper joints,
  `root_LH`, `root_RH` (pelvis -> hip) and `BLN_LS`, `BLN_RS` (neck -> shoulder, the clavicle). A joint with
  several children can give only one rotation, so each lateral child hangs from a helper that carries its own
  direction; that keeps every joint position exact up to the bone-length change.
- Bone lengths are the medians over the sequence; the rest pose is the rig's T-pose, rotations are solved by
  `kinetext.motion.pose` (its docstring: frames for the pelvis and chest, smallest rotations elsewhere, so no
  twist relative to the parent). Leaves end in End Sites that prolong the last bone (kinetext: head 10 cm, hands
  8 cm, toes 3 cm; smpl's feet end at the toe tip). Euler angles are made continuous in time (the nearer of the
  two equivalent triples, then unwrapped), so Blender interpolates well.
The writer is hand-written because no PyPI package turns joint positions into BVH rotations; the rotation maths
is `scipy.spatial.transform.Rotation`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from kinetext.atomic import atomic_write_text
from kinetext.io.positions import check_positions
from kinetext.io.target_rigs import load_target_rig
from kinetext.motion.pose import end_site, solve

MM_PER_UNIT = 10.0  # rig kinetext's file is in centimetres
EULER_ORDER = "ZXY"  # intrinsic, as BVH channels list them
HELPERS: dict[str, tuple[str, str]] = {  # rig kinetext's helper joints: name -> (parent joint, child joint)
    "root_LH": ("root", "LH"),
    "root_RH": ("root", "RH"),
    "BLN_LS": ("BLN", "LS"),
    "BLN_RS": ("BLN", "RS"),
}


def continuous_euler(matrices: np.ndarray) -> np.ndarray:
    """(T, J, 3, 3) rotation matrices -> (T, J, 3) intrinsic ZXY degrees, continuous in time.

    Each frame takes, of the two equivalent triples (a, b, c) and (a + pi, pi - b, c + pi), each shifted by whole
    turns to the nearest of the previous frame's angles, the one closer to the previous frame."""
    t, j = matrices.shape[:2]
    e = Rotation.from_matrix(matrices.reshape(-1, 3, 3)).as_euler(EULER_ORDER).reshape(t, j, 3)
    alt = np.stack([e[..., 0] + np.pi, np.pi - e[..., 1], e[..., 2] + np.pi], axis=-1)
    out = np.empty_like(e)
    prev = e[0]
    two_pi = 2 * np.pi
    for k in range(t):  # one short loop over frames, vectorised over joints
        c0 = prev + (e[k] - prev + np.pi) % two_pi - np.pi
        c1 = prev + (alt[k] - prev + np.pi) % two_pi - np.pi
        pick = (np.sum((c1 - prev) ** 2, axis=-1) < np.sum((c0 - prev) ** 2, axis=-1))[:, None]
        prev = out[k] = np.where(pick, c1, c0)
    return np.degrees(out)


def positions_to_bvh(positions: np.ndarray, fps: float, rig: str = "kinetext") -> str:
    """(T,21,3) global positions in mm, y-up -> the BVH file's text on `rig` (its units, ZXY)."""
    p = check_positions(positions, fps, "BVH export")
    target = load_target_rig(rig)
    pose = solve(target.rig, p)
    unit = target.scale_to_mm
    names, parents = target.rig.names, target.rig.parents
    t = p.shape[0]
    kids: dict[int, list[int]] = {i: [] for i in range(len(names))}
    for i, parent in enumerate(parents):
        if parent >= 0:
            kids[parent].append(i)
    order: list[int] = []  # depth-first, the order of the channels in the MOTION rows

    def visit(i: int) -> None:
        order.append(i)
        for c in kids[i]:
            visit(c)

    visit(0)
    euler = continuous_euler(pose.local[:, order])  # (T, joints in channel order, 3)
    motion = np.concatenate([pose.root / unit, euler.reshape(t, -1)], axis=1)

    lines = ["HIERARCHY"]
    rot_channels = "Zrotation Xrotation Yrotation"

    def fmt(v: np.ndarray) -> str:
        return " ".join(f"{x / unit:.6f}" for x in v)

    def emit(i: int, depth: int) -> None:
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parents[i] < 0 else 'JOINT'} {names[i]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {fmt(pose.offsets[i])}")
        if parents[i] < 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {rot_channels}")
        else:
            lines.append(f"{pad}  CHANNELS 3 {rot_channels}")
        for c in kids[i]:
            emit(c, depth + 1)
        if not kids[i]:
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET {fmt(end_site(target.rig, i, pose.offsets, p))}")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    emit(0, 0)
    lines.append("MOTION")
    lines.append(f"Frames: {t}")
    lines.append(f"Frame Time: {1.0 / fps:.9f}")
    body = "\n".join(" ".join(f"{v:.5f}" for v in row) for row in motion)
    return "\n".join(lines) + "\n" + body + "\n"


def write_bvh(path: str | Path, positions: np.ndarray, fps: float, rig: str = "kinetext") -> Path:
    """Write positions (T,21,3) mm y-up as a BVH file on `rig`, atomically. Returns the path."""
    text = positions_to_bvh(positions, fps, rig)
    return atomic_write_text(path, text)
