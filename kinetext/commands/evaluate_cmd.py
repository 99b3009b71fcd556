"""`kinetext evaluate`: the paper's tables and the text–motion metrics for checkpoints, or train the evaluator.

kinetext evaluate CHECKPOINT... --data STORE [--split test] [--protocol paper|ghosh2021-code]   (paper or token files)
                  [--evaluator PATH] [--out DIR] [--seed N]
kinetext evaluate --train-evaluator --data STORE --out PATH [--steps N] [--seed N]
kinetext evaluate CHECKPOINT... --fidelity --data STORE [--split test] [--paths user,user-whole,paper] [--out DIR]
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from kinetext.console import add_trust_argument
from kinetext.evaluation.evaluate import DEFAULT_EVALUATOR_NAME


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "checkpoints",
        nargs="*",
        metavar="CHECKPOINT",
        help="model checkpoints (.safetensors): the paper family's and token-generator files, side by side "
        "(a token generator starts from its own pose; docs/evaluation.md)",
    )
    p.add_argument("--data", required=True, help="the dataset store")
    p.add_argument("--split", default="test", help="the split to evaluate (default: test)")
    p.add_argument(
        "--novel-split",
        default="test_novel",
        help="also evaluate this split, reported separately (default: test_novel; 'none' to skip)",
    )
    p.add_argument("--protocol", default="paper", choices=("paper", "ghosh2021-code"), help="default: paper")
    p.add_argument(
        "--code-window", type=int, default=64, help="ghosh2021-code: window (frames, default 64 as the official code)"
    )
    p.add_argument(
        "--evaluator",
        help=f"text–motion evaluator checkpoint (default: STORE/{DEFAULT_EVALUATOR_NAME} if present; "
        "without one the modern metrics are skipped). With --train-evaluator: where to write it (or --out)",
    )
    p.add_argument("--out", help="output folder for the report (default: ./evaluation); --train-evaluator: the file")
    p.add_argument("--seed", type=int, default=0, help="seed of the item choice and the repeated draws (default: 0)")
    p.add_argument("--names", nargs="+", help="display names of the checkpoints, in order")
    p.add_argument(
        "--sentences",
        default="one",
        choices=("one", "all", "held-out"),
        help="per clip: one seeded choice of its sentences (default), all of them, or one held-out phrasing",
    )
    p.add_argument(
        "--initial-pose",
        default="gt",
        choices=("gt", "default"),
        help="start pose of each generation: the ground truth's first frame (default) or the model's default",
    )
    p.add_argument("--max-items", type=int, help="evaluate a seeded subset of this many items per split")
    p.add_argument("--replications", type=int, default=20, help="repeated draws for the 95 %% CIs (default: 20)")
    p.add_argument("--mm-texts", type=int, default=100, help="MultiModality: sentences (default: 100)")
    p.add_argument("--mm-samples", type=int, default=10, help="MultiModality: generations each (default: 10; 0 skips)")
    p.add_argument("--text-cache", help="word-feature cache root (default: $KINETEXT_TEXT_CACHE or ~/.cache/...)")
    p.add_argument("--threads", type=int, help="torch CPU threads")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--source",
        default=None,
        help="only the clips of one dataset of a several-source store (cmu: KIT-ML's human-written sentences; "
        "bandai), for every table and --fidelity",
    )
    f = p.add_argument_group("action fidelity (kinetext.evaluation.fidelity)")
    f.add_argument(
        "--fidelity", action="store_true", help="score action fidelity only: fidelity.md/.json/.png in --out"
    )
    f.add_argument("--paths", default="user,user-whole,paper", help="fidelity paths, comma-separated (default: all)")
    f.add_argument(
        "--phrasing",
        default="held-out",
        choices=("held-out", "training"),
        help="fidelity sentences: each item's first held-out phrasing (default) or first training phrasing",
    )
    f.add_argument("--no-fit", action="store_true", help="fidelity of the unfitted positions (default: as written)")
    f.add_argument(
        "--literal", action="store_true", help="user paths read every word as written (default: as generate does)"
    )
    add_trust_argument(p)
    g = p.add_argument_group("training the evaluator")
    g.add_argument("--train-evaluator", action="store_true", help="train the text–motion evaluator and exit")
    g.add_argument("--steps", type=int, help="evaluator training steps (default: 1500)")
    g.add_argument("--text-encoder", help="evaluator word features (default: glove)")
    g.add_argument(
        "--overwrite",
        action="store_true",
        help="replace existing output files: the report's (report.md, the CSVs, figures, fidelity.*) in --out, or "
        "the evaluator's file with --train-evaluator",
    )


def _command_line(args: argparse.Namespace) -> str:
    """The command that reproduces this evaluation, every option that changes a number spelled out."""
    parts = ["kinetext", "evaluate", *args.checkpoints, "--data", args.data, "--split", args.split]
    parts += ["--novel-split", args.novel_split, "--protocol", args.protocol, "--seed", str(args.seed)]
    parts += ["--sentences", args.sentences, "--initial-pose", args.initial_pose]
    parts += ["--replications", str(args.replications), "--mm-texts", str(args.mm_texts)]
    parts += ["--mm-samples", str(args.mm_samples)]
    if args.max_items is not None:
        parts += ["--max-items", str(args.max_items)]
    if args.source is not None:
        parts += ["--source", args.source]
    if args.evaluator:
        parts += ["--evaluator", args.evaluator]
    if args.names:
        parts += ["--names", *args.names]
    if args.out:
        parts += ["--out", args.out]
    return " ".join(shlex.quote(p) for p in parts)


def _fidelity(args: argparse.Namespace) -> int:
    from kinetext.evaluation.fidelity import PATHS, run_fidelity

    paths = [x.strip() for x in args.paths.split(",") if x.strip()]
    bad = [x for x in paths if x not in PATHS]
    if bad or not paths:
        raise ValueError(f"--paths: unknown path(s) {bad or paths} (known: {', '.join(PATHS)})")
    text, written = run_fidelity(
        args.checkpoints, args.data, Path(args.out or "evaluation"), args.split, paths, args.names, args.max_items,
        args.seed, args.phrasing, not args.no_fit, args.trust_checkpoint, args.source, not args.literal,
        overwrite=args.overwrite,
    )  # fmt: skip
    print(text)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _check_options(args: argparse.Namespace) -> None:
    """Every number option, before anything is loaded (a bad one is one line, not a traceback minutes later)."""
    if args.threads is not None and not 1 <= args.threads <= 1024:
        raise ValueError(f"--threads must be in 1..1024, got {args.threads}")
    if not 0 <= args.seed < 2**63:
        raise ValueError(f"--seed must be a whole number in 0..2**63-1, got {args.seed}")
    if not 1 <= args.code_window <= 10_000:
        raise ValueError(f"--code-window must be in 1..10000 frames, got {args.code_window}")
    if args.steps is not None and args.steps < 1:
        raise ValueError(f"--steps must be at least 1, got {args.steps}")
    if args.mm_samples < 0:
        raise ValueError(f"--mm-samples must be 0 (skip) or more, got {args.mm_samples}")


def _refuse_fidelity_outputs(args: argparse.Namespace) -> None:
    """--fidelity's files, refused before the evaluation (not after it) unless --overwrite."""
    from kinetext.atomic import refuse_existing

    out = Path(args.out or "evaluation")
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out}: exists and is not a folder; --out names the folder for fidelity.md/.json/.png")
    if not args.overwrite:
        refuse_existing([out / f"fidelity{ext}" for ext in (".md", ".json", ".png")], f" in --out {out}")


