"""`kinetext train-masked`: train the text-conditioned token generator (masked + residual transformers) on a store,
over the codes of a trained motion tokenizer, conditioned on all-MiniLM-L6-v2's sentence vector.

    kinetext train-masked --data STORE --tokenizer FILE --out DIR --preset cpu [--threads 1] [--minutes M] [--resume]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from kinetext.models.masked import MASKED_PRESETS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="dataset store directory (from `kinetext prepare`)")
    parser.add_argument("--tokenizer", required=True, help="a trained tokenizer file (from `kinetext train-tokenizer`)")
    parser.add_argument("--out", required=True, help="run directory: checkpoints, caches, train.log, metrics.jsonl")
    parser.add_argument("--preset", choices=MASKED_PRESETS, default="cpu", help="model size and schedule")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    parser.add_argument("--minutes", type=float, default=None, help="stop this session after M minutes of wall time")
    parser.add_argument("--steps", type=int, default=None, help="length of the schedule in steps (default: preset's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resume", action="store_true", help="continue DIR/latest.safetensors")
    parser.add_argument("--overwrite", action="store_true", help="start afresh in a directory holding another run")


def check_run_dir(out: Path, resume: bool, overwrite: bool) -> None:
    from kinetext.atomic import describe_existing
    from kinetext.training.masked import LATEST, RUN_FILES

    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out}: exists ({describe_existing(out)}); --out names a run directory")
    if resume:
        if not (out / LATEST).is_file():
            raise FileNotFoundError(f"{out}: no {LATEST} to --resume; leave out --resume to start")
        return
    present = [n for n in RUN_FILES if (out / n).exists()]
    if present and not overwrite:
        raise FileExistsError(
            f"{out}: holds another run ({', '.join(present)}); pass --resume to continue it, --overwrite to start "
            "afresh there (its checkpoints and logs are replaced), or choose another --out"
        )


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if args.threads is not None and not 1 <= args.threads <= 1024:
        raise ValueError(f"--threads must be in 1..1024, got {args.threads}")
    if args.minutes is not None and not (math.isfinite(args.minutes) and args.minutes > 0):
        raise ValueError(f"--minutes must be a positive number, got {args.minutes}")
    if args.steps is not None and args.steps < 1:
        raise ValueError(f"--steps must be at least 1, got {args.steps}")
    if args.resume and args.steps is not None:
        raise ValueError("--steps cannot change a run on --resume (its schedule is in latest.safetensors)")
    if not Path(args.tokenizer).is_file():
        raise FileNotFoundError(f"{args.tokenizer}: tokenizer file not found")
    check_run_dir(out, args.resume, args.overwrite)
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
