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


def extremes_loss(pred: Tensor, target: Tensor, mask: Tensor, beta: float = 1.0) -> Tensor:
    """kinetext's extremes term (not the paper's): smooth-l1 between the per-sequence maximum and minimum over the
    valid frames of every channel of prediction and target. It does not care when an extreme happens, so a jump's
    peak, a sit's lowest root or a wave's reach is rewarded wherever the decoder puts it, where the per-frame L_R
    rewards the average over the clips' different timings: no jump at all (docs/model.md "Brief events")."""
    m = mask.unsqueeze(-1)
    hi_p, hi_t = (v.masked_fill(~m, float("-inf")).amax(dim=1) for v in (pred, target))
    lo_p, lo_t = (v.masked_fill(~m, float("inf")).amin(dim=1) for v in (pred, target))
    valid = mask.any(dim=1).to(pred.dtype).unsqueeze(-1)  # a sequence with no valid frame contributes nothing
    err = F.smooth_l1_loss(
        torch.cat([hi_p, lo_p], -1).nan_to_num(0.0, 0.0, 0.0),
        torch.cat([hi_t, lo_t], -1).nan_to_num(0.0, 0.0, 0.0),
        reduction="none",
        beta=beta,
    )
    return (err * valid).sum() / (valid.sum() * err.shape[-1]).clamp(min=1.0)


