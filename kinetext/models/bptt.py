"""Training kernels with hand-written backpropagation through time (CPU): GRU and LSTM over a known input sequence.

Why by hand: with autograd, a recurrence computes its weight gradients as one small product per time step
(`[3C, B] x [B, C]`, from a transposed view, ~47 GFLOP/s here) plus an accumulation per step; oneDNN's LSTM
reaches ~87 GFLOP/s. These Functions keep every step's gate gradients and compute each weight gradient as one
large product over all steps (~140 GFLOP/s), and the input projections of all steps as one product
(docs/benchmarks.md, "Training step"). No library offers this for CPU training (cuDNN does it on GPUs).

Each Function takes S independent recurrences of equal shapes at once (the two streams of the pose encoder are one
call: every product is a batched `bmm` over S). Gate layouts are PyTorch's (`nn.GRU`: r, z, n; `nn.LSTM`: i, f,
g, o), so the weights are the modules' own parameters, stacked. Results equal `nn.GRU` / `nn.LSTM` up to float32
rounding (tests/test_bptt.py, gradients included, and `gradcheck` in float64).
"""

from __future__ import annotations

import torch
from torch import Tensor


def _weight_grads(x: Tensor, g: Tensor) -> Tensor:
    """sum over rows of g^T x, for (S, N, I) x (S, N, O) -> (S, O, I): contiguous in the nn weight layout (a
    transposed result would make every gradient accumulation a strided copy, ~30x slower)."""
    return torch.bmm(g.transpose(1, 2), x)


class GRUSequence(torch.autograd.Function):
    """S GRUs over (S, B, T, I) inputs from zero initial states -> (S, B, T, C) outputs (every step's state).

    Internally time-major (S, T, B, .), so that each step reads and writes contiguous slabs."""

    @staticmethod
    def forward(ctx, x: Tensor, w_ih: Tensor, w_hh: Tensor, b_ih: Tensor, b_hh: Tensor) -> Tensor:
        s, b, t, i = x.shape
        c = w_hh.shape[-1]
        x_tm = x.transpose(1, 2).contiguous()
        gi = torch.baddbmm(b_ih.unsqueeze(1), x_tm.view(s, t * b, i), w_ih.transpose(1, 2)).view(s, t, b, 3 * c)
        w_hh_t = w_hh.transpose(1, 2)  # a view: copying a transposed weight costs more than the view (~46 ms / 16 MB)
        hs = x.new_empty(s, t + 1, b, c)  # hs[:, 0] = h_0 = 0, hs[:, k + 1] = state after step k
        hs[:, 0] = 0
        rz_all = x.new_empty(s, t, b, 2 * c)
        n_all = x.new_empty(s, t, b, c)
        ghn_all = x.new_empty(s, t, b, c)
        for k in range(t):
            gh = torch.baddbmm(b_hh.unsqueeze(1), hs[:, k], w_hh_t)
            rz = torch.sigmoid(torch.add(gi[:, k, :, : 2 * c], gh[..., : 2 * c], out=rz_all[:, k]), out=rz_all[:, k])
            ghn = ghn_all[:, k]
            ghn.copy_(gh[..., 2 * c :])
            n = torch.tanh(torch.addcmul(gi[:, k, :, 2 * c :], rz[..., :c], ghn, out=n_all[:, k]), out=n_all[:, k])
            torch.lerp(n, hs[:, k], rz[..., c:], out=hs[:, k + 1])  # (1 - z) n + z h
        ctx.save_for_backward(x_tm, w_ih, w_hh, hs, rz_all, n_all, ghn_all)
        return hs[:, 1:].transpose(1, 2).contiguous()

    @staticmethod
    def backward(ctx, grad_out: Tensor):
        x_tm, w_ih, w_hh, hs, rz_all, n_all, ghn_all = ctx.saved_tensors
        s, t, b, i = x_tm.shape
        c = w_hh.shape[-1]
        grad_tm = grad_out.transpose(1, 2).clone(memory_format=torch.contiguous_format)  # ours to modify
        d_gi = hs.new_empty(s, t, b, 3 * c)
        d_gh = hs.new_empty(s, t, b, 3 * c)
        carry = hs.new_zeros(s, b, c)
        for k in range(t - 1, -1, -1):
            dh = grad_tm[:, k].add_(carry)
            r, z = rz_all[:, k, :, :c], rz_all[:, k, :, c:]
            n = n_all[:, k]
            dan = d_gi[:, k, :, 2 * c :]
            torch.mul(dh * (1 - z), 1 - n * n, out=dan)
            torch.mul(dan * ghn_all[:, k], r * (1 - r), out=d_gi[:, k, :, :c])
            torch.mul(dh * (hs[:, k] - n), z * (1 - z), out=d_gi[:, k, :, c : 2 * c])
            d_gh[:, k, :, : 2 * c] = d_gi[:, k, :, : 2 * c]
            torch.mul(dan, r, out=d_gh[:, k, :, 2 * c :])
            carry = torch.baddbmm(dh * z, d_gh[:, k], w_hh)
        d_gi_flat = d_gi.view(s, t * b, 3 * c)
        d_gh_flat = d_gh.view(s, t * b, 3 * c)
        grad_x = None
        if ctx.needs_input_grad[0]:
            grad_x = torch.bmm(d_gi_flat, w_ih).view(s, t, b, i).transpose(1, 2)
        grad_w_ih = _weight_grads(x_tm.view(s, t * b, i), d_gi_flat)
        grad_w_hh = _weight_grads(hs[:, :-1].reshape(s, t * b, c), d_gh_flat)
        return grad_x, grad_w_ih, grad_w_hh, d_gi_flat.sum(1), d_gh_flat.sum(1)


