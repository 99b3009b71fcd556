"""What a checkpoint does for a list of sentences, measured the way the corpus measured its clips.

    python experiments/probe_sentences.py [--checkpoint CK] [SENTENCE ...]

For each sentence: generated length, net travel and its direction, heading change, wrist heights above the
shoulders and head drop (`kinetext.data.corpus.measure`) of its one generation (the model is deterministic: a seed
changes nothing, so there is nothing to take a median over). The model card's table comes from this.
"""

from __future__ import annotations

import argparse

import numpy as np

from kinetext.data.corpus.measure import measure
from kinetext.generation.generate import Generator

SENTENCES = [
    "a person walks forward",
    "a person runs forward",
    "a person walks backwards",
    "a person walks diagonally to the left",
    "a person walks and turns to the right",
    "a person waves with the right hand",
    "a person waves with the left hand",
    "a person waves with both hands",
    "a person raises both hands",
    "a person raises the left hand",
    "a person bows",
    "a person punches",
    "an elderly man slowly walks forward",
    "a person walks forward, then waves with the right hand",
    "a person waves with the right hand while walking forward",
]

COLUMNS = ("s", "net mm", "travel deg", "turn deg", "L wrist mm", "R wrist mm", "head drop mm")


def probe(gen: Generator, sentence: str) -> list[float]:
    m = measure(gen.generate(sentence).positions, gen.fps)
    travel = m.travel_heading_deg if m.net_mm >= 500 else float("nan")  # on the spot: no direction
    return [float(v) for v in (m.seconds, m.net_mm, travel, m.heading_change_deg, m.left_hand_raise_mm,
                               m.right_hand_raise_mm, m.head_lowering_mm)]  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sentences", nargs="*", help="default: a fixed list covering the corpus's actions")
    p.add_argument("--checkpoint", help="default: the bundled model")
    args = p.parse_args()
    gen = Generator.load(args.checkpoint)
    print("| sentence | " + " | ".join(COLUMNS) + " |")
    print("|---|" + "---:|" * len(COLUMNS))
    for s in args.sentences or SENTENCES:
        vals = probe(gen, s)
        cells = ["on the spot" if np.isnan(v) else f"{v:.1f}" if i == 0 else f"{v:.0f}" for i, v in enumerate(vals)]
        print(f"| {s} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
