"""The hierarchical two-stream decoder's unrolled recurrence as batched products, with a hand-written backward.

`HierarchicalPoseDecoder.forward_loop` (kinetext/models/hierarchical.py) is the definition: per frame, two GRU
cells, the limb branches (stream -> h2 -> 2 h1: limb | trunk), the limb and trunk output layers, and the residual
pose update, module by module (~80 operations per frame). Here the same unit runs as ~25 batched operations per
frame (both GRU cells as one batched step with zero-padded inputs, each branch layer as one `baddbmm` over the
limbs), which is what generation uses, and `DecoderSequence` adds the backward pass: every frame's gradients of
the gate / layer pre-activations are kept, and each weight gradient is one product over all frames instead of one
small product per frame (small products run far below the machine's matmul peak, one `[3C, T B] x [T B, C]`
product close to it: `benchmarks/bench_train.py --reference`, docs/benchmarks.md "Training step"). Equal to
`forward_loop` up to float32 rounding, gradients included (tests/test_bptt.py; `gradcheck` in float64).

Weights are passed in the modules' own layouts, stacked (`DecoderWeights`), so gradients reach the modules.
`mismatch` is the structural check that guards `decoder_weights`: the kernel implements exactly the unit of
`HierarchicalPoseDecoder.unit` (GRUCell streams of one width, each reading its pose channels, then the clock and its
code where the decoder's `clock_inputs` / `code_inputs` say so; per limb Linear, LeakyReLU, Linear, then LeakyReLU
of the same slope; limb and trunk output Linears; no other submodule, no hooks). A decoder built otherwise runs
module by module (`kinetext.kernels.fast_path`). A change to `unit`'s code alone is not seen here: the equality
tests (tests/test_fast_paths.py, tests/test_bptt.py) fail until the kernel follows it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import torch
from torch import Tensor, nn
from torch.nn import functional as F
from torch.nn.utils import parametrize

from kinetext.kernels.recurrent import gru_gate_grads, transposed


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
    weights: DecoderWeights,
    codes: Tensor,
    pose: Tensor,
    n_frames: int,
    slope: float,
    saved: dict[str, Tensor] | None,
    gate_kernels: object | None = None,
    code_bias: Tensor | None = None,
    clock: Tensor | None = None,
) -> Tensor:
    """(S, B, C) initial states, (B, F) initial pose -> (B, n_frames, F) poses. With `saved`, every frame's
    activations are stored in it for the backward pass (time on the second axis: (S or L, T, B, .)), and `gate_kernels`
    (the fused C++ gate steps, or None) runs the GRU steps. `code_bias` (S, B, 3C): a decoder with code inputs, the
    code columns of the GRU input weights times the codes; the same every frame, so added to the input gates once.
    `clock` (T, B, 1): a decoder with a clock, each frame's clock value, read as the GRU inputs' last column."""
    b, n_feat = pose.shape
    s_n, c3, i_max = weights.w_ih.shape
    i_pose = weights.pose_idx.numel() // s_n  # i_max - i_pose: the clock column, where there is one
    c = c3 // 3
    n_limbs, h2, _ = weights.w1.shape
    h1 = weights.w2.shape[1] // 2
    gate_kernels = None if saved is None else gate_kernels  # the fused steps write into `saved`
    w_ih_t, w_hh_t, w1_t, w2_t, w3_t = (
        transposed(w, gate_kernels) for w in (weights.w_ih, weights.w_hh, weights.w1, weights.w2, weights.w3)
    )
    wt_t = weights.wt.t().contiguous()
    b_ih, b_hh, b1, b2, b3 = (x.unsqueeze(1) for x in (weights.b_ih, weights.b_hh, weights.b1, weights.b2, weights.b3))
    if code_bias is not None:
        b_ih = b_ih + code_bias  # (S, B, 3C)
    out = pose.new_empty(b, n_frames, n_feat)
    if saved is not None:
        new = pose.new_empty
        saved.update(
            x=new(s_n, n_frames, b, i_max), h=new(s_n, n_frames + 1, b, c), rz=new(s_n, n_frames, b, 2 * c),
            n=new(s_n, n_frames, b, c), ghn=new(s_n, n_frames, b, c), a1=new(n_limbs, n_frames, b, h2),
            a2=new(n_limbs, n_frames, b, 2 * h1), trunk_in=new(n_frames, b, n_limbs * h1),
        )  # fmt: skip
        saved["h"][:, 0] = codes
    hidden = codes
    # with `saved`, results go straight into its buffers: every frame's slabs as views, one call per buffer
    views = {} if saved is None else {name: v.unbind(0 if name == "trunk_in" else 1) for name, v in saved.items()}

    def slot(name: str, k: int) -> Tensor | None:
        return views[name][k] if views else None

    for k in range(n_frames):
        x = pose.index_select(-1, weights.pose_idx).view(b, s_n, i_pose).transpose(0, 1)
        if clock is not None:
            x = torch.cat([x, clock[k].expand(s_n, b, 1)], -1)
        if saved is not None:
            x = views["x"][k].copy_(x)
        if gate_kernels is not None:  # saving: the GRU step, biases included, in one pass (kinetext/kernels/gates.cpp)
            gi = torch.bmm(x, w_ih_t) if code_bias is None else torch.baddbmm(code_bias, x, w_ih_t)
            gh = torch.bmm(hidden, w_hh_t)
            hidden, h_prev = views["h"][k + 1], hidden
            args = (views["rz"][k], views["n"][k], views["ghn"][k], hidden, 2)
            gate_kernels.gru_forward(gi, gh, weights.b_ih, weights.b_hh, h_prev, *args)
        else:
            gi = torch.baddbmm(b_ih, x, w_ih_t)
            gh = torch.baddbmm(b_hh, hidden, w_hh_t)
            rz = torch.sigmoid(gi[..., : 2 * c] + gh[..., : 2 * c], out=slot("rz", k))
            n = torch.tanh(torch.addcmul(gi[..., 2 * c :], rz[..., :c], gh[..., 2 * c :]), out=slot("n", k))
            hidden = torch.lerp(n, hidden, rz[..., c:], out=slot("h", k + 1))  # (1 - z) * n + z * h
            if saved is not None:
                views["ghn"][k].copy_(gh[..., 2 * c :])
        hl = hidden.index_select(0, weights.stream_of)
        a1 = F.leaky_relu_(torch.baddbmm(b1, hl, w1_t, out=slot("a1", k)), slope)
        a2 = F.leaky_relu_(torch.baddbmm(b2, a1, w2_t, out=slot("a2", k)), slope)  # (L, B, 2 h1): limb | trunk
        limb = torch.baddbmm(b3, a2[..., :h1], w3_t)  # (L, B, P)
        trunk_in = a2[..., h1:].transpose(0, 1).reshape(b, n_limbs * h1)
        if saved is not None:
            trunk_in = views["trunk_in"][k].copy_(trunk_in)
        trunk = torch.addmm(weights.bt, trunk_in, wt_t)
        delta = torch.cat([trunk, limb.transpose(0, 1).reshape(b, -1)], -1).index_select(-1, weights.gather)
        pose = pose + delta
        out[:, k] = pose
    return out


_SAVED = ("x", "h", "rz", "n", "ghn", "a1", "a2", "trunk_in")


class DecoderSequence(torch.autograd.Function):
    """`run_unit` with autograd: (codes (S, B, C), pose (B, F), code_bias (S, B, 3C) or None, clock (T, B, 1) or
    None, n_frames, slope, gate_kernels, *DecoderWeights) -> poses."""

    @staticmethod
    def forward(
        ctx,
        codes: Tensor,
        pose: Tensor,
        code_bias: Tensor | None,
        clock: Tensor | None,
        n_frames: int,
        slope: float,
        gate_kernels,
        *weight_tensors: Tensor,
    ) -> Tensor:
        weights = DecoderWeights(*weight_tensors)
        saved: dict[str, Tensor] = {}
        out = run_unit(weights, codes, pose, n_frames, slope, saved, gate_kernels, code_bias, clock)
        ctx.slope = slope
        ctx.gate_kernels = gate_kernels
        ctx.code_bias = code_bias is not None
        ctx.save_for_backward(*weight_tensors, *(saved[k] for k in _SAVED))
        return out

    @staticmethod
    def backward(ctx, grad_out: Tensor):
        tensors = ctx.saved_tensors
        weights = DecoderWeights(*tensors[: len(DecoderWeights._fields)])
        saved = dict(zip(_SAVED, tensors[len(DecoderWeights._fields) :], strict=True))
        slope = ctx.slope
        s_n, t, b, i_max = saved["x"].shape
        i_pose = weights.pose_idx.numel() // s_n  # the clock column (if any) gets no gradient: it is an input
        c = weights.w_hh.shape[-1]
        n_limbs, h2, _ = weights.w1.shape
        h1 = weights.w2.shape[1] // 2
        p_max = weights.w3.shape[1]
        n_trunk = weights.wt.shape[0]
        n_feat = grad_out.shape[-1]
        new = grad_out.new_empty
        d_gh, d_an = new(s_n, t, b, 3 * c), new(s_n, t, b, c)  # hidden side [d_r, d_z, d_an r]; input side's n
        d_pre1, d_pre2 = new(n_limbs, t, b, h2), new(n_limbs, t, b, 2 * h1)
        d_limb, d_trunk = new(n_limbs, t, b, p_max), new(t, b, n_trunk)
        d_cat = grad_out.new_zeros(b, n_trunk + n_limbs * p_max)  # padding columns stay zero
        dp = grad_out.new_zeros(b, n_feat)  # gradient reaching the pose that frame k + 1 reads
        dh = grad_out.new_zeros(s_n, b, c)  # gradient reaching the state after frame k
        gate_kernels = ctx.gate_kernels
        if gate_kernels is not None:  # the fused step's dh z, and the GRU bias gradients it sums
            dhz, sums = grad_out.new_empty(s_n, b, c), (grad_out.new_zeros(s_n, 3 * c), grad_out.new_zeros(s_n, c))
        # every frame's slabs as views, one call per buffer (Python indexing in the loop costs a call per view)
        grad_out_, trunk_ = grad_out.unbind(1), d_trunk.unbind(0)
        limb_, pre1_, pre2_, gh_, an_ = (v.unbind(1) for v in (d_limb, d_pre1, d_pre2, d_gh, d_an))
        a1_, a2_, rz_, n_, ghn_, h_ = (saved[name].unbind(1) for name in ("a1", "a2", "rz", "n", "ghn", "h"))
        for k in range(t - 1, -1, -1):
            g = grad_out_[k] + dp  # d pose_{k+1}; pose_{k+1} = pose_k + delta_k
            d_cat.index_copy_(1, weights.gather, g)
            trunk_[k].copy_(d_cat[:, :n_trunk])
            limb_[k].copy_(d_cat[:, n_trunk:].view(b, n_limbs, p_max).transpose(0, 1))
            da2 = torch.cat(
                [torch.bmm(limb_[k], weights.w3), (trunk_[k] @ weights.wt).view(b, n_limbs, h1).transpose(0, 1)], -1
            )
            _leaky_grad(da2, a2_[k], slope, pre2_[k])
            _leaky_grad(torch.bmm(pre2_[k], weights.w2), a1_[k], slope, pre1_[k])
            dhl = torch.bmm(pre1_[k], weights.w1)  # (L, B, C)
            dh = dh.index_add(0, weights.stream_of, dhl)
            gk, dan = gh_[k], an_[k]
            if gate_kernels is not None:  # the GRU step backwards in one pass
                gate_kernels.gru_backward(dh, None, rz_[k], n_[k], ghn_[k], h_[k], gk, dan, dhz, 2, *sums)
                dh = torch.baddbmm(dhz, gk, weights.w_hh)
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
                dh = torch.baddbmm(dh * z, gk, weights.w_hh)
            dx = torch.baddbmm(torch.bmm(dan, weights.w_ih[:, 2 * c :]), gk[..., : 2 * c], weights.w_ih[:, : 2 * c])
            dx = dx[..., :i_pose].transpose(0, 1).reshape(b, s_n * i_pose)
            dp = g.index_add(1, weights.pose_idx, dx)
        tb = t * b

        def flat(x: Tensor) -> Tensor:
            return x.reshape(x.shape[0], tb, x.shape[-1])

        def wgrad(g: Tensor, x: Tensor) -> Tensor:  # sum over frames and batch of g^T x, per stream / limb
            return torch.bmm(flat(g).transpose(1, 2), flat(x))

        def wgrad_narrow(g: Tensor, x: Tensor) -> Tensor:  # the same for narrow x (the GRU inputs, 46 wide):
            return torch.bmm(flat(x).transpose(1, 2), flat(g)).transpose(1, 2).contiguous()  # the narrow side outer

        h_new = saved["h"][:, 1:]
        d_rz = flat(d_gh)[..., : 2 * c]  # sliced after flattening: a strided view, not a copy
        b_hh, sum_an = sums if gate_kernels is not None else (flat(d_gh).sum(1), flat(d_an).sum(1))
        grads = DecoderWeights(
            pose_idx=None,
            w_ih=torch.cat([wgrad_narrow(d_rz, saved["x"]), wgrad_narrow(d_an, saved["x"])], 1),
            w_hh=wgrad(d_gh, saved["h"][:, :-1]),
            b_ih=torch.cat([b_hh[:, : 2 * c], sum_an], 1),  # the r, z blocks: the same sums
            b_hh=b_hh,
            stream_of=None,
            w1=torch.stack(
                [flat(d_pre1)[j].t() @ h_new[int(s)].reshape(tb, c) for j, s in enumerate(weights.stream_of.tolist())]
            ),
            b1=flat(d_pre1).sum(1),
            w2=wgrad(d_pre2, saved["a1"]),
            b2=flat(d_pre2).sum(1),
            w3=wgrad(d_limb, saved["a2"][..., :h1]),
            b3=flat(d_limb).sum(1),
            wt=d_trunk.reshape(tb, n_trunk).t() @ saved["trunk_in"].reshape(tb, n_limbs * h1),
            bt=d_trunk.reshape(tb, n_trunk).sum(0),
            gather=None,
        )
        # the code bias enters the input gates every frame: its gradient is theirs summed over frames
        d_code = torch.cat([d_gh[..., : 2 * c].sum(1), d_an.sum(1)], -1) if ctx.code_bias else None
        return (dh, dp, d_code, None, None, None, None, *grads)


def _clock_width(dec: nn.Module) -> int:
    """GRU input columns the clock takes: 1 where the decoder reads one, else 0."""
    return 1 if getattr(dec, "clock_inputs", False) else 0


def _exact(m: object, cls: type) -> bool:
    return type(m) is cls and not (m._forward_hooks or m._forward_pre_hooks or parametrize.is_parametrized(m))


def mismatch(dec: nn.Module) -> str | None:
    """Why `dec` is not the decoder unit this kernel implements, or None (see the module docstring)."""
    try:
        cells, branch, limb_out, trunk_out, act = dec.cells, dec.branch, dec.limb_out, dec.trunk_out, dec.act
        limbs, streams = list(dec.limbs), dec.streams
    except AttributeError as e:
        return f"not a hierarchical decoder ({e})"
    if not (_exact(dec, type(dec)) and _exact(cells, nn.ModuleList) and _exact(branch, nn.ModuleDict)):
        return "hooks or containers of other types"
    if len(cells) != len(streams) or not all(_exact(c, nn.GRUCell) and c.bias for c in cells):
        return "stream cells are not one nn.GRUCell (with biases) per stream"
    if len({c.hidden_size for c in cells}) != 1:
        return "stream cells of unequal widths"
    code_width = cells[0].hidden_size if getattr(dec, "code_inputs", False) else 0
    n_clock = _clock_width(dec)
    for i, cell in enumerate(cells):
        n_pose = len(getattr(dec, f"in_{i}", ()))
        if cell.input_size != n_pose + n_clock + code_width:
            return (
                f"stream cell {i} reads {cell.input_size} inputs, not {n_pose} pose channels + {n_clock} clock + "
                f"{code_width} code"
            )
    if not _exact(act, nn.LeakyReLU):
        return f"the unit's activation is {type(act).__name__}, not LeakyReLU"
    if list(branch.keys()) != limbs or list(limb_out.keys()) != limbs:
        return "limb branches / outputs do not follow the streams' limbs"
    for limb in limbs:
        seq = branch[limb]
        kinds = [type(m).__name__ for m in seq] if isinstance(seq, nn.Sequential) else [type(seq).__name__]
        if not _exact(seq, nn.Sequential) or kinds != ["Linear", "LeakyReLU", "Linear"]:
            return f"branch {limb!r} is {kinds}, not [Linear, LeakyReLU, Linear]"
        if not (_exact(seq[0], nn.Linear) and _exact(seq[1], nn.LeakyReLU) and _exact(seq[2], nn.Linear)):
            return f"branch {limb!r} holds subclasses or hooks"
        if seq[1].negative_slope != act.negative_slope:
            return f"branch {limb!r} slope {seq[1].negative_slope} differs from the unit's {act.negative_slope}"
        if seq[0].in_features != cells[0].hidden_size or seq[2].in_features != seq[0].out_features:
            return f"branch {limb!r} widths do not chain"
        if seq[0].bias is None or seq[2].bias is None or seq[2].out_features != 2 * dec.h1:
            return f"branch {limb!r} lacks biases or is not 2 h1 wide"
        if not _exact(limb_out[limb], nn.Linear) or limb_out[limb].bias is None:
            return f"limb output {limb!r} is not a Linear with bias"
    shapes = {(branch[limb][0].weight.shape, branch[limb][2].weight.shape) for limb in limbs}
    if len(shapes) != 1:
        return "limb branches of unequal widths"
    if not _exact(trunk_out, nn.Linear) or trunk_out.bias is None or trunk_out.in_features != len(limbs) * dec.h1:
        return "the trunk output is not a Linear with bias over every limb's trunk half"
    expected = {"", "cells", "branch", "act", "limb_out", "trunk_out"}
    expected |= {f"cells.{i}" for i in range(len(cells))}
    expected |= {f"branch.{limb}" for limb in limbs} | {f"limb_out.{limb}" for limb in limbs}
    expected |= {f"branch.{limb}.{j}" for limb in limbs for j in range(3)}
    extra = sorted({name for name, _ in dec.named_modules()} - expected)
    if extra:
        return f"submodules the kernel does not implement: {', '.join(extra)}"
    return None


def decoder_weights(dec: nn.Module) -> DecoderWeights:
    """The unit's parameters stacked per stream / limb, zero-padded to common widths (differentiable: built from
    the live parameters on every call, so it is never stale and gradients reach the modules). Only for a decoder
    that `mismatch` accepts."""
    reason = mismatch(dec)
    if reason is not None:
        raise ValueError(f"decoder_weights: {reason}")
    limbs = dec.limbs
    n_clock = _clock_width(dec)
    ins = [getattr(dec, f"in_{i}") for i in range(len(dec.streams))]
    i_max = max(len(ix) for ix in ins)
    pose_idx = torch.cat([F.pad(ix, (0, i_max - len(ix))) for ix in ins])  # padding reads channel 0 x weight 0
    p_sizes = [len(dec.parts[limb]) for limb in limbs]
    p_max = max(p_sizes)
    n_trunk = len(dec.parts["trunk"])
    cols = list(range(n_trunk)) + [n_trunk + j * p_max + k for j, n in enumerate(p_sizes) for k in range(n)]
    stream_of = [i for i, s in enumerate(dec.streams) for _ in s]
    first = [dec.branch[limb][0] for limb in limbs]
    second = [dec.branch[limb][2] for limb in limbs]
    out = [dec.limb_out[limb] for limb in limbs]
    return DecoderWeights(
        pose_idx=pose_idx,
        w_ih=torch.stack(  # pose columns zero-padded to i_max, then the clock's column where there is one
            [
                torch.cat(
                    [
                        F.pad(cell.weight_ih[:, : len(ix)], (0, i_max - len(ix))),
                        cell.weight_ih[:, len(ix) : len(ix) + n_clock],
                    ],
                    1,
                )
                for cell, ix in zip(dec.cells, ins, strict=True)
            ]
        ),
        w_hh=torch.stack([cell.weight_hh for cell in dec.cells]),
        b_ih=torch.stack([cell.bias_ih for cell in dec.cells]),
        b_hh=torch.stack([cell.bias_hh for cell in dec.cells]),
        stream_of=torch.tensor(stream_of, dtype=torch.long, device=pose_idx.device),
        w1=torch.stack([m.weight for m in first]),
        b1=torch.stack([m.bias for m in first]),
        w2=torch.stack([m.weight for m in second]),
        b2=torch.stack([m.bias for m in second]),
        w3=torch.stack([F.pad(m.weight, (0, 0, 0, p_max - m.out_features)) for m in out]),
        b3=torch.stack([F.pad(m.bias, (0, p_max - m.out_features)) for m in out]),
        wt=dec.trunk_out.weight,
        bt=dec.trunk_out.bias,
        gather=torch.tensor(cols, device=pose_idx.device)[dec.inverse],
    )


def code_weights(dec: nn.Module) -> Tensor | None:
    """(S, 3C, C) the GRU input weights' code columns of a decoder with code inputs (live parameters), else None."""
    if not dec.code_inputs:
        return None
    skip = [len(getattr(dec, f"in_{i}")) + _clock_width(dec) for i in range(len(dec.cells))]
    return torch.stack([cell.weight_ih[:, n:] for n, cell in zip(skip, dec.cells, strict=True)])


