"""The baselines (JL2P, Lin et al. 2018) train through the one trainer on real clips with decreasing loss, save and
load bit-identically through the checkpoint code, and generate through the shared interface."""

from __future__ import annotations

import argparse
import csv

import numpy as np
import pytest
import torch
from model_fixtures import real_store, synthetic_store

from kinetext.config import ModelConfig, make_config, preset
from kinetext.models.base import MotionFamily
from kinetext.models.bundle import load_bundle
from kinetext.models.jl2p import curriculum_length
from kinetext.models.registry import available_models, build_model
from kinetext.text.cache import text_features
from kinetext.training.trainer import Trainer


@pytest.fixture(scope="module")
def store(request, tmp_path_factory):
    """Six real Bandai-Namco clips (different actions); a synthetic store when the data is absent."""
    path = tmp_path_factory.mktemp("baselines") / "store"
    try:
        bandai = request.getfixturevalue("bandai_dir")
    except pytest.skip.Exception:
        return synthetic_store(path, n_train=6, n_val=0)
    return real_store(bandai, path, n=6)


@pytest.fixture(scope="module")
def glove(tmp_path_factory):
    return text_features("glove", tmp_path_factory.mktemp("text-cache"))


def tiny(kind: str, epochs: int):
    cfg = make_config("cpu", None, kind)
    cfg.model = ModelConfig(kind=kind, h=16, curriculum_steps=3)
    cfg.optim.batch_size = 2
    cfg.optim.epochs = epochs
    cfg.optim.lr = 3e-3
    cfg.data.max_frames = 24
    if cfg.pose_stage_epochs:
        cfg.pose_stage_epochs = epochs // 2
    return cfg


def _eval(model, batch, stage: str) -> dict[str, float]:
    was = model.stage
    model.eval()
    model.set_stage(stage)
    with torch.no_grad():
        out = {k: float(v) for k, v in model.training_losses(batch).items()}
    model.set_stage(was)
    model.train()
    return out


def _check_checkpoint(path, model, kind: str, k: int) -> None:
    ck = load_bundle(path, expected_kind=kind)
    assert ck.kind == kind and type(ck.model) is type(model) and not ck.model.training
    for (n1, t1), (n2, t2) in zip(model.state_dict().items(), ck.model.state_dict().items(), strict=True):
        assert n1 == n2 and torch.equal(t1, t2)
    words, lengths = torch.randn(2, 5, k), torch.tensor([5, 3])
    a = model.generate(words, lengths, 17)
    b = ck.model.generate(words, lengths, 17)
    assert a.shape == (2, 17, 64) and torch.isfinite(a).all()
    assert torch.equal(a, b)
    start = torch.linspace(-1, 1, 64)  # an explicit initial pose goes through the same interface
    assert not torch.equal(ck.model.generate(words, lengths, 17, start), b)


def test_registry_and_budget_equal_to_cpu_preset():
    assert {"ours", "jl2p", "lin"} <= set(available_models())
    ours = preset("cpu")
    for kind in ("jl2p", "lin"):
        cfg = make_config("cpu", None, kind)
        assert cfg.model.kind == kind and cfg.data.text_encoder == "glove"
        assert cfg.optim == ours.optim and cfg.patience == ours.patience and cfg.data.max_frames == ours.data.max_frames
        assert (cfg.model.h, cfg.model.lstm_layers) == (ours.model.h, ours.model.lstm_layers)
    assert make_config("cpu", None, "lin").pose_stage_epochs == ours.optim.epochs // 2
    assert make_config("cpu", None, "jl2p").pose_stage_epochs == 0
    # the CLI's options keep the split of the epochs between Lin et al.'s two stages
    from kinetext.commands.train_cmd import add_arguments, build_config

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--data", "d", "--out", "o", "--preset", "cpu", "--model", "lin", "--epochs", "40"])
    cfg = build_config(args)
    assert (cfg.model.kind, cfg.optim.epochs, cfg.pose_stage_epochs, cfg.data.text_encoder) == ("lin", 40, 20, "glove")