def run(args: argparse.Namespace) -> int:
    import torch

    _check_options(args)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.train_evaluator:
        from kinetext.evaluation.evaluate import train_and_save_evaluator

        if args.checkpoints:
            raise ValueError("--train-evaluator takes no CHECKPOINT arguments")
        train_and_save_evaluator(
            args.data,
            args.out or args.evaluator,
            args.seed,
            args.steps,
            args.text_encoder,
            args.text_cache,
            progress=not args.no_progress,
            overwrite=args.overwrite,
        )
        return 0
    if not args.checkpoints:
        raise ValueError("give at least one CHECKPOINT (or --train-evaluator)")
    if args.names and len(args.names) != len(args.checkpoints):
        raise ValueError(f"--names has {len(args.names)} names for {len(args.checkpoints)} checkpoints")
    for name, value in (("--replications", args.replications), ("--mm-texts", args.mm_texts)):
        if value < 1:
            raise ValueError(f"{name} must be positive, got {value}")
    if args.max_items is not None and args.max_items < 2:
        raise ValueError(f"--max-items must be at least 2, got {args.max_items}")
    if args.fidelity:
        _refuse_fidelity_outputs(args)
        return _fidelity(args)

    from kinetext.evaluation.evaluate import evaluate_checkpoints
    from kinetext.evaluation.pipeline import EvaluationConfig

    cfg = EvaluationConfig(
        protocol=args.protocol,
        sentences=args.sentences,
        initial_pose=args.initial_pose,
        seed=args.seed,
        max_items=args.max_items,
        replications=args.replications,
        mm_texts=args.mm_texts,
        mm_samples=args.mm_samples,
        code_window=args.code_window,
        source=args.source,
    )
    evaluate_checkpoints(
        args.data,
        args.checkpoints,
        cfg,
        split=args.split,
        novel_split=args.novel_split,
        names=args.names,
        evaluator=args.evaluator,
        text_cache=args.text_cache,
        out=args.out or "evaluation",
        command=_command_line(args),
        progress=not args.no_progress,
        trust=args.trust_checkpoint,
        overwrite=args.overwrite,
    )
    return 0
