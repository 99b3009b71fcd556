"""Output frame rate (--fps): rigid bones, through the source frames, smoother than linear interpolation, still
feet still, and every format states the rate."""

from __future__ import annotations

import json

import numpy as np
import pytest
from model_fixtures import toy_glove_checkpoint
from PIL import Image
from scipy.spatial.transform import Rotation
from synthetic_motion import t_pose, walking_turning

from kinetext import cli
from kinetext.io.bvh import parse_bvh, read_bvh
from kinetext.motion.resample import STILL_MM, resample_body, resample_positions
from kinetext.motion.skeleton_fit import two_bone_ik
from kinetext.render.export import ExportOptions, check_options, read_motion_file, write_outputs
from kinetext.skeleton import JOINT_INDEX, KIT

FPS = 12.5
RATES = (24.0, 25.0, 30.0, 60.0)


def swinging(times: np.ndarray) -> np.ndarray:
    """A rigid body at any instants (s): turning, travelling, the left arm swinging about the shoulder."""
    base = t_pose()
    out = []
    for t in times:
        p = base.copy()
        arm = [JOINT_INDEX["LE"], JOINT_INDEX["LW"]]
        swing = Rotation.from_euler("z", 0.6 * np.sin(2 * np.pi * 0.8 * t)).as_matrix()
        p[arm] = (p[arm] - p[JOINT_INDEX["LS"]]) @ swing.T + p[JOINT_INDEX["LS"]]
        p = p @ Rotation.from_euler("y", 0.4 * t).as_matrix().T
        p[:, 0] += 300 * np.sin(t)
        p[:, 2] += 900 * t
        out.append(p)
    return np.array(out)


def swaying_on_a_planted_foot(frames: int, fps: float) -> np.ndarray:
    """The pelvis sways (5 cm) while the left foot stays where it is: the left knee bends by two-bone IK."""
    base = t_pose()
    t = np.arange(frames) / fps
    p = np.repeat(base[None], frames, axis=0)
    shift = np.stack([50 * np.sin(2 * np.pi * t), -30 + 30 * np.cos(2 * np.pi * t), 40 * np.sin(np.pi * t)], -1)
    upper = [j for j in range(21) if j not in (12, 13, 14, 15)]  # all but the left leg below the hip
    p[:, upper] += shift[:, None]
    lengths = np.median(KIT.bone_lengths(base[None]), axis=0)
    hip, knee, ankle = JOINT_INDEX["LH"], JOINT_INDEX["LK"], JOINT_INDEX["LA"]
    pole = p[:, hip] + np.array([0.0, -400.0, 200.0])
    mid, end = two_bone_ik(
        p[:, hip], pole, np.repeat(base[None, ankle], frames, 0), lengths[knee - 1], lengths[ankle - 1]
    )
    p[:, knee], p[:, ankle] = mid, end
    return p


def _spread(p: np.ndarray) -> float:
    lengths = KIT.bone_lengths(np.asarray(p, dtype=np.float64))
    return float((lengths.max(axis=0) - lengths.min(axis=0)).max())


@pytest.mark.parametrize("rate", RATES)
def test_rigid_and_through_every_source_frame(rate):
    src = swinging(np.arange(40) / FPS)
    out = resample_body(src, FPS, rate)
    assert len(out) == int(np.floor(39 / FPS * rate + 1e-9)) + 1
    assert _spread(out) < 0.01  # mm: the bones keep their lengths
    t = np.arange(len(out)) / rate
    on = np.flatnonzero(np.abs(t * FPS - np.round(t * FPS)) < 1e-6)  # output instants that are source instants
    assert len(on) >= 2
    np.testing.assert_allclose(out[on], src[np.round(t[on] * FPS).astype(int)], atol=0.1)


def test_upsampling_follows_the_true_motion_better_than_linear():
    src = swinging(np.arange(40) / FPS)
    truth = swinging(np.arange(int(39 / FPS * 60) + 1) / 60)
    ours = np.linalg.norm(resample_body(src, FPS, 60) - truth, axis=-1)
    linear = np.linalg.norm(resample_positions(src, FPS, 60) - truth, axis=-1)
    assert ours.max() < 6.0 and ours.mean() < 0.5 * linear.mean(), (ours.max(), ours.mean(), linear.mean())
    assert _spread(resample_positions(src, FPS, 60)) > 1.5 and _spread(resample_body(src, FPS, 60)) < 0.01


