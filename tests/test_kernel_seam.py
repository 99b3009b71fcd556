"""The kernel seam (kinetext/kernels): a change to the decoder unit is never skipped. A decoder whose structure is
not the one the kernel implements trains and generates through the reference modules (with a one-time warning),
so an added layer gets gradients and shapes generation, a swapped activation changes the outputs, and a Dropout
does not crash."""

from __future__ import annotations

import warnings

import pytest
import torch
from model_fixtures import tiny_config
from torch import nn

from kinetext import kernels
from kinetext.data.batches import Batch
from kinetext.kernels.decoder import decoder_weights, mismatch
from kinetext.models.registry import build_model
from kinetext.training.trainer import make_optimizer, train_step

K = 10


@pytest.fixture(autouse=True)
def fresh_warnings(monkeypatch):
    monkeypatch.setattr(kernels, "_warned", set())


def model_and_batch(seed: int = 0):
    cfg = tiny_config(None)
    cfg.model.text_dim = K
    torch.manual_seed(seed)
    model = build_model(cfg)
    with torch.no_grad():  # every parameter random: nothing cancels by luck (the output layers start at 0.1 x)
        for p in model.parameters():
            p.copy_(torch.randn_like(p) * (0.6 / max(1, p.shape[-1]) ** 0.5))
    g = torch.Generator().manual_seed(seed + 1)
    batch = Batch(
        torch.randn(3, 9, 64, generator=g),
        torch.tensor([9, 6, 3]),
        torch.randn(3, 5, K, generator=g),
        torch.tensor([5, 2, 4]),
    )
    return cfg, model, batch


def decode_both(model, batch):
    """No-grad decoding through `forward` (what generation and validation run) and the module-by-module loop."""
    dec = model.decoder
    with torch.no_grad():
        codes = model.encode_text(batch.words, batch.word_lengths)
        p0 = batch.features[:, 0]
        return dec(codes, p0, 12), dec.forward_loop(codes, p0, 12)


def with_layer(model, make) -> list[nn.Module]:
    """Insert `make(width)` after the first Linear of every limb branch of the decoder unit."""
    added = []
    for limb, seq in model.decoder.branch.items():
        layer = make(seq[0].out_features)
        model.decoder.branch[limb] = nn.Sequential(seq[0], layer, *list(seq)[1:])
        added.append(layer)
    return added


@pytest.mark.parametrize("kind", ["layernorm", "linear"])
@pytest.mark.parametrize("mode", ["python", "native"])
def test_a_layer_added_to_the_decoder_unit_is_trained_and_used_by_generation(kind, mode):
    cfg, model, batch = model_and_batch()
    make = {"layernorm": lambda w: nn.LayerNorm(w), "linear": lambda w: nn.Linear(w, w)}[kind]
    added = with_layer(model, make)
    assert "branch 'left_arm' is ['Linear', " in mismatch(model.decoder)
    with pytest.raises(ValueError, match="decoder_weights: branch"):
        decoder_weights(model.decoder)  # the kernel never reads layers by position from a decoder it does not fit
    new_params = [p for layer in added for p in layer.parameters()]
    before = [p.detach().clone() for p in new_params]
    opt = make_optimizer(model, cfg.optim)
    with kernels.use(mode), pytest.warns(kernels.KernelFallbackWarning, match="branch 'left_arm'"):
        for _ in range(3):
            train_step(model, opt, batch, cfg.optim.grad_clip)
            assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in new_params)
    assert all(not torch.equal(p, b) for p, b in zip(new_params, before, strict=True))  # the layer was trained
    with kernels.use(mode):
        via_forward, loop = decode_both(model, batch)
        generated = model.generate(batch.words, batch.word_lengths, 12, batch.features[:, 0])
        with torch.no_grad():
            for p in new_params:  # the added layer shapes generation: change it and the motion changes
                p.mul_(1.5).add_(0.3)
        changed = model.generate(batch.words, batch.word_lengths, 12, batch.features[:, 0])
    torch.testing.assert_close(via_forward, loop, rtol=0, atol=0)
    torch.testing.assert_close(generated, loop, rtol=0, atol=0)
    assert (changed - generated).abs().max() > 1e-3


def test_an_activation_swap_is_followed_by_every_path():
    cfg, model, batch = model_and_batch()
    with kernels.use("python"):
        leaky, _ = decode_both(model, batch)
    model.decoder.act = nn.ReLU()
    for seq in model.decoder.branch.values():
        seq[1] = nn.ReLU()
    assert "ReLU, not LeakyReLU" in mismatch(model.decoder)
    for mode in ("python", "native", "reference"):
        with kernels.use(mode), warnings.catch_warnings():
            warnings.simplefilter("ignore", kernels.KernelFallbackWarning)
            relu, loop = decode_both(model, batch)
            torch.testing.assert_close(relu, loop, rtol=0, atol=0)
            assert (relu - leaky).abs().max() > 1e-3  # the outputs follow the swap
            model.zero_grad(set_to_none=True)
            model(batch)["total"].backward()
            assert model.decoder.branch["left_arm"][0].weight.grad.abs().sum() > 0


def test_a_slope_that_differs_inside_the_unit_is_not_fused():
    _, model, batch = model_and_batch()
    model.decoder.branch["right_leg"][1].negative_slope = 0.05
    assert "slope 0.05" in mismatch(model.decoder)
    with kernels.use("python"), pytest.warns(kernels.KernelFallbackWarning, match="slope"):
        via_forward, loop = decode_both(model, batch)
    torch.testing.assert_close(via_forward, loop, rtol=0, atol=0)


def test_dropout_in_the_decoder_unit_trains_and_generates():
    cfg, model, batch = model_and_batch()
    with_layer(model, lambda w: nn.Dropout(0.2))
    opt = make_optimizer(model, cfg.optim)
    with kernels.use("native"), pytest.warns(kernels.KernelFallbackWarning, match="Dropout|branch"):
        losses = train_step(model, opt, batch, cfg.optim.grad_clip)
        out = model.generate(batch.words, batch.word_lengths, 8)
    assert torch.isfinite(losses["total"]) and out.shape == (3, 8, 64) and torch.isfinite(out).all()


def test_the_unchanged_decoder_takes_the_kernel_without_a_warning():
    _, model, batch = model_and_batch()
    assert mismatch(model.decoder) is None
    with kernels.use("python"), warnings.catch_warnings():
        warnings.simplefilter("error", kernels.KernelFallbackWarning)
        assert kernels.fast_path(model.decoder, batch.features) is not None
        model(batch)["total"].backward()
    model.decoder.post = nn.Linear(64, 64)  # a module added beside the unit's layers is seen too
    assert mismatch(model.decoder) == "submodules the kernel does not implement: post"


def test_a_cell_reading_other_inputs_than_its_options_say_is_not_fused():
    """The cells' input widths must be pose channels + clock + code exactly as `code_inputs` / `clock_inputs` say:
    a flag flipped after building (the cells unchanged) is reported, not decoded with the wrong weight columns."""
    _, model, _ = model_and_batch()
    model.decoder.clock_inputs = True
    assert "cell 0 reads 34 inputs, not 34 pose channels + 1 clock + 0 code" in mismatch(model.decoder)
    model.decoder.clock_inputs, model.decoder.code_inputs = False, True
    assert "+ 0 clock + 16 code" in mismatch(model.decoder)
