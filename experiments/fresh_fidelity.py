"""Action fidelity on phrasings written apart from the project: every sentence of a phrasings file is generated
once on the user path and judged by its action's rule (with a judged single clip of that action as its ground truth).

    python experiments/fresh_fidelity.py NAME=CKPT ... --data STORE --phrasings FILE.json [--source cmu]
        [--split test] [--out DIR] [--literal]

FILE.json maps an action label to a list of sentences ({"walk": ["a man strolls ahead", ...], ...}). The user path's
motion depends on the sentence alone (start pose and length come from it), so each sentence is one unit; an action
without a judged single clip in the split is left out. The held-out phrasings of the store are written
by the corpus's templates, and generation's rules for unseen words (kinetext.text.lexicon) were written looking at
some of them; a file written without either is the fairer test of what a user's own words get.
"""

from __future__ import annotations

import argparse
import json
import zlib
from dataclasses import asdict, replace
from pathlib import Path

import torch

from kinetext.data.store import DatasetStore
from kinetext.evaluation import fidelity as F
from kinetext.generation.generate import DEFAULT_FIT, Generator


def fresh_items(store, phrasings: dict[str, list[str]], split: str, source: str | None) -> list[F.FidelityItem]:
    """One item per phrasing: the k-th sentence of an action goes with the k-th (modulo their number) judged single
    clip of that action (its ground truth for the report; the user path's motion depends on the sentence only)."""
    by_action: dict[str, list[F.FidelityItem]] = {}
    for it in F.items_from_store(store, split, source=source):
        if it.kind == "single" and len(it.units) == 1:
            by_action.setdefault(it.units[0].content, []).append(it)
    out = []
    for action, pool in sorted(phrasings.items()):
        clips = sorted(by_action.get(action, []), key=lambda it: zlib.crc32(it.clip_id.encode()))
        out += [replace(clips[k % len(clips)], sentence=s) for k, s in enumerate(pool)] if clips else []
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoints", nargs="+", help="NAME=PATH")
    ap.add_argument("--data", required=True)
    ap.add_argument("--phrasings", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--source", default=None)
    ap.add_argument("--out", default=None, help="write fidelity.md and fidelity.json here")
    ap.add_argument("--literal", action="store_true", help="read unseen words as written (no lexicon)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    store = DatasetStore.open(args.data)
    phrasings = json.loads(Path(args.phrasings).read_text())
    items = fresh_items(store, phrasings, args.split, args.source)
    if not items:
        raise SystemExit(f"{args.phrasings}: no judged single clip of split {args.split!r} has a phrasing")
    fps = float(store.fps)
    gt = [j for it in items for j in F.judge_motion(it, it.positions, it.bounds, fps)]
    takes = F.train_takes(store, args.source)
    results = []
    for spec in args.checkpoints:
        name, _, path = spec.partition("=")
        gen = Generator.load(path, fit=DEFAULT_FIT, lexicon=not args.literal)
        motions = F.generate_path(gen, items, "user")
        judged = [j for it, (pos, b) in zip(items, motions, strict=True) for j in F.judge_motion(it, pos, b, fps)]
        results.append(F.summarise(name, "user", gt, judged, takes))
    meta = {"split": args.split, "phrasing": f"fresh ({args.phrasings})", "items": len(items), "units": len(gt),
            "fps": fps, "train_takes": takes, "source": args.source or "all"}  # fmt: skip
    text = F.markdown(results, meta)
    print(text)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "fidelity.md").write_text(text)
        doc = {"meta": meta, "results": [asdict(r) for r in results], "sentences": [it.sentence for it in items]}
        (out / "fidelity.json").write_text(json.dumps(doc, indent=1, default=float))


if __name__ == "__main__":
    main()
