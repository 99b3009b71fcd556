"""The paper's model (Section 3): hierarchical two-stream pose autoencoder, two-stream sentence encoder, D.

- Pose encoder `pe`: the five body parts (channel sets from `representation.part_channels()`) through five
  linear layers of width h1; the trunk joined with each limb through four linear layers of width h2; the arm
  branches into one GRU, the leg branches into another; their outputs at each sequence's last valid frame are
  Z_ub and Z_lb (width h).
- Sentence encoder `se`: a 2-layer LSTM over the word features; its top-layer output at the last word (width 2h)
  is split: the first half is Z^s_ub, the second Z^s_lb. Stream 0 is the upper body everywhere (decoder, L_E, L_M).
- Decoder `de`: one decoder unit per frame, applied recurrently: two GRU cells (upper: trunk + arm channels of the
  previous pose; lower: trunk + leg channels), their hidden states initialised with the codes; the hierarchy of
  linear layers mirrors the encoder (stream -> (limb, trunk) of width h2 -> limb h1 + trunk h1 -> part channels;
  the trunk's output reads the four trunk pieces together); a residual connection adds the unit's input pose to
  its output. The first unit reads the initial pose P_0; every later unit reads the previous generated pose.
- w/o 2-St (`two_stream=False`): one stream holding all four limb branches, one code of width 2h.
Choices where the paper is silent are listed in docs/model.md.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from kinetext import kernels
from kinetext.models.base import Codes, MotionTextModel
from kinetext.models.discriminator import PoseDiscriminator, last_valid
from kinetext.models.losses import (
    bce_logits,
    bone_loss,
    code_loss,
    contact_loss,
    dynamics_loss,
    extremes_loss,
    masked_smooth_l1,
    trajectory_loss,
    velocity_loss,
    windowed_extremes_loss,
)
from kinetext.models.registry import register_model
from kinetext.motion.representation import TRAJECTORY, part_channels

if TYPE_CHECKING:
    from kinetext.config import LossConfig, ModelConfig, TrainConfig
    from kinetext.data.batches import Batch

TRUNK = "trunk"
UPPER_LIMBS = ("left_arm", "right_arm")
LOWER_LIMBS = ("left_leg", "right_leg")


def stream_layout(two_stream: bool) -> tuple[tuple[str, ...], ...]:
    """The limbs of each stream, stream 0 first (the upper body when two-stream)."""
    return (UPPER_LIMBS, LOWER_LIMBS) if two_stream else (UPPER_LIMBS + LOWER_LIMBS,)


class HierarchicalPoseEncoder(nn.Module):
    def __init__(self, parts: dict[str, list[int]], streams, h1: int, h2: int, code_dim: int, slope: float):
        super().__init__()
        self.parts = {k: list(v) for k, v in parts.items()}
        self.streams = streams
        for name, ch in self.parts.items():
            self.register_buffer(f"idx_{name}", torch.tensor(ch, dtype=torch.long), persistent=False)
        self.part = nn.ModuleDict({name: nn.Linear(len(ch), h1) for name, ch in self.parts.items()})
        limbs = [limb for s in streams for limb in s]
        self.branch = nn.ModuleDict({limb: nn.Linear(2 * h1, h2) for limb in limbs})
        self.gru = nn.ModuleList([nn.GRU(len(s) * h2, code_dim, batch_first=True) for s in streams])
        self.act = nn.LeakyReLU(slope)

    def forward(self, x: Tensor, lengths: Tensor) -> Codes:
        """(B, T, 64) normalised poses, (B,) lengths -> one (B, code_dim) code per stream."""
        part = {
            name: self.act(self.part[name](x.index_select(-1, getattr(self, f"idx_{name}")))) for name in self.parts
        }
        joined = [
            torch.cat([self.act(self.branch[limb](torch.cat([part[limb], part[TRUNK]], -1))) for limb in s], -1)
            for s in self.streams
        ]
        fast = kernels.fast_path(self.gru, x)  # training on CPU: both streams' GRUs in one hand-written kernel
        outs = fast(joined) if fast else [gru(inp)[0] for gru, inp in zip(self.gru, joined, strict=True)]
        return tuple(last_valid(out, lengths) for out in outs)


class SentenceEncoder(nn.Module):
    def __init__(self, text_dim: int, code_dims: tuple[int, ...], layers: int, proj: int = 0, slope: float = 0.2):
        super().__init__()
        self.code_dims = code_dims
        # proj > 0 (wo-bert-sized): a word-wise Linear + LeakyReLU in front of the LSTM
        self.proj = nn.Sequential(nn.Linear(text_dim, proj), nn.LeakyReLU(slope)) if proj > 0 else None
        self.lstm = nn.LSTM(proj or text_dim, sum(code_dims), num_layers=layers, batch_first=True)

    def forward(self, words: Tensor, lengths: Tensor) -> Codes:
        """(B, W, K) word features, (B,) word counts -> codes split from the last word's top-layer state."""
        if self.proj is not None:
            words = self.proj(words)
        fast = kernels.fast_path(self.lstm, words)  # kinetext/kernels/recurrent.py
        out = fast(words) if fast is not None else self.lstm(words)[0]
        return tuple(torch.split(last_valid(out, lengths), list(self.code_dims), dim=-1))


