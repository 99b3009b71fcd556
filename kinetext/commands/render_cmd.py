"""`kinetext render`: a dataset item's generation beside its ground truth, or a motion file as a video / plot.

  kinetext render --item ID --store STORE [--checkpoint PATH] [--sentence K] [--seed N] -o OUT.mp4 [-o OUT.png]
  kinetext render --input motion.{npy,json,bvh} [--input-fps F] [--input-rig NAME] [--title TEXT] -o OUT.EXT
      [--fps F] [--rig kinetext|mixamo|smpl] [--trim START:END] [--loop]     (OUT.EXT: any `kinetext generate` format)
--fps / --rig / --trim / --loop are the output's (render.export); an .npy input's rate is --input-fps, else --fps (then
not resampled), else 12.5; a .bvh input's rig map is --input-rig, else --rig (so `--rig bandai` still reads Bandai).
With --item, .mp4/.gif show [generated | ground truth] side by side and .png their two Fig. 4 trajectories; the
generated motion has the item's length (the ground truth resampled to the checkpoint's fps if the store's differs).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from kinetext.console import add_trust_argument, check_device, check_dpi, one_line_warnings, refuse_existing
from kinetext.render.export import add_export_arguments

SIDE_BY_SIDE = (".mp4", ".gif", ".png")


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--item", help="a dataset clip id (or its index) in --store")
    src.add_argument("--input", type=Path, help="a motion file (.npy, .json, .bvh)")
    p.add_argument("--store", type=Path, help="the dataset store holding --item")
    p.add_argument("--checkpoint", help="a .safetensors checkpoint (default: the bundled one)")
    p.add_argument("--sentence", type=int, default=0, help="which of the item's sentences to generate from")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-split", action="store_true", help="generate the whole sentence at once")
    p.add_argument("--input-fps", type=float, help="frame rate of an --input .npy (default: --fps, else 12.5)")
    p.add_argument("--input-rig", help="rig map of an --input .bvh (kinetext, bandai, mixamo, smpl; default: --rig)")
    add_export_arguments(p, "the input's")
    p.add_argument("--title", default=None, help="title of an --input render (default: its sentence, if any)")
    p.add_argument("--dpi", type=int, default=100)
    p.add_argument("--device", default="cpu")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    add_trust_argument(p)
    p.add_argument("-o", "--output", action="append", default=[], required=True, help="output file (repeatable)")


MAX_RENDER_FRAMES = 20_000  # .mp4/.gif/.png of an --input: ~6.5 ms a frame, so at most ~2 min of drawing
RENDERED = (".mp4", ".gif", ".png")


def _check_input(path: Path, outputs: list[Path], trimmed: bool) -> None:
    """An --input .npy's frame count from its header, before anything is read (kinetext.io.positions)."""
    if path.suffix.lower() == ".npy":
        from kinetext.io.positions import NUM_JOINTS, npy_header

        frames = npy_header(path, ".npy motion", (NUM_JOINTS, 3))[0][0]
        _check_frames(path, frames, outputs, trimmed)


def _read_input(path: Path, fps: float, rig: str):
    """The --input motion: .npy and .json through kinetext.io.positions (header-first, every field checked),
    anything else through render.export.read_motion_file."""
    from kinetext.io.positions import read_json_motion, read_npy_positions
    from kinetext.motion.types import Motion
    from kinetext.render.export import JOINT_NAMES, JSON_FORMAT, MAX_MOTION_BYTES, read_motion_file

    ext = path.suffix.lower()
    if ext == ".npy":
        return Motion(read_npy_positions(path), fps=fps, name=path.stem)
    if ext == ".json":
        return read_json_motion(path, JSON_FORMAT, JOINT_NAMES, MAX_MOTION_BYTES)
    return read_motion_file(path, fps=fps, rig=rig)


def _check_frames(path: Path, frames: int, outputs: list[Path], trimmed: bool) -> None:
    drawn = [o for o in outputs if o.suffix.lower() in RENDERED]
    if drawn and not trimmed and frames > MAX_RENDER_FRAMES:
        raise ValueError(
            f"{path}: {frames} frames; {drawn[0].suffix} renders at most {MAX_RENDER_FRAMES} (about "
            f"{MAX_RENDER_FRAMES * 0.0065 / 60:.0f} min of drawing): write .npy/.json/.bvh, or render a part"
        )


