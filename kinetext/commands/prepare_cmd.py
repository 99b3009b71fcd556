"""`kinetext prepare`: motion files -> a dataset store, with a progress bar and a summary."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from kinetext.data.prepare import SOURCES, PrepareConfig, prepare, prepare_many
from kinetext.motion.resample import DEFAULT_FPS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--source",
        required=True,
        help=f"the kind of data in --input: one of {', '.join(SOURCES)}, or several joined by commas "
        "(e.g. bandai,cmu: one store, one --input per source in the same order)",
    )
    parser.add_argument(
        "--input", required=True, type=Path, action="append", help="folder holding the source data (one per source)"
    )
    parser.add_argument("--out", required=True, type=Path, help="the dataset store folder to write")
    parser.add_argument(
        "--overwrite", action="store_true", help="replace an existing dataset store at --out (only a store's files)"
    )
    parser.add_argument("--fps", type=float, default=DEFAULT_FPS, help="store frame rate (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the splits and the corpus (default: 0)")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    parser.add_argument("--mmm-model", type=Path, default=None, help="kitml: MMM reference model (INPUT/mmm.xml)")
    parser.add_argument(
        "--annotations", type=Path, default=None, help="cmu: KIT-ML annotations.json (default: INPUT/annotations.json)"
    )
    parser.add_argument(
        "--extra-phrasings",
        type=int,
        default=0,
        help="bandai, cmu: N more training sentences per template clip from kinetext's extra verb-phrase bank "
        "(default 0: the corpus as before; docs/data-card.md)",
    )
    parser.add_argument("--limit", type=int, default=None, help="only the first N files (for a quick look)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    from kinetext.atomic import describe_existing
    from kinetext.data.store import check_replaceable

    sources = [s.strip() for s in args.source.split(",")]
    if len(sources) != len(args.input):
        raise ValueError(f"--source names {len(sources)} source(s) but {len(args.input)} --input folder(s) are given")
    if args.annotations is not None and "cmu" not in sources:
        raise ValueError(f"--annotations is read by --source cmu only (this run: {args.source}); leave it out")
    if args.extra_phrasings and not {"bandai", "cmu"} & set(sources):
        raise ValueError(f"--extra-phrasings applies to --source bandai and cmu only (this run: {args.source})")
    out = args.out
    if (out.exists() or out.is_symlink()) and not (out.is_dir() and not any(out.iterdir())):
        check_replaceable(out)  # a folder that is not a store, or a store with other files: refused even so
        if not args.overwrite:
            raise FileExistsError(
                f"{out}: holds a dataset store ({describe_existing(out)}); pass --overwrite to replace it, "
                "or choose another --out"
            )
    cfgs = [
        PrepareConfig(
            source=src,
            input=inp,
            out=args.out,
            fps=args.fps,
            seed=args.seed,
            workers=args.workers,
            mmm_model=args.mmm_model,
            progress=not args.no_progress,
            limit=args.limit,
            annotations=args.annotations if src == "cmu" else None,
            extra_phrasings=args.extra_phrasings,
        )
        for src, inp in zip(sources, args.input, strict=True)
    ]
    summary = prepare(cfgs[0]) if len(cfgs) == 1 else prepare_many(cfgs)
    if args.json:
        print(json.dumps({**summary.to_dict(), "skipped": summary.skipped}, indent=1))
    else:
        print(summary.format())
    return 0
