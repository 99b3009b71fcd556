"""kinetext's motion tokenizer: a residual vector-quantised autoencoder over the store's motion representation.

After the description in MoMask (Guo et al., CVPR 2024, section 3.1); kinetext's own code. Features
(B, T, 64), normalised with the store's training statistics, at the store's frame rate:

- an encoder of 1D convolutions over time: an input convolution, then per stage a stride-2 convolution and
  `depth` residual blocks with dilations 1, g, g^2, ... (g = `dilation_growth`), then a projection to `code_dim`;
  `downsamples` stages shorten time by 2^downsamples (4 by default: 12.5 Hz -> 3.125 tokens per second);
- a residual quantizer: `num_quantizers` codebooks of `codebook_size` vectors; layer 0 (the base layer)
  quantizes the latent, each further layer the residual the layers before it left. Codebooks learn by
  exponential moving averages of the latents assigned to them (no gradient); the encoder learns through a
  straight-through estimator and a commitment loss. A code whose moving-average usage falls below
  `dead_usage` (assignments per step) is reset to a random latent of the current batch;
- quantizer dropout: in training, with probability `quantizer_dropout` a batch uses only the first n layers,
  n uniform in 1..Q, so that every prefix of the layers decodes to a motion;
- a decoder mirroring the encoder (nearest-neighbour upsampling, then a convolution, per stage).

`RVQVAE.encode(features) -> codes (B, T', Q)` (T' = ceil(T / 2^downsamples)), `RVQVAE.decode(codes, frames)
-> features (B, frames, 64)`: both on normalised features. A time length that is not a multiple of
2^downsamples is padded with copies of the last frame and cropped back after decoding.

The file format (`save_tokenizer` / `load_tokenizer`): one .safetensors file, the weights and codebooks under
`model.`, a JSON header (safetensors metadata) with the format and its version, the kinetext version, the full
`TokenizerConfig`, the store's normalisation statistics and frame rate, a SHA-256 over the weights, the store's
identity and the run's summary; a resumable `latest` file adds the training state, the optimizer moments
(`optim.`) and the torch RNG state (`rng.`). No pickle. Loading builds the model on the meta device first, so
a header whose config does not match the tensors is refused before anything is allocated.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from kinetext.models.fileformat import (
    CheckpointError,
    FileFormat,
    load_weights,
    model_digest,
    model_tensors,
    pack_training_state,
    restore_training_state,
)

TOKENIZER_FORMAT = "kinetext-tokenizer"
TOKENIZER_FORMAT_VERSION = 1
TOKENIZER_FILE = FileFormat(
    TOKENIZER_FORMAT, TOKENIZER_FORMAT_VERSION, noun="tokenizer", version_noun="tokenizer",
    regular="tokenizer checkpoint", required=("kind", "config", "stats", "fps", "weights_sha256"),
)  # fmt: skip
TOKENIZER_PRESETS = ("tiny", "cpu", "cpu-v2")


# ---- configuration -------------------------------------------------------------------------------------------


@dataclass
class RVQConfig:
    """Sizes of the residual VQ-VAE (MoMask's HumanML3D model: width 512, 6 layers of 512 x 512 codes)."""

    feature_dim: int = 64
    width: int = 256  # channels of every convolution between input and latent
    depth: int = 2  # residual blocks per stage
    downsamples: int = 2  # stride-2 stages: time shortened by 2 ** downsamples
    dilation_growth: int = 3  # residual block k of a stage has dilation growth ** k
    code_dim: int = 128  # width of the latent and of every codebook vector
    codebook_size: int = 512
    num_quantizers: int = 6  # the base layer plus num_quantizers - 1 residual layers
    quantizer_dropout: float = 0.2  # probability per training batch of using a random number 1..Q of layers
    ema_decay: float = 0.99  # codebook moving averages
    dead_usage: float = 0.1  # moving-average assignments per step below which a code is reset

    def validate(self) -> RVQConfig:
        for name in ("feature_dim", "width", "depth", "downsamples", "dilation_growth", "code_dim", "codebook_size",
                     "num_quantizers"):  # fmt: skip
            value = getattr(self, name)
            low = 0 if name in ("depth", "downsamples") else 1
            if not low <= value <= 1 << 16:
                raise ValueError(f"config RVQConfig.{name} must be in {low}..{1 << 16}, got {value}")
        if self.downsamples > 6:
            raise ValueError(f"config RVQConfig.downsamples must be at most 6, got {self.downsamples}")
        if self.num_quantizers > 64:
            raise ValueError(f"config RVQConfig.num_quantizers must be at most 64, got {self.num_quantizers}")
        if not 0.0 <= self.quantizer_dropout <= 1.0:
            raise ValueError(f"config RVQConfig.quantizer_dropout must be in [0, 1], got {self.quantizer_dropout}")
        if not 0.0 < self.ema_decay < 1.0:
            raise ValueError(f"config RVQConfig.ema_decay must be in (0, 1), got {self.ema_decay}")
        if not self.dead_usage >= 0.0:
            raise ValueError(f"config RVQConfig.dead_usage must be >= 0, got {self.dead_usage}")
        return self

    @property
    def factor(self) -> int:
        return 2**self.downsamples


@dataclass
class RVQTrainConfig:
    """How the tokenizer trains (kinetext.training.tokenizer)."""

    steps: int = 6000  # the schedule: warm-up, then a cosine decay to min_lr_ratio * lr at this step
    batch_size: int = 64
    window: int = 64  # frames per training crop; a shorter clip is trained on whole (padding masked out)
    min_frames: int = 12  # clips shorter than this are left out of training
    lr: float = 2e-4
    warmup_steps: int = 200
    min_lr_ratio: float = 0.05
    weight_decay: float = 0.0
    grad_clip: float = 1.0  # max global gradient norm (0 = off)
    commitment: float = 0.02  # weight of the commitment loss (MoMask: 0.02)
    lambda_vel: float = 0.5  # weight of the loss on frame-to-frame differences of the features
    smooth_l1_beta: float = 1.0  # in units of the normalised features
    # weight of the root path integrated over each crop from the trajectory channels (kinetext.training.tokenizer)
    lambda_traj: float = 1.0
    traj_scale_mm: float = 500.0  # the path's mm are divided by this (smooth-l1 with beta 1: linear beyond it)
    log_every: int = 25  # steps between training log lines
    val_every: int = 250  # steps between validations (and `latest` checkpoints)
    val_clips: int = 256  # at most this many validation clips (evenly spaced over the split), each decoded whole
    synthesised: bool = True  # also train on the store's composed items (sequential and superimposed)
    # weight of the elbows' and wrists' 12 channels against the others' 1 in the reconstruction and difference
    # terms (the weights are scaled to mean 1, so the terms keep their size beside the path and commitment terms)
    arm_weight: float = 1.0
    mirror: float = 0.0  # probability per training crop of the clip's left/right mirror image

    def validate(self) -> RVQTrainConfig:
        for name in ("steps", "batch_size", "window", "min_frames", "log_every", "val_every", "val_clips"):
            if not 1 <= getattr(self, name) <= 10**9:
                raise ValueError(f"config RVQTrainConfig.{name} must be at least 1, got {getattr(self, name)}")
        if self.warmup_steps < 0:
            raise ValueError(f"config RVQTrainConfig.warmup_steps must be >= 0, got {self.warmup_steps}")
        if not self.lr > 0:
            raise ValueError(f"config RVQTrainConfig.lr must be positive, got {self.lr}")
        if not 0.0 <= self.min_lr_ratio <= 1.0:
            raise ValueError(f"config RVQTrainConfig.min_lr_ratio must be in [0, 1], got {self.min_lr_ratio}")
        for name in ("weight_decay", "grad_clip", "commitment", "lambda_vel", "lambda_traj"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"config RVQTrainConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.arm_weight <= 100:
            raise ValueError(f"config RVQTrainConfig.arm_weight must be in (0, 100], got {self.arm_weight}")
        if not 0.0 <= self.mirror <= 1.0:
            raise ValueError(f"config RVQTrainConfig.mirror must be in [0, 1], got {self.mirror}")
        if not self.traj_scale_mm > 0:
            raise ValueError(f"config RVQTrainConfig.traj_scale_mm must be positive, got {self.traj_scale_mm}")
        if not self.smooth_l1_beta > 0:
            raise ValueError(f"config RVQTrainConfig.smooth_l1_beta must be positive, got {self.smooth_l1_beta}")
        return self


@dataclass
class TokenizerConfig:
    model: RVQConfig = field(default_factory=RVQConfig)
    train: RVQTrainConfig = field(default_factory=RVQTrainConfig)
    preset: str = "cpu"
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> TokenizerConfig:
        return config_from_dict(TokenizerConfig, d).validate()

    def validate(self) -> TokenizerConfig:
        self.model.validate()
        self.train.validate()
        if self.train.window % self.model.factor:
            raise ValueError(
                f"config RVQTrainConfig.window ({self.train.window}) must be a multiple of 2 ** downsamples"
                f" ({self.model.factor})"
            )
        return self


def config_from_dict(cls, d: Any):
    if not isinstance(d, dict):
        raise ValueError(f"config {cls.__name__} must be a JSON object, got {type(d).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = set(d) - known
    if unknown:
        raise ValueError(f"config {cls.__name__}: unknown field(s) {sorted(unknown)[:5]}")
    kwargs = {}
    for name, value in d.items():
        default = getattr(cls(), name)
        if is_dataclass(default):
            kwargs[name] = config_from_dict(type(default), value)
            continue
        kind = type(default)
        ok = {
            bool: lambda v: isinstance(v, bool),
            int: lambda v: isinstance(v, int) and not isinstance(v, bool),
            float: lambda v: isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v),
            str: lambda v: isinstance(v, str),
        }[kind]
        if not ok(value):
            raise ValueError(f"config {cls.__name__}.{name} must be a {kind.__name__}, got {repr(value)[:40]}")
        kwargs[name] = float(value) if kind is float else value
    return cls(**kwargs)


def tokenizer_preset(name: str) -> TokenizerConfig:
    """`tiny`: a few thousand parameters, for tests. `cpu`: sized for 45 minutes on one core of these machines
    (docs/tokenizer.md): width 192, x4 down-sampling, 6 layers of 512 x 64 codes, 5,000 steps of 32 crops of
    48 frames."""
    if name == "tiny":
        model = RVQConfig(width=32, depth=1, downsamples=2, code_dim=16, codebook_size=8, num_quantizers=3)
        train = RVQTrainConfig(steps=100, batch_size=16, window=16, min_frames=8, lr=1e-2, warmup_steps=5,
                               log_every=5, val_every=25, val_clips=8)  # fmt: skip
        return TokenizerConfig(model, train, "tiny").validate()
    if name == "cpu":
        model = RVQConfig(width=192, depth=2, downsamples=2, code_dim=64, codebook_size=512, num_quantizers=6)
        train = RVQTrainConfig(steps=5000, batch_size=32, window=48, lr=4e-4, warmup_steps=200, val_every=250)
        return TokenizerConfig(model, train, "cpu").validate()
    if name == "cpu-v2":  # docs/tokenizer.md "cpu-v2": the cpu run, with the arms weighted and mirrored crops
        model = RVQConfig(width=192, depth=2, downsamples=2, code_dim=64, codebook_size=512, num_quantizers=6)
        train = RVQTrainConfig(steps=5000, batch_size=32, window=48, lr=4e-4, warmup_steps=200, val_every=250,
                               arm_weight=4.0, mirror=0.5)  # fmt: skip
        return TokenizerConfig(model, train, "cpu-v2").validate()
    raise ValueError(f"unknown tokenizer preset {name!r} (known: {', '.join(TOKENIZER_PRESETS)})")


# ---- the network ---------------------------------------------------------------------------------------------


class _ResBlock(nn.Module):
    def __init__(self, width: int, dilation: int):
        super().__init__()
        self.conv = nn.Conv1d(width, width, 3, padding=dilation, dilation=dilation)
        self.proj = nn.Conv1d(width, width, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.proj(F.relu(self.conv(F.relu(x))))


def _res_stack(cfg: RVQConfig) -> list[nn.Module]:
    return [_ResBlock(cfg.width, cfg.dilation_growth**k) for k in range(cfg.depth)]


class Encoder(nn.Module):
    """(B, F, T) -> (B, code_dim, T / 2^downsamples)."""

    def __init__(self, cfg: RVQConfig):
        super().__init__()
        layers: list[nn.Module] = [nn.Conv1d(cfg.feature_dim, cfg.width, 3, padding=1), nn.ReLU()]
        for _ in range(cfg.downsamples):
            layers += [nn.Conv1d(cfg.width, cfg.width, 4, stride=2, padding=1), *_res_stack(cfg)]
        layers.append(nn.Conv1d(cfg.width, cfg.code_dim, 3, padding=1))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class Decoder(nn.Module):
    """(B, code_dim, T') -> (B, F, T' * 2^downsamples)."""

    def __init__(self, cfg: RVQConfig):
        super().__init__()
        layers: list[nn.Module] = [nn.Conv1d(cfg.code_dim, cfg.width, 3, padding=1), nn.ReLU()]
        for _ in range(cfg.downsamples):
            layers += [*_res_stack(cfg), nn.Upsample(scale_factor=2, mode="nearest"),
                       nn.Conv1d(cfg.width, cfg.width, 3, padding=1)]  # fmt: skip
        layers += [nn.Conv1d(cfg.width, cfg.width, 3, padding=1), nn.ReLU(),
                   nn.Conv1d(cfg.width, cfg.feature_dim, 3, padding=1)]  # fmt: skip
        self.net = nn.Sequential(*layers)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z)


class Codebook(nn.Module):
    """One quantizer layer: `size` vectors of `dim`, learnt by moving averages, dead codes reset from the data.

    Buffers (saved in checkpoints): `vectors` (size, dim), `usage` (size,) moving-average assignments per step,
    `summed` (size, dim) moving-average sum of the latents assigned, `ready` (1,) 1 once initialised from data."""

    def __init__(self, size: int, dim: int, decay: float, dead_usage: float):
        super().__init__()
        self.decay = decay
        self.dead_usage = dead_usage
        self.register_buffer("vectors", torch.zeros(size, dim))
        self.register_buffer("usage", torch.zeros(size))
        self.register_buffer("summed", torch.zeros(size, dim))
        self.register_buffer("ready", torch.zeros(1))

    @property
    def size(self) -> int:
        return self.vectors.shape[0]

    def nearest(self, x: torch.Tensor) -> torch.Tensor:
        """(N, dim) -> (N,) index of the nearest vector (squared Euclidean distance)."""
        v = self.vectors
        d = (x * x).sum(1, keepdim=True) - 2 * x @ v.T + (v * v).sum(1)[None]
        return d.argmin(1)

    @torch.no_grad()
    def initialise(self, x: torch.Tensor) -> None:
        """Vectors drawn from the latents `x` (N, dim) of the first training batch (with replacement if N < size)."""
        n = x.shape[0]
        pick = torch.randperm(n)[: self.size] if n >= self.size else torch.randint(n, (self.size,))
        self.vectors.copy_(x[pick])
        self.summed.copy_(x[pick])
        self.usage.fill_(1.0)
        self.ready.fill_(1.0)

    @torch.no_grad()
    def update(self, x: torch.Tensor, idx: torch.Tensor) -> int:
        """One moving-average step from latents `x` (N, dim) assigned to `idx` (N,); returns the codes reset."""
        counts = torch.bincount(idx, minlength=self.size).to(x.dtype)
        sums = torch.zeros_like(self.summed).index_add_(0, idx, x)
        self.usage.mul_(self.decay).add_(counts, alpha=1 - self.decay)
        self.summed.mul_(self.decay).add_(sums, alpha=1 - self.decay)
        self.vectors.copy_(self.summed / self.usage.clamp_min(1e-6)[:, None])
        dead = self.usage < self.dead_usage
        n_dead = int(dead.sum())
        if n_dead:
            fresh = x[torch.randint(x.shape[0], (n_dead,))]
            self.vectors[dead] = fresh
            self.summed[dead] = fresh
            self.usage[dead] = 1.0
        return n_dead


@dataclass
class QuantizerOutput:
    quantized: torch.Tensor  # (N, dim): the latent's straight-through quantized value (sum over the layers used)
    codes: torch.Tensor  # (N, n) int64, n = layers used
    commitment: torch.Tensor  # scalar: mean over the layers used of |residual - its code|^2
    perplexity: list[float]  # per layer used: exp(entropy of its code assignments in this batch)
    reset: int  # codes reset in this batch (training)


class ResidualQuantizer(nn.Module):
    def __init__(self, cfg: RVQConfig):
        super().__init__()
        self.layers = nn.ModuleList(
            Codebook(cfg.codebook_size, cfg.code_dim, cfg.ema_decay, cfg.dead_usage) for _ in range(cfg.num_quantizers)
        )

    def forward(self, z: torch.Tensor, n_layers: int, update: bool) -> QuantizerOutput:
        """Quantize latents z (N, dim) with the first `n_layers` layers; `update`: moving-average step too."""
        residual = z
        total = torch.zeros_like(z)
        codes, perplexity = [], []
        commitment = z.new_zeros(())
        reset = 0
        for layer in self.layers[:n_layers]:
            if update and not layer.ready.item():
                layer.initialise(residual.detach())
            idx = layer.nearest(residual.detach())
            q = layer.vectors[idx]  # a copy: the update below does not change it
            if update:
                reset += layer.update(residual.detach(), idx)
            commitment = commitment + F.mse_loss(residual, q)
            residual = residual - q
            total = total + q
            codes.append(idx)
            p = torch.bincount(idx, minlength=layer.size).float() / max(1, idx.numel())
            perplexity.append(float(torch.exp(-(p * torch.log(p.clamp_min(1e-12))).sum())))
        quantized = z + (total - z).detach()  # straight-through: the decoder's gradient reaches the encoder
        return QuantizerOutput(quantized, torch.stack(codes, -1), commitment / max(1, n_layers), perplexity, reset)

    def lookup(self, codes: torch.Tensor) -> torch.Tensor:
        """(..., n) codes of the first n layers -> (..., dim) the sum of their vectors."""
        if codes.shape[-1] > len(self.layers):
            raise ValueError(f"codes name {codes.shape[-1]} quantizer layers, the tokenizer has {len(self.layers)}")
        out = 0
        for k in range(codes.shape[-1]):
            out = out + self.layers[k].vectors[codes[..., k]]
        return out


@dataclass
class RVQOutput:
    features: torch.Tensor  # (B, T, F) reconstruction, normalised
    codes: torch.Tensor  # (B, T', n)
    commitment: torch.Tensor
    n_layers: int
    perplexity: list[float]
    reset: int


class RVQVAE(nn.Module):
    """The tokenizer. Every method takes and returns *normalised* features (the store's statistics)."""

    kind = "rvq"

    def __init__(self, cfg: RVQConfig):
        super().__init__()
        self.cfg = cfg.validate()
        self.encoder = Encoder(cfg)
        self.quantizer = ResidualQuantizer(cfg)
        self.decoder = Decoder(cfg)

    @property
    def num_quantizers(self) -> int:
        return self.cfg.num_quantizers

    def _check(self, features: torch.Tensor) -> torch.Tensor:
        if features.ndim != 3 or features.shape[-1] != self.cfg.feature_dim or features.shape[1] < 1:
            raise ValueError(
                f"features must be (batch, frames >= 1, {self.cfg.feature_dim}), got {tuple(features.shape)}"
            )
        pad = -features.shape[1] % self.cfg.factor
        if pad:  # copies of the last frame; cropped again by decode(frames=...)
            features = torch.cat([features, features[:, -1:].expand(-1, pad, -1)], dim=1)
        return features

    def latents(self, features: torch.Tensor) -> torch.Tensor:
        """(B, T, F) -> (B, T', code_dim) the encoder's continuous output."""
        return self.encoder(self._check(features).transpose(1, 2)).transpose(1, 2)

    def forward(self, features: torch.Tensor, n_layers: int | None = None) -> RVQOutput:
        """Encode, quantize, decode. In training mode the codebooks take a moving-average step and, unless
        `n_layers` is given, quantizer dropout chooses how many layers this batch uses."""
        frames = features.shape[1]
        z = self.latents(features)
        b, t, d = z.shape
        if n_layers is None:
            n_layers = self.num_quantizers
            if self.training and self.cfg.quantizer_dropout > 0 and torch.rand(()) < self.cfg.quantizer_dropout:
                n_layers = int(torch.randint(1, self.num_quantizers + 1, ()))
        if not 1 <= n_layers <= self.num_quantizers:
            raise ValueError(f"n_layers must be in 1..{self.num_quantizers}, got {n_layers}")
        q = self.quantizer(z.reshape(b * t, d), n_layers, update=self.training)
        out = self.decoder(q.quantized.reshape(b, t, d).transpose(1, 2)).transpose(1, 2)[:, :frames]
        return RVQOutput(out, q.codes.reshape(b, t, n_layers), q.commitment, n_layers, q.perplexity, q.reset)

    @torch.no_grad()
    def encode(self, features: torch.Tensor, n_layers: int | None = None) -> torch.Tensor:
        """(B, T, F) normalised features -> codes (B, T', n_layers or Q) int64; never updates the codebooks."""
        n = self.num_quantizers if n_layers is None else n_layers
        if not 1 <= n <= self.num_quantizers:
            raise ValueError(f"n_layers must be in 1..{self.num_quantizers}, got {n}")
        z = self.latents(features)
        b, t, d = z.shape
        return self.quantizer(z.reshape(b * t, d), n, update=False).codes.reshape(b, t, n)

    def decode(self, codes: torch.Tensor, frames: int | None = None) -> torch.Tensor:
        """Codes (B, T', n) of the first n <= Q layers -> (B, frames or T' * 2^downsamples, F) normalised features."""
        if codes.ndim != 3 or codes.shape[-1] < 1 or codes.shape[1] < 1:
            raise ValueError(f"codes must be (batch, tokens >= 1, layers >= 1), got {tuple(codes.shape)}")
        if codes.dtype not in (torch.int64, torch.int32) or codes.min() < 0 or codes.max() >= self.cfg.codebook_size:
            raise ValueError(f"codes must be integers in 0..{self.cfg.codebook_size - 1}")
        z = self.quantizer.lookup(codes.long())
        out = self.decoder(z.transpose(1, 2)).transpose(1, 2)
        return out if frames is None else out[:, :frames]


# ---- the file ------------------------------------------------------------------------------------------------


@dataclass
class TokenizerCheckpoint:
    model: RVQVAE
    config: TokenizerConfig
    mean: np.ndarray  # (64,) the store's normalisation statistics (training split)
    std: np.ndarray
    fps: float
    metadata: dict  # the whole decoded header

    @property
    def training(self) -> dict | None:
        return self.metadata.get("training")

    def tokenize(self, features: np.ndarray) -> np.ndarray:
        """(T, 64) raw features (store units) -> (T', Q) int64 codes."""
        x = torch.from_numpy(((np.asarray(features, np.float32) - self.mean) / self.std).astype(np.float32))
        return self.model.encode(x[None])[0].numpy()

    @torch.no_grad()
    def detokenize(self, codes: np.ndarray, frames: int | None = None) -> np.ndarray:
        """(T', n) codes -> (frames or T' * 2^downsamples, 64) raw features (store units)."""
        out = self.model.decode(torch.as_tensor(np.asarray(codes, dtype=np.int64))[None], frames)[0].numpy()
        return (out * self.std + self.mean).astype(np.float32)


def save_tokenizer(
    path: str | os.PathLike,
    model: RVQVAE,
    config: TokenizerConfig,
    mean: np.ndarray,
    std: np.ndarray,
    fps: float,
    store: dict | None = None,
    training_summary: dict | None = None,
    training_state: dict | None = None,
    optimizer: torch.optim.Optimizer | None = None,
) -> Path:
    """Write a tokenizer file atomically; with `training_state` (and `optimizer`) it can also resume training."""
    tensors = model_tensors(model)
    meta: dict[str, Any] = {
        **TOKENIZER_FILE.head(),
        "kind": RVQVAE.kind,
        "config": config.to_dict(),
        "stats": {"mean": [float(v) for v in mean], "std": [float(v) for v in std]},
        "fps": float(fps),
        "weights_sha256": model_digest(tensors),
    }
    if store is not None:
        meta["store"] = store
    if training_summary is not None:
        meta["training"] = training_summary
    if training_state is not None:
        meta["training_state"] = pack_training_state(tensors, training_state, optimizer)
    return TOKENIZER_FILE.save(path, tensors, meta)


def read_tokenizer_header(path: str | os.PathLike) -> dict:
    """The decoded, checked JSON header of a tokenizer file; CheckpointError (one line, naming the file) if unusable."""
    path = Path(path)
    meta = TOKENIZER_FILE.read_header(path)
    if meta["kind"] != RVQVAE.kind:
        raise CheckpointError(f"{path}: header kind {str(meta['kind'])[:40]!r}, expected {RVQVAE.kind!r}")
    try:
        config = TokenizerConfig.from_dict(meta["config"])
    except (ValueError, TypeError, RecursionError) as e:
        raise CheckpointError(f"{path}: config in the header is not understood: {str(e).splitlines()[0]}") from None
    dim = config.model.feature_dim
    stats = meta["stats"]
    try:
        mean = np.asarray(stats["mean"], dtype=np.float64)
        std = np.asarray(stats["std"], dtype=np.float64)
    except (TypeError, ValueError, KeyError):
        raise CheckpointError(f"{path}: stats in the header must hold {dim} numbers each for mean and std") from None
    if mean.shape != (dim,) or std.shape != (dim,):
        raise CheckpointError(f"{path}: stats in the header must hold {dim} numbers each for mean and std")
    if not (np.isfinite(mean).all() and np.isfinite(std).all() and (std > 0).all()):
        raise CheckpointError(f"{path}: stats in the header must be finite, with every std > 0")
    fps = meta["fps"]
    if isinstance(fps, bool) or not isinstance(fps, int | float) or not 0 < fps <= 1000:
        raise CheckpointError(f"{path}: header field 'fps' must be a number in (0, 1000], got {str(fps)[:40]!r}")
    return meta


def load_tokenizer(path: str | os.PathLike) -> TokenizerCheckpoint:
    """Rebuild the tokenizer (eval mode) from one file; refuses, with one line naming the file, a header that is
    not a tokenizer's, a config that does not fit the tensors, and weights that do not match the checksum."""
    path = Path(path)
    meta = read_tokenizer_header(path)
    config = TokenizerConfig.from_dict(meta["config"])  # checked by read_tokenizer_header
    model = load_weights(path, lambda: RVQVAE(config.model), meta["weights_sha256"])
    return TokenizerCheckpoint(
        model=model,
        config=config,
        mean=np.asarray(meta["stats"]["mean"], dtype=np.float32),
        std=np.asarray(meta["stats"]["std"], dtype=np.float32),
        fps=float(meta["fps"]),
        metadata=meta,
    )


def load_tokenizer_state(path: str | os.PathLike, model: RVQVAE, optimizer: torch.optim.Optimizer) -> dict:
    """Restore weights, codebooks, optimizer moments and the torch RNG from a `latest` file; return its state."""
    path = Path(path)
    ckpt = load_tokenizer(path)  # every check of a normal load
    return restore_training_state(path, ckpt.metadata, ckpt.model, model, optimizer)
