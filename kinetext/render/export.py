"""Write a motion to the files people use, the format chosen by each path's extension.

  .npy   (frames, 21, 3) float32, mm, y-up, KIT joint order (no fps inside: the generator's or --fps, see .json)
  .json  {"format": "kinetext-motion", "version", "fps", "frames", "units", "up", "forward", "joints",
          "parents", "sentence", "model_id", "positions": [[[x, y, z] * 21] * frames]} (0.01 mm precision)
  .bvh   `kinetext.io.bvh_write` (ZXY, on `rig`: kinetext / mixamo cm, smpl m; read back with the same rig)
  .glb   `kinetext.io.gltf` (glTF 2.0 binary: skin, animation, a box body; metres; on `rig`)
  .mp4 / .gif   stick-figure video (`kinetext.render.stick`; .mp4 falls back to .gif without ffmpeg)
  .html  interactive 3D view (`kinetext.render.html`)
  .png   the paper's Fig. 4 top-down trajectory with footsteps (`kinetext.render.trajectory`)
Before writing, `prepare_motion` applies the options that change the motion, in this order: `trim` (START, END
seconds, `kinetext.motion.trim`), `loop` (`kinetext.motion.loop`: cut where the action comes back to its first
pose, the end blended into the start) and `fps` (`kinetext.motion.resample.resample_body`: rotations by
quaternion spline, bones rigid, still feet still), so every format gets the same motion at the same rate.
`rig` (kinetext, mixamo, smpl) is the skeleton of .bvh and .glb; the other formats always hold the 21 KIT joints.
Every file is written atomically (`kinetext.atomic`: a temp file in the same folder, then os.replace).
`read_motion_file` reads .npy / .json / .bvh back (for `kinetext render` and the tests).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from kinetext.atomic import atomic_path, atomic_write_text
from kinetext.io.positions import check_positions, read_json_motion, read_npy_positions
from kinetext.motion.types import Motion
from kinetext.skeleton import JOINT_NAMES, PARENTS

JSON_FORMAT = "kinetext-motion"
JSON_VERSION = 1


MIN_FPS, MAX_FPS = 1.0, 240.0


@dataclass(frozen=True)
class ExportOptions:
    sentence: str = ""
    model_id: str = ""
    titles: tuple[str, ...] = ()
    stick: object = None  # a kinetext.render.stick.StickConfig, or None for the default
    extra: dict = field(default_factory=dict)  # more fields for the .json
    fps: float | None = None  # the output frame rate (None: the motion's)
    rig: str = "kinetext"  # the skeleton of .bvh and .glb (kinetext.io.target_rigs)
    trim: tuple[float | None, float | None] | None = None  # (start, end) seconds, None for an open side
    loop: bool = False


def check_options(options: ExportOptions) -> ExportOptions:
    """ValueError naming the option for an output rate outside MIN_FPS..MAX_FPS, an unknown rig or a bad trim."""
    from kinetext.io.target_rigs import check_rig_name

    fps = options.fps
    numeric = isinstance(fps, int | float) and not isinstance(fps, bool)
    if fps is not None and not (numeric and math.isfinite(fps) and MIN_FPS <= fps <= MAX_FPS):
        raise ValueError(f"--fps must be a frame rate in {MIN_FPS:g}..{MAX_FPS:g}, got {fps}")
    check_rig_name(options.rig)
    if options.trim is not None:
        start, end = options.trim
        if start is not None and end is not None and end <= start:
            raise ValueError(f"--trim {start:g}:{end:g}: END must be after START")
    return options


def add_export_arguments(p, what: str = "the motion's") -> None:
    """The options every command that writes motions takes: --fps, --rig, --trim, --loop (an argparse parser)."""
    p.add_argument("--fps", type=float, help=f"output frame rate, {MIN_FPS:g}..{MAX_FPS:g} (default: {what})")
    p.add_argument("--rig", default="kinetext", help="skeleton of .bvh and .glb outputs: kinetext, mixamo or smpl")
    p.add_argument("--trim", metavar="START:END", help="keep only these seconds (either side may be left out: :2, 1:)")
    p.add_argument(
        "--loop",
        action="store_true",
        help="for cyclic actions: cut where the pose comes back, blend the end into the start",
    )


def export_settings(args, rig: str | None = None) -> dict:
    """The ExportOptions fields of add_export_arguments' options, checked (ValueError naming the option)."""
    from kinetext.motion.trim import parse_trim

    out = {
        "fps": args.fps,
        "rig": args.rig if rig is None else rig,
        "trim": None if args.trim is None else parse_trim(args.trim),
        "loop": bool(args.loop),
    }
    check_options(ExportOptions(**out))
    return out


