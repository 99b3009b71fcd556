"""Export by extension: every format from one motion decodes with the right frame count and fps; atomic; errors."""

from __future__ import annotations

import json

import numpy as np
import pygltflib
import pytest
from PIL import Image
from synthetic_motion import walking_turning

from kinetext.io.bvh import parse_bvh
from kinetext.render.export import ExportOptions, atomic_path, read_motion_file, write_motion, write_outputs
from kinetext.render.stick import StickConfig, find_ffmpeg

FPS = 12.5


def test_every_format_from_one_motion(tmp_path):
    p = walking_turning(12)
    names = ["m.npy", "m.json", "m.bvh", "m.glb", "m.gif", "m.html", "m.png"] + (["m.mp4"] if find_ffmpeg() else [])
    opts = ExportOptions(sentence="a person walks", model_id="test-model", stick=StickConfig(dpi=30))
    written = write_outputs([tmp_path / n for n in names], p, FPS, opts)
    assert [w.name for w in written] == names
    assert np.array_equal(np.load(tmp_path / "m.npy"), p)
    d = json.loads((tmp_path / "m.json").read_text())
    assert (d["fps"], d["frames"], d["sentence"], d["model_id"], len(d["joints"])) == (
        FPS,
        12,
        "a person walks",
        "test-model",
        21,
    )
    back = read_motion_file(tmp_path / "m.json")
    assert back.fps == FPS and np.abs(back.positions - p).max() < 0.01
    bvh = parse_bvh(tmp_path / "m.bvh")
    assert bvh.motion.shape[0] == 12 and bvh.fps == pytest.approx(FPS)
    err = np.abs(read_motion_file(tmp_path / "m.bvh").positions - p)
    assert np.delete(err, 7, axis=1).max() < 0.1  # exact but for LW, whose forearm changes length in this motion
    meta = pygltflib.GLTF2().load(str(tmp_path / "m.glb")).asset.extras
    assert (meta["fps"], meta["frames"], meta["sentence"], meta["rig"]) == (FPS, 12, "a person walks", "kinetext")
    glb = pygltflib.GLTF2().load(str(tmp_path / "m.glb"))
    assert len(glb.skins[0].joints) == 25 and len(glb.animations[0].channels) == 26  # 25 rotations + root translation
    gif = Image.open(tmp_path / "m.gif")
    assert gif.n_frames == 12 and gif.info["duration"] == 80
    html = (tmp_path / "m.html").read_text()
    assert '"frames":12' in html.replace(" ", "") or html.count('"name":"11"') >= 1
    assert Image.open(tmp_path / "m.png").format == "PNG"
    if find_ffmpeg():
        import imageio_ffmpeg

        gen = imageio_ffmpeg.read_frames(str(tmp_path / "m.mp4"))
        meta = next(gen)
        assert meta["fps"] == pytest.approx(FPS) and sum(1 for _ in gen) == 12


def test_unknown_extension_is_refused_before_anything_is_written(tmp_path):
    with pytest.raises(ValueError, match=r"unknown output format '\.xyz'.*\.npy"):
        write_outputs([tmp_path / "a.npy", tmp_path / "b.xyz"], walking_turning(3), FPS)
    assert not list(tmp_path.iterdir())
    with pytest.raises(ValueError, match="no extension"):
        write_motion(tmp_path / "noext", walking_turning(3), FPS)


def test_atomic_write_leaves_the_old_file_on_failure(tmp_path):
    target = tmp_path / "m.npy"
    write_motion(target, walking_turning(3), FPS)
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_bytes(b"partial")
        raise RuntimeError("interrupted")
    assert np.load(target).shape == (3, 21, 3)
    assert sorted(q.name for q in tmp_path.iterdir()) == ["m.npy"]


def test_bad_motion_and_bad_files(tmp_path):
    with pytest.raises(ValueError, match="NaN"):
        write_motion(tmp_path / "a.npy", np.full((2, 21, 3), np.nan), FPS)
    with pytest.raises(ValueError, match="give fps"):
        write_motion(tmp_path / "a.npy", walking_turning(2), FPS)
        read_motion_file(tmp_path / "a.npy")
    (tmp_path / "b.json").write_text('{"format": "other"}')
    with pytest.raises(ValueError, match="'format'"):
        read_motion_file(tmp_path / "b.json")


def test_options_reach_every_format_and_are_checked_first(tmp_path):
    p = walking_turning(40)
    opts = ExportOptions(fps=25, rig="smpl", trim=(0.4, 2.4))
    written = write_outputs([tmp_path / "a.json", tmp_path / "a.bvh"], p, FPS, opts)
    d = json.loads(written[0].read_text())
    assert (d["fps"], d["frames"], d["source_fps"], d["trim_s"]) == (25.0, 51, FPS, [0.4, 2.4])
    bvh = parse_bvh(written[1])
    assert bvh.motion.shape[0] == 51 and bvh.joints[0].name == "pelvis"
    for bad, message in ((ExportOptions(rig="bandai"), "unknown rig"), (ExportOptions(fps=500), "--fps must be")):
        with pytest.raises(ValueError, match=message):
            write_outputs([tmp_path / "b.npy"], p, FPS, bad)
    assert not (tmp_path / "b.npy").exists()
