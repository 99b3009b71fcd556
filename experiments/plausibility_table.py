"""The plausibility table of docs/evaluation.md: ground truth, the bundled model unfitted, fitted, fitted + feet.

Bundled checkpoint, a store's test split (one seeded sentence per clip, `evaluation.pipeline.select_items`), the
user's path: the model's default start pose, as many frames as the ground truth, the ground truth's start
position and heading. Also the fit's cost in APE (mm, paper protocol) against the ground truth, in deviation from
the model's own positions, the BVH of each output against its positions (kinetext's reader), and time per clip.

    python experiments/plausibility_table.py --data stores/bandai [--max-items N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from kinetext.data.store import DatasetStore
from kinetext.evaluation import plausibility as pl
from kinetext.evaluation.metrics import ape_table
from kinetext.evaluation.pipeline import generate_items, select_items
from kinetext.generation.generate import BUNDLED_CHECKPOINT, Generator
from kinetext.io.bvh import read_bvh
from kinetext.io.bvh_write import positions_to_bvh
from kinetext.models.bundle import load_bundle
from kinetext.motion.fit import FitConfig, fit_motion
from kinetext.motion.representation import initial_state


def bvh_error(p: np.ndarray, fps: float, tmp: str) -> float:
    with open(tmp, "w") as fh:
        fh.write(positions_to_bvh(p, fps))
    return float(np.linalg.norm(read_bvh(tmp, rig="kinetext").positions - p, axis=-1).max())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--checkpoint", default=str(BUNDLED_CHECKPOINT))
    ap.add_argument("--max-items", type=int)
    ap.add_argument("--bvh-items", type=int, default=40)
    args = ap.parse_args()
    torch.set_num_threads(1)
    store = DatasetStore.open(args.data)
    items = select_items(store, "test", "one", 0, args.max_items)
    ck = load_bundle(args.checkpoint)
    gt = [it.positions for it in items]
    torch.manual_seed(0)
    gen = Generator(ck, fit=None, lexicon=False)  # the checkpoint's text encoder and body, as generation's
    raw, _ = generate_items(
        gen, [it.sentence for it in items], [len(p) for p in gt], None, [initial_state(p) for p in gt], 32
    )  # initial poses None: the model's own start
    lengths = gen.bone_lengths()
    fps = store.fps
    rows = {"Ground truth": gt, "bundled model, unfitted": raw}
    times = {}
    for name, cfg in (("fitted (rigid body)", FitConfig(feet=False)), ("fitted + planted feet", FitConfig())):
        t0 = time.perf_counter()
        rows[name] = [fit_motion(p, lengths, fps, cfg) for p in raw]
        times[name] = (time.perf_counter() - t0) / sum(len(p) for p in raw) * 125 * 1000
    single = [i for i, it in enumerate(items) if it.kind == "single"]
    cols = [k for k, _ in pl.COLUMNS]
    print(f"{len(items)} test items ({len(single)} single clips), fps {fps}")
    print("| | " + " | ".join(t for _, t in pl.COLUMNS) + " | APE mean (mm) | moved (mm) | BVH vs npy max (mm) |")
    for name, motions in rows.items():
        s = pl.summarise(motions, fps)
        ape = ape_table(gt, motions)["Mean"] if name != "Ground truth" else 0.0
        moved = float("nan")
        if name != "Ground truth":
            moved = float(np.mean([np.linalg.norm(m - r, axis=-1).mean() for m, r in zip(motions, raw, strict=True)]))
        bvh = max(bvh_error(np.asarray(m, np.float64), fps, "/tmp/_plaus.bvh") for m in motions[: args.bvh_items])
        print(f"| {name} | " + " | ".join(f"{s[k]:.3g}" for k in cols) + f" | {ape:.1f} | {moved:.1f} | {bvh:.2f} |")
    ref = pl.summarise([gt[i] for i in single], fps)
    keys = ("bone_var_max", "skate_ratio", "slide_mm_frame_median")
    print("single clips only, ground truth:", {k: round(ref[k], 3) for k in keys})
    print("fit time per 125 frames (ms):", {k: round(v, 2) for k, v in times.items()})


if __name__ == "__main__":
    main()