def export_job_fields(args) -> dict:
    """The export options as a batch job records them: nothing when all are the defaults (old journals match)."""
    d = export_settings(args)
    if d == {"fps": None, "rig": "kinetext", "trim": None, "loop": False}:
        return {}
    return {"export": {**d, "trim": None if d["trim"] is None else list(d["trim"])}}


def prepare_motion(positions: np.ndarray, fps: float, options: ExportOptions) -> tuple[np.ndarray, float]:
    """The motion every format is written from: trimmed, looped and resampled as `options` say (module docstring)."""
    from kinetext.motion.resample import resample_body

    p = np.asarray(positions)
    if options.trim is not None:
        from kinetext.motion.trim import trim

        p = trim(p, fps, *options.trim)
    out_fps = float(fps if options.fps is None else options.fps)
    if options.loop:
        from kinetext.motion.loop import make_loop

        closed = make_loop(p, fps, closed=True)  # the closing pose last: resampled over the whole period
        period = (len(closed) - 1) / fps
        p = resample_body(closed, fps, out_fps) if out_fps != fps else closed
        keep = np.arange(len(p)) / out_fps < period - 1e-6
        return p[keep], out_fps
    if out_fps != fps:
        p = resample_body(p, fps, out_fps)
    return p, out_fps


def prepared_frames(positions: np.ndarray, fps: float, options: ExportOptions) -> int:
    """How many frames the files of `options` hold (the motion's own count when no option changes it)."""
    if options.fps is None and options.trim is None and not options.loop:
        return int(len(positions))
    return int(len(prepare_motion(check_positions(positions, fps, "export"), float(fps), options)[0]))


def _prepared(positions: np.ndarray, fps: float, options: ExportOptions) -> tuple[np.ndarray, float, ExportOptions]:
    """Check, then prepare (trim, loop, fps); the .json's extra fields record what was done."""
    check_options(options)
    p = check_positions(positions, fps, "export")
    q, out_fps = prepare_motion(p, float(fps), options)
    extra = dict(options.extra)
    if out_fps != fps:
        extra["source_fps"] = float(fps)
    if options.trim is not None:
        extra["trim_s"] = list(options.trim)
    if options.loop:
        extra["loop"] = True
    return q, out_fps, replace(options, extra=extra)


def _write_npy(path: Path, p: np.ndarray, fps: float, opt: ExportOptions) -> Path:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.save(f, p.astype(np.float32))
    return path


def motion_json(p: np.ndarray, fps: float, opt: ExportOptions) -> dict:
    return {
        "format": JSON_FORMAT,
        "version": JSON_VERSION,
        "fps": float(fps),
        "frames": int(len(p)),
        "units": "mm",
        "up": "+y",
        "forward": "+z",
        "joints": list(JOINT_NAMES),
        "parents": list(PARENTS),
        "sentence": opt.sentence,
        "model_id": opt.model_id,
        **opt.extra,
        "positions": np.round(p.astype(np.float64), 2).tolist(),
    }


