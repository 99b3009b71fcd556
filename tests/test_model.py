"""The paper's model: shapes, gradient flow, the two-stream layout, the discriminator's isolation."""

from __future__ import annotations

import numpy as np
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


def test_codes_ignore_padding_and_generation_is_decoding_the_sentence_code():
    model, cfg = model_for()
    model.eval()
    b = make_batch()
    z_p = model.encode_pose(b.features, b.mask)
    z_s = model.encode_text(b.words, b.word_lengths)
    assert [z.shape for z in z_p] == [z.shape for z in z_s] == [(3, cfg.model.h)] * 2
    # padding is invisible: garbage after each item's length changes no code
    f, w = b.features.clone(), b.words.clone()
    f[~b.mask] = 1e3
    w[torch.arange(w.shape[1])[None, :] >= b.word_lengths[:, None]] = -1e3
    for a, c in zip(model.encode_pose(f, b.mask) + model.encode_text(w, b.word_lengths), z_p + z_s, strict=True):
        torch.testing.assert_close(a, c)
    # a batch item's codes are its own: encoded alone, item 1 gets the same codes
    alone = model.encode_text(b.words[1:2, :3], b.word_lengths[1:2])
    for a, c in zip(alone, z_s, strict=True):
        torch.testing.assert_close(a[0], c[1], rtol=1e-5, atol=1e-6)
    # generate = decode(sentence codes) from the default pose (or the one given); the decoder is causal
    with torch.no_grad():
        gen = model.generate(b.words, b.word_lengths, 9)
        torch.testing.assert_close(gen, model.decode(z_s, model.default_initial_pose.expand(3, -1), 9))
        from_gt = model.generate(b.words, b.word_lengths, 4, b.features[:, 0])
        torch.testing.assert_close(from_gt, model.decode(z_s, b.features[:, 0], 9)[:, :4])
    assert not torch.allclose(from_gt, gen[:, :4])  # the start pose matters


def test_each_stream_code_drives_its_own_limbs():
    model, _ = model_for()
    model.eval()
    b = make_batch()
    parts = part_channels()
    arms = torch.from_numpy(np.concatenate([parts["left_arm"], parts["right_arm"]]))
    legs = torch.from_numpy(np.concatenate([parts["left_leg"], parts["right_leg"]]))
    up, lo = model.encode_text(b.words, b.word_lengths)
    p0 = b.features[:, 0]
    with torch.no_grad():
        ref = model.decode((up, lo), p0, 1)[:, 0]
        new_up = model.decode((up + 1.0, lo), p0, 1)[:, 0]  # only the upper-body code changed
        new_lo = model.decode((up, lo + 1.0), p0, 1)[:, 0]
    # one step from the same pose: the arms' change comes from the upper stream only, the legs' from the lower
    torch.testing.assert_close(new_up[:, legs], ref[:, legs])
    torch.testing.assert_close(new_lo[:, arms], ref[:, arms])
    assert (new_up[:, arms] - ref[:, arms]).abs().max() > 1e-4
    assert (new_lo[:, legs] - ref[:, legs]).abs().max() > 1e-4


def test_single_stream_ablation_has_one_code_for_the_whole_body():
    model, cfg = model_for("wo-2st")
    model.eval()
    b = make_batch()
    z_p = model.encode_pose(b.features, b.mask)
    (z_s,) = model.encode_text(b.words, b.word_lengths)
    assert [z.shape for z in z_p] == [(3, 2 * cfg.model.h)]
    with torch.no_grad():
        p_default = model.default_initial_pose.expand(3, -1)
        torch.testing.assert_close(model.generate(b.words, b.word_lengths, 5), model.decode((z_s,), p_default, 5))
        ref = model.decode((z_s,), b.features[:, 0], 1)[:, 0]
        moved = model.decode((z_s + 1.0,), b.features[:, 0], 1)[:, 0]
    parts = part_channels()
    for limb in ("left_arm", "right_arm", "left_leg", "right_leg"):  # one code moves every limb
        assert (moved[:, parts[limb]] - ref[:, parts[limb]]).abs().max() > 1e-4, limb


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


@pytest.mark.parametrize(
    ("term", "reaches", "spares"),
    [
        ("rec_pose", {"pose_encoder", "decoder"}, {"sentence_encoder", "discriminator"}),
        ("rec_text", {"sentence_encoder", "decoder"}, {"pose_encoder", "discriminator"}),
        ("embed", {"pose_encoder", "sentence_encoder"}, {"decoder", "discriminator"}),
        ("velocity", {"sentence_encoder", "decoder"}, {"pose_encoder", "discriminator"}),
        ("manifold", {"pose_encoder", "sentence_encoder", "decoder"}, {"discriminator"}),  # target z_p detached
        ("g_loss", {"sentence_encoder", "decoder"}, {"pose_encoder", "discriminator"}),
        ("d_loss", {"discriminator"}, {"pose_encoder", "sentence_encoder", "decoder"}),  # P^ detached for D
    ],
)
def test_each_loss_term_reaches_exactly_its_modules(term, reaches, spares):
    model, _ = model_for()
    losses = model.training_losses(make_batch())
    losses[term].backward()
    got = {n.split(".")[0] for n, p in model.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0}
    assert reaches <= got, f"{term} does not reach {reaches - got}"
    assert not (spares & got), f"{term} reaches {spares & got}"


def test_every_parameter_is_trained_by_the_total():
    model, _ = model_for()
    losses = model.training_losses(make_batch())
    assert {"total", "rec", "rec_pose", "rec_text", "embed", "manifold", "velocity", "g_loss", "d_loss"} <= set(losses)
    (losses["total"] + losses["disc"]).backward()
    dead = [n for n, p in model.named_parameters() if p.grad is None or p.grad.abs().sum() == 0]
    assert not dead, f"parameters without gradient: {dead}"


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


@pytest.mark.parametrize("preset", ["cpu", "paper"])
def test_wo_bert_sized_matches_our_sentence_encoder_within_one_percent(preset):
    from kinetext.config import GLOVE_TEXT_DIM, REFERENCE_TEXT_DIM

    def sentence_params(ablation, k):
        cfg = make_config(preset, ablation)
        cfg.model.text_dim = k
        return sum(p.numel() for p in build_model(cfg).sentence_encoder.parameters()), cfg

    ours, _ = sentence_params(None, REFERENCE_TEXT_DIM)
    small, _ = sentence_params("wo-bert", GLOVE_TEXT_DIM)
    sized, cfg = sentence_params("wo-bert-sized", GLOVE_TEXT_DIM)
    assert cfg.data.text_encoder == "glove" and cfg.model.text_proj > 0
    assert abs(sized - ours) / ours < 0.01
    assert small < 0.7 * ours  # plain w/o BERT: the sentence encoder shrinks (cpu: 0.84 M against 2.36 M)
    if preset == "cpu":
        assert (ours, small) == (2_363_392, 842_752) and cfg.model.text_proj == 1462


def test_wo_bert_sized_projection_is_in_the_gradient_path():
    cfg = tiny_config("wo-bert-sized")
    cfg.model.text_dim = K
    torch.manual_seed(0)
    model = build_model(cfg)
    assert model.sentence_encoder.proj is not None
    losses = model.training_losses(make_batch())
    losses["rec_text"].backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in model.sentence_encoder.proj.parameters())
