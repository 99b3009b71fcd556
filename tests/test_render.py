"""Rendering: stick-figure mp4/gif (frame count, fps, ffmpeg fallback, camera), Fig. 4 trajectory (the HTML view:
tests/test_viewer.py)."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from synthetic_motion import walking_turning

from kinetext.io.bvh import read_bvh
from kinetext.render.stick import StickConfig, camera_track, find_ffmpeg, render_stick
from kinetext.render.trajectory import footsteps, render_trajectory

FAST = StickConfig(width_in=3.2, height_in=2.4, dpi=40)


@pytest.fixture(scope="module")
def real_walk(bandai_dir):
    m = read_bvh(bandai_dir / "Bandai-Namco-Research-Motiondataset-2" / "data" / "dataset-2_walk_elderly_004.bvh")
    return m.positions, m.fps


def _mp4_meta(path):
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    return meta, sum(1 for _ in gen)


def test_mp4_has_every_frame_at_the_motion_fps(tmp_path):
    if find_ffmpeg() is None:
        pytest.skip("no ffmpeg")
    p = walking_turning(15)
    out = render_stick(p, 12.5, tmp_path / "walk.mp4", sentence="a person walks in a curve", config=FAST)
    assert out == tmp_path / "walk.mp4"
    meta, n = _mp4_meta(out)
    assert n == 15
    assert meta["fps"] == pytest.approx(12.5)
    assert not list(tmp_path.glob(".*"))  # no temp files left


def test_gif_frames_and_delay(tmp_path):
    p = walking_turning(10)
    out = render_stick(p, 10.0, tmp_path / "walk.gif", config=FAST)
    im = Image.open(out)
    assert im.n_frames == 10
    assert im.info["duration"] == 100  # ms per frame at 10 fps


def test_mp4_without_ffmpeg_falls_back_to_gif(tmp_path, monkeypatch):
    monkeypatch.setenv("KINETEXT_FFMPEG", str(tmp_path / "no-such-ffmpeg"))
    with pytest.warns(UserWarning, match="no ffmpeg"):
        out = render_stick(walking_turning(4), 12.5, tmp_path / "a.mp4", config=FAST)
    assert out.suffix == ".gif" and Image.open(out).n_frames == 4


def test_side_by_side_panels_and_unequal_lengths(tmp_path):
    a, b = walking_turning(6), walking_turning(9)
    out = render_stick([a, b], 12.5, tmp_path / "pair.gif", titles=("generated", "ground truth"), config=FAST)
    im = Image.open(out)
    assert im.n_frames == 9
    assert im.size[0] > im.size[1] * 1.5  # two panels side by side


def test_camera_keeps_a_long_walk_in_view():
    t = np.arange(400)
    p = np.repeat(walking_turning(1), len(t), axis=0).astype(np.float64)
    p[:, :, 2] += 40.0 * t[:, None]  # 16 m at 12.5 fps
    track = camera_track(p, 12.5, StickConfig())
    plot_root = np.stack([-p[:, 0, 0], p[:, 0, 2]], axis=-1)
    assert np.abs(plot_root - track).max() < StickConfig().view_radius_mm * 0.5


def test_bad_extension_and_input(tmp_path):
    with pytest.raises(ValueError, match=r"\.mp4 or \.gif"):
        render_stick(walking_turning(3), 12.5, tmp_path / "a.avi")
    with pytest.raises(ValueError, match="fps"):
        render_stick(walking_turning(3), 0, tmp_path / "a.gif")


def test_footsteps_on_a_real_walk(real_walk):
    p, fps = real_walk
    steps = footsteps(p, fps)
    seconds = len(p) / fps
    assert 1.0 * seconds < len(steps) < 3.0 * seconds  # the elderly walk: about two steps per second
    feet = steps[:, 2].astype(int)
    assert np.mean(feet[1:] != feet[:-1]) > 0.8  # mostly alternating left / right
    # each step lies beside the trajectory, left foot on the character's left
    root = p[steps[:, 3].astype(int), 0]
    heading = p[np.minimum(steps[:, 3].astype(int) + 10, len(p) - 1), 0] - root
    left_axis = np.stack([heading[:, 2], -heading[:, 0]], axis=-1)  # +90 degrees about y from the heading in x/z
    side = np.sum((steps[:, :2] - root[:, [0, 2]]) * left_axis, axis=-1)
    moving = np.linalg.norm(heading[:, [0, 2]], axis=-1) > 50
    assert np.mean((side[moving] > 0) == (feet[moving] == 0)) > 0.8


def test_trajectory_png(tmp_path, real_walk):
    p, fps = real_walk
    out = render_trajectory(p[::3], fps / 3, tmp_path / "fig4.png", sentence="a person walks")
    im = np.asarray(Image.open(out).convert("RGB")).astype(int)
    orange = np.all(np.abs(im - [255, 127, 14]) < 30, axis=-1).sum()
    green = np.all(np.abs(im - [44, 160, 44]) < 30, axis=-1).sum()
    black = np.all(im < 40, axis=-1).sum()
    assert orange > 20 and green > 20 and black > 100


def test_mp4_with_an_ffmpeg_without_libx264(tmp_path, monkeypatch):
    import kinetext.render.stick as stick

    if find_ffmpeg() is None:
        pytest.skip("no ffmpeg")
    monkeypatch.setattr(stick, "video_codec", lambda ffmpeg: ["-c:v", "mpeg4", "-q:v", "3"])
    out = render_stick(walking_turning(8), 12.5, tmp_path / "m.mp4", config=FAST)
    meta, n = _mp4_meta(out)
    assert meta["codec"] == "mpeg4" and n == 8 and meta["fps"] == pytest.approx(12.5)


def test_gif_of_a_30_fps_motion_keeps_its_duration(tmp_path):
    from kinetext.render.stick import gif_fps

    assert (gif_fps(30.0), gif_fps(12.5), gif_fps(10.0), gif_fps(100.0)) == (25.0, 12.5, 10.0, 50.0)
    p = walking_turning(31)  # 1.0 s at 30 fps
    im = Image.open(render_stick(p, 30.0, tmp_path / "a.gif", config=FAST))
    assert im.info["duration"] == 40 and im.n_frames == 26  # 25 fps over the same second
