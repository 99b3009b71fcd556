"""Training pairs (motion, its own sentence's word features), padding, masks and a resumable batch sampler.

Two ways to cut clips into items (`DataConfig.mode`):
- "whole": every (clip, sentence) pair is one item, the whole clip; a clip longer than `max_frames` gets a random
  crop of `max_frames` frames, drawn anew each epoch from a generator seeded by (seed, epoch, item), so the data
  order never depends on hidden RNG state and a resumed run sees exactly the same batches;
- "window": the official code's non-overlapping windows of `window` frames, each paired with its clip's
  sentence; clips shorter than one window are skipped (as the code does, but here they are counted).
Sentences (`DataConfig.sentences`): "all" makes one item per (clip, sentence) pair; "one" makes one item per clip
and pairs it each epoch with one of the clip's own sentences, drawn from (seed, epoch, item).
Augmentation (kinetext's, not the paper's; training split only, `augment=True`): with `DataConfig.mirror` = p, each
item is replaced in each epoch, with probability p drawn from (seed, epoch, item), by its left/right mirror image
(`motion.mirror`) paired with its sentence with "left" and "right" exchanged (`text.words.mirror_sentence`).
With `DataConfig.canonical_side`, an item whose paired sentence names no side (`mirror_sentence` leaves it unchanged)
and whose motion turns (|heading| >= 45 deg at some frame) or travels sideways (final lateral offset >= 0.5 m and at
least its forward one) is mirrored exactly when it goes right (`canonical_sign`), otherwise by the draw above: the
model is trained to a deterministic answer, and the two mirror images of "a person turns around" would otherwise be
regressed to their average, a person who does not turn.
With `DataConfig.rotate` = p, an item reads in each epoch, with probability p, its sentence with its one modifier
moved to the clause's other end (`text.words.rotate_sentence`: "a man walks, in a relaxed way" -> "in a relaxed way,
a man walks"), so where a sentence puts its manner does not decide what the model reads; before any mirroring.
`DataConfig.balance` = a > 0 makes `PairDataset.weights()` give each item the weight n^-a, n the number of training
items of its action (the content label of a single clip; compositions count by kind), for `BatchSampler(weights=)`.
Padding is zeros; `Batch.mask` marks the valid frames, losses ignore the rest.
The sampler is written here (not torch's DistributedSampler) because it buckets by length and must restart
mid-epoch at a given batch for --resume.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from kinetext.config import DataConfig
from kinetext.motion.mirror import mirror_features
from kinetext.motion.representation import trajectory
from kinetext.text.words import mirror_sentence, rotate_sentence


@dataclass
class Batch:
    features: Tensor  # (B, T, 64) normalised, zero-padded
    lengths: Tensor  # (B,) int64 valid frames
    words: Tensor  # (B, W, K) word features, zero-padded
    word_lengths: Tensor  # (B,) int64 words

    @property
    def mask(self) -> Tensor:
        t = self.features.shape[1]
        return torch.arange(t, device=self.lengths.device)[None] < self.lengths[:, None]

    def __len__(self) -> int:
        return int(self.features.shape[0])

    def to(self, device: torch.device | str, dtype: torch.dtype | None = None) -> Batch:
        f = self.features.to(device, dtype) if dtype else self.features.to(device)
        w = self.words.to(device, dtype) if dtype else self.words.to(device)
        return Batch(f, self.lengths.to(device), w, self.word_lengths.to(device))


def pad_batch(motions: Sequence[np.ndarray], words: Sequence[np.ndarray]) -> Batch:
    """Lists of (T_i, 64) normalised motions and (W_i, K) word features -> a padded Batch."""
    if len(motions) != len(words) or not motions:
        raise ValueError(f"pad_batch needs as many motions as sentences (> 0), got {len(motions)} and {len(words)}")
    lengths = np.array([len(m) for m in motions], dtype=np.int64)
    wl = np.array([len(w) for w in words], dtype=np.int64)
    if (lengths < 1).any() or (wl < 1).any():
        raise ValueError("pad_batch: every motion needs >= 1 frame and every sentence >= 1 word")
    c = motions[0].shape[1]
    k = words[0].shape[1]
    f = np.zeros((len(motions), lengths.max(), c), dtype=np.float32)
    w = np.zeros((len(words), wl.max(), k), dtype=np.float32)
    for i, (m, s) in enumerate(zip(motions, words, strict=True)):
        f[i, : len(m)] = m
        w[i, : len(s)] = s
    return Batch(torch.from_numpy(f), torch.from_numpy(lengths), torch.from_numpy(w), torch.from_numpy(wl))


CANONICAL_TURN_DEG = 45.0  # the corpus's turn threshold (data.corpus.rules.TURN_DEG)
CANONICAL_LATERAL_MM = 500.0


def canonical_sign(raw: np.ndarray) -> int:
    """+1 when a motion ((T, 64) raw features) goes left, -1 right, 0 neither: the sign of its largest heading
    excursion when that reaches 45 deg, else of its final lateral offset (in the start frame) when that is at least
    0.5 m and at least the forward one."""
    xz, heading = trajectory(raw)
    k = int(np.argmax(np.abs(heading)))
    if abs(heading[k]) >= np.radians(CANONICAL_TURN_DEG):
        return 1 if heading[k] > 0 else -1
    lateral, forward = xz[-1]
    if abs(lateral) >= max(CANONICAL_LATERAL_MM, abs(forward)):
        return 1 if lateral > 0 else -1
    return 0


@dataclass(frozen=True)
class Item:
    clip: int  # clip index in the store
    sentences: tuple[int, ...]  # indices into PairDataset.sentences: one, or (mode "one") the clip's choices
    start: int  # first frame (window mode), 0 in whole mode (the crop is drawn per epoch)
    frames: int  # frames available from start (the clip's frames in whole mode, the window in window mode)


class PairDataset:
    """The (motion, sentence) items of one split of a store, with their word features looked up once."""

    def __init__(self, store, split: str, word_features, config: DataConfig, seed: int = 0, augment: bool = False):
        """`word_features(sentences) -> list of (W, K) float32 arrays` (e.g. `FeatureCache.get`); `augment`: apply
        `config.mirror` (the trainer sets it for the training split only)."""
        self.store = store
        self.split = split
        self.config = config
        self.seed = seed
        self.mirror_p = float(config.mirror) if augment else 0.0
        self.canonical = bool(config.canonical_side) and augment
        self.word_dropout = float(config.word_dropout) if augment else 0.0
        self.rotate_p = float(config.rotate) if augment else 0.0
        self.mean = np.asarray(store.stats.mean, dtype=np.float32)
        self.std = np.asarray(store.stats.std, dtype=np.float32)
        clips = store.split(split)
        sentences: dict[str, int] = {}
        items: list[Item] = []
        self.skipped_short = 0
        for ci in clips:
            rec = store.clips[ci]
            if not rec.sentences:
                continue
            if config.mode == "window":
                n_win = rec.frames // config.window
                if n_win == 0:
                    self.skipped_short += 1
                    continue
                spans = [(w * config.window, config.window) for w in range(n_win)]
            else:
                if rec.frames < config.min_frames:
                    self.skipped_short += 1
                    continue
                spans = [(0, rec.frames)]
            ids = tuple(sentences.setdefault(s, len(sentences)) for s in rec.sentences)
            if config.sentences == "one":
                items.extend(Item(ci, ids, a, n) for a, n in spans)
            else:
                items.extend(Item(ci, (si,), a, n) for si in ids for a, n in spans)
        self.items = items
        self.rotated_of: list[int] = []
        if self.rotate_p > 0:  # each clip sentence's rotated text gets its own row of word features (and a mirror)
            self.rotated_of = [sentences.setdefault(rotate_sentence(t), len(sentences)) for t in list(sentences)]
        self.mirror_of: list[int] = []
        if self.mirror_p > 0 or self.canonical:  # every sentence's mirrored text gets its own row of word features
            for s in list(sentences):
                sentences.setdefault(mirror_sentence(s), len(sentences))
            self.mirror_of = [sentences[mirror_sentence(s)] for s in sentences]
        self.sentences = list(sentences)
        # whether each sentence names a side (canonical_side leaves those to the draw)
        self.sided = [self.mirror_of[i] != i for i in range(len(self.sentences))] if self.canonical else []
        feats = word_features(self.sentences) if self.sentences else []
        self.words = [np.asarray(f, dtype=np.float32) for f in feats]
        for s, f in zip(self.sentences, self.words, strict=True):
            if f.ndim != 2 or len(f) == 0:
                raise ValueError(f"word features of sentence {s!r} must be (words > 0, K), got {f.shape}")
        self.text_dim = int(self.words[0].shape[1]) if self.words else 0

    def __len__(self) -> int:
        return len(self.items)

    def lengths(self) -> np.ndarray:
        """Frames each item contributes (after cropping), for bucketing."""
        cap = self.config.max_frames if self.config.mode == "whole" else self.config.window
        return np.array([min(it.frames, cap) for it in self.items], dtype=np.int64)

    def motion(self, index: int, epoch: int) -> np.ndarray:
        """(T, 64) normalised features of item `index` in `epoch` (random crop above max_frames in whole mode)."""
        it = self.items[index]
        start, n = it.start, it.frames
        if self.config.mode == "whole" and n > self.config.max_frames:
            rng = np.random.default_rng([self.seed, epoch, index])
            start = int(rng.integers(0, n - self.config.max_frames + 1))
            n = self.config.max_frames
        raw = np.asarray(self.store.clip_features(it.clip)[start : start + n], dtype=np.float32)
        return (raw - self.mean) / self.std

    def sentence(self, index: int, epoch: int) -> int:
        """The sentence paired with item `index` in `epoch` (drawn per epoch among the clip's own in mode "one")."""
        ids = self.items[index].sentences
        if len(ids) == 1:
            return ids[0]
        return ids[int(np.random.default_rng([self.seed, epoch, index, 1]).integers(len(ids)))]

    def rotated(self, index: int, epoch: int) -> bool:
        """Whether item `index` reads its sentence rotated in `epoch` (`DataConfig.rotate`; never without
        augmentation). A sentence `rotate_sentence` leaves as it is reads the same either way."""
        if self.rotate_p <= 0:
            return False
        return bool(np.random.default_rng([self.seed, epoch, index, 5]).random() < self.rotate_p)

    def mirrored(self, index: int, epoch: int) -> bool:
        """Whether item `index` is mirrored in `epoch` (never without augmentation)."""
        if self.mirror_p <= 0:
            return False
        return bool(np.random.default_rng([self.seed, epoch, index, 2]).random() < self.mirror_p)

    def batch(self, indices: Sequence[int], epoch: int) -> Batch:
        motions, words = [], []
        for i in indices:
            m, s = self.motion(i, epoch), self.sentence(i, epoch)
            if self.rotated(i, epoch):
                s = self.rotated_of[s]
            sign = canonical_sign(m * self.std + self.mean) if self.canonical and not self.sided[s] else 0
            if sign < 0 if sign else self.mirrored(i, epoch):
                m = (mirror_features(m * self.std + self.mean) - self.mean) / self.std
                s = self.mirror_of[s]
            motions.append(m.astype(np.float32, copy=False))
            words.append(self.dropped_words(i, epoch, self.words[s]))
        return pad_batch(motions, words)

    def dropped_words(self, index: int, epoch: int, words: np.ndarray) -> np.ndarray:
        """`words` (W, K) with each word left out with probability `config.word_dropout`, drawn from (seed, epoch,
        item); at least one word stays. Without augmentation or at 0: `words` itself."""
        if self.word_dropout <= 0 or len(words) < 2:
            return words
        keep = np.random.default_rng([self.seed, epoch, index, 3]).random(len(words)) >= self.word_dropout
        if not keep.any():
            keep[np.random.default_rng([self.seed, epoch, index, 4]).integers(len(words))] = True
        return words[keep]

    def weights(self) -> np.ndarray | None:
        """Sampling weight per item for `DataConfig.balance` > 0 (sums to the number of items), else None."""
        a = float(self.config.balance)
        if a <= 0 or not self.items:
            return None
        keys = []
        for it in self.items:
            rec = self.store.clips[it.clip]
            kind = getattr(rec, "kind", "single")
            keys.append(str(rec.labels.get("content", "")) if kind == "single" else kind)
        _, inverse, counts = np.unique(np.array(keys), return_inverse=True, return_counts=True)
        w = counts[inverse].astype(np.float64) ** -a
        return w * (len(w) / w.sum())

    def first_frames(self) -> np.ndarray:
        """(clips, 64) normalised first frames of the split's clips (for the default initial pose)."""
        seen = sorted({it.clip for it in self.items})
        return np.stack([(np.asarray(self.store.clip_features(c)[0]) - self.mean) / self.std for c in seen])


class BatchSampler:
    """Deterministic per-epoch batches from (seed, epoch), bucketed by length, sharded over ranks.

    Every rank gets the same number of batches (the global list is cut to a multiple of world size) and each
    batch has `batch_size` items when `drop_last` (training); validation keeps every item exactly once."""

    def __init__(
        self,
        lengths: np.ndarray,
        batch_size: int,
        seed: int = 0,
        shuffle: bool = True,
        bucket_batches: int = 0,
        rank: int = 0,
        world: int = 1,
        drop_last: bool = True,
        weights: np.ndarray | None = None,
    ):
        """`weights`: when given, each epoch draws len(lengths) items with replacement in proportion to them
        (balanced sampling) instead of a permutation of all items."""
        self.lengths = np.asarray(lengths)
        self.weights = None if weights is None else np.asarray(weights, dtype=np.float64)
        if self.weights is not None and (self.weights.shape != self.lengths.shape or not (self.weights >= 0).all()):
            raise ValueError(f"BatchSampler weights must be {self.lengths.shape} and non-negative")
        self.batch_size = batch_size
        self.seed = seed
        self.shuffle = shuffle
        self.bucket_batches = bucket_batches
        self.rank = rank
        self.world = world
        self.drop_last = drop_last

    def epoch_batches(self, epoch: int) -> list[list[int]]:
        n = len(self.lengths)
        rng = np.random.default_rng([self.seed, epoch, 7])
        if self.weights is not None:
            order = rng.choice(n, size=n, replace=True, p=self.weights / self.weights.sum())
        else:
            order = rng.permutation(n) if self.shuffle else np.arange(n)
        if self.bucket_batches > 0:
            chunk = self.batch_size * self.bucket_batches
            parts = []
            for a in range(0, n, chunk):
                c = order[a : a + chunk]
                parts.append(c[np.argsort(self.lengths[c], kind="stable")])
            order = np.concatenate(parts) if parts else order
        batches = [order[a : a + self.batch_size].tolist() for a in range(0, n, self.batch_size)]
        if self.drop_last and batches and len(batches[-1]) < self.batch_size:
            batches.pop()
        if self.shuffle and self.bucket_batches > 0:
            batches = [batches[i] for i in rng.permutation(len(batches))]
        if self.drop_last:
            usable = len(batches) - len(batches) % self.world
            return batches[self.rank : usable : self.world]
        return batches[self.rank :: self.world]

    def __len__(self) -> int:
        return len(self.epoch_batches(0))
