"""A tiny token-family model for the tests of what uses one (the demo's takes, experiments/masked_takes.py): a
synthetic store, the tiny tokenizer and the tiny token generator trained on it for a few steps, a sentence encoder
that needs no model, and the MaskedGenerator over them (lengths and body from the bundled paper model)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from synthetic_motion import walking_turning, yaw

ACTIONS = {"walk": ["a person walks", "someone strolls"], "jump": ["a person jumps", "someone hops up and down"]}


class HashEncoder:
    """A stand-in sentence encoder: a unit vector per sentence from its SHA-256 (no model to load)."""

    identity = "test-hash:8"
    dim = 8

    def encode(self, sentences: list[str]) -> np.ndarray:
        out = []
        for s in sentences:
            rng = np.random.default_rng(int.from_bytes(hashlib.sha256(s.encode()).digest()[:8], "little"))
            v = rng.standard_normal(self.dim)
            out.append(v / np.linalg.norm(v))
        return np.asarray(out, np.float32)


def synthetic_store(path: Path):
    """24 clips, 16/4/4 train/val/test: walking turns ("walk"), or the same bobbing up 150 mm every 8 frames
    ("jump"); each clip's action is its `labels["content"]`, as the corpus labels its clips."""
    from kinetext.data.store import ClipRecord, DatasetStore

    rng = np.random.default_rng(0)
    records, positions = [], []
    for i in range(24):
        split = "train" if i < 16 else "val" if i < 20 else "test"
        frames = int(rng.integers(24, 90))
        p = yaw(walking_turning(frames).astype(np.float64), float(rng.uniform(-np.pi, np.pi)))
        action = "jump" if i % 2 == 0 else "walk"
        if action == "jump":
            p[:, :, 1] += 150.0 * (np.arange(frames) % 8 < 3)[:, None]
        records.append(ClipRecord(f"c{i:02d}", f"c{i}.bvh", ACTIONS[action], split, labels={"content": action}))
        positions.append(p.astype(np.float32))
    return DatasetStore.write(path, records, positions, 12.5, "synthetic")


def tiny_masked(root: Path) -> tuple[Path, Path, object]:
    """(generator file, tokenizer file, store) trained in `root` (tokenizer 30 steps, generator 60)."""
    import torch

    from kinetext.models.masked import masked_preset
    from kinetext.models.rvq import tokenizer_preset
    from kinetext.training.masked import BEST, train_masked
    from kinetext.training.tokenizer import BEST as TOKENIZER_BEST
    from kinetext.training.tokenizer import train_tokenizer

    torch.set_num_threads(1)
    store = synthetic_store(root / "store")
    cfg = tokenizer_preset("tiny")
    cfg.train.steps = 30
    train_tokenizer(cfg.validate(), store, root / "tok", threads=1)
    train_masked(masked_preset("tiny").validate(), store, root / "tok" / TOKENIZER_BEST, root / "gen",
                 encoder=HashEncoder(), threads=1)  # fmt: skip
    return root / "gen" / BEST, root / "tok" / TOKENIZER_BEST, store


def tiny_masked_generator(root: Path, **kw):
    """The MaskedGenerator of `tiny_masked(root)` (unfitted positions), with `HashEncoder`."""
    from kinetext.generation.generate import Generator
    from kinetext.generation.masked import MaskedGenerator

    gen, tok, _ = tiny_masked(root)
    return MaskedGenerator.load(gen, tokenizer=tok, lengths=Generator.load(), fit=None, encoder=HashEncoder(), **kw)