def test_builders_refuse_the_wrong_schedule():
    cfg = make_config("cpu", "wo-jt", "jl2p")
    cfg.model.text_dim = 8
    with pytest.raises(ValueError, match="jl2p.*pose_stage_epochs must be 0"):
        build_model(cfg)
    cfg = make_config("cpu", None, "lin")
    cfg.model.text_dim = 8
    cfg.pose_stage_epochs = 0
    with pytest.raises(ValueError, match="lin.*two stages"):
        build_model(cfg)


def test_curriculum_doubles_then_covers_the_clip():
    assert [curriculum_length(s, 10, 50) for s in (0, 9, 10, 20, 30, 40, 1000)] == [2, 2, 4, 8, 16, 32, 50]
    assert curriculum_length(0, 0, 50) == 50  # off
    cfg = make_config("cpu", None, "jl2p")
    cfg.model = ModelConfig(kind="jl2p", h=8, text_dim=6, curriculum_steps=2)
    m = build_model(cfg)
    assert m.predicted_frames(40) == 2
    m.steps_seen.fill_(5)
    assert m.predicted_frames(40) == 8


def test_jl2p_trains_saves_loads_generates(tmp_path, store, glove):
    words, enc = glove
    cfg = tiny("jl2p", epochs=12)
    torch.manual_seed(0)
    tr = Trainer(cfg, store, tmp_path / "run", words, enc, progress=False)
    model = tr.model
    batch = tr.train_ds.batch(list(range(len(tr.train_ds))), 0)
    before = _eval(model, batch, "joint")
    result = tr.fit()
    after = _eval(model, batch, "joint")
    assert result.steps == int(model.steps_seen) > 9  # the curriculum counted every optimiser step
    assert model.predicted_frames(batch.features.shape[1]) == batch.features.shape[1]  # it reached the whole clip
    assert after["rec_text"] < 0.8 * before["rec_text"]  # the test-time path: whole length from the sentence code
    assert after["rec_pose"] < 0.8 * before["rec_pose"]
    with open(tmp_path / "run" / "metrics.csv") as fh:
        train_rows = [r for r in csv.DictReader(fh) if r["phase"] == "train"]
    # each batch decodes from one code, chosen at random: over the run both branches were trained
    assert any(r["rec_text"] for r in train_rows) and any(r["rec_pose"] for r in train_rows)
    _check_checkpoint(tmp_path / "run" / "latest.safetensors", model, "jl2p", enc["dim"])
    # codes of both encoders live in one space of one width
    zp = model.encode_pose(batch.features, batch.mask)
    zs = model.encode_text(batch.words, batch.word_lengths)
    assert zp[0].shape == zs[0].shape == (len(batch), 32)


def test_lin_two_stages_train_freeze_save_load_generate(tmp_path, store, glove):
    words, enc = glove
    cfg = tiny("lin", epochs=40)
    torch.manual_seed(0)
    tr = Trainer(cfg, store, tmp_path / "run", words, enc, progress=False)
    model = tr.model
    batch = tr.train_ds.batch(list(range(len(tr.train_ds))), 0)
    assert model.encode_pose(batch.features, batch.mask) is None  # no joint codes: CEE/SEE are n/a
    assert model.encode_text(batch.words, batch.word_lengths) is None
    ae0 = _eval(model, batch, "pose")["rec"]
    sentence0 = [p.detach().clone() for p in model.sentence_encoder.parameters()]
    tr.fit(epochs=cfg.pose_stage_epochs)  # stage 1: the motion autoencoder, motion alone
    ae1 = _eval(model, batch, "pose")["rec"]
    assert ae1 < 0.85 * ae0
    assert all(torch.equal(a, b) for a, b in zip(sentence0, model.sentence_encoder.parameters(), strict=True))
    motion1 = [p.detach().clone() for p in model.motion_parameters()]
    text1 = _eval(model, batch, "text")
    tr2 = Trainer(cfg, store, tmp_path / "run", words, enc, progress=False)  # stage 2 resumes the same run
    tr2.fit(resume=True)
    model = tr2.model
    text2 = _eval(model, batch, "text")
    assert text2["embed"] < 0.7 * text1["embed"]  # sentences regress onto the fixed motion codes
    assert text2["rec"] < text1["rec"]  # ... so the decoded motion improves too
    assert all(torch.equal(a, b) for a, b in zip(motion1, model.motion_parameters(), strict=True))  # frozen
    _check_checkpoint(tmp_path / "run" / "latest.safetensors", model, "lin", enc["dim"])
    with open(tmp_path / "run" / "metrics.csv") as fh:
        stages = {r["stage"] for r in csv.DictReader(fh)}
    assert stages == {"pose", "text"}
    # no joint embedding: the shared interface says "no codes" (CEE/SEE n/a); the codes have their own names
    assert (
        model.encode_pose(batch.features, batch.mask) is None
        and model.encode_text(batch.words, batch.word_lengths) is None
    )
    zp = model.motion_code(batch.features, batch.mask)[0]
    zs = model.sentence_code(batch.words, batch.word_lengths)[0]
    assert zp.shape == zs.shape == (len(batch), 32)


