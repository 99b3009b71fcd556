"""`kinetext train-masked`: train the text-conditioned token generator (masked + residual transformers) on a store,
over the codes of a trained motion tokenizer, conditioned on all-MiniLM-L6-v2's sentence vector.

    kinetext train-masked --data STORE --tokenizer FILE --out DIR --preset cpu [--threads 1] [--minutes M] [--resume]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from kinetext.console import add_run_arguments, check_run_dir, check_schedule
from kinetext.models.masked import MASKED_PRESETS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="dataset store directory (from `kinetext prepare`)")
    parser.add_argument("--tokenizer", required=True, help="a trained tokenizer file (from `kinetext train-tokenizer`)")
    parser.add_argument("--out", required=True, help="run directory: checkpoints, caches, train.log, metrics.jsonl")
    parser.add_argument("--preset", choices=MASKED_PRESETS, default="cpu", help="model size and schedule")
    add_run_arguments(parser)


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if args.threads is not None and not 1 <= args.threads <= 1024:
        raise ValueError(f"--threads must be in 1..1024, got {args.threads}")
    check_schedule(args.minutes, args.steps, args.resume)
    if not Path(args.tokenizer).is_file():
        raise FileNotFoundError(f"{args.tokenizer}: tokenizer file not found")
    from kinetext.training.masked import LATEST, RUN_FILES

    check_run_dir(out, args.resume, args.overwrite, LATEST, RUN_FILES)
    from kinetext.models.masked import masked_preset
    from kinetext.training.masked import train_masked

    config = masked_preset(args.preset)
    config.seed = args.seed
    if args.steps is not None:
        config.train.steps = args.steps
    result = train_masked(config, args.data, args.tokenizer, out, threads=args.threads, minutes=args.minutes,
                          resume=args.resume, echo=print)  # fmt: skip
    state = "finished" if result.finished else "stopped (continue with --resume)"
    val = result.last_val
    print(
        f"{state} at step {result.steps}; best val_loss {result.best_val:.4f} at step {result.best_step}; last "
        f"validation: base acc {val.get('val_base_acc', float('nan')):.3f}, residual acc "
        f"{val.get('val_res_acc', float('nan')):.3f}; {result.wall_seconds / 60:.1f} min; checkpoints in {out}"
    )
    return 0
