"""The clause splitter (the CLI default) against whole-sentence generation, on the same composed test clips, with
the same metrics (experiments/compare_split_whole.py): the paper's APE/AVE on global positions and,
with an evaluator, the compositional segment scores. Prints Markdown tables (docs/generation.md).

    python experiments/compare_clauses.py --data STORE [--checkpoint PATH] [--evaluator PATH] [--split test]
"""

from __future__ import annotations

import argparse
import time

from compare_split_whole import KINDS, compare_split_whole  # experiments/, this script's folder

from kinetext.data.store import DatasetStore
from kinetext.evaluation.metrics import MEAN_NO_TRAJECTORY_ROW, MEAN_ROW, TRAJECTORY_ROW
from kinetext.generation.generate import Generator


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--checkpoint")
    ap.add_argument("--evaluator")
    ap.add_argument("--split", default="test")
    ap.add_argument("--replications", type=int, default=20)
    args = ap.parse_args()
    gen = Generator.load(args.checkpoint)
    store = DatasetStore.open(args.data)
    evaluator = words = None
    if args.evaluator:
        from kinetext.evaluation.evaluate import evaluator_words
        from kinetext.evaluation.evaluator import TextMotionEvaluator

        evaluator = TextMotionEvaluator.load(args.evaluator)
        words = evaluator_words(evaluator, None)
    rows = (TRAJECTORY_ROW, "Left Arm", "Right Arm", "Left Foot", "Right Foot", MEAN_NO_TRAJECTORY_ROW, MEAN_ROW)
    for kinds in [(k,) for k in KINDS]:
        t0 = time.time()
        c = compare_split_whole(gen, store, args.split, kinds, evaluator=evaluator, evaluator_words=words,
                                replications=args.replications)  # fmt: skip
        print(f"\n{kinds[0]} clips of {args.split}: {c.items} items, {c.split_fraction:.0%} split by the splitter "
              f"({time.time() - t0:.0f} s)")  # fmt: skip
        for name, table in (("global positions", c.ape), ("pose in the character's frame", c.ape_local)):
            print(f"\nAPE (mm), {name}")
            print("| path | " + " | ".join(rows) + " |")
            print("| --- |" + " ---: |" * len(rows))
            for mode in ("split", "whole"):
                print(f"| {mode} | " + " | ".join(f"{table[mode][r]:.0f}" for r in rows) + " |")
        for mode, scores in c.compositional.items():
            print(f"compositional ({mode}): " + ", ".join(f"{k} {v}" for k, v in scores.items()))


if __name__ == "__main__":
    main()
