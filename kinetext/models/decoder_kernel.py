"""The hierarchical two-stream decoder's unrolled recurrence as batched products, with a hand-written backward.

`HierarchicalPoseDecoder.forward_loop` (kinetext/models/hierarchical.py) is the reference: per frame, two GRU
cells, the limb branches (stream -> h2 -> 2 h1: limb | trunk), the limb and trunk output layers, and the residual
pose update, module by module (~80 operations per frame). Here the same unit runs as ~25 batched operations per
frame (both GRU cells as one batched step with zero-padded inputs, each branch layer as one `baddbmm` over the
limbs), which is what generation uses, and `DecoderSequence` adds the backward pass: every frame's gradients of
the gate / layer pre-activations are kept, and each weight gradient is one product over all frames instead of one
small product per frame (autograd's per-frame `[3C, B] x [B, C]` weight products ran at ~47 GFLOP/s here, one
`[3C, T B] x [T B, C]` product at ~124). Equal to `forward_loop` up to float32 rounding, gradients included
(tests/test_bptt.py; `gradcheck` in float64).

Weights are passed in the modules' own layouts, stacked (`DecoderWeights`), so gradients reach the modules.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor
from torch.nn import functional as F

from kinetext.models import native
from kinetext.models.bptt import gru_gate_grads, transposed


class DecoderWeights(NamedTuple):
    """The unit's parameters stacked per stream (S) / per limb (L); indices say which pose channels go where."""

    pose_idx: Tensor  # (S * I,) pose channel read by each padded GRU input (padding reads channel 0, weight 0)
    w_ih: Tensor  # (S, 3C, I) GRU input weights, zero-padded columns
    w_hh: Tensor  # (S, 3C, C)
    b_ih: Tensor  # (S, 3C)
    b_hh: Tensor  # (S, 3C)
    stream_of: Tensor  # (L,) the stream each limb branch reads
    w1: Tensor  # (L, h2, C) branch layer 1
    b1: Tensor  # (L, h2)
    w2: Tensor  # (L, 2 h1, h2) branch layer 2 (limb half | trunk half)
    b2: Tensor  # (L, 2 h1)
    w3: Tensor  # (L, P, h1) limb output layers, zero-padded rows to P channels
    b3: Tensor  # (L, P)
    wt: Tensor  # (n_trunk, L h1) trunk output layer
    bt: Tensor  # (n_trunk,)
    gather: Tensor  # (F,) column of [trunk | limb outputs padded to P each] that is each pose channel


def _leaky_grad(grad: Tensor, activated: Tensor, slope: float, out: Tensor) -> None:
    """d leaky_relu from its output (same sign as its input, slope > 0) into `out`: ATen's one-pass backward."""
    torch.ops.aten.leaky_relu_backward.grad_input(grad, activated, slope, True, grad_input=out)