class LSTMSequence(torch.autograd.Function):
    """S LSTMs over (S, B, T, I) inputs from zero initial states -> (S, B, T, C) outputs (time-major inside)."""

    @staticmethod
    def forward(ctx, x: Tensor, w_ih: Tensor, w_hh: Tensor, b_ih: Tensor, b_hh: Tensor) -> Tensor:
        s, b, t, i = x.shape
        c = w_hh.shape[-1]
        x_tm = x.transpose(1, 2).contiguous()
        bias = (b_ih + b_hh).unsqueeze(1)
        gates = torch.baddbmm(bias, x_tm.view(s, t * b, i), w_ih.transpose(1, 2)).view(s, t, b, 4 * c)
        w_hh_t = w_hh.transpose(1, 2)
        hs = x.new_empty(s, t + 1, b, c)
        hs[:, 0] = 0
        cs = x.new_empty(s, t + 1, b, c)
        cs[:, 0] = 0
        for k in range(t):
            a = gates[:, k]  # pre-activations in, activated i, f, g, o out (in place)
            a.baddbmm_(hs[:, k], w_hh_t)
            torch.sigmoid_(a[..., : 2 * c])
            torch.tanh_(a[..., 2 * c : 3 * c])
            torch.sigmoid_(a[..., 3 * c :])
            torch.addcmul(a[..., c : 2 * c] * cs[:, k], a[..., :c], a[..., 2 * c : 3 * c], out=cs[:, k + 1])
            torch.mul(a[..., 3 * c :], torch.tanh(cs[:, k + 1]), out=hs[:, k + 1])
        ctx.save_for_backward(x_tm, w_ih, w_hh, hs, cs, gates)
        return hs[:, 1:].transpose(1, 2).contiguous()

    @staticmethod
    def backward(ctx, grad_out: Tensor):
        x_tm, w_ih, w_hh, hs, cs, gates = ctx.saved_tensors
        s, t, b, i = x_tm.shape
        c = w_hh.shape[-1]
        grad_tm = grad_out.transpose(1, 2).clone(memory_format=torch.contiguous_format)  # ours to modify
        d_a = hs.new_empty(s, t, b, 4 * c)
        carry_h = hs.new_zeros(s, b, c)
        carry_c = hs.new_zeros(s, b, c)
        for k in range(t - 1, -1, -1):
            g = gates[:, k]
            g_i, g_f, g_g, g_o = g[..., :c], g[..., c : 2 * c], g[..., 2 * c : 3 * c], g[..., 3 * c :]
            dh = grad_tm[:, k].add_(carry_h)
            tc = torch.tanh(cs[:, k + 1])
            dc = torch.addcmul(carry_c, dh * g_o, 1 - tc * tc)
            da = d_a[:, k]
            torch.mul(dc * g_g, g_i * (1 - g_i), out=da[..., :c])
            torch.mul(dc * cs[:, k], g_f * (1 - g_f), out=da[..., c : 2 * c])
            torch.mul(dc * g_i, 1 - g_g * g_g, out=da[..., 2 * c : 3 * c])
            torch.mul(dh * tc, g_o * (1 - g_o), out=da[..., 3 * c :])
            carry_c = dc * g_f
            carry_h = torch.bmm(da, w_hh)
        d_a_flat = d_a.view(s, t * b, 4 * c)
        grad_x = None
        if ctx.needs_input_grad[0]:
            grad_x = torch.bmm(d_a_flat, w_ih).view(s, t, b, i).transpose(1, 2)
        grad_w_ih = _weight_grads(x_tm.view(s, t * b, i), d_a_flat)
        grad_w_hh = _weight_grads(hs[:, :-1].reshape(s, t * b, c), d_a_flat)
        d_bias = d_a_flat.sum(1)
        return grad_x, grad_w_ih, grad_w_hh, d_bias, d_bias


_PARAMS = ("weight_ih", "weight_hh", "bias_ih", "bias_hh")


def gru_streams(grus, inputs: list[Tensor]) -> list[Tensor]:
    """`[gru(x)[0] for gru, x in zip(grus, inputs)]` for single-layer batch-first `nn.GRU`s with equal shapes,
    as one `GRUSequence` call (the weights stacked, so their gradients reach each module)."""
    w = [torch.stack([getattr(g, f"{name}_l0") for g in grus]) for name in _PARAMS]
    return list(GRUSequence.apply(torch.stack(inputs), *w).unbind(0))


def lstm_layers(lstm: torch.nn.LSTM, x: Tensor) -> Tensor:
    """`lstm(x)[0]` for a unidirectional batch-first `nn.LSTM` with biases: one `LSTMSequence` per layer."""
    out = x.unsqueeze(0)
    for layer in range(lstm.num_layers):
        w = [getattr(lstm, f"{name}_l{layer}").unsqueeze(0) for name in _PARAMS]
        out = LSTMSequence.apply(out, *w)
    return out.squeeze(0)


def fusable(module: torch.nn.RNNBase, x: Tensor) -> bool:
    """Use the hand-written kernels: training (autograd on) on CPU, for the plain module layout they implement.
    `module.fused = False` (see `set_fused`) keeps the module's own kernel (the reference path)."""
    return (
        torch.is_grad_enabled()
        and x.device.type == "cpu"
        and getattr(module, "fused", True)
        and module.batch_first
        and module.bias
        and not module.bidirectional
        and not getattr(module, "proj_size", 0)
        and not (module.dropout and module.training)
    )


def set_fused(model: torch.nn.Module, enabled: bool) -> None:
    """Switch every recurrence in `model` between the hand-written kernels (True, the default) and the reference
    path (the modules' own kernels and autograd), e.g. to compare the two."""
    for m in model.modules():
        if isinstance(m, torch.nn.RNNBase) or hasattr(m, "fused"):
            m.fused = enabled
