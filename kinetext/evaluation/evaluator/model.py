"""The evaluator's network: two encoders (sentence word features, motion features) into one L2-normalised
embedding space, with the motion normalisation they were trained with, and its configuration."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn.utils.rnn import pack_padded_sequence

from kinetext.motion.representation import FEATURE_DIM, to_features

MIN_MOTION_FRAMES = 2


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

    # ---- checkpoint (kinetext.evaluation.evaluator.checkpoint) ---------------------------------------------
    def save(self, path: str | Path) -> Path:
        """One safetensors file (weights + normalisation) with a JSON header; written atomically."""
        from kinetext.evaluation.evaluator.checkpoint import save_evaluator

        return save_evaluator(self, path)

    @staticmethod
    def load(path: str | Path) -> TextMotionEvaluator:
        from kinetext.evaluation.evaluator.checkpoint import load_evaluator

        return load_evaluator(path)
