"""`kinetext generate`: sentence(s) -> animation files (.npy .json .bvh .mp4 .gif .html .png, by extension).

  kinetext generate "TEXT" [--checkpoint PATH] [--seconds S | --frames N] [--seed N] -o OUT [-o OUT2 ...]
  kinetext generate --from-file sentences.txt -o OUT_DIR [--format npy,bvh,...] [--batch-size B]
Batch mode writes OUT_DIR/NNNN_<words>.<ext> per sentence and format plus OUT_DIR/manifest.json.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from kinetext.atomic import atomic_write_text
from kinetext.console import one_line_warnings
from kinetext.render.export import FORMATS, ExportOptions, check_output_path, write_outputs


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("text", nargs="?", help="the sentence (omit with --from-file)")
    p.add_argument("--from-file", type=Path, help="one sentence per line (blank lines and '#' lines are skipped)")
    p.add_argument(
        "-o", "--output", action="append", default=[], help="output file (repeatable); a folder with --from-file"
    )
    p.add_argument("--format", default="npy", help=f"batch mode: comma list of {','.join(FORMATS)} (default npy)")
    p.add_argument("--checkpoint", help="a .safetensors checkpoint (default: the bundled one)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--seconds", type=float, help="total length in seconds (default: predicted from the sentence)")
    g.add_argument("--frames", type=int, help="total length in frames at the checkpoint's fps")
    p.add_argument(
        "--seed", type=int, default=0, help="recorded in the outputs; no effect on these (deterministic) models"
    )
    p.add_argument("--no-split", action="store_true", help="generate the whole sentence at once (no clause splitting)")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument(
        "--no-fit", action="store_true", help="write the positions as the model predicts them (no rigid body, no feet)"
    )
    p.add_argument("--no-feet", action="store_true", help="fit the rigid body but do not plant the feet")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1: fastest for generation)")
    p.add_argument("--dpi", type=int, default=100, help="resolution of .mp4/.gif renders")
    p.add_argument("--quiet", action="store_true", help="no progress bar")  # fmt: skip


def _slug(sentence: str, n: int = 48) -> str:
    s = re.sub(r"[^a-z0-9]+", "-", sentence.lower()).strip("-")
    return s[:n].rstrip("-") or "sentence"


def read_sentences(path: Path) -> list[str]:
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as e:
        raise FileNotFoundError(f"{path}: cannot read sentences ({e.strerror})") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not UTF-8 text at byte {e.start}") from None
    out = [ln.strip() for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    if not out:
        raise ValueError(f"{path}: no sentences (one per line)")
    return out


def run(args: argparse.Namespace) -> int:
    with one_line_warnings("generate"):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from kinetext.generation.generate import Generator
    from kinetext.motion.fit import FitConfig
    from kinetext.render.stick import StickConfig

    if args.from_file is None and not args.text:
        raise ValueError("give a sentence, or --from-file FILE")
    if args.from_file is not None and args.text:
        raise ValueError("give a sentence or --from-file, not both")
    if not args.output:
        raise ValueError("give at least one output with -o (e.g. -o walk.mp4)")
    stick = StickConfig(dpi=args.dpi)
    fit = None if args.no_fit else FitConfig(feet=not args.no_feet)
    if args.from_file is None:
        outputs = [check_output_path(o) for o in args.output]  # refuse unknown formats before loading anything
        gen = Generator.load(args.checkpoint, device=args.device, threads=args.threads, fit=fit)
        result = gen.generate(
            args.text, seconds=args.seconds, frames=args.frames, seed=args.seed, split=not args.no_split
        )
        opts = ExportOptions(sentence=args.text, model_id=gen.model_id, stick=stick, extra=_extra(result))
        for path in write_outputs(outputs, result.positions, result.fps, opts):
            print(f"{path}  ({result.frames} frames, {result.frames / result.fps:.2f} s at {result.fps:g} fps)")
        return 0

    if len(args.output) != 1:
        raise ValueError("with --from-file, give one output folder: -o OUT_DIR")
    out_dir = Path(args.output[0])
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"{out_dir}: is a file; with --from-file -o names a folder")
    formats = [f.strip().lower().lstrip(".") for f in args.format.split(",") if f.strip()]
    for f in formats:
        check_output_path(out_dir / f"x.{f}")
    sentences = read_sentences(args.from_file)
    gen = Generator.load(args.checkpoint, device=args.device, threads=args.threads, fit=fit)
    results = gen.generate_batch(
        sentences,
        seconds=args.seconds,
        frames=args.frames,
        seed=args.seed,
        split=not args.no_split,
        batch_size=args.batch_size,
        progress=not args.quiet,
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    manifest = []
    for i, r in enumerate(results):
        stem = f"{i:04d}_{_slug(r.sentence)}"
        opts = ExportOptions(sentence=r.sentence, model_id=gen.model_id, stick=stick, extra=_extra(r))
        paths = write_outputs([out_dir / f"{stem}.{f}" for f in formats], r.positions, r.fps, opts)
        manifest.append({"sentence": r.sentence, "frames": r.frames, "files": [p.name for p in paths]})
    info = {"model_id": gen.model_id, "fps": gen.fps, "seed": args.seed, "split": not args.no_split, "items": manifest}
    atomic_write_text(out_dir / "manifest.json", json.dumps(info, indent=1))
    print(f"{out_dir}: {len(results)} sentences x {len(formats)} formats", file=sys.stderr)
    return 0


def _extra(result) -> dict:
    return {"seed": result.seed, "segments": result.segments}
