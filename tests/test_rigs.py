"""Common rigs (--rig kinetext | mixamo | smpl) for .bvh and .glb: names and hierarchy, T-pose rest, units, joints
kinetext lacks held at rest, forward kinematics written here (the third-party `bvh` parser + scipy) and the round
trip through kinetext's reader, per rig; the mapping tables in docs/generation.md."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from synthetic_motion import walking_turning

from kinetext.io.bvh import read_bvh
from kinetext.io.bvh_write import write_bvh
from kinetext.io.gltf import positions_to_gltf
from kinetext.io.target_rigs import TARGET_RIGS, check_rig_name, load_target_rig
from kinetext.motion.pose import solve
from kinetext.skeleton import JOINT_INDEX, JOINT_NAMES

ROOT = Path(__file__).parents[1]
RIGS_DIR = ROOT / "kinetext" / "io" / "rigs"
FPS = 12.5
UNIT_MM = {"kinetext": 10.0, "mixamo": 10.0, "smpl": 1000.0}
SMPL_HUMANML3D = (  # names and order of HumanML3D's 22 joints, and their parents
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle", "right_ankle",
    "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
)  # fmt: skip
SMPL_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
MIXAMO_PARENTS = {  # Mixamo's hierarchy (without the prefix), as its FBX characters have it
    "Spine": "Hips", "Spine1": "Spine", "Spine2": "Spine1", "Neck": "Spine2", "Head": "Neck",
    "HeadTop_End": "Head", "LeftShoulder": "Spine2", "LeftArm": "LeftShoulder", "LeftForeArm": "LeftArm",
    "LeftHand": "LeftForeArm", "LeftHandIndex1": "LeftHand", "LeftHandIndex4": "LeftHandIndex3",
    "LeftHandThumb1": "LeftHand", "RightShoulder": "Spine2", "RightHand": "RightForeArm",
    "RightHandPinky2": "RightHandPinky1", "LeftUpLeg": "Hips", "LeftLeg": "LeftUpLeg", "LeftFoot": "LeftLeg",
    "LeftToeBase": "LeftFoot", "LeftToe_End": "LeftToeBase", "RightUpLeg": "Hips", "RightToe_End": "RightToeBase",
}  # fmt: skip


def read_map(rig: str) -> dict[str, str]:
    if rig == "kinetext":
        return {n: n for n in JOINT_NAMES}
    return json.loads((RIGS_DIR / f"{rig}.json").read_text())["joints"]


def bvh_fk(path: Path, frames: list[int]) -> dict[str, np.ndarray]:
    """{joint or '<joint>_end' (End Site): (len(frames), 3) positions in file units}, by the BVH rules: a joint is
    parent position + parent rotation @ OFFSET, rotations composed in channel order (intrinsic)."""
    bvh = pytest.importorskip("bvh")
    mocap = bvh.Bvh(path.read_text())
    names = mocap.get_joints_names()
    out: dict[str, np.ndarray] = {}
    for k, f in enumerate(frames):
        rot: dict[str, np.ndarray] = {}
        pos: dict[str, np.ndarray] = {}
        for name in names:  # parents come first in a BVH
            chans = mocap.joint_channels(name)
            vals = mocap.frame_joint_channels(f, name, chans)
            r_axes = "".join(c[0] for c in chans if c.endswith("rotation"))
            r_vals = [v for c, v in zip(chans, vals, strict=True) if c.endswith("rotation")]
            local = Rotation.from_euler(r_axes.upper(), r_vals, degrees=True).as_matrix()
            parent = mocap.joint_parent(name)
            if parent is None:
                pos[name] = np.array([v for c, v in zip(chans, vals, strict=True) if c.endswith("position")])
                rot[name] = local
            else:
                pos[name] = pos[parent.name] + rot[parent.name] @ np.array(mocap.joint_offset(name))
                rot[name] = rot[parent.name] @ local
            for child in mocap.get_joint(name).filter("End"):
                end = np.array([float(x) for x in child["OFFSET"]])
                out.setdefault(f"{name}_end", np.empty((len(frames), 3)))[k] = pos[name] + rot[name] @ end
            out.setdefault(name, np.empty((len(frames), 3)))[k] = pos[name]
    return out


@pytest.fixture(scope="module")
def walk() -> np.ndarray:
    return walking_turning(30).astype(np.float64)


@pytest.mark.parametrize("rig", TARGET_RIGS)
def test_bvh_forward_kinematics_and_round_trip(tmp_path, walk, rig):
    path = write_bvh(tmp_path / f"{rig}.bvh", walk, FPS, rig)
    frames = [0, 11, 29]
    fk = bvh_fk(path, frames)
    for kit, name in read_map(rig).items():
        got = fk[name] * UNIT_MM[rig]
        err = np.linalg.norm(got - walk[frames, JOINT_INDEX[kit]], axis=-1).max()
        assert err < 0.05, (rig, kit, name, err)
    back = read_bvh(path, rig=rig)
    assert back.fps == pytest.approx(FPS) and np.abs(back.positions - walk).max() < 0.05


def test_mixamo_names_and_hierarchy(tmp_path, walk):
    rig = load_target_rig("mixamo").rig
    assert len(rig.joints) == 65 and rig.names[0] == "mixamorig:Hips"
    parent = {n: rig.names[p] for n, p in zip(rig.names, rig.parents, strict=True) if p >= 0}
    for child, par in MIXAMO_PARENTS.items():
        assert parent[f"mixamorig:{child}"] == f"mixamorig:{par}", child
    digits = ("Thumb", "Index", "Middle", "Ring", "Pinky")
    fingers = [f"mixamorig:{s}Hand{f}{k}" for s in ("Left", "Right") for f in digits for k in range(1, 5)]
    assert set(fingers) <= set(rig.names)


def test_smpl_names_order_and_parents():
    rig = load_target_rig("smpl").rig
    assert rig.names == SMPL_HUMANML3D and rig.parents == SMPL_PARENTS
    gltf = positions_to_gltf(walking_turning(3), FPS, "smpl")
    assert [gltf.nodes[i].name for i in gltf.skins[0].joints] == list(SMPL_HUMANML3D)


@pytest.mark.parametrize("rig", TARGET_RIGS)
def test_t_pose_rest_and_units(walk, rig):
    """Rest (all rotations identity): arms out along +-x, legs down, spine up; the file units are the rig's."""
    target = load_target_rig(rig)
    pose = solve(target.rig, walk)
    off = {n: pose.offsets[i] for i, n in enumerate(target.rig.names)}
    m = read_map(rig)
    for kit, direction in (("LE", (1, 0, 0)), ("RW", (-1, 0, 0)), ("LK", (0, -1, 0)), ("RA", (0, -1, 0)),
                           ("BT", (0, 1, 0)), ("BUN", (0, 1, 0))):  # fmt: skip
        v = off[m[kit]]
        assert np.dot(v / np.linalg.norm(v), direction) > 0.999, (rig, kit, v)
    assert target.scale_to_mm == UNIT_MM[rig]


