"""Training kernels with hand-written backpropagation through time (CPU): GRU and LSTM over a known input sequence.

Why by hand: with autograd, a recurrence computes its weight gradients as one small product per time step
(`[3C, B] x [B, C]`, from a transposed view, far below the matmul peak) plus an accumulation per step. These
Functions keep every step's gate gradients and compute each weight gradient as one large product over all steps
(close to the peak), and the input projections of all steps as one product (`benchmarks/bench_train.py
--reference` compares the step with autograd's; docs/benchmarks.md, "Training step"). No library offers this
for CPU training (cuDNN does it on GPUs).

Each Function takes S independent recurrences of equal shapes at once (the two streams of the pose encoder are one
call: every product is a batched `bmm` over S). Gate layouts are PyTorch's (`nn.GRU`: r, z, n; `nn.LSTM`: i, f,
g, o), so the weights are the modules' own parameters, stacked. Results equal `nn.GRU` / `nn.LSTM` up to float32
rounding (tests/test_bptt.py, gradients included, and `gradcheck` in float64). Each Function's last argument
`gate_kernels` is the fused C++ gate steps (kinetext/kernels/native.py) or None (the same steps as PyTorch operations).

`lstm_inference` is the LSTM without autograd (generation); `mismatch` / `path` are what `kinetext.kernels.
fast_path` asks.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor, nn
from torch.nn.utils import parametrize


def transposed(w: Tensor, gate_kernels: object | None = None) -> Tensor:
    """(S, O, I) -> contiguous (S, I, O): products read a contiguous weight faster than a transposed view. With
    the fused kernels (`gate_kernels`, kinetext/kernels/native.py) a blocked copy; else one ATen 2-D copy per slab,
    which ATen copies in cache blocks, where it copies a transposed 3-D batch element by element (both timed inside
    the step by `benchmarks/bench_train.py`)."""
    out = w.new_empty(w.shape[0], w.shape[2], w.shape[1])
    if gate_kernels is not None and w.is_contiguous():
        gate_kernels.transpose_into(w, out)
        return out
    for s in range(w.shape[0]):
        out[s].copy_(w[s].t())
    return out


def _over_steps(x: Tensor) -> Tensor:
    """(S, T, F, B) -> (S, F, T * B): the layout of one weight-gradient product over all steps."""
    s, t, f, b = x.shape
    return x.transpose(1, 2).reshape(s, f, t * b)


def _unit_stride(x: Tensor) -> Tensor:
    """`x` itself if its last dimension is contiguous (what the fused steps read), else a contiguous copy."""
    return x if x.stride(-1) == 1 else x.contiguous()


def gru_gate_grads(dh: Tensor, r: Tensor, z: Tensor, n: Tensor, ghn: Tensor, h_prev: Tensor, out: tuple) -> None:
    """One GRU step backwards: from d h' and the step's r, z, n, (W_hn h + b_hn) and h, the gate pre-activation
    gradients, written into `out` = (d_r, d_z, d_n hidden side = d_an r, d_an input side)."""
    d_r, d_z, d_ghn, d_an = out
    torch.mul(dh * (1 - z), 1 - n * n, out=d_an)
    torch.mul(d_an * ghn, r * (1 - r), out=d_r)
    torch.mul(dh * (h_prev - n), z * (1 - z), out=d_z)
    torch.mul(d_an, r, out=d_ghn)


class GRUSequence(torch.autograd.Function):
    """S GRUs from zero initial states: inputs (S, T, I, B) -> every step's state (S, T, C, B).

    Batch innermost because the per-step products are then `W (3C, C) @ h (C, B)`, which MKL runs faster at
    small B than `h (B, C) @ W^T` (the step's share of the peak: `benchmarks/bench_train.py`, docs/benchmarks.md
    "Training step"); steps outermost so that each step reads and writes contiguous slabs."""

    @staticmethod
    def forward(ctx, x: Tensor, w_ih: Tensor, w_hh: Tensor, b_ih: Tensor, b_hh: Tensor, gate_kernels=None) -> Tensor:
        s, t, i, b = x.shape
        c = w_hh.shape[-1]
        ctx.gate_kernels = gate_kernels
        # the input-side products step-major, one product per step against the stream's W_ih (which stays in
        # cache: as fast as one product over all steps), so that the fused step, which adds the biases itself,
        # reads contiguous slabs rather than rows 4 KB apart (a cache line per row)
        gi = x.new_empty(s, t, 3 * c, b)
        for j in range(s):
            torch.bmm(w_ih[j].expand(t, 3 * c, i), x[j], out=gi[j])
        if gate_kernels is None:
            gi += b_ih.view(s, 1, 3 * c, 1)
        hs = x.new_empty(s, t + 1, c, b)  # hs[:, 0] = h_0 = 0, hs[:, k + 1] = the state after step k
        hs[:, 0] = 0
        rz_all = x.new_empty(s, t, 2 * c, b)
        n_all = x.new_empty(s, t, c, b)
        ghn_all = x.new_empty(s, t, c, b)
        b_hh_col = b_hh.unsqueeze(2)
        # every step's slabs as views, made in one call each (Python indexing in the loop costs a call per view)
        gi_, hs_, rz_, n_, ghn_ = (a.unbind(1) for a in (gi, hs, rz_all, n_all, ghn_all))
        for k in range(t):
            if gate_kernels is not None:  # the lines below in one pass (kinetext/kernels/gates.cpp)
                gh = torch.bmm(w_hh, hs_[k])
                gate_kernels.gru_forward(gi_[k], gh, b_ih, b_hh, hs_[k], rz_[k], n_[k], ghn_[k], hs_[k + 1], 1)
                continue
            gh = torch.baddbmm(b_hh_col, w_hh, hs_[k])
            rz = rz_[k]
            torch.sigmoid_(torch.add(gi_[k][:, : 2 * c], gh[:, : 2 * c], out=rz))
            ghn_[k].copy_(gh[:, 2 * c :])
            torch.tanh_(torch.addcmul(gi_[k][:, 2 * c :], rz[:, :c], gh[:, 2 * c :], out=n_[k]))
            torch.lerp(n_[k], hs_[k], rz[:, c:], out=hs_[k + 1])  # (1 - z) n + z h
        ctx.save_for_backward(x, w_ih, w_hh, hs, rz_all, n_all, ghn_all)
        return hs[:, 1:]

    @staticmethod
    def backward(ctx, grad_out: Tensor):
        x, w_ih, w_hh, hs, rz_all, n_all, ghn_all = ctx.saved_tensors
        s, t, i, b = x.shape
        c = w_hh.shape[-1]
        gate_kernels = ctx.gate_kernels
        w_hh_t = transposed(w_hh, gate_kernels)  # (S, C, 3C): dh = W^T dg as a plain product
        # d_gh = d(gate pre-activations, hidden side) = [d_r, d_z, d_an * r]; the input side differs only in its
        # last block (d_an), kept apart: no per-step copy, a third less gradient memory
        d_gh = hs.new_empty(s, t, 3 * c, b)
        d_an = hs.new_empty(s, t, c, b)
        carry = hs.new_zeros(s, c, b)
        sums = None
        if gate_kernels is not None:  # the fused step also sums the bias gradients
            grad_out, dhz, sums = (
                _unit_stride(grad_out),
                hs.new_empty(s, c, b),
                (hs.new_zeros(s, 3 * c), hs.new_zeros(s, c)),
            )
        grad_out_, hs_, rz_, n_, ghn_, dg_, dan_ = (
            a.unbind(1) for a in (grad_out, hs, rz_all, n_all, ghn_all, d_gh, d_an)
        )
        for k in range(t - 1, -1, -1):
            if gate_kernels is not None:  # the lines below in one pass
                gate_kernels.gru_backward(
                    grad_out_[k], carry, rz_[k], n_[k], ghn_[k], hs_[k], dg_[k], dan_[k], dhz, 1, *sums
                )
                carry = torch.baddbmm(dhz, w_hh_t, dg_[k])
                continue
            dh = grad_out_[k] + carry
            z, g = rz_[k][:, c:], dg_[k]
            gru_gate_grads(
                dh, rz_[k][:, :c], z, n_[k], ghn_[k], hs_[k], (g[:, :c], g[:, c : 2 * c], g[:, 2 * c :], dan_[k])
            )
            carry = torch.baddbmm(dh * z, w_hh_t, g)
        d_gh_flat, d_an_flat = _over_steps(d_gh), _over_steps(d_an)
        d_rz_flat = d_gh_flat[:, : 2 * c]  # = the input side's r and z blocks
        grad_x = None
        if ctx.needs_input_grad[0]:
            w_t = w_ih.transpose(1, 2)
            gx = torch.bmm(w_t[:, :, : 2 * c], d_rz_flat).baddbmm_(w_t[:, :, 2 * c :], d_an_flat)
            grad_x = gx.view(s, i, t, b).transpose(1, 2)  # (S, T, I, B) as a view: its consumers read any strides
        x_t = _over_steps(x).transpose(1, 2)
        grad_w_ih = torch.cat([torch.bmm(d_rz_flat, x_t), torch.bmm(d_an_flat, x_t)], 1)
        grad_w_hh = torch.bmm(d_gh_flat, _over_steps(hs[:, :-1]).transpose(1, 2))
        grad_b_hh, sum_an = sums if sums is not None else (d_gh_flat.sum(2), d_an_flat.sum(2))
        grad_b_ih = torch.cat([grad_b_hh[:, : 2 * c], sum_an], 1)  # r, z blocks: the same sums
        return grad_x, grad_w_ih, grad_w_hh, grad_b_ih, grad_b_hh, None


class LSTMSequence(torch.autograd.Function):
    """S LSTMs from zero initial states, laid out like `GRUSequence`: (S, T, I, B) -> (S, T, C, B)."""

    @staticmethod
    def forward(ctx, x: Tensor, w_ih: Tensor, w_hh: Tensor, b_ih: Tensor, b_hh: Tensor, gate_kernels=None) -> Tensor:
        s, t, i, b = x.shape
        c = w_hh.shape[-1]
        bias = (b_ih + b_hh).unsqueeze(2)
        ctx.gate_kernels = gate_kernels
        gi = torch.baddbmm(bias, w_ih, _over_steps(x)).view(s, 4 * c, t, b).transpose(1, 2)  # (S, T, 4C, B)
        # the fused step reads gi in place and writes the activated gates; the operations below activate in place
        gates = x.new_empty(s, t, 4 * c, b) if gate_kernels is not None else gi.contiguous()
        hs = x.new_empty(s, t + 1, c, b)
        hs[:, 0] = 0
        cs = x.new_empty(s, t + 1, c, b)
        cs[:, 0] = 0
        gi_, a_, hs_, cs_ = (v.unbind(1) for v in (gi, gates, hs, cs))
        for k in range(t):
            a = a_[k]
            if gate_kernels is not None:  # the lines below in one pass
                gate_kernels.lstm_forward(gi_[k], torch.bmm(w_hh, hs_[k]), cs_[k], a, cs_[k + 1], hs_[k + 1], 1)
                continue
            a.baddbmm_(w_hh, hs_[k])
            torch.sigmoid_(a[:, : 2 * c])
            torch.tanh_(a[:, 2 * c : 3 * c])
            torch.sigmoid_(a[:, 3 * c :])
            torch.addcmul(a[:, c : 2 * c] * cs_[k], a[:, :c], a[:, 2 * c : 3 * c], out=cs_[k + 1])
            torch.mul(a[:, 3 * c :], torch.tanh(cs_[k + 1]), out=hs_[k + 1])
        ctx.save_for_backward(x, w_ih, w_hh, hs, cs, gates)
        return hs[:, 1:]

    @staticmethod
    def backward(ctx, grad_out: Tensor):
        x, w_ih, w_hh, hs, cs, gates = ctx.saved_tensors
        s, t, i, b = x.shape
        c = w_hh.shape[-1]
        gate_kernels = ctx.gate_kernels
        w_hh_t = transposed(w_hh, gate_kernels)
        d_a = hs.new_empty(s, t, 4 * c, b)
        carry_h = hs.new_zeros(s, c, b)
        carry_c = hs.new_zeros(s, c, b)  # updated in place by the fused step
        d_bias = None
        if gate_kernels is not None:  # the fused step also sums the bias gradients
            grad_out, d_bias = _unit_stride(grad_out), hs.new_zeros(s, 4 * c)
        grad_out_, a_, cs_, da_ = (v.unbind(1) for v in (grad_out, gates, cs, d_a))
        for k in range(t - 1, -1, -1):
            if gate_kernels is not None:  # the lines below in one pass
                gate_kernels.lstm_backward(grad_out_[k], carry_h, carry_c, a_[k], cs_[k], cs_[k + 1], da_[k], 1, d_bias)
                carry_h = torch.bmm(w_hh_t, da_[k])
                continue
            g = a_[k]
            g_i, g_f, g_g, g_o = g[:, :c], g[:, c : 2 * c], g[:, 2 * c : 3 * c], g[:, 3 * c :]
            dh = grad_out_[k] + carry_h
            tc = torch.tanh(cs_[k + 1])
            dc = torch.addcmul(carry_c, dh * g_o, 1 - tc * tc)
            da = da_[k]
            torch.mul(dc * g_g, g_i * (1 - g_i), out=da[:, :c])
            torch.mul(dc * cs_[k], g_f * (1 - g_f), out=da[:, c : 2 * c])
            torch.mul(dc * g_i, 1 - g_g * g_g, out=da[:, 2 * c : 3 * c])
            torch.mul(dh * tc, g_o * (1 - g_o), out=da[:, 3 * c :])
            carry_c = dc * g_f
            carry_h = torch.bmm(w_hh_t, da)
        d_a_flat = _over_steps(d_a)
        grad_x = None
        if ctx.needs_input_grad[0]:  # (S, T, I, B) as a view, like GRUSequence's
            grad_x = torch.bmm(w_ih.transpose(1, 2), d_a_flat).view(s, i, t, b).transpose(1, 2)
        grad_w_ih = torch.bmm(d_a_flat, _over_steps(x).transpose(1, 2))
        grad_w_hh = torch.bmm(d_a_flat, _over_steps(hs[:, :-1]).transpose(1, 2))
        if d_bias is None:
            d_bias = d_a_flat.sum(2)
        return grad_x, grad_w_ih, grad_w_hh, d_bias, d_bias, None


def batch_inner(x: Tensor) -> Tensor:
    """(S, B, T, I) batch-first -> (S, T, I, B), the kernels' layout, stored in (S, I, T, B) order: the input
    products over all steps read it as one (S, I, T B) matrix without a copy."""
    return x.permute(0, 3, 2, 1).contiguous().transpose(1, 2)


_PARAMS = ("weight_ih", "weight_hh", "bias_ih", "bias_hh")


def gru_streams(grus, inputs: list[Tensor], gate_kernels=None) -> list[Tensor]:
    """`[gru(x)[0] for gru, x in zip(grus, inputs)]` for single-layer batch-first `nn.GRU`s with equal shapes,
    as one `GRUSequence` call (the weights stacked, so their gradients reach each module)."""
    w = [torch.stack([getattr(g, f"{name}_l0") for g in grus]) for name in _PARAMS]
    out = GRUSequence.apply(batch_inner(torch.stack(inputs)), *w, gate_kernels)  # (S, T, C, B)
    return list(out.permute(0, 3, 1, 2).unbind(0))


def lstm_layers(lstm: nn.LSTM, x: Tensor, gate_kernels=None) -> Tensor:
    """`lstm(x)[0]` for a unidirectional batch-first `nn.LSTM` with biases: one `LSTMSequence` per layer."""
    out = batch_inner(x.unsqueeze(0))
    for layer in range(lstm.num_layers):  # layers chain in the kernels' layout, without transposes between them
        w = [getattr(lstm, f"{name}_l{layer}").unsqueeze(0) for name in _PARAMS]
        out = LSTMSequence.apply(out, *w, gate_kernels)
    return out[0].permute(2, 0, 1)


@torch.no_grad()
def lstm_inference(lstm: nn.LSTM, words: Tensor) -> Tensor:
    """`lstm(words)[0]` without autograd: each layer's input projection for all steps in one product, then the
    recurrence step by step (oneDNN's LSTM kernel has a fixed set-up cost per call that dominates one short
    sentence; `benchmarks/bench_generate.py --reference` times both). Equal up to float32 rounding."""
    x = words
    b, n_words = x.shape[0], x.shape[1]
    hs = lstm.hidden_size
    for layer in range(lstm.num_layers):
        w_ih = getattr(lstm, f"weight_ih_l{layer}")
        w_hh = getattr(lstm, f"weight_hh_l{layer}").t()
        bias = getattr(lstm, f"bias_ih_l{layer}") + getattr(lstm, f"bias_hh_l{layer}")
        proj = torch.addmm(bias, x.reshape(b * n_words, -1), w_ih.t()).view(b, n_words, 4 * hs)
        h = x.new_zeros(b, hs)
        c = x.new_zeros(b, hs)
        out = x.new_empty(b, n_words, hs)
        for t in range(n_words):
            gates = torch.addmm(proj[:, t], h, w_hh)
            i, f, g, o = gates.chunk(4, -1)
            c = torch.addcmul(torch.sigmoid(f) * c, torch.sigmoid(i), torch.tanh(g))
            h = torch.sigmoid(o) * torch.tanh(c)
            out[:, t] = h
        x = out
    return x


def _rnn_mismatch(m: nn.Module) -> str | None:
    if type(m) not in (nn.GRU, nn.LSTM):
        return f"{type(m).__name__} is not an nn.GRU / nn.LSTM"
    if m.mode == "GRU" and m.num_layers != 1:
        return f"a GRU of {m.num_layers} layers (the kernel is single-layer)"
    for odd, what in ((not m.batch_first, "time-major"), (m.bidirectional, "bidirectional"), (not m.bias, "no biases")):
        if odd:
            return f"a {what} recurrence (the kernel is batch-first, one-way, with biases)"
    if m.proj_size:
        return "an LSTM with a projection"
    if m.dropout and m.training:
        return "dropout between layers"
    if m._forward_hooks or m._forward_pre_hooks or parametrize.is_parametrized(m):
        return "forward hooks or parametrizations"
    return None


def mismatch(module: nn.Module) -> str | None:
    """Why `module` (an `nn.GRU`, `nn.LSTM` or a `ModuleList` of `nn.GRU`s) is not what these kernels implement,
    or None."""
    mods = list(module) if isinstance(module, nn.ModuleList) else [module]
    if isinstance(module, nn.ModuleList):
        if not mods or any(type(m) is not nn.GRU for m in mods):
            return "a ModuleList that is not all nn.GRU"
        if len({(m.input_size, m.hidden_size) for m in mods}) != 1:
            return "GRU streams of unequal widths"
    for m in mods:
        reason = _rnn_mismatch(m)
        if reason is not None:
            return reason
    return None


def path(module: nn.Module, gate_kernels, training: bool) -> Callable:
    """The kernel for a module `mismatch` accepted (see `kinetext.kernels.fast_path`)."""
    if isinstance(module, nn.ModuleList):
        return lambda inputs: gru_streams(list(module), inputs, gate_kernels)
    if isinstance(module, nn.GRU):
        return lambda x: gru_streams([module], [x], gate_kernels)[0]
    if training:
        return lambda x: lstm_layers(module, x, gate_kernels)
    return lambda x: lstm_inference(module, x)
