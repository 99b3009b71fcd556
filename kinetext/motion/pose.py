"""Joint rotations of a body from its joint positions, and forward kinematics back: the one solver behind BVH and
glTF export on every rig, frame-rate resampling (kinetext.motion.resample) and loop blending (kinetext.motion.loop).

A `Rig` is a tree of `RigJoint`s (parents before children), each placed by one of
  - `at=k`: KIT joint k (kinetext.skeleton), or `at=(a, b, w)`: the point (1 - w) * p[a] + w * p[b] on a KIT bone
    (Mixamo's Spine1 half-way up the KIT lower back); both are "driven";
  - `at=None`: a joint the target rig has and kinetext does not (fingers, a head top), held at rest at
    `offset_mm` in its parent's frame.
Rest pose: every rotation is the identity, so an offset is in world axes (y-up, +z forward, +x the body's left):
the rig's T-pose. A driven joint's offset is `rest` (a unit direction) times the median length of its bone over
the motion; with `rest=None`, the direction is the bone's median direction in the frame of its nearest ancestor
with a full frame (a hip in the pelvis frame), so that joint's rotation stays small.
Global rotations, solved top-down for every frame:
  - `frame=(a, b, c, d)` (KIT indices): y along p[b] - p[a], x towards p[d] - p[c] (made orthogonal), z = x cross y.
    A joint with several driven children needs one; children on y are then exact, the others are as rigid as the
    data (kinetext's own rig hangs each lateral child from a zero-length helper, which makes every joint exact);
  - one driven child with a non-zero offset, or `aim=k` (a leaf aimed at KIT joint k, e.g. SMPL's foot at the toe
    tip, which a BVH End Site shows): the smallest rotation, in the parent's frame, turning the rest direction to
    the direction from where the joint is (by forward kinematics so far) to where its child is observed (so no
    twist relative to the parent). On rigs without helpers in the pelvis (mixamo, smpl) a hip is only as exact as
    the pelvis is rigid (6.7 mm at most on a generated walk); aiming each bone from where the joint is keeps the
    joints below from adding to it (knees and feet within 5.4 mm there, planted feet still to 2.2 mm per frame);
  - otherwise the parent's orientation (leaves, joints whose children are all at rest).
Positions by forward kinematics keep every bone at its offset's length in every frame: a rigid body.
The solver is hand-written because no PyPI package turns joint positions into rotations of an arbitrary tree; the
rotation maths is `scipy.spatial.transform.Rotation`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from kinetext.skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS

At = int | tuple[int, int, float] | None


@dataclass(frozen=True)
class RigJoint:
    name: str
    parent: int  # index into Rig.joints, -1 for the root
    at: At = None
    rest: tuple[float, float, float] | None = None  # T-pose direction of the offset from the parent
    frame: tuple[int, int, int, int] | None = None
    aim: int | None = None  # a leaf's target KIT joint
    aim_rest: tuple[float, float, float] | None = None  # rest direction towards `aim` (default: its own bone's)
    offset_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the rest offset of an `at=None` joint
    end_mm: float = 30.0  # length of a leaf's BVH End Site (along its own bone, or towards `aim`)


@dataclass(frozen=True)
class Rig:
    name: str
    joints: tuple[RigJoint, ...]

    def __post_init__(self) -> None:
        for i, j in enumerate(self.joints):
            if (i == 0) != (j.parent < 0) or j.parent >= i:
                raise ValueError(f"rig {self.name!r}: joint {j.name!r}: parent must come before it")
            if j.parent >= 0 and j.at is not None and self.joints[j.parent].at is None:
                raise ValueError(f"rig {self.name!r}: joint {j.name!r} is placed, but its parent is held at rest")
        if self.joints[0].at is None:
            raise ValueError(f"rig {self.name!r}: the root must be placed on a KIT joint")
        for i, j in enumerate(self.joints):
            driven = [c for c in self.children(i) if self.joints[c].at is not None]
            if len(driven) > 1 and j.frame is None:
                raise ValueError(f"rig {self.name!r}: joint {j.name!r}: {len(driven)} placed children need a frame")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def parents(self) -> tuple[int, ...]:
        return tuple(j.parent for j in self.joints)

    def children(self, i: int) -> list[int]:
        return [c for c, j in enumerate(self.joints) if j.parent == i]

    def index(self, name: str) -> int:
        return self.names.index(name)

    def kit_joints(self) -> dict[int, int]:
        """KIT joint index -> the rig joint placed exactly on it."""
        out: dict[int, int] = {}
        for i, j in enumerate(self.joints):
            if isinstance(j.at, int):
                out.setdefault(j.at, i)  # a zero-length helper on the same KIT joint comes after it
        return out


@dataclass
class Pose:
    """A motion on a rig: root positions (T, 3) mm, local rotations (T, J, 3, 3), rest offsets (J, 3) mm."""

    rig: Rig
    root: np.ndarray
    local: np.ndarray
    offsets: np.ndarray

    def global_rotations(self) -> np.ndarray:
        glob = np.empty_like(self.local)
        for i, p in enumerate(self.rig.parents):
            glob[:, i] = self.local[:, i] if p < 0 else glob[:, p] @ self.local[:, i]
        return glob

    def positions(self) -> np.ndarray:
        """(T, J, 3) positions of every rig joint by forward kinematics."""
        glob = self.global_rotations()
        out = np.empty(self.local.shape[:2] + (3,))
        for i, p in enumerate(self.rig.parents):
            out[:, i] = self.root if p < 0 else out[:, p] + glob[:, p] @ self.offsets[i]
        return out

    def kit_positions(self) -> np.ndarray:
        """(T, 21, 3) float64: the KIT joints, each from the rig joint placed on it (the rig must place all 21)."""
        placed = self.rig.kit_joints()
        missing = [JOINT_NAMES[k] for k in range(len(JOINT_NAMES)) if k not in placed]
        if missing:
            raise ValueError(f"rig {self.rig.name!r} does not place KIT joints {missing}")
        return self.positions()[:, [placed[k] for k in range(len(JOINT_NAMES))]]


def _unit(v: np.ndarray, eps: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, eps), n[..., 0] > eps


def axis_frame(primary_y: np.ndarray, toward_x: np.ndarray) -> np.ndarray:
    """(T,3), (T,3) -> (T,3,3) rotation matrices with columns x, y, z (y along primary, x towards toward_x)."""
    y, _ = _unit(primary_y)
    x = toward_x - np.sum(toward_x * y, axis=-1, keepdims=True) * y
    x, ok = _unit(x)
    if not ok.all():  # the lateral line parallel to y: keep the previous frame's x
        for t in np.flatnonzero(~ok):
            x[t] = x[t - 1] if t > 0 else np.array([1.0, 0.0, 0.0])
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(T,3,3): the smallest rotations taking unit vectors a (3,) to b (T,3)."""
    a = np.broadcast_to(a, b.shape)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.sum(a * b, axis=-1)
    angle = np.arctan2(s, c)
    unit = axis / np.maximum(s, 1e-12)[:, None]
    degenerate = s < 1e-9
    if degenerate.any():  # antiparallel (or equal): any axis perpendicular to a
        alt = np.cross(a[degenerate], np.array([0.0, 0.0, 1.0]))
        bad = np.linalg.norm(alt, axis=-1) < 1e-6
        alt[bad] = np.cross(a[degenerate][bad], np.array([1.0, 0.0, 0.0]))
        unit[degenerate] = _unit(alt)[0]
    return Rotation.from_rotvec(unit * angle[:, None]).as_matrix()


