"""BVH reader: FK against hand-computed answers (channel orders, rotation orders, position channels),
joint-space resampling, rig maps and axes, errors; all real Bandai clips."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from synthetic_data import bvh_text, write_kit_bvh

from kinetext.io.bvh import euler_to_quat, parse_bvh, read_bvh
from kinetext.motion.types import MotionFormatError
from kinetext.skeleton import JOINT_INDEX, KIT

POS = ["Xposition", "Yposition", "Zposition"]


def chain(root_channels, child_channels=("Zrotation", "Xrotation", "Yrotation"), child_offset=(0, 10, 0)):
    return [
        {"name": "Hips", "parent": -1, "offset": (0, 0, 0), "channels": list(root_channels), "end": None},
        {"name": "Leg", "parent": 0, "offset": child_offset, "channels": list(child_channels), "end": (0, 5, 0)},
    ]


def fk(tmp_path, joints, frames, name="a.bvh", frame_time=1 / 30):
    p = tmp_path / name
    p.write_text(bvh_text(joints, np.asarray(frames, float), frame_time))
    data = parse_bvh(p)
    return data, data.global_transforms()[1]


def test_translation_and_rotation_known_answer(tmp_path):
    data, pos = fk(tmp_path, chain(POS + ["Zrotation", "Xrotation", "Yrotation"]), [[1, 2, 3, 90, 0, 0, 0, 0, 0]])
    assert data.names == ["Hips", "Leg", "Leg_end"] and data.fps == pytest.approx(30)
    np.testing.assert_allclose(pos[0], [[1, 2, 3], [-9, 2, 3], [-14, 2, 3]], atol=1e-9)


@pytest.mark.parametrize(
    ("order", "expected"),
    [
        (["Xrotation", "Yrotation", "Zrotation"], [10, 0, 0]),  # R = Rx(90) Ry(90): (0,0,10) -> (10,0,0)
        (["Yrotation", "Xrotation", "Zrotation"], [0, -10, 0]),  # R = Ry(90) Rx(90): (0,0,10) -> (0,-10,0)
    ],
)
def test_rotation_order_is_intrinsic_in_listed_order(tmp_path, order, expected):
    angles = {"Xrotation": 90, "Yrotation": 90, "Zrotation": 0}
    _, pos = fk(
        tmp_path, chain(POS + order, child_offset=(0, 0, 10)), [[0, 0, 0] + [angles[c] for c in order] + [0] * 3]
    )
    np.testing.assert_allclose(pos[0, 1], expected, atol=1e-9)


def test_rotation_before_position_channels_and_child_positions(tmp_path):
    # channels listed rotation-first; the child has position channels that replace its OFFSET
    joints = chain(["Zrotation", "Yrotation", "Xrotation"] + POS, child_channels=POS + ["Xrotation"])
    _, pos = fk(tmp_path, joints, [[0, 0, 90, 5, 0, 0, 0, 0, 7, 0]])
    # root at (5,0,0) rotated Rx(90); child local translation (0,0,7) -> Rx(90) -> (0,-7,0)
    np.testing.assert_allclose(pos[0, 1], [5, -7, 0], atol=1e-9)


@pytest.mark.parametrize("axes", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
def test_euler_matches_scipy(axes):
    a = np.random.default_rng(0).uniform(-180, 180, size=(50, 3))
    q = euler_to_quat(axes, a)
    ref = Rotation.from_euler(axes, a, degrees=True)
    assert (Rotation.from_quat(q).inv() * ref).magnitude().max() < 1e-9


def test_resampling_in_joint_space_keeps_bones_rigid(tmp_path):
    # the root spins about y at 9 deg per 30 fps frame; at 12.5 Hz, frame k is source time 2.4 k
    n = 31
    frames = [[0, 0, 0, 0, 9 * t, 0, 0, 0, 0] for t in range(n)]
    data, _ = fk(tmp_path, chain(POS + ["Zrotation", "Yrotation", "Xrotation"], child_offset=(0, 0, 10)), frames)
    _, pos = data.global_transforms(fps=12.5)
    assert pos.shape[0] == 13
    a = np.deg2rad(9 * 2.4 * np.arange(13))
    # (the file stores 1/30 s to 8 decimals, so source times are off by ~1e-7 frames)
    np.testing.assert_allclose(pos[:, 1], np.stack([10 * np.sin(a), 0 * a, 10 * np.cos(a)], -1), atol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(pos[:, 1] - pos[:, 0], axis=-1), 10, atol=1e-9)
    # an integer ratio decimates exactly: 30 -> 10 fps keeps every 3rd frame
    np.testing.assert_allclose(data.global_transforms(fps=10.0)[1], data.global_transforms()[1][::3], atol=1e-12)


@pytest.mark.parametrize(("up", "forward"), [("+y", "+z"), ("+z", "+y"), ("+z", "-x")])
def test_rig_map_axes_and_scale(tmp_path, up, forward):
    rig, expected = write_kit_bvh(tmp_path / "kit.bvh", up, forward)
    m = read_bvh(tmp_path / "kit.bvh", rig=str(rig))
    assert m.fps == pytest.approx(30) and m.frames == 3
    np.testing.assert_allclose(m.positions, expected, atol=1e-3)


def test_matches_the_bvh_package_channels(bandai_dir):
    from bvh import Bvh

    f = next(iter(sorted(bandai_dir.glob("Bandai-Namco-Research-Motiondataset-1/data/*.bvh"))))
    ours = parse_bvh(f)
    ref = Bvh(f.read_text())
    assert ours.motion.shape == (ref.nframes, len(ref.frames[0]))
    np.testing.assert_allclose(ours.motion, np.array(ref.frames, float))
    assert [j.name for j in ours.joints if not j.is_end_site] == ref.get_joints_names()


def test_errors_name_file_line_and_field(tmp_path):
    p = tmp_path / "bad.bvh"
    good = bvh_text(chain(POS + ["Zrotation", "Xrotation", "Yrotation"]), np.zeros((2, 9)))
    p.write_text(good.replace("Yrotation\n", "Wrotation\n", 1))
    with pytest.raises(MotionFormatError, match=r"bad\.bvh: line 5: unknown channel 'Wrotation'"):
        parse_bvh(p)
    p.write_text(good.replace("Frames: 2", "Frames: 3"))
    with pytest.raises(MotionFormatError, match="header says 3 frames but the file has 2"):
        parse_bvh(p)
    lines = good.splitlines()
    lines[-1] = lines[-1] + " 1.0"
    p.write_text("\n".join(lines))
    with pytest.raises(MotionFormatError, match="frame 1: 10 values, the hierarchy declares 9 channels"):
        parse_bvh(p)
    p.write_text(good.replace("MOTION", "MOTON"))
    with pytest.raises(MotionFormatError, match="no MOTION section"):
        parse_bvh(p)
    with pytest.raises(MotionFormatError, match="no such rig map"):
        read_bvh(tmp_path / "bad.bvh", rig="nonexistent")


def test_all_bandai_clips_parse_with_rigid_bones(bandai_loaded):
    items, loaded, skipped = bandai_loaded
    assert len(items) == 3076
    assert not skipped, [f"{s.id}: {s.reason}" for s in skipped[:5]]
    rigid = [j - 1 for j in range(1, 21) if KIT.names[j] not in ("LS", "RS")]  # shoulders hang off a clavicle
    worst = 0.0
    for c in loaded:
        assert c.positions.shape[1:] == (21, 3) and np.isfinite(c.positions).all()
        lengths = KIT.bone_lengths(c.positions)
        worst = max(worst, float(np.ptp(lengths[:, rigid], axis=0).max()))
    assert worst < 0.5, f"a rigid bone changes length by {worst:.2f} mm"


def test_bandai_walking_at_human_walking_speed(bandai_loaded):
    _, loaded, _ = bandai_loaded
    speeds = []
    for c in loaded:
        if c.labels["content"] == "walk":
            root = c.positions[:, JOINT_INDEX["root"], [0, 2]]
            speeds.append(np.linalg.norm(root[-1] - root[0]) / ((len(root) - 1) / 12.5) / 1000.0)  # m/s
    speeds = np.array(speeds)
    assert len(speeds) > 100
    assert 0.8 < np.median(speeds) < 1.8, np.median(speeds)
    assert np.mean((speeds > 0.4) & (speeds < 2.5)) > 0.9