def test_cli_trains_each_baseline(tmp_path, store):
    from kinetext.cli import main

    for kind in ("jl2p", "lin"):
        out = tmp_path / kind
        argv = ["train", "--data", str(store.path), "--out", str(out), "--preset", "cpu", "--model", kind,
                "--max-steps", "2", "--batch-size", "2", "--max-frames", "16", "--text-cache", str(tmp_path / "tc"),
                "--no-progress"]  # fmt: skip
        assert main(argv) == 0
        ck = load_bundle(out / "best.safetensors", expected_kind=kind)
        assert ck.text_encoder.spec == "glove" and ck.config.model.h == preset("cpu").model.h
        # sentences -> global positions through the same Generator as our model: one clause is the model's own
        # generation from its default pose, integrated from the origin
        from kinetext.generation.generate import Generator
        from kinetext.motion.representation import from_features

        gen = Generator.load(out / "best.safetensors", fit=None)  # the positions as predicted (no body fit)
        one = gen.generate("a person walks forward", frames=12)
        words, lengths = gen._pad(["a person walks forward"])
        raw = ck.model.generate(words, lengths, 12)[0].double().numpy() * ck.normalisation.std + ck.normalisation.mean
        np.testing.assert_allclose(one.features, raw, rtol=1e-5, atol=1e-3)
        np.testing.assert_allclose(one.positions, from_features(raw), rtol=0, atol=0.5)
        # two clauses: the second is the model's generation of its clause from the first clause's last pose
        two = gen.generate("a person walks, then waves", frames=12)
        a, b = two.segments
        norm = (two.features - gen.mean) / gen.std
        w2, l2 = gen._pad([b["upper"]])
        start = torch.from_numpy(norm[a["end"] - 1].astype(np.float32))[None]
        alone = ck.model.generate(w2, l2, b["end"] - b["start"], start)[0].numpy()
        np.testing.assert_allclose(alone, norm[b["start"] :], rtol=0, atol=1e-3)


@pytest.mark.parametrize("kind", ["ours", "jl2p", "lin"])
def test_every_model_kind_is_a_motion_family(kind):
    """The paper model and both baselines implement the model-family interface `Generator` drives."""
    cfg = make_config("cpu", None, kind)
    cfg.model = ModelConfig(kind=kind, h=16, curriculum_steps=3, text_dim=6)
    model = build_model(cfg).eval()
    assert isinstance(model, MotionFamily)
    words, lengths = torch.randn(2, 3, cfg.model.text_dim), torch.tensor([3, 2])
    out = model.generate(words, lengths, 5)
    assert out.shape == (2, 5, 64)
    with torch.no_grad():
        codes = model.encode_text(words, lengths)
        if codes is not None:  # a model with a text code: decode(encode) is generate
            start = model.start_pose(codes)
            first = model.default_initial_pose.expand(2, -1) if start is None else start
            np.testing.assert_allclose(model.decode(codes, first, 5).numpy(), out.numpy(), atol=1e-6)