@pytest.mark.parametrize("rate", (24.0, 60.0))
def test_a_planted_foot_stays_planted(rate):
    src = swaying_on_a_planted_foot(30, FPS)
    assert _spread(src) < 0.01
    out = resample_body(src, FPS, rate)
    feet = [JOINT_INDEX["LA"], JOINT_INDEX["LMrot"], JOINT_INDEX["LF"]]
    drift = np.linalg.norm(out[:, feet][..., [0, 2]] - src[0, feet][..., [0, 2]], axis=-1).max()
    assert drift < STILL_MM, drift
    assert _spread(out) < 0.01


def test_a_non_rigid_motion_is_interpolated_joint_by_joint():
    src = swinging(np.arange(30) / FPS)
    src[:, JOINT_INDEX["LW"]] += np.sin(np.arange(30) / 3.0)[:, None] * 20  # the forearm changes length
    out = resample_body(src, FPS, 25)
    np.testing.assert_allclose(out[::2], src, atol=0.01)


def test_every_format_states_the_rate(tmp_path):
    p = walking_turning(25)  # 1.92 s at 12.5 fps
    names = ["m.npy", "m.json", "m.bvh", "m.glb", "m.gif"]
    opts = ExportOptions(sentence="walks", fps=30)
    write_outputs([tmp_path / n for n in names], p, FPS, opts)
    frames = int(np.floor(24 / FPS * 30 + 1e-9)) + 1
    assert np.load(tmp_path / "m.npy").shape == (frames, 21, 3)
    d = json.loads((tmp_path / "m.json").read_text())
    assert (d["fps"], d["frames"], d["source_fps"]) == (30.0, frames, FPS)
    bvh = parse_bvh(tmp_path / "m.bvh")
    assert bvh.fps == pytest.approx(30.0, rel=1e-7) and bvh.motion.shape[0] == frames
    assert "Frame Time: 0.033333333" in (tmp_path / "m.bvh").read_text()
    back = read_motion_file(tmp_path / "m.json")
    np.testing.assert_allclose(read_bvh(tmp_path / "m.bvh", rig="kinetext").positions, back.positions, atol=0.1)
    gif = Image.open(tmp_path / "m.gif")  # GIF delays are whole centiseconds: 30 fps plays as 25 (render.stick)
    assert (gif.n_frames, gif.info["duration"]) == (int(np.floor((frames - 1) / 30 * 25 + 1e-9)) + 1, 40)
    import pygltflib

    assert pygltflib.GLTF2().load(str(tmp_path / "m.glb")).asset.extras["fps"] == 30.0


@pytest.mark.parametrize("bad", [0, 0.5, 241, float("nan"), float("inf"), True, "30"])
def test_rates_out_of_range_are_refused(bad):
    with pytest.raises(ValueError, match=r"--fps must be a frame rate in 1\.\.240"):
        check_options(ExportOptions(fps=bad))
    check_options(ExportOptions(fps=1))
    check_options(ExportOptions(fps=240.0))


def test_generate_and_render_take_fps(tmp_path):
    ckpt = toy_glove_checkpoint(tmp_path / "toy.safetensors")
    out = tmp_path / "walk.json"
    argv = ["generate", "a person walks", "--checkpoint", str(ckpt), "--seconds", "2", "--quiet"]
    assert cli.main([*argv, "--fps", "24", "-o", str(out), "-o", str(tmp_path / "walk.bvh")]) == 0
    d = json.loads(out.read_text())
    assert d["fps"] == 24.0 and d["source_fps"] == 12.5 and d["frames"] == len(d["positions"])
    assert parse_bvh(tmp_path / "walk.bvh").fps == pytest.approx(24.0, rel=1e-7)
    assert cli.main(["render", "--input", str(out), "--fps", "60", "-o", str(tmp_path / "walk60.bvh")]) == 0
    assert parse_bvh(tmp_path / "walk60.bvh").fps == pytest.approx(60.0, rel=1e-7)
    assert cli.main([*argv, "--fps", "500", "-o", str(tmp_path / "x.npy")]) == 1
    assert not (tmp_path / "x.npy").exists()


def test_a_batch_at_another_rate_says_so_in_its_manifest(tmp_path):
    ckpt = toy_glove_checkpoint(tmp_path / "toy.safetensors")
    sentences = tmp_path / "s.txt"
    sentences.write_text("a person walks\na person waves\n")
    out = tmp_path / "batch"
    argv = ["generate", "--from-file", str(sentences), "--checkpoint", str(ckpt), "--seconds", "2", "--quiet"]
    assert cli.main([*argv, "--fps", "30", "--format", "json,bvh", "-o", str(out)]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["fps"] == 30.0 and manifest["job"]["export"]["fps"] == 30.0
    for item in manifest["items"]:
        d = json.loads((out / item["files"][0]).read_text())
        assert d["fps"] == 30.0 and item["frames"] == d["frames"] == len(d["positions"])
