"""BVH export: round trip through kinetext's reader, the third-party `bvh` parser, continuity, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from blender_run import bvh_in_blender, y_up_mm
from scipy.spatial.transform import Rotation

from kinetext.io.bvh import parse_bvh, read_bvh
from kinetext.io.bvh_write import HELPERS, MM_PER_UNIT, positions_to_bvh, write_bvh
from kinetext.skeleton import JOINT_NAMES, PARENTS

TOLERANCE_MM = 0.05  # beyond the bone-length change, from rounding the text (5 decimals of cm / degree)


def _chain_deviation(p: np.ndarray) -> np.ndarray:
    """(T,21) sum along each joint's chain of |bone length - median|: the error fixed bone lengths must allow."""
    dev = np.zeros(p.shape[:2])
    for j in range(1, len(PARENTS)):
        length = np.linalg.norm(p[:, j] - p[:, PARENTS[j]], axis=-1)
        dev[:, j] = dev[:, PARENTS[j]] + np.abs(length - np.median(length))
    return dev


def _tpose() -> np.ndarray:
    """A code-made standing pose (21,3) mm, feet on the floor, facing +z, left = +x."""
    p = np.zeros((21, 3))
    offsets = {
        "BP": (0, 150, -10),
        "BT": (0, 120, 0),
        "BLN": (0, 200, 10),
        "BUN": (0, 100, 10),
        "LS": (170, -20, -10),
        "LE": (280, 0, 0),
        "LW": (250, 0, 0),
        "RS": (-170, -20, -10),
        "RE": (-280, 0, 0),
        "RW": (-250, 0, 0),
        "LH": (90, -60, 0),
        "LK": (0, -420, 10),
        "LA": (0, -400, -20),
        "LMrot": (0, -60, 120),
        "LF": (0, -10, 60),
        "RH": (-90, -60, 0),
        "RK": (0, -420, 10),
        "RA": (0, -400, -20),
        "RMrot": (0, -60, 120),
        "RF": (0, -10, 60),
    }
    for j, name in enumerate(JOINT_NAMES[1:], start=1):
        p[j] = p[PARENTS[j]] + offsets[name]
    p[:, 1] -= p[:, 1].min()
    return p


@pytest.fixture(scope="module")
def bandai_walk(bandai_dir):
    m = read_bvh(bandai_dir / "Bandai-Namco-Research-Motiondataset-2" / "data" / "dataset-2_walk_elderly_004.bvh")
    return m.positions[:240], m.fps


def test_round_trip_on_a_real_clip(tmp_path, bandai_walk):
    pos, fps = bandai_walk
    path = write_bvh(tmp_path / "walk.bvh", pos, fps)
    back = read_bvh(path, rig="kinetext")
    assert back.frames == len(pos)
    assert back.fps == pytest.approx(fps, rel=1e-7)
    err = np.linalg.norm(back.positions - pos, axis=-1)
    assert err.max() < 0.5, err.max()  # this clip's bones are rigid: the export is exact to rounding
    assert np.all(err <= _chain_deviation(pos) + TOLERANCE_MM)


def test_round_trip_error_is_only_the_bone_length_change(tmp_path, bandai_walk):
    pos, fps = bandai_walk
    rng = np.random.default_rng(0)
    # stretch every bone by a smooth per-frame factor (as a generated motion would), keeping directions
    t = np.arange(len(pos))[:, None]
    factor = 1.0 + 0.03 * np.sin(t / 7.0 + rng.uniform(0, 6, size=(1, 20)))
    noisy = pos.astype(np.float64).copy()
    for j in range(1, 21):
        noisy[:, j] = noisy[:, PARENTS[j]] + (pos[:, j] - pos[:, PARENTS[j]]) * factor[:, j - 1 : j]
    back = read_bvh(write_bvh(tmp_path / "noisy.bvh", noisy, fps), rig="kinetext").positions
    err = np.linalg.norm(back - noisy, axis=-1)
    bound = _chain_deviation(noisy)
    assert np.all(err <= bound + TOLERANCE_MM), (err - bound).max()
    assert err[:, 0].max() < 0.01  # the root translation is exact