def _write_json(path: Path, p: np.ndarray, fps: float, opt: ExportOptions) -> Path:
    text = json.dumps(motion_json(p, fps, opt), separators=(",", ":"))
    return atomic_write_text(path, text)


def _write_bvh(path: Path, p: np.ndarray, fps: float, opt: ExportOptions) -> Path:
    from kinetext.io.bvh_write import write_bvh

    return write_bvh(path, p, fps, opt.rig)


def _write_glb(path: Path, p: np.ndarray, fps: float, opt: ExportOptions) -> Path:
    from kinetext.io.gltf import write_glb

    return write_glb(path, p, fps, opt.rig, opt.sentence)


def _write_video(path: Path, p: np.ndarray, fps: float, opt: ExportOptions) -> Path:
    from kinetext.render.stick import StickConfig, render_stick

    return render_stick(p, fps, path, sentence=opt.sentence, titles=opt.titles, config=opt.stick or StickConfig())


def _write_html(path: Path, p: np.ndarray, fps: float, opt: ExportOptions) -> Path:
    from kinetext.render.html import write_html

    return write_html(path, p, fps, opt.sentence)


def _write_png(path: Path, p: np.ndarray, fps: float, opt: ExportOptions) -> Path:
    from kinetext.render.trajectory import render_trajectory

    return render_trajectory(p, fps, path, sentence=opt.sentence, titles=opt.titles)


WRITERS: dict[str, Callable[[Path, np.ndarray, float, ExportOptions], Path]] = {
    ".npy": _write_npy,
    ".json": _write_json,
    ".bvh": _write_bvh,
    ".glb": _write_glb,
    ".mp4": _write_video,
    ".gif": _write_video,
    ".html": _write_html,
    ".png": _write_png,
}
FORMATS: tuple[str, ...] = tuple(ext[1:] for ext in WRITERS)


def check_output_path(path: str | Path) -> Path:
    """Raise ValueError for an extension no writer knows; return the path."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in WRITERS:
        known = ", ".join(WRITERS)
        raise ValueError(f"{path}: unknown output format {ext or '(no extension)'!r} (known: {known})")
    return path


def write_motion(path: str | Path, positions: np.ndarray, fps: float, options: ExportOptions = ExportOptions()) -> Path:
    """Write one motion to `path` in the format of its extension. Returns the path written (an .mp4 without
    ffmpeg becomes a .gif)."""
    path = check_output_path(path)
    p, out_fps, opt = _prepared(positions, fps, options)
    return WRITERS[path.suffix.lower()](path, p, out_fps, opt)


def write_outputs(
    paths: Sequence[str | Path], positions: np.ndarray, fps: float, options: ExportOptions = ExportOptions()
) -> list[Path]:
    """Write one motion to several files; every extension is checked before anything is written."""
    checked = [check_output_path(p) for p in paths]
    p, out_fps, opt = _prepared(positions, fps, options)
    return [WRITERS[q.suffix.lower()](q, p, out_fps, opt) for q in checked]


MAX_MOTION_BYTES = 512 * 2**20  # a 120 s motion at 100 fps is 3 MB as .npy and ~15 MB as .json


def read_motion_file(path: str | Path, fps: float | None = None, rig: str = "kinetext") -> Motion:
    """Read .npy (needs `fps`), .json (kinetext-motion) or .bvh (with `rig`) as a Motion."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".bvh":
        from kinetext.io.bvh import read_bvh

        return read_bvh(path, rig=rig)
    if ext == ".npy":
        if fps is None:
            raise ValueError(f"{path}: a .npy motion has no frame rate inside; give fps")
        return Motion(read_npy_positions(path), fps=fps, name=path.stem)  # header checked before the data is read
    if ext == ".json":
        return read_json_motion(path, JSON_FORMAT, JOINT_NAMES, MAX_MOTION_BYTES)
    raise ValueError(f"{path}: cannot read motions from {ext or '(no extension)'!r} (readable: .npy, .json, .bvh)")