class HierarchicalPoseDecoder(nn.Module):
    def __init__(
        self,
        parts: dict[str, list[int]],
        streams,
        h1: int,
        h2: int,
        code_dim: int,
        slope: float,
        code_inputs: bool = False,
        clock_inputs: bool = False,
    ):
        super().__init__()
        self.streams = streams
        # kinetext's options: each cell reads [its pose channels | the clock | its code] per frame
        self.code_inputs = code_inputs
        self.clock_inputs = clock_inputs
        self.parts = {k: list(v) for k, v in parts.items()}
        self.feature_dim = sum(len(v) for v in self.parts.values())
        stream_ch = [sorted(self.parts[TRUNK] + [c for limb in s for c in self.parts[limb]]) for s in streams]
        for i, ch in enumerate(stream_ch):
            self.register_buffer(f"in_{i}", torch.tensor(ch, dtype=torch.long), persistent=False)
        extra = (1 if clock_inputs else 0) + (code_dim if code_inputs else 0)
        self.cells = nn.ModuleList([nn.GRUCell(len(ch) + extra, code_dim) for ch in stream_ch])
        limbs = [limb for s in streams for limb in s]
        self.limbs = limbs
        self.h1 = h1
        self.branch = nn.ModuleDict(
            {limb: nn.Sequential(nn.Linear(code_dim, h2), nn.LeakyReLU(slope), nn.Linear(h2, 2 * h1)) for limb in limbs}
        )
        self.act = nn.LeakyReLU(slope)
        self.limb_out = nn.ModuleDict({limb: nn.Linear(h1, len(self.parts[limb])) for limb in limbs})
        self.trunk_out = nn.Linear(len(limbs) * h1, len(self.parts[TRUNK]))
        with torch.no_grad():  # small first steps: the residual unit starts close to "hold the pose"
            for lin in [*self.limb_out.values(), self.trunk_out]:
                lin.weight.mul_(0.1)
                lin.bias.zero_()
        order = self.parts[TRUNK] + [c for limb in limbs for c in self.parts[limb]]
        inverse = torch.empty(len(order), dtype=torch.long)
        inverse[torch.tensor(order)] = torch.arange(len(order))
        self.register_buffer("inverse", inverse, persistent=False)

    def unit(
        self, pose: Tensor, hidden: list[Tensor], codes: Codes | None = None, clock: Tensor | None = None
    ) -> tuple[Tensor, list[Tensor]]:
        """One decoder unit: previous pose (B, 64) and stream states -> next pose and the new states. Each cell's
        input is its pose channels, then with `clock_inputs` the clock (B, 1), then with `code_inputs` its stream's
        code (`codes`)."""
        inputs = [pose.index_select(-1, getattr(self, f"in_{i}")) for i in range(len(self.cells))]
        if self.clock_inputs:
            if clock is None:
                raise ValueError("HierarchicalPoseDecoder.unit: a decoder with a clock needs the clock")
            inputs = [torch.cat([x, clock], -1) for x in inputs]
        if self.code_inputs:
            if codes is None:
                raise ValueError("HierarchicalPoseDecoder.unit: a decoder with code inputs needs the codes")
            inputs = [torch.cat([x, z], -1) for x, z in zip(inputs, codes, strict=True)]
        hidden = [cell(x, h) for cell, x, h in zip(self.cells, inputs, hidden, strict=True)]
        trunk_pieces, limb_out = [], []
        for s, h in zip(self.streams, hidden, strict=True):
            for limb in s:
                limb_h, trunk_h = self.act(self.branch[limb](h)).split(self.h1, dim=-1)
                limb_out.append(self.limb_out[limb](limb_h))
                trunk_pieces.append(trunk_h)
        delta = torch.cat([self.trunk_out(torch.cat(trunk_pieces, -1)), *limb_out], -1).index_select(-1, self.inverse)
        return pose + delta, hidden

    def clock(self, n_frames: int, frames: Tensor | None, like: Tensor) -> Tensor | None:
        """(n_frames, B, 1) the clock each frame's unit reads: k / T for frame k of a row of T frames (`frames`,
        (B,); None: every row n_frames long), so a row's clock does not depend on the rows batched with it.
        None without `clock_inputs`."""
        if not self.clock_inputs:
            return None
        b = like.shape[0]
        total = torch.full((b,), n_frames, dtype=like.dtype, device=like.device) if frames is None else frames
        k = torch.arange(n_frames, dtype=like.dtype, device=like.device)
        return (k[:, None] / total.to(like.dtype).clamp_min(1)[None, :]).unsqueeze(-1)

    def forward(self, codes: Codes, initial_pose: Tensor, n_frames: int, frames: Tensor | None = None) -> Tensor:
        """Codes, (B, 64) initial pose -> (B, n_frames, 64): frame t is the unit's output from frame t - 1
        (frame 0 from the initial pose); generated poses are fed back (no teacher forcing). `frames` (B,): each
        row's own length, which only a decoder with `clock_inputs` reads.

        `forward_loop` is the definition; `kinetext.kernels.fast_path` runs the same unit as batched products
        (kinetext/kernels/decoder.py) when this module has exactly the structure that kernel implements."""
        fast = kernels.fast_path(self, initial_pose)
        if fast is not None:
            return fast(codes, initial_pose, n_frames, self.clock(n_frames, frames, initial_pose))
        return self.forward_loop(codes, initial_pose, n_frames, frames)

    def forward_loop(self, codes: Codes, initial_pose: Tensor, n_frames: int, frames: Tensor | None = None) -> Tensor:
        """The straightforward decoder: `unit` (module by module) once per frame."""
        clock = self.clock(n_frames, frames, initial_pose)
        hidden = list(codes)
        pose = initial_pose
        out = []
        for k in range(n_frames):
            pose, hidden = self.unit(pose, hidden, codes, None if clock is None else clock[k])
            out.append(pose)
        return torch.stack(out, 1)


