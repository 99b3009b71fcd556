"""Default motion length from a sentence: ridge regression from mean-pooled word features to log(frames).

Fitted on the training corpus when a checkpoint is saved and stored in its JSON header (`to_dict`), so
`kinetext generate` without --seconds/--frames predicts a length. The targets are log frames (lengths are
positive and their errors multiplicative); predictions are clipped to the training range. The regularisation
strength is chosen by exact leave-one-out error over a small grid (closed form from the SVD).
The closed-form ridge is written with numpy because it is a few lines and keeps the model a plain,
JSON-serialisable list of numbers (no scikit-learn dependency, no pickles in checkpoints).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

LENGTH_MODEL_VERSION = 1
ALPHAS: tuple[float, ...] = (1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0)


@dataclass
class LengthModel:
    """y = log(frames) = ((x - mean) / scale) @ weights + bias, clipped to [min_frames, max_frames]."""

    mean: np.ndarray  # (K,)
    scale: np.ndarray  # (K,)
    weights: np.ndarray  # (K,)
    bias: float
    min_frames: int
    max_frames: int
    alpha: float = 1.0
    fps: float | None = None  # the frame rate the frame counts refer to (the store's), when known
    meta: dict = field(default_factory=dict)  # e.g. {"n": N, "loo_rmse_log": ...}

    @property
    def dim(self) -> int:
        return int(self.weights.shape[0])

    def predict(self, pooled: np.ndarray) -> np.ndarray:
        """(M, K) mean-pooled word features -> (M,) int64 frame counts within the training range."""
        x = np.asarray(pooled, dtype=np.float64)
        if x.ndim == 1:
            x = x[None]
        if x.ndim != 2 or x.shape[1] != self.dim:
            raise ValueError(f"length model: pooled features must be (M, {self.dim}), got {tuple(x.shape)}")
        y = ((x - self.mean) / self.scale) @ self.weights + self.bias
        y = np.clip(np.nan_to_num(y, nan=0.0), np.log(self.min_frames), np.log(self.max_frames))  # no overflow
        frames = np.rint(np.exp(y))
        return np.clip(frames, self.min_frames, self.max_frames).astype(np.int64)

    def predict_words(self, word_features: list[np.ndarray]) -> np.ndarray:
        """A list of (words, K) arrays (one per sentence) -> (M,) frame counts."""
        return self.predict(pool_words(word_features))

    def to_dict(self) -> dict:
        return {
            "version": LENGTH_MODEL_VERSION,
            "kind": "ridge-log-frames",
            "mean": [float(v) for v in self.mean],
            "scale": [float(v) for v in self.scale],
            "weights": [float(v) for v in self.weights],
            "bias": float(self.bias),
            "min_frames": int(self.min_frames),
            "max_frames": int(self.max_frames),
            "alpha": float(self.alpha),
            "fps": None if self.fps is None else float(self.fps),
            "meta": dict(self.meta),
        }

    @staticmethod
    def from_dict(d: object) -> LengthModel:
        """A length model from a checkpoint header, every value checked (a tampered header is one ValueError
        naming the field): vectors of at most MAX_DIM finite numbers, scales positive, 1 <= min_frames <=
        max_frames <= MAX_SECONDS at its fps (MAX_FPS when it has none), so a default length stays bounded."""
        if not isinstance(d, dict):
            raise ValueError(f"length model: must be an object, got {type(d).__name__}")
        for key in ("mean", "scale", "weights", "bias", "min_frames", "max_frames"):
            if key not in d:
                raise ValueError(f"length model: field {key!r} missing")
        if d.get("version", LENGTH_MODEL_VERSION) != LENGTH_MODEL_VERSION or isinstance(d.get("version"), bool):
            raise ValueError(f"length model: unsupported version {str(d.get('version'))[:40]!r}")
        mean, scale, w = (_vector(d[k], k) for k in ("mean", "scale", "weights"))
        if not (mean.shape == scale.shape == w.shape):
            raise ValueError(f"length model: mean/scale/weights shapes differ: {mean.shape}, {scale.shape}, {w.shape}")
        if not (scale > 0).all():
            raise ValueError("length model: field 'scale' must be positive")
        fps = d.get("fps")
        if fps is not None:
            fps = _number(fps, "fps")
            if not 0 < fps <= MAX_FPS:
                raise ValueError(f"length model: field 'fps' must be in (0, {MAX_FPS:g}], got {fps:g}")
        cap = int(MAX_SECONDS * (fps or MAX_FPS))
        lo, hi = d["min_frames"], d["max_frames"]
        for name, v in (("min_frames", lo), ("max_frames", hi)):
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= cap:
                raise ValueError(
                    f"length model: field {name!r} must be a whole number in 1..{cap}, got {str(v)[:40]!r}"
                )
        if lo > hi:
            raise ValueError(f"length model: min_frames {lo} is more than max_frames {hi}")
        meta = d.get("meta", {})
        if not isinstance(meta, dict):
            raise ValueError(f"length model: field 'meta' must be an object, got {type(meta).__name__}")
        alpha = _number(d.get("alpha", 1.0), "alpha")
        return LengthModel(mean=mean, scale=scale, weights=w, bias=_number(d["bias"], "bias"), min_frames=lo,
                           max_frames=hi, alpha=alpha, fps=fps, meta=dict(meta))  # fmt: skip


MAX_SECONDS = 120.0  # the longest motion kinetext generates (kinetext.generation.generate.MAX_SECONDS)
MAX_FPS = 1000.0
MAX_DIM = 4096  # word-feature width K (GloVe 300, MiniLM 384, BERT 768)


def _number(v: object, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(float(v)):
        raise ValueError(f"length model: field {name!r} must be a finite number, got {str(v)[:40]!r}")
    return float(v)


def _vector(v: object, name: str) -> np.ndarray:
    if not isinstance(v, list) or not 1 <= len(v) <= MAX_DIM:
        raise ValueError(f"length model: field {name!r} must be a list of 1..{MAX_DIM} numbers")
    if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
        raise ValueError(f"length model: field {name!r} must hold numbers only")
    a = np.asarray(v, dtype=np.float64)
    if not np.isfinite(a).all():
        raise ValueError(f"length model: field {name!r} holds non-finite values")
    return a


def pool_words(word_features: list[np.ndarray]) -> np.ndarray:
    """Mean over words: a list of (words, K) arrays -> (M, K) float64."""
    if not word_features:
        raise ValueError("length model: no sentences to pool")
    pooled = []
    for i, w in enumerate(word_features):
        w = np.asarray(w, dtype=np.float64)
        if w.ndim != 2 or w.shape[0] == 0:
            raise ValueError(f"length model: word features of sentence {i} must be (words>0, K), got {w.shape}")
        pooled.append(w.mean(axis=0))
    return np.stack(pooled)


def fit_length_model(
    pooled_features: np.ndarray, frames: np.ndarray, alphas: tuple[float, ...] = ALPHAS, fps: float | None = None
) -> LengthModel:
    """Fit ridge regression (N, K) pooled word features -> log(frames), alpha by leave-one-out error."""
    x = np.asarray(pooled_features, dtype=np.float64)
    f = np.asarray(frames, dtype=np.float64).reshape(-1)
    if x.ndim != 2 or x.shape[0] != f.shape[0] or x.shape[0] == 0:
        raise ValueError(f"length model: need (N, K) features and (N,) frames, got {x.shape} and {f.shape}")
    if not (np.isfinite(x).all() and np.isfinite(f).all()) or (f <= 0).any():
        raise ValueError("length model: features must be finite and frames positive")
    n, k = x.shape
    mean = x.mean(axis=0)
    scale = x.std(axis=0)
    scale[scale < 1e-8] = 1.0
    z = (x - mean) / scale
    y = np.log(f)
    bias = float(y.mean())
    yc = y - bias
    best = (np.inf, alphas[0], np.zeros(k))
    if n > 1:
        u, s, vt = np.linalg.svd(z, full_matrices=False)
        uty = u.T @ yc
        for alpha in alphas:
            d = s / (s**2 + alpha)
            w = vt.T @ (d * uty)
            # leave-one-out residuals of ridge: r_i / (1 - H_ii), H = U diag(s^2/(s^2+a)) U^T (+ 1/n for the bias)
            h = (u**2) @ (s**2 / (s**2 + alpha)) + 1.0 / n
            r = (yc - z @ w) / np.maximum(1.0 - h, 1e-6)
            loo = float(np.sqrt(np.mean(r**2)))
            if loo < best[0]:
                best = (loo, alpha, w)
    loo, alpha, w = best
    return LengthModel(
        mean=mean,
        scale=scale,
        weights=w,
        bias=bias,
        min_frames=int(np.floor(f.min())),
        max_frames=int(np.ceil(f.max())),
        alpha=float(alpha),
        fps=fps,
        meta={"n": int(n), "loo_rmse_log": None if not np.isfinite(loo) else loo, "train_std_log": float(y.std())},
    )


def corpus_lengths(store, words, split: str = "train", segments: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Training data for `fit_length_model` from a dataset store: every sentence of every clip of `split` with the
    clip's frames and, with `segments`, every segment sentence of a composed clip with the segment's frames (so
    that the single clauses a split prompt is generated from are in the model's range).
    `words(sentences) -> list[(words, K)]` is the checkpoint's word-feature function (e.g. a FeatureCache.get)."""
    sentences: list[str] = []
    frames: list[int] = []
    for i in store.split(split):
        rec = store.record(i)
        for s in rec.sentences:
            sentences.append(s)
            frames.append(int(rec.frames))
        if segments and rec.kind == "sequential":
            for seg in rec.segments:
                n = int(seg["end"]) - int(seg["start"])
                if seg.get("sentence") and n > 0:
                    sentences.append(seg["sentence"])
                    frames.append(n)
    if not sentences:
        raise ValueError(f"{getattr(store, 'path', 'store')}: split {split!r} has no sentences")
    return pool_words(words(sentences)), np.asarray(frames, dtype=np.float64)
