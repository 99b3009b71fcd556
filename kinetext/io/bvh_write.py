"""BVH export: (T, 21, 3) global positions in mm, y-up -> a BVH with fixed bone lengths and solved rotations.

The file (read it back with `read_bvh(path, rig="kinetext")`):
- Units are centimetres (Blender: import with Scale 0.01 to get metres), y-up, the character faces +z, +x is its
  left. Frame Time is 1 / fps of the motion. Rotation order ZXY for every joint (CHANNELS ... Zrotation
  Xrotation Yrotation, intrinsic, degrees): its gimbal lock is at +-90 degrees of pitch, which a standing body
  reaches far less often than the +-90 degrees of yaw that would lock a ZYX order.
- The hierarchy is the 21 KIT joints (`kinetext.skeleton`) with their names, plus four zero-length helper
  joints, `root_LH`, `root_RH` (pelvis -> hip) and `BLN_LS`, `BLN_RS` (neck -> shoulder, the clavicle). A joint
  with several children can give only one rotation, so each lateral child hangs from a helper that carries its
  own direction; that keeps every joint position exact up to the bone-length change.
- Bone lengths are the medians over the sequence. The rest pose is a T-pose for the limbs and spine (spine and
  neck up, arms along +-x, legs down, feet forward); the hip and shoulder offsets use the median direction of
  the data in the pelvis / neck frame, so the helper rotations stay small. Leaves end in End Sites that prolong
  the last bone (head 10 cm up, hands 8 cm, toes 3 cm).
- Rotations: the root (pelvis) frame has y along root->BP and x towards the left hip (LH - RH, made orthogonal);
  the neck (BLN) frame has y along BLN->BUN and x towards the left shoulder (LS - RS). Every other joint turns
  its single bone from the rest direction to the observed one by the smallest rotation in its parent's frame;
  that fixes the twist (none relative to the parent), which is smooth in time wherever a bone does not point
  exactly opposite its rest direction. Leaf joints keep their parent's orientation. Euler angles are made
  continuous in time (the nearer of the two equivalent triples, then unwrapped), so Blender interpolates well.
The solver is hand-written because no PyPI package turns joint positions into BVH rotations; the rotation
maths is `scipy.spatial.transform.Rotation`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from kinetext.atomic import atomic_write_text
from kinetext.io.positions import check_positions
from kinetext.skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS

MM_PER_UNIT = 10.0  # the file is in centimetres
EULER_ORDER = "ZXY"  # intrinsic, as BVH channels list them
HELPERS: dict[str, tuple[str, str]] = {  # helper name -> (parent joint, child joint)
    "root_LH": ("root", "LH"),
    "root_RH": ("root", "RH"),
    "BLN_LS": ("BLN", "LS"),
    "BLN_RS": ("BLN", "RS"),
}
# T-pose direction of each joint's offset in its parent's frame (for the bones the T-pose fixes).
_FOOT = np.array([0.0, -0.45, 0.9]) / np.linalg.norm([0.0, -0.45, 0.9])
REST_DIRECTIONS: dict[str, np.ndarray] = {
    "BP": np.array([0.0, 1.0, 0.0]),
    "BT": np.array([0.0, 1.0, 0.0]),
    "BLN": np.array([0.0, 1.0, 0.0]),
    "BUN": np.array([0.0, 1.0, 0.0]),
    "LE": np.array([1.0, 0.0, 0.0]),
    "LW": np.array([1.0, 0.0, 0.0]),
    "RE": np.array([-1.0, 0.0, 0.0]),
    "RW": np.array([-1.0, 0.0, 0.0]),
    "LK": np.array([0.0, -1.0, 0.0]),
    "LA": np.array([0.0, -1.0, 0.0]),
    "LMrot": _FOOT,
    "LF": np.array([0.0, 0.0, 1.0]),
    "RK": np.array([0.0, -1.0, 0.0]),
    "RA": np.array([0.0, -1.0, 0.0]),
    "RMrot": _FOOT,
    "RF": np.array([0.0, 0.0, 1.0]),
}
END_SITES_MM: dict[str, float] = {"BUN": 100.0, "LW": 80.0, "RW": 80.0, "LF": 30.0, "RF": 30.0}


@dataclass
class BVHJointSpec:
    name: str
    parent: int  # index into the spec list, -1 for the root
    offset_mm: np.ndarray  # (3,)
    kit_index: int  # index into the 21 joints, -1 for a helper


def _unit(v: np.ndarray, eps: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, eps), n[..., 0] > eps


def _frame(primary_y: np.ndarray, toward_x: np.ndarray) -> np.ndarray:
    """(T,3), (T,3) -> (T,3,3) rotation matrices with columns x, y, z (y along primary, x towards toward_x)."""
    y, _ = _unit(primary_y)
    x = toward_x - np.sum(toward_x * y, axis=-1, keepdims=True) * y
    x, ok = _unit(x)
    if not ok.all():  # hip/shoulder line parallel to the spine: keep the previous frame's x
        for t in np.flatnonzero(~ok):
            x[t] = x[t - 1] if t > 0 else np.array([1.0, 0.0, 0.0])
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def _min_rotation(a: np.ndarray, b: np.ndarray) -> Rotation:
    """Smallest rotations taking unit vectors a (3,) to b (T,3)."""
    a = np.broadcast_to(a, b.shape)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.sum(a * b, axis=-1)
    angle = np.arctan2(s, c)
    unit = axis / np.maximum(s, 1e-12)[:, None]
    opposite = s < 1e-9
    if opposite.any():  # antiparallel (or equal): any axis perpendicular to a
        alt = np.cross(a[opposite], np.array([0.0, 0.0, 1.0]))
        bad = np.linalg.norm(alt, axis=-1) < 1e-6
        alt[bad] = np.cross(a[opposite][bad], np.array([1.0, 0.0, 0.0]))
        unit[opposite] = _unit(alt)[0]
    return Rotation.from_rotvec(unit * angle[:, None])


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


def build_hierarchy(positions: np.ndarray) -> list[BVHJointSpec]:
    """The exported hierarchy with offsets (mm) from the sequence's median bone lengths."""
    p = np.asarray(positions, dtype=np.float64)
    specs: list[BVHJointSpec] = []
    index: dict[str, int] = {}
    frames = body_frames(p)

    def add(name: str, parent: str | None, offset: np.ndarray, kit: int) -> None:
        index[name] = len(specs)
        specs.append(BVHJointSpec(name, -1 if parent is None else index[parent], offset, kit))

    helper_of = {child: h for h, (_, child) in HELPERS.items()}
    for j, name in enumerate(JOINT_NAMES):
        if j == 0:
            add(name, None, np.zeros(3), 0)
            continue
        parent = JOINT_NAMES[PARENTS[j]]
        bone = p[:, j] - p[:, PARENTS[j]]
        length = float(np.median(np.linalg.norm(bone, axis=-1)))
        if name in helper_of:
            h = helper_of[name]
            add(h, parent, np.zeros(3), -1)
            # the median direction of the bone in the parent's frame
            local = np.einsum("tji,tj->ti", frames[parent], bone)
            direction = _unit(np.median(_unit(local)[0], axis=0))[0]
            add(name, h, direction * length, j)
        else:
            add(name, parent, REST_DIRECTIONS[name] * length, j)
    return specs