def run_unit(
    wts: DecoderWeights, codes: Tensor, pose: Tensor, n_frames: int, slope: float, saved: dict[str, Tensor] | None
) -> Tensor:
    """(S, B, C) initial states, (B, F) initial pose -> (B, n_frames, F) poses. With `saved`, every frame's
    activations are stored in it for the backward pass (time on the second axis: (S or L, T, B, .))."""
    b, n_feat = pose.shape
    s_n, c3, i_max = wts.w_ih.shape
    c = c3 // 3
    n_limbs, h2, _ = wts.w1.shape
    h1 = wts.w2.shape[1] // 2
    ops = None if saved is None else native.for_training(pose)  # fused steps when training (saving)
    w_ih_t, w_hh_t, w1_t, w2_t, w3_t = (transposed(w, ops) for w in (wts.w_ih, wts.w_hh, wts.w1, wts.w2, wts.w3))
    wt_t = wts.wt.t().contiguous()
    b_ih, b_hh, b1, b2, b3 = (x.unsqueeze(1) for x in (wts.b_ih, wts.b_hh, wts.b1, wts.b2, wts.b3))
    out = pose.new_empty(b, n_frames, n_feat)
    if saved is not None:
        new = pose.new_empty
        saved.update(
            x=new(s_n, n_frames, b, i_max), h=new(s_n, n_frames + 1, b, c), rz=new(s_n, n_frames, b, 2 * c),
            n=new(s_n, n_frames, b, c), ghn=new(s_n, n_frames, b, c), a1=new(n_limbs, n_frames, b, h2),
            a2=new(n_limbs, n_frames, b, 2 * h1), tin=new(n_frames, b, n_limbs * h1),
        )  # fmt: skip
        saved["h"][:, 0] = codes
    hidden = codes
    # with `saved`, results go straight into its buffers: every frame's slabs as views, one call per buffer
    views = {} if saved is None else {name: v.unbind(0 if name == "tin" else 1) for name, v in saved.items()}

    def slot(name: str, k: int) -> Tensor | None:
        return views[name][k] if views else None

    for k in range(n_frames):
        x = pose.index_select(-1, wts.pose_idx).view(b, s_n, i_max).transpose(0, 1)
        if saved is not None:
            x = views["x"][k].copy_(x)
        if ops is not None:  # saving: the GRU step, biases included, in one pass (kinetext/models/gates.cpp)
            gi, gh = torch.bmm(x, w_ih_t), torch.bmm(hidden, w_hh_t)
            hidden, h_prev = views["h"][k + 1], hidden
            args = (views["rz"][k], views["n"][k], views["ghn"][k], hidden, 2)
            ops.gru_forward(gi, gh, wts.b_ih, wts.b_hh, h_prev, *args)
        else:
            gi = torch.baddbmm(b_ih, x, w_ih_t)
            gh = torch.baddbmm(b_hh, hidden, w_hh_t)
            rz = torch.sigmoid(gi[..., : 2 * c] + gh[..., : 2 * c], out=slot("rz", k))
            n = torch.tanh(torch.addcmul(gi[..., 2 * c :], rz[..., :c], gh[..., 2 * c :]), out=slot("n", k))
            hidden = torch.lerp(n, hidden, rz[..., c:], out=slot("h", k + 1))  # (1 - z) * n + z * h
            if saved is not None:
                views["ghn"][k].copy_(gh[..., 2 * c :])
        hl = hidden.index_select(0, wts.stream_of)
        a1 = F.leaky_relu_(torch.baddbmm(b1, hl, w1_t, out=slot("a1", k)), slope)
        a2 = F.leaky_relu_(torch.baddbmm(b2, a1, w2_t, out=slot("a2", k)), slope)  # (L, B, 2 h1): limb | trunk
        limb = torch.baddbmm(b3, a2[..., :h1], w3_t)  # (L, B, P)
        tin = a2[..., h1:].transpose(0, 1).reshape(b, n_limbs * h1)
        if saved is not None:
            tin = views["tin"][k].copy_(tin)
        trunk = torch.addmm(wts.bt, tin, wt_t)
        delta = torch.cat([trunk, limb.transpose(0, 1).reshape(b, -1)], -1).index_select(-1, wts.gather)
        pose = pose + delta
        out[:, k] = pose
    return out


_SAVED = ("x", "h", "rz", "n", "ghn", "a1", "a2", "tin")


