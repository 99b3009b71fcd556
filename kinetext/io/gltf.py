"""glTF 2.0 binary (.glb) export: a skinned, animated body on one of the rigs of `kinetext.io.target_rigs`.

The file (valid under the Khronos glTF validator, tests/test_gltf.py):
- Metres, y-up, the character faces +z (glTF's own axes and units, whatever the rig).
- A skin: every rig joint is a node (named as in the rig: "root" ... or "mixamorig:Hips" ... or "pelvis" ...),
  its translation the rest offset, its rest rotation the identity, so the bind pose is the rig's T-pose; the
  inverse bind matrices are the inverses of the joints' rest transforms.
- One animation: a rotation channel per joint (every frame a key, LINEAR, i.e. slerp between keys, quaternions
  made sign-continuous) and a translation channel on the root; key times are frame / fps, so the last key is at
  (frames - 1) / fps. `asset.extras` and the animation's `extras` state the fps, the rig and the sentence.
- A simple mesh skinned to it so that a viewer shows a body without extra work: one box per bone (and one along
  each leaf's end, the head's among them), each bound wholly to the bone's upper joint (rigid skinning); the trunk's
  boxes 20 cm wide, the head's 15 cm (and 20 cm tall), a limb's a quarter of its length (1..10 cm).
Joint rotations come from `kinetext.motion.pose` (the same solve as the BVH export), so every KIT joint the rig
places is where the motion has it. Written with pygltflib (accessors, buffer views, the GLB container).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib as g
from scipy.spatial.transform import Rotation

from kinetext.atomic import atomic_path
from kinetext.io.positions import check_positions
from kinetext.io.target_rigs import load_target_rig
from kinetext.motion.pose import Pose, end_site, solve
from kinetext.skeleton import JOINT_INDEX

MM_PER_M = 1000.0
BODY_COLOUR = [0.62, 0.68, 0.78, 1.0]
TORSO_M, HEAD_M, HEAD_TALL_M = 0.2, 0.15, 0.2  # box widths of the trunk (pelvis to neck) and head; limbs by length
_TRUNK = {JOINT_INDEX[n] for n in ("BP", "BT", "BLN")}


def _on_trunk(at: object) -> bool:
    """Is a joint placed on the trunk (lower back, thorax, lower neck, or a point between them)?"""
    if isinstance(at, tuple):
        return at[0] in _TRUNK and at[1] in _TRUNK
    return at in _TRUNK


def _limb_width(length_m: float) -> float:
    return float(np.clip(0.25 * length_m, 0.01, 0.1))


class _Blob:
    """The binary buffer: each block 4-byte aligned, with its buffer view and accessor."""

    def __init__(self, gltf: g.GLTF2) -> None:
        self.gltf = gltf
        self.data = bytearray()

    def add(self, array: np.ndarray, kind: str, component: int, target: int | None = None, bounds: bool = False) -> int:
        raw = np.ascontiguousarray(array).tobytes()
        self.data.extend(b"\0" * (-len(self.data) % 4))
        view = g.BufferView(buffer=0, byteOffset=len(self.data), byteLength=len(raw), target=target)
        self.data.extend(raw)
        self.gltf.bufferViews.append(view)
        flat = np.asarray(array).reshape(len(array), -1)
        acc = g.Accessor(
            bufferView=len(self.gltf.bufferViews) - 1,
            componentType=component,
            count=len(array),
            type=kind,
            min=flat.min(axis=0).tolist() if bounds else None,
            max=flat.max(axis=0).tolist() if bounds else None,
        )
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1


def _continuous(quat: np.ndarray) -> np.ndarray:
    """(T, 4) quaternions with the sign flipped where needed so that neighbours have a positive dot product."""
    q = quat.copy()
    flip = np.cumsum(np.sum(q[1:] * q[:-1], axis=-1) < 0) % 2 == 1
    q[1:][flip] *= -1.0
    return q


def _box(a: np.ndarray, b: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    """A box of square section `width` from a to b: (24, 3) vertices (4 a face), (24, 3) flat normals."""
    u = b - a
    u = u / np.linalg.norm(u)
    helper = np.array([0.0, 0.0, 1.0]) if abs(u[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    v = np.cross(u, helper)
    v /= np.linalg.norm(v)
    w = np.cross(u, v)
    h = width / 2
    corners = {}
    for i, s in enumerate((-1, 1)):
        for j, t in enumerate((-1, 1)):
            corners[(0, i, j)] = a + h * (s * v + t * w)
            corners[(1, i, j)] = b + h * (s * v + t * w)
    faces = [  # (four corners counter-clockwise seen from outside, normal)
        ([(0, 0, 0), (0, 0, 1), (0, 1, 1), (0, 1, 0)], -u),
        ([(1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1)], u),
        ([(0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1)], -v),
        ([(0, 1, 0), (0, 1, 1), (1, 1, 1), (1, 1, 0)], v),
        ([(0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0)], -w),
        ([(0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)], w),
    ]
    verts = np.array([corners[c] for quad, _ in faces for c in quad])
    normals = np.repeat(np.array([n for _, n in faces]), 4, axis=0)
    return verts, normals


def _body_mesh(pose: Pose, rest: np.ndarray, positions_mm: np.ndarray) -> tuple[np.ndarray, ...]:
    """Boxes for every bone and leaf end in the bind pose: positions, normals (float32), joints (uint16), indices."""
    rig = pose.rig
    boxes: list[tuple[np.ndarray, np.ndarray, int, float]] = []
    for i, j in enumerate(rig.joints):
        if j.parent >= 0 and np.linalg.norm(pose.offsets[i]) > 1.0:
            width = _limb_width(float(np.linalg.norm(pose.offsets[i])) / MM_PER_M)
            if _on_trunk(j.at):
                width = TORSO_M
            elif rig.joints[j.parent].at == JOINT_INDEX["BUN"]:  # a head top (mixamo)
                width = HEAD_M
            boxes.append((rest[j.parent], rest[i], j.parent, width))
        if not rig.children(i):
            end = end_site(rig, i, pose.offsets, positions_mm) / MM_PER_M
            if j.at == JOINT_INDEX["BUN"]:  # the head: a box 20 cm tall at least
                end = end / max(np.linalg.norm(end), 1e-9) * max(np.linalg.norm(end), HEAD_TALL_M)
                boxes.append((rest[i], rest[i] + end, i, HEAD_M))
            elif np.linalg.norm(end) > 1e-3:
                boxes.append((rest[i], rest[i] + end, i, _limb_width(float(np.linalg.norm(end)))))
    pos, nrm, jnt, idx = [], [], [], []
    for a, b, joint, width in boxes:
        verts, normals = _box(a, b, width)
        base = 24 * len(pos)
        pos.append(verts)
        nrm.append(normals)
        jnt.append(np.full(24, joint))
        quads = base + np.arange(24).reshape(6, 4)
        idx.append(np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1).reshape(-1))
    return (
        np.concatenate(pos).astype(np.float32),
        np.concatenate(nrm).astype(np.float32),
        np.concatenate(jnt).astype(np.uint16),
        np.concatenate(idx).astype(np.uint32),
    )


def positions_to_gltf(positions: np.ndarray, fps: float, rig: str = "kinetext", sentence: str = "") -> g.GLTF2:
    """(T, 21, 3) mm, y-up -> the glTF document (module docstring), its binary blob set."""
    p = check_positions(positions, fps, "glTF export")
    target = load_target_rig(rig)
    pose = solve(target.rig, p)
    names, parents = target.rig.names, target.rig.parents
    nj = len(names)
    offsets = pose.offsets / MM_PER_M
    root0 = pose.root[0] / MM_PER_M
    rest = np.empty((nj, 3))  # bind-pose (T-pose) world positions, m
    for i, parent in enumerate(parents):
        rest[i] = root0 if parent < 0 else rest[parent] + offsets[i]

    gltf = g.GLTF2(asset=g.Asset(version="2.0", generator="kinetext"))
    meta = {"fps": float(fps), "frames": int(len(p)), "rig": target.name, "units": "m", "sentence": sentence}
    gltf.asset.extras = meta
    blob = _Blob(gltf)
    for i, name in enumerate(names):
        kids = [c for c in range(nj) if parents[c] == i]
        t = root0 if parents[i] < 0 else offsets[i]
        gltf.nodes.append(g.Node(name=name, translation=[float(x) for x in t], children=kids or None))

    ibm = np.zeros((nj, 4, 4), dtype=np.float32)  # column-major: translation in the last column's first three rows
    ibm[:] = np.eye(4, dtype=np.float32)
    ibm[:, 3, :3] = -rest  # stored transposed, as glTF reads matrices column by column
    ibm_acc = blob.add(ibm.reshape(nj, 16), g.MAT4, g.FLOAT)
    gltf.skins.append(g.Skin(name=f"{target.name} skeleton", joints=list(range(nj)), skeleton=0,
                             inverseBindMatrices=ibm_acc))  # fmt: skip

    pos, nrm, jnt, idx = _body_mesh(pose, rest, p)
    joints4 = np.zeros((len(jnt), 4), dtype=np.uint16)
    joints4[:, 0] = jnt
    weights4 = np.zeros((len(jnt), 4), dtype=np.float32)
    weights4[:, 0] = 1.0
    attrs = g.Attributes(
        POSITION=blob.add(pos, g.VEC3, g.FLOAT, g.ARRAY_BUFFER, bounds=True),
        NORMAL=blob.add(nrm, g.VEC3, g.FLOAT, g.ARRAY_BUFFER),
        JOINTS_0=blob.add(joints4, g.VEC4, g.UNSIGNED_SHORT, g.ARRAY_BUFFER),
        WEIGHTS_0=blob.add(weights4, g.VEC4, g.FLOAT, g.ARRAY_BUFFER),
    )
    indices = blob.add(idx, g.SCALAR, g.UNSIGNED_INT, g.ELEMENT_ARRAY_BUFFER, bounds=True)
    gltf.materials.append(
        g.Material(name="body", pbrMetallicRoughness=g.PbrMetallicRoughness(baseColorFactor=BODY_COLOUR,
                   metallicFactor=0.0, roughnessFactor=0.8))
    )  # fmt: skip
    gltf.meshes.append(g.Mesh(name="body", primitives=[g.Primitive(attributes=attrs, indices=indices, material=0)]))
    gltf.nodes.append(g.Node(name="body", mesh=0, skin=0))
    gltf.scenes.append(g.Scene(name="kinetext", nodes=[0, nj]))
    gltf.scene = 0

    times = (np.arange(len(p)) / fps).astype(np.float32)
    t_acc = blob.add(times, g.SCALAR, g.FLOAT, bounds=True)
    samplers, channels = [], []
    root_acc = blob.add((pose.root / MM_PER_M).astype(np.float32), g.VEC3, g.FLOAT)
    samplers.append(g.AnimationSampler(input=t_acc, output=root_acc, interpolation="LINEAR"))
    channels.append(g.AnimationChannel(sampler=0, target=g.AnimationChannelTarget(node=0, path="translation")))
    for i in range(nj):
        quat = _continuous(Rotation.from_matrix(pose.local[:, i]).as_quat()).astype(np.float32)  # x, y, z, w
        samplers.append(g.AnimationSampler(input=t_acc, output=blob.add(quat, g.VEC4, g.FLOAT), interpolation="LINEAR"))
        channels.append(
            g.AnimationChannel(sampler=len(samplers) - 1, target=g.AnimationChannelTarget(node=i, path="rotation"))
        )
    gltf.animations.append(g.Animation(name=sentence or "kinetext", samplers=samplers, channels=channels, extras=meta))
    gltf.buffers.append(g.Buffer(byteLength=len(blob.data)))
    gltf.set_binary_blob(bytes(blob.data))
    return gltf


def write_glb(path: str | Path, positions: np.ndarray, fps: float, rig: str = "kinetext", sentence: str = "") -> Path:
    """Write positions (T, 21, 3) mm y-up as a .glb on `rig`, atomically. Returns the path."""
    data = b"".join(positions_to_gltf(positions, fps, rig, sentence).save_to_bytes())
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path
