"""The hand-written training kernels (kernels/recurrent.py, kernels/decoder.py) against the reference path:
float64 gradcheck on tiny shapes, and outputs + every gradient equal to the modules' own kernels + autograd up to
float32 rounding, for the parts and for the whole model's training losses (KINETEXT_KERNELS=python and native:
with the fused C++ gate steps and without them)."""

from __future__ import annotations

import warnings

import pytest
import torch
from model_fixtures import tiny_config
from torch import nn

from kinetext import kernels
from kinetext.data.batches import Batch
from kinetext.kernels.decoder import DecoderSequence, decoder_weights
from kinetext.kernels.recurrent import GRUSequence, LSTMSequence, gru_streams, lstm_layers
from kinetext.models.registry import build_model
from kinetext.training.trainer import make_optimizer

F64 = torch.float64


def rand(*shape, dtype=F64, grad=True, gen=None):
    return torch.randn(*shape, dtype=dtype, generator=gen).requires_grad_(grad)


def test_gru_sequence_gradcheck():
    g = torch.Generator().manual_seed(0)
    args = (rand(2, 5, 4, 3, gen=g), rand(2, 9, 4, gen=g), rand(2, 9, 3, gen=g), rand(2, 9, gen=g), rand(2, 9, gen=g))
    assert torch.autograd.gradcheck(GRUSequence.apply, args)


def test_lstm_sequence_gradcheck():
    g = torch.Generator().manual_seed(1)
    args = (
        rand(1, 5, 4, 3, gen=g),
        rand(1, 12, 4, gen=g),
        rand(1, 12, 3, gen=g),
        rand(1, 12, gen=g),
        rand(1, 12, gen=g),
    )
    assert torch.autograd.gradcheck(LSTMSequence.apply, args)


def grads(tensors):
    return [t.grad.clone() for t in tensors]