def placed_positions(rig: Rig, positions: np.ndarray) -> np.ndarray:
    """(T, 21, 3) KIT positions -> (T, J, 3) where each placed rig joint is (NaN for joints held at rest)."""
    p = np.asarray(positions, dtype=np.float64)
    out = np.full((p.shape[0], len(rig.joints), 3), np.nan)
    for i, j in enumerate(rig.joints):
        if isinstance(j.at, int):
            out[:, i] = p[:, j.at]
        elif j.at is not None:
            a, b, w = j.at
            out[:, i] = (1.0 - w) * p[:, a] + w * p[:, b]
    return out


def _frames(rig: Rig, p: np.ndarray) -> dict[int, np.ndarray]:
    return {
        i: axis_frame(p[:, j.frame[1]] - p[:, j.frame[0]], p[:, j.frame[3]] - p[:, j.frame[2]])
        for i, j in enumerate(rig.joints)
        if j.frame is not None
    }


def rest_offsets(rig: Rig, positions: np.ndarray) -> np.ndarray:
    """(J, 3) rest offsets in mm from the motion's median bone lengths (module docstring)."""
    p = np.asarray(positions, dtype=np.float64)
    q = placed_positions(rig, p)
    frames = _frames(rig, p)
    out = np.zeros((len(rig.joints), 3))
    for i, j in enumerate(rig.joints):
        if j.parent < 0:
            continue
        if j.at is None:
            out[i] = j.offset_mm
            continue
        bone = q[:, i] - q[:, j.parent]
        length = float(np.median(np.linalg.norm(bone, axis=-1)))
        if length < 1e-6:
            continue
        if j.rest is not None:
            out[i] = _unit(np.asarray(j.rest, dtype=np.float64))[0] * length
            continue
        anc = j.parent
        while anc >= 0 and anc not in frames:
            anc = rig.joints[anc].parent
        if anc < 0:
            raise ValueError(f"rig {rig.name!r}: joint {j.name!r} has no rest direction and no framed ancestor")
        local = np.einsum("tji,tj->ti", frames[anc], bone)
        out[i] = _unit(np.median(_unit(local)[0], axis=0))[0] * length
    return out


