"""Refit a checkpoint's length model as the trainer now fits it (each clip counted as at most the training crop,
`trainer.length_cap`), the weights untouched; written to a copy. docs/model.md "Bandai + CMU".

python experiments/refit_length.py CHECKPOINT --data STORE --out NEW.safetensors
STORE: the store the checkpoint was trained on (its training split gives the (sentence, frames) pairs).
"""

from __future__ import annotations

import argparse
import shutil

from kinetext.data.batches import PairDataset
from kinetext.data.store import DatasetStore
from kinetext.models.bundle import load_bundle, update_header
from kinetext.text.cache import text_features
from kinetext.training.trainer import fit_length, length_cap


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    cfg = load_bundle(a.checkpoint).config
    store = DatasetStore.open(a.data)
    words, _ = text_features(cfg.data.text_encoder, None)
    train = PairDataset(store, "train", words, cfg.data, cfg.seed)
    model = fit_length(train, getattr(store, "fps", None), cfg.seed, length_cap(cfg))
    shutil.copyfile(a.checkpoint, a.out)
    update_header(a.out, {"length_model": model})
    print(f"{a.out}: length model {model['min_frames']}-{model['max_frames']} frames, {model['meta']}")


if __name__ == "__main__":
    main()
