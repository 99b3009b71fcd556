"""The judge's confusion matrix: each rule (column) run on every action's captured single clips (row) of a split.

    python experiments/judge_confusion.py --data STORE [--split train] [--png docs/img/judge-confusion.png]

Prints a markdown table (share of a row's clips passing a column's rule) and draws it as a heat map. The diagonal is
how often captured motion meets its own rule; off the diagonal, what the rule lets through (kinetext.evaluation.judge
.OVERLAPS says which labels truly overlap).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from kinetext.data.store import DatasetStore
from kinetext.evaluation.judge import RULES, verdict
from kinetext.evaluation.judge_measures import measure


def confusion(store, split: str) -> tuple[list[str], list[int], np.ndarray]:
    """(actions, clips per action, rate[row clips, column rule])."""
    by: dict[str, list] = {}
    for ci in store.split(split):
        rec = store.clips[ci]
        content = str(rec.labels.get("content", ""))
        if rec.kind == "single" and content in RULES:
            by.setdefault(content, []).append(measure(np.asarray(store.clip_positions(ci)), float(store.fps)))
    actions = [a for a in RULES if a in by]
    rate = np.array([[np.mean([verdict(r, m).passed for m in by[a]]) for r in actions] for a in actions])
    return actions, [len(by[a]) for a in actions], rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="train")
    ap.add_argument("--png", type=Path, default=None)
    args = ap.parse_args()
    actions, n, rate = confusion(DatasetStore.open(args.data), args.split)
    print("| clips of \\ rule | n | " + " | ".join(actions) + " |")
    print("| --- | ---: |" + " ---: |" * len(actions))
    for a, k, row in zip(actions, n, rate, strict=True):
        print(f"| {a} | {k} | " + " | ".join(f"{x:.0%}" if x else "" for x in row) + " |")
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(11, 9))
        ax.imshow(rate, cmap="Blues", vmin=0, vmax=1)
        ax.set_xticks(range(len(actions)), actions, rotation=70, ha="right", fontsize=8)
        ax.set_yticks(range(len(actions)), [f"{a} ({k})" for a, k in zip(actions, n, strict=True)], fontsize=8)
        for i in range(len(actions)):
            for j in range(len(actions)):
                if rate[i, j] >= 0.005:
                    color = "white" if rate[i, j] > 0.6 else "black"
                    ax.text(j, i, f"{100 * rate[i, j]:.0f}", ha="center", va="center", fontsize=6, color=color)
        ax.set_xlabel("rule")
        ax.set_ylabel(f"captured clips of ({args.split} split)")
        ax.set_title("Share of captured clips passing each rule (%)")
        fig.tight_layout()
        fig.savefig(args.png, dpi=100)


if __name__ == "__main__":
    main()
