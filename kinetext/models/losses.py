"""The loss terms of paper 3.3, on z-normalised features, with padding masked out.

Smooth-l1 is the paper's distance (`torch.nn.functional.smooth_l1_loss`, beta in normalised units); the
adversarial terms are binary cross-entropy on D's logits. Every mean is over valid (unpadded) elements only.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def masked_smooth_l1(pred: Tensor, target: Tensor, mask: Tensor, beta: float = 1.0) -> Tensor:
    """Mean smooth-l1 over the valid frames: pred/target (B, T, C), mask (B, T) bool."""
    err = F.smooth_l1_loss(pred, target, reduction="none", beta=beta)
    m = mask.to(err.dtype).unsqueeze(-1)
    return (err * m).sum() / (m.sum() * err.shape[-1]).clamp(min=1.0)


def velocity_loss(pred: Tensor, target: Tensor, mask: Tensor, beta: float = 1.0) -> Tensor:
    """L_V: smooth-l1 between P_vel(t) = P(t+1) - P(t) of prediction and target, over pairs of valid frames."""
    pv = pred[:, 1:] - pred[:, :-1]
    tv = target[:, 1:] - target[:, :-1]
    return masked_smooth_l1(pv, tv, mask[:, 1:] & mask[:, :-1], beta)


def code_loss(a: tuple[Tensor, ...], b: tuple[Tensor, ...], beta: float = 1.0) -> Tensor:
    """Sum over streams of the mean smooth-l1 between paired codes (L_E and L_M); stream i pairs with stream i."""
    if len(a) != len(b):
        raise ValueError(f"code tuples differ in length: {len(a)} vs {len(b)}")
    return sum(F.smooth_l1_loss(x, y, beta=beta) for x, y in zip(a, b, strict=True))


def bce_logits(logits: Tensor, target: float) -> Tensor:
    return F.binary_cross_entropy_with_logits(logits, torch.full_like(logits, target))


def trajectory_loss(
    pred: Tensor, target: Tensor, mask: Tensor, channels: slice, scale_frames: float, beta: float = 1.0
):
    """kinetext's integrated-trajectory term (not the paper's): smooth-l1 between running sums over time of the
    trajectory channels (padding zeroed first), divided by `scale_frames`. On z-normalised channels the running
    sums' difference is the integrated heading / travel error in units of the channels' std, so a turn that is
    halved costs in proportion to the missing angle, where the per-frame L_R barely sees it."""
    m = mask.to(pred.dtype).unsqueeze(-1)
    p = torch.cumsum(pred[..., channels] * m, dim=1) / scale_frames
    t = torch.cumsum(target[..., channels] * m, dim=1) / scale_frames
    return masked_smooth_l1(p, t, mask, beta)
