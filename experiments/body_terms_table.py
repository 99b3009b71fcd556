"""The plausibility rows of docs/model.md "Body terms": checkpoints as they predict positions and as generation
outputs them (rigid body + planted feet), next to ground truth.

A store's test split, one held-out phrasing per item (`evaluation.pipeline.select_items`, as `kinetext evaluate
--fidelity` judges), the user's path: the model's own start pose, as many frames as the ground truth, the ground
truth's start position and heading. Also the paper protocol's APE mean (mm) against the ground truth, and how far
the pooled acceleration distribution is from the ground truth's (1-Wasserstein distance, m/s²). `--json` also
writes the per-clip values (for paired confidence intervals).

    python experiments/body_terms_table.py --data STORE A.safetensors B.safetensors --names base terms [--max-items N]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch
from scipy.stats import wasserstein_distance

from kinetext.data.store import DatasetStore
from kinetext.evaluation import plausibility as pl
from kinetext.evaluation.metrics import ape_table
from kinetext.evaluation.pipeline import generate_items, select_items
from kinetext.generation.generate import Generator
from kinetext.models.bundle import load_bundle
from kinetext.motion.representation import initial_state

KEYS = ("bone_var_max", "bone_var_median", "skate_ratio", "skate_contact_share", "slide_mm_frame_median",
        "penetration_mm", "float_mm", "accel_mean", "accel_p50", "accel_p95", "jerk_mean")  # fmt: skip
PER_CLIP = ("bone_var_max", "bone_var_median", "skate_ratio", "skate_contact_share", "penetration_mm")


def accelerations(motions, fps: float) -> np.ndarray:
    return np.concatenate([pl.derivatives(np.asarray(m, np.float64), fps)[0].ravel() for m in motions])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--names", nargs="+")
    ap.add_argument("--max-items", type=int)
    ap.add_argument("--json")
    args = ap.parse_args()
    names = args.names or [f"ckpt{i}" for i in range(len(args.checkpoints))]
    torch.set_num_threads(1)
    store = DatasetStore.open(args.data)
    fps = store.fps
    items = select_items(store, "test", "held-out", 0, args.max_items)
    gt = [it.positions for it in items]
    rows = {"Ground truth": pl.summarise(gt, fps)}
    per_clip: dict[str, dict[str, list[float]]] = {}
    gt_acc = accelerations(gt, fps)
    rows["Ground truth"] |= {"ape_mean": 0.0, "accel_w1": 0.0}
    for name, path in zip(names, args.checkpoints, strict=True):
        ck = load_bundle(path)
        gen = Generator(ck, fit=None, lexicon=False)  # its word features and body, as generation reads them
        torch.manual_seed(0)
        sentences, lengths, starts = [it.sentence for it in items], [len(p) for p in gt], [initial_state(p) for p in gt]
        raw, _ = generate_items(gen, sentences, lengths, None, starts, 32)  # None: its own start
        fitted = [gen.fit_body(p) for p in raw]  # rigid body, feet planted, as generation fits
        for label, motions in ((f"{name}, unfitted", raw), (f"{name}, fitted", fitted)):
            s = pl.summarise(motions, fps)
            s["ape_mean"] = float(ape_table(gt, motions)["Mean"])
            s["accel_w1"] = float(wasserstein_distance(gt_acc, accelerations(motions, fps)))
            rows[label] = s
            per = [pl.clip_measures(m, fps) for m in motions]
            per_clip[label] = {k: [c[k] for c in per] for k in PER_CLIP}
            print(label, {k: round(s[k], 4) for k in (*KEYS, "ape_mean", "accel_w1")}, flush=True)
    cols = (*KEYS, "accel_w1", "ape_mean")
    print(f"\n{len(items)} test items, fps {fps}\n")
    print("| | " + " | ".join(cols) + " |")
    print("| --- |" + " ---: |" * len(cols))
    for label, s in rows.items():
        print(f"| {label} | " + " | ".join(f"{s[k]:.3g}" for k in cols) + " |")
    if args.json:
        with open(args.json, "w") as fh:
            summary = {k: {c: float(v[c]) for c in cols} for k, v in rows.items()}
            json.dump({"summary": summary, "per_clip": per_clip}, fh)


if __name__ == "__main__":
    main()
