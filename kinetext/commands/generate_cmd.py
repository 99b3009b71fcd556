"""`kinetext generate`: sentence(s) -> animation files (.npy .json .bvh .mp4 .gif .html .png, by extension).

  kinetext generate "TEXT" [--checkpoint PATH] [--seconds S | --frames N] [--seed N] [--takes K] -o OUT [-o OUT2 ...]
  kinetext generate --from-file sentences.txt -o OUT_DIR [--format npy,bvh,...] [--batch-size B]
Batch mode is kinetext.generation.batch (a resumable job): OUT_DIR/NNNN_<words>.<ext> per sentence and format,
written as they are made, then OUT_DIR/manifest.json; a rerun of the same batch continues after the last whole
chunk; another batch, or files this batch did not write, are refused without --overwrite. This module parses and
checks the options and hands the batch its writer (render.export.write_outputs).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kinetext.atomic import no_replace, remove_stale_temps
from kinetext.console import add_trust_argument, check_device, check_dpi, one_line_warnings, refuse_existing
from kinetext.render.export import (
    FORMATS,
    ExportOptions,
    add_export_arguments,
    check_output_path,
    export_job_fields,
    export_settings,
    prepared_frames,
    write_outputs,
)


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
        "--seed",
        type=int,
        default=0,
        help="the take of a generative (token) checkpoint; recorded in the outputs; the paper model is deterministic",
    )
    p.add_argument(
        "--takes", type=int, default=1,
        help="K takes of one sentence, seeds --seed .. --seed+K-1, each output as NAME-seedN.EXT (a generative "
        "checkpoint's takes differ; the paper model's are one motion)",
    )  # fmt: skip
    p.add_argument("--no-split", action="store_true", help="generate the whole sentence at once (no clause splitting)")
    p.add_argument(
        "--literal",
        action="store_true",
        help="read every word as written (default: verbs the model never saw are read as their WordNet relatives, "
        "and each clause as its nearest training sentence when the sentence bank is built)",
    )
    p.add_argument(
        "--no-snap",
        action="store_true",
        help="do not read clauses as their nearest training sentences (kinetext sentence-bank; docs/generation.md)",
    )
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument(
        "--no-fit", action="store_true", help="write the positions as the model predicts them (no rigid body, no feet)"
    )
    p.add_argument("--no-feet", action="store_true", help="fit the rigid body but do not plant the feet")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1: fastest for generation)")
    p.add_argument("--dpi", type=int, default=100, help="resolution of .mp4/.gif renders (10..600)")
    add_export_arguments(p, "the checkpoint's, 12.5 for the bundled model")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    add_trust_argument(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    with one_line_warnings("generate"):
        return _run(args)


def _check_options(args: argparse.Namespace) -> None:
    check_dpi(args.dpi)
    if not 0 <= args.seed < 2**63:
        raise ValueError(f"--seed must be a whole number in 0..2**63-1, got {args.seed}")
    if not 1 <= args.takes <= 16:
        raise ValueError(f"--takes must be in 1..16, got {args.takes}")
    if args.takes > 1 and args.from_file is not None:
        raise ValueError("--takes applies to one sentence, not --from-file")
    if not 1 <= args.batch_size <= 4096:
        raise ValueError(f"--batch-size must be in 1..4096, got {args.batch_size}")
    if not 1 <= args.threads <= 1024:
        raise ValueError(f"--threads must be in 1..1024, got {args.threads}")
    check_device(args.device)
    export_settings(args)  # --fps, --rig, --trim: refused before anything is loaded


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
    _check_options(args)
    stick = StickConfig(dpi=args.dpi)
    fit = None if args.no_fit else FitConfig(feet=not args.no_feet)
    if args.from_file is None:
        outputs = [check_output_path(o) for o in args.output]  # refuse unknown formats before loading anything
        if args.takes > 1:  # NAME-seedN.EXT per take
            outputs = [
                o.with_name(f"{o.stem}-seed{args.seed + k}{o.suffix}") for k in range(args.takes) for o in outputs
            ]
        if not args.overwrite:
            refuse_existing(outputs)
        gen = Generator.load(
            args.checkpoint, device=args.device, threads=args.threads, fit=fit, trust=args.trust_checkpoint,
            lexicon=not args.literal, snap=not (args.literal or args.no_snap),
        )  # fmt: skip
        per_take = len(outputs) // args.takes
        for k in range(args.takes):
            result = gen.generate(
                args.text, seconds=args.seconds, frames=args.frames, seed=args.seed + k, split=not args.no_split
            )
            if result.rewrites and k == 0:
                print(f"read {result.rewrites_text()} (wording the model never saw; --literal keeps it as written)")
            extra = result.file_metadata()
            opts = ExportOptions(
                sentence=args.text, model_id=gen.model_id, stick=stick, extra=extra, **export_settings(args)
            )
            mine = outputs[k * per_take : (k + 1) * per_take]
            for folder in {o.parent for o in mine}:  # what a killed run left: temps its owner records say are stale
                remove_stale_temps(folder, [o.name for o in mine if o.parent == folder])
            with no_replace(not args.overwrite):  # the binding check: at the rename (a file made meanwhile is kept)
                written = write_outputs(mine, result.positions, result.fps, opts)
            frames, fps = prepared_frames(result.positions, result.fps, opts), opts.fps or result.fps  # as written
            for path in written:
                print(f"{path}  ({frames} frames, {frames / fps:.2f} s at {fps:g} fps, seed {result.seed})")
        _snap_note(gen)
        return 0
    return _run_batch(args, stick, fit)


def _snap_note(gen) -> None:
    """After the outputs, one line when snapping was asked for and no bank is built for this model's store (a model
    without a training vocabulary has none to find: nothing to say)."""
    if gen.snapping.enabled and gen.snapping.vocabulary and not gen.snapping.active:
        print(f"note: clauses are read as written: {gen.snapping.note}", file=sys.stderr)


def _run_batch(args: argparse.Namespace, stick, fit) -> int:
    from kinetext.generation import batch
    from kinetext.generation.generate import Generator

    if len(args.output) != 1:
        raise ValueError("with --from-file, give one output folder: -o OUT_DIR")
    out_dir = Path(args.output[0])
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"{out_dir}: is a file; with --from-file -o names a folder")
    formats = [f.strip().lower().lstrip(".") for f in args.format.split(",") if f.strip()]
    if not formats:
        raise ValueError("--format names no format")
    for f in formats:
        check_output_path(out_dir / f"x.{f}")
    batch.check_source(args.from_file, out_dir)
    sentences = batch.read_sentences(args.from_file)
    gen = Generator.load(
        args.checkpoint, device=args.device, threads=args.threads, fit=fit, trust=args.trust_checkpoint,
        lexicon=not args.literal, snap=not (args.literal or args.no_snap),
    )  # fmt: skip
    options = {
        "dpi": args.dpi,
        **({"literal": True} if args.literal else {}),  # only when set: a job written before --literal still matches
        **({"snap": True} if gen.snapping.active else {}),  # likewise: a job written without snapping refuses it
        **export_job_fields(args),  # likewise --fps, --rig, --trim, --loop
    }
    spec = batch.BatchSpec(
        sentences, formats, seconds=args.seconds, frames=args.frames, seed=args.seed, split=not args.no_split,
        batch_size=args.batch_size, options=options, fps=args.fps,
    )  # fmt: skip

    def write(result, targets: list[Path]) -> tuple[list[Path], int]:
        opts = ExportOptions(
            sentence=result.sentence, model_id=gen.model_id, stick=stick, extra=result.file_metadata(),
            **export_settings(args),
        )  # fmt: skip
        paths = write_outputs(targets, result.positions, result.fps, opts)
        return paths, prepared_frames(result.positions, result.fps, opts)  # as written (--fps, --trim, --loop)

    code = batch.run_batch(gen, spec, out_dir, write, overwrite=args.overwrite, progress=not args.quiet)
    if code == 0:
        _snap_note(gen)
    return code
