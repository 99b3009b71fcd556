"""`kinetext train-tokenizer`: train the motion tokenizer (residual VQ-VAE) on a store; measure its reconstructions.

    kinetext train-tokenizer --data STORE --out DIR --preset cpu [--threads 1] [--minutes M] [--resume]
    kinetext train-tokenizer --data STORE --out DIR --report-only [--split test]

When the schedule finishes, `DIR/best.safetensors` is measured on `--split` (test by default) and the figures are
written to `DIR/report-SPLIT.json` (MPJPE in mm; jump root rise and kick ankle height, decoded vs captured).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from kinetext.console import add_run_arguments, check_run_dir, check_schedule
from kinetext.models.rvq import TOKENIZER_PRESETS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="dataset store directory (from `kinetext prepare`)")
    parser.add_argument("--out", required=True, help="run directory: checkpoints, train.log, metrics.jsonl")
    parser.add_argument("--preset", choices=TOKENIZER_PRESETS, default="cpu", help="model size and schedule")
    add_run_arguments(parser)
    parser.add_argument("--split", default="test", help="split the finished run is measured on (default test)")
    parser.add_argument("--report-only", action="store_true", help="only measure DIR/best.safetensors on --split")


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
    check_schedule(args.minutes, args.steps, args.resume)
    from kinetext.training.tokenizer import LATEST, RUN_FILES

    check_run_dir(out, args.resume, args.overwrite, LATEST, RUN_FILES)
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
