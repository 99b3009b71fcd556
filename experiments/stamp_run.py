"""Write a finished run's summary and its body into a checkpoint that was trained before the checkpoint header had
the fields "training" and "body" (the trainer writes both itself now); the weights are untouched.

python experiments/stamp_run.py RUN_DIR CHECKPOINT --data STORE
The summary is read from RUN_DIR/metrics.csv (the best epoch by validation L_R, its validation losses, the steps,
the training seconds summed over epochs, the wall time from
config.json's to metrics.csv's modification time), the body from the store's training split (`training_body`).
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

from kinetext.data.store import DatasetStore, store_identity
from kinetext.models.checkpoint import update_header
from kinetext.training.body import training_body


def summary_from_metrics(path: Path) -> dict:
    rows = list(csv.DictReader(path.open()))
    val = [r for r in rows if r["phase"] == "val"]
    if not val:
        raise ValueError(f"{path}: no validation rows")
    best = min(val, key=lambda r: float(r["rec"]))
    losses = {k: float(v) for k, v in best.items() if k not in ("epoch", "step", "phase", "stage", "lr", "seconds")
              and v not in ("", None) and math.isfinite(float(v))}  # fmt: skip
    train = [r for r in rows if r["phase"] == "train"]
    return {
        "epochs": int(val[-1]["epoch"]) + 1,
        "steps": int(val[-1]["step"]),
        "best_epoch": int(best["epoch"]),
        "best_val": losses,
        "stopped_early": False,
        "train_seconds": round(sum(float(r["seconds"] or 0) for r in train), 1),  # epochs' training, no validation
        # start (config.json written) to the last row of metrics.csv
        "wall_seconds": round(path.stat().st_mtime - (path.parent / "config.json").stat().st_mtime, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("--data", required=True)
    a = ap.parse_args()
    store = DatasetStore.open(a.data)
    summary = summary_from_metrics(a.run / "metrics.csv")
    summary["store"] = store_identity(store)
    summary["stamped"] = "after training, by experiments/stamp_run.py from metrics.csv"
    body = training_body(store)
    update_header(a.checkpoint, {"training": summary, **({"body": body} if body else {})})
    print(f"{a.checkpoint}: training = {summary}; body = {body and body['source']}")


if __name__ == "__main__":
    main()
