"""The model interface shared by the paper's model, its ablations and the baselines (docs/design.md).

Every model is an `nn.Module` that the one trainer drives through `forward(batch) == training_losses(batch)`
(so that DistributedDataParallel wraps it unchanged) and that evaluation and generation use through
`encode_pose`, `encode_text`, `decode` and `generate`. Features are z-normalised (store statistics).
Codes are a tuple of (B, width) tensors: (Z_ub, Z_lb) for two-stream models, (Z,) for whole-body ones;
concatenate them for a single vector.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import torch
from torch import Tensor, nn

if TYPE_CHECKING:
    from kinetext.data.batches import Batch

Codes = tuple[Tensor, ...]
STAGES = ("joint", "pose", "text")


@runtime_checkable
class MotionFamily(Protocol):
    """The model-family interface: what `kinetext.generation.generate.Generator` (the one road from a checkpoint to
    positions, docs/design.md) asks of a model. Features are z-normalised; codes as `Codes` above.

    - encode text: `encode_text(words, lengths)` -> the sentence's codes, or None for a model without a code that
      `decode` takes (Lin et al.: it is then driven through `generate`);
    - decode: `decode(codes, initial_pose, n_frames, frames)` -> (B, n_frames, 64), from a (B, 64) first pose;
      `generate(words, lengths, n_frames, initial_pose, frames)` is encode + decode in one call;
    - start pose: `start_pose(codes)` -> the (B, 64) first pose predicted from the sentence (`has_start_head`),
      else None and `default_initial_pose` (64,) is the start;
    - `code_dims`: one width per stream of the codes; two (upper body, lower body) let "A while B" be composed.

    Implementations: `MotionTextModel` and so the paper model (`kinetext.models.hierarchical`), its ablations,
    JL2P (`kinetext.models.jl2p`) and Lin et al. (`kinetext.models.lin2018`). The token family
    (`kinetext.models.masked`) samples codes of a motion tokenizer instead and plugs in one level up, as a
    `kinetext.generation.road.MotionGenerator` (`kinetext.generation.masked.MaskedGenerator`)."""

    code_dims: tuple[int, ...]
    default_initial_pose: Tensor

    @property
    def has_start_head(self) -> bool: ...

    def encode_text(self, words: Tensor, lengths: Tensor) -> Codes | None: ...

    def decode(self, codes: Codes, initial_pose: Tensor, n_frames: int, frames: Tensor | None = None) -> Tensor: ...

    def start_pose(self, codes: Codes) -> Tensor | None: ...

    def generate(
        self,
        words: Tensor,
        lengths: Tensor,
        n_frames: int,
        initial_pose: Tensor | None = None,
        frames: Tensor | None = None,
    ) -> Tensor: ...


class MotionTextModel(nn.Module):
    """Base class: the default initial pose buffer, stage switching, and the generate wrapper."""

    kind: str = "base"
    # the code layout: one width per stream of the codes that `encode_*` return and `decode` takes; two entries
    # (upper body, lower body) are what "A while B" composes (generation); () for a model without such streams
    code_dims: tuple[int, ...] = ()

    def __init__(self, feature_dim: int = 64) -> None:
        super().__init__()
        self.feature_dim = feature_dim
        self.stage = "joint"
        # the documented default start pose (normalised features), filled in by the trainer from training data
        self.register_buffer("default_initial_pose", torch.zeros(feature_dim))
        # the store's normalisation and frame rate, for loss terms on denormalised features (kinetext's body terms);
        # set by the trainer (`set_feature_stats`), not saved: checkpoints carry mean/std in their header already
        self.register_buffer("feature_mean", torch.zeros(feature_dim), persistent=False)
        self.register_buffer("feature_std", torch.ones(feature_dim), persistent=False)
        self.feature_fps: float | None = None
        self.feature_stats_set = False

    # ---- what every model implements ---------------------------------------------------------------------
    def training_losses(self, batch: Batch) -> dict[str, Tensor]:  # pragma: no cover - abstract
        """Loss terms of one batch; "total" is minimised over the generator's parameters. A model with a
        discriminator also returns "disc" (minimised over the discriminator's parameters only; its graph must
        not reach the generator's parameters, and "total" must not reach the discriminator's)."""
        raise NotImplementedError

    def encode_pose(self, features: Tensor, mask: Tensor) -> Codes | None:
        return None

    def encode_text(self, words: Tensor, lengths: Tensor) -> Codes | None:
        return None

    def decode(self, codes: Codes, initial_pose: Tensor, n_frames: int, frames: Tensor | None = None) -> Tensor:
        """(B, n_frames, 64) normalised features decoded from `codes`, starting at `initial_pose` (B, 64).
        `frames` (B,): each row's own length where rows differ (a decoder with a clock reads it; None: n_frames)."""
        raise NotImplementedError  # pragma: no cover - abstract

    def generate_from_text(
        self, words: Tensor, lengths: Tensor, n_frames: int, initial_pose: Tensor, frames: Tensor | None = None
    ) -> Tensor:
        raise NotImplementedError  # pragma: no cover - abstract

    def start_pose(self, codes: Codes) -> Tensor | None:
        """(B, 64) normalised start poses predicted from sentence codes; None for a model without that head."""
        return None

    @property
    def has_start_head(self) -> bool:
        return getattr(self, "start_head", None) is not None

    def discriminator_parameters(self) -> list[nn.Parameter]:
        """Parameters trained on "disc" (empty for models without a discriminator)."""
        return []

    # ---- shared ------------------------------------------------------------------------------------------
    def set_feature_stats(self, mean, std, fps: float | None) -> None:
        """The store's feature mean/std (64,) and fps, which the loss terms on raw features (mm) need."""
        with torch.no_grad():
            self.feature_mean.copy_(torch.as_tensor(mean, dtype=torch.float32).reshape(-1))
            self.feature_std.copy_(torch.as_tensor(std, dtype=torch.float32).reshape(-1))
        self.feature_fps = None if fps is None else float(fps)
        self.feature_stats_set = True

    def denormalise(self, features: Tensor) -> Tensor:
        """(..., 64) z-normalised -> raw features (mm, mm per frame, rad per frame)."""
        return features * self.feature_std.to(features.dtype) + self.feature_mean.to(features.dtype)

    def forward(self, batch: Batch) -> dict[str, Tensor]:
        return self.training_losses(batch)

    def set_stage(self, stage: str) -> None:
        """ "joint" (end-to-end), or the two stages of the w/o JT ablation: "pose" then "text"."""
        if stage not in STAGES:
            raise ValueError(f"unknown training stage {stage!r} (known: {', '.join(STAGES)})")
        self.stage = stage

    def generator_parameters(self) -> list[nn.Parameter]:
        d = {id(p) for p in self.discriminator_parameters()}
        return [p for p in self.parameters() if id(p) not in d]

    @torch.no_grad()
    def generate(
        self,
        words: Tensor,
        lengths: Tensor,
        n_frames: int,
        initial_pose: Tensor | None = None,
        frames: Tensor | None = None,
    ) -> Tensor:
        """Word features (B, W, K) with lengths (B,) -> normalised features (B, n_frames, 64).

        `initial_pose` is a normalised (B, 64) or (64,) first pose; None uses the start pose the model predicts
        from the sentence when it has a start-pose head (`start_pose`), else `default_initial_pose`. `frames`
        (B,): each row's own length, for a decoder with a clock (`decode`)."""
        if n_frames < 1:
            raise ValueError(f"n_frames must be at least 1, got {n_frames}")
        if words.ndim != 3:
            raise ValueError(f"word features must be (B, W, K), got {tuple(words.shape)}")
        b = words.shape[0]
        if initial_pose is None:
            codes = self.encode_text(words, lengths.to(words.device)) if self.has_start_head else None
            initial_pose = self.default_initial_pose if codes is None else self.start_pose(codes)
        initial_pose = initial_pose.to(words.device, words.dtype)
        if initial_pose.ndim == 1:
            initial_pose = initial_pose.expand(b, -1)
        if initial_pose.shape != (b, self.feature_dim):
            raise ValueError(f"initial_pose must be ({b}, {self.feature_dim}), got {tuple(initial_pose.shape)}")
        if not self.training:  # the usual case; switching modes walks every submodule (per call: bench_generate.py)
            return self.generate_from_text(words, lengths.to(words.device), n_frames, initial_pose, frames)
        self.eval()
        try:
            return self.generate_from_text(words, lengths.to(words.device), n_frames, initial_pose, frames)
        finally:
            self.train(True)
