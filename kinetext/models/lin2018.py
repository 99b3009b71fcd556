"""Lin et al. 2018 baseline ("Generating Animated Videos of Human Activities from Natural Language Descriptions",
NeurIPS ViGIL workshop), re-implemented from the paper inside kinetext.

Two stages, driven by the trainer's `pose_stage_epochs` (set for this kind by `make_config`):
- stage "pose": a sequence-to-sequence motion autoencoder trained on motion alone: a GRU encoder whose state at
  the last valid frame is the motion code Z, and a GRU decoder whose state starts at Z and which predicts each pose
  from the previous one (autoregressive, generated poses fed back); loss: mean squared error on the poses;
- stage "text": the autoencoder is frozen; a recurrent (LSTM) sentence encoder over pretrained word vectors (GloVe)
  is trained to map each sentence onto its motion's fixed code (mean squared error between the codes). At test time
  the sentence code is decoded by the frozen motion decoder.
In the text stage "rec" (logged, not trained on) is the error of the motion decoded from the sentence code (the
test-time path), so early stopping selects on what the model generates.
The model has no jointly trained pose/sentence embedding: `encode_pose`/`encode_text`
return None, so the evaluation reports CEE and SEE as "n/a" for it; the codes themselves are `motion_code` and
`sentence_code` (see docs/baselines.md).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch import Tensor

from kinetext.models.base import Codes, MotionTextModel
from kinetext.models.jl2p import GRUPoseDecoder, GRUPoseEncoder, LSTMSentenceEncoder
from kinetext.models.registry import register_model

if TYPE_CHECKING:
    from kinetext.config import ModelConfig, TrainConfig
    from kinetext.data.batches import Batch


def masked_mse(pred: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """Mean squared error over the valid frames: pred/target (B, T, C), mask (B, T) bool."""
    err = (pred - target).square()
    m = mask.to(err.dtype).unsqueeze(-1)
    return (err * m).sum() / (m.sum() * err.shape[-1]).clamp(min=1.0)


class Lin2018(MotionTextModel):
    kind = "lin"

    def __init__(self, model: ModelConfig):
        super().__init__(model.feature_dim)
        if model.text_dim < 1:
            raise ValueError("model.text_dim (K) must be set from the text encoder before building the model")
        self.cfg = model
        self.code_dim = 2 * model.h
        self.pose_encoder = GRUPoseEncoder(model.feature_dim, self.code_dim)
        self.decoder = GRUPoseDecoder(model.feature_dim, self.code_dim, residual=False)
        self.sentence_encoder = LSTMSentenceEncoder(model.text_dim, self.code_dim, model.lstm_layers)

    # ---- interface -----------------------------------------------------------------------------------------
    def encode_pose(self, features: Tensor, mask: Tensor) -> None:
        """None: no joint pose/sentence embedding (CEE/SEE n/a); the motion code is `motion_code`."""
        return None

    def encode_text(self, words: Tensor, lengths: Tensor) -> None:
        """None: no joint pose/sentence embedding (CEE/SEE n/a); the regressed code is `sentence_code`."""
        return None

    def motion_code(self, features: Tensor, mask: Tensor) -> Codes:
        """The autoencoder's code of a motion (B, T, 64) with its (B, T) mask."""
        return (self.pose_encoder(features, mask.sum(1)),)

    def sentence_code(self, words: Tensor, lengths: Tensor) -> Codes:
        """The sentence encoder's estimate of the motion code."""
        return (self.sentence_encoder(words, lengths),)

    def decode(self, codes: Codes, initial_pose: Tensor, n_frames: int, frames: Tensor | None = None) -> Tensor:
        return self.decoder(torch.cat(codes, -1), initial_pose, n_frames)  # no clock: `frames` changes nothing

    def generate_from_text(
        self, words: Tensor, lengths: Tensor, n_frames: int, initial_pose: Tensor, frames: Tensor | None = None
    ) -> Tensor:
        return self.decoder(self.sentence_encoder(words, lengths), initial_pose, n_frames)

    def motion_parameters(self) -> list[torch.nn.Parameter]:
        """The autoencoder's parameters (trained in stage "pose", frozen in stage "text")."""
        return [*self.pose_encoder.parameters(), *self.decoder.parameters()]

    # ---- objective -----------------------------------------------------------------------------------------
    def training_losses(self, batch: Batch) -> dict[str, Tensor]:
        x, lengths, mask = batch.features, batch.lengths, batch.mask
        p0, full = x[:, 0], x.shape[1]
        if self.stage == "pose":  # motion autoencoder, motion alone
            rec = masked_mse(self.decoder(self.pose_encoder(x, lengths), p0, full), x, mask)
            return {"rec_pose": rec, "rec": rec, "total": rec}
        # stage "text" (and "joint", the trained model's default stage): regress the sentence code onto the fixed
        # motion code; the autoencoder gets no gradient
        with torch.no_grad():
            z_p = self.pose_encoder(x, lengths)
        z_s = self.sentence_encoder(batch.words, batch.word_lengths)
        embed = F.mse_loss(z_s, z_p)
        with torch.no_grad():  # reported, not trained on: the error of the motion the model generates
            rec = masked_mse(self.decoder(z_s, p0, full), x, mask)
        return {"embed": embed, "rec_text": rec, "rec": rec, "total": embed}


@register_model("lin")
def build(config: TrainConfig) -> Lin2018:
    if config.pose_stage_epochs <= 0:
        raise ValueError(
            "model kind 'lin' trains in two stages: config pose_stage_epochs must be > 0 (make_config(model='lin') "
            "sets it to half the epochs)"
        )
    return Lin2018(config.model)
