"""JL2P baseline (Ahuja & Morency, "Language2Pose", 3DV 2019), re-implemented from the paper inside kinetext.

- Pose encoder: a GRU over the (normalised) poses; its output at the last valid frame is the pose code Z^p.
- Sentence encoder: an LSTM over pretrained word vectors (GloVe, `data.text_encoder = "glove"`); its top-layer
  output at the last word is the sentence code Z^s, in the same space as Z^p (the joint embedding).
- One shared decoder: a GRU cell whose state starts at the code, reading the previous pose and predicting the next
  one autoregressively, with a residual connection (next pose = previous pose + linear(state)).
- Loss: smooth-l1 between predicted and true poses. Each training batch decodes from Z^p or from Z^s, chosen at
  random with probability 1/2; nothing else ties the two codes together (the shared decoder does).
- Curriculum: the decoder first predicts only the first 2 frames; the predicted length doubles every
  `model.curriculum_steps` optimiser steps until it covers the whole clip. The step count is a persistent buffer, so
  it travels with checkpoints and a resumed run continues the curriculum where it stopped.
- At test time (and in validation) the model decodes the whole length from the sentence code.
Sizes the paper leaves open (code width 2h = our model's total code width, LSTM depth, ...) are in docs/baselines.md.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
import torch.distributed as dist
from torch import Tensor, nn

from kinetext.models.base import Codes, MotionTextModel
from kinetext.models.discriminator import last_valid
from kinetext.models.losses import masked_smooth_l1
from kinetext.models.registry import register_model

if TYPE_CHECKING:
    from kinetext.config import LossConfig, ModelConfig, TrainConfig
    from kinetext.data.batches import Batch

CURRICULUM_START = 2  # frames predicted at the first curriculum level


class GRUPoseEncoder(nn.Module):
    def __init__(self, feature_dim: int, code_dim: int):
        super().__init__()
        self.gru = nn.GRU(feature_dim, code_dim, batch_first=True)

    def forward(self, x: Tensor, lengths: Tensor) -> Tensor:
        out, _ = self.gru(x)
        return last_valid(out, lengths)


class LSTMSentenceEncoder(nn.Module):
    def __init__(self, text_dim: int, code_dim: int, layers: int):
        super().__init__()
        self.lstm = nn.LSTM(text_dim, code_dim, num_layers=layers, batch_first=True)

    def forward(self, words: Tensor, lengths: Tensor) -> Tensor:
        out, _ = self.lstm(words)
        return last_valid(out, lengths)


class GRUPoseDecoder(nn.Module):
    """Autoregressive pose decoder: state <- GRUCell(previous pose, state); pose <- previous pose + W state
    (residual) or W state (plain)."""

    def __init__(self, feature_dim: int, code_dim: int, residual: bool = True):
        super().__init__()
        self.residual = residual
        self.cell = nn.GRUCell(feature_dim, code_dim)
        self.out = nn.Linear(code_dim, feature_dim)
        if residual:
            with torch.no_grad():  # small first steps: the residual unit starts close to "hold the pose"
                self.out.weight.mul_(0.1)
                self.out.bias.zero_()

    def forward(self, code: Tensor, initial_pose: Tensor, n_frames: int) -> Tensor:
        """(B, H) code, (B, 64) initial pose -> (B, n_frames, 64); frame t is predicted from frame t - 1 (frame 0
        from the initial pose) and the generated pose is fed back (no teacher forcing)."""
        state, pose, out = code, initial_pose, []
        for _ in range(n_frames):
            state = self.cell(pose, state)
            pose = pose + self.out(state) if self.residual else self.out(state)
            out.append(pose)
        return torch.stack(out, 1)


def curriculum_length(step: int, steps_per_level: int, full: int) -> int:
    """Frames predicted at optimiser step `step`: 2, 4, 8, ... (doubling every `steps_per_level`), capped at `full`;
    `steps_per_level <= 0` switches the curriculum off."""
    if steps_per_level <= 0:
        return full
    level = min(step // steps_per_level, 62)
    return int(min(full, CURRICULUM_START << level))


def _touch_unused(params: list[nn.Parameter]) -> Tensor:
    """0 * sum(params): lets DistributedDataParallel see every parameter in the graph when one encoder sits a
    batch out (only added when torch.distributed is running; alone, the idle encoder simply gets no gradient)."""
    return sum(p.sum() for p in params) * 0.0


class JL2P(MotionTextModel):
    kind = "jl2p"

    def __init__(self, model: ModelConfig, loss: LossConfig):
        super().__init__(model.feature_dim)
        if model.text_dim < 1:
            raise ValueError("model.text_dim (K) must be set from the text encoder before building the model")
        self.cfg = model
        self.loss_cfg = loss
        self.code_dim = 2 * model.h
        self.pose_encoder = GRUPoseEncoder(model.feature_dim, self.code_dim)
        self.sentence_encoder = LSTMSentenceEncoder(model.text_dim, self.code_dim, model.lstm_layers)
        self.decoder = GRUPoseDecoder(model.feature_dim, self.code_dim, residual=True)
        # optimiser steps seen (drives the curriculum; saved with the weights so resumed runs continue it)
        self.register_buffer("steps_seen", torch.zeros((), dtype=torch.long))

    # ---- interface -----------------------------------------------------------------------------------------
    def encode_pose(self, features: Tensor, mask: Tensor) -> Codes:
        return (self.pose_encoder(features, mask.sum(1)),)

    def encode_text(self, words: Tensor, lengths: Tensor) -> Codes:
        return (self.sentence_encoder(words, lengths),)

    def decode(self, codes: Codes, initial_pose: Tensor, n_frames: int, frames: Tensor | None = None) -> Tensor:
        return self.decoder(torch.cat(codes, -1), initial_pose, n_frames)  # no clock: `frames` changes nothing

    def generate_from_text(
        self, words: Tensor, lengths: Tensor, n_frames: int, initial_pose: Tensor, frames: Tensor | None = None
    ) -> Tensor:
        return self.decoder(self.sentence_encoder(words, lengths), initial_pose, n_frames)

    def predicted_frames(self, full: int) -> int:
        """Frames the next training batch predicts (the curriculum)."""
        return curriculum_length(int(self.steps_seen), self.cfg.curriculum_steps, full)

    # ---- objective -----------------------------------------------------------------------------------------
    def training_losses(self, batch: Batch) -> dict[str, Tensor]:
        beta = self.loss_cfg.smooth_l1_beta
        x, lengths, mask = batch.features, batch.lengths, batch.mask
        p0 = x[:, 0]
        out: dict[str, Tensor] = {}
        if not (self.training and torch.is_grad_enabled()):
            # validation / evaluation: the test-time path, the whole length decoded from the sentence code
            full = x.shape[1]
            rec_t = masked_smooth_l1(self.generate_from_text(batch.words, batch.word_lengths, full, p0), x, mask, beta)
            rec_p = masked_smooth_l1(self.decoder(self.pose_encoder(x, lengths), p0, full), x, mask, beta)
            out.update(rec_text=rec_t, rec_pose=rec_p, rec=rec_t, total=rec_t)
            return out
        n = self.predicted_frames(x.shape[1])
        from_text = bool(torch.rand(()) < 0.5)
        if from_text:
            code = self.sentence_encoder(batch.words, batch.word_lengths)
            idle = list(self.pose_encoder.parameters())
        else:
            code = self.pose_encoder(x, lengths)
            idle = list(self.sentence_encoder.parameters())
        rec = masked_smooth_l1(self.decoder(code, p0, n), x[:, :n], mask[:, :n], beta)
        out["rec_text" if from_text else "rec_pose"] = rec
        out["rec"] = rec
        total = rec
        if dist.is_available() and dist.is_initialized():
            total = total + _touch_unused(idle)
        out["total"] = total
        self.steps_seen += 1
        return out


@register_model("jl2p")
def build(config: TrainConfig) -> JL2P:
    if config.pose_stage_epochs > 0:
        raise ValueError("model kind 'jl2p' trains end-to-end: config pose_stage_epochs must be 0 (no wo-jt ablation)")
    return JL2P(config.model, config.loss)
