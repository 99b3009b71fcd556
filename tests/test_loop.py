"""--loop and --trim: the loop's seam measured against a captured walk cycle's, rigid bones, the exporter and the
commands; the trim's span, its errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from synthetic_motion import walking_turning

from kinetext.io.bvh import read_bvh
from kinetext.motion.loop import local_pose, make_loop, seam_jump, step_jumps
from kinetext.motion.resample import STILL_MM, foot_points, still_feet
from kinetext.motion.trim import parse_trim, trim, trim_slice
from kinetext.render.export import ExportOptions, write_outputs
from kinetext.skeleton import KIT

FPS = 12.5


def _spread(p: np.ndarray) -> float:
    lengths = KIT.bone_lengths(np.asarray(p, dtype=np.float64))
    return float((lengths.max(axis=0) - lengths.min(axis=0)).max())


def _walk(bandai_dir, name: str, fps: float = FPS) -> np.ndarray:
    path = bandai_dir / "Bandai-Namco-Research-Motiondataset-2" / "data" / f"dataset-2_{name}.bvh"
    return read_bvh(path, fps=fps).positions.astype(np.float64)


@pytest.mark.parametrize("name", ["walk_elderly_004", "walk_active_001", "walk_normal_002", "run_normal_001"])
@pytest.mark.parametrize("fps", [FPS, 30.0])
def test_the_seam_is_no_bigger_than_the_captured_cycles_steps(bandai_dir, name, fps):
    """Cut a captured walk or run anywhere (6 s), loop it: the seam's joint jump is no bigger than the largest
    frame-to-frame jump of the captured cycle itself, is within 10 % (+ 2 mm) of the capture's own step at that
    phase, and is smaller than where the cycle ends without the blend."""
    p = _walk(bandai_dir, name, fps)[: int(6 * fps)]
    steps = step_jumps(p)
    loop = make_loop(p, fps)
    e = len(loop)
    assert 0.5 * len(p) <= e < len(p)
    assert seam_jump(loop) <= steps.max(), (seam_jump(loop), steps.max())
    assert abs(seam_jump(loop) - steps[e - 1]) <= 0.1 * steps[e - 1] + 2.0, (seam_jump(loop), steps[e - 1])
    assert seam_jump(loop) < seam_jump(p[:e])  # the same cycle without the blend
    assert _spread(loop) <= _spread(p[:e]) + 0.01  # rigid bones stay rigid (Bandai's neck-shoulder is not a bone)
    np.testing.assert_allclose(loop[: e // 3], p[: e // 3], atol=0.5)  # the start is untouched


def test_the_blend_closes_a_motion_that_does_not_come_back(bandai_dir):
    """A walk whose arms rise steadily: no frame matches the first, and the blend still closes the loop."""
    p = _walk(bandai_dir, "walk_normal_002")[:75].copy()
    for j in (6, 7, 9, 10):  # elbows and wrists (the bones then stretch: the loop blends positions)
        p[:, j, 1] += np.linspace(0, 150, len(p))
    loop = make_loop(p, FPS)
    assert seam_jump(loop) <= step_jumps(p).max()
    assert seam_jump(p[: len(loop)]) > 1.3 * seam_jump(loop)


def test_loop_at_the_output_rate(bandai_dir, tmp_path):
    p = _walk(bandai_dir, "walk_active_001")[:75]
    (out,) = write_outputs([tmp_path / "loop.json"], p, FPS, ExportOptions(fps=30, loop=True))
    d = json.loads(out.read_text())
    q = np.asarray(d["positions"])
    assert d["loop"] is True and d["fps"] == 30.0
    captured = step_jumps(_walk(bandai_dir, "walk_active_001", 30.0)[:180])
    assert seam_jump(q) <= captured.max()
    assert seam_jump(q) <= 1.5 * np.median(step_jumps(q))


def test_loop_needs_two_cycles_to_choose_from():
    with pytest.raises(ValueError, match=r"--loop: the motion is 10 frames .* needs at least"):
        make_loop(walking_turning(10), FPS)


def test_local_pose_ignores_where_the_body_is_and_where_it_faces():
    p = walking_turning(5).astype(np.float64)
    turned = p @ np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]).T + np.array([5000.0, 0, -300])
    np.testing.assert_allclose(local_pose(turned), local_pose(p), atol=1e-6)


def test_trim_keeps_the_span():
    assert parse_trim("0.5:2") == (0.5, 2.0)
    assert parse_trim(":2.5") == (None, 2.5) and parse_trim("1:") == (1.0, None)
    assert trim_slice(63, FPS, 0.5, 2.0) == slice(7, 26)  # frames at 0.56 .. 2.00 s
    assert trim_slice(63, FPS, None, 99.0) == slice(0, 63)  # past the end: up to the end
    p = walking_turning(30)
    np.testing.assert_array_equal(trim(p, FPS, 0.4, None), p[5:])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("2", "expected START:END"),
        ("a:2", "START 'a' is not a number"),
        ("1:-2", "END must be a finite number"),
        ("3:1", "END must be after START"),
        ("1:nan", "END must be a finite number"),
    ],
)
def test_bad_trims_are_named(text, message):
    with pytest.raises(ValueError, match=message):
        parse_trim(text)


def test_a_trim_past_the_end_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"--trim 5:: keeps 0 frames of a 2\.32 s motion"):
        write_outputs([tmp_path / "a.npy"], walking_turning(30), FPS, ExportOptions(trim=(5.0, None)))
    assert not (tmp_path / "a.npy").exists()


def test_trim_in_the_exporter_and_the_json(tmp_path):
    p = walking_turning(40)
    (out,) = write_outputs([tmp_path / "t.json"], p, FPS, ExportOptions(trim=(0.8, 2.0)))
    d = json.loads(out.read_text())
    assert d["frames"] == 16 and d["trim_s"] == [0.8, 2.0]
    np.testing.assert_allclose(np.asarray(d["positions"]), p[10:26], atol=0.01)


def test_generate_trims_and_loops(tmp_path):
    from model_fixtures import toy_glove_checkpoint

    from kinetext import cli

    ckpt = toy_glove_checkpoint(tmp_path / "toy.safetensors")
    out = tmp_path / "loop.json"
    argv = ["generate", "a person walks", "--checkpoint", str(ckpt), "--seconds", "5", "--quiet", "-o", str(out)]
    assert cli.main([*argv, "--trim", "0.5:4.5", "--loop"]) == 0
    d = json.loads(out.read_text())
    assert d["trim_s"] == [0.5, 4.5] and d["loop"] is True and 25 <= d["frames"] < 50
    assert np.asarray(d["positions"]).shape == (d["frames"], 21, 3)  # (the toy model's body is not a walk)
    assert cli.main([*argv, "--overwrite", "--trim", "4:1"]) == 1


@pytest.mark.parametrize(("name", "most_mm"), [("walk_active_001", STILL_MM), ("walk_normal_002", 10.0)])
def test_planted_feet_stay_planted_through_the_blend(bandai_dir, name, most_mm):
    """Where a foot stands still in the capture inside the blend window, the loop's foot moves less than STILL_MM
    a frame, or, when that contact lasts to the cycle's end (it must reach the closing pose's place), glides there
    at under 10 mm a frame (without the planting: 62 mm in one frame on walk_normal_002)."""
    fps = 30.0
    p = _walk(bandai_dir, name, fps)[:180]
    loop = make_loop(p, fps)
    e = len(loop)
    window = np.arange(e - 1) >= e - 1 - round(0.4 * fps)
    held = still_feet(p[:e])[: e - 1] & window[:, None]
    assert held.sum() >= 5
    steps = np.linalg.norm(np.diff(foot_points(loop), axis=0), axis=-1)
    assert steps[held].max() < most_mm, steps[held].max()
