"""How much the arm clause of "A while B" steers the path (docs/generation.md, "What "while" does to the path").

For each (arm clause, leg clause) pair the bundled model generates "LEG while ARM" (split: Z_ub from the arm clause,
Z_lb from the leg clause) and the leg clause alone, with the same length and start pose, and prints the distance
between the two root paths on the floor (mm): mean over frames, at the end, and the end-to-end path lengths.

    python experiments/while_path.py [--checkpoint PATH] [--frames 100]
"""

from __future__ import annotations

import argparse

import numpy as np

from kinetext.generation.generate import Generator

PAIRS = [
    ("a person walks forward", "waving the right hand"),
    ("a person walks forward", "raising both hands"),
    ("a person walks forward", "punching"),
    ("a person runs forward", "waving both hands"),
    ("a person walks backward", "waving the left hand"),
]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint")
    ap.add_argument("--frames", type=int, default=100)
    args = ap.parse_args()
    gen = Generator.load(args.checkpoint)
    print(f"{args.frames} frames at {gen.fps} Hz")
    print("| prompt | segments | path length, leg clause alone (mm) | path length, composed (mm) "
          "| mean distance between paths (mm) | distance at the end (mm) |")  # fmt: skip
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for leg, arm in PAIRS:
        prompt = f"{leg} while {arm}"
        both = gen.generate(prompt, frames=args.frames)
        alone = gen.generate(leg, frames=args.frames, split=False)
        (seg,) = both.segments
        assert seg["lower"] == leg, seg
        a, b = both.positions[:, 0, [0, 2]], alone.positions[:, 0, [0, 2]]
        d = np.linalg.norm(a - b, axis=-1)
        length = [float(np.linalg.norm(np.diff(p, axis=0), axis=-1).sum()) for p in (b, a)]
        cells = [prompt, f"upper: {seg['upper']!r}", *(f"{v:.0f}" for v in (*length, d.mean(), d[-1]))]
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
