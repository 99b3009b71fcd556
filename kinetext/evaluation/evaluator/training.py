"""Training the evaluator: (sentence, motion) pairs of a store split, a symmetric InfoNCE loss over cosine
similarities (pairs that share a sentence masked out of each other's negatives), AdamW with a cosine schedule."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from kinetext.evaluation.evaluator.model import MIN_MOTION_FRAMES, EvaluatorConfig, TextMotionEvaluator


@dataclass
class TrainingPair:
    sentence: str
    features: np.ndarray  # raw (T, 64)
    clip: str


def store_pairs(store, split: str, segments: bool = True) -> list[TrainingPair]:
    """(sentence, motion) pairs of a store split: every sentence of every clip, plus (sub-sentence, segment) pairs
    of sequential compositions when `segments`."""
    pairs = []
    for i in store.split(split):
        rec = store.record(i)
        feats = np.asarray(store.clip_features(i), dtype=np.float32)
        for s in rec.sentences:
            pairs.append(TrainingPair(s, feats, rec.id))
        if segments and rec.kind == "sequential":
            for seg in rec.segments:
                a, b = int(seg["start"]), int(seg["end"])
                if b - a >= MIN_MOTION_FRAMES and seg.get("sentence"):
                    pairs.append(TrainingPair(seg["sentence"], feats[a:b], f"{rec.id}[{a}:{b}]"))
    return pairs


def _info_nce(zt: Tensor, zm: Tensor, same: Tensor, temperature: float) -> Tensor:
    logits = zt @ zm.T / temperature
    eye = torch.eye(len(zt), dtype=torch.bool)
    logits = logits.masked_fill(same & ~eye, float("-inf"))  # another pair with the same sentence: no negative
    target = torch.arange(len(zt))
    return 0.5 * (nn.functional.cross_entropy(logits, target) + nn.functional.cross_entropy(logits.T, target))


def train_evaluator(
    pairs: Sequence[TrainingPair],
    word_features: Callable[[list[str]], list[np.ndarray]],
    text_dim: int,
    text_identity: str,
    config: EvaluatorConfig | None = None,
    mean: np.ndarray | None = None,
    std: np.ndarray | None = None,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> TextMotionEvaluator:
    """Train the evaluator on (sentence, motion) pairs. `mean`/`std` default to the pairs' own statistics."""
    cfg = config or EvaluatorConfig()
    if len(pairs) < 2:
        raise ValueError(f"need at least 2 training pairs, got {len(pairs)}")
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    if mean is None or std is None:
        allf = np.concatenate([p.features for p in pairs]).astype(np.float64)
        mean, std = allf.mean(0), np.maximum(allf.std(0), 1e-3)
    sentences = sorted({p.sentence for p in pairs})
    sid = {s: k for k, s in enumerate(sentences)}
    words = dict(zip(sentences, word_features(sentences), strict=True))
    model = TextMotionEvaluator(cfg, text_dim, text_identity, mean, std)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.steps)
    bs = min(cfg.batch_size, len(pairs))
    steps = range(cfg.steps)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc="train evaluator", unit="step")
    model.train()
    t0 = time.time()
    losses: list[float] = []
    for step in steps:
        idx = rng.choice(len(pairs), size=bs, replace=False)
        batch = [pairs[i] for i in idx]
        crops = []
        for p in batch:
            f = p.features
            if len(f) > cfg.max_frames:
                s = int(rng.integers(0, len(f) - cfg.max_frames + 1))
                f = f[s : s + cfg.max_frames]
            crops.append(f)
        ids = torch.tensor([sid[p.sentence] for p in batch])
        zt = model.text(*model._text_tensors([words[p.sentence] for p in batch]))
        zm = model.motion(*model._motion_tensors(crops))
        loss = _info_nce(zt, zm, ids[:, None] == ids[None, :], cfg.temperature)
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        sched.step()
        losses.append(loss.item())
        if log is not None and (step + 1) % max(1, cfg.steps // 10) == 0:
            log(f"step {step + 1}/{cfg.steps}: InfoNCE {np.mean(losses[-50:]):.4f}")
    model.eval()
    model.meta = {
        "pairs": len(pairs),
        "sentences": len(sentences),
        "steps": cfg.steps,
        "final_loss": float(np.mean(losses[-50:])),
        "train_seconds": round(time.time() - t0, 1),
    }
    return model


def train_from_store(
    store,
    config: EvaluatorConfig | None = None,
    cache_root: str | Path | None = None,
    split: str = "train",
    progress: bool = True,
    log: Callable[[str], None] | None = print,
) -> TextMotionEvaluator:
    """Train the evaluator on a DatasetStore's training split, word features from the shared cache."""
    from kinetext.text.cache import FeatureCache, default_cache_dir
    from kinetext.text.encoders import make_encoder

    cfg = config or EvaluatorConfig()
    encoder = make_encoder(cfg.text_encoder)
    cache = FeatureCache(cache_root or default_cache_dir(), encoder)
    pairs = store_pairs(store, split, cfg.segments)
    if not pairs:
        raise ValueError(f"{store.path}: split {split!r} has no clips to train the evaluator on")
    model = train_evaluator(
        pairs,
        lambda s: [np.array(x) for x in cache.get(s)],
        encoder.dim,
        encoder.identity,
        cfg,
        store.stats.mean,
        store.stats.std,
        progress,
        log,
    )
    model.meta.update({"store": str(store.path), "split": split})
    return model
