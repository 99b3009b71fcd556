"""`kinetext evaluate`: the paper's tables and the text–motion metrics for checkpoints, or train the evaluator.

kinetext evaluate CHECKPOINT... --data STORE [--split test] [--protocol paper|ghosh2021-code]
                  [--evaluator PATH] [--out DIR] [--seed N]
kinetext evaluate --train-evaluator --data STORE --out PATH [--steps N] [--seed N]
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

DEFAULT_EVALUATOR_NAME = "evaluator.safetensors"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoints", nargs="*", metavar="CHECKPOINT", help="model checkpoints (.safetensors)")
    p.add_argument("--data", required=True, help="the dataset store")
    p.add_argument("--split", default="test", help="the split to evaluate (default: test)")
    p.add_argument(
        "--novel-split",
        default="test_novel",
        help="also evaluate this split, reported separately (default: test_novel; 'none' to skip)",
    )
    p.add_argument("--protocol", default="paper", choices=("paper", "ghosh2021-code"), help="default: paper")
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
        "--trust-checkpoint",
        action="store_true",
        help="load a checkpoint that names a local text-encoder folder, another encoder identity, "
        "or has no weights_sha256 (docs/reliability.md)",
    )
    g = p.add_argument_group("training the evaluator")
    g.add_argument("--train-evaluator", action="store_true", help="train the text–motion evaluator and exit")
    g.add_argument("--steps", type=int, help="evaluator training steps (default: 1500)")
    g.add_argument("--text-encoder", help="evaluator word features (default: glove)")
    g.add_argument("--overwrite", action="store_true", help="replace an existing file at the evaluator's path")


def _train(args: argparse.Namespace) -> int:
    from kinetext.data.store import DatasetStore
    from kinetext.evaluation.evaluator import EvaluatorConfig, train_from_store

    if args.checkpoints:
        raise ValueError("--train-evaluator takes no CHECKPOINT arguments")
    out = Path(args.out or args.evaluator or Path(args.data) / DEFAULT_EVALUATOR_NAME)
    _refuse_existing_evaluator(out, args.overwrite)
    store = DatasetStore.open(args.data)
    cfg = EvaluatorConfig(seed=args.seed)
    if args.steps is not None:
        if args.steps < 1:
            raise ValueError(f"--steps must be positive, got {args.steps}")
        cfg.steps = args.steps
    if args.text_encoder:
        cfg.text_encoder = args.text_encoder
    t0 = time.time()
    model = train_from_store(store, cfg, args.text_cache, progress=not args.no_progress, log=print)
    model.save(out)
    print(f"evaluator -> {out} ({model.meta['pairs']} pairs, {cfg.steps} steps, {time.time() - t0:.0f} s)")
    return 0


def _refuse_existing_evaluator(out: Path, overwrite: bool) -> None:
    """Before any training: never replace a file the user has (a trained model, say) unless --overwrite."""
    from kinetext.atomic import describe_existing

    if out.is_dir():
        raise ValueError(f"{out}: is a folder; --train-evaluator --out names the evaluator file to write")
    if not (out.exists() or out.is_symlink()) or overwrite:
        return
    what = describe_existing(out)
    try:
        from kinetext.training.checkpoint import read_header

        what += f", a kinetext {read_header(out)['kind']!r} model checkpoint"
    except ValueError:
        try:
            from safetensors import safe_open

            with safe_open(str(out), framework="pt") as f:
                what += f", a safetensors file of kind {(f.metadata() or {}).get('kind', '?')!r}"
        except Exception:  # not a safetensors file at all: the size says enough
            pass
    raise FileExistsError(
        f"{out}: exists ({what}); refusing to replace it with an evaluator: choose another --out or pass --overwrite"
    )


def _evaluator_words(evaluator, cache_root):
    from kinetext.text.cache import FeatureCache
    from kinetext.text.encoders import make_encoder
    from kinetext.text.features_cmd import default_cache_dir

    enc = make_encoder(evaluator.config.text_encoder)
    if enc.identity != evaluator.text_identity:
        raise ValueError(
            f"evaluator was trained on word features {evaluator.text_identity!r}, this installation gives "
            f"{enc.identity!r}: retrain it with --train-evaluator"
        )
    cache = FeatureCache(cache_root or default_cache_dir(), enc)
    return lambda s: [np.array(x) for x in cache.get(s)]


def _command_line(args: argparse.Namespace) -> str:
    """The command that reproduces this evaluation, every option that changes a number spelled out."""
    parts = ["kinetext", "evaluate", *args.checkpoints, "--data", args.data, "--split", args.split]
    parts += ["--novel-split", args.novel_split, "--protocol", args.protocol, "--seed", str(args.seed)]
    parts += ["--sentences", args.sentences, "--initial-pose", args.initial_pose]
    parts += ["--replications", str(args.replications), "--mm-texts", str(args.mm_texts)]
    parts += ["--mm-samples", str(args.mm_samples)]
    if args.max_items is not None:
        parts += ["--max-items", str(args.max_items)]
    if args.evaluator:
        parts += ["--evaluator", args.evaluator]
    if args.names:
        parts += ["--names", *args.names]
    if args.out:
        parts += ["--out", args.out]
    return " ".join(shlex.quote(p) for p in parts)


def run(args: argparse.Namespace) -> int:
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.train_evaluator:
        return _train(args)
    if not args.checkpoints:
        raise ValueError("give at least one CHECKPOINT (or --train-evaluator)")
    if args.names and len(args.names) != len(args.checkpoints):
        raise ValueError(f"--names has {len(args.names)} names for {len(args.checkpoints)} checkpoints")
    for name, value in (("--replications", args.replications), ("--mm-texts", args.mm_texts)):
        if value < 1:
            raise ValueError(f"{name} must be positive, got {value}")
    if args.max_items is not None and args.max_items < 2:
        raise ValueError(f"--max-items must be at least 2, got {args.max_items}")

    from kinetext.data.store import DatasetStore
    from kinetext.evaluation import pipeline, report
    from kinetext.evaluation.evaluator import TextMotionEvaluator
    from kinetext.text.encoders import checkpoint_encoder_spec
    from kinetext.training.checkpoint import load_checkpoint
    from kinetext.training.trainer import text_features

    store = DatasetStore.open(args.data)
    splits = [args.split]
    if args.novel_split and args.novel_split != "none" and args.novel_split != args.split:
        if store.split(args.novel_split):
            splits.append(args.novel_split)
        else:
            print(f"note: split {args.novel_split!r} is empty in {store.path}; not evaluated", file=sys.stderr)
    if not store.split(args.split):
        raise ValueError(f"{store.path}: split {args.split!r} has no clips")

    checkpoints, words = {}, {}
    for k, path in enumerate(args.checkpoints):
        ckpt = load_checkpoint(path, trust=args.trust_checkpoint)
        name = args.names[k] if args.names else pipeline.method_name(ckpt)
        base, n = name, 2
        while name in checkpoints:
            name, n = f"{base} ({n})", n + 1
        spec = ckpt.text_encoder.get("spec") or ckpt.config.data.text_encoder
        checkpoint_encoder_spec(spec, args.trust_checkpoint, str(path))  # bert:DIR only with --trust-checkpoint
        w, enc = text_features(spec, args.text_cache)
        if enc["identity"] != ckpt.text_encoder.get("identity"):
            raise ValueError(
                f"{path}: trained on word features {ckpt.text_encoder.get('identity')!r}, "
                f"this installation gives {enc['identity']!r}"
            )
        checkpoints[name], words[name] = ckpt, w

    evaluator = evaluator_words = None
    evaluator_path = Path(args.evaluator) if args.evaluator else store.path / DEFAULT_EVALUATOR_NAME
    if args.evaluator or evaluator_path.is_file():
        evaluator = TextMotionEvaluator.load(evaluator_path)
        evaluator_words = _evaluator_words(evaluator, args.text_cache)
    else:
        print(
            f"note: no evaluator ({evaluator_path} absent): modern metrics skipped; "
            "train one with `kinetext evaluate --train-evaluator --data STORE`",
            file=sys.stderr,
        )

    cfg = pipeline.EvaluationConfig(
        protocol=args.protocol,
        sentences=args.sentences,
        initial_pose=args.initial_pose,
        seed=args.seed,
        max_items=args.max_items,
        replications=args.replications,
        mm_texts=args.mm_texts,
        mm_samples=args.mm_samples,
    )
    t0 = time.time()
    results = [
        pipeline.evaluate_split(
            store, s, checkpoints, words, cfg, evaluator, evaluator_words, progress=not args.no_progress
        )
        for s in splits
    ]
    elapsed = time.time() - t0

    out = Path(args.out or "evaluation")
    ev_note = None
    if evaluator is not None:
        meta = evaluator.meta
        ev_note = (
            f"Evaluator: {evaluator_path} ({meta.get('pairs', '?')} training pairs from split "
            f"{meta.get('split', '?')!r}, {meta.get('steps', '?')} steps)."
        )
    command = _command_line(args)
    extra = ["- checkpoints: " + ", ".join(f"{n} = {p}" for n, p in zip(checkpoints, args.checkpoints, strict=True))]
    extra.append(f"- evaluation time: {elapsed:.0f} s")
    header = pipeline.header_lines(command, str(store.path), args.protocol, cfg, extra)
    tables = pipeline.report_tables(results, args.protocol, ev_note)
    written = report.write_report(out, tables, header)
    for r in results:
        png = report.plot_figure5(r.paper, out / f"figure5_{r.split}.png")
        written[png.name] = png
    report.atomic_write_text(
        out / "results.json",
        json.dumps({"header": header, "splits": [r.to_dict() for r in results]}, indent=1, default=str),
    )
    print(report.render_markdown(tables, header))
    print(f"wrote {out}/: " + ", ".join(sorted([*written, "results.json"])))
    return 0
