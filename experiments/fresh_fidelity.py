"""Action fidelity on phrasings written apart from the project: every sentence of a phrasings file is generated
once on the user path and judged by its action's rule (kinetext.evaluation.judge).

    python experiments/fresh_fidelity.py NAME=CKPT ... --data STORE --phrasings FILE.json [--source cmu]
        [--split test] [--out DIR] [--literal]

FILE.json maps an action label to a list of sentences ({"walk": ["a man strolls ahead", ...], ...}). The user path's
motion depends on the sentence alone (start pose and length come from it), so each sentence is one unit, keyed by its
action and its index in the file (`fresh:ACTION:K`: paired comparisons resample sentences, never merge them). There
is no per-sentence ground truth; the "GT pass" column is the share of the split's captured single clips of that
action that pass the same rule (how often real motion meets it; n/a where the split has none, e.g. squat). Actions
the judge does not judge (punch, ...) are left out. The held-out phrasings of the store are written by the
corpus's templates, and generation's rules for unseen words (kinetext.text.lexicon) were written looking at some
of them; a file written without either is the fairer test of what a user's own words get.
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
    """One item per phrasing of a judged action, keyed `fresh:ACTION:K`; its positions are a captured clip of that
    action, or of another where the split has none (the generation's judge needs none: the item carries the sentence
    and the unit)."""
    by_action: dict[str, list[F.FidelityItem]] = {}
    for it in F.items_from_store(store, split, source=source):
        if it.kind == "single" and len(it.units) == 1:
            by_action.setdefault(it.units[0].content, []).append(it)
    out = []
    anyclip = [it for items in by_action.values() for it in items][:1]
    for action, pool in sorted(phrasings.items()):
        if not F.is_judged(action):
            continue
        # an action with no captured clip in the split (squat) is judged all the same, on a stand-in item
        clips = sorted(by_action.get(action, []), key=lambda it: zlib.crc32(it.clip_id.encode())) or anyclip
        for k, sentence in enumerate(pool):
            if not clips:
                break
            key = f"fresh:{action}:{k}"
            unit = F.Unit(key, "single", action, 0, "")
            out.append(replace(clips[k % len(clips)], clip_id=key, sentence=sentence, units=[unit]))
    return out


def captured_rates(store, split: str, source: str | None) -> dict[str, tuple[int, float]]:
    """Per action: (captured single clips of the split, share passing the action's rule)."""
    fps = float(store.fps)
    out: dict[str, list[bool]] = {}
    for it in F.items_from_store(store, split, source=source):
        if it.kind == "single" and len(it.units) == 1:
            out.setdefault(it.units[0].content, []).append(F.judge(it.units[0], it.positions, fps).passed)
    return {a: (len(v), float(sum(v) / len(v))) for a, v in out.items()}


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
    captured = captured_rates(store, args.split, args.source)
    takes = F.train_takes(store, args.source)
    results = []
    for spec in args.checkpoints:
        name, _, path = spec.partition("=")
        gen = Generator.load(path, fit=DEFAULT_FIT, lexicon=not args.literal)
        motions = F.generate_path(gen, items, "user")
        judged = [j for it, (pos, b) in zip(items, motions, strict=True) for j in F.judge_motion(it, pos, b, fps)]
        results.append(F.summarise(name, "user", None, judged, takes, captured))
    meta = {"split": args.split, "phrasing": f"fresh ({args.phrasings})", "items": len(items), "units": len(items),
            "fps": fps, "train_takes": takes, "source": args.source or "all",
            "captured": {a: {"clips": n, "pass": r} for a, (n, r) in captured.items()}}  # fmt: skip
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
