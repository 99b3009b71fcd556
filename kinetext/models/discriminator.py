"""The pose discriminator D of paper 3.3 (real vs generated pose sequences).

The paper does not give D's architecture; this follows the official code: a GRU over the (normalised) pose
sequence, its output at each sequence's last valid frame, then an MLP with LeakyReLU to one logit. It returns
logits (the sigmoid lives in the loss, `binary_cross_entropy_with_logits`, which is the same BCE, computed stably).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from kinetext import kernels


def last_valid(outputs: Tensor, lengths: Tensor) -> Tensor:
    """(B, T, H) recurrent outputs -> (B, H) at index lengths - 1 (causal, so padding never leaks in)."""
    idx = (lengths.to(outputs.device).long() - 1).clamp(min=0)
    return outputs[torch.arange(outputs.shape[0], device=outputs.device), idx]


class PoseDiscriminator(nn.Module):
    def __init__(self, feature_dim: int = 64, hidden: int = 64, mlp: tuple[int, ...] = (256, 128, 64), slope=0.2):
        super().__init__()
        self.gru = nn.GRU(feature_dim, hidden, batch_first=True)
        layers: list[nn.Module] = []
        width = hidden
        for w in mlp:
            layers += [nn.Linear(width, w), nn.LeakyReLU(slope)]
            width = w
        layers.append(nn.Linear(width, 1))
        self.mlp = nn.Sequential(*layers)

    def forward(self, poses: Tensor, lengths: Tensor) -> Tensor:
        """(B, T, 64) poses, (B,) lengths -> (B,) logits of 'real'."""
        fast = kernels.fast_path(self.gru, poses)  # training on CPU with the C++ gate steps only
        out = fast(poses) if fast is not None else self.gru(poses)[0]
        return self.mlp(last_valid(out, lengths)).squeeze(-1)
