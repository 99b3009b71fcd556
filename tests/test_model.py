"""The paper's model: shapes, gradient flow, the two-stream layout, the discriminator's isolation."""

from __future__ import annotations

import pytest
import torch
from model_fixtures import tiny_config

from kinetext.config import make_config
from kinetext.data.batches import Batch
from kinetext.models.registry import available_models, build_model
from kinetext.motion.representation import part_channels

K = 24


def make_batch(b=3, t=10, w=5, k=K, seed=0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    lengths = torch.tensor([t, t - 3, t - 6][:b] + [t] * max(0, b - 3))
    wl = torch.tensor([w, w - 2, 1][:b] + [w] * max(0, b - 3))
    f = torch.randn(b, t, 64, generator=g) * (torch.arange(t)[None, :, None] < lengths[:, None, None])
    words = torch.randn(b, w, k, generator=g) * (torch.arange(w)[None, :, None] < wl[:, None, None])
    return Batch(f, lengths, words, wl)


def model_for(ablation=None):
    cfg = tiny_config(ablation)
    cfg.model.text_dim = K
    torch.manual_seed(0)
    return build_model(cfg), cfg


def test_shapes_two_stream():
    model, cfg = model_for()
    b = make_batch()
    z_p = model.encode_pose(b.features, b.mask)
    z_s = model.encode_text(b.words, b.word_lengths)
    assert [z.shape for z in z_p] == [(3, cfg.model.h)] * 2
    assert [z.shape for z in z_s] == [(3, cfg.model.h)] * 2
    assert model.decode(z_s, b.features[:, 0], 7).shape == (3, 7, 64)
    assert model.generate(b.words, b.word_lengths, 9).shape == (3, 9, 64)
    assert model.generate(b.words, b.word_lengths, 4, b.features[:, 0]).shape == (3, 4, 64)


def test_shapes_single_stream_ablation():
    model, cfg = model_for("wo-2st")
    b = make_batch()
    z_p = model.encode_pose(b.features, b.mask)
    assert [z.shape for z in z_p] == [(3, 2 * cfg.model.h)]
    assert model.generate(b.words, b.word_lengths, 5).shape == (3, 5, 64)


def test_paper_preset_sizes():
    cfg = make_config("paper")
    cfg.model.text_dim = 4096
    model = build_model(cfg)
    assert (cfg.model.h1, cfg.model.h2, cfg.model.h) == (32, 128, 512)
    assert model.sentence_encoder.lstm.hidden_size == 1024 and model.sentence_encoder.lstm.num_layers == 2
    assert model.pose_encoder.gru[0].hidden_size == 512
    assert set(model.pose_encoder.part) == {"trunk", "left_arm", "right_arm", "left_leg", "right_leg"}
    assert all(lin.out_features == 32 for lin in model.pose_encoder.part.values())
    assert all(lin.out_features == 128 for lin in model.pose_encoder.branch.values())


def test_every_module_receives_gradient():
    model, _ = model_for()
    losses = model.training_losses(make_batch())
    assert {"total", "rec", "rec_pose", "rec_text", "embed", "manifold", "velocity", "g_loss", "d_loss"} <= set(losses)
    (losses["total"] + losses["disc"]).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None, name
        assert p.grad.abs().sum() > 0, name


def test_generator_loss_does_not_reach_discriminator_and_back():
    model, _ = model_for()
    losses = model.training_losses(make_batch())
    losses["total"].backward(retain_graph=True)
    assert all(p.grad is None for p in model.discriminator_parameters())
    assert all(p.grad is not None for p in model.decoder.parameters())
    model.zero_grad(set_to_none=True)
    losses["disc"].backward()
    assert all(p.grad is None for p in model.generator_parameters())
    assert all(p.grad is not None for p in model.discriminator_parameters())


def test_upper_code_drives_arms_lower_code_drives_legs():
    """Stream 0 is the upper body: the first decoded frame's arm channels depend on Z_ub only, legs on Z_lb."""
    model, cfg = model_for()
    parts = part_channels()
    arms = torch.tensor(sorted([*parts["left_arm"], *parts["right_arm"]]))
    legs = torch.tensor(sorted([*parts["left_leg"], *parts["right_leg"]]))
    b = make_batch()
    z_ub, z_lb = model.encode_text(b.words, b.word_lengths)
    p0 = b.features[:, 0]
    base = model.decode((z_ub, z_lb), p0, 1)[:, 0]
    new_lb = model.decode((z_ub, z_lb + 1.0), p0, 1)[:, 0]
    new_ub = model.decode((z_ub + 1.0, z_lb), p0, 1)[:, 0]
    assert torch.equal(base[:, arms], new_lb[:, arms])
    assert not torch.allclose(base[:, legs], new_lb[:, legs])
    assert torch.equal(base[:, legs], new_ub[:, legs])
    # and the sentence code's first half is Z_ub
    full = model.sentence_encoder.lstm(b.words)[0][torch.arange(3), b.word_lengths - 1]
    torch.testing.assert_close(full[:, : cfg.model.h], z_ub)  # nn.LSTM vs the training kernel: rounding only


def test_padding_does_not_change_codes_or_losses():
    model, _ = model_for()
    b = make_batch(b=3, t=10)
    padded = Batch(torch.cat([b.features, torch.randn(3, 5, 64)], 1), b.lengths, b.words, b.word_lengths)
    for z, zp in zip(
        model.encode_pose(b.features, b.mask), model.encode_pose(padded.features, padded.mask), strict=True
    ):
        assert torch.allclose(z, zp, atol=1e-6)
    l1 = model.training_losses(b)
    l2 = model.training_losses(padded)
    for k in ("rec", "embed", "manifold", "velocity"):
        assert torch.allclose(l1[k], l2[k], atol=1e-5), k


def test_without_extra_losses_has_no_discriminator():
    model, _ = model_for("wo-lo")
    losses = model.training_losses(make_batch())
    assert model.discriminator is None
    assert set(losses) == {"rec_pose", "rec_text", "rec", "total"}
    assert torch.equal(losses["total"], losses["rec"])


def test_two_stage_ablation_freezes_what_it_should():
    model, _ = model_for("wo-jt")
    model.set_stage("pose")
    losses = model.training_losses(make_batch())
    assert "rec_text" not in losses and "embed" not in losses
    (losses["total"] + losses["disc"]).backward()
    assert all(p.grad is None for p in model.sentence_encoder.parameters())
    model.zero_grad(set_to_none=True)
    model.set_stage("text")
    losses = model.training_losses(make_batch())
    assert {"rec_text", "embed"} <= set(losses) and "g_loss" not in losses and "manifold" not in losses
    losses["total"].backward()
    assert all(p.grad is None for p in model.pose_encoder.parameters())
    assert all(p.grad is not None for p in model.sentence_encoder.parameters())


def test_registry():
    assert "ours" in available_models()
    cfg = tiny_config()
    cfg.model.kind = "no-such-model"
    with pytest.raises(ValueError, match="unknown model kind 'no-such-model'"):
        build_model(cfg)
    cfg.model.kind = "ours"
    with pytest.raises(ValueError, match="text_dim"):
        build_model(cfg)
