"""Look at generations the way a user does: one row of stick figures per sentence (side view, every k-th frame,
spread along the row by the root's travel), plus the top view of the root path.

python experiments/frame_strip.py OUT.png "a person walks backwards" "a person bows" [--checkpoint CKPT]
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from kinetext.generation.generate import Generator  # noqa: E402
from kinetext.skeleton import PARENTS  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("sentences", nargs="+")
    ap.add_argument("--checkpoint")
    ap.add_argument("--frames", type=int, default=8, help="figures per row")
    a = ap.parse_args()
    gen = Generator.load(a.checkpoint, threads=1)
    gens = gen.generate_batch(a.sentences)
    fig, axes = plt.subplots(len(gens), 2, figsize=(16, 2.6 * len(gens)), gridspec_kw={"width_ratios": [5, 1]})
    axes = np.atleast_2d(axes)
    for row, g in zip(axes, gens, strict=True):
        p = g.positions / 1000.0
        ax = row[0]
        idx = np.linspace(0, len(p) - 1, a.frames).round().astype(int)
        for k, t in enumerate(idx):
            q = p[t] - p[t, 0] * np.array([1, 0, 1])  # each figure at its own slot, root on the slot's centre
            y = q[:, 1]  # the side view: the root-relative forward axis across, y up
            z = q[:, 2] + 1.0 * k
            for j, par in enumerate(PARENTS):
                if par >= 0:
                    c = "tab:red" if j in (5, 6, 7, 11, 12, 13, 14, 15) else "tab:blue" if j > 4 else "k"
                    ax.plot([z[j], z[par]], [y[j], y[par]], color=c, lw=1.5)
            ax.text(1.0 * k, -0.15, f"{t / g.fps:.1f}s", ha="center", fontsize=7)
        ax.set_aspect("equal")
        ax.set_ylim(-0.25, 2.0)
        ax.set_title(f"{g.sentence}  ({g.frames / g.fps:.1f} s; side view, red = left limbs)", fontsize=9)
        ax.axis("off")
        top = row[1]
        top.plot(p[:, 0, 0], p[:, 0, 2], "k-")
        top.plot(p[0, 0, 0], p[0, 0, 2], "go")
        top.set_aspect("equal")
        top.set_title("root, top view (start: green, facing +z)", fontsize=7)
    fig.tight_layout()
    fig.savefig(a.out, dpi=80)


if __name__ == "__main__":
    main()