def windowed_extremes_loss(pred: Tensor, target: Tensor, mask: Tensor, frames: int, beta: float = 1.0) -> Tensor:
    """kinetext's windowed extremes term (not the paper's): smooth-l1 between the running maximum and the running
    minimum over `frames` (odd) frames centred on each valid frame, of every channel of prediction and target.
    A peak within frames // 2 of the target's costs less than no peak (which costs over the whole window), where
    the per-frame L_R prefers no peak to one a frame early or late: at 12.5 Hz a jump is airborne 1-3 frames."""
    m = mask.unsqueeze(-1)

    def running(v: Tensor) -> Tensor:  # (B, T, C) -> (B, T, 2C): running max | running min over the window
        x = torch.cat([v, -v], -1).masked_fill(~m, float("-inf")).transpose(1, 2)
        pooled = F.max_pool1d(x, frames, stride=1, padding=frames // 2).transpose(1, 2)
        hi, neg_lo = pooled.chunk(2, -1)
        return torch.cat([hi, -neg_lo], -1).masked_fill(~m, 0.0)  # a valid frame's window holds a valid frame

    return masked_smooth_l1(running(pred), running(target), mask, beta)


# ---- kinetext's body terms (not the paper's): on denormalised features, in mm ---------------------------------
# Features here are *raw* (B, T, 64): the store's units (mm, mm per frame, rad per frame), see
# kinetext.motion.representation. Every quantity is measured in mm and divided by `scale_mm` before smooth-l1, so
# beta = 1 switches from quadratic to linear at `scale_mm` mm.


def _rotate_y(v: Tensor, angle: Tensor) -> Tensor:
    """Rotate (..., 3) vectors about +y by `angle` (broadcast over the last axis), as representation._rotate_y."""
    c, s = torch.cos(angle), torch.sin(angle)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return torch.stack([c * x + s * z, y, -s * x + c * z], dim=-1)


def local_joints(raw: Tensor) -> Tensor:
    """(B, T, 64) raw features -> (B, T, 21, 3) joints in each frame's own heading frame, root x/z at the origin
    (joint 0 = (0, root height, 0)): a rigid motion of the world pose, so bone lengths are the world's."""
    zero = torch.zeros_like(raw[..., 0])
    root = torch.stack([zero, raw[..., 0], zero], dim=-1)
    rest = raw[..., 1:61].unflatten(-1, (20, 3))
    return torch.cat([root.unsqueeze(-2), rest], dim=-2)


def world_steps(raw: Tensor, joints: Tensor | None = None) -> Tensor:
    """(B, T, 64) raw features -> (B, T-1, 21, 3) world displacement of every joint from frame t to t+1, expressed
    in frame t's heading frame (the world step rotated by -heading_t: same length, heading-invariant).

    One step of the root integration of `representation.trajectory`: with l_t the local joints, v_t = (vx, 0, vz)
    the root's local velocity and r_t the rotational velocity, x_{t+1} - x_t = R(h_t) (R(r_t) l_{t+1} + v_t - l_t).
    No running sum, so no drift: a foot planted in the world has a zero step whatever the root does."""
    j = local_joints(raw) if joints is None else joints
    r = raw[:, :-1, 63].unsqueeze(-1)  # (B, T-1, 1) broadcast over joints
    v = torch.stack([raw[:, :-1, 61], torch.zeros_like(raw[:, :-1, 61]), raw[:, :-1, 62]], dim=-1).unsqueeze(-2)
    return _rotate_y(j[:, 1:], r) + v - j[:, :-1]


def _bone_lengths(joints: Tensor) -> Tensor:
    from kinetext.skeleton import PARENTS

    child = list(range(1, len(PARENTS)))
    parent = list(PARENTS[1:])
    d = joints[..., child, :] - joints[..., parent, :]
    return torch.sqrt((d * d).sum(-1) + 1e-6)  # eps: differentiable at a zero-length bone


def bone_loss(pred_raw: Tensor, target_raw: Tensor, mask: Tensor, scale_mm: float, beta: float = 1.0) -> Tensor:
    """kinetext's bone-length term: smooth-l1 between every frame's 20 bone lengths of the prediction and of the
    ground truth's same frame (mm / scale_mm), over valid frames. The target is the clip's own bones (its performer,
    and the blend of two performers in the composed clips), not one fixed body: the fixed body is the post-fit's
    job (kinetext.motion.fit), and a fixed target would fight L_R on every performer of another size."""
    lp = _bone_lengths(local_joints(pred_raw)) / scale_mm
    lt = _bone_lengths(local_joints(target_raw)) / scale_mm
    return masked_smooth_l1(lp, lt, mask, beta)


def gt_contacts(target_raw: Tensor, fps: float, steps: Tensor | None = None) -> Tensor:
    """(B, T, 64) raw ground truth -> (B, T-1, 4) bool contacts of the foot joints (LA, LF, RA, RF) over each step
    t -> t+1: `kinetext.motion.contacts.foot_contacts` (low at t, slower than its speed limit over the step), so
    the store's contact channels on every step but the last frame's."""
    from kinetext.motion.contacts import CONTACT_JOINTS, ContactConfig

    cfg = ContactConfig()
    feet = list(CONTACT_JOINTS)
    d = (world_steps(target_raw) if steps is None else steps)[:, :, feet]
    speed = torch.sqrt((d * d).sum(-1)) * fps
    limit = torch.tensor([cfg.ankle_height_mm, cfg.toe_height_mm] * 2, dtype=target_raw.dtype, device=d.device)
    height = local_joints(target_raw)[:, :-1, feet, 1]
    return (height < limit) & (speed < cfg.max_speed_mm_s)


def contact_loss(
    pred_raw: Tensor, target_raw: Tensor, mask: Tensor, fps: float, scale_mm: float, beta: float = 1.0
) -> Tensor:
    """kinetext's foot-contact term: over the steps where the ground truth's foot joint is in contact
    (`gt_contacts`), smooth-l1 of how much faster the predicted foot slides horizontally *in the world* than the
    ground truth's (relu(|step_xz pred| - |step_xz true|), mm per frame / scale_mm; steps from `world_steps`, i.e.
    the root trajectory integrated over the step). Zero for the ground truth; mean over contact steps."""
    from kinetext.motion.contacts import CONTACT_JOINTS

    feet = list(CONTACT_JOINTS)
    ts = world_steps(target_raw)
    contact = gt_contacts(target_raw, fps, ts) & (mask[:, 1:] & mask[:, :-1]).unsqueeze(-1)
    dp = world_steps(pred_raw)[:, :, feet][..., [0, 2]]
    dt = ts[:, :, feet][..., [0, 2]]
    sp = torch.sqrt((dp * dp).sum(-1) + 1e-6)
    st = torch.sqrt((dt * dt).sum(-1) + 1e-6)
    excess = torch.relu(sp - st) / scale_mm
    err = F.smooth_l1_loss(excess, torch.zeros_like(excess), reduction="none", beta=beta)
    c = contact.to(err.dtype)
    return (err * c).sum() / c.sum().clamp(min=1.0)


def dynamics_loss(pred_raw: Tensor, target_raw: Tensor, mask: Tensor, scale_mm: float, beta: float = 1.0) -> Tensor:
    """kinetext's velocity/acceleration term: smooth-l1 between the world velocity (first difference, mm per frame)
    and the world acceleration (second difference, mm per frame²) of all 21 joints of prediction and ground truth
    (/ scale_mm), each expressed in its own frame t's heading (heading-invariant, as the representation), over
    pairs / triples of valid frames; the sum of the two means. Unlike L_V (z-normalised local channels), it sees
    the joints as they move in the world, the root trajectory included."""
    sp, st = world_steps(pred_raw), world_steps(target_raw)  # (B, T-1, 21, 3)
    pair = mask[:, 1:] & mask[:, :-1]
    vel = masked_smooth_l1(sp.flatten(-2) / scale_mm, st.flatten(-2) / scale_mm, pair, beta)
    if sp.shape[1] < 2:
        return vel
    # x_{t+2} - 2 x_{t+1} + x_t in frame t: R(r_t) step_{t+1} - step_t
    rp, rt = pred_raw[:, :-2, 63].unsqueeze(-1), target_raw[:, :-2, 63].unsqueeze(-1)
    ap = _rotate_y(sp[:, 1:], rp) - sp[:, :-1]
    at = _rotate_y(st[:, 1:], rt) - st[:, :-1]
    acc = masked_smooth_l1(ap.flatten(-2) / scale_mm, at.flatten(-2) / scale_mm, pair[:, 1:] & pair[:, :-1], beta)
    return vel + acc