@pytest.mark.parametrize("batch", [1, 4])
def test_gru_streams_equal_nn_gru_with_gradients(batch):
    torch.manual_seed(2)
    grus = [nn.GRU(7, 6, batch_first=True) for _ in range(2)]
    xs = [torch.randn(batch, 9, 7, requires_grad=True) for _ in range(2)]
    w = [torch.randn(batch, 9, 6) for _ in range(2)]
    params = [p for m in grus for p in m.parameters()] + xs
    ref = [m(x)[0] for m, x in zip(grus, xs, strict=True)]
    sum((r * k).sum() for r, k in zip(ref, w, strict=True)).backward()
    ref_grads = grads(params)
    for p in params:
        p.grad = None
    out = gru_streams(grus, xs)
    sum((o * k).sum() for o, k in zip(out, w, strict=True)).backward()
    for a, b in zip(out, ref, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    for a, b in zip(grads(params), ref_grads, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    assert all(g.abs().sum() > 0 for g in ref_grads)


def test_lstm_layers_equal_nn_lstm_with_gradients():
    torch.manual_seed(3)
    lstm = nn.LSTM(5, 8, num_layers=2, batch_first=True)
    x = torch.randn(3, 6, 5, requires_grad=True)
    w = torch.randn(3, 6, 8)
    params = [*lstm.parameters(), x]
    ref = lstm(x)[0]
    (ref * w).sum().backward()
    ref_grads = grads(params)
    for p in params:
        p.grad = None
    out = lstm_layers(lstm, x)
    (out * w).sum().backward()
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-6)
    for a, b in zip(grads(params), ref_grads, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)


def test_fast_path_only_for_training_on_cpu_and_the_structure_implemented(monkeypatch):
    monkeypatch.setattr(kernels, "_warned", set())
    gru, lstm = nn.GRU(3, 4, batch_first=True), nn.LSTM(3, 4, num_layers=2, batch_first=True)
    x = torch.randn(1, 2, 3)
    streams = nn.ModuleList([nn.GRU(3, 4, batch_first=True), nn.GRU(3, 4, batch_first=True)])
    with kernels.use("python"):
        assert kernels.fast_path(streams, x) is not None
        assert kernels.fast_path(lstm, x) is not None
        assert kernels.fast_path(gru, x) is None  # one GRU: ATen's kernel unless the C++ gate steps are on
        with torch.no_grad():
            assert kernels.fast_path(streams, x) is None  # inference keeps the GRU's own kernel
            assert kernels.fast_path(lstm, x) is not None  # and the LSTM's plain recurrence
        two_layers = nn.ModuleList([nn.GRU(3, 4, num_layers=2, batch_first=True)])
        with pytest.warns(kernels.KernelFallbackWarning, match="single-layer"):
            assert kernels.fast_path(two_layers, x) is None
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert kernels.fast_path(two_layers, x) is None  # warned once per reason
        for odd in (nn.GRU(3, 4), nn.GRU(3, 4, batch_first=True, bidirectional=True)):  # time-major, two-way
            with pytest.warns(kernels.KernelFallbackWarning):
                assert kernels.fast_path(nn.ModuleList([odd]), x) is None
        with pytest.warns(kernels.KernelFallbackWarning, match="unequal widths"):
            assert kernels.fast_path(nn.ModuleList([nn.GRU(3, 4, batch_first=True), nn.GRU(3, 5)]), x) is None
    with kernels.use("reference"):
        assert kernels.fast_path(streams, x) is None
        assert kernels.fast_path(lstm, x) is None


def test_the_switch_reads_the_environment(monkeypatch):
    monkeypatch.setenv("KINETEXT_KERNELS", "reference")
    assert kernels.mode() == "reference"
    with kernels.use("python"):
        assert kernels.mode() == "python"
    monkeypatch.setenv("KINETEXT_KERNELS", "fast")
    with pytest.raises(ValueError, match="KINETEXT_KERNELS='fast': expected one of reference, python, native"):
        kernels.mode()


def randomised(ablation: str | None, dtype=torch.float32, **sizes):
    cfg = tiny_config(ablation)
    for k, v in sizes.items():
        setattr(cfg.model, k, v)
    cfg.model.text_dim = 10
    torch.manual_seed(4)
    model = build_model(cfg).to(dtype)
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(torch.randn_like(p) * (0.6 / max(1, p.shape[-1]) ** 0.5))
    return cfg, model


DECODERS = [  # (ablation, model.code_inputs, model.clock_inputs)
    (None, False, False),
    ("wo-2st", False, False),
    (None, True, False),
    (None, True, True),
    ("wo-2st", False, True),
]


@pytest.mark.parametrize(("ablation", "code_inputs", "clock_inputs"), DECODERS)
def test_decoder_sequence_gradcheck(ablation, code_inputs, clock_inputs):
    # gradcheck perturbs every weight: keep them few
    _, model = randomised(ablation, F64, h=3, h1=2, h2=3, code_inputs=code_inputs, clock_inputs=clock_inputs)
    dec = model.decoder
    g = torch.Generator().manual_seed(5)
    codes = rand(len(model.code_dims), 2, model.code_dims[0], gen=g)
    weights = [w.detach().requires_grad_() if w.is_floating_point() else w for w in decoder_weights(dec)]
    code_bias = rand(len(model.code_dims), 2, 3 * model.code_dims[0], gen=g) if code_inputs else None
    clock = model.decoder.clock(3, torch.tensor([3, 2]), codes)

    def run(codes, pose, code_bias, *ws):
        return DecoderSequence.apply(codes, pose, code_bias, clock, 3, 0.2, None, *ws)

    assert torch.autograd.gradcheck(run, (codes, rand(2, 64, gen=g), code_bias, *weights))


@pytest.mark.parametrize(("ablation", "code_inputs", "clock_inputs"), DECODERS)
def test_decoder_kernel_equals_loop_with_gradients(ablation, code_inputs, clock_inputs, gate_steps):
    _, model = randomised(ablation, code_inputs=code_inputs, clock_inputs=clock_inputs)
    dec = model.decoder
    gen = torch.Generator().manual_seed(6)
    codes = [torch.randn(3, d, generator=gen).requires_grad_() for d in model.code_dims]
    p0 = torch.randn(3, 64, generator=gen).requires_grad_()
    w = torch.randn(3, 12, 64, generator=gen)
    params = [*dec.parameters(), *codes, p0]
    results = {}
    for fused in (False, True):
        with kernels.use(gate_steps if fused else "reference"):
            for p in params:
                p.grad = None
            out = dec(tuple(codes), p0, 12, torch.tensor([12, 7, 9]))
            (out * w).sum().backward()
        results[fused] = (out.detach(), grads(params))
    assert results[False][0].abs().max() > 1.0  # the motion moves
    torch.testing.assert_close(results[True][0], results[False][0], rtol=1e-5, atol=1e-5)
    for a, b in zip(results[True][1], results[False][1], strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4)


@pytest.fixture(params=["native", "python"], ids=["fused-gates", "pytorch-gates"])
def gate_steps(request):
    """The kernels' gate steps as fused C++ (kernels/native.py; where it builds) or as PyTorch operations."""
    return request.param


@pytest.mark.parametrize(("ablation", "code_inputs", "clock_inputs"), [*DECODERS, ("wo-lo", False, False)])
def test_training_losses_and_every_gradient_match_the_reference_path(ablation, code_inputs, clock_inputs, gate_steps):
    cfg, model = randomised(ablation, code_inputs=code_inputs, clock_inputs=clock_inputs)
    gen = torch.Generator().manual_seed(7)
    lengths = torch.tensor([9, 6, 3])
    batch = Batch(
        torch.randn(3, 9, 64, generator=gen), lengths, torch.randn(3, 5, 10, generator=gen), torch.tensor([5, 2, 4])
    )
    results = {}
    for fused in (False, True):
        with kernels.use(gate_steps if fused else "reference"):
            model.zero_grad(set_to_none=True)
            losses = model(batch)
            (losses["total"] + losses.get("disc", 0.0)).backward()
        results[fused] = ({k: v.detach() for k, v in losses.items()}, [p.grad for p in model.parameters()])
    ref_losses, ref_grads = results[False]
    new_losses, new_grads = results[True]
    assert ref_losses.keys() == new_losses.keys()
    for k in ref_losses:
        torch.testing.assert_close(new_losses[k], ref_losses[k], rtol=1e-5, atol=1e-6)
    assert sum(g is not None for g in ref_grads) > 20
    for a, b in zip(new_grads, ref_grads, strict=True):
        assert (a is None) == (b is None)
        if b is not None:
            torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-5)


