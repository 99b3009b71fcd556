"""The inference fast paths (the batched decoder unit, the plain LSTM recurrence) equal the straightforward
modules up to float32 rounding, and are the ones used when autograd is off."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch
from model_fixtures import tiny_config

from kinetext import kernels
from kinetext.config import make_config
from kinetext.kernels.recurrent import lstm_inference
from kinetext.models.registry import build_model

K = 24


def randomised(preset: str | None, ablation: str | None = None, code_inputs: bool = False, clock: bool = False):
    """A model whose every parameter is random (no zero biases, no 0.1-scaled outputs): nothing cancels by luck."""
    cfg = tiny_config(ablation) if preset is None else make_config(preset, ablation)
    cfg.model.text_dim = K
    cfg.model.code_inputs = code_inputs
    cfg.model.clock_inputs = clock
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(torch.randn_like(p) * (0.5 / max(1, p.shape[-1]) ** 0.5))
    return model


@pytest.mark.parametrize(
    ("preset", "ablation", "code_inputs", "clock"),
    [
        (None, None, False, False),
        (None, "wo-2st", False, False),
        ("cpu", None, False, False),
        (None, None, True, False),
        ("cpu", None, True, True),
        (None, "wo-2st", False, True),
    ],
)
@pytest.mark.parametrize("batch", [1, 5])
def test_batched_decoder_equals_loop(preset, ablation, code_inputs, clock, batch):
    model = randomised(preset, ablation, code_inputs, clock)
    dec = model.decoder
    g = torch.Generator().manual_seed(1)
    codes = tuple(torch.randn(batch, d, generator=g) for d in model.code_dims)
    p0 = torch.randn(batch, 64, generator=g)
    with torch.no_grad(), kernels.use("python"):
        ref = dec.forward_loop(codes, p0, 40)
        fast = kernels.fast_path(dec, p0)(codes, p0, 40, dec.clock(40, None, p0))
        via_forward = dec(codes, p0, 40)
        with kernels.use("reference"):
            assert torch.equal(dec(codes, p0, 40), ref)
    assert fast.shape == ref.shape == (batch, 40, 64)
    assert ref.abs().max() > 1.0  # the motion moves: the comparison is not between two near-zero arrays
    torch.testing.assert_close(fast, ref, rtol=1e-4, atol=1e-5)
    assert torch.equal(via_forward, fast)  # without autograd, forward is the batched path


@pytest.mark.parametrize("kernel", ["reference", "python"])
def test_a_clocked_rows_motion_does_not_depend_on_its_batch(kernel):
    """With `clock_inputs` frame k of a row of T frames reads k / T: a 12-frame row batched with a 30-frame one
    (decoded to 30 frames) is the 12-frame row decoded alone; without `frames` it would read k / 30."""
    model = randomised(None, None, True, True)
    dec = model.decoder
    g = torch.Generator().manual_seed(2)
    codes = tuple(torch.randn(2, d, generator=g) for d in model.code_dims)
    p0 = torch.randn(2, 64, generator=g)
    with torch.no_grad(), kernels.use(kernel):
        both = dec(codes, p0, 30, torch.tensor([12, 30]))
        alone = dec(tuple(c[:1] for c in codes), p0[:1], 12)
        unaware = dec(codes, p0, 30)
    torch.testing.assert_close(both[:1, :12], alone, rtol=1e-5, atol=1e-5)
    assert (unaware[:1, 1:12] - alone[:, 1:]).abs().max() > 1e-3  # the clock matters
    assert dec.clock(4, torch.tensor([4, 2]), p0)[:, :, 0].tolist() == [
        [0.0, 0.0],
        [0.25, 0.5],
        [0.5, 1.0],
        [0.75, 1.5],
    ]


def test_decoder_with_autograd_has_the_differentiable_loops_gradients():
    """With autograd on CPU, forward is the fused DecoderSequence (hand-written backward): its output and its
    gradients (codes, initial pose, every parameter) equal those of forward_loop differentiated by autograd."""
    model = randomised(None)
    dec = model.decoder
    g = torch.Generator().manual_seed(3)
    codes0 = [torch.randn(2, d, generator=g) for d in model.code_dims]
    p00 = torch.randn(2, 64, generator=g)
    weight = torch.randn(2, 6, 64, generator=g)  # a random linear loss: every output element matters

    def grads(run):
        dec.zero_grad()
        codes = tuple(c.clone().requires_grad_(True) for c in codes0)
        p0 = p00.clone().requires_grad_(True)
        out = run(codes, p0)
        assert out.requires_grad
        (out * weight).sum().backward()
        params = {n: p.grad.clone() for n, p in dec.named_parameters() if p.grad is not None}
        return out.detach(), [c.grad for c in codes], p0.grad, params

    with kernels.use("python"):  # the hand-written backward (DecoderSequence)
        fused = grads(lambda c, p: dec(c, p, 6))
    ref = grads(lambda c, p: dec.forward_loop(c, p, 6))
    torch.testing.assert_close(fused[0], ref[0], rtol=1e-4, atol=1e-5)
    for a, b in zip(fused[1], ref[1], strict=True):
        assert b.abs().sum() > 0
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-5)
    torch.testing.assert_close(fused[2], ref[2], rtol=1e-3, atol=1e-5)
    assert fused[3].keys() == ref[3].keys() == {n for n, _ in dec.named_parameters()}
    for name in ref[3]:
        torch.testing.assert_close(fused[3][name], ref[3][name], rtol=1e-3, atol=1e-5, msg=name)
    with kernels.use("reference"):  # the switch: forward is then the loop itself
        loop_out = dec(tuple(c.requires_grad_(True) for c in [x.clone() for x in codes0]), p00, 6)
    torch.testing.assert_close(loop_out.detach(), ref[0], rtol=0, atol=0)


@pytest.mark.parametrize("preset", [None, "cpu"])
def test_plain_lstm_equals_nn_lstm(preset):
    model = randomised(preset)
    enc = model.sentence_encoder
    g = torch.Generator().manual_seed(2)
    words = torch.randn(4, 7, K, generator=g)
    lengths = torch.tensor([7, 3, 1, 5])
    with torch.no_grad():
        ref, _ = enc.lstm(words)
        fast = lstm_inference(enc.lstm, words)
        codes = enc(words, lengths)
    torch.testing.assert_close(fast, ref, rtol=1e-4, atol=1e-6)
    for c, r in zip(codes, torch.split(ref[torch.arange(4), lengths - 1], list(enc.code_dims), -1), strict=True):
        torch.testing.assert_close(c, r, rtol=1e-4, atol=1e-6)


def test_generate_fast_equals_reference_end_to_end():
    model = randomised(None)
    g = torch.Generator().manual_seed(3)
    words = torch.randn(3, 6, K, generator=g)
    lengths = torch.tensor([6, 4, 2])
    fast = model.generate(words, lengths, 30)
    with torch.no_grad():
        out, _ = model.sentence_encoder.lstm(words)
        codes = torch.split(out[torch.arange(3), lengths - 1], list(model.code_dims), -1)
        ref = model.decoder.forward_loop(tuple(codes), model.default_initial_pose.expand(3, -1), 30)
    torch.testing.assert_close(fast, ref, rtol=1e-4, atol=1e-5)


def test_generate_in_training_mode_restores_it():
    model = randomised(None).train()
    model.generate(torch.randn(1, 3, K), torch.tensor([3]), 4)
    assert model.training and model.decoder.training


def test_generate_cli_module_imports_no_plotting_or_web_libraries():
    code = (
        "import sys, kinetext.cli, kinetext.commands.generate_cmd, kinetext.generation.generate;"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'matplotlib', 'plotly', 'gradio', 'transformers'}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "[]"


def test_generators_share_one_text_encoder_per_spec():
    from kinetext.generation.generate import _encoder_fn
    from kinetext.models.bundle import TextEncoderSpec

    a = _encoder_fn(TextEncoderSpec("glove", None, 300))
    b = _encoder_fn(TextEncoderSpec("glove", None, 300))
    assert a.__self__ is b.__self__


def test_generator_threads_must_be_positive(tmp_path):
    from kinetext.generation.generate import Generator

    with pytest.raises(ValueError, match="threads must be at least 1"):
        Generator.load(tmp_path / "missing.safetensors", threads=0)