class StartPoseHead(nn.Module):
    """kinetext's start pose from the sentence (not the paper's): the concatenated codes -> a normalised first
    pose P_0, through one hidden layer. The decoder continues the motion its first pose implies (a running pose
    keeps running, a standing one stands); a start pose predicted from the sentence lets the sentence choose it."""

    def __init__(self, code_width: int, feature_dim: int, slope: float):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(code_width, code_width), nn.LeakyReLU(slope), nn.Linear(code_width, feature_dim)
        )

    def forward(self, codes: Codes) -> Tensor:
        return self.net(torch.cat(list(codes), -1))


class HierarchicalTwoStream(MotionTextModel):
    """The paper's model; `training_losses` implements the objective of 3.3 (and the ablations of 4.4)."""

    kind = "ours"

    def __init__(self, model: ModelConfig, loss: LossConfig):
        super().__init__(model.feature_dim)
        if model.text_dim < 1:
            raise ValueError("model.text_dim (K) must be set from the text encoder before building the model")
        parts = {k: [int(c) for c in v] for k, v in part_channels().items()}
        if sum(len(v) for v in parts.values()) != model.feature_dim:
            raise ValueError(f"part channels cover {sum(len(v) for v in parts.values())} of {model.feature_dim}")
        self.cfg = model
        self.loss_cfg = loss
        streams = stream_layout(model.two_stream)
        code_dim = model.h if model.two_stream else 2 * model.h
        self.code_dims = tuple(code_dim for _ in streams)
        self.pose_encoder = HierarchicalPoseEncoder(parts, streams, model.h1, model.h2, code_dim, model.leaky_slope)
        self.sentence_encoder = SentenceEncoder(
            model.text_dim, self.code_dims, model.lstm_layers, model.text_proj, model.leaky_slope
        )
        self.decoder = HierarchicalPoseDecoder(
            parts, streams, model.h1, model.h2, code_dim, model.leaky_slope, model.code_inputs, model.clock_inputs
        )
        self.start_head = (
            StartPoseHead(sum(self.code_dims), model.feature_dim, model.leaky_slope)
            if model.start_pose == "sentence"
            else None
        )
        self.discriminator = (
            PoseDiscriminator(model.feature_dim, model.disc_hidden, tuple(model.disc_mlp), model.leaky_slope)
            if model.adversarial and loss.lambda_g > 0
            else None
        )

    # ---- interface -----------------------------------------------------------------------------------------
    def encode_pose(self, features: Tensor, mask: Tensor) -> Codes:
        return self.pose_encoder(features, mask.sum(1))

    def encode_text(self, words: Tensor, lengths: Tensor) -> Codes:
        return self.sentence_encoder(words, lengths)

    def decode(self, codes: Codes, initial_pose: Tensor, n_frames: int, frames: Tensor | None = None) -> Tensor:
        return self.decoder(codes, initial_pose, n_frames, frames)

    def generate_from_text(
        self, words: Tensor, lengths: Tensor, n_frames: int, initial_pose: Tensor, frames: Tensor | None = None
    ) -> Tensor:
        return self.decoder(self.sentence_encoder(words, lengths), initial_pose, n_frames, frames)

    def start_pose(self, codes: Codes) -> Tensor | None:
        """(B, 64) normalised start poses predicted from (sentence) codes, or None without a start-pose head."""
        return None if self.start_head is None else self.start_head(codes)

    def discriminator_parameters(self) -> list[nn.Parameter]:
        return [] if self.discriminator is None else list(self.discriminator.parameters())

    # ---- objective -----------------------------------------------------------------------------------------
    def _d_frozen(self, poses: Tensor, lengths: Tensor) -> Tensor:
        """D applied with its parameters excluded from autograd: L_G's gradient reaches the generator only."""
        params = list(self.discriminator.parameters())
        flags = [p.requires_grad for p in params]
        for p in params:
            p.requires_grad_(False)
        try:
            return self.discriminator(poses, lengths)
        finally:
            for p, f in zip(params, flags, strict=True):
                p.requires_grad_(f)

    def _body_terms(self, out: dict[str, Tensor], preds: list[Tensor], x: Tensor, mask: Tensor) -> Tensor:
        """kinetext's body terms (bone, contact, accel) on the denormalised outputs of each decoder branch, summed
        over the branches as the trajectory term; adds them to `out`, returns their weighted sum."""
        lc = self.loss_cfg
        if lc.lambda_contact > 0 and self.feature_fps is None:
            raise ValueError("loss.lambda_contact needs the store's fps: call model.set_feature_stats first")
        if not self.feature_stats_set:
            raise ValueError("the body terms need the store's feature mean/std: call model.set_feature_stats first")
        target = self.denormalise(x)
        raws = [self.denormalise(p) for p in preds]
        s, beta = lc.body_scale_mm, lc.smooth_l1_beta
        total = torch.zeros((), dtype=x.dtype, device=x.device)
        if lc.lambda_bone > 0:
            out["bone"] = sum(bone_loss(r, target, mask, s, beta) for r in raws)
            total = total + lc.lambda_bone * out["bone"]
        if lc.lambda_contact > 0:
            out["contact"] = sum(contact_loss(r, target, mask, self.feature_fps, s, beta) for r in raws)
            total = total + lc.lambda_contact * out["contact"]
        if lc.lambda_accel > 0:
            out["accel"] = sum(dynamics_loss(r, target, mask, s, beta) for r in raws)
            total = total + lc.lambda_accel * out["accel"]
        return total

    def training_losses(self, batch: Batch) -> dict[str, Tensor]:
        lc = self.loss_cfg
        x, lengths, mask = batch.features, batch.lengths, batch.mask
        n_frames = x.shape[1]
        p0 = x[:, 0]
        stage = self.stage
        out: dict[str, Tensor] = {}
        if stage == "text":  # w/o JT second stage: the pose encoder is frozen, its codes are fixed targets
            with torch.no_grad():
                z_p = self.pose_encoder(x, lengths)
        else:
            z_p = self.pose_encoder(x, lengths)
        if stage != "pose":
            z_s = self.sentence_encoder(batch.words, batch.word_lengths)
            p0_s = p0  # the paper: both branches start from the true first pose
            if self.start_head is not None:  # kinetext: the sentence branch starts where generation starts
                p0_s = self.start_head(z_s)
                out["start"] = F.smooth_l1_loss(p0_s, p0, beta=lc.smooth_l1_beta)
            # the decoder runs "twice in each pass" (3.3) as one batched pass over [pose codes; sentence codes]
            both = self.decoder(
                tuple(torch.cat(pair) for pair in zip(z_p, z_s, strict=True)),
                torch.cat([p0, p0_s]),
                n_frames,
                torch.cat([lengths, lengths]),
            )
            p_hat_p, p_hat = both.split(x.shape[0])  # p_hat is the final output P^ = P^s
        else:
            p_hat_p = self.decoder(z_p, p0, n_frames, lengths)
            p_hat = p_hat_p  # no sentence branch in the pose-autoencoder stage: P^ = P^p
        rec_p = masked_smooth_l1(p_hat_p, x, mask, lc.smooth_l1_beta)
        out["rec_pose"] = rec_p
        total = rec_p
        if stage != "pose":
            rec_s = masked_smooth_l1(p_hat, x, mask, lc.smooth_l1_beta)
            out["rec_text"] = rec_s
            total = total + rec_s
            if lc.lambda_e > 0:
                out["embed"] = code_loss(z_p, z_s, lc.smooth_l1_beta)
                total = total + lc.lambda_e * out["embed"]
        if "start" in out and lc.lambda_start > 0:
            total = total + lc.lambda_start * out["start"]
        decoded = [p_hat_p] if stage == "pose" else [p_hat_p, p_hat]  # the branches kinetext's terms act on
        if lc.lambda_traj > 0:
            beta, scale = lc.smooth_l1_beta, lc.traj_scale_frames
            out["traj"] = sum(trajectory_loss(p, x, mask, TRAJECTORY, scale, beta) for p in decoded)
            total = total + lc.lambda_traj * out["traj"]
        if lc.lambda_extremes > 0:
            out["extremes"] = sum(extremes_loss(p, x, mask, lc.smooth_l1_beta) for p in decoded)
            total = total + lc.lambda_extremes * out["extremes"]
        if lc.lambda_window_extremes > 0:
            out["window_extremes"] = sum(
                windowed_extremes_loss(p, x, mask, lc.window_frames, lc.smooth_l1_beta) for p in decoded
            )
            total = total + lc.lambda_window_extremes * out["window_extremes"]
        if lc.lambda_bone > 0 or lc.lambda_contact > 0 or lc.lambda_accel > 0:
            total = total + self._body_terms(out, decoded, x, mask)
        out["rec"] = out["rec_pose"] + out.get("rec_text", torch.zeros_like(rec_p))
        if stage != "text":
            if lc.lambda_m > 0:
                z_hat = self.pose_encoder(p_hat, lengths)
                out["manifold"] = code_loss(z_hat, tuple(z.detach() for z in z_p), lc.smooth_l1_beta)
                total = total + lc.lambda_m * out["manifold"]
            if lc.lambda_v > 0:
                out["velocity"] = velocity_loss(p_hat, x, mask, lc.smooth_l1_beta)
                total = total + lc.lambda_v * out["velocity"]
            if self.discriminator is not None:
                d_real = self.discriminator(x, lengths)
                d_fake = self.discriminator(p_hat.detach(), lengths)
                out["d_loss"] = bce_logits(d_fake, 0.0) + bce_logits(d_real, 1.0)
                out["disc"] = lc.lambda_g * out["d_loss"]
                out["g_loss"] = bce_logits(self._d_frozen(p_hat, lengths), 1.0)
                total = total + lc.lambda_g * out["g_loss"]
        out["total"] = total
        return out


@register_model("ours")
def build(config: TrainConfig) -> HierarchicalTwoStream:
    return HierarchicalTwoStream(config.model, config.loss)