def test_third_party_parser_reads_the_file(tmp_path, bandai_walk):
    bvh = pytest.importorskip("bvh")
    pos, fps = bandai_walk
    path = write_bvh(tmp_path / "walk.bvh", pos[:50], fps)
    mocap = bvh.Bvh(path.read_text())
    assert mocap.nframes == 50
    assert mocap.frame_time == pytest.approx(1 / fps, rel=1e-7)
    names = mocap.get_joints_names()
    assert set(JOINT_NAMES) <= set(names)
    assert set(names) - set(JOINT_NAMES) == set(HELPERS)
    ours = parse_bvh(path)
    root_xyz = mocap.frame_joint_channels(10, "root", ["Xposition", "Yposition", "Zposition"])
    np.testing.assert_allclose(np.array(root_xyz) * MM_PER_UNIT, pos[10, 0], atol=1e-3)
    col = 0
    for j in ours.joints:
        if j.name == "LK":
            break
        col += len(j.channels)
    lk = mocap.frame_joint_channels(10, "LK", ["Zrotation", "Xrotation", "Yrotation"])
    np.testing.assert_allclose(lk, ours.motion[10, col : col + 3])
    assert mocap.joint_parent("LK").name == "LH"
    assert mocap.joint_parent("LH").name == "root_LH"


def test_spinning_walk_has_continuous_channels_and_exact_positions(tmp_path):
    base = _tpose()
    n = 200
    yaw = np.linspace(0, 4 * np.pi, n)  # two full turns: every Euler angle crosses +-180 degrees
    rot = Rotation.from_euler("y", yaw[:, None]).as_matrix()  # (n, 3, 3)
    path_xz = np.stack([np.sin(yaw) * 500, 0 * yaw, yaw * 300], -1)
    pos = np.einsum("nij,kj->nki", rot, base) + path_xz[:, None]
    text = positions_to_bvh(pos, fps=12.5)
    assert "Frame Time: 0.080000000" in text
    path = tmp_path / "spin.bvh"
    path.write_text(text)
    data = parse_bvh(path)
    assert np.abs(np.diff(data.motion[:, 3:], axis=0)).max() < 10.0  # degrees per frame: no +-360 jumps
    back = read_bvh(path, rig="kinetext").positions
    assert np.linalg.norm(back - pos, axis=-1).max() < TOLERANCE_MM


def test_hierarchy_is_rest_t_pose_with_end_sites(tmp_path):
    pos = np.repeat(_tpose()[None], 3, axis=0)
    path = write_bvh(tmp_path / "t.bvh", pos, fps=30)
    data = parse_bvh(path)
    le = data.joints[data.index("LE")]
    assert le.offset[0] == pytest.approx(28.0) and abs(le.offset[1]) < 1e-6  # along +x, in cm
    ends = [j for j in data.joints if j.is_end_site]
    assert {data.joints[j.parent].name for j in ends} == {"BUN", "LW", "RW", "LF", "RF"}
    assert data.joints[0].channels[:3] == ["Xposition", "Yposition", "Zposition"]
    assert all(j.channels == ["Zrotation", "Xrotation", "Yrotation"] for j in data.joints[1:] if not j.is_end_site)


def test_bad_input_is_named():
    with pytest.raises(ValueError, match=r"\(frames>0, 21, 3\)"):
        positions_to_bvh(np.zeros((4, 20, 3)), 30)
    p = np.repeat(_tpose()[None], 2, axis=0)
    with pytest.raises(ValueError, match="fps"):
        positions_to_bvh(p, 0)
    p[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        positions_to_bvh(p, 30)


def test_blender_imports_at_the_right_speed(tmp_path, bandai_walk):
    """Debian's Blender, headless (tests/blender_run.py), imports the BVH at the clip's rate, the joints in place."""
    pos, fps = bandai_walk
    pos = pos[:40]
    path = write_bvh(tmp_path / "walk.bvh", pos, fps)
    frames = (0, 17, 39)
    blender = bvh_in_blender(path, frames, tmp_path / "blender")
    assert blender.result == ["FINISHED"]
    assert blender.fps == pytest.approx(fps, rel=1e-6)
    got = y_up_mm(blender.heads)
    for k, t in enumerate(frames):
        assert np.linalg.norm(got[k] - pos[t], axis=-1).max() < 1.0, t
