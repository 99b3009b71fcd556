"""The paper's metrics on hand-made sequences with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from kinetext.evaluation import metrics, protocols
from kinetext.skeleton import NUM_JOINTS, TABLE_ROWS


def _random_motion(rng: np.random.Generator, frames: int) -> np.ndarray:
    base = rng.normal(0, 300, size=(1, NUM_JOINTS, 3))
    walk = np.cumsum(rng.normal(0, 10, size=(frames, 1, 3)), axis=0)
    return (base + walk + rng.normal(0, 5, size=(frames, NUM_JOINTS, 3))).astype(np.float32)


@pytest.fixture
def motions() -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [_random_motion(rng, t) for t in (20, 35, 7)]


def test_row_names_follow_the_paper():
    assert metrics.table_row_names() == [
        "Trajectory",
        "Root",
        "Torso",
        "Pelvis",
        "Neck",
        "Left Arm",
        "Right Arm",
        "Left Hip",
        "Right Hip",
        "Left Foot",
        "Right Foot",
        "Mean w/o trajectory",
        "Mean",
    ]
    joints = sorted(j for row in TABLE_ROWS.values() for j in row)
    assert joints == list(range(NUM_JOINTS))  # the rows partition the skeleton


def test_identical_motion_gives_zero(motions):
    ape = metrics.ape_table(motions, motions)
    ave = metrics.ave_table(motions, motions)
    assert all(v == 0.0 for v in ape.values())
    assert all(v == 0.0 for v in ave.values())


@pytest.mark.parametrize("d", [1.0, 37.5])
def test_constant_offset_gives_ape_d_and_ave_zero(motions, d):
    direction = np.array([2.0, -1.0, 2.0]) / 3.0  # unit vector
    gen = [m + d * direction for m in motions]
    ape = metrics.ape_per_joint(motions, gen)
    np.testing.assert_allclose(ape, d, rtol=1e-5)
    table = metrics.ape_table(motions, gen)
    np.testing.assert_allclose(table["Mean w/o trajectory"], d, rtol=1e-5)
    # the trajectory only sees the ground-plane part of the offset: |(2, 2)/3| d
    np.testing.assert_allclose(table["Trajectory"], d * np.hypot(2, 2) / 3, rtol=1e-5)
    np.testing.assert_allclose(metrics.ave_per_joint(motions, gen), 0.0, atol=1e-3)


def test_static_versus_moving_gives_the_variance():
    t = 11
    static = np.zeros((t, NUM_JOINTS, 3))
    moving = np.zeros((t, NUM_JOINTS, 3))
    moving[:, :, 0] = np.arange(t)[:, None] * 10.0  # x moves 10 mm per frame, every joint
    expected = np.var(np.arange(t) * 10.0, ddof=1)  # 1/(T-1): 1100 mm^2 for T = 11
    assert expected == pytest.approx(1100.0)
    np.testing.assert_allclose(metrics.ave_per_joint([static], [moving]), expected)
    assert metrics.trajectory_ave([static], [moving]) == pytest.approx(expected)
    # moving along x and z: the variance vector is (v, 0, v), its norm sqrt(2) v
    moving[:, :, 2] = moving[:, :, 0]
    np.testing.assert_allclose(metrics.ave_per_joint([static], [moving]), np.sqrt(2) * expected)


def test_averaging_is_per_sequence_first():
    short = np.zeros((2, NUM_JOINTS, 3))
    long = np.zeros((8, NUM_JOINTS, 3))
    gen_short = short + [3.0, 0, 0]
    gen_long = long + [0, 0, 0]
    # per sequence means 3 and 0 -> 1.5 (not 6/10 pooled over frames)
    np.testing.assert_allclose(metrics.ape_per_joint([short, long], [gen_short, gen_long]), 1.5)


def test_rows_and_means():
    per_joint = np.arange(NUM_JOINTS, dtype=float)
    rows = metrics.table_rows(per_joint, trajectory=100.0)
    assert rows["Neck"] == pytest.approx(3.5)
    assert rows["Left Foot"] == pytest.approx(np.mean([12, 13, 14, 15]))
    joint_rows = [rows[name] for name in TABLE_ROWS]
    assert rows["Mean w/o trajectory"] == pytest.approx(np.mean(joint_rows))
    assert rows["Mean"] == pytest.approx((sum(joint_rows) + 100.0) / 11)


def test_paper_means_are_reproduced_from_its_rows():
    # Ours, APE, appendix table: Trajectory 1.22 and the 10 joint rows; table_rows must give 11.07 and 10.17
    paper = dict(zip(TABLE_ROWS, [3.21, 5.90, 6.60, 15.01, 16.94, 16.40, 6.21, 6.22, 16.97, 17.22], strict=True))
    per_joint = np.zeros(NUM_JOINTS)
    for name, joints in TABLE_ROWS.items():
        per_joint[list(joints)] = paper[name]  # every joint of a row at the row's value: the row mean is that value
    rows = metrics.table_rows(per_joint, trajectory=1.22)
    assert rows["Mean w/o trajectory"] == pytest.approx(11.07, abs=0.005)
    assert rows["Mean"] == pytest.approx(10.17, abs=0.005)
    assert rows["Trajectory"] == 1.22 and rows["Right Foot"] == pytest.approx(17.22)


def test_shape_errors_are_clear(motions):
    with pytest.raises(ValueError, match="sequence 1"):
        metrics.ape_table(motions, [motions[0], motions[1][:-1], motions[2]])
    with pytest.raises(ValueError, match="3 ground-truth sequences but 2"):
        metrics.ave_table(motions, motions[:2])
    with pytest.raises(ValueError, match=r"\(frames, 21, 3\)"):
        metrics.ape_table([np.zeros((5, 20, 3))], [np.zeros((5, 20, 3))])


def test_cee_and_see_known_values():
    zs = np.array([[1.0, 0.0], [0.0, 2.0]])
    zp = np.array([[0.0, 0.0], [0.0, 0.0]])
    # CEE: (1 + 2) / (M N) = 3 / 4
    assert metrics.cee(zs, zp) == pytest.approx(0.75)
    # SEE: G_s = [[1,0],[0,0]] and [[0,0],[0,4]]; rows' norms 1, 0, 0, 4 -> 5 / 4
    assert metrics.see(zs, zp) == pytest.approx(1.25)
    assert metrics.cee(zs, zs) == 0.0 and metrics.see(zs, zs) == 0.0
    g = metrics.gram(zs)
    np.testing.assert_array_equal(g[1], [[0, 0], [0, 4]])
    # the sign of a code does not change its Gram matrix: SEE ignores it, CEE does not
    assert metrics.see(zs, -zs) == 0.0 and metrics.cee(zs, -zs) > 0


def test_models_without_codes_are_not_available():
    assert metrics.cee_see(None, None) == {"CEE": "n/a", "SEE": "n/a"}
    assert metrics.cee_see(np.ones((2, 3)), None)["SEE"] == "n/a"


def test_paper_protocol_bundles_everything(motions):
    gen = [m + 5.0 for m in motions]
    result = protocols.paper_protocol(motions, gen, np.ones((3, 4)), np.zeros((3, 4)))
    # CEE: |1 - 0| per feature; SEE: each row of the all-ones 4 x 4 Gram matrix has norm 2
    assert result.cee == pytest.approx(1.0) and result.see == pytest.approx(2.0)
    assert result.ape["Root"] == pytest.approx(5.0 * np.sqrt(3), rel=1e-5)
    assert len(result.per_joint_ape) == NUM_JOINTS
    assert protocols.paper_protocol(motions, gen).cee == "n/a"


def test_pose_in_the_characters_frame_ignores_the_trajectory():
    from kinetext.motion.representation import to_features

    rng = np.random.default_rng(4)
    rest = rng.normal(0, 200, size=(NUM_JOINTS, 3))
    rest[:, 1] += 1000
    t = 20
    gt = np.repeat(rest[None], t, axis=0) + rng.normal(0, 5, size=(t, NUM_JOINTS, 3))
    drift = gt.copy()
    drift[..., 0] += np.arange(t)[:, None] * 25.0  # the same poses, sliding sideways 25 mm per frame
    r = protocols.paper_protocol([gt], [drift], gt_features=[to_features(gt)], gen_features=[to_features(drift)])
    assert r.ape["Mean w/o trajectory"] > 100  # the global rows see the slide in every joint
    assert r.ape_local["Mean w/o trajectory"] < 1e-2  # the pose rows do not
    assert r.ape_local["Trajectory"] == r.ape["Trajectory"] > 100
    assert r.ave_local["Left Arm"] < 1e-2
    assert protocols.paper_protocol([gt], [drift]).ape_local == {}  # without features: not computed