def test_optimizer_is_fused_adam_over_generator_and_discriminator():
    cfg, model = randomised(None)
    opt = make_optimizer(model, cfg.optim)
    assert [g["name"] for g in opt.param_groups] == ["generator", "discriminator"]
    assert all(g["fused"] for g in opt.param_groups)
    assert sum(len(g["params"]) for g in opt.param_groups) == len(list(model.parameters()))


@pytest.mark.parametrize("max_norm", [1e-3, 1e3])
def test_clipping_equals_clip_grad_norm(max_norm):
    from kinetext.training.trainer import _clip

    torch.manual_seed(8)
    params = [nn.Parameter(torch.randn(5, 3)), nn.Parameter(torch.randn(7))]
    for p in params:
        p.grad = torch.randn_like(p)
    expected = [p.grad.clone() for p in params]
    ref = [nn.Parameter(p.detach().clone()) for p in params]
    for r, e in zip(ref, expected, strict=True):
        r.grad = e.clone()
    torch.nn.utils.clip_grad_norm_(ref, max_norm)
    _clip(params, max_norm)
    for p, r in zip(params, ref, strict=True):
        torch.testing.assert_close(p.grad, r.grad, rtol=1e-6, atol=0)
    assert (max_norm < 1) == (not torch.equal(params[0].grad, expected[0]))
