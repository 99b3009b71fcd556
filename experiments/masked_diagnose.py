"""Where the masked family loses its passes (issue 31): the judge's pass rate per action on the single clips of a
split (validation by default), for the captured motion, the tokenizer's reconstruction of it (the ceiling of any
generator of its codes), and two generators given the clip's own sentence, at the clip's length and at the length
model's length. The gap between the corpus's own wording (here) and fresh wording (masked_fidelity.py on fresh-a)
is the text's generalisation; the gap between the captured and the tokenizer's rate is the tokenizer's.

    python experiments/masked_diagnose.py --masked FILE --data STORE [--tokenizer FILE] [--split val]
        [--phrasing training] [--seed 0] [--limit N] [--rows ROW,...] [--out FILE.json]
        [--guidance G] [--temperature T] [--iterations N] [--read written|user]
    python experiments/masked_diagnose.py --data STORE --tokenizer FILE --rows captured,tokenizer

`--tokenizer`: the generator's tokenizer (default: the one beside it or where it was trained), and the one the
`tokenizer` row decodes with; without a masked row no generator is needed (a new tokenizer's ceiling).

Rows: `captured`; `tokenizer` (all layers, decoded from the clip's own start, unfitted, as the store's positions
are); `masked@gt` / `paper@gt` (the clip's frame count, the origin's start, fitted to the bundled body as
`generate` fits); `masked@plan` / `paper@plan` (the bundled length model's frame count: the user path). Also the
lengths: the length model's frames over the clip's, per action.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from kinetext.data.store import DatasetStore
from kinetext.evaluation import fidelity as F
from kinetext.generation.generate import Generator
from kinetext.generation.masked import MaskedGenerator
from kinetext.models.masked import load_masked, sentence_encoder
from kinetext.models.rvq import load_tokenizer
from kinetext.motion.representation import from_features, initial_state


def by_length(gen, sentences: list[str], frames: list[int], seed: int, user: bool = False) -> list[np.ndarray]:
    """Positions of one take per sentence at its own frame count (batched by count); `user`: read as the user's road
    reads a clause (the lexicon, then sentence snapping when the bank is built), else as written."""
    out: list[np.ndarray | None] = [None] * len(sentences)
    groups: dict[int, list[int]] = defaultdict(list)
    for i, n in enumerate(frames):
        groups[n].append(i)
    for n, idx in groups.items():
        gens = gen.generate_batch([sentences[i] for i in idx], frames=n, seed=seed, split=False, lexicon=user)
        for i, g in zip(idx, gens, strict=True):
            out[i] = g.positions
    return out  # type: ignore[return-value]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--masked", default=None)
    ap.add_argument("--tokenizer", default=None)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="val")
    ap.add_argument("--phrasing", default="training", choices=F.PHRASINGS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--rows", default="captured,tokenizer,masked@gt,masked@plan,paper@gt,paper@plan")
    ap.add_argument("--guidance", type=float, default=None, help="decoding override (default: the file's)")
    ap.add_argument("--temperature", type=float, default=None)
    ap.add_argument("--iterations", type=int, default=None)
    ap.add_argument(
        "--read",
        choices=("written", "user"),
        default="written",
        help="generators read each sentence as written, or as the user's road does (lexicon, snapping)",
    )
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    store = DatasetStore.open(args.data)
    fps = float(store.fps)
    items = [it for it in F.items_from_store(store, args.split, phrasing=args.phrasing)
             if it.kind == "single" and len(it.units) == 1][: args.limit]  # fmt: skip
    if not items:
        raise SystemExit(f"{args.data}: split {args.split!r} has no judged single clip")
    rows = args.rows.split(",")
    paper = Generator.load()
    masked = None
    if any(r.startswith("masked") for r in rows):
        if args.masked is None:
            raise SystemExit("a masked row needs --masked FILE")
        encoder = sentence_encoder(load_masked(args.masked).config.model.text)
        decoding = {k: v for k in ("guidance", "temperature", "iterations") if (v := getattr(args, k)) is not None}
        masked = MaskedGenerator.load(args.masked, tokenizer=args.tokenizer, lengths=paper, encoder=encoder,
                                      decoding=decoding or None)  # fmt: skip
    if args.tokenizer is None and masked is None:
        raise SystemExit("give --tokenizer FILE (or --masked FILE)")
    tok = masked.tokenizer if args.tokenizer is None else load_tokenizer(args.tokenizer)
    max_frames = masked.max_frames if masked is not None else 64 * int(tok.config.model.factor)
    sentences = [it.sentence for it in items]
    gt_frames = [min(len(it.features), max_frames) for it in items]
    plan = [min(paper.planned_frames(s), max_frames) for s in sentences]
    motions: dict[str, list[np.ndarray]] = {}
    for row in rows:
        if row == "captured":
            motions[row] = [it.positions for it in items]
        elif row == "tokenizer":
            motions[row] = [from_features(tok.detokenize(tok.tokenize(it.features), len(it.features)),
                                          *initial_state(it.positions)) for it in items]  # fmt: skip
        else:
            name, _, length = row.partition("@")
            gen = {"masked": masked, "paper": paper}[name]
            motions[row] = by_length(gen, sentences, gt_frames if length == "gt" else plan, args.seed,
                                     args.read == "user")  # fmt: skip
        print(f"{row}: done", flush=True)
    passed = {r: [F.judge(it.units[0], m, fps).passed for it, m in zip(items, ms, strict=True)]
              for r, ms in motions.items()}  # fmt: skip
    actions = sorted({it.units[0].content for it in items})
    print(f"\n{args.split} split, {args.phrasing} phrasing, read {args.read}, seed {args.seed}: {len(items)} single "
          "clips\n")  # fmt: skip
    print("| action | clips | " + " | ".join(rows) + " | plan / clip frames (median) |")
    print("| --- | ---: |" + " ---: |" * (len(rows) + 1))
    for a in [*actions, None]:
        idx = [k for k, it in enumerate(items) if a is None or it.units[0].content == a]
        ratio = np.median([plan[k] / max(1, len(items[k].features)) for k in idx])
        cells = " | ".join(f"{np.mean([passed[r][k] for k in idx]):.0%}" for r in rows)
        print(f"| {'**all**' if a is None else a} | {len(idx)} | {cells} | {ratio:.2f} |")
    if args.out:
        doc = {"args": vars(args), "clips": [it.clip_id for it in items],
               "actions": [it.units[0].content for it in items], "sentences": sentences,
               "clip_frames": [len(it.features) for it in items], "plan_frames": plan, "passed": passed}  # fmt: skip
        Path(args.out).write_text(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
