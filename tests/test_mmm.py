"""KIT-ML raw reader: FK on the MMM model scaled by subject height, chain order, z-up -> y-up; the real 00001."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_data import MMM_OFFSETS, write_mmm_model, write_mmm_motion

from kinetext.io.mmm import MMMModel, parse_mmm_motion, read_annotations, read_mmm
from kinetext.motion.representation import put_on_floor, to_features
from kinetext.motion.resample import resample
from kinetext.motion.types import MotionFormatError
from kinetext.skeleton import JOINT_INDEX as J
from kinetext.skeleton import JOINT_NAMES, KIT, PARENTS


def mmm_to_kit(v) -> np.ndarray:
    x, y, z = v
    return np.array([-x, z, y], dtype=np.float64)


def rest_pose(height: float, root=(0.0, 0.0, 1000.0)) -> np.ndarray:
    """Expected kinetext positions of the synthetic model at zero angles."""
    out = np.zeros((21, 3))
    for i, name in enumerate(JOINT_NAMES):
        base = out[PARENTS[i]] if PARENTS[i] >= 0 else mmm_to_kit(root)
        out[i] = base + (mmm_to_kit(MMM_OFFSETS[name]) * height if i else 0)
    return out


@pytest.fixture
def model(tmp_path):
    return MMMModel.load(write_mmm_model(tmp_path / "mmm.xml"))


def test_rest_pose_scaled_by_height_root_unscaled(tmp_path, model):
    root = np.array([[0.0, 0.0, 1000.0], [10.0, 20.0, 1000.0]])
    for h in (1.0, 1.5):
        m = read_mmm(write_mmm_motion(tmp_path / f"h{h}_mmm.xml", root, height=h), model)
        assert m.fps == pytest.approx(100.0) and m.frames == 2 and m.meta["height_m"] == h
        np.testing.assert_allclose(m.positions[0], rest_pose(h), atol=1e-3)
        # the root translation is not scaled, the bones are
        np.testing.assert_allclose(
            m.positions[1] - m.positions[0], np.tile(mmm_to_kit((10, 20, 0)), (21, 1)), atol=1e-3
        )
    a, b = (KIT.bone_lengths(read_mmm(tmp_path / f"h{h}_mmm.xml", model).positions[0]) for h in (1.0, 1.5))
    np.testing.assert_allclose(b, 1.5 * a, rtol=1e-5)
    # left is +x in kinetext: the left hip (MMM x = -50) ends at +50
    assert m.positions[0, J["LH"], 0] > m.positions[0, J["RH"], 0]


def test_dof_rotation_and_root_yaw(tmp_path, model):
    # knee DOF (axis: MMM x, the body's right) at +90 deg swings the shin forward (kinetext +z)
    root = np.array([[0.0, 0.0, 1000.0]])
    m = read_mmm(write_mmm_motion(tmp_path / "k_mmm.xml", root, dofs={"LK_dof": np.array([np.pi / 2])}), model)
    shin = m.positions[0, J["LA"]] - m.positions[0, J["LK"]]
    np.testing.assert_allclose(shin, [0, 0, 246], atol=1e-3)
    # a DOF earlier in the chain moves everything below it: the hip DOF rotates knee and ankle
    m = read_mmm(write_mmm_motion(tmp_path / "h_mmm.xml", root, dofs={"LH_dof": np.array([np.pi / 2])}), model)
    np.testing.assert_allclose(m.positions[0, J["LA"]] - m.positions[0, J["LH"]], [0, 0, 491], atol=1e-3)
    # root yaw +90 deg about MMM z: the body's forward (MMM +y) turns to MMM -x, i.e. kinetext +x
    rr = np.array([[0.0, 0.0, np.pi / 2]])
    m = read_mmm(write_mmm_motion(tmp_path / "y_mmm.xml", root, root_rotations=rr), model)
    toe = m.positions[0, J["LF"]] - m.positions[0, J["LA"]]
    assert toe[0] > 100 and abs(toe[2]) < 1e-3


def test_bad_files_name_the_problem(tmp_path, model):
    p = write_mmm_motion(tmp_path / "a_mmm.xml", np.zeros((3, 3)))
    text = p.read_text().replace(
        "<RootPosition>0.00000 0.00000 0.00000</RootPosition>", "<RootPosition>0 0</RootPosition>", 1
    )
    p.write_text(text)
    with pytest.raises(MotionFormatError, match="frame 0.*RootPosition.*2 values"):
        parse_mmm_motion(p)
    p.write_text("<MMM><Motion")
    with pytest.raises(MotionFormatError, match="invalid XML"):
        parse_mmm_motion(p)
    q = write_mmm_motion(tmp_path / "b_mmm.xml", np.zeros((2, 3)), dofs={"XYZ_joint": np.zeros(2)})
    with pytest.raises(MotionFormatError, match="XYZ_joint"):
        read_mmm(q, model)
    q.write_text(q.read_text().replace("<Height>1.0</Height>", "<Height>170</Height>"))
    with pytest.raises(MotionFormatError, match="Height"):
        parse_mmm_motion(q)
    (tmp_path / "n.json").write_text('{"a": 1}')
    with pytest.raises(MotionFormatError, match="list of sentences"):
        read_annotations(tmp_path / "n.json")


def test_real_00001_plausible_body_moving_forward(kitml_dir):
    m = read_mmm(kitml_dir / "00001_mmm.xml", kitml_dir / "mmm.xml")
    assert read_annotations(kitml_dir / "00001_annotations.json") == ["A person is walking forwards."]
    assert m.fps == pytest.approx(100.0) and m.meta["height_m"] == pytest.approx(1.82)
    p = put_on_floor(resample(m, 12.5).positions)
    assert len(p) == (m.frames - 1) // 8 + 1
    top = float(np.median(p[:, J["BUN"], 1]))
    assert 1500 < top < 2000, f"upper neck at {top:.0f} mm for a 1.82 m subject"
    legs = np.median(KIT.bone_lengths(p)[:, [J["LK"] - 1, J["LA"] - 1]].sum(axis=1))
    assert 800 < legs < 1000  # thigh + shin of a 1.82 m person
    assert np.ptp(KIT.bone_lengths(p), axis=0).max() < 1.0  # rigid bones
    f = to_features(p)
    forward, sideways = f[:, 62].mean() * 12.5, f[:, 61].mean() * 12.5  # mm/s in the local frame
    assert forward > 250 and abs(sideways) < 0.2 * forward, (forward, sideways)
