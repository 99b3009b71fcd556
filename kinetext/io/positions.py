"""The checks every writer, renderer and motion-array reader makes on a motion, in one place.

`check_positions`: (frames > 0, 21, 3) finite positions, fps > 0, so that the BVH writer, the exporter and the
three renderers reject the same inputs with the same one-line message, prefixed by who is asking (`where`, e.g.
"render") and naming the array (`what`).
`npy_header` / `read_npy_positions`: a motion `.npy` (a CMU trial, a `--input` file) is read header first: a
regular file, real numbers (not bool, datetime, structured or object), the expected trailing shape, at most
`max_frames` frames and the data all there (a sparse 4 kB file may claim millions of frames), then the data
through a memory map; never unpickled. Every refusal is one MotionFormatError naming the file.
`check_motion_fps`: a file's frame rate in MIN_FPS..MAX_FPS (the BVH reader's range).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from kinetext.motion.types import MotionFormatError
from kinetext.skeleton import NUM_JOINTS

MAX_FRAMES = 1_000_000  # 22 hours at 12.5 fps, 2.3 h at 120 fps; 252 MB as float32 positions
MIN_FPS, MAX_FPS = 0.1, 10_000.0  # as the BVH reader (Frame Time 1e-4..10 s)
MAX_HEADER_BYTES = 10_000


def check_positions(positions: np.ndarray, fps: float, where: str, what: str = "positions") -> np.ndarray:
    """`positions` as float64 (no copy when it already is), or ValueError: bad shape, NaN/inf, fps not finite > 0."""
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (NUM_JOINTS, 3) or len(p) == 0:
        raise ValueError(f"{where}: {what} must be (frames>0, {NUM_JOINTS}, 3), got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"{where}: NaN or inf in {what}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"{where}: fps must be positive, got {fps}")
    return p


def check_motions(motions: np.ndarray | Sequence[np.ndarray], fps: float, where: str) -> list[np.ndarray]:
    """One (T,21,3) motion or several (each its own length) -> a non-empty list of checked float64 arrays."""
    if isinstance(motions, np.ndarray) and motions.ndim == 3:
        motions = [motions]
    checked = [check_positions(m, fps, where, f"motion {k}") for k, m in enumerate(motions)]
    if not checked:
        raise ValueError(f"{where}: no motion given")
    return checked


def check_motion_fps(fps: object, where: str) -> float:
    """`fps` as a float in MIN_FPS..MAX_FPS, or MotionFormatError naming `where` (a file and field)."""
    if (
        isinstance(fps, bool)
        or not isinstance(fps, int | float)
        or not (math.isfinite(fps) and MIN_FPS <= fps <= MAX_FPS)
    ):
        raise MotionFormatError(f"{where}: fps must be a number in {MIN_FPS:g}..{MAX_FPS:g}, got {str(fps)[:40]!r}")
    return float(fps)


def npy_header(
    path: str | Path, what: str, trailing: tuple[int, ...], max_frames: int = MAX_FRAMES
) -> tuple[tuple[int, ...], np.dtype, bool, int]:
    """(shape, dtype, fortran order, data offset) of a motion .npy shaped (frames, *trailing), checked from its
    header alone (see the module doc)."""
    from kinetext.io.textfile import require_regular

    p = Path(path)
    size = require_regular(p, what)
    try:
        with open(p, "rb") as fh:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh, max_header_size=MAX_HEADER_BYTES)
            elif version in ((2, 0), (3, 0)):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh, max_header_size=MAX_HEADER_BYTES)
            else:
                raise ValueError(f"unsupported .npy version {version}")
            offset = fh.tell()
    except Exception as e:  # numpy: ValueError, EOFError (empty), SyntaxError, TokenError on a garbled header
        msg = (str(e).splitlines() or [type(e).__name__])[0][:200]
        raise MotionFormatError(f"{p}: not a readable .npy array ({msg})") from None
    if dtype.hasobject or dtype.fields is not None or dtype.kind not in "fiu":
        raise MotionFormatError(f"{p}: dtype {str(dtype)[:40]}, expected real numbers")
    if len(shape) != 1 + len(trailing) or tuple(shape[1:]) != tuple(trailing):
        raise MotionFormatError(f"{p}: shape {shape}, expected (frames, {', '.join(map(str, trailing))})")
    if shape[0] < 1:
        raise MotionFormatError(f"{p}: no frames")
    if shape[0] > max_frames:
        raise MotionFormatError(f"{p}: {shape[0]} frames, at most {max_frames} are allowed")
    need = offset + int(np.prod(shape)) * dtype.itemsize
    if size < need:
        raise MotionFormatError(f"{p}: file is {size} bytes, its header says {need} (truncated?)")
    return shape, dtype, fortran, offset


def read_npy_array(
    path: str | Path, what: str, trailing: tuple[int, ...], max_frames: int = MAX_FRAMES, dtype=np.float64
) -> np.ndarray:
    """The checked array of a motion .npy (`npy_header`), as `dtype`, finite (beyond-float32 values refused when
    `dtype` is float32); the data is read through a memory map."""
    p = Path(path)
    shape, file_dtype, fortran, offset = npy_header(p, what, trailing, max_frames)
    try:
        a = np.memmap(p, dtype=file_dtype, mode="r", offset=offset, shape=shape, order="F" if fortran else "C")
        with np.errstate(over="ignore", invalid="ignore"):
            out = np.array(a, dtype=dtype)
        del a
    except (OSError, ValueError) as e:
        raise MotionFormatError(f"{p}: cannot read the array ({str(e)[:120]})") from None
    if not np.isfinite(out).all():
        k = int(np.argwhere(~np.isfinite(out))[0, 0])
        raise MotionFormatError(f"{p}: frame {k}: non-finite value")
    return out


def read_npy_positions(path: str | Path, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """A (frames, 21, 3) positions .npy (mm) -> float32, checked (`npy_header`)."""
    return read_npy_array(path, ".npy motion", (NUM_JOINTS, 3), max_frames, np.float32)


def read_json_motion(path: str | Path, format_name: str, joint_names: Sequence[str], max_bytes: int):
    """A kinetext-motion .json -> Motion, every field checked (one MotionFormatError naming the file and field):
    `format` is `format_name`; `fps` in MIN_FPS..MAX_FPS; `joints`, when there, the list `joint_names`;
    `positions` (frames in 1..MAX_FRAMES, 21, 3) finite numbers within float32; `sentence` and `model_id`, when
    there, strings of at most 1,000 characters. Regular files of at most `max_bytes` only; deep nesting refused."""
    import json

    from kinetext.io.textfile import read_utf8
    from kinetext.motion.types import Motion

    p = Path(path)
    try:
        d = json.loads(read_utf8(p, ".json motion", max_bytes))
    except json.JSONDecodeError as e:
        raise MotionFormatError(f"{p}: line {e.lineno}: invalid JSON ({e.msg})") from None
    except RecursionError:
        raise MotionFormatError(f"{p}: JSON nested too deeply") from None
    except ValueError as e:
        if isinstance(e, MotionFormatError):
            raise
        raise MotionFormatError(f"{p}: invalid JSON ({str(e)[:120]})") from None
    if not isinstance(d, dict) or d.get("format") != format_name:
        raise MotionFormatError(f"{p}: field 'format' must be {format_name!r}")
    for key in ("fps", "positions"):
        if key not in d:
            raise MotionFormatError(f"{p}: field {key!r} missing")
    fps = check_motion_fps(d["fps"], f"{p}: field 'fps'")
    joints = d.get("joints", list(joint_names))
    if not isinstance(joints, list) or joints != list(joint_names):
        raise MotionFormatError(f"{p}: field 'joints' is not the {len(joint_names)} KIT joints in order")
    rows = d["positions"]
    if not isinstance(rows, list) or not 1 <= len(rows) <= MAX_FRAMES:
        raise MotionFormatError(f"{p}: field 'positions' must be a list of 1..{MAX_FRAMES} frames")
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            arr = np.asarray(rows, dtype=np.float32)
    except (TypeError, ValueError, OverflowError):
        raise MotionFormatError(f"{p}: field 'positions' is not a numeric array") from None
    if arr.ndim != 3 or arr.shape[1:] != (NUM_JOINTS, 3):
        raise MotionFormatError(f"{p}: field 'positions' must be (frames, {NUM_JOINTS}, 3), got {arr.shape}")
    if not np.isfinite(arr).all():
        k = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise MotionFormatError(f"{p}: field 'positions': frame {k}: non-finite value (or beyond float32)")
    meta = {}
    for key in ("sentence", "model_id"):
        if key in d:
            if not isinstance(d[key], str) or len(d[key]) > 1000:
                raise MotionFormatError(f"{p}: field {key!r} must be a string of at most 1000 characters")
            meta[key] = d[key]
    return Motion(arr, fps=fps, name=p.stem, meta=meta)