def body_frames(positions: np.ndarray) -> dict[str, np.ndarray]:
    """The two joints with several children get full frames from two directions: {"root", "BLN"} -> (T,3,3)."""
    p = np.asarray(positions, dtype=np.float64)
    ji = JOINT_INDEX
    return {
        "root": _frame(p[:, ji["BP"]] - p[:, 0], p[:, ji["LH"]] - p[:, ji["RH"]]),
        "BLN": _frame(p[:, ji["BUN"]] - p[:, ji["BLN"]], p[:, ji["LS"]] - p[:, ji["RS"]]),
    }


def _solve(positions: np.ndarray, specs: list[BVHJointSpec]) -> np.ndarray:
    """Global rotations (T, len(specs), 3, 3) of every exported joint, solved top-down."""
    p = np.asarray(positions, dtype=np.float64)
    t = p.shape[0]
    frames = body_frames(p)
    children: dict[int, list[int]] = {i: [] for i in range(len(specs))}
    for i, s in enumerate(specs):
        if s.parent >= 0:
            children[s.parent].append(i)
    glob = np.empty((t, len(specs), 3, 3))
    for i, s in enumerate(specs):
        parent_rot = glob[:, s.parent] if s.parent >= 0 else np.broadcast_to(np.eye(3), (t, 3, 3))
        name = s.name
        if name in ("root", "BLN"):
            glob[:, i] = frames[name]
            continue
        kids = children[i]
        if not kids:  # a leaf: the parent's orientation
            glob[:, i] = parent_rot
            continue
        (c,) = kids  # every other joint has one child
        child = specs[c]
        # a helper sits where its parent joint is
        start = p[:, s.kit_index] if s.kit_index >= 0 else p[:, specs[s.parent].kit_index]
        target_kit = child.kit_index
        bone = p[:, target_kit] - start
        d, ok = _unit(bone)
        local_d = np.einsum("tji,tj->ti", parent_rot, d)
        rest, _ = _unit(child.offset_mm)
        if not ok.all():  # a zero-length bone: keep the rest direction
            local_d[~ok] = rest
        local = _min_rotation(rest, local_d).as_matrix()
        glob[:, i] = parent_rot @ local
    return glob