def solve(rig: Rig, positions: np.ndarray, offsets: np.ndarray | None = None) -> Pose:
    """(T, 21, 3) KIT positions (mm, y-up) -> the Pose on `rig` (module docstring)."""
    p = np.asarray(positions, dtype=np.float64)
    t = p.shape[0]
    q = placed_positions(rig, p)
    off = rest_offsets(rig, p) if offsets is None else np.asarray(offsets, dtype=np.float64)
    frames = _frames(rig, p)
    glob = np.empty((t, len(rig.joints), 3, 3))
    at = np.empty((t, len(rig.joints), 3))  # where forward kinematics puts each joint, as the solve goes
    eye = np.broadcast_to(np.eye(3), (t, 3, 3))
    for i, j in enumerate(rig.joints):
        parent_rot = glob[:, j.parent] if j.parent >= 0 else eye
        at[:, i] = q[:, 0] if j.parent < 0 else at[:, j.parent] + parent_rot @ off[i]
        if i in frames:
            glob[:, i] = frames[i]
            continue
        target = None
        driven = [c for c in rig.children(i) if rig.joints[c].at is not None and np.linalg.norm(off[c]) > 1e-6]
        if driven:
            (c,) = driven
            target, rest = q[:, c], off[c]
        elif j.aim is not None and j.at is not None:
            target, rest = p[:, j.aim], _aim_rest(rig, i, off)
        if target is None:
            glob[:, i] = parent_rot
            continue
        d, ok = _unit(target - at[:, i])
        local_d = np.einsum("tji,tj->ti", parent_rot, d)
        rest_u = _unit(rest)[0]
        if not ok.all():  # a zero-length bone in some frame: keep the rest direction
            local_d[~ok] = rest_u
        glob[:, i] = parent_rot @ min_rotation(rest_u, local_d)
    local = np.empty_like(glob)
    for i, j in enumerate(rig.joints):
        local[:, i] = glob[:, i] if j.parent < 0 else np.einsum("tji,tjk->tik", glob[:, j.parent], glob[:, i])
    return Pose(rig, q[:, 0].copy(), local, off)


def _aim_rest(rig: Rig, i: int, offsets: np.ndarray) -> np.ndarray:
    """Rest direction from a leaf towards its `aim`: `aim_rest`, else along its own bone."""
    j = rig.joints[i]
    if j.aim_rest is not None:
        return np.asarray(j.aim_rest, dtype=np.float64)
    return offsets[i] if np.linalg.norm(offsets[i]) > 1e-6 else np.array([0.0, 0.0, 1.0])


def end_site(rig: Rig, i: int, offsets: np.ndarray, positions: np.ndarray | None = None) -> np.ndarray:
    """The BVH End Site offset (mm) of leaf i: `end_mm` along its bone, or, for a leaf with `aim`, the median
    distance to the aimed joint along the aim's rest direction (so that the End Site is that joint)."""
    j = rig.joints[i]
    if j.aim is not None and positions is not None:
        q = placed_positions(rig, positions)[:, i]
        length = float(np.median(np.linalg.norm(np.asarray(positions, float)[:, j.aim] - q, axis=-1)))
        return _unit(_aim_rest(rig, i, offsets))[0] * length
    d = offsets[i] if np.linalg.norm(offsets[i]) > 1e-6 else np.array([0.0, 1.0, 0.0])
    return _unit(d)[0] * j.end_mm


def _kit_rig() -> Rig:
    """kinetext's own rig: the 21 KIT joints under their names plus four zero-length helpers (root_LH, root_RH,
    BLN_LS, BLN_RS) from which the hips and shoulders hang, so every KIT joint is reproduced exactly."""
    foot = tuple((np.array([0.0, -0.45, 0.9]) / np.linalg.norm([0.0, -0.45, 0.9])).tolist())
    rest = {
        "BP": (0, 1, 0), "BT": (0, 1, 0), "BLN": (0, 1, 0), "BUN": (0, 1, 0),
        "LE": (1, 0, 0), "LW": (1, 0, 0), "RE": (-1, 0, 0), "RW": (-1, 0, 0),
        "LK": (0, -1, 0), "LA": (0, -1, 0), "LMrot": foot, "LF": (0, 0, 1),
        "RK": (0, -1, 0), "RA": (0, -1, 0), "RMrot": foot, "RF": (0, 0, 1),
    }  # fmt: skip
    ends = {"BUN": 100.0, "LW": 80.0, "RW": 80.0, "LF": 30.0, "RF": 30.0}
    ji = JOINT_INDEX
    frames = {"root": (ji["root"], ji["BP"], ji["RH"], ji["LH"]), "BLN": (ji["BLN"], ji["BUN"], ji["RS"], ji["LS"])}
    helpers = {"LH": "root_LH", "RH": "root_RH", "LS": "BLN_LS", "RS": "BLN_RS"}
    joints: list[RigJoint] = []
    index: dict[str, int] = {}
    for k, name in enumerate(JOINT_NAMES):
        parent = -1 if k == 0 else index[JOINT_NAMES[PARENTS[k]]]
        if name in helpers:
            index[helpers[name]] = len(joints)
            joints.append(RigJoint(helpers[name], parent, at=PARENTS[k]))
            parent = index[helpers[name]]
        index[name] = len(joints)
        r = rest.get(name)
        joints.append(
            RigJoint(
                name, parent, at=k, rest=None if r is None else tuple(float(x) for x in r),
                frame=frames.get(name), end_mm=ends.get(name, 30.0),
            )
        )  # fmt: skip
    return Rig("kinetext", tuple(joints))


KIT_RIG = _kit_rig()
