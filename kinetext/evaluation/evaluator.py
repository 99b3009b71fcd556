"""A text–motion evaluator in the manner of Guo et al. (2022), and the metrics later papers report with it.

Two encoders map a sentence (cached word features, GloVe by default: independent of the models' BERT features)
and a motion (the 64-channel representation of its global positions, z-normalised with the evaluator's own
training statistics) into one embedding space. They are trained contrastively (symmetric InfoNCE over cosine
similarities, pairs that share a sentence masked out of each other's negatives) on the store's training split
only, and saved as their own safetensors checkpoint. Embeddings are L2-normalised; distances are Euclidean.

From the embeddings: FID, R-precision top-1/2/3 (batches of 32), MM-Dist, Diversity and MultiModality, each a
mean with a 95 % confidence interval (1.96 std / sqrt(R)) over R repeated draws; and compositional scores, each
segment of a sequential composition against its own sub-sentence. The literature's evaluator weights are not
available offline, so these numbers compare models evaluated with the same evaluator checkpoint here, never
with published tables. Written by hand where no library computes these (FID uses scipy.linalg.sqrtm).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn.utils.rnn import pack_padded_sequence

from kinetext.evaluation.report import Estimate
from kinetext.motion.representation import FEATURE_DIM, to_features

EVALUATOR_KIND = "kinetext-text-motion-evaluator"
EVALUATOR_FORMAT = 1
R_PRECISION_BATCH = 32
MIN_MOTION_FRAMES = 2
NOT_COMPARABLE = (
    "These modern metrics come from kinetext's own text–motion evaluator (trained on this store's training split); "
    "they are comparable across models evaluated here with the same evaluator checkpoint, not with published tables."
)
MODERN_COLUMNS = ("R-precision top-1", "R-precision top-2", "R-precision top-3", "FID", "MM-Dist", "Diversity")
COMPOSITIONAL_COLUMNS = ("Segment R@1", "Segment R@3", "Segment MM-Dist", "Segment own-clause acc.")


@dataclass
class EvaluatorConfig:
    """Architecture and training of the evaluator."""

    text_encoder: str = "glove"  # a kinetext.text.make_encoder spec
    hidden: int = 128
    embed_dim: int = 128
    max_frames: int = 160  # training crops longer motions to a random window of this many frames
    batch_size: int = 64
    steps: int = 1500
    lr: float = 1e-3
    weight_decay: float = 1e-4
    temperature: float = 0.1
    segments: bool = True  # also train on (sub-sentence, segment) pairs of sequential compositions
    seed: int = 0

    @staticmethod
    def from_dict(d: dict) -> EvaluatorConfig:
        names = {f.name for f in fields(EvaluatorConfig)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"evaluator config: unknown fields {sorted(unknown)}")
        return EvaluatorConfig(**d)


def _pad(seqs: Sequence[np.ndarray], dim: int) -> tuple[Tensor, Tensor]:
    lengths = torch.tensor([max(len(s), 1) for s in seqs], dtype=torch.long)
    out = torch.zeros(len(seqs), int(lengths.max()), dim)
    for i, s in enumerate(seqs):
        if len(s):
            out[i, : len(s)] = torch.from_numpy(np.asarray(s, dtype=np.float32))
    return out, lengths


class _SequenceEncoder(nn.Module):
    """Optional temporal convolutions (each halving the frame rate), a bidirectional GRU, its two final states ->
    a linear embedding, L2-normalised."""

    def __init__(self, in_dim: int, hidden: int, embed_dim: int, conv: bool) -> None:
        super().__init__()
        self.inp = nn.Linear(in_dim, hidden)
        self.convs = nn.ModuleList([nn.Conv1d(hidden, hidden, 3, stride=2, padding=1) for _ in range(2 if conv else 0)])
        self.gru = nn.GRU(hidden, hidden, batch_first=True, bidirectional=True)
        self.out = nn.Sequential(nn.Linear(2 * hidden, hidden), nn.LeakyReLU(0.2), nn.Linear(hidden, embed_dim))

    def forward(self, x: Tensor, lengths: Tensor) -> Tensor:
        h = nn.functional.leaky_relu(self.inp(x), 0.2)
        for conv in self.convs:
            mask = (torch.arange(h.shape[1])[None, :] < lengths[:, None]).unsqueeze(-1).to(h.dtype)
            h = nn.functional.leaky_relu(conv((h * mask).transpose(1, 2)), 0.2).transpose(1, 2)
            lengths = (lengths + 1) // 2  # kernel 3, stride 2, padding 1: ceil(L / 2)
        packed = pack_padded_sequence(h, lengths.cpu(), batch_first=True, enforce_sorted=False)
        _, last = self.gru(packed)  # (2, B, hidden)
        z = self.out(torch.cat([last[0], last[1]], dim=-1))
        return nn.functional.normalize(z, dim=-1)


class TextMotionEvaluator(nn.Module):
    """Sentence and motion encoders into one L2-normalised embedding space, with their normalisation."""

    def __init__(self, config: EvaluatorConfig, text_dim: int, text_identity: str, mean=None, std=None) -> None:
        super().__init__()
        self.config = config
        self.text_dim = int(text_dim)
        self.text_identity = text_identity
        self.text = _SequenceEncoder(self.text_dim, config.hidden, config.embed_dim, conv=False)
        self.motion = _SequenceEncoder(FEATURE_DIM, config.hidden, config.embed_dim, conv=True)
        m = torch.zeros(FEATURE_DIM) if mean is None else torch.as_tensor(np.asarray(mean, np.float32))
        s = torch.ones(FEATURE_DIM) if std is None else torch.as_tensor(np.asarray(std, np.float32))
        self.register_buffer("feature_mean", m.clone())
        self.register_buffer("feature_std", s.clone())
        self.meta: dict = {}

    # ---- encoding ----------------------------------------------------------------------------------------
    def _text_tensors(self, words: Sequence[np.ndarray]) -> tuple[Tensor, Tensor]:
        for i, w in enumerate(words):
            if np.ndim(w) != 2 or np.shape(w)[1] != self.text_dim:
                raise ValueError(f"sentence {i}: word features must be (words, {self.text_dim}), got {np.shape(w)}")
        return _pad(words, self.text_dim)

    def _motion_tensors(self, features: Sequence[np.ndarray]) -> tuple[Tensor, Tensor]:
        normed = []
        for i, f in enumerate(features):
            f = np.asarray(f, dtype=np.float32)
            if f.ndim != 2 or f.shape[1] != FEATURE_DIM:
                raise ValueError(f"motion {i}: features must be (frames, {FEATURE_DIM}), got {f.shape}")
            normed.append((f - self.feature_mean.numpy()) / self.feature_std.numpy())
        return _pad(normed, FEATURE_DIM)

    @torch.no_grad()
    def embed_text(self, words: Sequence[np.ndarray], batch: int = 256) -> np.ndarray:
        """Word features of N sentences -> (N, D) unit embeddings."""
        self.eval()
        out = [self.text(*self._text_tensors(words[i : i + batch])) for i in range(0, len(words), batch)]
        return torch.cat(out).numpy() if out else np.zeros((0, self.config.embed_dim), np.float32)

    @torch.no_grad()
    def embed_features(self, features: Sequence[np.ndarray], batch: int = 128) -> np.ndarray:
        """Raw (unnormalised) (T, 64) features of N motions -> (N, D) unit embeddings."""
        self.eval()
        order = np.argsort([len(f) for f in features])  # similar lengths together: less padding
        emb = np.zeros((len(features), self.config.embed_dim), np.float32)
        for i in range(0, len(order), batch):
            idx = order[i : i + batch]
            emb[idx] = self.motion(*self._motion_tensors([features[j] for j in idx])).numpy()
        return emb

    def embed_positions(self, positions: Sequence[np.ndarray], batch: int = 128) -> np.ndarray:
        """Global positions (T, 21, 3) in mm of N motions -> (N, D) unit embeddings."""
        feats = []
        for i, p in enumerate(positions):
            if len(p) < MIN_MOTION_FRAMES:
                raise ValueError(f"motion {i}: needs at least {MIN_MOTION_FRAMES} frames, got {len(p)}")
            feats.append(to_features(p))
        return self.embed_features(feats, batch)

    # ---- checkpoint --------------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """One safetensors file (weights + normalisation) with a JSON header; written atomically."""
        from safetensors.torch import save_file

        from kinetext import __version__

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {
            "kind": EVALUATOR_KIND,
            "format": str(EVALUATOR_FORMAT),
            "config": json.dumps(asdict(self.config)),
            "text_identity": self.text_identity,
            "text_dim": str(self.text_dim),
            "kinetext_version": __version__,
            "training": json.dumps(self.meta),
        }
        state = {k: v.detach().contiguous() for k, v in self.state_dict().items()}
        from kinetext.atomic import atomic_path

        with atomic_path(path, suffix=".tmp") as tmp:  # removed again if the write fails (disk full)
            save_file(state, str(tmp), metadata=meta)
        return path

    @staticmethod
    def load(path: str | Path) -> TextMotionEvaluator:
        from safetensors import safe_open
        from safetensors.torch import load_file

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"evaluator checkpoint not found: {path}")
        try:
            with safe_open(str(path), "pt") as f:
                meta = f.metadata() or {}
        except Exception as e:  # safetensors raises its own error types for a damaged header
            raise ValueError(f"{path}: not a safetensors file ({e})") from None
        if meta.get("kind") != EVALUATOR_KIND:
            raise ValueError(f"{path}: not a kinetext evaluator checkpoint (kind {meta.get('kind')!r})")
        if int(meta.get("format", "0")) > EVALUATOR_FORMAT:
            raise ValueError(f"{path}: evaluator format {meta['format']} is newer than {EVALUATOR_FORMAT}")
        config = EvaluatorConfig.from_dict(json.loads(meta["config"]))
        model = TextMotionEvaluator(config, int(meta["text_dim"]), meta["text_identity"])
        model.load_state_dict(load_file(str(path)))
        model.meta = json.loads(meta.get("training", "{}"))
        model.eval()
        return model


# ---- training ----------------------------------------------------------------------------------------------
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


# ---- metrics on embeddings ---------------------------------------------------------------------------------
def _dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d2 = (a**2).sum(1)[:, None] + (b**2).sum(1)[None, :] - 2 * a @ b.T
    return np.sqrt(np.maximum(d2, 0.0))


def r_precision(text: np.ndarray, motion: np.ndarray, order: np.ndarray, batch: int = R_PRECISION_BATCH):
    """Top-1/2/3 accuracy of finding each sentence's own motion among the `batch` motions of its batch, and the
    mean matched distance (MM-Dist), over the complete batches of `order` (an incomplete last batch is dropped;
    with fewer than `batch` items, one batch of all)."""
    n = len(order)
    size = batch if n >= batch else n
    hits = np.zeros(3)
    mm = []
    count = 0
    for s in range(0, n - size + 1, size):
        idx = order[s : s + size]
        d = _dist(text[idx], motion[idx])
        rank = (d < np.diag(d)[:, None]).sum(1)  # how many motions are strictly closer than the right one
        for k in range(3):
            hits[k] += (rank <= k).sum()
        mm.append(np.diag(d))
        count += size
    return hits / count, float(np.concatenate(mm).mean())


def fid(a: np.ndarray, b: np.ndarray) -> float:
    """Fréchet distance between Gaussians fitted to two embedding sets."""
    from scipy import linalg

    if len(a) < 2 or len(b) < 2:
        return math.nan
    mu1, mu2 = a.mean(0), b.mean(0)
    s1, s2 = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    covmean = linalg.sqrtm(s1 @ s2)
    if not np.isfinite(covmean).all():  # singular covariances: regularise, as Heusel et al.'s reference code does
        eps = np.eye(len(s1)) * 1e-6
        covmean = linalg.sqrtm((s1 + eps) @ (s2 + eps))
    covmean = np.real(covmean)
    return float(((mu1 - mu2) ** 2).sum() + np.trace(s1) + np.trace(s2) - 2 * np.trace(covmean))


def diversity(emb: np.ndarray, rng: np.random.Generator, times: int = 300) -> float:
    """Mean distance between two random sets of `times` motions (without replacement; fewer if N is small)."""
    n = min(times, len(emb))
    if n < 2:
        return math.nan
    a = rng.choice(len(emb), n, replace=False)
    b = rng.choice(len(emb), n, replace=False)
    return float(np.linalg.norm(emb[a] - emb[b], axis=1).mean())


def multimodality(groups: np.ndarray, rng: np.random.Generator, times: int = 10) -> float:
    """(M, S, D) embeddings of S generations per sentence: mean distance between random pairs within each."""
    m, s, _ = groups.shape
    if s < 2:
        return math.nan
    n = min(times, s)
    a = np.stack([rng.choice(s, n, replace=False) for _ in range(m)])
    b = np.stack([rng.choice(s, n, replace=False) for _ in range(m)])
    rows = np.arange(m)[:, None]
    return float(np.linalg.norm(groups[rows, a] - groups[rows, b], axis=-1).mean())


def _estimate(values: Sequence[float]) -> Estimate:
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=np.float64)
    if len(v) == 0:
        return Estimate(math.nan, math.nan)
    ci = 1.96 * v.std() / math.sqrt(len(v)) if len(v) > 1 else 0.0
    return Estimate(float(v.mean()), float(ci))


def modern_metrics(
    text: np.ndarray,
    gt_motion: np.ndarray,
    motion: np.ndarray,
    mm_groups: np.ndarray | None = None,
    replications: int = 20,
    seed: int = 0,
) -> dict[str, Estimate]:
    """FID, R-precision top-1/2/3, MM-Dist, Diversity (and MultiModality given `mm_groups`), each over
    `replications` draws: a fresh batching for R-precision/MM-Dist, a bootstrap sample of the generated motions
    (against all ground-truth motions) for FID, fresh random pairs for Diversity and MultiModality.
    For the ground-truth reference row pass `motion = gt_motion`."""
    n = len(text)
    if not (len(gt_motion) == len(motion) == n) or n < 2:
        raise ValueError(f"need N >= 2 sentences with their motions, got {n}, {len(gt_motion)}, {len(motion)}")
    rng = np.random.default_rng(seed)
    vals: dict[str, list[float]] = {c: [] for c in (*MODERN_COLUMNS, "MultiModality")}
    for _ in range(replications):
        hits, mm = r_precision(text, motion, rng.permutation(n))
        for k in range(3):
            vals[f"R-precision top-{k + 1}"].append(float(hits[k]))
        vals["MM-Dist"].append(mm)
        vals["FID"].append(fid(gt_motion, motion[rng.integers(0, n, n)]))
        vals["Diversity"].append(diversity(motion, rng))
        if mm_groups is not None:
            vals["MultiModality"].append(multimodality(mm_groups, rng))
    out = {k: _estimate(v) for k, v in vals.items() if v}
    return out


@dataclass
class Segment:
    """One segment of a sequential composition: which composition (group), its sub-sentence, its frames."""

    group: int
    sentence: str
    start: int
    end: int


def compositional_scores(
    seg_text: np.ndarray,
    seg_motion: np.ndarray,
    groups: np.ndarray,
    replications: int = 20,
    seed: int = 0,
) -> dict[str, Estimate]:
    """Each segment against its own sub-sentence: R-precision top-1/top-3 in batches of 32 segments, the matched
    distance, and the own-clause accuracy (the segment is closer to its own sub-sentence than to every other
    sub-sentence of the same composition; deterministic, so its CI is 0)."""
    n = len(seg_text)
    if n < 2:
        raise ValueError(f"need at least 2 segments, got {n}")
    rng = np.random.default_rng(seed)
    r1, r3, mmd = [], [], []
    for _ in range(replications):
        hits, mm = r_precision(seg_text, seg_motion, rng.permutation(n))
        r1.append(float(hits[0]))
        r3.append(float(hits[2]))
        mmd.append(mm)
    own = []
    for g in np.unique(groups):
        idx = np.flatnonzero(groups == g)
        if len(idx) < 2:
            continue
        d = _dist(seg_motion[idx], seg_text[idx])  # rows: segments, columns: the composition's clauses
        own.extend((np.argmin(d, axis=1) == np.arange(len(idx))).astype(float))
    return {
        "Segment R@1": _estimate(r1),
        "Segment R@3": _estimate(r3),
        "Segment MM-Dist": _estimate(mmd),
        "Segment own-clause acc.": Estimate(float(np.mean(own)), 0.0) if own else Estimate(math.nan, math.nan),
    }