def path(dec: nn.Module, gate_kernels: object | None, training: bool) -> Callable:
    """The kernel for a decoder `mismatch` accepted: `f(codes, initial_pose, n_frames, clock=None)` -> (B, n_frames, F);
    with autograd `DecoderSequence` (`gate_kernels`: the fused gate steps or None), without it the batched unit in the
    initial pose's dtype (~25 operations per frame instead of ~80)."""
    slope = float(dec.act.negative_slope)

    def code_bias(codes: Tensor) -> Tensor | None:  # (S, B, C) -> (S, B, 3C): autograd carries it to codes / weights
        w = code_weights(dec)
        return None if w is None else torch.bmm(codes, w.to(codes.dtype).transpose(1, 2))

    def train(codes, initial_pose: Tensor, n_frames: int, clock: Tensor | None = None) -> Tensor:
        weights = decoder_weights(dec)
        stacked = torch.stack(list(codes))
        return DecoderSequence.apply(
            stacked, initial_pose, code_bias(stacked), clock, n_frames, slope, gate_kernels, *weights
        )

    @torch.no_grad()
    def infer(codes, initial_pose: Tensor, n_frames: int, clock: Tensor | None = None) -> Tensor:
        dtype = initial_pose.dtype
        weights = DecoderWeights(*(w.to(dtype) if w.is_floating_point() else w for w in decoder_weights(dec)))
        stacked = torch.stack(list(codes)).to(dtype)
        clock = None if clock is None else clock.to(dtype)
        return run_unit(weights, stacked, initial_pose, n_frames, slope, None, None, code_bias(stacked), clock)

    return train if training else infer
