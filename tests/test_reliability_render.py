"""`render --input` is bounded (issue 33, 9 and its render lines): a .npy's frames are read from its header before
any data (a sparse 4 kB file may claim 2 M frames), drawn outputs (.mp4/.gif/.png) take at most
MAX_RENDER_FRAMES, and the motion-array layer (`kinetext.io.positions`) refuses bad dtypes and fps in one line."""

from __future__ import annotations

import time

import numpy as np
import pytest

from kinetext import cli
from kinetext.io.positions import MAX_FRAMES, check_motion_fps, npy_header, read_npy_positions
from kinetext.motion.types import MotionFormatError
from kinetext.render.render_cmd import MAX_RENDER_FRAMES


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
