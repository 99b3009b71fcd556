"""`render --input` is bounded (issue 33, 9 and its render lines): a .npy's frames are read from its header before
any data (a sparse 4 kB file may claim 2 M frames), drawn outputs (.mp4/.gif/.png) take at most
MAX_RENDER_FRAMES, and the motion-array layer (`kinetext.io.positions`) refuses bad dtypes and fps in one line."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from kinetext import cli
from kinetext.commands.render_cmd import MAX_RENDER_FRAMES
from kinetext.io.positions import MAX_FRAMES, check_motion_fps, npy_header, read_npy_positions
from kinetext.motion.types import MotionFormatError


def _sparse_npy(path, frames, dtype="<f4"):
    with open(path, "wb") as fh:
        np.lib.format.write_array_header_1_0(fh, {"descr": dtype, "fortran_order": False, "shape": (frames, 21, 3)})
        fh.truncate(fh.tell() + frames * 21 * 3 * np.dtype(dtype).itemsize)  # sparse: no disk used
    return path


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(("frames", "out", "message"), [
    (2_000_000, "x.npy", f"2000000 frames, at most {MAX_FRAMES}"),
    (100_000, "x.gif", f"100000 frames; .gif renders at most {MAX_RENDER_FRAMES}"),
    (MAX_RENDER_FRAMES + 1, "x.png", ".png renders at most"),
])  # fmt: skip
def test_render_input_frame_caps_are_checked_before_reading(tmp_path, capsys, frames, out, message):
    src = _sparse_npy(tmp_path / "m.npy", frames)
    t0 = time.perf_counter()
    assert cli.main(["render", "--input", str(src), "-o", str(tmp_path / out)]) == 1
    assert time.perf_counter() - t0 < 5
    err = _error(capsys)
    assert str(src) in err and message in err
    assert not (tmp_path / out).exists()


@pytest.mark.parametrize("dtype", ["|b1", "<M8[s]", "<c16", "|O"])
def test_motion_arrays_of_other_dtypes_are_refused(tmp_path, dtype):
    path = tmp_path / "m.npy"
    with open(path, "wb") as fh:
        np.lib.format.write_array_header_1_0(fh, {"descr": dtype, "fortran_order": False, "shape": (2, 21, 3)})
        fh.write(b"\0" * 2 * 21 * 3 * 16)
    with pytest.raises(MotionFormatError, match="expected real numbers"):
        read_npy_positions(path)


def test_structured_lying_and_beyond_float32_arrays(tmp_path):
    np.save(tmp_path / "s.npy", np.zeros((2, 21, 3), dtype=[("a", "<f4")]))
    with pytest.raises(MotionFormatError, match="expected real numbers"):
        npy_header(tmp_path / "s.npy", "x", (21, 3))
    lying = tmp_path / "l.npy"
    with open(lying, "wb") as fh:
        np.lib.format.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False, "shape": (500, 21, 3)})
    with pytest.raises(MotionFormatError, match="truncated"):
        read_npy_positions(lying)
    np.save(tmp_path / "big.npy", np.full((2, 21, 3), 1e300))
    with pytest.raises(MotionFormatError, match="frame 0: non-finite"):
        read_npy_positions(tmp_path / "big.npy")
    np.save(tmp_path / "ok.npy", np.ones((2, 21, 3)))
    assert read_npy_positions(tmp_path / "ok.npy").dtype == np.float32


@pytest.mark.parametrize("fps", [0.001, 1e300, 0, -1, float("nan"), True, "12"])
def test_fps_out_of_the_bvh_range_is_refused(fps):
    with pytest.raises(MotionFormatError, match=r"m.json: fps must be a number in 0.1..10000"):
        check_motion_fps(fps, "m.json")
    assert check_motion_fps(12.5, "m.json") == 12.5


def _json_motion(tmp_path, **changes):
    from kinetext.render.export import ExportOptions, motion_json

    d = motion_json(np.ones((3, 21, 3)), 12.5, ExportOptions(sentence="a person walks"))
    d.update(changes)
    path = tmp_path / "m.json"
    path.write_text(json.dumps(d))
    return path


def _read_json(path):
    from kinetext.io.positions import read_json_motion
    from kinetext.render.export import JSON_FORMAT
    from kinetext.skeleton import JOINT_NAMES

    return read_json_motion(path, JSON_FORMAT, JOINT_NAMES, 16 * 2**20)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"joints": 5}, "field 'joints' is not the 21 KIT joints"),
        ({"sentence": {}}, "field 'sentence' must be a string"),
        ({"fps": 0.001}, "field 'fps': fps must be a number in 0.1..10000"),
        ({"fps": 1e300}, "fps must be a number"),
        ({"fps": True}, "fps must be a number"),
        ({"positions": 5}, "field 'positions' must be a list"),
        ({"positions": [[[1, 2]]]}, "must be (frames, 21, 3)"),
        ({"positions": [[["x"] * 3] * 21]}, "not a numeric array"),
        ({"positions": [[[1e300] * 3] * 21]}, "beyond float32"),
        ({"format": "other"}, "field 'format' must be 'kinetext-motion'"),
    ],
)
def test_json_motions_are_checked_field_by_field(tmp_path, changes, message):
    path = _json_motion(tmp_path, **changes)
    with pytest.raises(MotionFormatError) as e:
        _read_json(path)
    assert message in str(e.value) and str(path) in str(e.value) and "\n" not in str(e.value)


def test_json_motion_nesting_and_round_trip(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(MotionFormatError, match="nested too deeply"):
        _read_json(deep)
    m = _read_json(_json_motion(tmp_path))
    assert m.frames == 3 and m.fps == 12.5 and m.meta["sentence"] == "a person walks"


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"joints": 5}, "field 'joints'"),
        ({"sentence": {}}, "field 'sentence' must be a string"),
        ({"fps": 0.001}, "fps must be a number in 0.1..10000"),
        ({"fps": 1e300}, "fps must be a number in 0.1..10000"),
    ],
)
def test_render_input_json_fields_are_one_line(tmp_path, capsys, changes, message):
    src = _json_motion(tmp_path, **changes)
    assert cli.main(["render", "--input", str(src), "-o", str(tmp_path / "x.gif")]) == 1
    err = _error(capsys)
    assert str(src) in err and message in err


def test_render_input_structured_and_lying_npy_are_one_line(tmp_path, capsys):
    np.save(tmp_path / "s.npy", np.zeros((2, 21, 3), dtype=[("a", "<f4")]))
    assert cli.main(["render", "--input", str(tmp_path / "s.npy"), "-o", str(tmp_path / "x.npy")]) == 1
    assert "expected real numbers" in _error(capsys)
    with open(tmp_path / "l.npy", "wb") as fh:
        np.lib.format.write_array_header_1_0(fh, {"descr": "<f4", "fortran_order": False, "shape": (900_000, 21, 3)})
    assert cli.main(["render", "--input", str(tmp_path / "l.npy"), "-o", str(tmp_path / "x.json")]) == 1
    assert "truncated" in _error(capsys)
    deep = tmp_path / "d.json"
    deep.write_text("[" * 100_000)
    assert cli.main(["render", "--input", str(deep), "-o", str(tmp_path / "x.npy")]) == 1
    assert "nested too deeply" in _error(capsys)