def positions_to_bvh(positions: np.ndarray, fps: float) -> str:
    """(T,21,3) global positions in mm, y-up -> the BVH file's text (centimetres, ZXY)."""
    p = check_positions(positions, fps, "BVH export")
    specs = build_hierarchy(p)
    glob = _solve(p, specs)
    t = p.shape[0]
    kids: dict[int, list[int]] = {i: [] for i in range(len(specs))}
    for i, s in enumerate(specs):
        if s.parent >= 0:
            kids[s.parent].append(i)
    order: list[int] = []  # depth-first, the order of the channels in the MOTION rows

    def visit(i: int) -> None:
        order.append(i)
        for c in kids[i]:
            visit(c)

    visit(0)
    local = np.empty((t, len(order), 3, 3))
    for k, i in enumerate(order):
        s = specs[i]
        parent_rot = glob[:, s.parent] if s.parent >= 0 else np.broadcast_to(np.eye(3), (t, 3, 3))
        local[:, k] = np.einsum("tji,tjk->tik", parent_rot, glob[:, i])
    euler = continuous_euler(local)  # (T, joints in channel order, 3)
    channels = [p[:, 0] / MM_PER_UNIT, euler.reshape(t, -1)]  # the root's position, then every joint's ZXY
    motion = np.concatenate(channels, axis=1)

    lines = ["HIERARCHY"]
    rot_channels = "Zrotation Xrotation Yrotation"

    def fmt(v: np.ndarray) -> str:
        return " ".join(f"{x / MM_PER_UNIT:.6f}" for x in v)

    def emit(i: int, depth: int) -> None:
        s = specs[i]
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if s.parent < 0 else 'JOINT'} {s.name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {fmt(s.offset_mm)}")
        if s.parent < 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {rot_channels}")
        else:
            lines.append(f"{pad}  CHANNELS 3 {rot_channels}")
        for c in kids[i]:
            emit(c, depth + 1)
        if not kids[i]:
            rest, _ = _unit(s.offset_mm)
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET {fmt(rest * END_SITES_MM.get(s.name, 30.0))}")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    emit(0, 0)
    lines.append("MOTION")
    lines.append(f"Frames: {t}")
    lines.append(f"Frame Time: {1.0 / fps:.9f}")
    body = "\n".join(" ".join(f"{v:.5f}" for v in row) for row in motion)
    return "\n".join(lines) + "\n" + body + "\n"


def write_bvh(path: str | Path, positions: np.ndarray, fps: float) -> Path:
    """Write positions (T,21,3) mm y-up as a BVH file, atomically. Returns the path."""
    text = positions_to_bvh(positions, fps)
    return atomic_write_text(path, text)
