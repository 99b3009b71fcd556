"""`kinetext train`: train the paper's model (a preset, an ablation) or a baseline on a prepared store."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from kinetext.config import ABLATIONS, PRESETS
from kinetext.console import check_device


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="dataset store directory (from `kinetext prepare`)")
    parser.add_argument("--out", required=True, help="run directory: checkpoints, logs, config")
    parser.add_argument("--preset", choices=PRESETS, default="paper", help="model sizes and schedule (default paper)")
    parser.add_argument("--ablation", choices=ABLATIONS, default=None, help="one of the paper's ablations (4.4)")
    parser.add_argument("--model", default="ours", help="model kind: ours (default), jl2p, lin")
    parser.add_argument("--epochs", type=int, default=None, help="maximum epochs (early stopping may stop sooner)")
    parser.add_argument("--max-steps", type=int, default=None, help="stop after N optimiser steps")
    parser.add_argument("--batch-size", type=int, default=None, help="items per step and process (default 32)")
    parser.add_argument("--lr", type=float, default=None, help="initial learning rate (default 1e-3)")
    parser.add_argument("--patience", type=int, default=None, help="early stopping patience in epochs")
    parser.add_argument("--mode", choices=("whole", "window"), default=None, help="whole clips or 32-frame windows")
    parser.add_argument("--max-frames", type=int, default=None, help="whole mode: crop longer clips to N frames")
    parser.add_argument("--text-encoder", default=None, help="text encoder spec (default minilm; glove for wo-bert)")
    parser.add_argument("--text-cache", default=None, help="word-feature cache directory")
    parser.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    parser.add_argument("--amp", action="store_true", help="bfloat16 autocast on CUDA")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    parser.add_argument("--resume", action="store_true", help="continue RUN_DIR/latest.safetensors")
    parser.add_argument(
        "--overwrite", action="store_true", help="start afresh in a run directory that holds another run's files"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="change one config field after the preset, e.g. data.mirror=0.5 (repeatable; docs/model.md)",
    )


def build_config(args: argparse.Namespace):
    from kinetext.config import make_config, set_option

    cfg = make_config(args.preset, args.ablation, args.model)
    if args.epochs is not None:
        cfg.optim.epochs = args.epochs
        if cfg.pose_stage_epochs:
            cfg.pose_stage_epochs = max(1, args.epochs // 2)
    if args.batch_size is not None:
        cfg.optim.batch_size = args.batch_size
    if args.lr is not None:
        cfg.optim.lr = args.lr
    if args.patience is not None:
        cfg.patience = args.patience
    if args.mode is not None:
        cfg.data.mode = args.mode
    if args.max_frames is not None:
        cfg.data.max_frames = args.max_frames
    if args.text_encoder is not None:
        cfg.data.text_encoder = args.text_encoder
    for assignment in args.set:
        cfg = set_option(cfg, assignment)
    cfg.max_steps = args.max_steps
    cfg.seed = args.seed
    cfg.amp = bool(args.amp)
    return cfg.validate()


RUN_FILES = ("latest.safetensors", "best.safetensors", "config.json", "metrics.csv")


def check_run_dir(out: Path, resume: bool, overwrite: bool) -> None:
    """Refuse to start a fresh run over another run's files (they would be replaced and metrics.csv mixed) unless
    --overwrite; refuse --resume without a `latest.safetensors` to resume."""
    from kinetext.atomic import describe_existing

    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out}: exists ({describe_existing(out)}); --out names a run directory")
    present = [n for n in RUN_FILES if (out / n).exists()]
    if resume:
        if not (out / "latest.safetensors").is_file():
            found = f" (it holds {', '.join(present)})" if present else ""
            raise FileNotFoundError(f"{out}: no latest.safetensors to --resume{found}; leave out --resume to start")
        return
    if present and not overwrite:
        raise FileExistsError(
            f"{out}: holds another run ({', '.join(present)}); pass --resume to continue it, --overwrite to start "
            "afresh there (its checkpoints and metrics.csv are replaced), or choose another --out"
        )


def run(args: argparse.Namespace) -> int:
    check_device(args.device)
    if args.threads is not None:
        import torch

        if not 1 <= args.threads <= 1024:
            raise ValueError(f"--threads must be in 1..1024, got {args.threads}")
        torch.set_num_threads(args.threads)
    for name, value in (("--epochs", args.epochs), ("--max-steps", args.max_steps), ("--batch-size", args.batch_size),
                        ("--patience", args.patience), ("--max-frames", args.max_frames)):  # fmt: skip
        if value is not None and value < 1:
            raise ValueError(f"{name} must be at least 1, got {value}")
    if args.lr is not None and not (math.isfinite(args.lr) and args.lr > 0):
        raise ValueError(f"--lr must be a positive number, got {args.lr}")
    out = Path(args.out)
    main_rank = int(os.environ.get("RANK", "0")) == 0  # under torchrun rank 0 checks (the others would race it)
    if main_rank:
        check_run_dir(out, args.resume, args.overwrite)
    if main_rank and args.overwrite and not args.resume:
        (out / "metrics.csv").unlink(missing_ok=True)  # the user asked: the new run's history starts afresh
    from kinetext.atomic import folder_lock
    from kinetext.training.trainer import train

    cfg = build_config(args)
    if main_rank:  # a second `train` into this folder refuses instead of interleaving checkpoints and metrics
        made = not out.exists()
        out.mkdir(parents=True, exist_ok=True)
        try:
            with folder_lock(out, "this run folder"):
                result = train(
                    cfg, args.data, args.out, args.text_cache, args.device, args.resume, not args.no_progress
                )
        finally:
            if made and not any(out.iterdir()):  # refused before writing anything (a bad --data): no empty folder
                out.rmdir()
    else:
        result = train(cfg, args.data, args.out, args.text_cache, args.device, args.resume, not args.no_progress)
    if result.stopped_early:
        stopped = "early stopping"
    elif cfg.max_steps is not None and result.steps >= cfg.max_steps:
        stopped = "--max-steps"
    else:
        stopped = "end of schedule"
    if int(os.environ.get("RANK", "0")) != 0:  # under torchrun only rank 0 reports
        return 0
    print(
        f"trained {result.steps} steps, {result.epochs_run} epochs ({stopped}); best val L_R {result.best_val:.4f}"
        f" at epoch {result.best_epoch}; checkpoints in {result.out_dir}"
    )
    return 0