def test_bvh_units(tmp_path, walk):
    """The hip height (95 cm in this motion) as each rig's file writes it: cm, cm, m."""
    for rig, height in (("kinetext", 95.0), ("mixamo", 95.0), ("smpl", 0.95)):
        path = write_bvh(tmp_path / f"{rig}.bvh", walk[:2], FPS, rig)
        first = path.read_text().split("MOTION")[1].splitlines()[3].split()
        assert float(first[1]) == pytest.approx(height, rel=1e-3), rig


def test_joints_kinetext_lacks_are_at_rest(tmp_path, walk):
    """Mixamo's fingers and head top keep their rest rotation (identity) in every frame; the Spine1 kinetext
    lacks lies half-way up the lower back."""
    rig = load_target_rig("mixamo").rig
    pose = solve(rig, walk)
    rest_joints = [i for i, j in enumerate(rig.joints) if j.at is None]
    assert len(rest_joints) == 41  # 40 finger joints and HeadTop_End
    eye = np.broadcast_to(np.eye(3), pose.local[:, rest_joints].shape)
    np.testing.assert_allclose(pose.local[:, rest_joints], eye, atol=1e-12)
    spine1 = pose.positions()[:, rig.index("mixamorig:Spine1")]
    np.testing.assert_allclose(spine1, 0.5 * (walk[:, JOINT_INDEX["BP"]] + walk[:, JOINT_INDEX["BT"]]), atol=1e-6)


def test_a_pelvis_that_is_not_rigid_costs_the_hips_only_that(walk):
    """On rigs with no helper joints in the pelvis the hips sit at their median place in the pelvis frame: a hip
    that wobbles by d mm in the motion is off by about d, and the legs below by no more."""
    p = walk.copy()
    wobble = 4.0 * np.sin(np.arange(len(p)) / 2.0)
    legs = [JOINT_INDEX[n] for n in ("LH", "LK", "LA", "LMrot", "LF")]
    p[:, legs, 0] += wobble[:, None]  # the left hip (and its leg, rigidly) slides sideways by up to 4 mm
    for rig in ("mixamo", "smpl"):
        target = load_target_rig(rig).rig
        pos = solve(target, p).positions()
        m = read_map(rig)
        err = {k: np.linalg.norm(pos[:, target.index(m[k])] - p[:, JOINT_INDEX[k]], axis=-1).max() for k in m
               if m[k] in target.names}  # fmt: skip
        assert err["LH"] < 4.5 and max(err[k] for k in ("LK", "LA", "LMrot")) <= err["LH"] + 0.1, (rig, err)
        assert max(err[k] for k in ("BLN", "LW", "RW", "RA", "BUN")) < 0.01


def test_unknown_rig_is_refused():
    with pytest.raises(ValueError, match=r"--rig 'bandai': unknown rig \(known: kinetext, mixamo, smpl\)"):
        check_rig_name("bandai")


def test_docs_show_each_rig_mapping():
    """docs/generation.md's export section has a row per KIT joint naming its mixamo and smpl joints."""
    text = (ROOT / "docs" / "generation.md").read_text()
    rows = {line.split("|")[1].strip().strip("`"): line for line in text.splitlines() if line.startswith("| `")}
    for kit in JOINT_NAMES:
        assert kit in rows, kit
        for rig in ("mixamo", "smpl"):
            name = read_map(rig)[kit]
            if not name.endswith("_end"):
                assert name.replace("mixamorig:", "") in rows[kit], (rig, kit, name)


def test_generate_writes_each_rig(tmp_path):
    from model_fixtures import toy_glove_checkpoint

    from kinetext import cli
    from kinetext.io.bvh import parse_bvh

    ckpt = toy_glove_checkpoint(tmp_path / "toy.safetensors")
    argv = ["generate", "a person walks", "--checkpoint", str(ckpt), "--seconds", "2", "--quiet"]
    for rig, root in (("mixamo", "mixamorig:Hips"), ("smpl", "pelvis")):
        out = tmp_path / f"{rig}.bvh"
        assert cli.main([*argv, "--rig", rig, "-o", str(out), "-o", str(tmp_path / f"{rig}.glb")]) == 0
        assert parse_bvh(out).joints[0].name == root
        assert (tmp_path / f"{rig}.glb").stat().st_size > 1000
    assert cli.main([*argv, "--rig", "bandai", "-o", str(tmp_path / "x.bvh")]) == 1  # a rig kinetext only reads
    assert not (tmp_path / "x.bvh").exists()