def run(args: argparse.Namespace) -> int:
    with one_line_warnings("render"):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from kinetext.io.target_rigs import TARGET_RIGS
    from kinetext.render.export import (
        ExportOptions,
        check_output_path,
        export_settings,
        write_outputs,
    )
    from kinetext.render.stick import StickConfig

    outputs = [check_output_path(o) for o in args.output]
    check_dpi(args.dpi)
    if args.input_fps is not None and not (math.isfinite(args.input_fps) and 1 <= args.input_fps <= 1000):
        raise ValueError(f"--input-fps must be in 1..1000, got {args.input_fps}")
    rigged = any(o.suffix.lower() in (".bvh", ".glb") for o in outputs)
    # --rig bandai (a rig kinetext reads, not writes) without .bvh/.glb outputs names the input's rig only
    settings = export_settings(args, rig=args.rig if args.rig in TARGET_RIGS or rigged else "kinetext")
    if args.item is not None and (args.loop or args.trim):
        raise ValueError("--loop and --trim apply to --input (an --item's two panels keep the item's length)")
    if not 0 <= args.seed < 2**63:
        raise ValueError(f"--seed must be a whole number in 0..2**63-1, got {args.seed}")
    check_device(args.device)
    if not args.overwrite:
        refuse_existing(outputs)
    stick = StickConfig(dpi=args.dpi)
    if args.input is not None:
        _check_input(args.input, outputs, bool(getattr(args, "trim", None)))
        m = _read_input(args.input, args.input_fps or args.fps or 12.5, args.input_rig or args.rig)
        _check_frames(args.input, m.frames, outputs, bool(getattr(args, "trim", None)))
        title = args.title if args.title is not None else m.meta.get("sentence", "")
        for path in write_outputs(outputs, m.positions, m.fps, ExportOptions(sentence=title, stick=stick, **settings)):
            print(f"{path}  (from {m.frames} frames at {m.fps:g} fps)")
        return 0

    bad = [str(o) for o in outputs if o.suffix.lower() not in SIDE_BY_SIDE]
    if bad:
        raise ValueError(f"{bad[0]}: --item renders {', '.join(SIDE_BY_SIDE)} (use `kinetext generate` for files)")
    if args.store is None:
        raise ValueError("--item needs --store STORE")
    from kinetext.data.store import DatasetStore
    from kinetext.generation.generate import Generator
    from kinetext.motion.resample import resample_positions
    from kinetext.render.stick import render_stick
    from kinetext.render.trajectory import render_trajectory

    store = DatasetStore.open(args.store)
    item: int | str = args.item
    try:
        record = store.record(item)
    except KeyError:
        if not (args.item.isdigit() and int(args.item) < len(store)):
            raise ValueError(f"{args.store}: no clip with id or index {args.item!r}") from None
        item = int(args.item)
        record = store.record(item)
    sentences = list(record.sentences) + list(record.test_sentences)
    if not 0 <= args.sentence < len(sentences):
        raise ValueError(
            f"clip {record.id!r} has {len(sentences)} sentences; --sentence {args.sentence} is out of range"
        )
    sentence = sentences[args.sentence]
    gen = Generator.load(args.checkpoint, device=args.device, trust=args.trust_checkpoint)
    truth = np.asarray(store.clip_positions(item), dtype=np.float32)
    if abs(store.fps - gen.fps) > 1e-6:
        truth = resample_positions(truth, store.fps, gen.fps)
    result = gen.generate(sentence, frames=len(truth), seed=args.seed, split=not args.no_split)
    titles = ("generated", f"ground truth ({record.id})")
    fps, panels = gen.fps, [result.positions, truth]
    if settings["fps"] is not None:  # both panels at the output rate, the same way every export resamples
        from kinetext.motion.resample import resample_body

        fps, panels = settings["fps"], [resample_body(q, gen.fps, settings["fps"]) for q in panels]
    for out in outputs:
        if out.suffix.lower() == ".png":
            path = render_trajectory(panels, fps, out, sentence=sentence, titles=titles)
        else:
            path = render_stick(panels, fps, out, sentence=sentence, titles=titles, config=stick)
        print(f"{path}  ({len(panels[1])} frames at {fps:g} fps)")
    return 0
