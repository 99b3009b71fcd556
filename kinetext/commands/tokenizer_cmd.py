"""`kinetext train-tokenizer`: train the motion tokenizer (residual VQ-VAE) on a store; measure its reconstructions.

    kinetext train-tokenizer --data STORE --out DIR --preset cpu [--threads 1] [--minutes M] [--resume]
    kinetext train-tokenizer --data STORE --out DIR --report-only [--split test]

When the schedule finishes, `DIR/best.safetensors` is measured on `--split` (test by default) and the figures are
written to `DIR/report-SPLIT.json` (MPJPE in mm; jump root rise and kick ankle height, decoded vs captured).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from kinetext.models.rvq import TOKENIZER_PRESETS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="dataset store directory (from `kinetext prepare`)")
    parser.add_argument("--out", required=True, help="run directory: checkpoints, train.log, metrics.jsonl")
    parser.add_argument("--preset", choices=TOKENIZER_PRESETS, default="cpu", help="model size and schedule")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    parser.add_argument("--minutes", type=float, default=None, help="stop this session after M minutes of wall time")
    parser.add_argument("--steps", type=int, default=None, help="length of the schedule in steps (default: preset's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resume", action="store_true", help="continue DIR/latest.safetensors")
    parser.add_argument("--overwrite", action="store_true", help="start afresh in a directory holding another run")
    parser.add_argument("--split", default="test", help="split the finished run is measured on (default test)")
    parser.add_argument("--report-only", action="store_true", help="only measure DIR/best.safetensors on --split")


def check_run_dir(out: Path, resume: bool, overwrite: bool) -> None:
    from kinetext.atomic import describe_existing
    from kinetext.training.tokenizer import LATEST, RUN_FILES

    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out}: exists ({describe_existing(out)}); --out names a run directory")
    present = [n for n in RUN_FILES if (out / n).exists()]
    if resume:
        if not (out / LATEST).is_file():
            raise FileNotFoundError(f"{out}: no {LATEST} to --resume; leave out --resume to start")
        return
    if present and not overwrite:
        raise FileExistsError(
            f"{out}: holds another run ({', '.join(present)}); pass --resume to continue it, --overwrite to start "
            "afresh there (its checkpoints and logs are replaced), or choose another --out"
        )


def _report(out: Path, data: str, split: str) -> dict:
    from kinetext.atomic import atomic_write_text
    from kinetext.training.tokenizer import BEST, reconstruction_report

    report = reconstruction_report(out / BEST, data, split)
    atomic_write_text(out / f"report-{split}.json", json.dumps(report, indent=2) + "\n")
    events = "; ".join(
        f"{a} {e['quantity']} decoded {e['decoded_median']:.0f} vs captured {e['captured_median']:.0f} mm "
        f"(median clip ratio {e['median_clip_ratio']}, {e['clips']} clips)"
        for a, e in report["events"].items()
    )
    print(
        f"{split}: {report['clips']} clips, MPJPE {report['mpjpe_mm']:.1f} mm (root-relative "
        f"{report['mpjpe_root_relative_mm']:.1f} mm){'; ' + events if events else ''}; {out / f'report-{split}.json'}"
    )
    return report


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if args.threads is not None and not 1 <= args.threads <= 1024:
        raise ValueError(f"--threads must be in 1..1024, got {args.threads}")
    if args.report_only:
        if args.threads is not None:
            import torch

            torch.set_num_threads(args.threads)
        _report(out, args.data, args.split)
        return 0
    if args.minutes is not None and not (math.isfinite(args.minutes) and args.minutes > 0):
        raise ValueError(f"--minutes must be a positive number, got {args.minutes}")
    if args.steps is not None and args.steps < 1:
        raise ValueError(f"--steps must be at least 1, got {args.steps}")
    if args.resume and args.steps is not None:
        raise ValueError("--steps cannot change a run on --resume (its schedule is in latest.safetensors)")
    check_run_dir(out, args.resume, args.overwrite)
    from kinetext.models.rvq import tokenizer_preset
    from kinetext.training.tokenizer import train_tokenizer

    config = tokenizer_preset(args.preset)
    config.seed = args.seed
    if args.steps is not None:
        config.train.steps = args.steps
    result = train_tokenizer(config, args.data, out, args.threads, args.minutes, args.resume, echo=print)
    state = "finished" if result.finished else "stopped (continue with --resume)"
    print(
        f"{state} at step {result.steps}; best val_rec {result.best_val:.4f} at step {result.best_step}; "
        f"{result.wall_seconds / 60:.1f} min; checkpoints in {out}"
    )
    if result.finished:
        _report(out, args.data, args.split)
    return 0
