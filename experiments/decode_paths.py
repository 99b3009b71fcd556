"""Where an action gets lost: decode the test clips of one action along four paths and judge each like fidelity does.

python experiments/decode_paths.py CHECKPOINT --data STORE --action jump [--split test] [--source cmu]

Paths (positions unfitted, so the model is judged, not the body fit):
- `own code`: the clip's own pose code (the pose autoencoder), from its true first pose and length: can the
  decoder produce the action at all?
- `sentence, true start`: the sentence's code from the true first pose and length (the paper's path);
- `sentence, own start`: the sentence's code from the model's own start pose (predicted or default), true length;
- `user`: what `kinetext generate` does (own start, predicted length, clause splitter).
Prints per path the pass rate under the corpus's rule and the median of the action's key quantity.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from kinetext.data.store import DatasetStore
from kinetext.evaluation.fidelity import KEY_QUANTITY, generate_path, items_from_store, judge_motion
from kinetext.generation.generate import Generator
from kinetext.motion.representation import from_features


def _own_code(gen: Generator, item) -> np.ndarray:
    model = gen.ckpt.model
    feats = torch.from_numpy((item.features - gen.mean) / gen.std)[None]
    with torch.no_grad():
        codes = model.encode_pose(feats, torch.ones(1, len(feats[0]), dtype=torch.bool))
        out = model.decode(codes, feats[:, 0], len(feats[0]))[0].numpy()
    return from_features(out * gen.std + gen.mean)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--data", required=True)
    ap.add_argument("--action", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--source", default=None)
    ap.add_argument("--phrasing", default="training", choices=("training", "held-out"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    store = DatasetStore.open(args.data)
    items = [
        it
        for it in items_from_store(store, args.split, phrasing=args.phrasing, source=args.source)
        if it.kind == "single" and it.units[0].content == args.action
    ]
    if not items:
        raise SystemExit(f"{args.data}: no single {args.action!r} clips in split {args.split!r}")
    gen = Generator.load(args.checkpoint, fit=None)
    fps = float(store.fps)
    motions = {
        "ground truth": [it.positions for it in items],
        "own code": [_own_code(gen, it) for it in items],
        "sentence, true start": [p for p, _ in generate_path(gen, items, "paper")],
        "sentence, own start": [
            gen.generate_batch([it.sentence], frames=len(it.positions), split=False)[0].positions for it in items
        ],
        "user": [p for p, _ in generate_path(gen, items, "user")],
    }
    quantity, unit = KEY_QUANTITY.get(args.action, ("pose_motion_mm", "mm"))
    print(f"{len(items)} single '{args.action}' clips of split {args.split} ({args.phrasing} phrasings); {quantity}")
    print("| path | pass | median |")
    print("| --- | ---: | ---: |")
    for name, ps in motions.items():
        js = [judge_motion(it, p, [(0, len(p))], fps)[0] for it, p in zip(items, ps, strict=True)]
        vals = [j.value for j in js if np.isfinite(j.value)]
        print(f"| {name} | {np.mean([j.passed for j in js]):.0%} | {np.median(vals):.0f} {unit} |")


if __name__ == "__main__":
    main()