class DecoderSequence(torch.autograd.Function):
    """`run_unit` with autograd: (codes (S, B, C), pose (B, F), n_frames, slope, *DecoderWeights) -> poses."""

    @staticmethod
    def forward(ctx, codes: Tensor, pose: Tensor, n_frames: int, slope: float, *weights: Tensor) -> Tensor:
        wts = DecoderWeights(*weights)
        saved: dict[str, Tensor] = {}
        out = run_unit(wts, codes, pose, n_frames, slope, saved)
        ctx.slope = slope
        ctx.save_for_backward(*weights, *(saved[k] for k in _SAVED))
        return out

    @staticmethod
    def backward(ctx, grad_out: Tensor):
        tensors = ctx.saved_tensors
        wts = DecoderWeights(*tensors[: len(DecoderWeights._fields)])
        sv = dict(zip(_SAVED, tensors[len(DecoderWeights._fields) :], strict=True))
        slope = ctx.slope
        s_n, t, b, i_max = sv["x"].shape
        c = wts.w_hh.shape[-1]
        n_limbs, h2, _ = wts.w1.shape
        h1 = wts.w2.shape[1] // 2
        p_max = wts.w3.shape[1]
        n_trunk = wts.wt.shape[0]
        n_feat = grad_out.shape[-1]
        new = grad_out.new_empty
        d_gh, d_an = new(s_n, t, b, 3 * c), new(s_n, t, b, c)  # hidden side [d_r, d_z, d_an r]; input side's n
        d_pre1, d_pre2 = new(n_limbs, t, b, h2), new(n_limbs, t, b, 2 * h1)
        d_limb, d_trunk = new(n_limbs, t, b, p_max), new(t, b, n_trunk)
        d_cat = grad_out.new_zeros(b, n_trunk + n_limbs * p_max)  # padding columns stay zero
        dp = grad_out.new_zeros(b, n_feat)  # gradient reaching the pose that frame k + 1 reads
        dh = grad_out.new_zeros(s_n, b, c)  # gradient reaching the state after frame k
        ops = native.for_training(grad_out)
        if ops is not None:  # the fused step's dh z, and the GRU bias gradients it sums
            dhz, sums = grad_out.new_empty(s_n, b, c), (grad_out.new_zeros(s_n, 3 * c), grad_out.new_zeros(s_n, c))
        # every frame's slabs as views, one call per buffer (indexing in the loop cost ~3 us a view)
        go_, trunk_ = grad_out.unbind(1), d_trunk.unbind(0)
        limb_, pre1_, pre2_, gh_, an_ = (v.unbind(1) for v in (d_limb, d_pre1, d_pre2, d_gh, d_an))
        a1_, a2_, rz_, n_, ghn_, h_ = (sv[name].unbind(1) for name in ("a1", "a2", "rz", "n", "ghn", "h"))
        for k in range(t - 1, -1, -1):
            g = go_[k] + dp  # d pose_{k+1}; pose_{k+1} = pose_k + delta_k
            d_cat.index_copy_(1, wts.gather, g)
            trunk_[k].copy_(d_cat[:, :n_trunk])
            limb_[k].copy_(d_cat[:, n_trunk:].view(b, n_limbs, p_max).transpose(0, 1))
            da2 = torch.cat(
                [torch.bmm(limb_[k], wts.w3), (trunk_[k] @ wts.wt).view(b, n_limbs, h1).transpose(0, 1)], -1
            )
            _leaky_grad(da2, a2_[k], slope, pre2_[k])
            _leaky_grad(torch.bmm(pre2_[k], wts.w2), a1_[k], slope, pre1_[k])
            dhl = torch.bmm(pre1_[k], wts.w1)  # (L, B, C)
            dh = dh.index_add(0, wts.stream_of, dhl)
            gk, dan = gh_[k], an_[k]
            if ops is not None:  # the GRU step backwards in one pass
                ops.gru_backward(dh, None, rz_[k], n_[k], ghn_[k], h_[k], gk, dan, dhz, 2, *sums)
                dh = torch.baddbmm(dhz, gk, wts.w_hh)
            else:
                z = rz_[k][..., c:]
                gru_gate_grads(
                    dh,
                    rz_[k][..., :c],
                    z,
                    n_[k],
                    ghn_[k],
                    h_[k],
                    (gk[..., :c], gk[..., c : 2 * c], gk[..., 2 * c :], dan),
                )
                dh = torch.baddbmm(dh * z, gk, wts.w_hh)
            dx = torch.baddbmm(torch.bmm(dan, wts.w_ih[:, 2 * c :]), gk[..., : 2 * c], wts.w_ih[:, : 2 * c])
            dx = dx.transpose(0, 1).reshape(b, s_n * i_max)
            dp = g.index_add(1, wts.pose_idx, dx)
        tb = t * b

        def flat(x: Tensor) -> Tensor:
            return x.reshape(x.shape[0], tb, x.shape[-1])

        def wgrad(g: Tensor, x: Tensor) -> Tensor:  # sum over frames and batch of g^T x, per stream / limb
            return torch.bmm(flat(g).transpose(1, 2), flat(x))

        def wgrad_narrow(g: Tensor, x: Tensor) -> Tensor:  # the same for narrow x (the GRU inputs, 46 wide):
            return torch.bmm(flat(x).transpose(1, 2), flat(g)).transpose(1, 2).contiguous()  # 1.6-1.8x faster

        h_new = sv["h"][:, 1:]
        d_rz = flat(d_gh)[..., : 2 * c]  # sliced after flattening: a strided view, not a copy
        b_hh, sum_an = sums if ops is not None else (flat(d_gh).sum(1), flat(d_an).sum(1))
        grads = DecoderWeights(
            pose_idx=None,
            w_ih=torch.cat([wgrad_narrow(d_rz, sv["x"]), wgrad_narrow(d_an, sv["x"])], 1),
            w_hh=wgrad(d_gh, sv["h"][:, :-1]),
            b_ih=torch.cat([b_hh[:, : 2 * c], sum_an], 1),  # the r, z blocks: the same sums
            b_hh=b_hh,
            stream_of=None,
            w1=torch.stack(
                [flat(d_pre1)[j].t() @ h_new[int(s)].reshape(tb, c) for j, s in enumerate(wts.stream_of.tolist())]
            ),
            b1=flat(d_pre1).sum(1),
            w2=wgrad(d_pre2, sv["a1"]),
            b2=flat(d_pre2).sum(1),
            w3=wgrad(d_limb, sv["a2"][..., :h1]),
            b3=flat(d_limb).sum(1),
            wt=d_trunk.reshape(tb, n_trunk).t() @ sv["tin"].reshape(tb, n_limbs * h1),
            bt=d_trunk.reshape(tb, n_trunk).sum(0),
            gather=None,
        )
        return (dh, dp, None, None, *grads)
