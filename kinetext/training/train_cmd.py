"""`kinetext train`: train the paper's model (a preset, an ablation) or a baseline on a prepared store."""

from __future__ import annotations

import argparse
import os

from kinetext.config import ABLATIONS, PRESETS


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


def run(args: argparse.Namespace) -> int:
    if args.device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ValueError(f"--device {args.device}: no CUDA device is available")
    if args.threads is not None:
        import torch

        torch.set_num_threads(args.threads)
    from kinetext.training.trainer import train

    cfg = build_config(args)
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
