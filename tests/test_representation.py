"""The representation (paper 4.1), its exact inverse, resampling and contacts."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from synthetic_motion import t_pose, walking_turning, yaw

from kinetext.motion.contacts import foot_contacts
from kinetext.motion.representation import (
    FEATURE_DIM,
    facing_angles,
    from_features,
    initial_state,
    part_channels,
    put_on_floor,
    to_features,
)
from kinetext.motion.resample import integer_ratio, resample, resample_positions
from kinetext.motion.types import Motion
from kinetext.skeleton import JOINT_INDEX


def test_feature_layout_and_canonical_facing():
    p = np.repeat(yaw(t_pose(), 0.7)[None], 5, axis=0) + np.array([300.0, 0, -200.0])
    f = to_features(p)
    assert f.shape == (5, FEATURE_DIM) and f.dtype == np.float32
    assert f[0, 0] == pytest.approx(950)
    np.testing.assert_allclose(facing_angles(p), 0.7, atol=1e-6)
    # local frame: the left shoulder (joint 5) lies at +x, the toes at +z, whatever the global heading
    ls = f[0, 1 + 3 * 4 : 1 + 3 * 5]
    np.testing.assert_allclose(ls, [180, 1420, 0], atol=1e-3)
    lf = f[0, 1 + 3 * 14 : 1 + 3 * 15]
    np.testing.assert_allclose(lf, [100, 10, 180], atol=1e-3)
    np.testing.assert_allclose(f[:, 61:], 0, atol=1e-4)  # standing still


def test_trajectory_channels_are_local_velocity():
    p = np.stack([yaw(t_pose(), np.pi / 2) + np.array([40.0 * t, 0, 0]) for t in range(4)])  # faces +x, walks +x
    f = to_features(p)
    np.testing.assert_allclose(f[:, 61], 0, atol=1e-3)
    np.testing.assert_allclose(f[:, 62], 40, atol=1e-3)  # forward, in the local frame
    np.testing.assert_allclose(f[:, 63], 0, atol=1e-6)


def test_exact_inverse_synthetic():
    p = walking_turning()
    f = to_features(p)
    start, heading = initial_state(p)
    q = from_features(f, start, heading)
    assert np.abs(q - p).max() < 1e-2
    # the default start puts the clip at the origin facing +z: same shape, same speed
    q0 = from_features(f)
    np.testing.assert_allclose(q0[0, 0, [0, 2]], 0, atol=1e-3)
    np.testing.assert_allclose(facing_angles(q0)[0], 0, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(np.diff(q0[:, 0], axis=0), axis=-1),
                               np.linalg.norm(np.diff(p[:, 0], axis=0), axis=-1), atol=1e-2)  # fmt: skip


def test_single_frame_and_bad_shapes():
    p = t_pose()[None].astype(np.float32)
    np.testing.assert_allclose(from_features(to_features(p), *initial_state(p)), p, atol=1e-3)
    with pytest.raises(ValueError, match="frames, 21, 3"):
        to_features(np.zeros((3, 20, 3)))
    with pytest.raises(ValueError, match="64"):
        from_features(np.zeros((3, 63)))
    with pytest.raises(ValueError, match="degenerate"):
        to_features(np.zeros((3, 21, 3)))


def test_part_channels_partition_all_channels():
    parts = part_channels()
    assert set(parts) == {"trunk", "left_arm", "right_arm", "left_leg", "right_leg"}
    allc = np.concatenate(list(parts.values()))
    assert sorted(allc.tolist()) == list(range(FEATURE_DIM))
    assert {0, 61, 62, 63} <= set(parts["trunk"].tolist())
    assert parts["left_arm"].tolist() == list(range(13, 22))  # joints 5, 6, 7


def test_resample_decimation_and_interpolation():
    x = np.arange(101, dtype=np.float32)[:, None, None] * np.ones((1, 21, 3), np.float32)
    assert integer_ratio(100, 12.5) == 8 and integer_ratio(30, 12.5) is None
    d = resample_positions(x, 100, 12.5)
    np.testing.assert_array_equal(d[:, 0, 0], np.arange(0, 101, 8))
    i = resample_positions(x[:31], 30, 12.5)  # 1 s at 30 fps -> 13 frames at 12.5 Hz
    assert len(i) == 13
    np.testing.assert_allclose(i[:, 0, 0], np.arange(13) * 2.4, atol=1e-5)
    m = resample(Motion(x[:31], fps=30.0, name="a"), 12.5)
    assert m.fps == 12.5 and m.frames == 13 and m.meta["source_fps"] == 30.0


def test_contacts_and_floor():
    p = walking_turning(10) + np.array([0, 35.0, 0], np.float32)
    q = put_on_floor(p)
    assert q[..., 1].min() == pytest.approx(0, abs=1e-3)
    c = foot_contacts(np.repeat(q[:1], 4, axis=0), fps=12.5)
    assert c.shape == (4, 4) and c.dtype == np.uint8 and c.all()  # standing: all feet down
    lifted = q[:1].copy()
    lifted[0, [JOINT_INDEX["LA"], JOINT_INDEX["LF"]], 1] += 300
    assert foot_contacts(np.repeat(lifted, 2, axis=0), fps=12.5)[0].tolist() == [0, 0, 1, 1]


def test_round_trip_real_bandai_clips(bandai_dir):
    from kinetext.io.bvh import read_bvh

    files = sorted(bandai_dir.glob("Bandai-Namco-Research-Motiondataset-*/data/*.bvh"))
    assert len(files) == 3076
    worst = 0.0
    for f in files[::97]:  # 32 clips spread over both datasets and all actions
        p = put_on_floor(resample(read_bvh(f)).positions)
        q = from_features(to_features(p), *initial_state(p))
        worst = max(worst, float(np.linalg.norm(q - p, axis=-1).max()))
    assert worst < 1.0, f"round trip error {worst:.4f} mm"


@settings(max_examples=25, deadline=None)
@given(
    heading=st.floats(-np.pi, np.pi),
    turn=st.floats(-0.3, 0.3),
    speed=st.floats(0, 150),
    start=st.tuples(st.floats(-5000, 5000), st.floats(-5000, 5000)),
)
def test_inverse_property(heading, turn, speed, start):
    """Any heading, turning rate, speed and start: the inverse reproduces the clip."""
    base = t_pose()
    frames, h, xz = [], heading, np.array(start)
    for _ in range(12):
        frames.append(yaw(base, h) + np.array([xz[0], 0.0, xz[1]]))
        xz = xz + speed * np.array([np.sin(h), np.cos(h)])
        h += turn
    p = np.array(frames, dtype=np.float32)
    q = from_features(to_features(p), *initial_state(p))
    assert np.abs(q - p).max() < 0.05
